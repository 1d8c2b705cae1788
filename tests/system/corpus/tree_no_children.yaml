variant: x
tree:
  sequence: {memory: true, children: []}
