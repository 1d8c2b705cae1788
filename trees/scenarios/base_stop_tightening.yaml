# A person walks into the base's scanner field 1 s into the first 'tightening' phase and leaves 4 s
# later: all motion halts in the same tick and the cycle resumes after clearance.
name: base_stop_tightening
description: base scanner stop during tightening, clear after 4 s
faults:
  - {kind: base_safety_stop, at: {phase: tightening, occurrence: 1, delay_s: 0.5}, clear_after_s: 4.0}
expect: {safety_stops: 1, reached: [Halt all motion]}
