variant: x
variant: y
tree: {success: {}}
