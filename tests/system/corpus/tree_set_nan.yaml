variant: x
parameters: {drive_timeout_s: 300.0}
tree:
  timeout: {seconds: $drive_timeout_s, child: {success: {}}}
