# The arm hits something during its second move and protective-stops; the cause clears after 5 s,
# an operator acknowledges 8 s after the stop; the tree must then unlock the arm and carry on.
name: protective_stop_screwing
description: UR5e protective stop during the second arm move, clear after 5 s, operator ack after 8 s
faults:
  - {kind: arm_protective_stop, at: {phase: arm_moving, occurrence: 2, delay_s: 0.2}, clear_after_s: 5.0}
  - {kind: operator_ack, at: {phase: arm_moving, occurrence: 2, delay_s: 8.2}}
expect: {safety_stops: 1, reached: [Halt all motion, Wait for clearance]}
