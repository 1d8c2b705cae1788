# Someone walks into the base's scanner field during the second tightening and leaves 3 s later:
# everything halts within a tick, the tightening is re-checked, and the cycle resumes.
name: stop_while_screwing
description: base scanner stop in the second tightening, clear after 3 s
faults:
  - {kind: base_safety_stop, at: {phase: tightening, occurrence: 2, delay_s: 0.3}, clear_after_s: 3.0}
expect: {safety_stops: 1, reached: [Halt all motion], max_time_s: 90}
