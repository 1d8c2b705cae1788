# One hole: approach along its axis, tighten, retract; a NOK re-approaches and tries again.
description: approach, tighten and retract at the current hole, with retries
parameters:
  program: 1
  attempts: 3
  torque_min_nm: null   # the joint's final-torque window: no default, every includer gives its own
  torque_max_nm: null
  approach_mm: 30.0
  speed: 0.05           # m/s between and into holes (the paper: 50 mm/s)
tree:
  retry:
    name: Screw hole
    attempts: $attempts
    child:
      sequence:
        name: Approach, tighten, retract
        memory: true
        children:
          - approach_hole: {name: Approach, approach_mm: $approach_mm, speed: $speed}
          - screw: {name: Tighten, program: $program, torque_min_nm: $torque_min_nm, torque_max_nm: $torque_max_nm}
          - retract: {name: Retract, approach_mm: $approach_mm, speed: $speed}
