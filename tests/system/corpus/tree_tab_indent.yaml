variant: x
tree:
	sequence: {}
