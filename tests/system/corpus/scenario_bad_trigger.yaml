name: s
faults:
  - {kind: base_safety_stop, at: {phase: dancing}}
