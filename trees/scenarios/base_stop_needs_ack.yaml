# An e-stop-like field stop that needs the operator's acknowledgement after clearance.
name: base_stop_needs_ack
description: scanner stop while navigating; clears after 4 s but needs an operator ack (at 30 s)
faults:
  - {kind: base_safety_stop, at: {phase: navigating, delay_s: 5.0}, clear_after_s: 4.0, require_ack: true}
  - {kind: operator_ack, at: {time: 30.0}}
# the stop holds until the acknowledgement at 30 s, then the cycle resumes and finishes
expect: {safety_stops: 1, reached: [Halt all motion, Wait for clearance]}
