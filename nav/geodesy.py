"""WGS84 latitude/longitude <-> UTM in one fixed zone, and grid vs true north.

PROJ (through pyproj) does the projection maths. A run picks one zone and keeps it even
when the robot crosses a zone edge, so the local ENU frame never jumps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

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


def magnetic_to_true_heading_deg(heading_magnetic_deg: float, declination_deg: float) -> float:
    """A magnetic heading made true by adding the declination (east positive), [0, 360)."""
    from nav.frames import wrap_heading_deg

    return float(wrap_heading_deg(heading_magnetic_deg + declination_deg))


def compass_to_grid_heading_deg(heading_deg: float, declination_deg: float,
                                convergence_deg: float, is_true: bool = False) -> float:
    """A compass heading turned into a UTM grid heading, [0, 360).

    Magnetic -> true by adding the declination (skipped when the reading `is_true`), then
    true -> grid by subtracting the grid convergence (`grid_convergence_deg`).
    """
    from nav.frames import wrap_heading_deg

    true_deg = heading_deg if is_true else heading_deg + declination_deg
    return float(wrap_heading_deg(true_deg - convergence_deg))


@dataclass(frozen=True)
class LocalEnuFrame:
    """The run's local ENU frame: UTM in one fixed zone, minus an origin (metres).

    x = easting - origin_e_m, y = northing - origin_n_m; headings in this frame are grid
    headings, so compass readings need `compass_to_grid_heading_deg` with
    `convergence_deg` (taken at the origin: it changes by ~1e-5 deg per metre east).
    """

    zone: UtmZone
    origin_e_m: float = 0.0
    origin_n_m: float = 0.0

    @classmethod
    def at(cls, lat_deg: float, lon_deg: float, zone: UtmZone | None = None) -> LocalEnuFrame:
        """A frame with its origin at a WGS84 point (zone: that point's, unless given)."""
        zone = zone or zone_for(lat_deg, lon_deg)
        e, n = latlon_to_utm(lat_deg, lon_deg, zone)
        return cls(zone, e, n)

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        e, n = latlon_to_utm(lat_deg, lon_deg, self.zone)
        return e - self.origin_e_m, n - self.origin_n_m

    def to_latlon(self, x_m: float, y_m: float) -> tuple[float, float]:
        return utm_to_latlon(x_m + self.origin_e_m, y_m + self.origin_n_m, self.zone)

    @cached_property
    def convergence_deg(self) -> float:
        """Grid convergence at the origin (true north -> grid north, clockwise).

        Cached: it is asked for at every compass reading and costs two projections."""
        return grid_convergence_deg(self.origin_e_m, self.origin_n_m, self.zone)
