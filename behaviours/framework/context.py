"""What a behaviour gets at construction: one context object instead of globals.

Behaviours store the context in ``__init__`` and touch devices only in ``setup``/``initialise``/
``update``/``terminate``, so a tree can be built (for ``screwdrive show``) without a cell.
"""

from __future__ import annotations

import concurrent.futures
from collections.abc import Callable
from dataclasses import dataclass, field

from screwdrive.behaviours.framework.record import CycleRecord, MemoryRecord
from screwdrive.devices.cell import Cell
from screwdrive.devices.clock import Clock
from screwdrive.devices.probe import TruthProbe
from screwdrive.perception.part import Part


@dataclass
class Context:
    """Everything a behaviour may use.

    clock: the run's one clock. cell: the devices, or None when only building the tree. part: the
    variant's part. record: the cycle's recorded state, which every leaf checks first and writes
    before it reports (the executive's journal on a run; in memory otherwise). variant: the variant
    name. settings: the tree's parameters, which several leaves share (``method``: the perception
    method, paper or default). tick_source: the number of the tick being run. executor: where
    perception runs on wall-clock runs (None: inline). operator_ack: whether an operator
    acknowledged since a time (the twin's scenario, or a person on a real cell). probe: the twin's
    truth; None on a real cell.
    """

    clock: Clock
    cell: Cell | None = None
    part: Part | None = None
    record: CycleRecord = field(default_factory=MemoryRecord)
    variant: str = ""
    settings: dict[str, object] = field(default_factory=dict)
    tick_source: Callable[[], int] = field(default=lambda: 0, repr=False)
    executor: concurrent.futures.Executor | None = None
    operator_ack: Callable[[float], bool] = field(default=lambda since: False, repr=False)
    """Has an operator acknowledged (a stop) at or after clock time ``since``?"""
    probe: TruthProbe | None = None

    def tick(self) -> int:
        """The number of the tick being run (for safety figures: ticks from stop to halt)."""
        return self.tick_source()

    def require_cell(self) -> Cell:
        """The cell, for a behaviour that is running (a tree is built without one for ``show``)."""
        if self.cell is None:
            raise RuntimeError("this tree needs a cell (devices); none was given")
        return self.cell

    def require_part(self) -> Part:
        """The variant's part, for a behaviour that needs its geometry or label while running."""
        if self.part is None:
            raise RuntimeError("this tree needs a part; the variant names none")
        return self.part
