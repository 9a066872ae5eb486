"""Properties of nav.geodesy: UTM round trips, fixed zones, convergence, heading references."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from config.errors import InputError
from nav.frames import bearing_deg, heading_difference_deg
from nav.geodesy import (
    LocalEnuFrame,
    UtmZone,
    compass_to_grid_heading_deg,
    grid_convergence_deg,
    latlon_to_utm,
    magnetic_to_true_heading_deg,
    true_to_grid_heading_deg,
    utm_to_latlon,
    zone_for,
)

LAT = st.floats(-79.5, 83.5)
LON = st.floats(-180.0, 179.999)
SETTINGS = settings(max_examples=60, deadline=None)


@SETTINGS
@given(LAT, LON)
def test_latlon_utm_round_trip(lat: float, lon: float) -> None:
    zone = zone_for(lat, lon)
    e, n = latlon_to_utm(lat, lon, zone)
    assert 100e3 < e < 900e3  # inside its own zone, easting stays near 500 km
    lat2, lon2 = utm_to_latlon(e, n, zone)
    assert abs(lat2 - lat) < 1e-9
    assert abs(math.remainder(lon2 - lon, 360.0)) < 1e-9


@SETTINGS
@given(LAT, LON)
def test_zone_for_contains_the_point(lat: float, lon: float) -> None:
    zone = zone_for(lat, lon)
    assert zone.hemisphere == ("N" if lat >= 0 else "S")
    dlon = math.remainder(lon - zone.central_meridian_deg, 360.0)
    assert -3.0 - 1e-9 <= dlon <= 3.0 + 1e-9


@SETTINGS
@given(st.floats(-75.0, 75.0), st.floats(-2.9, 2.9), st.integers(1, 60))
def test_convergence_sign_and_magnitude(lat: float, dlon: float, zone_number: int) -> None:
    zone = UtmZone(zone_number, "N" if lat >= 0 else "S")
    lon = zone.central_meridian_deg + dlon
    e, n = latlon_to_utm(lat, lon, zone)
    gamma = grid_convergence_deg(e, n, zone)
    approx = dlon * math.sin(math.radians(lat))
    # First-order formula; the next term is ~ dlon^3 sin(lat) cos^2(lat) / 3 (rad).
    assert abs(gamma - approx) <= 0.01 * abs(approx) + 1e-6
    if abs(approx) > 1e-3:
        assert math.copysign(1.0, gamma) == math.copysign(1.0, approx)


def test_convergence_examples() -> None:
    zone = UtmZone(33, "N")  # central meridian 15 E
    e, n = latlon_to_utm(52.0, 13.0, zone)  # west of the meridian: grid north is west of true
    assert grid_convergence_deg(e, n, zone) == pytest.approx(-2.0 * math.sin(math.radians(52)),
                                                             rel=2e-3)
    e, n = latlon_to_utm(0.0, 17.0, zone)  # on the equator grid and true north agree
    assert abs(grid_convergence_deg(e, n, zone)) < 1e-6


@SETTINGS
@given(st.floats(-70.0, 70.0), st.floats(-2.5, 2.5), st.integers(1, 60))
def test_due_true_north_in_grid_heading(lat: float, dlon: float, zone_number: int) -> None:
    # Walking due (true) north shows on the grid at the grid heading of true heading 0.
    zone = UtmZone(zone_number, "N" if lat >= 0 else "S")
    lon = zone.central_meridian_deg + dlon
    e0, n0 = latlon_to_utm(lat, lon, zone)
    e1, n1 = latlon_to_utm(lat + 1e-5, lon, zone)
    grid_bearing = bearing_deg(e1 - e0, n1 - n0)
    assert abs(heading_difference_deg(grid_bearing,
                                      true_to_grid_heading_deg(0.0, e0, n0, zone))) < 1e-4


def test_fixed_zone_across_a_zone_edge_is_continuous() -> None:
    # Zone 32 / 33 edge at 12 E; keep zone 32 while driving east over it.
    zone = zone_for(48.0, 11.99)
    assert zone.zone == 32
    lons = [11.998 + 0.0005 * k for k in range(9)]  # crosses 12.0
    assert zone_for(48.0, lons[-1]).zone == 33
    points = [latlon_to_utm(48.0, lon, zone) for lon in lons]
    steps = [math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(points, points[1:], strict=False)]
    expected = math.radians(0.0005) * 6_371_000 * math.cos(math.radians(48.0))
    assert max(steps) == pytest.approx(expected, rel=5e-3)
    assert min(steps) == pytest.approx(expected, rel=5e-3)
    for (e, n), lon in zip(points, lons, strict=True):
        lat2, lon2 = utm_to_latlon(e, n, zone)
        assert abs(lat2 - 48.0) < 1e-9 and abs(lon2 - lon) < 1e-9


@SETTINGS
@given(st.floats(0.0, 360.0, exclude_max=True), st.floats(-30.0, 30.0))
def test_magnetic_to_true_adds_east_declination(heading: float, declination: float) -> None:
    true = magnetic_to_true_heading_deg(heading, declination)
    assert 0.0 <= true < 360.0
    assert abs(heading_difference_deg(true, heading) - declination) < 1e-9


@SETTINGS
@given(st.floats(0.0, 360.0, exclude_max=True), st.floats(-30.0, 30.0), st.floats(-3.0, 3.0))
def test_compass_to_grid(heading: float, declination: float, convergence: float) -> None:
    grid = compass_to_grid_heading_deg(heading, declination, convergence)
    assert abs(heading_difference_deg(grid, heading) - (declination - convergence)) < 1e-9
    grid_true = compass_to_grid_heading_deg(heading, declination, convergence, is_true=True)
    assert abs(heading_difference_deg(grid_true, heading) + convergence) < 1e-9


def test_compass_to_grid_example() -> None:
    # Magnetic 80, declination 12 E -> true 92; 2 deg convergence -> grid 90.
    assert compass_to_grid_heading_deg(80.0, 12.0, 2.0) == pytest.approx(90.0)
    assert compass_to_grid_heading_deg(355.0, 10.0, 0.0) == pytest.approx(5.0)


@SETTINGS
@given(LAT, LON, st.floats(-500.0, 500.0), st.floats(-500.0, 500.0))
def test_local_frame_round_trip(lat: float, lon: float, dx: float, dy: float) -> None:
    frame = LocalEnuFrame.at(lat, lon)
    x0, y0 = frame.to_local(lat, lon)
    assert abs(x0) < 1e-6 and abs(y0) < 1e-6
    lat2, lon2 = frame.to_latlon(dx, dy)
    x, y = frame.to_local(lat2, lon2)
    assert abs(x - dx) < 1e-6 and abs(y - dy) < 1e-6


def test_local_frame_convergence_is_the_origin_one() -> None:
    frame = LocalEnuFrame.at(52.0, 13.0)
    assert frame.zone == UtmZone(33, "N")
    assert frame.convergence_deg == pytest.approx(
        grid_convergence_deg(frame.origin_e_m, frame.origin_n_m, frame.zone))
    assert frame.convergence_deg < 0.0


@pytest.mark.parametrize("zone, hemisphere", [(0, "N"), (61, "N"), (10, "X")])
def test_bad_zone_is_input_error(zone: int, hemisphere: str) -> None:
    with pytest.raises(InputError, match="utm"):
        UtmZone(zone, hemisphere)
