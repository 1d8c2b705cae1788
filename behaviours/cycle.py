"""The end of a cycle: park the arm, optionally leave the station, and give the verdict."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.framework.device_job import DeviceJob, Step
from screwdrive.behaviours.framework.registry import NodeParams, register
from screwdrive.spec.schema import Positive


@register("finish", reads=(keys.HOLE_RESULTS, keys.HOLE_PLAN), category="cycle")
class Finish(DeviceJob["Finish.Params"]):
    """Parks the arm at the cell's home joints, undocks if asked, and succeeds only when every
    hole to screw (for_each_hole's /holes/plan, else every hole of the part) is OK in the cycle's
    record (otherwise FAILURE naming the holes that are not). Parking is skipped when the arm is
    already home.

    Blackboard: reads /holes/results (declared for the tracer; the verdict is the record's),
    /holes/plan."""

    class Params(NodeParams):
        park: bool = True
        undock: bool = False
        speed: Positive = 1.05
        acceleration: Positive = 1.4

    def steps(self) -> list[Step]:
        cell = self.ctx.require_cell()
        out: list[Step] = []
        home = cell.geometry.home_q if cell.geometry is not None else None
        if home is not None:  # a cell without geometry has no home to park at
            away = np.max(np.abs(np.asarray(cell.arm.joints()) - np.asarray(home))) > 1e-3
            if self.params.park and away:
                out.append(lambda: cell.arm.move_j(home, self.params.speed, self.params.acceleration))
        if self.params.undock and cell.base.state().docked_marker:
            out.append(cell.base.undock)
        return out

    def finished(self, state) -> Status:
        return self._verdict()

    def nothing_to_do(self) -> Status:
        return self._verdict()

    def _verdict(self) -> Status:
        if self.bb.exists(keys.HOLE_PLAN):
            holes = list(self.bb.get(keys.HOLE_PLAN))
        else:
            holes = self.ctx.part.hole_ids if self.ctx.part is not None else []
        statuses = {h: self.ctx.record.hole_status(h) for h in holes}
        bad = {h: s or "not done" for h, s in statuses.items() if s != "ok"}
        if bad:
            self.feedback_message = "holes not OK: " + ", ".join(f"{h} ({s})" for h, s in bad.items())
            return Status.FAILURE
        self.feedback_message = f"all {len(holes)} holes OK"
        return Status.SUCCESS
