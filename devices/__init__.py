"""Device interfaces (typing.Protocol), real adapters, and ``screwdrive.devices.sim`` (the digital twin).

Knows no behaviours and no executive (see docs/architecture.md, "Layering").
"""

if __name__ != "screwdrive.devices":
    # A checkout's folder imported by its bare name would be a second copy of the package beside
    # the installed one (two registries, two clocks): only the installed name is allowed.
    raise ImportError(f"import screwdrive.devices, not {__name__} (install the project: pip install .)")
