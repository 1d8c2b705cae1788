"""The simulated Raspberry Pi workstation: its two cameras, the LED panels, the gripper sensor, and
the operator's acknowledgements the scenario schedules."""

from __future__ import annotations

from screwdrive.devices.interfaces import DeviceError, Job, JobState, failed_job
from screwdrive.devices.sim.devices.cameras import SimStationCamera
from screwdrive.devices.sim.devices.job import LINK_DOWN, SimJob
from screwdrive.devices.sim.world import INF, SimWorld


class SimWorkstation:
    """The Raspberry Pi workstation: two cameras, LED panels, the pneumatic gripper's sensor."""

    name = "workstation"

    def __init__(self, world: SimWorld):
        self.world = world
        self._lights: list[tuple[float, bool]] = [(-INF, True)]  # (time it takes effect, on)
        self.cameras: dict[str, SimStationCamera] = {
            n: SimStationCamera(world, n, self) for n in sorted(world.geometry.T_WS_C)}

    def _lights_at(self, t: float) -> bool:
        return [on for tt, on in self._lights if tt <= t][-1]

    def set_lights(self, on: bool) -> Job:
        t0 = self.world.clock.now()
        if self.world.dropped(self.name, t0):
            return failed_job(self.name, LINK_DOWN, "workstation not answering")
        T = self.world.profile.workstation.lights_s.value * self.world.slow_factor(self.name, t0)
        self._lights.append((t0 + T, bool(on)))

        def evaluate(now: float) -> JobState:
            if now - t0 >= T:
                return JobState("succeeded", 1.0, f"{self.name}: lights {'on' if on else 'off'}")
            return JobState("running", (now - t0) / T, f"{self.name}: switching lights")

        return SimJob(self.world, self.name, evaluate)

    def lights_on(self) -> bool:
        t = self.world.clock.now()
        if self.world.dropped(self.name, t):
            raise DeviceError(self.name, LINK_DOWN, "workstation not answering")
        return self._lights_at(t)

    def gripper_closed(self) -> bool:
        if self.world.dropped(self.name, self.world.clock.now()):
            raise DeviceError(self.name, LINK_DOWN, "workstation not answering")
        return True

    def operator_acknowledged(self, since: float) -> bool:
        """Has the operator pressed acknowledge at a time in [since, now]? On the twin the presses are
        the scenario's ``operator_ack`` events; a real station's link answers the same question."""
        now = self.world.clock.now()
        return any(since <= t <= now for t in self.world.ack_times())

    def operator_acked(self) -> bool:
        """Has the operator acknowledged since the latest stop began (an early ack counts when no
        stop has happened yet)?"""
        return self.world.operator_acked(self.world.clock.now())
