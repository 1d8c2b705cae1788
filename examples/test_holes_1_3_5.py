"""A tree that screws only some holes: holes 1, 3 and 5 of Assembly Object 1, hole 3 in its own torque window."""
import screwdrive.executive.testing.assertions as sd


def test_only_holes_1_3_5_are_screwed_in_that_order(screwdrive):
    result = screwdrive.run("holes_1_3_5.yaml", seed=1)
    sd.assert_all_holes_ok(result)  # the holes the tree screws
    assert list(result.holes) == ["1", "3", "5"]
    assert result.probe.screwed_holes() == {"1", "3", "5"}
    assert result.holes["3"]["torque_window_nm"] == [2.0, 2.4]
