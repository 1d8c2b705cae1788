name: s
faults:
  - {kind: device_drop, device: base, at: {time: -3}}
