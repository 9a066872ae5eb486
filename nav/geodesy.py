"""WGS84 latitude/longitude <-> UTM in one fixed zone, and grid vs true north.

PROJ (through pyproj) does the projection maths. A run picks one zone and keeps it even
when the robot crosses a zone edge, so the local ENU frame never jumps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import pyproj

from config.errors import InputError


@dataclass(frozen=True)
class UtmZone:
    """A UTM zone (1-60) and hemisphere ('N' or 'S')."""

    zone: int
    hemisphere: str = "N"

    def __post_init__(self) -> None:
        if not 1 <= int(self.zone) <= 60:
            raise InputError(f"utm.zone: must be 1..60 (got {self.zone!r})")
        if self.hemisphere not in ("N", "S"):
            raise InputError(f"utm.hemisphere: must be 'N' or 'S' (got {self.hemisphere!r})")

    @property
    def epsg(self) -> int:
        return (32600 if self.hemisphere == "N" else 32700) + int(self.zone)

    @property
    def central_meridian_deg(self) -> float:
        return -183.0 + 6.0 * int(self.zone)


def zone_for(lat_deg: float, lon_deg: float) -> UtmZone:
    """The standard zone of a point (without the Norway/Svalbard exceptions)."""
    zone = int(math.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    return UtmZone(zone, "N" if lat_deg >= 0.0 else "S")


@lru_cache(maxsize=16)
def _transformers(zone: UtmZone) -> tuple[pyproj.Transformer, pyproj.Transformer]:
    # Building a transformer costs milliseconds; a run uses one zone, so memoise per zone.
    forward = pyproj.Transformer.from_crs(4326, zone.epsg, always_xy=True)
    inverse = pyproj.Transformer.from_crs(zone.epsg, 4326, always_xy=True)
    return forward, inverse


def latlon_to_utm(lat_deg: float, lon_deg: float, zone: UtmZone) -> tuple[float, float]:
    """(easting_m, northing_m) of a WGS84 point in the given (fixed) zone."""
    easting, northing = _transformers(zone)[0].transform(lon_deg, lat_deg)
    return float(easting), float(northing)


def utm_to_latlon(easting_m: float, northing_m: float, zone: UtmZone) -> tuple[float, float]:
    """(lat_deg, lon_deg) on WGS84 of a UTM point in the given zone."""
    lon, lat = _transformers(zone)[1].transform(easting_m, northing_m)
    return float(lat), float(lon)


def grid_convergence_deg(easting_m: float, northing_m: float, zone: UtmZone) -> float:
    """Angle from true north to grid north, degrees clockwise, at a UTM point.

    Positive east of the central meridian in the northern hemisphere (about
    dlon * sin(lat)). A true heading becomes a grid heading by subtracting it.
    """
    # Finite difference along the meridian: where does "due true north" point on the grid?
    lat, lon = utm_to_latlon(easting_m, northing_m, zone)
    e1, n1 = latlon_to_utm(lat + 1e-4, lon, zone)
    e0, n0 = latlon_to_utm(lat - 1e-4, lon, zone)
    # Bearing of true north measured on the grid, clockwise from grid north.
    true_north_on_grid_deg = math.degrees(math.atan2(e1 - e0, n1 - n0))
    return -true_north_on_grid_deg


def true_to_grid_heading_deg(heading_true_deg: float, easting_m: float, northing_m: float,
                             zone: UtmZone) -> float:
    """A heading from true north turned into one from UTM grid north, in [0, 360)."""
    from nav.frames import wrap_heading_deg

    return float(wrap_heading_deg(heading_true_deg
                                  - grid_convergence_deg(easting_m, northing_m, zone)))
