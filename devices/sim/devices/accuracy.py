"""The arm's absolute accuracy: a smooth, seeded offset field over the commanded flange pose.

A UR5e repeats a pose to +-0.03 mm but reaches a *computed* pose less well: joint offsets, link
lengths and elasticity that its kinematic model does not capture give an error that depends on
where the arm is and how it is turned, and that is the same every time it goes there. The twin
models that as a sum of random Fourier features (a stationary Gaussian-process sample) over the
flange position and rotation vector, one independent sum per axis, scaled to the profile's per-axis
RMS. It is drawn from the cell's seed (the robot's property, like its calibration residual).

The cell's calibrations (paper 4.3.2: the camera and TCP transforms from points viewed with the
camera and touched with the tool at the workstation) absorb the field where they were taken. So
the twin applies it *relative to the nearest calibration pose of the same orientation*: viewing
(the flange where the home pose holds it, the camera above the part) or touching (the flange that
puts the tool tip on the part's nominal centre). What is left is how the error changes over the
part's extent and between dockings, not its absolute size; that a pose belongs to the family of
the nearer reference is the twin's simplification.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from screwdrive.devices.sim.noise import ArmAccuracy

_FEATURES = 16  # enough for a smooth, non-periodic-looking field; each adds one sine per axis


@dataclass(frozen=True)
class PoseErrorField:
    """offset(T) = the attained-minus-commanded translation (m) and rotation vector (rad) at T."""

    omega_p: np.ndarray  # (6, K, 3) spatial frequencies over the position (1/m)
    omega_r: np.ndarray  # (6, K, 3) over the rotation vector (1/rad)
    phase: np.ndarray  # (6, K)
    scale: np.ndarray  # (6,) amplitude per output axis: 3 translations (m), 3 rotations (rad)
    # calibration references (point m, tool offset m in the flange): the flange at point - R @ offset
    refs: tuple[tuple[np.ndarray, np.ndarray], ...]
    # The orientation the field's rotation input is measured from. A rotation vector jumps from
    # +pi to -pi across half a turn, and a tool-down flange sits right there (a half turn about the
    # base's x): measured from the arm's own working orientation, the input stays continuous over
    # every pose the arm takes, as a real arm's kinematic error is.
    R_ref: np.ndarray = field(default_factory=lambda: np.eye(3))

    @classmethod
    def draw(cls, model: ArmAccuracy, rng: np.random.Generator,
             refs: tuple[tuple[np.ndarray, np.ndarray], ...], R_ref: np.ndarray | None = None) -> PoseErrorField:
        k = _FEATURES
        omega_p = rng.normal(0.0, 1.0 / model.correlation_m.value, (6, k, 3))
        omega_r = rng.normal(0.0, 1.0 / model.correlation_rad.value, (6, k, 3))
        phase = rng.uniform(0.0, 2.0 * math.pi, (6, k))
        # a sum of K sines with amplitude sqrt(2/K) has unit RMS over random poses
        amp = math.sqrt(2.0 / k)
        scale = amp * np.r_[np.full(3, model.rms_mm.value / 1000.0), np.full(3, math.radians(model.rms_deg.value))]
        return cls(omega_p, omega_r, phase, scale,
                   tuple((np.asarray(p, float).copy(), np.asarray(o, float).copy()) for p, o in refs),
                   np.eye(3) if R_ref is None else np.asarray(R_ref, float).copy())

    def _raw(self, p: np.ndarray, r: np.ndarray) -> np.ndarray:
        arg = self.omega_p @ p + self.omega_r @ r + self.phase  # (6, K)
        return self.scale * np.sin(arg).sum(axis=1)

    def offset(self, T: np.ndarray) -> np.ndarray:
        """(dx, dy, dz m, rx, ry, rz rad) in the base frame at the commanded pose T."""
        R = T[:3, :3]
        r = Rotation.from_matrix(self.R_ref.T @ R).as_rotvec()
        p = T[:3, 3]
        if not self.refs:
            return self._raw(p, r)
        ref = min((point - R @ off for point, off in self.refs), key=lambda q: float(np.linalg.norm(q - p)))
        return self._raw(p, r) - self._raw(ref, r)

    def remove(self, T: np.ndarray) -> np.ndarray:
        """The pose the controller reports when the arm is at T: its kinematic model does not know
        its own error (the field is smooth, so its offset at T is the offset at the commanded pose)."""
        d = self.offset(T)
        out = np.asarray(T, float).copy()
        out[:3, :3] = Rotation.from_rotvec(-d[3:]).as_matrix() @ out[:3, :3]
        out[:3, 3] = out[:3, 3] - d[:3]
        return out

    def apply(self, T: np.ndarray) -> np.ndarray:
        """The pose the arm reaches when commanded T (before its repeatability noise)."""
        d = self.offset(T)
        out = np.asarray(T, float).copy()
        out[:3, :3] = Rotation.from_rotvec(d[3:]).as_matrix() @ out[:3, :3]
        out[:3, 3] = out[:3, 3] + d[:3]
        return out
