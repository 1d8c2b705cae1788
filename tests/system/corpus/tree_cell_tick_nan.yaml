variant: x
cell: support/cell_tick_nan.yaml
tree: {success: {}}
