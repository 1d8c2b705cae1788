variant: x
tree:
  wait: {seconds: $nowhere}
