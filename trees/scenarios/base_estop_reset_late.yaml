# The MiR's emergency stop is pressed during the first drive and released 4 s later; the operator
# acknowledges 2 s after the release, but the robot is reset on the robot only 15 s after the
# release: the cycle must wait for both, so it drives on after the reset, not after the ack.
name: base_estop_reset_late
description: MiR emergency stop during navigating, ack 2 s after release, reset on the robot 15 s after release
faults:
  - {kind: base_estop, at: {phase: navigating, occurrence: 1, delay_s: 1.0}, clear_after_s: 4.0, reset_after_s: 15.0}
  - {kind: operator_ack, at: {phase: navigating, occurrence: 1, delay_s: 7.0}}
expect: {safety_stops: 1, reached: [Halt all motion, Wait for clearance]}
