variant: !0 x
tree: {success: {}}
