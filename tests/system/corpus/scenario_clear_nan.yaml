name: s
faults:
  - {kind: base_safety_stop, at: {time: 1.0}, clear_after_s: .nan}
