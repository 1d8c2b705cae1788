"""py_trees leaf behaviours and decorators, one small class per step of the cycle."""

if __name__ != "screwdrive.behaviours":
    # A checkout's folder imported by its bare name would be a second copy of the package beside
    # the installed one (two registries, two clocks): only the installed name is allowed.
    raise ImportError(f"import screwdrive.behaviours, not {__name__} (install the project: pip install .)")
