"""py_trees leaf behaviours and decorators, one small class per step of the cycle."""
