"""Pure perception, geometry and the part (CAD) model: numpy arrays and plain parameters in,
dataclasses out. Imports none of ``executive``, ``behaviours`` or ``devices``."""

if __name__ != "screwdrive.perception":
    # A checkout's folder imported by its bare name would be a second copy of the package beside
    # the installed one (two registries, two clocks): only the installed name is allowed.
    raise ImportError(f"import screwdrive.perception, not {__name__} (install the project: pip install .)")
