variant: x
cell: support/cell_zero_intrinsics.yaml
tree: {success: {}}
