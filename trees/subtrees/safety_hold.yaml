# The first branch of the cell's reactive selector: while any safety stop is active, halt all
# motion in the same tick and hold; the cycle resumes when safety_stopped turns false.
description: halt and hold while a safety stop lasts
parameters:
  base_ack: auto       # base scanner field: resume by itself when the field clears
  arm_ack: operator    # arm protective stop: unlock only after an operator acknowledges
tree:
  sequence:
    name: Safety hold
    memory: false
    children:
      - safety_stopped: {name: "Safety stop?"}
      - halt_motion: {name: Halt all motion}
      - wait_for_clear: {name: Wait for clearance, base: $base_ack, arm: $arm_ack}
