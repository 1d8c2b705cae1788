"""Synthetic camera images of the part, with their ground truth.

Two views, both pinhole projections of the CAD part (``screwdrive.perception.part``) through a true pose:

- the arm camera (Basler ace 2 class, 2448x2048, grey) looking down at the screwing surface
  under a ring light: bright machined metal, dark bores with a lighter chamfer ring, screw heads
  where a screw is in, optional glare that washes a hole out and extra hole-like blobs;
- the station side cameras (C922 class, 1920x1080, BGR) looking horizontally at the part in the
  gripper: the top edge tilts with roll (c1) or pitch (c2), over a cluttered, unevenly lit
  background.

Anti-aliasing is analytic: every shape's coverage of a pixel comes from the signed distance of
the pixel centre to the shape's true boundary (``clip(0.5 + d, 0, 1)``), so a shape's rendered
centroid equals its true centroid; the holes are computed in the part plane through the exact
inverse homography, so an inclined view gets the exact perspective ellipse. Only small regions
are rendered at full cost (hole ROIs, the part's box); whole-frame work is a handful of vectorised
passes, which keeps a frame under ~100 ms on one core.

The truth returned next to each image (hole centres in pixels, the true top edge, masks) is for
tests and metrics; perception never sees it. The renderer assumes an undistorted pinhole
(``intrinsics.dist`` all zero): the twin's cameras are ideal, a real camera's distortion is the
perception side's business.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np
from scipy.special import ndtri

from screwdrive.perception.geometry import CameraIntrinsics, make_pose, transform_points
from screwdrive.perception.part import Hole, Part

# ---------------------------------------------------------------------------------------------
# Options and truth


@dataclass(frozen=True)
class ArmLook:
    """Grey levels (8-bit DN before lighting) of the ring-lit scene."""

    metal: float = 200.0  # flat machined aluminium, specular towards the coaxial ring light
    chamfer: float = 95.0  # 45-degree chamfer reflects the ring light away from the lens
    bore: float = 22.0  # the bore is a dark well
    background: float = 45.0  # gripper jaws and table, out of the ring light's cone
    recess_wall: float = 70.0
    recess_floor: float = 178.0  # ~(Z / (Z + 15 mm))^2 of the top face: farther from the light
    screw_head: float = 215.0
    screw_socket: float = 30.0
    texture_dn: float = 6.0  # low-frequency milling / anodising variation, +- DN


@dataclass(frozen=True)
class ArmRenderOptions:
    """How an arm image is made. Noise model: sigma^2 = read^2 + I / (electrons per DN)."""

    blur_sigma_px: float = 0.8
    noise: bool = True
    read_noise_dn: float = 0.06
    electrons_per_dn: float | None = 41.0
    vignetting: float = 0.25  # relative fall-off of ring light x lens at the image corner
    glare_holes: tuple[str, ...] = ()
    glare_strength: float = 1.6
    extra_blobs_mm: tuple[tuple[float, float], ...] = ()  # part-frame (x, y) on the screw surface
    extra_blob_diameter_mm: float | None = None  # None: like the part's first hole
    screwed_holes: tuple[str, ...] = ()
    jpeg_quality: int | None = None
    color: bool = False
    texture: bool = True
    look: ArmLook = field(default_factory=ArmLook)


@dataclass(frozen=True)
class ArmTruth:
    """Ground truth of an arm image. ``hole_centres_px`` are the projected 3D hole centres;
    ``hole_ellipse_centres_px`` the centres of the projected bore ellipses (they differ by the
    perspective bias, ~f r^2 sin t cos t / Z^2 px at tilt t)."""

    hole_centres_px: dict[str, tuple[float, float]]
    hole_radii_px: dict[str, float]
    visible: dict[str, bool]
    part_mask: np.ndarray
    T_C_P: np.ndarray
    hole_ellipse_centres_px: dict[str, tuple[float, float]] = field(default_factory=dict)
    screwed: dict[str, bool] = field(default_factory=dict)
    extra_blobs_px: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class ArmRender:
    image: np.ndarray
    truth: ArmTruth


@dataclass(frozen=True)
class StationRenderOptions:
    """How a station side image is made (a webcam: more noise, MJPEG compression)."""

    blur_sigma_px: float = 1.0
    noise: bool = True
    noise_sigma_dn: float = 2.5
    vignetting: float = 0.3
    light_gradient: float = 0.35  # peak-to-peak relative variation of the LED panel light
    clutter: bool = True
    jpeg_quality: int | None = 90
    T_C_G: np.ndarray | None = None  # gripper jaws' top centre (WS-fixed) in the camera frame
    gripper_size_mm: tuple[float, float, float] | None = None  # x, y, z of the jaw block; None: from the part
    part_bgr: tuple[float, float, float] = (178.0, 174.0, 170.0)  # bead-blasted aluminium
    light_level: float = 1.0  # the LED panels off: ~0.45 (room light only)


@dataclass(frozen=True)
class StationTruth:
    """Ground truth of a station image: mask and box of the visible part, the true top edge."""

    mask: np.ndarray
    box: tuple[int, int, int, int]
    edge_px: tuple[tuple[float, float], tuple[float, float]]
    tilt_deg: float
    edge_y_px: float
    T_C_P: np.ndarray


@dataclass(frozen=True)
class StationRender:
    image: np.ndarray
    truth: StationTruth


# ---------------------------------------------------------------------------------------------
# Shared helpers


@lru_cache(maxsize=8)
def _radial_falloff(width: int, height: int, strength: float) -> np.ndarray:
    """1 - strength * (r / r_corner)^2, read-only; cached because it depends on the size only."""
    u = (np.arange(width, dtype=np.float32) - (width - 1) / 2) / ((width - 1) / 2)
    v = (np.arange(height, dtype=np.float32) - (height - 1) / 2) / ((height - 1) / 2)
    r2 = (v[:, None] ** 2 + u[None, :] ** 2) / 2.0
    out = (1.0 - strength * r2).astype(np.float32)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=1)
def _gauss_lut() -> np.ndarray:
    """256 equal-probability quantiles of N(0, 1), rescaled to unit variance.

    Drawing noise as a table look-up of random bytes is ~10x faster than a normal generator and
    its distribution is Gaussian to within the 256-level quantisation (tails cut at 2.9 sigma).
    """
    q = ndtri((np.arange(256) + 0.5) / 256.0)
    q = q / q.std()
    out = q.astype(np.float32).reshape(1, 256)
    out.setflags(write=False)
    return out


def _unit_noise(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    raw = np.frombuffer(rng.bytes(shape[0] * shape[1]), dtype=np.uint8).reshape(shape)
    return cv2.LUT(raw, _gauss_lut())


def _low_freq(rng: np.random.Generator, shape: tuple[int, int], cells: tuple[int, int]) -> np.ndarray:
    """Smooth random field in [-1, 1]: a coarse grid of uniforms, bicubically upsampled."""
    coarse = rng.uniform(-1.0, 1.0, size=cells).astype(np.float32)
    # two stages: cubic to a small image (smooth), then linear to full size (cheap)
    mid = cv2.resize(coarse, (max(shape[1] // 16, 2), max(shape[0] // 16, 2)), interpolation=cv2.INTER_CUBIC)
    return cv2.resize(mid, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


def _check_pinhole(intrinsics: CameraIntrinsics) -> None:
    if any(intrinsics.dist):
        raise ValueError("the renderer models an undistorted pinhole; pass intrinsics with dist all zero")


def _project(intrinsics: CameraIntrinsics, T_C_X: np.ndarray, pts_m: np.ndarray) -> np.ndarray:
    pc = transform_points(T_C_X, pts_m)
    if np.any(pc[:, 2] <= 1e-6):
        raise ValueError("a rendered point lies behind the camera")
    return intrinsics.project(pc)


@lru_cache(maxsize=8)
def _sigma_lut(read_dn: float, electrons_per_dn: float | None) -> np.ndarray:
    """Noise sigma (DN) per 8-bit signal level: read noise plus photon shot noise."""
    level = np.arange(256, dtype=np.float64)
    var = read_dn ** 2 + (level / electrons_per_dn if electrons_per_dn else 0.0)
    out = np.sqrt(var).astype(np.float32).reshape(1, 256)
    out.setflags(write=False)
    return out


def _finish(img: np.ndarray, rng: np.random.Generator, blur: float, noise: tuple[float, float | None] | None,
            jpeg: int | None) -> np.ndarray:
    """Optics blur, then sensor noise (read, shot), then 8-bit quantisation, then optional JPEG.

    The shot-noise sigma is looked up from the signal quantised to 8 bits: within 0.5 DN of the
    exact signal, and it saves a whole-frame square root.
    """
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise is not None:
        h, w = img.shape[:2]
        flat = img.reshape(h, -1)
        unit = _unit_noise(rng, flat.shape)
        read_dn, e_per_dn = noise
        if e_per_dn:
            level = cv2.convertScaleAbs(flat)  # signal >= 0 here: saturating cast
            unit *= cv2.LUT(level, _sigma_lut(float(read_dn), float(e_per_dn)))
        else:
            unit *= np.float32(read_dn)
        flat += unit
        img = flat.reshape(img.shape)
    out: np.ndarray = np.clip(img, 0, 255, out=img).astype(np.uint8)
    if jpeg is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg)])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        decoded = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
        if decoded is None:
            raise RuntimeError("JPEG decoding failed")
        out = decoded
    return out


def _convex_coverage(poly: np.ndarray, x0: int, y0: int, w: int, h: int) -> np.ndarray:
    """Coverage in [0, 1] of each pixel of the box (x0, y0, w, h) by a convex polygon (Nx2 px).

    Per edge, the signed distance of the pixel centre to the edge line; the coverage is
    clip(0.5 + min distance, 0, 1): exact along straight edges, symmetric, unbiased.
    """
    u = np.arange(x0, x0 + w, dtype=np.float32)[None, :]
    v = np.arange(y0, y0 + h, dtype=np.float32)[:, None]
    p = np.asarray(poly, dtype=np.float64)
    area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    sign = 1.0 if area > 0 else -1.0  # image y points down: make "inside" positive either way
    dmin = np.full((h, w), np.inf, dtype=np.float32)
    for a, b in zip(p, np.roll(p, -1, axis=0), strict=True):
        e = b - a
        n = np.linalg.norm(e)
        if n < 1e-9:
            continue
        nx, ny = sign * e[1] / n, -sign * e[0] / n  # inward normal
        d = (np.float32(-nx) * (u - np.float32(a[0])) + np.float32(-ny) * (v - np.float32(a[1])))
        np.minimum(dmin, d, out=dmin)
    return np.clip(0.5 + dmin, 0.0, 1.0)


def _clip_box(poly: np.ndarray, width: int, height: int, pad: int = 3) -> tuple[int, int, int, int] | None:
    x0 = max(int(np.floor(poly[:, 0].min())) - pad, 0)
    y0 = max(int(np.floor(poly[:, 1].min())) - pad, 0)
    x1 = min(int(np.ceil(poly[:, 0].max())) + pad + 1, width)
    y1 = min(int(np.ceil(poly[:, 1].max())) + pad + 1, height)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1 - x0, y1 - y0


# ---------------------------------------------------------------------------------------------
# Arm view


def _plane_homography(intrinsics: CameraIntrinsics, T_C_P: np.ndarray, z_m: float) -> np.ndarray:
    """H mapping part-plane (x, y, 1) in metres at height z to homogeneous pixels."""
    R, t = T_C_P[:3, :3], T_C_P[:3, 3]
    return intrinsics.K @ np.column_stack([R[:, 0], R[:, 1], R[:, 2] * z_m + t])


def _ellipse_centre(H: np.ndarray, cx: float, cy: float, r: float) -> tuple[float, float]:
    """Centre of the image conic of the circle (cx, cy, r) in a plane with homography H."""
    C = np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [-cx, -cy, cx * cx + cy * cy - r * r]])
    Hi = np.linalg.inv(H)
    Q = Hi.T @ C @ Hi
    c = np.linalg.solve(Q[:2, :2], -Q[:2, 2])
    return float(c[0]), float(c[1])


class _PlaneROI:
    """Pixel centres of an image box mapped into a part plane: (x, y) in mm and mm-per-px."""

    def __init__(self, H: np.ndarray, x0: int, y0: int, w: int, h: int):
        Hi = np.linalg.inv(H)
        u = np.arange(x0, x0 + w, dtype=np.float64)[None, :]
        v = np.arange(y0, y0 + h, dtype=np.float64)[:, None]
        a = Hi[0, 0] * u + Hi[0, 1] * v + Hi[0, 2]
        b = Hi[1, 0] * u + Hi[1, 1] * v + Hi[1, 2]
        c = Hi[2, 0] * u + Hi[2, 1] * v + Hi[2, 2]
        self.x = a / c * 1000.0
        self.y = b / c * 1000.0
        # Jacobian of the inverse homography (mm per px), for the signed distance in pixels
        c2 = c * c
        self.xu = (Hi[0, 0] * c - Hi[2, 0] * a) / c2 * 1000.0
        self.xv = (Hi[0, 1] * c - Hi[2, 1] * a) / c2 * 1000.0
        self.yu = (Hi[1, 0] * c - Hi[2, 0] * b) / c2 * 1000.0
        self.yv = (Hi[1, 1] * c - Hi[2, 1] * b) / c2 * 1000.0

    def disc(self, cx: float, cy: float, radius: float) -> np.ndarray:
        """Coverage of the disc (cx, cy, radius mm) in the plane, per pixel."""
        dx, dy = self.x - cx, self.y - cy
        r = np.hypot(dx, dy)
        rs = np.maximum(r, 1e-9)
        gu = (dx * self.xu + dy * self.yu) / rs
        gv = (dx * self.xv + dy * self.yv) / rs
        g = np.maximum(np.hypot(gu, gv), 1e-9)  # mm per px along the radius
        return np.clip(0.5 + (radius - r) / g, 0.0, 1.0).astype(np.float32)

    def hexagon(self, cx: float, cy: float, across_flats: float, angle: float) -> np.ndarray:
        """Coverage of a regular hexagon (a hex socket) in the plane."""
        scale = np.sqrt(np.abs(self.xu * self.yv - self.xv * self.yu))  # mm per px, isotropic approx
        d = np.full(self.x.shape, -np.inf)
        for k in range(3):
            a = angle + k * np.pi / 3
            d = np.maximum(d, np.abs((self.x - cx) * np.cos(a) + (self.y - cy) * np.sin(a)))
        return np.clip(0.5 + (across_flats / 2 - d) / scale, 0.0, 1.0).astype(np.float32)


def _bore_mm(hole: Hole) -> float:
    """The hole's bore diameter (mm); ``Hole.__post_init__`` fills in the ISO 273 clearance if none was given."""
    if hole.diameter_mm is None:
        raise ValueError(f"hole {hole.id}: no bore diameter (Hole.__post_init__ sets one)")
    return hole.diameter_mm


def _lerp_into(img: np.ndarray, box: tuple[int, int, int, int], cover: np.ndarray,
               value: np.ndarray | np.floating | float) -> None:
    x0, y0, w, h = box
    roi = img[y0:y0 + h, x0:x0 + w]
    roi += cover * (value - roi)


def render_arm_view(part: Part, T_C_P: np.ndarray, intrinsics: CameraIntrinsics, rng: np.random.Generator,
                    options: ArmRenderOptions = ArmRenderOptions()) -> ArmRender:
    """Render the arm camera's view of ``part`` seen through ``T_C_P`` (part -> camera)."""
    _check_pinhole(intrinsics)
    W, H = intrinsics.width, intrinsics.height
    look = options.look
    T_C_P = np.asarray(T_C_P, dtype=float)

    img = _low_freq(rng, (H, W), (6, 7)) if options.texture else np.zeros((H, W), np.float32)
    img *= np.float32(12.0)
    img += np.float32(look.background)

    # Top face: cv2's anti-aliased fill at 1/256 px for the large outline (its exactness matters
    # little: perception measures holes, not the outline), analytic coverage for the holes.
    top = np.array([[x, y, 0.0] for x, y in part.top_face.outline_mm]) / 1000.0
    top_px = _project(intrinsics, T_C_P, top)
    mask8 = np.zeros((H, W), np.uint8)
    cv2.fillPoly(mask8, [np.round(top_px * 256).astype(np.int32)], 255, cv2.LINE_AA, shift=8)
    box = _clip_box(top_px, W, H)
    if box is not None:
        x0, y0, w, h = box
        cover = mask8[y0:y0 + h, x0:x0 + w].astype(np.float32) * np.float32(1 / 255)
        metal: np.ndarray | np.floating = np.float32(look.metal)  # a field once textured
        if options.texture:
            metal = metal + look.texture_dn * _low_freq(rng, (h, w), (5, 5))
            streaks = rng.normal(0.0, 0.35 * look.texture_dn, size=(1, w)).astype(np.float32)
            metal = metal + cv2.GaussianBlur(streaks, (0, 0), 1.5)  # milling marks along rows
        _lerp_into(img, box, cover, metal)
        if part.recess is not None:
            depth = part.recess.depth_mm / 1000.0
            rim = np.array([[x, y, 0.0] for x, y in part.recess.outline_mm]) / 1000.0
            floor = rim - np.array([0.0, 0.0, depth])
            for pts, level in ((rim, look.recess_wall), (floor, look.recess_floor)):
                px = _project(intrinsics, T_C_P, pts)
                b = _clip_box(px, W, H)
                if b is not None:
                    fx0, fy0, fw, fh = b
                    floor_level: np.ndarray | np.floating = np.float32(level)  # a field once textured
                    if options.texture:
                        floor_level = floor_level + 0.6 * look.texture_dn * _low_freq(rng, (fh, fw), (4, 4))
                    _lerp_into(img, b, _convex_coverage(px, *b), floor_level)

    # Holes, screw heads and extra blobs, each in a small ROI in its own plane
    centres: dict[str, tuple[float, float]] = {}
    ell: dict[str, tuple[float, float]] = {}
    radii: dict[str, float] = {}
    visible: dict[str, bool] = {}
    screwed = {h.id: h.id in options.screwed_holes for h in part.holes}
    blobs: list[tuple[float, float, float, float, float, bool]] = []  # x, y, z mm, bore, chamfer, screw
    for hole in part.holes:
        bore_mm = _bore_mm(hole)
        blobs.append((hole.x_mm, hole.y_mm, hole.z_mm, bore_mm, hole.chamfer_mm or bore_mm, screwed[hole.id]))
        pc = transform_points(T_C_P, hole.position_m[None])[0]
        uv = intrinsics.project(pc[None])[0]
        centres[hole.id] = (float(uv[0]), float(uv[1]))
        Hz = _plane_homography(intrinsics, T_C_P, hole.z_mm / 1000.0)
        ell[hole.id] = _ellipse_centre(Hz, hole.x_mm / 1000, hole.y_mm / 1000, bore_mm / 2000)
        radii[hole.id] = float(bore_mm / 2000.0 * intrinsics.fx / pc[2])
        margin = radii[hole.id] * max(hole.chamfer_mm, bore_mm) / bore_mm
        visible[hole.id] = bool(margin <= uv[0] <= W - 1 - margin and margin <= uv[1] <= H - 1 - margin
                                and hole.id not in options.glare_holes)
    extra_px = []
    ref = part.holes[0]
    ref_bore_mm = _bore_mm(ref)
    z_surface = part.screw_surface_z_mm
    for bx, by in options.extra_blobs_mm:
        d = options.extra_blob_diameter_mm or ref_bore_mm
        blobs.append((bx, by, z_surface, d, (ref.chamfer_mm or d) * d / ref_bore_mm, False))
        uv = _project(intrinsics, T_C_P, np.array([[bx, by, z_surface]]) / 1000.0)[0]
        extra_px.append((float(uv[0]), float(uv[1])))

    for bx, by, bz, bore_d, chamfer_d, has_screw in blobs:
        Hz = _plane_homography(intrinsics, T_C_P, bz / 1000.0)
        head_d = 1.9 * bore_d if has_screw else chamfer_d  # ISO 7380 button heads ~1.9 d
        ring = np.array([[bx + head_d / 2 * np.cos(a), by + head_d / 2 * np.sin(a), bz]
                         for a in np.linspace(0, 2 * np.pi, 16, endpoint=False)]) / 1000.0
        b = _clip_box(_project(intrinsics, T_C_P, ring), W, H, pad=4)
        if b is None:
            continue
        roi = _PlaneROI(Hz, *b)
        if has_screw:
            head = roi.disc(bx, by, head_d / 2)
            rr = np.hypot(roi.x - bx, roi.y - by) / (head_d / 2)
            dome = look.screw_head - 80.0 * np.clip(rr, 0, 1) ** 4  # domed head darkens at its rim
            _lerp_into(img, b, head, dome.astype(np.float32))
            _lerp_into(img, b, roi.hexagon(bx, by, 0.62 * bore_d, 0.3), look.screw_socket)
        else:
            _lerp_into(img, b, roi.disc(bx, by, chamfer_d / 2), look.chamfer)
            _lerp_into(img, b, roi.disc(bx, by, bore_d / 2), look.bore)

    for hid in options.glare_holes:
        if hid not in centres:
            raise KeyError(f"glare on unknown hole {hid!r}")
        u, v = centres[hid]
        glare_hole = part.hole(hid)
        s = 2.2 * radii[hid] * max(glare_hole.chamfer_mm, _bore_mm(glare_hole)) / _bore_mm(glare_hole)
        b = _clip_box(np.array([[u - 3 * s, v - 3 * s], [u + 3 * s, v + 3 * s]]), W, H, pad=0)
        if b is not None:
            x0, y0, w, h = b
            gx = np.exp(-0.5 * ((np.arange(x0, x0 + w) - u) / s) ** 2)
            gy = np.exp(-0.5 * ((np.arange(y0, y0 + h) - v) / s) ** 2)
            g = np.clip(options.glare_strength * np.outer(gy, gx), 0, 1).astype(np.float32)
            _lerp_into(img, b, g, 255.0 * 1.3)  # specular highlight, saturates the sensor

    if options.vignetting > 0:
        img *= _radial_falloff(W, H, float(options.vignetting))
    noise = (options.read_noise_dn, options.electrons_per_dn) if options.noise else None
    out = _finish(img, rng, options.blur_sigma_px, noise, options.jpeg_quality)
    if options.color:
        out = cv2.cvtColor(out, cv2.COLOR_GRAY2BGR)
    truth = ArmTruth(hole_centres_px=centres, hole_radii_px=radii, visible=visible, part_mask=mask8 >= 128,
                     T_C_P=T_C_P.copy(), hole_ellipse_centres_px=ell, screwed=screwed,
                     extra_blobs_px=tuple(extra_px))
    return ArmRender(out, truth)


# ---------------------------------------------------------------------------------------------
# Station side view


def _box_faces(lo: np.ndarray, hi: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The six faces of an axis-aligned box as (4x3 corners, outward normal), in its frame."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    return [
        (np.array([[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]]), np.array([0, 0, 1.0])),
        (np.array([[x0, y0, z0], [x0, y1, z0], [x1, y1, z0], [x1, y0, z0]]), np.array([0, 0, -1.0])),
        (np.array([[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]]), np.array([0, -1.0, 0])),
        (np.array([[x0, y1, z0], [x0, y1, z1], [x1, y1, z1], [x1, y1, z0]]), np.array([0, 1.0, 0])),
        (np.array([[x0, y0, z0], [x0, y0, z1], [x0, y1, z1], [x0, y1, z0]]), np.array([-1.0, 0, 0])),
        (np.array([[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]]), np.array([1.0, 0, 0])),
    ]


def _visible_faces(T_C_X: np.ndarray, lo, hi):
    """Front faces of a box in frame X: (corners in the camera frame, normal in camera frame, index)."""
    out = []
    R, t = T_C_X[:3, :3], T_C_X[:3, 3]
    for i, (corners, n) in enumerate(_box_faces(np.asarray(lo, float), np.asarray(hi, float))):
        pc = corners @ R.T + t
        nc = R @ n
        if float(nc @ pc.mean(axis=0)) < 0:  # facing the camera
            out.append((pc, nc, i))
    return out


def _clutter(rng: np.random.Generator, W: int, H: int, clutter: bool) -> np.ndarray:
    """A cluttered, muted workshop background drawn at quarter resolution (float32 BGR)."""
    w, h = W // 4, H // 4
    base = np.empty((h, w, 3), np.float32)
    wall = rng.uniform(70, 110)
    tint = rng.uniform(-8, 8, size=3)
    grad = np.linspace(1.1, 0.85, h, dtype=np.float32)[:, None, None]
    base[:] = (wall + tint).astype(np.float32)
    base *= grad
    if clutter:
        for _ in range(int(rng.integers(14, 24))):
            c = tuple(float(x) for x in rng.uniform(25, 130, size=3))
            kind = rng.integers(0, 3)
            x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
            if kind == 0:
                cv2.rectangle(base, (x, y), (x + int(rng.integers(10, w // 3)), y + int(rng.integers(8, h // 3))),
                              c, -1, cv2.LINE_AA)
            elif kind == 1:
                cv2.circle(base, (x, y), int(rng.integers(4, h // 6)), c, -1, cv2.LINE_AA)
            else:
                x2, y2 = int(rng.integers(0, w)), int(rng.integers(0, h))
                cv2.line(base, (x, y), (x2, y2), c, int(rng.integers(1, 4)), cv2.LINE_AA)
        base += rng.normal(0, 4.0, size=(h, w, 1)).astype(np.float32)  # fabric / paint grain
    return cv2.resize(base, (W, H), interpolation=cv2.INTER_LINEAR)


def _shade(nc: np.ndarray, centre: np.ndarray) -> float:
    """Lambert shading under the LED panel beside the camera: light comes from the lens."""
    to_cam = -centre / np.linalg.norm(centre)
    return 0.35 + 0.65 * max(0.0, float(nc @ to_cam))


def render_station_view(part: Part, T_C_P: np.ndarray, intrinsics: CameraIntrinsics, rng: np.random.Generator,
                        options: StationRenderOptions = StationRenderOptions()) -> StationRender:
    """Render a station side camera's view of the part (a box with the CAD footprint) in its gripper."""
    _check_pinhole(intrinsics)
    W, H = intrinsics.width, intrinsics.height
    T_C_P = np.asarray(T_C_P, dtype=float)
    img = _clutter(rng, W, H, options.clutter)

    pts = np.asarray(part.top_face.outline_mm, float)
    lo = np.array([pts[:, 0].min(), pts[:, 1].min(), -part.body.height_mm]) / 1000.0
    hi = np.array([pts[:, 0].max(), pts[:, 1].max(), 0.0]) / 1000.0

    # Gripper: a dark jaw block holding the lower part of the body (drawn in front of the part)
    if options.gripper_size_mm is not None:
        gx, gy, gz = (s / 1000.0 for s in options.gripper_size_mm)
    else:  # jaws 8 mm wider than the part on each side, 50 mm tall
        gx, gy, gz = hi[0] - lo[0] + 0.016, hi[1] - lo[1] + 0.016, 0.050
    g_lo, g_hi = np.array([-gx / 2, -gy / 2, -gz]), np.array([gx / 2, gy / 2, 0.0])
    if options.T_C_G is not None:
        T_C_G = np.asarray(options.T_C_G, float)
    else:  # the jaws' top 10 mm above the part's bottom face, in the part frame
        T_C_G = T_C_P @ make_pose(None, (0.0, 0.0, lo[2] + 0.010))

    part_cover = np.zeros((H, W), np.float32)
    colour = np.asarray(options.part_bgr, np.float32)
    for pc, nc, _ in _visible_faces(T_C_P, lo, hi):
        px = intrinsics.project(pc)
        b = _clip_box(px, W, H)
        if b is None:
            continue
        x0, y0, w, h = b
        cov = _convex_coverage(px, *b)
        shade = _shade(nc, pc.mean(axis=0))
        face: np.ndarray = (colour * shade)[None, None, :] + \
            (6.0 * _low_freq(rng, (h, w), (3, 3)))[:, :, None]  # blasted-surface sheen
        roi = img[y0:y0 + h, x0:x0 + w]
        roi += cov[:, :, None] * (face - roi)
        part_cover[y0:y0 + h, x0:x0 + w] = np.maximum(part_cover[y0:y0 + h, x0:x0 + w], cov)
    for pc, nc, _ in _visible_faces(T_C_G, g_lo, g_hi):
        px = intrinsics.project(pc)
        b = _clip_box(px, W, H)
        if b is None:
            continue
        x0, y0, w, h = b
        cov = _convex_coverage(px, *b)
        face = np.float32(40.0 * _shade(nc, pc.mean(axis=0)) + 15.0) * np.array([1.0, 1.0, 1.05], np.float32)
        roi = img[y0:y0 + h, x0:x0 + w]
        roi += cov[:, :, None] * (face - roi)
        part_cover[y0:y0 + h, x0:x0 + w] *= 1.0 - cov

    # The true top edge: the top edge of the side face that faces the camera most squarely
    best, best_dot = None, -np.inf
    R, t = T_C_P[:3, :3], T_C_P[:3, 3]
    for corners, n in _box_faces(lo, hi)[2:]:
        pc = corners @ R.T + t
        d = float((R @ n) @ (-pc.mean(axis=0) / np.linalg.norm(pc.mean(axis=0))))
        if d > best_dot:
            best, best_dot = corners, d
    if best is None:
        raise ValueError("no side face of the part faces the camera (non-finite pose?)")
    top_corners = best[np.isclose(best[:, 2], hi[2])]
    e = intrinsics.project(top_corners @ R.T + t)
    e = e[np.argsort(e[:, 0])]
    (u0, v0), (u1, v1) = e
    tilt = float(np.degrees(np.arctan2(-(v1 - v0), u1 - u0)))

    # Uneven light: a smooth multiplicative field (LED panel off-axis) and lens vignetting
    light = _low_freq(rng, (H, W), (3, 4))
    light *= np.float32(0.5 * options.light_gradient)
    light += np.float32(1.0)
    light *= np.float32(options.light_level)
    if options.vignetting > 0:
        light *= _radial_falloff(W, H, float(options.vignetting))
    img *= light[:, :, None]
    out = _finish(img, rng, options.blur_sigma_px, (options.noise_sigma_dn, None) if options.noise else None,
                  options.jpeg_quality)

    mask = part_cover >= 0.5
    ys, xs = np.nonzero(mask)
    box = (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())) if len(xs) else (0, 0, -1, -1)
    uc = (box[0] + box[2]) / 2.0
    edge_y = float(v0 + (v1 - v0) * (uc - u0) / (u1 - u0)) if abs(u1 - u0) > 1e-9 else float(v0)
    truth = StationTruth(mask=mask, box=box, edge_px=((float(u0), float(v0)), (float(u1), float(v1))),
                         tilt_deg=tilt, edge_y_px=edge_y, T_C_P=T_C_P.copy())
    return StationRender(out, truth)


__all__ = [
    "ArmLook",
    "ArmRender",
    "ArmRenderOptions",
    "ArmTruth",
    "StationRender",
    "StationRenderOptions",
    "StationTruth",
    "render_arm_view",
    "render_station_view",
]
