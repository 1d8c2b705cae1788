variant: x
tree:
  timeout: {seconds: .nan, child: {success: {}}}
