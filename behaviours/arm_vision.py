"""The arm camera (paper 4.2.2): align to the part's plane, image it, find and register the holes.

The result is one screwdriver-tip target per CAD hole in the arm base frame (/holes/targets).
With the ``default`` method the registered holes give the part plane's full pose by PnP with the
camera intrinsics, so residual tilt and height are corrected; with ``paper`` the holes are mm
offsets from the image centre (eqs. 8-9) at the aligned stand-off, as the paper assumes.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.frames import (
    camera_view_pose,
    flange_for,
    hole_target_from_image_mm,
    hole_target_from_plane,
    normal_tilt_deg,
    part_in_ws,
    planar,
    pose_distance,
    pre_corrected,
    tilt_and_yaw,
    turned_to_flange,
    ws_in_base_docked,
)
from screwdrive.behaviours.framework.compute import start_compute
from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.device_job import DeviceJob, Step
from screwdrive.behaviours.framework.registry import NodeParams, NoParams, register
from screwdrive.behaviours.results import StationCheck
from screwdrive.behaviours.station import resolve_method
from screwdrive.devices.interfaces import DeviceError
from screwdrive.perception.geometry import compose, invert
from screwdrive.perception.holes import HoleDetections, detect_holes
from screwdrive.perception.part import Hole
from screwdrive.perception.registration import register_holes
from screwdrive.spec.schema import Positive


def _have_targets(bb) -> bool:
    """Once this cycle's hole targets exist, every arm-vision step is done."""
    return bb.exists(keys.HOLE_TARGETS)


def nominal_part_in_ws(ctx: Context, station) -> np.ndarray:
    """T_WS_P from the station estimate, at the gripper's nominal x, y and yaw."""
    seat = ctx.require_cell().calibration.T_WS_P_nominal(ctx.require_part())
    x, y = seat[0, 3] * 1000.0, seat[1, 3] * 1000.0
    return part_in_ws(station.roll_deg, station.pitch_deg, station.height_mm, (x, y))


#: A recorded registration is reused only while the base stands where it stood then.
SAME_BASE_POSE_M, SAME_BASE_POSE_RAD = 2e-3, np.radians(0.1)


def restore_registration(ctx: Context, bb) -> bool:
    """Put this cycle's recorded hole targets back on the blackboard when the base is still docked
    where it was when the part was imaged (a resumed cycle: the part is clamped, nothing moved).
    Re-imaging would not do: holes that hold screws no longer look like holes."""
    if _have_targets(bb):
        return False
    recorded = ctx.record.registration()
    if recorded is None:
        return False
    targets, base_pose, marker = recorded
    base = ctx.require_cell().base
    try:
        state, now = base.state(), base.pose()
    except DeviceError:
        return False
    dt, dr = pose_distance(base_pose, now)
    if state.docked_marker != marker or dt > SAME_BASE_POSE_M or dr > SAME_BASE_POSE_RAD:
        return False
    bb.set(keys.HOLE_TARGETS, targets)
    return True


@register("align_arm", reads=(keys.STATION_POSE,), writes=(keys.ARM_VIEW_POSE, keys.HOLE_TARGETS), category="arm")
class AlignArm(DeviceJob["AlignArm.Params"]):
    """Moves the arm camera so its axis is normal to the part's plane (roll, pitch from the station
    cameras), ``standoff_m`` above the screwing surface at the estimated height (paper 4.1). The
    workstation frame comes from the cell's taught T_B_WS. Already done when the hole targets of
    this cycle exist — on the blackboard, or in the cycle's record while the base is still docked where
    the part was imaged (a resumed cycle) — or the flange is at the view pose."""

    class Params(NodeParams):
        standoff_m: Positive | None = None  # None: the cell's camera_standoff_m
        speed: Positive = 0.25
        acceleration: Positive = 1.2

    def steps(self) -> list[Step]:
        if _have_targets(self.bb) or restore_registration(self.ctx, self.bb):
            return []
        cell = self.ctx.require_cell()
        cal, arm = cell.calibration, cell.arm
        standoff = self.params.standoff_m or cal.camera_standoff_m
        T_WS_P = nominal_part_in_ws(self.ctx, self.bb.get(keys.STATION_POSE))
        T_WS_C = camera_view_pose(T_WS_P, standoff, self.ctx.require_part().screw_surface_z_mm / 1000.0)
        T_B_F = flange_for(compose(cal.T_B_WS.T, T_WS_C), cal.T_F_C.T)
        self.bb.set(keys.ARM_VIEW_POSE, T_B_F)
        dt, dr = pose_distance(arm.flange_pose(), T_B_F)
        if dt < 2e-4 and dr < 2e-3:
            return []
        return [lambda: arm.move_l(T_B_F, self.params.speed, self.params.acceleration)]


@register("capture_arm_image", reads=(keys.HOLE_TARGETS,), writes=(keys.ARM_FRAME,), category="arm")
class CaptureArmImage(DeviceJob[NoParams]):
    """Takes one arm-camera image once the arm is still. Each run takes a new image (a retry
    re-images); already done when this cycle's hole targets exist."""

    def steps(self) -> list[Step]:
        if _have_targets(self.bb):
            return []
        return [self.ctx.require_cell().arm_camera.capture]

    def finished(self, state) -> Status:
        frame = state.result
        self.bb.set(keys.ARM_FRAME, frame)
        self.feedback_message = f"image {frame.seq} from {frame.camera}"
        return Status.SUCCESS


def expected_radius_px(ctx: Context, standoff_m: float) -> float:
    """The holes' bore radius in pixels at the view stand-off (the search range for detection)."""
    fx = ctx.require_cell().calibration.arm_camera.fx
    return min(_bore_mm(h) for h in ctx.require_part().holes) / 2.0 / 1000.0 * fx / standoff_m


def _bore_mm(hole: Hole) -> float:
    """A hole's bore diameter; the part file may leave it out, but loading the part fills it in."""
    assert hole.diameter_mm is not None  # Hole.__post_init__ fills in the ISO 273 clearance
    return hole.diameter_mm


@register("detect_holes", reads=(keys.ARM_FRAME, keys.HOLE_TARGETS), writes=(keys.HOLE_DETECTIONS,), category="arm")
class DetectHoles(DeviceJob["DetectHoles.Params"]):
    """Finds the circular holes in the arm image (paper: binarise, blur, Hough; default: Hough
    candidates refined to sub-pixel centres). Fails when none is found."""

    class Params(NodeParams):
        method: Literal["auto", "paper", "default"] = "auto"

    def steps(self) -> list[Step]:
        if _have_targets(self.bb):
            return []
        frame = self.bb.get(keys.ARM_FRAME)
        method = resolve_method(self.params.method, self.ctx)
        radius = expected_radius_px(self.ctx, self.ctx.require_cell().calibration.camera_standoff_m)
        return [lambda: start_compute(self.ctx, "hole detection", detect_holes, frame.image, self.ctx.part, method,
                                      frame.intrinsics, radius)]

    def finished(self, state) -> Status:
        detections: HoleDetections = state.result
        self.bb.set(keys.HOLE_DETECTIONS, detections)
        if len(detections.holes) == 0:
            self.feedback_message = f"no holes found ({detections.message or detections.method})"
            return Status.FAILURE
        self.feedback_message = f"{len(detections.holes)} holes found ({detections.method})"
        return Status.SUCCESS


@register("register_holes", reads=(keys.HOLE_DETECTIONS, keys.ARM_FRAME, keys.STATION_POSE),
          writes=(keys.HOLE_REGISTRATION, keys.HOLE_TARGETS, keys.STATION_CHECK), category="arm")
class RegisterHoles(DeviceJob["RegisterHoles.Params"]):
    """Registers the CAD hole pattern to the detections and computes each hole's screwdriver-tip
    target in the arm base frame. The expected in-image rotation (from the taught workstation pose)
    breaks the pattern's symmetry. Fails on an ``ambiguous`` or ``failed`` registration, or (with
    ``require_all_visible``) when a hole still to be screwed was not itself detected — a hole
    hidden by glare is re-imaged rather than guessed — or (default method only) when the
    residual exceeds ``max_rms_px``. Each target is turned about the tool axis by ``tool_turn``
    (default ``view``: the flange keeps its imaging orientation), then moved back by the arm's own
    error there when the cell has an accuracy map touched at that orientation
    (``calibration.accuracy_map``, ``calibrate touchup``). With a plane pose it also checks
    the station's tilt against the registered plane (``/station/check``: the tilt refined by the
    registered yaw, and whether the two agree within ``station_check_deg``; a disagreement is
    reported, not a failure: the targets come from the arm's own view)."""

    class Params(NodeParams):
        method: Literal["auto", "paper", "default"] = "auto"
        require_all_visible: bool = True
        max_rms_px: Positive = 3.0
        # How the tool is turned about its axis at each hole. `view` (default): the flange keeps
        # the orientation it had while imaging, so what a camera/TCP calibration cannot separate
        # (the two mounts' translation residuals) cancels at the tip; the bit is round, so the
        # turn does not matter to the screw. `part`: the tool's x along the part's x.
        tool_turn: Literal["view", "part"] = "view"
        # The station tilt is checked against the registered plane: beyond this on either axis it
        # is reported as wrong. The two differ by the floor's slope under the docked platform
        # (up to 0.23 deg on a DIN 18202 finished floor) besides both estimates' errors, so the
        # check catches a station estimate gone wrong (an edge on the jaws: degrees), not 0.03 deg.
        station_check_deg: Positive = 0.5

    def steps(self) -> list[Step]:
        if _have_targets(self.bb):
            return []
        cell = self.ctx.require_cell()
        cal = cell.calibration
        frame = self.bb.get(keys.ARM_FRAME)
        T_B_C = compose(cell.arm.flange_pose(), cal.T_F_C.T)  # where the camera was: the arm is still
        T_C_P_prior = compose(invert(T_B_C), cal.T_B_WS.T, nominal_part_in_ws(self.ctx, self.bb.get(keys.STATION_POSE)))
        x_axis = T_C_P_prior[:3, 0]
        expected_rotation = float(np.degrees(np.arctan2(-x_axis[1], x_axis[0])))  # CCW as seen in the image
        method = resolve_method(self.params.method, self.ctx)
        detections = self.bb.get(keys.HOLE_DETECTIONS)

        def work():
            reg = register_holes(detections, self.ctx.part, method, expected_rotation, frame.intrinsics, T_C_P_prior)
            return reg, T_B_C, T_C_P_prior

        return [lambda: start_compute(self.ctx, "hole registration", work)]

    def finished(self, state) -> Status:
        reg, T_B_C, T_C_P_prior = state.result
        self.bb.set(keys.HOLE_REGISTRATION, reg)
        if reg.status != "ok":
            self.feedback_message = f"registration {reg.status}: {reg.message}"
            return Status.FAILURE
        # The paper's pipeline has no residual check; it runs without one so that its accuracy
        # can be measured as the paper ran it.
        if reg.method != "paper" and reg.rms_px > self.params.max_rms_px:
            self.feedback_message = f"registration residual {reg.rms_px:.2f} px > {self.params.max_rms_px} px"
            return Status.FAILURE
        # Holes still to screw must be seen. Not those with a verdict, nor one whose tightening was
        # interrupted: it may hold a screw now (a screw head is not a hole), and `screw` re-checks it.
        record = self.ctx.record
        part = self.ctx.require_part()
        todo = [h for h in part.hole_ids
                if record.hole_status(h) is None and record.open_attempt(h) is None]
        unseen = [h for h in todo if h not in reg.matches]
        if self.params.require_all_visible and unseen:
            self.feedback_message = f"hole(s) {', '.join(unseen)} not seen in the image; re-imaging"
            return Status.FAILURE
        targets = {}
        for i, hole_id in enumerate(reg.hole_ids):
            hole = part.hole(hole_id)
            if reg.plane_pose is not None:
                targets[hole_id] = hole_target_from_plane(T_B_C, reg.plane_pose.T_C_P, hole.position_m)
            elif reg.holes_mm is not None:
                # Paper: the camera is taken as normal to the plane at the aligned stand-off above
                # the screwing surface (its depth), which is what eqs. 8-9 assume.
                depth = self._paper_depth(T_C_P_prior, hole)
                targets[hole_id] = hole_target_from_image_mm(T_B_C, reg.holes_mm[i], depth)
            else:
                self.feedback_message = "registration gave neither a plane pose nor mm positions"
                return Status.FAILURE
        if self.params.tool_turn == "view":
            R_B_F = compose(T_B_C, invert(self.ctx.require_cell().calibration.T_F_C.T))[:3, :3]
            T_F_TCP = self.ctx.require_cell().calibration.T_F_TCP.T
            targets = {h: turned_to_flange(T, R_B_F, T_F_TCP) for h, T in targets.items()}
        # the arm's own error where it screws, touched at that orientation (`calibrate touchup`);
        # touched at another orientation it says nothing about this one
        acc = self.ctx.require_cell().calibration.accuracy_map
        if acc is not None and acc.tool_turn == self.params.tool_turn:
            targets = {h: pre_corrected(T, acc.error_m(T[:3, 3])) for h, T in targets.items()}
        self.bb.set(keys.HOLE_TARGETS, targets)
        check = None
        if reg.plane_pose is not None and self.bb.exists(keys.STATION_POSE):
            check = self._station_check(T_B_C, reg.plane_pose.T_C_P)
            self.bb.set(keys.STATION_CHECK, check)
        base = self.ctx.require_cell().base
        self.ctx.record.save_registration(targets, base.pose(), base.state().docked_marker or "", reg.method)
        self.feedback_message = (f"{len(reg.matches)} of {len(reg.hole_ids)} holes matched, rms {reg.rms_px:.2f} px"
                                 f" ({reg.method})")
        if check is not None and not check.ok:
            self.feedback_message += (f"; WARNING: the station tilt disagrees with the arm's view by "
                                      f"{check.disagreement_deg[0]:+.2f}° / {check.disagreement_deg[1]:+.2f}° "
                                      f"(roll / pitch, bound {check.bound_deg}°)")
        return Status.SUCCESS

    def _station_check(self, T_B_C: np.ndarray, T_C_P: np.ndarray) -> StationCheck:
        cell = self.ctx.require_cell()
        cal = cell.calibration
        station = self.bb.get(keys.STATION_POSE)
        T_B_WS = cal.T_B_WS.T
        if cell.geometry is not None:  # where the base says it docked, in the plane
            T_B_WS = ws_in_base_docked(T_B_WS, cell.geometry.T_M_B.T, planar(*cell.markers[cal.marker].dock_pose),
                                       cell.base.pose())
        roll_a, pitch_a, yaw_ws = tilt_and_yaw(compose(invert(T_B_WS), T_B_C, T_C_P))
        yaw = yaw_ws - tilt_and_yaw(cal.T_WS_P_nominal(self.ctx.require_part()))[2]
        k = {spec.measures: spec.yaw_coupling for spec in cal.stations.values()}
        refined = (station.roll_deg + k.get("roll", 0.0) * yaw, station.pitch_deg + k.get("pitch", 0.0) * yaw)
        dis = (refined[0] - roll_a, refined[1] - pitch_a)
        bound = self.params.station_check_deg
        return StationCheck((station.roll_deg, station.pitch_deg), refined, (roll_a, pitch_a), yaw, dis, bound,
                            bool(abs(dis[0]) <= bound and abs(dis[1]) <= bound),
                            normal_tilt_deg(*refined, yaw_ws))

    @staticmethod
    def _paper_depth(T_C_P_prior: np.ndarray, hole) -> float:
        """Depth of a hole's surface point along the camera axis under the paper's assumption
        (camera normal to the plane): the prior's depth of the part origin, less the hole's z."""
        return float(T_C_P_prior[2, 3] - hole.z_mm / 1000.0)
