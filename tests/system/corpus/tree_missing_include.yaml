variant: x
tree:
  include: subtrees/does_not_exist.yaml
