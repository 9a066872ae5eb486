"""Properties of vision.camera.CameraModel: back-projection and projection are inverse,
distortion means what OpenCV means by it, the unit helpers agree with the thesis's."""

from __future__ import annotations

import math

import numpy as np
import pydantic
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from vision.camera import CameraModel

finite = {"allow_nan": False, "allow_infinity": False}


@st.composite
def cameras(draw, distorted: bool = True) -> CameraModel:
    width = draw(st.integers(320, 1920))
    height = draw(st.integers(240, 1080))
    f = draw(st.floats(0.6, 2.0, **finite)) * width
    dist = (draw(st.floats(-0.3, 0.1, **finite)), draw(st.floats(-0.05, 0.1, **finite)),
            draw(st.floats(-2e-3, 2e-3, **finite)), draw(st.floats(-2e-3, 2e-3, **finite)),
            draw(st.floats(-0.02, 0.02, **finite))) if distorted else (0.0,) * 5
    camera = CameraModel(fx=f, fy=f * draw(st.floats(0.98, 1.02, **finite)),
                         cx=width / 2 + draw(st.floats(-20, 20, **finite)),
                         cy=height / 2 + draw(st.floats(-20, 20, **finite)),
                         width=width, height=height, distortion=dist)
    # A real lens's distortion is invertible over its image: the radial map r -> r (1 + k1
    # r^2 + k2 r^4 + k3 r^6) keeps a healthy slope out past the corners. Without that the
    # model folds over and no undistortion can be exact (a degenerate calibration).
    r_max = 1.5 * math.hypot(max(camera.cx, width - camera.cx) / camera.fx,
                             max(camera.cy, height - camera.cy) / camera.fy)
    r2 = np.linspace(0.0, r_max, 200) ** 2
    k1, k2, _, _, k3 = dist
    slope = 1 + 3 * k1 * r2 + 5 * k2 * r2 ** 2 + 7 * k3 * r2 ** 3
    assume(float(slope.min()) > 0.3)
    return camera


def brown(camera: CameraModel, xy: np.ndarray) -> np.ndarray:
    """OpenCV's Brown model written out (seed 003 eqs. 2.1-2.3 with k3 radial added)."""
    k1, k2, p1, p2, k3 = camera.distortion
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack((camera.fx * xd + camera.cx, camera.fy * yd + camera.cy))


def image_pixels(camera: CameraModel, fractions: np.ndarray) -> np.ndarray:
    """Pixels inside the image at the given (0..1, 0..1) fractions."""
    return fractions * [camera.width - 1, camera.height - 1]


fractions = st.lists(st.tuples(st.floats(0, 1, **finite), st.floats(0, 1, **finite)),
                     min_size=1, max_size=20).map(np.array)


@settings(max_examples=60, deadline=None)
@given(camera=cameras(), frac=fractions)
def test_pixel_to_normalised_and_back_is_identity(camera, frac):
    px = image_pixels(camera, frac)
    back = camera.pixels_from_normalized(camera.normalized_from_pixels(px))
    np.testing.assert_allclose(back, px, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(camera=cameras(), frac=fractions, depth=st.floats(0.5, 200, **finite))
def test_project_of_back_projected_ray_is_identity(camera, frac, depth):
    px = image_pixels(camera, frac)
    rays = camera.rays_from_pixels(px)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, rtol=1e-12)
    assert np.all(rays[:, 2] > 0)
    np.testing.assert_allclose(camera.project(rays * depth), px, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(camera=cameras(), frac=fractions)
def test_distortion_is_opencvs_brown_model(camera, frac):
    xy = camera.normalized_from_pixels(image_pixels(camera, frac))
    np.testing.assert_allclose(camera.pixels_from_normalized(xy), brown(camera, xy), atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(camera=cameras(distorted=False), frac=fractions)
def test_undistorted_fast_path_is_the_pinhole(camera, frac):
    px = image_pixels(camera, frac)
    xy = camera.normalized_from_pixels(px)
    np.testing.assert_allclose(xy, np.column_stack(((px[:, 0] - camera.cx) / camera.fx,
                                                    (px[:, 1] - camera.cy) / camera.fy)))
    np.testing.assert_allclose(brown(camera, xy), px, atol=1e-9)


def test_distortion_moves_corner_pixels_and_not_the_principal_point():
    cam = CameraModel(fx=800, fy=800, cx=320, cy=240, width=640, height=480,
                      distortion=(-0.3, 0.1, 0.0, 0.0, 0.0))
    centre = cam.normalized_from_pixels([[320.0, 240.0]])
    np.testing.assert_allclose(centre, [[0.0, 0.0]], atol=1e-12)
    corner = cam.normalized_from_pixels([[0.0, 0.0]])[0]
    pinhole = np.array([-320 / 800, -240 / 800])
    # Barrel distortion (k1 < 0) pulls the image in: the true ray is further out.
    assert np.all(np.abs(corner) > np.abs(pinhole) + 1e-3)


def test_project_refuses_points_behind_the_camera():
    cam = CameraModel(fx=800, fy=800, cx=320, cy=240, width=640, height=480)
    with pytest.raises(ValueError, match="behind"):
        cam.project([[0.0, 0.0, -1.0]])
    with pytest.raises(ValueError):
        cam.project([[1.0, 0.0, 0.0]])


@settings(max_examples=40, deadline=None)
@given(focal_mm=st.floats(3.5, 91, **finite), pitch_um=st.floats(1, 10, **finite))
def test_focal_in_mm_and_pixels_agree(focal_mm, pitch_um):
    cam = CameraModel.from_focal_mm(focal_mm, pitch_um, 640, 480)
    assert cam.fx == pytest.approx(focal_mm / (pitch_um * 1e-3), rel=1e-12)
    assert cam.focal_length_m() == pytest.approx(focal_mm * 1e-3, rel=1e-12)
    assert (cam.cx, cam.cy) == (319.5, 239.5)
    assert cam.horizontal_fov_deg() == pytest.approx(
        math.degrees(2 * math.atan(320 * pitch_um * 1e-6 / (focal_mm * 1e-3))), rel=1e-12)
    scaled = cam.with_focal_scale(1.1)
    assert (scaled.fx, scaled.fy) == pytest.approx((1.1 * cam.fx, 1.1 * cam.fy))
    assert (scaled.cx, scaled.cy, scaled.distortion, scaled.pixel_pitch_m) == \
        (cam.cx, cam.cy, cam.distortion, cam.pixel_pitch_m)


def test_focal_in_metres_needs_the_pixel_pitch():
    with pytest.raises(ValueError, match="pixel_pitch_m"):
        CameraModel(fx=800, fy=800, cx=320, cy=240, width=640, height=480).focal_length_m()


def test_contains_uses_pixel_edges_and_margin():
    cam = CameraModel(fx=800, fy=800, cx=320, cy=240, width=640, height=480)
    inside = cam.contains([[-0.5, -0.5], [639.5, 479.5], [320, 240], [-0.6, 0], [0, 480]])
    assert inside.tolist() == [True, True, True, False, False]
    assert cam.contains([[5.0, 5.0]], margin_px=10.0).tolist() == [False]
    assert cam.contains([[-3.0, 5.0]], margin_px=-5.0).tolist() == [True]


@pytest.mark.parametrize("bad", [
    {"fx": 0.0}, {"fy": -1.0}, {"fx": float("nan")}, {"cx": float("inf")}, {"width": 0},
    {"distortion": (0.0, 0.0)}, {"pixel_pitch_m": 0.0}, {"focal": 3.0},
])
def test_invalid_intrinsics_are_refused(bad):
    fields = {"fx": 800.0, "fy": 800.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480,
              **bad}
    with pytest.raises(pydantic.ValidationError):
        CameraModel(**fields)


@settings(max_examples=30, deadline=None)
@given(camera=cameras(), x=st.floats(-0.5, 0.5, **finite), y=st.floats(-0.4, 0.4, **finite))
def test_normalised_to_pixel_and_back_is_identity(camera, x, y):
    px = camera.pixels_from_normalized([[x, y]])
    assume(bool(camera.contains(px)[0]))
    np.testing.assert_allclose(camera.normalized_from_pixels(px), [[x, y]], atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(camera=st.one_of(cameras(), cameras(distorted=False)),
       u0=st.floats(-10, 600, **finite), v0=st.floats(-10, 400, **finite),
       nu=st.integers(1, 30), nv=st.integers(1, 30))
def test_rays_from_a_pixel_grid_are_rays_from_pixels_bit_for_bit(camera, u0, v0, nu, nv):
    # The renderer's supersampled patch: its images must not change by a bit.
    us = u0 + 0.25 * np.arange(nu) - 0.375
    vs = v0 + 0.25 * np.arange(nv) - 0.375
    gu, gv = np.meshgrid(us, vs)
    expected = camera.rays_from_pixels(np.column_stack((gu.ravel(), gv.ravel())))
    assert np.array_equal(camera.rays_from_pixel_grid(us, vs), expected)
