"""The target: a disc with bright lines crossing at its centre, and its template.

The thesis's target (ch. 4, Fig. 4.1, the IARC target) is a 1 m black disc with two white
lines crossing at its centre. `TargetSpec` describes it and other circular targets of the
same family: any diameter, any number of lines (0 = a plain disc, 1 = a bar, 2 = a cross,
3 = a six-armed star), equally spaced in angle, of any width and reach.

Target-plane coordinates (x_t, y_t) are metres from the disc centre; seen from the front,
x_t points right and y_t up (vision.render places the plane in the world). Line k runs
through the centre at angle ``first_line_deg + k * 180 / line_count`` from x_t.
"""

from __future__ import annotations

import math

import numpy as np
import pydantic
from numpy.typing import ArrayLike, NDArray
from pydantic.dataclasses import dataclass

from config.errors import STRICT_CONFIG


@dataclass(config=STRICT_CONFIG, frozen=True)
class TargetSpec:
    """Geometry and reflectance of a circular target (defaults: the thesis's target)."""

    diameter_m: float = pydantic.Field(default=1.0, gt=0, description="disc diameter, m")
    line_count: int = pydantic.Field(default=2, ge=0, le=8,
                                     description="lines crossing at the centre (0 = plain)")
    line_width_m: float = pydantic.Field(default=0.1, ge=0, description="width of each line, m")
    line_reach: float = pydantic.Field(default=1.0, gt=0, le=1.0,
                                       description="how far the lines reach, fraction of radius")
    first_line_deg: float = pydantic.Field(default=0.0, ge=-360, le=360,
                                           description="angle of line 0 from the plane's x")
    disc_reflectance: float = pydantic.Field(default=0.04, ge=0, le=1)
    line_reflectance: float = pydantic.Field(default=0.85, ge=0, le=1)

    @pydantic.model_validator(mode="after")
    def _lines_fit(self) -> TargetSpec:
        if self.line_count > 0 and self.line_width_m >= 0.5 * self.diameter_m:
            raise ValueError("line_width_m must be under half the diameter")
        if self.line_count > 0 and self.line_reflectance <= self.disc_reflectance:
            raise ValueError("the lines must be brighter than the disc (line_reflectance)")
        return self

    @property
    def radius_m(self) -> float:
        return 0.5 * self.diameter_m

    @property
    def has_lines(self) -> bool:
        return self.line_count > 0 and self.line_width_m > 0

    @property
    def line_width_fraction(self) -> float:
        """Line width as a fraction of the diameter."""
        return self.line_width_m / self.diameter_m

    def line_angles_rad(self) -> NDArray[np.float64]:
        """Angle of each line from the plane's x axis, radians."""
        k = np.arange(self.line_count)
        return np.radians(self.first_line_deg) + k * math.pi / max(self.line_count, 1)

    def line_fraction_of_disc(self) -> float:
        """Fraction of the disc's area the lines cover (0 for a plain disc)."""
        if not self.has_lines:
            return 0.0
        xy = _unit_grid(800) * self.radius_m
        inside, line = membership(self, xy)
        return float(line[inside].mean())


def _unit_grid(n: int) -> NDArray[np.float64]:
    s = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    gx, gy = np.meshgrid(s, s)
    return np.stack((gx.ravel(), gy.ravel()), axis=1)


def membership(spec: TargetSpec, xy_m: ArrayLike) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """For target-plane points (..., 2) in metres: (inside the disc, on a line)."""
    xy = np.asarray(xy_m, dtype=float)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    inside = r2 <= spec.radius_m ** 2
    on_line = np.zeros(inside.shape, dtype=bool)
    if spec.has_lines:
        half_w = 0.5 * spec.line_width_m
        reach2 = (spec.line_reach * spec.radius_m) ** 2
        for a in spec.line_angles_rad():
            # distance from the line through the centre at angle a
            d = np.abs(-math.sin(a) * x + math.cos(a) * y)
            on_line |= d <= half_w
        on_line &= inside & (r2 <= reach2)
    return inside, on_line


def reflectance(spec: TargetSpec, xy_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Reflectance of the target at target-plane points, and whether each is on the disc."""
    inside, on_line = membership(spec, xy_m)
    value = np.where(on_line, spec.line_reflectance, spec.disc_reflectance)
    return value, inside


def template(spec: TargetSpec, size_px: int, *, supersample: int = 4,
             background: float = 0.5, rotation_deg: float = 0.0
             ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The target seen straight on, filling a `size_px` square: (image, coverage).

    `image` holds reflectance in [0, 1] (`background` outside the disc), antialiased by
    `supersample` x `supersample` samples per pixel; `coverage` is the fraction of each
    pixel covered by the disc. Pixel (i, j)'s centre is at ((j + 0.5), (i + 0.5)) in a
    square of side size_px whose centre is the disc centre; image rows run downwards, so
    the plane's y_t points up the image. `rotation_deg` turns the pattern about its centre
    (counter-clockwise as seen).
    """
    if size_px < 1:
        raise ValueError("template size must be at least 1 pixel")
    if supersample < 1:
        raise ValueError("supersample must be at least 1")
    n = size_px * supersample
    s = ((np.arange(n) + 0.5) / n - 0.5) * spec.diameter_m
    gx, gy = np.meshgrid(s, -s)  # y_t up = rows up
    c, sn = math.cos(math.radians(rotation_deg)), math.sin(math.radians(rotation_deg))
    xy = np.stack((c * gx + sn * gy, -sn * gx + c * gy), axis=-1)  # rotate the pattern by +rot
    value, inside = reflectance(spec, xy)
    value = np.where(inside, value, background)
    shape = (size_px, supersample, size_px, supersample)
    image = value.reshape(shape).mean(axis=(1, 3)).astype(np.float32)
    coverage = inside.reshape(shape).mean(axis=(1, 3)).astype(np.float32)
    return image, coverage
