"""Offline dataset tooling: label propagation (paper Appendix, Algorithm 2), the click server,
training and evaluating the station segmentation model. Not imported by a running cell."""

if __name__ != "screwdrive.dataset":
    # A checkout's folder imported by its bare name would be a second copy of the package beside
    # the installed one (two registries, two clocks): only the installed name is allowed.
    raise ImportError(f"import screwdrive.dataset, not {__name__} (install the project: pip install .)")
