"""What a behaviour gets at construction: one context object instead of globals.

Behaviours store the context in ``__init__`` and touch devices only in ``setup``/``initialise``/
``update``/``terminate``, so a tree can be built (for ``screwdrive show``) without a cell.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from screwdrive.devices.clock import Clock


@dataclass
class Context:
    """Everything a behaviour may use.

    clock: the run's one clock. cell: the devices (``screwdrive.devices.cell.Cell``) or None when only
    building the tree. part: the variant's ``screwdrive.perception.part.Part``. journal: the run's journal
    (recorded state every leaf checks first). variant: the variant name. settings: the tree's
    parameters, which several leaves share (``method``: the perception method, paper or default).
    tick_source: the number of the tick being run. executor: where perception runs on wall-clock
    runs. operator_ack: whether an operator acknowledged since a time (the twin's scenario, or a
    person on a real cell).
    """

    clock: Clock
    cell: Any = None
    part: Any = None
    journal: Any = None
    variant: str = ""
    settings: dict[str, Any] = field(default_factory=dict)
    tick_source: Callable[[], int] = field(default=lambda: 0, repr=False)
    executor: Any = None  # concurrent.futures executor for perception on wall-clock runs; None: inline
    operator_ack: Callable[[float], bool] = field(default=lambda since: False, repr=False)
    """Has an operator acknowledged (a stop) at or after clock time ``since``?"""

    def tick(self) -> int:
        """The number of the tick being run (for safety figures: ticks from stop to halt)."""
        return self.tick_source()

    def require_cell(self) -> Any:
        if self.cell is None:
            raise RuntimeError("this tree needs a cell (devices); none was given")
        return self.cell
