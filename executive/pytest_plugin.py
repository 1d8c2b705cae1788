"""pytest plugin: fixtures for testing variant trees against the twin (filled in by the harness work)."""
