name: p
label: p
top_face: {outline_mm: [[-75, -50], [75, -50], [75, 50], [-75, 50]]}
body: {length_mm: 150, width_mm: 100, height_mm: 40}
holes:
  - {id: "1", x_mm: -60, y_mm: -35, screw: M4}
  - {id: "2", x_mm: 90, y_mm: 0, screw: M4}
  - {id: "3", x_mm: 60, y_mm: 35, screw: M4}
