"""My variant on the twin: copy this file beside your tree, change the names, run `pytest`."""
import screwdrive.executive.testing.assertions as sd


def test_every_hole_ok(screwdrive):
    result = screwdrive.run("my_variant.yaml", seed=1)
    sd.assert_all_holes_ok(result)


def test_a_stop_halts_everything_and_the_cycle_resumes(screwdrive):
    result = screwdrive.run("my_variant.yaml", scenario="scenarios/stop_while_screwing.yaml")
    sd.assert_no_motion_during_stop(result)
    sd.assert_resumed_after_clearance(result, stops=1)
    sd.assert_cycle_time_under(result, 90)


def test_a_hole_that_never_takes_a_screw_is_nok(screwdrive):
    result = screwdrive.run("my_variant.yaml", scenario="scenarios/hole_2_fails.yaml", set={"screw_attempts": 2})
    sd.assert_hole_nok(result, "2", attempts=2, code="NO_ENGAGE")
