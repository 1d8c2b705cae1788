variant: x
tree:
  approach_hole: {speed: 0}
