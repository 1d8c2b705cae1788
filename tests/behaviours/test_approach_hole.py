"""`approach_hole` against a fake arm and a fake record: where the tip goes, and when it does not."""

from __future__ import annotations

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.frames import flange_for, offset_along_tool
from screwdrive.behaviours.screwing import ApproachHole
from tests.support.fakes import T_F_TCP, Rig, contact_flange, make_rig, set_blackboard, tick_until_done

HOLE = "3"


def approach(rig: Rig, **params) -> ApproachHole:
    set_blackboard({keys.CURRENT_HOLE: HOLE})
    return ApproachHole("Approach", ApproachHole.Params(**params), rig.ctx)


def test_comes_in_along_the_hole_axis_then_presses_to_contact():
    rig = make_rig(move_polls=2)
    tree = py_trees.trees.BehaviourTree(approach(rig, approach_mm=30.0, press_mm=0.5))

    tick_until_done(tree)

    assert tree.root.status == Status.SUCCESS
    target = rig.targets[HOLE]
    above, contact = rig.arm.moves
    np.testing.assert_allclose(above, flange_for(offset_along_tool(target, 0.030), T_F_TCP.T), atol=1e-12)
    np.testing.assert_allclose(contact, contact_flange(target, 0.5), atol=1e-12)
    # 30 mm straight up the tool axis from the hole (the tool points down: +z in the base frame).
    np.testing.assert_allclose((above @ T_F_TCP.T)[:3, 3] - target[:3, 3], [0.0, 0.0, 0.030], atol=1e-12)


def test_a_hole_recorded_ok_needs_no_approach():
    rig = make_rig()
    rig.record.set_hole_status(HOLE, "ok")
    tree = py_trees.trees.BehaviourTree(approach(rig))
    assert tick_until_done(tree) == 1
    assert tree.root.status == Status.SUCCESS
    assert rig.arm.moves == []


@pytest.mark.parametrize("verdict", ["nok", "operator"])
def test_a_hole_with_a_bad_verdict_is_not_approached_again(verdict):
    rig = make_rig()
    rig.record.set_hole_status(HOLE, verdict)
    tree = py_trees.trees.BehaviourTree(approach(rig))
    tick_until_done(tree)
    assert tree.root.status == Status.FAILURE
    assert rig.arm.moves == []
    assert f"is {verdict}" in tree.root.feedback_message


def test_already_at_contact_on_an_untried_hole_is_done():
    rig = make_rig()
    rig.arm.flange = contact_flange(rig.targets[HOLE])  # e.g. resumed while in position
    tree = py_trees.trees.BehaviourTree(approach(rig))
    tick_until_done(tree)
    assert tree.root.status == Status.SUCCESS
    assert rig.arm.moves == []


def test_after_a_failed_attempt_it_backs_off_and_comes_in_again():
    rig = make_rig()
    rig.arm.flange = contact_flange(rig.targets[HOLE])
    attempt = rig.record.start_attempt(HOLE, 1, rig.targets[HOLE], 0)
    rig.record.finish_attempt(attempt, "nok", code="LOW_TORQUE")  # not seated: still to do
    tree = py_trees.trees.BehaviourTree(approach(rig))

    tick_until_done(tree)

    assert tree.root.status == Status.SUCCESS
    assert len(rig.arm.moves) == 2  # up to the approach pose, then down again


def test_preemption_cancels_the_running_move():
    rig = make_rig(move_polls=10)
    leaf = approach(rig)
    root = py_trees.composites.Selector("safety first", memory=False, children=[
        py_trees.behaviours.StatusQueue("stop", queue=[Status.FAILURE], eventually=Status.SUCCESS), leaf])
    tree = py_trees.trees.BehaviourTree(root)

    tree.tick()
    assert leaf.status == Status.RUNNING
    tree.tick()

    assert leaf.status == Status.INVALID
    assert rig.arm.jobs[0].cancelled
    assert len(rig.arm.moves) == 1  # the move to contact was never commanded


def test_an_arm_that_cannot_answer_fails_the_approach():
    rig = make_rig()
    rig.arm.link_down = True
    tree = py_trees.trees.BehaviourTree(approach(rig))
    tick_until_done(tree)
    assert tree.root.status == Status.FAILURE
    assert "link_down" in tree.root.feedback_message
    assert rig.arm.moves == []
