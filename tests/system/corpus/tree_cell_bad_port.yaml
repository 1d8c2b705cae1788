variant: x
cell: support/cell_bad_port.yaml
tree: {success: {}}
