"""Sensor noise for uncertainty propagation (config/sensors.yaml).

Every value is a 1-sigma (DESIGN.md, "noise"). `avloc locate` takes a problem's missing
`sigma` fields from here.
"""

from __future__ import annotations

from dataclasses import field
from pathlib import Path
from typing import Any

import pydantic
from pydantic.dataclasses import dataclass

from config.loader import default_path, load_yaml
from vision.camera import STRICT_CONFIG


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


def load_sensors(path: str | Path | None = None) -> SensorNoise:
    """The `sensors:` section of a YAML file (default: the shipped config/sensors.yaml)."""
    return load_yaml(SensorNoise, path or default_path("sensors.yaml"), section="sensors")
