# The arm protective-stops during the third tightening; the cause clears after 2 s and an operator
# acknowledges after 6 s. The interrupted tightening is aborted and re-checked, never doubled.
name: arm_stop_tightening
description: UR5e protective stop mid-tightening, operator ack after 6 s
faults:
  - {kind: arm_protective_stop, at: {phase: tightening, occurrence: 3, delay_s: 0.4}, clear_after_s: 2.0}
  - {kind: operator_ack, at: {phase: tightening, occurrence: 3, delay_s: 6.4}}
# the third tightening (hole 3) is aborted by the stop, re-checked and driven again
expect: {safety_stops: 1, attempts: {"3": 2}, reached: [Halt all motion, Wait for clearance]}
