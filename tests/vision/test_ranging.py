"""Range from a target of known size (eqs. 5.2-5.4) and its first-order uncertainty."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from config.errors import InputError
from vision.camera import CameraModel
from vision.ranging import depth_from_known_size_m, range_from_known_size

finite = {"allow_nan": False, "allow_infinity": False}
THESIS_CAMERA = CameraModel.from_focal_mm(4.76, 5.6, 640, 480)   # section 5.3.1
DISTORTED = CameraModel(fx=900.0, fy=900.0, cx=320.0, cy=240.0, width=640, height=480,
                        distortion=(-0.2, 0.05, 0.0, 0.0, 0.0), pixel_pitch_m=5.6e-6)


@settings(max_examples=60, deadline=None)
@given(size_m=st.floats(0.2, 3.0, **finite), depth_m=st.floats(2.0, 150.0, **finite),
       focal_mm=st.floats(3.5, 91.0, **finite))
def test_on_axis_range_inverts_the_projection(size_m, depth_m, focal_mm):
    cam = CameraModel.from_focal_mm(focal_mm, 5.6, 640, 480)
    size_px = cam.fx * size_m / depth_m                                    # eq. 5.2 in pixels
    range_m, sigma_m = range_from_known_size(size_m, size_px, cam)
    assert range_m == pytest.approx(depth_m, rel=1e-12)
    assert sigma_m == 0.0
    # The thesis's all-metres form (5.3) gives the same depth.
    assert depth_from_known_size_m(size_m, size_px * 5.6e-6, cam.focal_length_m()) == \
        pytest.approx(depth_m, rel=1e-12)
    assert range_from_known_size(size_m, size_px, cam.fx)[0] == pytest.approx(depth_m,
                                                                              rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(x=st.floats(-8, 8, **finite), y=st.floats(-6, 6, **finite),
       z=st.floats(5, 60, **finite), size_m=st.floats(0.3, 2.0, **finite))
def test_off_axis_range_is_the_distance_along_the_ray(x, y, z, size_m):
    centre = np.array([x, y, z])
    pixel = DISTORTED.project(centre)[0]
    assume(bool(DISTORTED.contains(pixel)[0]))
    # A fronto-parallel disc at depth z spans f y / z pixels in an undistorted image
    # whatever its offset; distortion only moves where its centre appears.
    size_px = DISTORTED.fx * size_m / z
    range_m, _ = range_from_known_size(size_m, size_px, DISTORTED, pixel=pixel)
    assert range_m == pytest.approx(float(np.linalg.norm(centre)), rel=1e-9)


def test_eq_5_4_adds_the_focal_length():
    size_px = THESIS_CAMERA.fx * 1.0 / 4.6211
    z_m, _ = range_from_known_size(1.0, size_px, THESIS_CAMERA)
    d_m, _ = range_from_known_size(1.0, size_px, THESIS_CAMERA, from_image_plane=True)
    assert z_m == pytest.approx(4.6211, rel=1e-12)
    assert d_m - z_m == pytest.approx(4.76e-3, rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(size_m=st.floats(0.3, 2.0, **finite), size_px=st.floats(5, 300, **finite),
       s_px=st.floats(0, 3, **finite), s_f=st.floats(0, 40, **finite),
       s_m=st.floats(0, 0.05, **finite), image_plane=st.booleans())
def test_sigma_is_the_first_order_propagation(size_m, size_px, s_px, s_f, s_m, image_plane):
    cam = THESIS_CAMERA
    pixel = (500.0, 100.0)
    _, sigma = range_from_known_size(size_m, size_px, cam, sigma_size_px=s_px,
                                     sigma_focal_px=s_f, sigma_size_m=s_m, pixel=pixel,
                                     from_image_plane=image_plane)

    def rng(size, px, scale):
        return range_from_known_size(size, px, cam.with_focal_scale(scale), pixel=pixel,
                                     from_image_plane=image_plane)[0]

    h = 1e-6
    d_size = (rng(size_m * (1 + h), size_px, 1) - rng(size_m * (1 - h), size_px, 1)) / (
        2 * h * size_m)
    d_px = (rng(size_m, size_px * (1 + h), 1) - rng(size_m, size_px * (1 - h), 1)) / (
        2 * h * size_px)
    d_f = (rng(size_m, size_px, 1 + h) - rng(size_m, size_px, 1 - h)) / (2 * h * cam.fx)
    expected = math.sqrt((d_f * s_f) ** 2 + (d_size * s_m) ** 2 + (d_px * s_px) ** 2)
    assert sigma == pytest.approx(expected, rel=1e-5, abs=1e-12)
    # Without distortion, range = (y / y') sqrt(f^2 + du^2 + dv^2): d range / d f is
    # (y / y') f / sqrt(...), smaller than the on-axis y / y' because the ray tilts too.
    du, dv = pixel[0] - cam.cx, pixel[1] - cam.cy
    assert d_f == pytest.approx(size_m / size_px * cam.fx / math.sqrt(cam.fx ** 2 + du ** 2
                                                                      + dv ** 2)
                                + (cam.pixel_pitch_m if image_plane else 0.0), rel=1e-5)


def test_sigma_matches_monte_carlo():
    rng = np.random.default_rng(11)
    size_m, size_px, s_px, s_f = 1.0, 60.0, 1.5, 20.0
    cam = THESIS_CAMERA
    _, sigma = range_from_known_size(size_m, size_px, cam, sigma_size_px=s_px,
                                     sigma_focal_px=s_f)
    f = cam.fx + rng.normal(0, s_f, 20000)
    px = size_px + rng.normal(0, s_px, 20000)
    samples = f * size_m / px
    assert sigma == pytest.approx(float(np.std(samples)), rel=0.05)


@pytest.mark.parametrize("kwargs", [
    {"size_m": 0.0}, {"size_m": -1.0}, {"size_px": 0.0}, {"size_px": float("nan")},
    {"camera_or_focal_px": -5.0}, {"camera_or_focal_px": float("inf")},
    {"camera_or_focal_px": "abc"}, {"sigma_size_px": -1.0}, {"sigma_focal_px": float("nan")},
    {"camera_or_focal_px": 900.0, "pixel": (1.0, 2.0)},
    {"camera_or_focal_px": 900.0, "from_image_plane": True},
    {"camera_or_focal_px": CameraModel(fx=9, fy=9, cx=1, cy=1, width=3, height=3),
     "from_image_plane": True},
    {"pixel": (1.0,)},
])
def test_bad_input_is_an_input_error(kwargs):
    args = {"size_m": 1.0, "size_px": 50.0, "camera_or_focal_px": THESIS_CAMERA, **kwargs}
    with pytest.raises(InputError):
        range_from_known_size(**args)


def test_metre_form_rejects_non_positive_values():
    with pytest.raises(InputError):
        depth_from_known_size_m(1.0, 0.0, 4e-3)
