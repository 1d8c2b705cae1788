variant: ../../..
tree: {success: {}}
