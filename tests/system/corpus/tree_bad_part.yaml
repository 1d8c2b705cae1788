variant: x
part: broken_part.yaml
tree: {success: {}}
