variant: x
part: parts/no_such_part.yaml
tree: {success: {}}
