"""vision/plausibility: a detection too small for where it is seen is no target."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.camera import CameraModel
from vision.detect_types import Detection
from vision.plausibility import could_be_target, first_plausible, max_range_m
from vision.pose import CameraMount, camera_pose

CAMERA = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480)
MOUNT = CameraMount(up_m=1.5)
D_M = 1.0


def _det(center: np.ndarray, diameter_px: float) -> Detection:
    return Detection(center_px=np.asarray(center, dtype=float), diameter_px=diameter_px,
                     axes_px=(diameter_px, diameter_px), angle_deg=0.0, score=0.9,
                     bbox=(0.0, 0.0, 1.0, 1.0), ellipse_center_px=np.asarray(center, float),
                     center_method="lines")


@settings(max_examples=200, deadline=None)
@given(st.floats(3.0, 150.0), st.floats(-15.0, 15.0), st.floats(0.5, 3.0),
       st.floats(-2.5, 2.5), st.floats(0.8, 1.2))
def test_a_target_standing_on_the_ground_passes(range_m: float, bearing_deg: float,
                                                center_up_m: float, pitch_deg: float,
                                                size_error: float) -> None:
    # a disc anywhere in view, its centre at least its radius above the ground (or on a
    # post), the robot pitched by less than the margin, its size read within 20 %
    mount = CameraMount(up_m=1.5, pitch_deg=pitch_deg)
    pose = camera_pose(0.0, 0.0, 0.0, mount)
    b = math.radians(bearing_deg)
    target = np.array([[range_m * math.sin(b), range_m * math.cos(b), center_up_m]])
    pc = pose.to_camera(target)[0]
    if pc[2] <= 0.5:
        return
    px = CAMERA.project(pc.reshape(1, 3))[0]
    d_px = size_error * CAMERA.fx * D_M / float(np.linalg.norm(pc))
    assert could_be_target(_det(px, d_px), CAMERA, MOUNT, D_M, tilt_margin_deg=3.0,
                           size_fraction=0.5)


def test_a_speck_far_below_the_horizon_is_not_the_target() -> None:
    # bench accuracy's 30.51 m false detection: 15 px, 231 px below the horizon
    speck = _det(np.array([128.4, 471.3]), 15.1)
    assert not could_be_target(speck, CAMERA, MOUNT, D_M, tilt_margin_deg=3.0,
                               size_fraction=0.5)
    # the true target of that frame, near the horizon
    assert could_be_target(_det(np.array([319.5, 263.3]), 31.7), CAMERA, MOUNT, D_M,
                           tilt_margin_deg=3.0, size_fraction=0.5)


def test_max_range_is_where_the_line_of_sight_meets_the_disc_height() -> None:
    # 10 deg below the horizon (no margin): the ray comes down 1.0 m over 1.0 / sin(10) m
    v = CAMERA.cy + CAMERA.fy * math.tan(math.radians(10.0))
    r = max_range_m(CAMERA, MOUNT, (CAMERA.cx, v), D_M, 0.0)
    assert abs(r - 1.0 / math.sin(math.radians(10.0))) < 1e-9
    assert max_range_m(CAMERA, MOUNT, (CAMERA.cx, CAMERA.cy - 5.0), D_M, 0.0) == math.inf
    # within the margin of the horizon: no bound
    assert max_range_m(CAMERA, MOUNT, (CAMERA.cx, v), D_M, 10.5) == math.inf


def test_the_best_plausible_candidate_is_taken() -> None:
    speck, target = _det(np.array([128.4, 471.3]), 15.1), _det(np.array([319.5, 263.3]), 31.7)
    kw = {"tilt_margin_deg": 3.0, "size_fraction": 0.5}
    assert first_plausible([speck, target], CAMERA, MOUNT, D_M, **kw) is target
    assert first_plausible([target, speck], CAMERA, MOUNT, D_M, **kw) is target
    assert first_plausible([speck], CAMERA, MOUNT, D_M, **kw) is None
    assert first_plausible([], CAMERA, MOUNT, D_M, **kw) is None
