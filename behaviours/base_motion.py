"""Mobile base leaves: drive to the station, dock, undock (paper Fig. 2, first row)."""

from __future__ import annotations

from screwdrive.behaviours.framework.device_job import DeviceJob, Step
from screwdrive.behaviours.framework.registry import NodeParams, NoParams, register


@register("navigate", category="base")
class Navigate(DeviceJob["Navigate.Params"]):
    """Drives the base to a named map goal. Already done when the base reports it is at that goal
    or docked (docking happens at the goal)."""

    class Params(NodeParams):
        goal: str

    def steps(self) -> list[Step]:
        base = self.ctx.require_cell().base
        state = base.state()
        if state.at_goal == self.params.goal or state.docked_marker:
            return []
        return [lambda: base.navigate(self.params.goal)]


@register("dock", category="base")
class Dock(DeviceJob["Dock.Params"]):
    """Docks the base to the station's marker. Already done when docked to that marker."""

    class Params(NodeParams):
        marker: str

    def steps(self) -> list[Step]:
        base = self.ctx.require_cell().base
        if base.state().docked_marker == self.params.marker:
            return []
        return [lambda: base.dock(self.params.marker)]


@register("undock", category="base")
class Undock(DeviceJob[NoParams]):
    """Leaves the docking marker. Already done when not docked."""

    def steps(self) -> list[Step]:
        base = self.ctx.require_cell().base
        return [base.undock] if base.state().docked_marker else []
