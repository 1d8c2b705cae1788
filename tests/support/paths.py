"""Where the checkout's folders are, for tests that read files the package does not ship."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "examples"
