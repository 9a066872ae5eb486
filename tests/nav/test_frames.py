"""Properties of nav.frames: wrapping ranges, heading <-> yaw, rotations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nav.frames import (
    bearing_deg,
    heading_deg_to_yaw_rad,
    heading_difference_deg,
    rotation_world_body,
    rotation_world_camera,
    wrap_angle_rad,
    wrap_deg_180,
    wrap_heading_deg,
    yaw_rad_to_heading_deg,
)

ANGLES_DEG = st.floats(-7200.0, 7200.0, allow_nan=False)
ANGLES_RAD = st.floats(-100.0, 100.0, allow_nan=False)
SETTINGS = settings(max_examples=200, deadline=None)


def _same_angle_rad(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(math.remainder(a - b, 2.0 * math.pi)) <= tol


@SETTINGS
@given(ANGLES_RAD)
def test_wrap_angle_rad_range_and_equivalence(a: float) -> None:
    w = wrap_angle_rad(a)
    assert -math.pi < w <= math.pi
    assert _same_angle_rad(w, a)


@SETTINGS
@given(ANGLES_DEG)
def test_wrap_deg_180_and_heading_ranges(a: float) -> None:
    w = wrap_deg_180(a)
    h = wrap_heading_deg(a)
    assert -180.0 < w <= 180.0
    assert 0.0 <= h < 360.0
    assert abs(math.remainder(w - a, 360.0)) < 1e-9
    assert abs(math.remainder(h - a, 360.0)) < 1e-9


def test_wrap_boundaries() -> None:
    assert wrap_angle_rad(math.pi) == math.pi
    assert wrap_angle_rad(-math.pi) == math.pi
    assert wrap_deg_180(-180.0) == 180.0
    assert wrap_deg_180(180.0) == 180.0
    assert wrap_heading_deg(360.0) == 0.0
    assert wrap_heading_deg(-1e-15) == 0.0  # would round up to 360.0 without the guard
    np.testing.assert_allclose(wrap_angle_rad(np.array([3 * math.pi, -3 * math.pi])),
                               [math.pi, math.pi])


@SETTINGS
@given(st.floats(0.0, 360.0, exclude_max=True))
def test_heading_yaw_round_trip(heading_deg: float) -> None:
    yaw = heading_deg_to_yaw_rad(heading_deg)
    assert -math.pi < yaw <= math.pi
    back = yaw_rad_to_heading_deg(yaw)
    assert 0.0 <= back < 360.0
    assert abs(heading_difference_deg(back, heading_deg)) < 1e-9


@SETTINGS
@given(ANGLES_RAD)
def test_yaw_heading_round_trip(yaw: float) -> None:
    assert _same_angle_rad(heading_deg_to_yaw_rad(yaw_rad_to_heading_deg(yaw)), yaw)


def test_heading_yaw_fixed_points() -> None:
    # North is +y (yaw 90 deg), East is +x (yaw 0), clockwise heading = clockwise turn.
    assert math.isclose(heading_deg_to_yaw_rad(0.0), math.pi / 2)
    assert math.isclose(heading_deg_to_yaw_rad(90.0), 0.0, abs_tol=1e-15)
    assert math.isclose(heading_deg_to_yaw_rad(270.0), math.pi)
    assert math.isclose(yaw_rad_to_heading_deg(-math.pi / 2), 180.0)


@SETTINGS
@given(st.floats(0.0, 360.0, exclude_max=True), st.floats(0.0, 360.0, exclude_max=True))
def test_heading_difference_is_the_short_turn(to_deg: float, from_deg: float) -> None:
    d = heading_difference_deg(to_deg, from_deg)
    assert -180.0 < d <= 180.0
    assert abs(math.remainder(from_deg + d - to_deg, 360.0)) < 1e-9


def test_heading_difference_short_way_across_north_and_south() -> None:
    assert math.isclose(heading_difference_deg(-170.0, 170.0), 20.0)
    assert math.isclose(heading_difference_deg(10.0, 350.0), 20.0)
    assert math.isclose(heading_difference_deg(350.0, 10.0), -20.0)


@SETTINGS
@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_bearing_matches_yaw_of_the_vector(d_east: float, d_north: float) -> None:
    if math.hypot(d_east, d_north) < 1e-6:
        return
    b = bearing_deg(d_east, d_north)
    assert 0.0 <= b < 360.0
    assert _same_angle_rad(heading_deg_to_yaw_rad(b), math.atan2(d_north, d_east), 1e-9)


@SETTINGS
@given(ANGLES_RAD, st.floats(-1.5, 1.5), st.floats(-3.0, 3.0))
def test_rotation_world_body_is_a_rotation_with_forward_at_yaw(yaw, pitch, roll) -> None:
    r = rotation_world_body(yaw, pitch, roll)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert math.isclose(np.linalg.det(r), 1.0, rel_tol=1e-12)
    fwd = r @ np.array([1.0, 0.0, 0.0])
    # Forward points along yaw, tilted up by a positive pitch.
    np.testing.assert_allclose(fwd, [math.cos(yaw) * math.cos(pitch),
                                     math.sin(yaw) * math.cos(pitch), math.sin(pitch)],
                               atol=1e-12)


@SETTINGS
@given(st.floats(0.0, 360.0, exclude_max=True))
def test_camera_optical_axis_points_along_heading(heading_deg: float) -> None:
    axis = rotation_world_camera(heading_deg) @ np.array([0.0, 0.0, 1.0])
    assert abs(axis[2]) < 1e-12
    assert abs(heading_difference_deg(bearing_deg(axis[0], axis[1]), heading_deg)) < 1e-9
    down = rotation_world_camera(heading_deg) @ np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(down, [0.0, 0.0, -1.0], atol=1e-12)


@given(st.floats(-179.0, 179.0), st.floats(-89.0, 89.0), st.floats(-179.0, 179.0))
def test_mount_angles_invert_rotation_body_mount(yaw_deg: float, pitch_deg: float,
                                                 roll_deg: float) -> None:
    from nav.frames import mount_angles_from_rotation, rotation_body_mount

    back = mount_angles_from_rotation(rotation_body_mount(yaw_deg, pitch_deg, roll_deg))
    assert back == pytest.approx((yaw_deg, pitch_deg, roll_deg), abs=1e-6)


def test_pose_covariance_to_heading_is_the_conversions_jacobian() -> None:
    """Two poses' (x, y, yaw) covariance carried through yaw_rad_to_heading_deg by sampling
    agrees with pose_covariance_yaw_to_heading (the conversion is linear in yaw locally)."""
    from nav.frames import pose_covariance_yaw_to_heading, yaw_rad_to_heading_deg

    rng = np.random.default_rng(5)
    a = rng.normal(size=(6, 6))
    cov = a @ a.T * 1e-4
    mean = np.array([3.0, -2.0, 0.4, 10.0, 5.0, 1.1])
    draws = rng.multivariate_normal(mean, cov, 20000)
    as_heading = draws.copy()
    for k in (2, 5):
        as_heading[:, k] = yaw_rad_to_heading_deg(draws[:, k])
    expected = pose_covariance_yaw_to_heading(cov)
    scale = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))
    # every entry within 3 % of its row and column sigmas' product (sampling: ~1 %)
    assert np.all(np.abs(np.cov(as_heading.T) - expected) <= 0.03 * scale)
    assert np.all(np.diag(expected)[[2, 5]] > 100 * np.diag(cov)[[2, 5]])  # rad -> deg


_EDGES = [0.0, -0.0, 1e-300, -1e-300, 5e-324, -5e-324, 1e-17, -1e-17, 1e-14, -1e-14,
          180.0, -180.0, 360.0, -360.0, 720.0, 359.99999999999994, -359.99999999999994,
          math.pi, -math.pi, 2 * math.pi, 90.0, -90.0, 270.0, 1e10, -1e10, 1e300, -1e300,
          math.inf, -math.inf, math.nan]


@pytest.mark.parametrize("fn", [wrap_deg_180, wrap_heading_deg, heading_deg_to_yaw_rad,
                                yaw_rad_to_heading_deg])
def test_scalar_fast_paths_are_the_array_paths_bit_for_bit(fn) -> None:
    rng = np.random.default_rng(4)
    values = _EDGES + list(rng.uniform(-1e3, 1e3, 3000)) + list(rng.uniform(-10, 10, 3000)) \
        + list(rng.normal(0.0, 1e-12, 500))
    with np.errstate(invalid="ignore"):
        arrays = np.asarray(fn(np.array(values)), dtype=float)
        for v, expected in zip(values, arrays, strict=True):
            for scalar in (float(v), np.float64(v)):
                got = fn(scalar)
                assert type(got) is float
                assert np.array([got]).view(np.int64)[0] == np.array([expected]).view(
                    np.int64)[0] or (math.isnan(got) and math.isnan(expected)), (v, got)


def test_heading_difference_fast_path_is_the_array_path_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    to, frm = rng.uniform(-720, 720, 4000), rng.uniform(-720, 720, 4000)
    expected = heading_difference_deg(to, frm)
    got = np.array([heading_difference_deg(float(a), float(b)) for a, b in
                    zip(to, frm, strict=True)])
    assert np.array_equal(got.view(np.int64), np.asarray(expected).view(np.int64))
