# Hole 2 will not take a screw: it is recorded NOK after every attempt the tree allows (3), the
# other holes are screwed, and the cycle reports a failure.
name: hole_2_fails
description: hole 2 always NOK
faults:
  - {kind: nok, hole: "2", attempts: 10, code: NO_ENGAGE}
expect: {status: failure, nok: {"2": 3}, message: "2 (nok)"}
