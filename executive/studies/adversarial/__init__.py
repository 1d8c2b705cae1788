"""``screwdrive bench reliability adversarial``: an adversarial run against our own command line.

Seeded generators write hostile inputs by category (mutated tree, part, cell and scenario files,
bad flag values, hostile files, broken images, damaged journals); each case runs as a real
subprocess of ``python -m screwdrive.executive.cli`` under a wall-clock hang limit, and its outcome
is classified (``outcome.classify``): clean, traceback, internal error, hang, or wrong. The
figures are measured, never asserted: a category that fails today is a finding to report.

Modules: ``outcome`` (steps, cases, the classifier), ``values`` (hostile value choices, YAML
mutation, the sandbox copy of the shipped files), ``specs`` (the four file categories),
``hostile`` (flags, hostile files, images, journals), ``run`` (execution, the report, the CLI).
"""

from __future__ import annotations

from screwdrive.executive.studies.adversarial.outcome import Case, Outcome, Step, classify
from screwdrive.executive.studies.adversarial.run import CATEGORIES, Report, generate, run_adversarial

__all__ = ["CATEGORIES", "Case", "Outcome", "Report", "Step", "classify", "generate", "run_adversarial"]
