# Image the part with the arm camera, find the holes, register them to the CAD pattern.
# A failure (no holes, ambiguous pattern, a hole hidden by glare) re-images, up to `attempts`.
description: arm image -> holes -> CAD registration -> screwdriver targets
parameters:
  attempts: 3
  method: auto          # auto: the tree's `method` parameter, else the part file's
  require_all_visible: true
  tool_turn: view       # view: screw with the flange turned as when imaging (the bit is round); part: tool x along part x
tree:
  retry:
    name: Perceive holes
    attempts: $attempts
    child:
      sequence:
        name: Image, detect, register
        memory: true
        children:
          - capture_arm_image: {name: Image the part}
          - detect_holes: {name: Detect holes, method: $method}
          - register_holes: {name: Register to CAD, method: $method, require_all_visible: $require_all_visible,
                            tool_turn: $tool_turn}
