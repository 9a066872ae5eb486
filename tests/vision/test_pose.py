"""Properties of vision.pose: a view's camera pose from easting, northing, heading and the
mount, and the relative pose X2 = R X1 + T between two views (DESIGN.md, "Frames")."""

from __future__ import annotations

import math

import numpy as np
import pydantic
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.pose import CameraMount, CameraPose, camera_pose, relative_pose

finite = {"allow_nan": False, "allow_infinity": False}
headings = st.floats(0.0, 360.0, exclude_max=True, **finite)
points = st.tuples(*[st.floats(-100, 100, **finite)] * 3).map(np.array)

mounts = st.builds(
    CameraMount, forward_m=st.floats(-1, 1, **finite), left_m=st.floats(-1, 1, **finite),
    up_m=st.floats(0, 3, **finite), yaw_deg=st.floats(-180, 180, **finite),
    pitch_deg=st.floats(-60, 60, **finite), roll_deg=st.floats(-30, 30, **finite))


def enu_forward(heading_deg: float) -> np.ndarray:
    h = math.radians(heading_deg)
    return np.array([math.sin(h), math.cos(h), 0.0])


def enu_right(heading_deg: float) -> np.ndarray:
    h = math.radians(heading_deg)
    return np.array([math.cos(h), -math.sin(h), 0.0])


@settings(max_examples=60, deadline=None)
@given(heading=headings, e=st.floats(-1e3, 1e3, **finite), n=st.floats(-1e3, 1e3, **finite))
def test_level_camera_looks_along_the_heading(heading, e, n):
    pose = camera_pose(e, n, heading, CameraMount())
    r = pose.r_world_camera
    np.testing.assert_allclose(r[:, 2], enu_forward(heading), atol=1e-12)   # optical axis
    np.testing.assert_allclose(r[:, 0], enu_right(heading), atol=1e-12)     # image right
    np.testing.assert_allclose(r[:, 1], [0.0, 0.0, -1.0], atol=1e-12)       # image down
    np.testing.assert_allclose(pose.center_enu_m, [e, n, 0.0], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(heading=headings, mount=mounts)
def test_rotation_is_proper_orthonormal(heading, mount):
    r = camera_pose(0.0, 0.0, heading, mount).r_world_camera
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(heading=headings, mount=mounts, e=st.floats(-50, 50, **finite),
       n=st.floats(-50, 50, **finite))
def test_mount_offset_is_forward_left_up_in_the_body(heading, mount, e, n):
    centre = camera_pose(e, n, heading, mount).center_enu_m
    expected = (np.array([e, n, 0.0]) + mount.forward_m * enu_forward(heading)
                - mount.left_m * enu_right(heading) + [0.0, 0.0, mount.up_m])
    np.testing.assert_allclose(centre, expected, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(heading=headings, yaw=st.floats(-180, 180, **finite))
def test_mount_yaw_adds_to_the_heading(heading, yaw):
    turned = camera_pose(0.0, 0.0, heading, CameraMount(yaw_deg=yaw)).r_world_camera
    plain = camera_pose(0.0, 0.0, (heading + yaw) % 360.0, CameraMount()).r_world_camera
    np.testing.assert_allclose(turned, plain, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(heading=headings, pitch=st.floats(-80, 80, **finite))
def test_mount_pitch_is_positive_up(heading, pitch):
    axis = camera_pose(0.0, 0.0, heading, CameraMount(pitch_deg=pitch)).r_world_camera[:, 2]
    p = math.radians(pitch)
    np.testing.assert_allclose(axis, math.cos(p) * enu_forward(heading) + [0, 0, math.sin(p)],
                               atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(heading=headings, roll=st.floats(-80, 80, **finite))
def test_mount_roll_is_positive_right_side_down(heading, roll):
    r = camera_pose(0.0, 0.0, heading, CameraMount(roll_deg=roll)).r_world_camera
    q = math.radians(roll)
    np.testing.assert_allclose(r[:, 2], enu_forward(heading), atol=1e-12)  # axis unchanged
    np.testing.assert_allclose(r[:, 0], math.cos(q) * enu_right(heading) + [0, 0, -math.sin(q)],
                               atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(heading=headings, mount=mounts, turns=st.integers(-3, 3))
def test_headings_a_full_turn_apart_give_the_same_pose(heading, mount, turns):
    a = camera_pose(3.0, 4.0, heading, mount)
    b = camera_pose(3.0, 4.0, heading + 360.0 * turns, mount)
    np.testing.assert_allclose(a.r_world_camera, b.r_world_camera, atol=1e-9)
    np.testing.assert_allclose(a.center_enu_m, b.center_enu_m, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(heading=headings, mount=mounts, origin=st.tuples(st.floats(-1e6, 1e6, **finite),
                                                         st.floats(-1e7, 1e7, **finite)))
def test_origin_only_shifts_east_and_north(heading, mount, origin):
    e, n = 549793.625, 4118687.75
    local = camera_pose(e, n, heading, mount, origin_en=origin)
    direct = camera_pose(e - origin[0], n - origin[1], heading, mount)
    np.testing.assert_allclose(local.center_enu_m, direct.center_enu_m, atol=1e-6)
    np.testing.assert_array_equal(local.r_world_camera, direct.r_world_camera)


@settings(max_examples=60, deadline=None)
@given(heading=headings, mount=mounts, x=points)
def test_to_camera_inverts_camera_to_world(heading, mount, x):
    pose = camera_pose(5.0, -7.0, heading, mount)
    xc = pose.to_camera(x)
    assert xc.shape == (1, 3)
    np.testing.assert_allclose(pose.r_world_camera @ xc[0] + pose.center_enu_m, x, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(h1=headings, h2=headings, mount=mounts, x=points,
       c2=st.tuples(st.floats(-20, 20, **finite), st.floats(-20, 20, **finite)))
def test_relative_pose_maps_view1_coordinates_to_view2(h1, h2, mount, x, c2):
    first = camera_pose(0.0, 0.0, h1, mount)
    second = camera_pose(c2[0], c2[1], h2, mount)
    r, t = relative_pose(first, second)
    np.testing.assert_allclose(r @ first.to_camera(x)[0] + t, second.to_camera(x)[0], atol=1e-9)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    # T is where view 1's centre sits in view 2's frame.
    np.testing.assert_allclose(t, second.to_camera(first.center_enu_m)[0], atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(hs=st.tuples(headings, headings, headings), mount=mounts)
def test_relative_poses_compose_and_invert(hs, mount):
    p = [camera_pose(float(i), 2.0 * i, h, mount) for i, h in enumerate(hs)]
    r12, t12 = relative_pose(p[0], p[1])
    r23, t23 = relative_pose(p[1], p[2])
    r13, t13 = relative_pose(p[0], p[2])
    np.testing.assert_allclose(r23 @ r12, r13, atol=1e-12)
    np.testing.assert_allclose(r23 @ t12 + t23, t13, atol=1e-9)
    r21, t21 = relative_pose(p[1], p[0])
    np.testing.assert_allclose(r21, r12.T, atol=1e-12)
    np.testing.assert_allclose(t21, -r12.T @ t12, atol=1e-9)
    r11, t11 = relative_pose(p[0], p[0])
    np.testing.assert_allclose(r11, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(t11, 0.0, atol=1e-12)


def test_turning_right_moves_a_fixed_target_left_in_the_image():
    target = np.array([0.0, 10.0, 0.0])
    ahead = camera_pose(0.0, 0.0, 0.0, CameraMount()).to_camera(target)[0]
    right = camera_pose(0.0, 0.0, 10.0, CameraMount()).to_camera(target)[0]
    assert ahead[0] == pytest.approx(0.0, abs=1e-12)
    assert right[0] < 0.0            # camera x is image right


def test_camera_pose_is_a_plain_value():
    pose = CameraPose(center_enu_m=np.zeros(3), r_world_camera=np.eye(3))
    with pytest.raises(AttributeError):
        pose.center_enu_m = np.ones(3)


@pytest.mark.parametrize("bad", [{"pitch_deg": 91.0}, {"roll_deg": -181.0}, {"yaw_deg": 400.0},
                                 {"up_m": float("nan")}, {"height_m": 1.0}])
def test_invalid_mounts_are_refused(bad):
    with pytest.raises(pydantic.ValidationError):
        CameraMount(**bad)
