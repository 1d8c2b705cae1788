name: broken
holes:
  - {id: "1", x_mm: ten, y_mm: 0}
