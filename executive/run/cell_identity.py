"""Which cell a run is on, as the journal records it (``CellIdentity``), so a journal recorded on
one cell is not resumed on another without a word.

What identifies "this cell":

- the cell file's name (``sim.yaml``, ``lab.yaml``): what the integrator calls it;
- a digest of its resolved device configuration: each role's device type and its checked options
  with the defaults filled in (so spelling out a default changes nothing), secrets (passwords,
  tokens) left out (a digest of a weak password among known settings could be searched). A
  changed address, a swapped adapter or a changed setting makes another cell, even under the same
  file name. Geometry and calibration are not in it: a recalibrated cell is the same machines;
- on a cell whose devices are all simulated, the world they simulate: the seed (the scenario's own
  when it has one) and the scenario's name. The twin of seed 3 places the part elsewhere than the
  twin of seed 4, so its journaled holes are not the other world's.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from screwdrive.executive.journal import CellIdentity

if TYPE_CHECKING:
    from screwdrive.devices.cell import CellFile
    from screwdrive.devices.sim.scenario import Scenario

#: option names whose values stay out of the digest
SECRET = re.compile(r"password|token|secret", re.IGNORECASE)
DIGEST_CHARS = 16  # 64 bits of sha256: a label to compare, not a security boundary


def _options(spec: Any) -> dict[str, Any]:
    """A device's options as checked (its options dataclass, defaults filled in), else as written."""
    config = spec.config
    raw = dataclasses.asdict(config) if dataclasses.is_dataclass(config) and not isinstance(config, type) \
        else dict(spec.options)
    return {k: v for k, v in raw.items() if not SECRET.search(str(k))}


def devices_digest(cell_file: CellFile) -> str:
    """The digest of ``cell_file``'s resolved device configuration (see the module's words)."""
    devices = {role: {"type": spec.type, "options": _options(spec)} for role, spec in cell_file.devices.items()}
    text = json.dumps(devices, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:DIGEST_CHARS]


def twin_world(cell_file: CellFile, seed: int, scenario: Scenario | None) -> str:
    """``seed N, scenario S`` (``seed N, no scenario``) on an all-simulated cell, '' on a cell with a
    real device."""
    if not cell_file.devices or any(spec.type != "sim" for spec in cell_file.devices.values()):
        return ""
    world_seed = scenario.seed if scenario is not None and scenario.seed is not None else seed
    return f"seed {world_seed}, " + (f"scenario {scenario.name}" if scenario is not None else "no scenario")


def cell_identity(cell_path: str | Path, cell_file: CellFile, seed: int = 0,
                  scenario: Scenario | None = None) -> CellIdentity:
    """The identity of the cell read from ``cell_path`` running the twin's ``seed`` and ``scenario``."""
    return CellIdentity(Path(cell_path).name, devices_digest(cell_file), twin_world(cell_file, seed, scenario))
