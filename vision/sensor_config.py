"""Sensor noise for uncertainty propagation (config/sensors.yaml).

Every value is a 1-sigma (DESIGN.md, "noise"). `avloc locate` takes a problem's missing
`sigma` fields from here; loading from a file is config.compose.load_sensors.
"""

from __future__ import annotations

from dataclasses import field
from typing import Any

import pydantic
from pydantic.dataclasses import dataclass

from config.errors import STRICT_CONFIG


@dataclass(config=STRICT_CONFIG, frozen=True)
class GpsNoise:
    sigma_position_m: float = pydantic.Field(default=0.5, ge=0.0)


@dataclass(config=STRICT_CONFIG, frozen=True)
class CompassNoise:
    sigma_heading_deg: float = pydantic.Field(default=0.25, ge=0.0)


@dataclass(config=STRICT_CONFIG, frozen=True)
class CameraNoise:
    sigma_pixel_px: float = pydantic.Field(default=0.5, ge=0.0)
    sigma_focal_px: float | None = pydantic.Field(default=None, ge=0.0)


@dataclass(config=STRICT_CONFIG, frozen=True)
class SensorNoise:
    gps: GpsNoise = field(default_factory=GpsNoise)
    compass: CompassNoise = field(default_factory=CompassNoise)
    camera: CameraNoise = field(default_factory=CameraNoise)

    def locate_sigma(self) -> dict[str, Any]:
        """The `sigma` object of an `avloc locate` problem (vision.locate.SigmaSpec)."""
        out: dict[str, Any] = {"position_m": self.gps.sigma_position_m,
                               "heading_deg": self.compass.sigma_heading_deg,
                               "pixel": self.camera.sigma_pixel_px}
        if self.camera.sigma_focal_px is not None:
            out["focal_px"] = self.camera.sigma_focal_px
        return out

