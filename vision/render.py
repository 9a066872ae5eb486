"""A renderer of the target in outdoor camera images, with the truth attached.

Pure (numpy + OpenCV, no I/O): `render_scene(camera, camera_pose, target, options, rng)`
draws a grey-level camera image of a procedural outdoor scene (sky, grass, gradients,
from the seeded generator) with the target placed in the world, then applies the camera:
exposure, optical blur, gamma, sensor noise, JPEG artefacts. It returns the image and the
truth: where the target's centre (the line crossing) projects, its apparent ellipse and
size, its bounding box and whether it can be seen.

The target is drawn exactly through the camera model, distortion included: every pixel
of its bounding region is supersampled, each sample's ray (CameraModel.rays_from_pixels)
is intersected with the target's plane, and the disc/line membership of the hit point
gives the sample's reflectance. Radiance is linear in [0, 1] until the camera maps it to
8-bit digital numbers (DN).

Frames: the camera pose is vision.pose.CameraPose (X_world = R X_cam + C). The world is
ENU (z up) unless `SceneOptions.world_up` says otherwise; with `CAMERA_FRAME_POSE` and
``world_up=(0, -1, 0)`` placements are given directly in the camera frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from nav.frames import heading_deg_to_yaw_rad
from vision.camera import CameraModel
from vision.pose import CameraPose
from vision.target import TargetSpec, reflectance

CAMERA_FRAME_POSE = CameraPose(center_enu_m=np.zeros(3), r_world_camera=np.eye(3))
"""Identity pose: world = camera frame (use with SceneOptions(world_up=(0, -1, 0)))."""

BACKGROUNDS = ("outdoor", "grass", "sky", "gradient", "flat")


def _unit(v: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=float).reshape(3)
    n = float(np.linalg.norm(a))
    if n == 0.0:
        raise ValueError("zero-length direction")
    return a / n


@dataclass(frozen=True)
class TargetPlacement:
    """Where the target is: its centre, the normal out of its face and its in-plane x axis.

    Seen from the front (from the side the normal points to), x_axis points right and
    y_axis = normal x x_axis points "up" the target.
    """

    center_m: NDArray[np.float64]
    normal: NDArray[np.float64]
    x_axis: NDArray[np.float64]
    spec: TargetSpec = field(default_factory=TargetSpec)

    def __post_init__(self) -> None:
        n = _unit(self.normal)
        x = np.asarray(self.x_axis, dtype=float).reshape(3)
        x = _unit(x - n * float(n @ x))  # make x exactly in-plane
        object.__setattr__(self, "center_m", np.asarray(self.center_m, dtype=float).reshape(3))
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "x_axis", x)

    @property
    def y_axis(self) -> NDArray[np.float64]:
        return np.cross(self.normal, self.x_axis)

    @classmethod
    def standing(cls, east_m: float, north_m: float, facing_heading_deg: float,
                 center_up_m: float = 0.5, roll_deg: float = 0.0,
                 spec: TargetSpec | None = None) -> TargetPlacement:
        """A vertical target whose face looks towards `facing_heading_deg` (clockwise from
        north); `roll_deg` turns the pattern about the normal (counter-clockwise as seen)."""
        yaw = float(heading_deg_to_yaw_rad(facing_heading_deg))
        n = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        x = np.cross(up, n)
        x, _ = _roll(x, up, roll_deg)
        return cls(np.array([east_m, north_m, center_up_m]), n, x, spec or TargetSpec())

    @classmethod
    def lying(cls, east_m: float, north_m: float, center_up_m: float = 0.0,
              roll_deg: float = 0.0, spec: TargetSpec | None = None) -> TargetPlacement:
        """A target lying face-up on the ground (x axis east, turned by `roll_deg`)."""
        x, _ = _roll(np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), roll_deg)
        return cls(np.array([east_m, north_m, center_up_m]), np.array([0.0, 0.0, 1.0]), x,
                   spec or TargetSpec())

    def rim_points_m(self, n: int = 360) -> NDArray[np.float64]:
        """World points on the disc's rim, shape (n, 3)."""
        t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
        r = self.spec.radius_m
        return (self.center_m + r * np.cos(t)[:, None] * self.x_axis
                + r * np.sin(t)[:, None] * self.y_axis)


def _roll(x: NDArray, y: NDArray, roll_deg: float) -> tuple[NDArray, NDArray]:
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    return c * x + s * y, -s * x + c * y


@dataclass(frozen=True)
class SceneOptions:
    """What the scene and the camera do to the image (defaults: a clean sunny field)."""

    background: str = "outdoor"           # one of BACKGROUNDS
    background_radiance: NDArray | None = None  # precomputed (H, W) radiance in [0, 1]
    world_up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    exposure: float = 1.0                 # gain on radiance (over/under exposure)
    gamma: float = 2.2                    # DN = 255 * radiance ** (1 / gamma)
    blur_sigma_px: float = 0.5            # Gaussian optical blur
    noise_sigma_dn: float = 2.0           # additive sensor noise, DN after gamma
    shot_noise: float = 0.0               # photon noise: sigma_dn += shot * sqrt(DN)
    jpeg_quality: int | None = None       # JPEG-compress in memory when set (1..100)
    occlusion_fraction: float = 0.0       # fraction of the target's width hidden by an occluder
    supersample: int = 4                  # samples per pixel side on the target
    dark_blobs: int = 0                   # distractors: irregular dark blobs
    bright_circles: int = 0               # white discs and rings
    crossing_lines: int = 0               # bright crossing lines (some on dark squares)
    plain_discs: int = 0                  # black discs without the cross
    plain_disc_diameter_px: tuple[float, float] = (20.0, 80.0)

    def __post_init__(self) -> None:
        if self.background not in BACKGROUNDS:
            raise ValueError(f"background must be one of {BACKGROUNDS} (got {self.background!r})")
        if not 0.0 <= self.occlusion_fraction <= 1.0:
            raise ValueError("occlusion_fraction must be in [0, 1]")
        if self.jpeg_quality is not None and not 1 <= self.jpeg_quality <= 100:
            raise ValueError("jpeg_quality must be in 1..100")
        if self.supersample < 1 or self.gamma <= 0 or self.exposure <= 0:
            raise ValueError("supersample, gamma and exposure must be positive")


@dataclass(frozen=True)
class TargetTruth:
    """Where the target appears in the image (pixels, OpenCV convention)."""

    center_px: NDArray[np.float64]          # projection of the disc centre = line crossing
    diameter_px: float                      # apparent size: the rim ellipse's major axis
    ellipse_center_px: NDArray[np.float64]  # centre of the rim ellipse (biased when oblique)
    axes_px: tuple[float, float]            # (major, minor) full axes
    angle_deg: float                        # major axis angle from the image x axis
    bbox: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max of the rim
    distance_m: float
    obliquity_deg: float                    # angle between the normal and the line of sight
    in_image_fraction: float                # fraction of the rim inside the image
    occluded_fraction: float                # fraction of the disc's pixels occluded
    visible: bool                           # facing, in front, centre in image, < 50 % hidden


@dataclass(frozen=True)
class RenderedFrame:
    image: NDArray[np.uint8]          # (H, W) grey levels
    truth: TargetTruth | None         # None when no target was placed
    distractors: tuple[dict, ...] = ()  # kind, center_px, size_px of each distractor drawn


# ---------------------------------------------------------------------------- background

def _value_noise(rng: np.random.Generator, h: int, w: int, cell_px: float) -> NDArray:
    gh, gw = max(2, int(h / cell_px) + 2), max(2, int(w / cell_px) + 2)
    grid = rng.random((gh, gw), dtype=np.float32)
    big = cv2.resize(grid, (int(round(gw * cell_px)), int(round(gh * cell_px))),
                     interpolation=cv2.INTER_CUBIC)
    return big[:h, :w] - 0.5


def _fbm(rng: np.random.Generator, h: int, w: int, cells: tuple[float, ...],
         amps: tuple[float, ...]) -> NDArray:
    out = np.zeros((h, w), np.float32)
    for c, a in zip(cells, amps, strict=True):
        out += a * _value_noise(rng, h, w, c)
    return out


def make_background(camera: CameraModel, camera_pose: CameraPose, options: SceneOptions,
                    rng: np.random.Generator) -> NDArray[np.float32]:
    """A procedural background radiance image (H, W) in [0, 1]."""
    h, w = camera.height, camera.width
    scale = w / 640.0
    kind = options.background
    if kind == "flat":
        return np.full((h, w), 0.3 + 0.3 * rng.random(), np.float32)
    if kind == "gradient":
        a = rng.uniform(0, 2 * math.pi)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        t = (math.cos(a) * (xx - w / 2) + math.sin(a) * (yy - h / 2)) / max(w, h) + 0.5
        lo, hi = sorted(rng.uniform(0.1, 0.8, size=2))
        return (lo + (hi - lo) * t).astype(np.float32).clip(0, 1)
    fine = cv2.GaussianBlur(rng.standard_normal((h, w), dtype=np.float32), (0, 0), 0.8 * scale)
    grass = (0.22 + 0.04 * rng.standard_normal()
             + _fbm(rng, h, w, (90 * scale, 22 * scale, 5 * scale), (0.10, 0.08, 0.06))
             + 0.025 * fine / max(float(fine.std()), 1e-6))
    sky = 0.72 + 0.08 * rng.random() + _fbm(rng, h, w, (150 * scale, 40 * scale), (0.12, 0.05))
    if kind == "grass":
        return grass.clip(0.02, 1).astype(np.float32)
    if kind == "sky":
        return sky.clip(0, 1).astype(np.float32)
    # outdoor: sky above the horizon, grass below (rays against the world's up direction)
    up_cam = camera_pose.r_world_camera.T @ _unit(options.world_up)
    xs = (np.arange(w, dtype=np.float32) - camera.cx) / camera.fx
    ys = (np.arange(h, dtype=np.float32) - camera.cy) / camera.fy
    s = up_cam[0] * xs[None, :] + up_cam[1] * ys[:, None] + up_cam[2]
    elev = s / np.sqrt(1.0 + xs[None, :] ** 2 + ys[:, None] ** 2)
    sky = sky + 0.15 * elev  # brighter higher up
    blend = np.clip(0.5 + s * camera.fy / 1.5, 0.0, 1.0)  # ~1.5 px soft horizon
    return (blend * sky + (1 - blend) * grass).clip(0.02, 1).astype(np.float32)


# ---------------------------------------------------------------------------- target

def _target_truth(camera: CameraModel, camera_pose: CameraPose, target: TargetPlacement,
                  occluded_fraction: float) -> TargetTruth | None:
    center_cam = camera_pose.to_camera(target.center_m[None, :])[0]
    rim_cam = camera_pose.to_camera(target.rim_points_m(360))
    if np.any(rim_cam[:, 2] <= 1e-6):
        return None
    center_px = camera.project(center_cam[None, :])[0]
    rim_px = camera.project(rim_cam)
    (ecx, ecy), (ew, eh), angle = cv2.fitEllipse(rim_px.astype(np.float32))
    major, minor = (ew, eh) if ew >= eh else (eh, ew)
    angle_major = angle if ew >= eh else angle + 90.0
    to_cam = camera_pose.center_enu_m - target.center_m
    dist = float(np.linalg.norm(to_cam))
    cos_ob = float(target.normal @ to_cam) / dist
    obliquity = math.degrees(math.acos(max(-1.0, min(1.0, abs(cos_ob)))))
    inside = camera.contains(rim_px)
    bbox = (float(rim_px[:, 0].min()), float(rim_px[:, 1].min()),
            float(rim_px[:, 0].max()), float(rim_px[:, 1].max()))
    visible = bool(cos_ob > 0 and camera.contains(center_px[None, :])[0]
                   and occluded_fraction < 0.5)
    return TargetTruth(center_px=center_px, diameter_px=float(major),
                       ellipse_center_px=np.array([ecx, ecy]), axes_px=(float(major), float(minor)),
                       angle_deg=float(angle_major % 180.0), bbox=bbox, distance_m=dist,
                       obliquity_deg=obliquity, in_image_fraction=float(inside.mean()),
                       occluded_fraction=float(occluded_fraction), visible=visible)


def _draw_target(radiance: NDArray[np.float32], camera: CameraModel, camera_pose: CameraPose,
                 target: TargetPlacement, bbox: tuple[float, float, float, float],
                 supersample: int) -> NDArray[np.float32]:
    """Composite the target into `radiance` in place; return its coverage image."""
    h, w = radiance.shape
    coverage = np.zeros((h, w), np.float32)
    x0 = max(0, int(math.floor(bbox[0])) - 2)
    y0 = max(0, int(math.floor(bbox[1])) - 2)
    x1 = min(w - 1, int(math.ceil(bbox[2])) + 2)
    y1 = min(h - 1, int(math.ceil(bbox[3])) + 2)
    if x1 < x0 or y1 < y0:
        return coverage
    s = supersample
    off = (np.arange(s) + 0.5) / s - 0.5
    us = (np.arange(x0, x1 + 1)[:, None] + off[None, :]).ravel()
    vs = (np.arange(y0, y1 + 1)[:, None] + off[None, :]).ravel()
    rays_cam = camera.rays_from_pixel_grid(us, vs)  # row by row, as meshgrid(us, vs)
    rays = rays_cam @ camera_pose.r_world_camera.T
    denom = rays @ target.normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((target.center_m - camera_pose.center_enu_m) @ target.normal) / denom
    hit = camera_pose.center_enu_m + t[:, None] * rays - target.center_m
    xy = np.empty((len(hit), 2))  # the target-plane coordinates (column_stack's numbers)
    xy[:, 0] = hit @ target.x_axis
    xy[:, 1] = hit @ target.y_axis
    value, inside = reflectance(target.spec, xy)
    inside &= np.isfinite(t) & (t > 0)
    front = denom < 0  # the ray meets the face, not the back
    value = np.where(front, value, target.spec.disc_reflectance)  # the back: a plain disc
    ny, nx = y1 - y0 + 1, x1 - x0 + 1
    shape = (ny, s, nx, s)
    cov = inside.reshape(shape).mean(axis=(1, 3))
    val_sum = np.where(inside, value, 0.0).reshape(shape).sum(axis=(1, 3)) / (s * s)
    patch = radiance[y0:y1 + 1, x0:x1 + 1]
    patch[...] = (val_sum + (1.0 - cov) * patch).astype(np.float32)
    coverage[y0:y1 + 1, x0:x1 + 1] = cov
    return coverage


def _occlude(radiance: NDArray[np.float32], coverage: NDArray[np.float32],
             bbox: tuple[float, float, float, float], fraction: float,
             rng: np.random.Generator) -> float:
    """Hide `fraction` of the target's width (or height) behind a textured occluder that
    comes in from a random side; return the fraction of the disc's area hidden."""
    if fraction <= 0.0:
        return 0.0
    h, w = radiance.shape
    x_min, y_min, x_max, y_max = bbox
    side = int(rng.integers(4))
    mask = np.zeros((h, w), np.float32)
    if side in (0, 1):  # from the left / right: a post or bush
        span = fraction * (x_max - x_min)
        cut = x_min + span if side == 0 else x_max - span
        xs = np.arange(w, dtype=np.float32)
        edge = np.clip((cut - xs + 0.5) if side == 0 else (xs - cut + 0.5), 0.0, 1.0)
        y_lo, y_hi = max(0, int(y_min) - 3), min(h, int(math.ceil(y_max)) + 4)
        x_lo = 0 if side == 0 else max(0, int(cut) - 1)
        x_hi = min(w, int(math.ceil(cut)) + 2) if side == 0 else w
        x_lo, x_hi = max(x_lo, int(x_min) - 6), min(x_hi, int(math.ceil(x_max)) + 7)
        mask[y_lo:y_hi, x_lo:x_hi] = edge[None, x_lo:x_hi]
    else:  # from below / above: grass or a rock
        span = fraction * (y_max - y_min)
        cut = y_max - span if side == 2 else y_min + span
        ys = np.arange(h, dtype=np.float32)
        edge = np.clip((ys - cut + 0.5) if side == 2 else (cut - ys + 0.5), 0.0, 1.0)
        x_lo, x_hi = max(0, int(x_min) - 3), min(w, int(math.ceil(x_max)) + 4)
        y_lo = max(0, int(cut) - 1) if side == 2 else max(0, int(y_min) - 6)
        y_hi = min(h, int(math.ceil(y_max)) + 7) if side == 2 else min(h, int(math.ceil(cut)) + 2)
        mask[y_lo:y_hi, x_lo:x_hi] = edge[y_lo:y_hi, None]
    tone = 0.18 + 0.25 * rng.random()
    texture = tone + 0.05 * rng.standard_normal((h, w)).astype(np.float32)
    radiance[...] = radiance * (1 - mask) + texture.clip(0.02, 1) * mask
    total = float(coverage.sum())
    return float((coverage * mask).sum() / total) if total > 0 else 0.0


# ---------------------------------------------------------------------------- distractors

_SHIFT = 4
_ONE = 1 << _SHIFT


class _Patch:
    """A small 8-bit coverage mask around (cx, cy) to draw one shape into (antialiased,
    sub-pixel coordinates), then blend into the radiance image."""

    def __init__(self, shape: tuple[int, int], cx: float, cy: float, size: float):
        h, w = shape
        half = size / 2.0 + 5.0
        self.x0, self.y0 = max(0, int(cx - half)), max(0, int(cy - half))
        self.x1, self.y1 = min(w, int(cx + half) + 1), min(h, int(cy + half) + 1)
        self.mask = np.zeros((max(1, self.y1 - self.y0), max(1, self.x1 - self.x0)), np.uint8)

    def pt(self, x: float, y: float) -> tuple[int, int]:
        return int(round((x - self.x0) * _ONE)), int(round((y - self.y0) * _ONE))

    def pts(self, xy: NDArray) -> NDArray[np.int32]:
        return np.round((xy - [self.x0, self.y0]) * _ONE).astype(np.int32)

    def blend(self, radiance: NDArray[np.float32], value: float) -> None:
        m = self.mask[: self.y1 - self.y0, : self.x1 - self.x0].astype(np.float32) / 255.0
        sl = (slice(self.y0, self.y1), slice(self.x0, self.x1))
        radiance[sl] = radiance[sl] * (1 - m) + value * m


def _draw_distractors(radiance: NDArray[np.float32], options: SceneOptions,
                      keep_out: tuple[float, float, float, float] | None,
                      spec: TargetSpec, rng: np.random.Generator) -> list[dict]:
    h, w = radiance.shape
    drawn: list[dict] = []

    def place(size: float) -> tuple[float, float] | None:
        for _ in range(30):
            cx, cy = rng.uniform(size / 2, w - size / 2), rng.uniform(size / 2, h - size / 2)
            if keep_out is None:
                return cx, cy
            x0, y0, x1, y1 = keep_out
            pad = size / 2 + 4
            if not (x0 - pad < cx < x1 + pad and y0 - pad < cy < y1 + pad):
                return cx, cy
        return None

    aa = cv2.LINE_AA
    for _ in range(options.plain_discs):
        lo, hi = options.plain_disc_diameter_px
        d = float(rng.uniform(lo, hi))
        c = place(d)
        if c is None:
            continue
        ratio, ang = float(rng.uniform(0.5, 1.0)), float(rng.uniform(0, 180))
        p = _Patch((h, w), c[0], c[1], d)
        cv2.ellipse(p.mask, p.pt(*c), (int(d / 2 * _ONE), int(d / 2 * ratio * _ONE)), ang,
                    0, 360, 255, -1, aa, _SHIFT)
        p.blend(radiance, spec.disc_reflectance * float(rng.uniform(0.8, 1.5)))
        drawn.append({"kind": "plain_disc", "center_px": c, "size_px": d})
    for _ in range(options.dark_blobs):
        d = float(rng.uniform(6, 60))
        c = place(d)
        if c is None:
            continue
        k = int(rng.integers(5, 12))
        ang = np.sort(rng.uniform(0, 2 * math.pi, k))
        rad = d / 2 * rng.uniform(0.35, 1.0, k)
        pts = np.column_stack((c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)))
        p = _Patch((h, w), c[0], c[1], d)
        cv2.fillPoly(p.mask, [p.pts(pts)], 255, aa, _SHIFT)
        p.blend(radiance, float(rng.uniform(0.02, 0.12)))
        drawn.append({"kind": "dark_blob", "center_px": c, "size_px": d})
    for _ in range(options.bright_circles):
        d = float(rng.uniform(8, 80))
        c = place(d)
        if c is None:
            continue
        thick = -1 if rng.random() < 0.5 else int(rng.integers(1, 4))
        p = _Patch((h, w), c[0], c[1], d + 4)
        cv2.circle(p.mask, p.pt(*c), int(d / 2 * _ONE), 255, thick, aa, _SHIFT)
        p.blend(radiance, float(rng.uniform(0.75, 0.95)))
        drawn.append({"kind": "bright_circle", "center_px": c, "size_px": d})
    for _ in range(options.crossing_lines):
        d = float(rng.uniform(15, 100))
        c = place(d)
        if c is None:
            continue
        if rng.random() < 0.5:  # on a dark square: a cross that is not on a disc
            half = d / 2 * 0.7
            sq = np.array([[c[0] - half, c[1] - half], [c[0] + half, c[1] - half],
                           [c[0] + half, c[1] + half], [c[0] - half, c[1] + half]])
            p = _Patch((h, w), c[0], c[1], d)
            cv2.fillPoly(p.mask, [p.pts(sq)], 255, aa, _SHIFT)
            p.blend(radiance, spec.disc_reflectance)
        a0 = float(rng.uniform(0, math.pi))
        thick = int(rng.integers(1, 5))
        for a in (a0, a0 + rng.uniform(0.6, 1.6)):
            dx, dy = math.cos(a) * d / 2, math.sin(a) * d / 2
            p = _Patch((h, w), c[0], c[1], d + 6)
            cv2.line(p.mask, p.pt(c[0] - dx, c[1] - dy), p.pt(c[0] + dx, c[1] + dy), 255, thick,
                     aa, _SHIFT)
            p.blend(radiance, spec.line_reflectance)
        drawn.append({"kind": "crossing_lines", "center_px": c, "size_px": d})
    return drawn


# ---------------------------------------------------------------------------- camera

def _camera_response(radiance: NDArray[np.float32], options: SceneOptions,
                     rng: np.random.Generator) -> NDArray[np.uint8]:
    img = radiance * np.float32(options.exposure)
    if options.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), options.blur_sigma_px)
    dn = 255.0 * np.power(np.clip(img, 0.0, 1.0), 1.0 / options.gamma)
    if options.noise_sigma_dn > 0 or options.shot_noise > 0:
        sigma = options.noise_sigma_dn + options.shot_noise * np.sqrt(dn)
        dn = dn + sigma * rng.standard_normal(dn.shape).astype(np.float32)
    out = np.clip(np.rint(dn), 0, 255).astype(np.uint8)
    if options.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(options.jpeg_quality)])
        if ok:
            out = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return out


def render_scene(camera: CameraModel, camera_pose: CameraPose, target: TargetPlacement | None,
                 options: SceneOptions | None = None,
                 rng: np.random.Generator | None = None) -> RenderedFrame:
    """Render one camera frame of the scene; `target=None` renders a target-free scene."""
    options = options or SceneOptions()
    rng = rng if rng is not None else np.random.default_rng(0)
    if options.background_radiance is not None:
        bg = np.asarray(options.background_radiance, dtype=np.float32)
        if bg.shape != (camera.height, camera.width):
            raise ValueError(f"background_radiance must be {(camera.height, camera.width)}")
        radiance = bg.copy()
    else:
        radiance = make_background(camera, camera_pose, options, rng)
    truth = _target_truth(camera, camera_pose, target, 0.0) if target is not None else None
    keep_out = truth.bbox if truth is not None else None
    spec = target.spec if target is not None else TargetSpec()
    distractors = _draw_distractors(radiance, options, keep_out, spec, rng)
    if truth is not None and target is not None:
        coverage = _draw_target(radiance, camera, camera_pose, target, truth.bbox,
                                options.supersample)
        hidden = _occlude(radiance, coverage, truth.bbox, options.occlusion_fraction, rng)
        if hidden > 0:
            truth = _target_truth(camera, camera_pose, target, hidden)
    image = _camera_response(radiance, options, rng)
    return RenderedFrame(image=image, truth=truth, distractors=tuple(distractors))


def facing_target(distance_m: float, obliquity_deg: float = 0.0, *, camera_height_m: float = 1.5,
                  center_up_m: float = 1.5, lateral_m: float = 0.0, roll_deg: float = 0.0,
                  spec: TargetSpec | None = None) -> tuple[CameraPose, TargetPlacement]:
    """A level camera at (0, 0, camera_height_m) looking north and a standing target
    `distance_m` ahead (and `lateral_m` east), turned `obliquity_deg` about the vertical
    away from facing the camera. Handy for tests and benchmarks."""
    from vision.pose import CameraMount, camera_pose

    pose = camera_pose(0.0, 0.0, 0.0, CameraMount(up_m=camera_height_m))
    placement = TargetPlacement.standing(lateral_m, distance_m, 180.0 + obliquity_deg,
                                         center_up_m=center_up_m, roll_deg=roll_deg, spec=spec)
    return pose, placement
