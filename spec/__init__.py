"""Located YAML and typed schemas: every file a user writes is read and checked here, with
``path:line:col`` in each error. The bottom floor: imports nothing else of screwdrive."""

if __name__ != "screwdrive.spec":
    # A checkout's folder imported by its bare name would be a second copy of the package beside
    # the installed one (two registries, two clocks): only the installed name is allowed.
    raise ImportError(f"import screwdrive.spec, not {__name__} (install the project: pip install .)")
