# Hole 3's first tightening is NOK (the screw did not take); the retry re-approaches and drives it.
name: nok_retry
description: one NOK on hole 3, recovered by the retry
faults:
  - {kind: nok, hole: "3", attempts: 1, code: TORQUE_LOW}
expect: {attempts: {"3": 2}, safety_stops: 0}
