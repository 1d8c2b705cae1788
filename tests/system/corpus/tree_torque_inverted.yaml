variant: x
tree:
  screw: {program: 1, torque_min_nm: 3.0, torque_max_nm: 2.0}
