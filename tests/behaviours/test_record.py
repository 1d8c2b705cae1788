"""The cycle record's rules hold alike for the in-memory record and the executive's SQLite journal,
so a leaf tested against one behaves the same on the other."""

from __future__ import annotations

import numpy as np
import pytest

from screwdrive.behaviours.framework.record import CycleRecord, MemoryRecord
from screwdrive.devices.clock import VirtualClock
from screwdrive.executive.journal import Journal, JournalError
from screwdrive.spec.errors import UserError

T = np.eye(4)


@pytest.fixture(params=["memory", "journal"])
def record(request, tmp_path) -> CycleRecord:
    clock = VirtualClock()
    if request.param == "memory":
        return MemoryRecord(clock)
    journal = Journal(tmp_path / "journal.sqlite", clock)
    journal.begin_cycle("v")
    request.addfinalizer(journal.close)
    return journal


def test_both_are_cycle_records(record):
    assert isinstance(record, CycleRecord)


def test_a_hole_without_a_verdict_is_still_to_do(record):
    assert record.hole_status("1") is None
    assert record.attempt_count("1") == 0
    assert record.open_attempt("1") is None
    assert record.registration() is None


def test_an_attempt_is_open_until_its_outcome_is_recorded(record):
    first = record.start_attempt("1", 2, T, 7)
    opened = record.open_attempt("1")
    assert opened is not None and (opened.id, opened.result_seq_before) == (first, 7)
    assert record.attempt_count("1") == 1  # open attempts count
    assert record.open_attempt("2") is None

    record.finish_attempt(first, "nok", code="LOW_TORQUE", torque_nm=0.2, result_seq=8)
    assert record.open_attempt("1") is None
    assert record.hole_status("1") is None  # an outcome without a verdict leaves the hole to do

    second = record.start_attempt("1", 2, T, 8)
    assert second != first and record.attempt_count("1") == 2


def test_the_latest_open_attempt_is_the_one_re_checked(record):
    record.start_attempt("1", 2, T, 1)
    latest = record.start_attempt("1", 2, T, 2)
    assert record.open_attempt("1").id == latest


def test_finishing_with_a_verdict_sets_the_holes_verdict(record):
    attempt = record.start_attempt("1", 2, T, 0)
    record.finish_attempt(attempt, "unknown", code="INTERRUPTED", hole_status="operator", hole_message="check it")
    assert record.hole_status("1") == "operator"
    assert record.open_attempt("1") is None


def test_a_verdict_can_be_set_and_replaced(record):
    record.set_hole_status("1", "nok", "failed")
    assert record.hole_status("1") == "nok"
    record.set_hole_status("1", "ok")
    assert record.hole_status("1") == "ok"
    assert record.hole_status("2") is None


def test_the_registration_comes_back_as_saved(record):
    targets = {"1": np.diag([1.0, -1.0, -1.0, 1.0]), "2": np.eye(4)}
    base = np.eye(4)
    base[0, 3] = 1.5
    record.save_registration(targets, base, "ws1", "default")
    got_targets, got_base, marker = record.registration()
    assert set(got_targets) == {"1", "2"}
    np.testing.assert_allclose(got_targets["1"], targets["1"])
    np.testing.assert_allclose(got_base, base)
    assert marker == "ws1"


def test_counters_start_at_zero_count_up_and_reset(record):
    assert record.counter("retry:a") == 0
    assert [record.increment_counter("retry:a") for _ in range(3)] == [1, 2, 3]
    assert record.increment_counter("retry:b") == 1  # each key counts on its own
    assert (record.counter("retry:a"), record.counter("retry:b")) == (3, 1)
    record.reset_counter("retry:a")
    assert (record.counter("retry:a"), record.counter("retry:b")) == (0, 1)


def test_a_journals_counters_survive_reopening_and_belong_to_their_cycle(tmp_path):
    path = tmp_path / "journal.sqlite"
    journal = Journal(path, VirtualClock())
    first = journal.begin_cycle("v")
    journal.increment_counter("retry:Screw hole[hole 3]")
    journal.increment_counter("retry:Screw hole[hole 3]")
    journal.close()

    reopened = Journal(path, VirtualClock())  # a restart: --resume takes the cycle up again
    assert reopened.resume_cycle("v") == first
    assert reopened.counter("retry:Screw hole[hole 3]") == 2
    reopened.finish_cycle("failure")
    reopened.begin_cycle("v")  # the next part: its own budget
    assert reopened.counter("retry:Screw hole[hole 3]") == 0
    assert reopened.counters(first) == {"retry:Screw hole[hole 3]": 2}
    reopened.close()


def test_a_damaged_journal_is_the_users_input_error(tmp_path):
    bad = tmp_path / "journal.sqlite"
    bad.write_bytes(b"this is not a database" * 100)
    with pytest.raises(JournalError) as info:
        Journal(bad, VirtualClock())
    assert isinstance(info.value, UserError)
