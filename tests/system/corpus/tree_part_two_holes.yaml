variant: x
part: support/part_two_holes.yaml
tree: {success: {}}
