"""Pinhole camera with Brown distortion, in OpenCV's conventions.

Intrinsics fx, fy, cx, cy in pixels, pixel (u, v) from the top-left corner, distortion
(k1, k2, p1, p2, k3) in OpenCV's order and meaning (seed 003 eqs. 2.1-2.3 is the same
model). OpenCV does the distortion maths; this module only adapts shapes and units.

The thesis works in metres on the sensor: x' = (u - cx) * pixel_pitch and focal length
f = fx * pixel_pitch; the helpers below convert between that and pixels.
"""

from __future__ import annotations

import math
from typing import Annotated

import cv2
import numpy as np
import pydantic
from numpy.typing import ArrayLike, NDArray
from pydantic.dataclasses import dataclass

from config.errors import STRICT_CONFIG

Coefficient = Annotated[float, pydantic.Field(ge=-1e4, le=1e4)]

# Iterate undistortion to convergence: OpenCV's default is a fixed 5 iterations, which
# leaves sub-pixel errors towards the corners of a strongly distorted image.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass(config=STRICT_CONFIG, frozen=True)
class CameraModel:
    """Intrinsics, image size and Brown distortion of one camera."""

    # The upper bounds are far beyond any real camera; they keep the numbers finite.
    fx: float = pydantic.Field(gt=0, le=1e7, description="focal length, pixels (x)")
    fy: float = pydantic.Field(gt=0, le=1e7, description="focal length, pixels (y)")
    cx: float = pydantic.Field(ge=-1e6, le=1e6,
                               description="principal point, pixels from the left")
    cy: float = pydantic.Field(ge=-1e6, le=1e6,
                               description="principal point, pixels from the top")
    width: int = pydantic.Field(gt=0, le=100_000, description="image width, pixels")
    height: int = pydantic.Field(gt=0, le=100_000, description="image height, pixels")
    distortion: tuple[Coefficient, Coefficient, Coefficient, Coefficient, Coefficient] = (
        0.0, 0.0, 0.0, 0.0, 0.0)
    pixel_pitch_m: float | None = pydantic.Field(default=None, gt=0,
                                                 description="sensor pixel size, metres")

    @classmethod
    def from_focal_mm(cls, focal_mm: float, pixel_pitch_um: float, width: int, height: int,
                      distortion: tuple[float, ...] = (0.0,) * 5) -> CameraModel:
        """A camera given as the thesis gives it: focal length in mm and pixel size in um."""
        f_px = focal_mm * 1e-3 / (pixel_pitch_um * 1e-6)
        return cls(fx=f_px, fy=f_px, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0,
                   width=width, height=height, distortion=tuple(distortion),
                   pixel_pitch_m=pixel_pitch_um * 1e-6)

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> NDArray[np.float64]:
        return np.asarray(self.distortion, dtype=float)

    @property
    def has_distortion(self) -> bool:
        return any(c != 0.0 for c in self.distortion)

    def focal_length_m(self) -> float:
        """Focal length on the sensor in metres (needs pixel_pitch_m)."""
        if self.pixel_pitch_m is None:
            raise ValueError("camera.pixel_pitch_m is needed to express the focal length in m")
        return 0.5 * (self.fx + self.fy) * self.pixel_pitch_m

    def horizontal_fov_deg(self) -> float:
        return math.degrees(2.0 * math.atan2(self.width / 2.0, self.fx))

    def with_focal_scale(self, scale: float) -> CameraModel:
        """The same camera with fx and fy multiplied by `scale` (for focal uncertainty)."""
        return CameraModel(fx=self.fx * scale, fy=self.fy * scale, cx=self.cx, cy=self.cy,
                           width=self.width, height=self.height, distortion=self.distortion,
                           pixel_pitch_m=self.pixel_pitch_m)

    def normalized_from_pixels(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """Undistorted normalised image coordinates (x/z, y/z) of pixels, shape (N, 2)."""
        uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if not self.has_distortion:
            return np.column_stack(((uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy))
        out = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.matrix, self.dist_coeffs,
                                  criteria=_UNDISTORT_CRITERIA)
        return out.reshape(-1, 2)

    def pixels_from_normalized(self, normalized: ArrayLike) -> NDArray[np.float64]:
        """Distorted pixel coordinates of normalised image coordinates, shape (N, 2)."""
        xy = np.asarray(normalized, dtype=float).reshape(-1, 2)
        if not self.has_distortion:
            return np.column_stack((xy[:, 0] * self.fx + self.cx, xy[:, 1] * self.fy + self.cy))
        pts = np.column_stack((xy, np.ones(len(xy))))
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.matrix, self.dist_coeffs)
        return uv.reshape(-1, 2)

    def rays_from_pixels(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """Unit direction vectors in the camera frame through pixels, shape (N, 3)."""
        xy = self.normalized_from_pixels(pixels)
        rays = np.column_stack((xy, np.ones(len(xy))))
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def rays_from_pixel_grid(self, us: ArrayLike, vs: ArrayLike) -> NDArray[np.float64]:
        """rays_from_pixels of every (u, v) of the grid of columns `us` and rows `vs`, row
        by row (as np.meshgrid(us, vs) ravelled), shape (len(vs) * len(us), 3). Without
        distortion the normalised coordinates are worked out once a column and once a row
        (the same numbers: the same arithmetic on each), which for a supersampled patch
        saves most of the work."""
        u = np.asarray(us, dtype=float).reshape(-1)
        v = np.asarray(vs, dtype=float).reshape(-1)
        if self.has_distortion:
            gu, gv = np.meshgrid(u, v)
            return self.rays_from_pixels(np.column_stack((gu.ravel(), gv.ravel())))
        rays = np.empty((len(v), len(u), 3))
        rays[:, :, 0] = ((u - self.cx) / self.fx)[None, :]
        rays[:, :, 1] = ((v - self.cy) / self.fy)[:, None]
        rays[:, :, 2] = 1.0
        rays = rays.reshape(-1, 3)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        return rays

    def project(self, points_camera: ArrayLike) -> NDArray[np.float64]:
        """Pixels of camera-frame points, shape (N, 2); points need z > 0."""
        p = np.asarray(points_camera, dtype=float).reshape(-1, 3)
        if np.any(p[:, 2] <= 0.0):
            raise ValueError("cannot project a point at or behind the camera (z <= 0)")
        return self.pixels_from_normalized(p[:, :2] / p[:, 2:3])

    def contains(self, pixels: ArrayLike, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """Whether each pixel lies inside the image, `margin_px` from the edges (negative
        margins accept pixels slightly outside)."""
        uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
        return ((uv[:, 0] >= -0.5 + margin_px) & (uv[:, 0] <= self.width - 0.5 - margin_px)
                & (uv[:, 1] >= -0.5 + margin_px) & (uv[:, 1] <= self.height - 0.5 - margin_px))
