"""Each stop kind ends by its own recovery rule (``screwdrive.behaviours.safety.RECOVERY``,
docs/reliability.md "Stop kinds and their recovery"), checked on the twin over whole cycles.

An e-stop is not a scanner stop: after its release the base must be reset on the robot and an
operator must acknowledge (after the release) before anything moves; a scanner stop resumes by
itself; a UR protective stop is unlocked no sooner than 5 s after it, only as the arm_ack policy
says; a UR e-stop, like the MiR's, needs its release and an acknowledgement after it.
"""

from __future__ import annotations

import re
from pathlib import Path

import py_trees
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.framework.registry import NodeParams
from screwdrive.behaviours.safety import RECOVERY, SafetyStopped, read_stop_readings
from screwdrive.devices.interfaces import ArmSafety, BaseState, DeviceError
from screwdrive.devices.sim.scenario import loads_scenario
from screwdrive.executive.testing.assertions import (
    assert_all_holes_ok,
    assert_no_double_screw,
    assert_no_motion_during_stop,
    assert_resumed_after_clearance,
    assert_status,
)
from tests.support.fakes import get_blackboard, make_rig

DOCS = Path(__file__).resolve().parents[2] / "docs" / "reliability.md"
TICK_S = 0.2  # generous: the shipped trees tick at 20 Hz


def recording_base_commands(commands: list[tuple[float, str]]):
    """A session hook that logs every motion command the tree sends the base, with its time."""

    def hook(session, runner):
        base, clock = session.cell.base, session.clock
        for name in ("navigate", "dock", "undock"):
            original = getattr(base, name)

            def command(*args, _original=original, _name=name):
                commands.append((clock.now(), _name))
                return _original(*args)

            setattr(base, name, command)

    return hook


def assert_completed_cleanly(r) -> None:
    assert_status(r, "success")
    assert_all_holes_ok(r)
    assert_no_double_screw(r)
    assert r.probe.screwed_holes() == set(r.holes)
    assert_no_motion_during_stop(r, max_ticks_to_halt=1)
    assert_resumed_after_clearance(r, stops=1)


# -- MiR emergency stop: release + reset on the robot + operator acknowledgement ----------------

def test_released_base_estop_holds_until_the_operator_acknowledges(screwdrive):
    commands: list[tuple[float, str]] = []
    r = screwdrive.run("assembly_object_1", scenario="scenarios/base_estop_navigating",
                       session_hook=recording_base_commands(commands))
    ((pressed, released, reset),) = r.twin.base_estops()
    (ack,) = r.twin.ack_times()
    assert pressed < released == reset < ack  # reset at the release: only the ack is missing
    (stop,) = r.safety_stops
    assert stop["source"] == "base_emergency_stop" and stop["cleared_at"] >= ack
    assert [c for c in commands if pressed <= c[0] < ack] == []  # nothing sent to the base meanwhile
    assert any(t >= ack for t, _ in commands)  # and then the drive is commanded again
    assert_completed_cleanly(r)


def test_base_estop_waits_for_the_reset_on_the_robot_after_an_early_ack(screwdrive):
    commands: list[tuple[float, str]] = []
    r = screwdrive.run("assembly_object_1", scenario="scenarios/base_estop_reset_late",
                       session_hook=recording_base_commands(commands))
    ((pressed, released, reset),) = r.twin.base_estops()
    (ack,) = r.twin.ack_times()
    assert released < ack < reset
    (stop,) = r.safety_stops
    assert stop["source"] == "base_emergency_stop" and stop["cleared_at"] >= reset
    assert [c for c in commands if pressed <= c[0] < reset] == []
    assert_completed_cleanly(r)


def test_an_ack_while_the_estop_is_still_pressed_does_not_release_it(screwdrive):
    sc = loads_scenario("""
name: estop_ack_too_early
faults:
  - {kind: base_estop, at: {phase: navigating, delay_s: 1.0}, clear_after_s: 4.0}
  - {kind: operator_ack, at: {phase: navigating, delay_s: 2.0}}
""")
    commands: list[tuple[float, str]] = []
    r = screwdrive.run("assembly_object_1", scenario=sc, max_time_s=60.0,
                       session_hook=recording_base_commands(commands))
    assert_status(r, "time_limit")
    ((pressed, _, _),) = r.twin.base_estops()
    (stop,) = r.safety_stops
    assert stop["cleared_at"] is None and [c for c in commands if c[0] >= pressed] == []
    assert r.summary["motion_commands_during_stop"] == 0


# -- scanner stop: resumes by itself when the field clears ----------------------------------------

def test_scanner_stop_resumes_by_itself_when_the_field_clears(screwdrive):
    commands: list[tuple[float, str]] = []
    r = screwdrive.run("assembly_object_1", scenario="scenarios/base_stop_navigating",
                       session_hook=recording_base_commands(commands))
    assert r.twin.ack_times() == []  # nobody acknowledges
    (fault,) = r.twin.faults_of("base_safety_stop")
    (stop,) = r.safety_stops
    assert stop["source"] == "base_scanner"
    assert fault.end <= stop["cleared_at"] < fault.end + TICK_S
    assert [c for c in commands if fault.started_at <= c[0] < fault.end] == []
    assert any(fault.end <= t < fault.end + TICK_S for t, _ in commands)  # drives on at once
    assert_completed_cleanly(r)


# -- UR protective stop: unlocked >= 5 s after it, per arm_ack, never automatically by default ---

PROTECTIVE = """
name: short_protective_stop
faults:
  - {kind: arm_protective_stop, at: {phase: arm_moving, occurrence: 2, delay_s: 0.2}, clear_after_s: 1.0}
  - {kind: operator_ack, at: {phase: arm_moving, occurrence: 2, delay_s: 2.2}}
"""


def test_protective_stop_is_unlocked_no_sooner_than_5_s_after_it(screwdrive):
    for policy in ("operator", "auto"):
        r = screwdrive.run("assembly_object_1", scenario=loads_scenario(PROTECTIVE), set={"arm_ack": policy})
        (stop,) = r.safety_stops
        assert stop["source"] == "arm_protective_stop"
        # the cause is gone after 1 s and (operator) the ack comes after 2 s: the unlock still waits
        assert 5.0 <= stop["cleared_at"] - stop["started_at"] < 5.0 + TICK_S, (policy, stop)
        assert_completed_cleanly(r)


def test_protective_stop_is_never_unlocked_without_an_ack_under_the_operator_policy(screwdrive):
    sc = loads_scenario(PROTECTIVE.replace("  - {kind: operator_ack", "  # - {kind: operator_ack"))
    r = screwdrive.run("assembly_object_1", scenario=sc, max_time_s=80.0)
    assert_status(r, "time_limit")
    (stop,) = r.safety_stops
    assert stop["cleared_at"] is None
    assert not [e for e in r.probe.events() if e.kind == "unlock"]


# -- UR emergency stop: release (+ power on, brakes at the pendant) + operator acknowledgement ---

def test_arm_estop_holds_after_release_until_an_ack_after_the_release():
    rig = make_rig()
    pressed = [True]
    acks: list[float] = []
    rig.arm.safety = lambda: ArmSafety(emergency_stop=pressed[0], mode="robot_emergency_stop" if pressed[0]
                                       else "normal")
    rig.ctx.operator_ack = lambda since: any(since <= a <= rig.clock.now() for a in acks)
    node = SafetyStopped("Safety stop?", NodeParams(), rig.ctx)
    tree = py_trees.trees.BehaviourTree(node)

    def tick_at(t: float) -> Status:
        rig.clock.advance(t - rig.clock.now())
        tree.tick()
        return node.status

    assert tick_at(1.0) == Status.SUCCESS
    acks.append(1.5)  # acknowledged while the button is still pressed
    assert tick_at(2.0) == Status.SUCCESS
    pressed[0] = False  # released (and powered on at the pendant)
    assert tick_at(3.0) == Status.SUCCESS and get_blackboard(keys.SAFETY_SOURCE) == "arm_emergency_stop"
    assert tick_at(4.0) == Status.SUCCESS  # the early ack does not count
    acks.append(4.5)
    assert tick_at(5.0) == Status.FAILURE  # acknowledged after the release: clear
    (event,) = get_blackboard(keys.SAFETY_EVENTS)
    assert (event.source, event.started_at, event.cleared_at) == ("arm_emergency_stop", 1.0, 5.0)


def test_a_base_estop_whose_base_goes_silent_is_not_taken_as_reset():
    rig = make_rig()
    states = [BaseState("emergency_stop", stop="estop", safety_stop=True)]

    def state() -> BaseState:
        if states[0] is None:
            raise DeviceError("base", "link_down", "no status")
        return states[0]

    rig.base.state = state
    rig.ctx.operator_ack = lambda since: True  # an operator who acknowledges everything at once
    node = SafetyStopped("Safety stop?", NodeParams(), rig.ctx)
    tree = py_trees.trees.BehaviourTree(node)
    tree.tick()
    states[0] = None  # the link drops while the e-stop is pressed
    tree.tick()
    assert node.status == Status.SUCCESS and "base_unreachable" in get_blackboard(keys.SAFETY_SOURCE)
    states[0] = BaseState("paused", stop="estop", safety_stop=True, estop_released=True)
    tree.tick()
    assert node.status == Status.SUCCESS  # answering again, released: still not reset
    states[0] = BaseState("ready")
    tree.tick()
    assert node.status == Status.FAILURE  # reset on the robot, and acknowledged


# -- one rule table, in the code and in the docs ----------------------------------------------------

class _Silent:
    def state(self):
        raise DeviceError("base", "link_down", "")

    def safety(self):
        raise DeviceError("arm", "link_down", "")


class _Cell:
    def __init__(self, base, arm):
        self.base, self.arm = base, arm


class _Base:
    def __init__(self, s: BaseState):
        self.s = s

    def state(self) -> BaseState:
        return self.s


class _Arm:
    def __init__(self, s: ArmSafety):
        self.s = s

    def safety(self) -> ArmSafety:
        return self.s


def test_every_stop_source_has_a_recovery_rule_and_a_row_in_the_docs():
    seen: set[str] = set()
    for base in (BaseState("paused", stop="scanner", safety_stop=True), BaseState("emergency_stop"),
                 BaseState("paused", stop="estop", safety_stop=True, estop_released=True),
                 BaseState("paused", safety_stop=True)):
        for arm in (ArmSafety(protective_stop=True), ArmSafety(emergency_stop=True)):
            seen |= set(read_stop_readings(_Cell(_Base(base), _Arm(arm))))
    seen |= set(read_stop_readings(_Cell(_Silent(), _Silent())))
    assert seen == set(RECOVERY)
    # an old-style base that reports only the mode is taken as an e-stop, and as released only if it says so
    (reading,) = read_stop_readings(_Cell(_Base(BaseState("emergency_stop")), _Arm(ArmSafety()))).values()
    assert not reading.released
    text = DOCS.read_text()
    section = text[text.index("## Stop kinds and their recovery"):]
    section = section[:section.find("\n## ", 3)] if "\n## " in section[3:] else section
    rows = [line for line in section.splitlines() if line.startswith("| ") and not re.match(r"\|\s*-", line)]
    for source, rule in RECOVERY.items():
        assert any(f"`{source}`" in row for row in rows), f"docs/reliability.md has no row for {source}"
        assert rule.kind in section, rule.kind
