variant: x
part: support/part_negative_height.yaml
tree: {success: {}}
