variant: x
tree:
  retry:
    attempts: three
    child: {success: {}}
