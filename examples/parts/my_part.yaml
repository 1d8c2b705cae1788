# An integrator's part: the same block as Assembly Object 1 (so the shipped cell's station cameras
# see it as they see that one) with four M4 holes in a pattern that is NOT 180-degree symmetric,
# so registration needs no hint about the part's rotation. Part frame: origin at the centre of the
# top face, x along the length, z up. Millimetres.
name: my_part
label: assembly_object_1   # the station detector's class (the same block)
description: flat block, four M4 holes (an asymmetric pattern)
top_face:
  outline_mm: [[-75, -50], [75, -50], [75, 50], [-75, 50]]
body: {length_mm: 150, width_mm: 100, height_mm: 40}
holes:
  - {id: "1", x_mm: -60, y_mm: -35, screw: M4, fit: coarse, chamfer_mm: 5.1}
  - {id: "2", x_mm: 20, y_mm: -35, screw: M4, fit: coarse, chamfer_mm: 5.1}
  - {id: "3", x_mm: 60, y_mm: 35, screw: M4, fit: coarse, chamfer_mm: 5.1}
  - {id: "4", x_mm: -60, y_mm: 35, screw: M4, fit: coarse, chamfer_mm: 5.1}
perception:
  method: default
