"""What a behaviour gets at construction: one context object instead of globals.

Behaviours store the context in ``__init__`` and touch devices only in ``setup``/``initialise``/
``update``/``terminate``, so a tree can be built (for ``screwdrive show``) without a cell.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from devices.clock import Clock


@dataclass
class Context:
    """Everything a behaviour may use.

    clock: the run's one clock. cell: the devices (``devices.cell.Cell``) or None when only
    building the tree. part: the variant's ``perception.part.Part``. journal: the run's journal
    (recorded state every leaf checks first). variant: the variant name. settings: free-form
    variant settings (from the tree file) that several leaves share.
    """

    clock: Clock
    cell: Any = None
    part: Any = None
    journal: Any = None
    variant: str = ""
    settings: dict[str, Any] = field(default_factory=dict)

    def require_cell(self) -> Any:
        if self.cell is None:
            raise RuntimeError("this tree needs a cell (devices); none was given")
        return self.cell
