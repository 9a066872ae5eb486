"""Range to a target of known size from one image (thesis section 5.2.1, eqs. 5.2-5.4).

Similar triangles (eq. 5.2): y' = f y / z, so the depth of the target's plane is
z = f y / y' (eq. 5.3), with y the target's real size and y' its size in the image. The
thesis measures f and y' in metres on the sensor; f / y' is a ratio, so it is the same in
pixels (f_px = f / pixel_pitch, y'_px = y' / pixel_pitch), which is what is used here.

Eq. 5.4, d = f + z, adds the focal length: the thesis calls z "the distance from the focal
point to the object" and d "the distance from the camera to the object", i.e. it measures
from the image plane, which lies f behind the pinhole. avloc's ranges (and the
triangulation's) are measured from the camera centre (the pinhole), so the default here is
z; `from_image_plane=True` gives the thesis's d. The difference is the focal length itself,
a few millimetres (4.76 mm in the thesis's test), far below the ranging error.

z is a depth along the optical axis. For a target away from the image centre the distance
along the viewing ray is longer, z * |ray| / ray_z; pass the target's `pixel` (with a
CameraModel) to get that range instead of the depth.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from config.errors import InputError
from vision.camera import CameraModel


def depth_from_known_size_m(size_m: float, size_on_sensor_m: float, focal_m: float) -> float:
    """Eq. 5.3 as the thesis writes it, all in metres: z = f y / y'."""
    _check_positive(size_m=size_m, size_on_sensor_m=size_on_sensor_m, focal_m=focal_m)
    return focal_m * size_m / size_on_sensor_m


def range_from_known_size(size_m: float, size_px: float, camera_or_focal_px: CameraModel | float,
                          *, sigma_size_px: float = 0.0, sigma_focal_px: float = 0.0,
                          sigma_size_m: float = 0.0, pixel: ArrayLike | None = None,
                          from_image_plane: bool = False) -> tuple[float, float]:
    """(range_m, sigma_range_m) to a target of real size `size_m` that spans `size_px`.

    camera_or_focal_px: a CameraModel (its mean of fx and fy is used; pixels are taken as
    square) or a focal length in pixels. Uncertainty is first order (eq. 6.1) in the
    independent 1-sigma errors of the image size (`sigma_size_px`), of the focal length
    (`sigma_focal_px`, pixels) and of the real size (`sigma_size_m`):

        (sigma_z / z)^2 = (sigma_f / f)^2 + (sigma_y / y)^2 + (sigma_y' / y')^2.

    pixel: the target centre's pixel; with a CameraModel the depth is turned into the
    distance along that pixel's undistorted ray. from_image_plane: add the focal length
    (eq. 5.4, needs the camera's pixel pitch), see the module docstring.
    """
    if isinstance(camera_or_focal_px, CameraModel):
        camera: CameraModel | None = camera_or_focal_px
        focal_px = 0.5 * (camera_or_focal_px.fx + camera_or_focal_px.fy)
    else:
        camera = None
        focal_px = _finite(camera_or_focal_px, "focal_px")
    _check_positive(size_m=size_m, size_px=size_px, focal_px=focal_px)
    for name, value in (("sigma_size_px", sigma_size_px), ("sigma_focal_px", sigma_focal_px),
                        ("sigma_size_m", sigma_size_m)):
        if not (math.isfinite(value) and value >= 0.0):
            raise InputError(f"range_from_known_size: {name} must be >= 0 (got {value})")

    z_m = focal_px * size_m / size_px                                      # (5.2-5.3)
    scale = 1.0
    d_scale = 0.0            # d scale / d f_px: a focal error also tilts an off-axis ray
    if pixel is not None:
        if camera is None:
            raise InputError("range_from_known_size: `pixel` needs a CameraModel, not a focal")
        uv = np.asarray(pixel, dtype=float).reshape(-1)
        if uv.shape != (2,) or not np.all(np.isfinite(uv)):
            raise InputError(f"range_from_known_size: pixel must be (u, v) (got {pixel!r})")
        scale = _ray_scale(camera, uv)   # |(x, y, 1)|: depth -> distance along the ray
        h = 1e-6
        d_scale = (_ray_scale(camera.with_focal_scale(1 + h), uv)
                   - _ray_scale(camera.with_focal_scale(1 - h), uv)) / (2 * h * focal_px)
    range_m = z_m * scale
    d_focal = range_m / focal_px + z_m * d_scale        # d range / d f_px
    if from_image_plane:                                                   # (5.4) d = f + z
        if camera is None or camera.pixel_pitch_m is None:
            raise InputError("range_from_known_size: eq. 5.4 (from_image_plane) needs a "
                             "CameraModel with pixel_pitch_m")
        range_m += focal_px * camera.pixel_pitch_m
        d_focal += camera.pixel_pitch_m
    sigma_m = math.sqrt((d_focal * sigma_focal_px) ** 2
                        + (z_m * scale) ** 2 * ((sigma_size_m / size_m) ** 2
                                                + (sigma_size_px / size_px) ** 2))
    return range_m, sigma_m


def _ray_scale(camera: CameraModel, uv: np.ndarray) -> float:
    x, y = camera.normalized_from_pixels(uv)[0]
    return math.sqrt(1.0 + x * x + y * y)


def _finite(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"range_from_known_size: {name} must be a number (got {value!r})") \
            from exc
    if not math.isfinite(v):
        raise InputError(f"range_from_known_size: {name} must be finite (got {value})")
    return v


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        v = _finite(value, name)
        if v <= 0.0:
            raise InputError(f"known-size ranging: {name} must be positive (got {value})")
