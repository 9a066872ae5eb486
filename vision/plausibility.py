"""Whether a detection could be the target at all, from where it is in the image.

A target stands on the ground (its centre at least its radius above it) and the ground is
roughly flat, so a detection seen below the horizon cannot be farther than where its line
of sight comes down to that height; there a disc of the target's diameter would look at
least so large. A speck far below the horizon, much smaller than that, is no target: it
would have to be under the ground (bench accuracy's pipeline found such ground specks
taken for the target at 30 m, a 15 px "disc" 13 deg below the horizon where a 1 m disc
would be ~5 m away and ~180 px).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from nav.frames import rotation_world_camera
from vision.camera import CameraModel
from vision.detect_types import Detection
from vision.pose import CameraMount


def max_range_m(camera: CameraModel, mount: CameraMount, pixel: tuple[float, float] | np.ndarray,
                target_diameter_m: float, tilt_margin_deg: float) -> float:
    """The farthest (slant range, m) a target centred at `pixel` can be: where the line of
    sight, tilted `tilt_margin_deg` up (the robot's pitch on rough ground, the mount's
    calibration), comes down from the camera's height (mount.up_m above the ground) to
    the target's radius above it. Infinite at or above that tilted horizon."""
    ray_c = camera.rays_from_pixels(np.asarray(pixel, dtype=float).reshape(1, 2))[0]
    ray_w = rotation_world_camera(0.0, mount.yaw_deg, mount.pitch_deg, mount.roll_deg) @ ray_c
    depression_rad = -math.atan2(float(ray_w[2]), math.hypot(float(ray_w[0]), float(ray_w[1])))
    depression_rad -= math.radians(tilt_margin_deg)
    drop_m = mount.up_m - 0.5 * target_diameter_m
    if depression_rad <= 0.0 or drop_m <= 0.0:
        return math.inf
    return drop_m / math.sin(depression_rad)


def could_be_target(det: Detection, camera: CameraModel, mount: CameraMount,
                    target_diameter_m: float, *, tilt_margin_deg: float,
                    size_fraction: float) -> bool:
    """False when the detection is smaller than `size_fraction` of the size a disc of the
    target's diameter has at max_range_m (the major axis: f D / r, whatever the disc's
    obliquity)."""
    r_m = max_range_m(camera, mount, det.center_px, target_diameter_m, tilt_margin_deg)
    return bool(det.diameter_px >= size_fraction * camera.fx * target_diameter_m / r_m)


def first_plausible(candidates: Sequence[Detection], camera: CameraModel, mount: CameraMount,
                    target_diameter_m: float, *, tilt_margin_deg: float,
                    size_fraction: float) -> Detection | None:
    """The best-ranked of `candidates` (best first) that could_be_target, or None."""
    return next((d for d in candidates if could_be_target(
        d, camera, mount, target_diameter_m, tilt_margin_deg=tilt_margin_deg,
        size_fraction=size_fraction)), None)
