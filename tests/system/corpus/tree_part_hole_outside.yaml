variant: x
part: support/part_hole_outside.yaml
tree: {success: {}}
