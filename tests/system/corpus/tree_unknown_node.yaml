variant: x
tree:
  sequense:
    memory: true
    children: [{success: {}}]
