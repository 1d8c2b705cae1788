# Someone presses the MiR's emergency stop 1 s into the first drive and releases it 4 s later; the
# robot is reset at once, but an e-stop is not a scanner stop: the cycle holds until an operator
# acknowledges (20 s after the drive began), then drives on and finishes without redoing work.
name: base_estop_navigating
description: MiR emergency stop during navigating, released after 4 s, operator ack at 20 s
faults:
  - {kind: base_estop, at: {phase: navigating, occurrence: 1, delay_s: 1.0}, clear_after_s: 4.0}
  - {kind: operator_ack, at: {phase: navigating, occurrence: 1, delay_s: 20.0}}
expect: {safety_stops: 1, reached: [Halt all motion, Wait for clearance]}
