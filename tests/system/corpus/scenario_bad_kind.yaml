name: s
faults:
  - {kind: meteor_strike, at: {time: 1.0}}
