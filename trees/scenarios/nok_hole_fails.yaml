# Hole 3 will not take a screw (five NOKs, more than the tree's three attempts): it is recorded
# NOK and the cycle goes on with the other holes (on_failure: continue), then reports it.
name: nok_hole_fails
description: hole 3 always NOK; recorded NOK, the rest screwed
faults:
  - {kind: nok, hole: "3", attempts: 5, code: TORQUE_LOW}
# the cycle fails (a hole is NOK) but every other hole is screwed
expect: {status: failure, nok: {"3": 3}, message: "3 (nok)"}
