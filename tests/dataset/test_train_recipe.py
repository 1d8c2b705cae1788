"""The training recipe's data side (no torch): which looks are trained on and which are held out."""

import pytest

from screwdrive.dataset.train import HELD_OUT_LOOKS, look_for, parse_looks
from screwdrive.devices.sim.looks import look_names


def test_train_looks_leave_the_held_out_ones_out():
    train = parse_looks("train")
    assert set(train) | set(HELD_OUT_LOOKS) == set(look_names())
    assert not set(train) & set(HELD_OUT_LOOKS) and len(HELD_OUT_LOOKS) >= 2
    assert parse_looks("all") == tuple(look_names())
    assert parse_looks("paper, room_light") == ("paper", "room_light")
    with pytest.raises(ValueError, match="unknown look"):
        parse_looks("paper,neon")


def test_every_look_gets_as_many_worlds():
    looks = parse_looks("train")
    counts = {lk: sum(look_for(s, looks) == lk for s in range(140)) for lk in looks}
    assert max(counts.values()) - min(counts.values()) <= 1
