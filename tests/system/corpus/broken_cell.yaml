name: broken
clock: sometimes
devices:
  base: {type: sim}
