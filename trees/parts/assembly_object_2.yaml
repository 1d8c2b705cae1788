# Assembly Object 2 (paper Fig. 6): a housing whose screwing surface is the floor of a 15 mm deep
# recess; six chamfered M3 holes, not rotationally symmetric. The station cameras see the outer
# rim (the top face); the arm works on the recess floor at z = -15 mm in the part frame.
name: assembly_object_2
label: assembly_object_2
description: housing, six M3 holes on the floor of a 15 mm recess
top_face:
  outline_mm: [[-60, -60], [60, -60], [60, 60], [-60, 60]]
body: {length_mm: 120, width_mm: 120, height_mm: 50}
recess:
  outline_mm: [[-45, -45], [45, -45], [45, 45], [-45, 45]]
  depth_mm: 15
holes:
  - {id: "1", x_mm: -30, y_mm: -30, z_mm: -15, screw: M3, fit: medium, chamfer_mm: 4.0}
  - {id: "2", x_mm: 30, y_mm: -30, z_mm: -15, screw: M3, fit: medium, chamfer_mm: 4.0}
  - {id: "3", x_mm: 30, y_mm: 30, z_mm: -15, screw: M3, fit: medium, chamfer_mm: 4.0}
  - {id: "4", x_mm: -30, y_mm: 30, z_mm: -15, screw: M3, fit: medium, chamfer_mm: 4.0}
  - {id: "5", x_mm: 0, y_mm: 30, z_mm: -15, screw: M3, fit: medium, chamfer_mm: 4.0}
  - {id: "6", x_mm: -15, y_mm: 0, z_mm: -15, screw: M3, fit: medium, chamfer_mm: 4.0}
perception:
  method: default
  detector: ../models/station_seg.onnx
