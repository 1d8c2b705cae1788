# Assembly Object 1 (paper Fig. 6): a flat machined aluminium block with eight chamfered M4 holes
# on its top face. The paper's case: M4 screws, chamfered holes of 5.1 mm outer diameter
# (ASME "loose"), allowance about 0.55 mm (eq. 25). The pattern is 180-degree symmetric, as a
# rectangle of holes is: registration needs the expected rotation to tell it apart.
# Part frame: origin at the centre of the top face, x along the length, z up. Millimetres.
name: assembly_object_1
label: assembly_object_1
description: flat block, eight M4 holes on the top face
top_face:
  outline_mm: [[-75, -50], [75, -50], [75, 50], [-75, 50]]
body: {length_mm: 150, width_mm: 100, height_mm: 40}
holes:
  - {id: "1", x_mm: -60, y_mm: -35, screw: M4, fit: coarse, chamfer_mm: 5.1}
  - {id: "2", x_mm: -20, y_mm: -35, screw: M4, fit: coarse, chamfer_mm: 5.1}
  - {id: "3", x_mm: 20, y_mm: -35, screw: M4, fit: coarse, chamfer_mm: 5.1}
  - {id: "4", x_mm: 60, y_mm: -35, screw: M4, fit: coarse, chamfer_mm: 5.1}
  - {id: "5", x_mm: 60, y_mm: 35, screw: M4, fit: coarse, chamfer_mm: 5.1}
  - {id: "6", x_mm: 20, y_mm: 35, screw: M4, fit: coarse, chamfer_mm: 5.1}
  - {id: "7", x_mm: -20, y_mm: 35, screw: M4, fit: coarse, chamfer_mm: 5.1}
  - {id: "8", x_mm: -60, y_mm: 35, screw: M4, fit: coarse, chamfer_mm: 5.1}
perception:
  method: default
  detector: ../models/station_seg.onnx
