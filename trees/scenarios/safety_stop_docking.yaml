# A person walks into the MiR's protective field 3 s into docking and leaves 8 s later; the
# platform and the arm halt, then the cycle must resume without redoing finished work.
name: safety_stop_docking
description: base scanner field violated during docking, cleared after 8 s
faults:
  - {kind: base_safety_stop, at: {phase: docking, delay_s: 3.0}, clear_after_s: 8.0}
expect: {safety_stops: 1, reached: [Halt all motion]}
