# A reflection hides hole 6 in the first arm image only: registration refuses to guess, the
# cycle re-images, and the second image shows every hole.
name: glare_reimage
description: glare over hole 6 in the first arm image; re-imaging recovers
faults:
  - {kind: glare, hole: "6", at: {phase: capturing, occurrence: 3}, clear_after_s: 0.05}
expect: {safety_stops: 0, reached: [Register to CAD]}
