variant: x
tree:
  screw: {program: -7}
