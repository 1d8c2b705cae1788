variant: x
cell: broken_cell.yaml
tree: {success: {}}
