"""The executive: tree loader, registry glue, runner, journal, tracer, reports and the CLI."""

if __name__ != "screwdrive.executive":
    # A checkout's folder imported by its bare name would be a second copy of the package beside
    # the installed one (two registries, two clocks): only the installed name is allowed.
    raise ImportError(f"import screwdrive.executive, not {__name__} (install the project: pip install .)")
