"""Triangulation from N views: exactness on synthetic scenes, refinement, degeneracies."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from config.errors import DegenerateGeometryError, InputError
from nav.frames import bearing_deg
from vision.camera import CameraModel
from vision.pose import CameraMount, CameraPose, camera_pose, relative_pose
from vision.triangulate import (
    Triangulation,
    _condition_sym3,
    _make_views,
    _project_view,
    parallel_stereo,
    triangulate_batch,
    triangulate_points_batch,
    triangulate_views,
    two_view_depths,
    two_view_depths_lstsq,
)

PLAIN = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480)
DISTORTED = CameraModel(fx=900.0, fy=910.0, cx=322.0, cy=236.0, width=640, height=480,
                        distortion=(-0.25, 0.08, 1e-3, -1.5e-3, -0.01))
MOUNT = CameraMount(forward_m=0.3, left_m=-0.1, up_m=1.5, yaw_deg=4.0, pitch_deg=-3.0,
                    roll_deg=1.0)

finite = {"allow_nan": False, "allow_infinity": False}


def pixels_of(target: np.ndarray, cameras, poses) -> np.ndarray:
    return np.vstack([cam.project(pose.to_camera(target)) for cam, pose in zip(cameras, poses,
                                                                                 strict=True)])


TWO_VIEWS = st.integers(2, 2)


@st.composite
def scenes(draw, n_views=TWO_VIEWS, distortion: bool = False, mount: bool = False):
    """A target 5-80 m away seen from n views spread along a path, each camera aimed
    roughly at it; returns (cameras, poses, target). Views that do not see the target
    inside the image, or too narrow a triangulation angle, are rejected."""
    n = draw(n_views)
    range_m = draw(st.floats(5.0, 80.0, **finite))
    bearing = draw(st.floats(0.0, 360.0, **finite))
    target = np.array([range_m * math.sin(math.radians(bearing)),
                       range_m * math.cos(math.radians(bearing)),
                       draw(st.floats(-1.0, 3.0, **finite))])
    cam = DISTORTED if distortion else PLAIN
    mnt = CameraMount(
        forward_m=draw(st.floats(-0.5, 0.5, **finite)), left_m=draw(st.floats(-0.5, 0.5, **finite)),
        up_m=draw(st.floats(0.0, 2.0, **finite)), yaw_deg=draw(st.floats(-20, 20, **finite)),
        pitch_deg=draw(st.floats(-5, 5, **finite)), roll_deg=draw(st.floats(-5, 5, **finite)),
    ) if mount else CameraMount()
    path_dir = math.radians(draw(st.floats(0.0, 360.0, **finite)))
    spacing = draw(st.floats(0.1, 0.3, **finite)) * range_m
    poses = []
    for i in range(n):
        s = spacing * (i - (n - 1) / 2.0) + draw(st.floats(-0.2, 0.2, **finite))
        e, nn = s * math.cos(path_dir), s * math.sin(path_dir)
        aim = float(bearing_deg(target[0] - e, target[1] - nn)) - mnt.yaw_deg
        heading = (aim + draw(st.floats(-8.0, 8.0, **finite))) % 360.0
        poses.append(camera_pose(e, nn, heading, mnt))
    cameras = [cam] * n
    rays = [(p.center_enu_m - target) / np.linalg.norm(p.center_enu_m - target) for p in poses]
    assume(min(a @ b for a in rays for b in rays) < math.cos(math.radians(2.0)))
    for pose in poses:
        pc = pose.to_camera(target)[0]
        assume(pc[2] > 1.0)
        assume(bool(cam.contains(cam.project(pc), margin_px=5.0)[0]))
    return cameras, poses, target


def assert_exact(result: Triangulation, target, poses) -> None:
    np.testing.assert_allclose(result.point_enu_m, target, atol=1e-6, rtol=0)
    ranges = [np.linalg.norm(target - p.center_enu_m) for p in poses]
    depths = [p.to_camera(target)[0, 2] for p in poses]
    np.testing.assert_allclose(result.ranges_m, ranges, atol=1e-6, rtol=0)
    np.testing.assert_allclose(result.depths_m, depths, atol=1e-6, rtol=0)
    assert result.reprojection_rms_px < 1e-6
    assert result.residuals_px.shape == (len(poses), 2)


CASES = [(False, False), (True, False), (False, True), (True, True)]
CASE_IDS = ["pinhole", "distortion", "mount", "distortion+mount"]


@pytest.mark.parametrize(("distortion", "mount"), CASES, ids=CASE_IDS)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_two_views_noise_free_triangulate_to_truth(distortion, mount, data):
    cameras, poses, target = data.draw(scenes(distortion=distortion, mount=mount))
    result = triangulate_views(cameras, poses, pixels_of(target, cameras, poses),
                               min_angle_deg=0.5)
    assert_exact(result, target, poses)


@pytest.mark.parametrize(("distortion", "mount"), CASES, ids=CASE_IDS)
@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_n_views_noise_free_triangulate_to_truth(distortion, mount, data):
    cameras, poses, target = data.draw(scenes(n_views=st.integers(3, 8), distortion=distortion,
                                              mount=mount))
    result = triangulate_views(cameras, poses, pixels_of(target, cameras, poses),
                               min_angle_deg=0.5)
    assert_exact(result, target, poses)


@settings(max_examples=40, deadline=None)
@given(scene=scenes(n_views=st.integers(2, 5), distortion=True, mount=True))
def test_linear_step_alone_is_exact_without_noise(scene):
    cameras, poses, target = scene
    result = triangulate_views(cameras, poses, pixels_of(target, cameras, poses),
                               min_angle_deg=0.5, refine=False)
    np.testing.assert_allclose(result.point_enu_m, target, atol=1e-6, rtol=0)


@settings(max_examples=25, deadline=None)
@given(scene=scenes(n_views=st.integers(2, 4), mount=True))
def test_a_different_camera_per_view(scene):
    _, poses, target = scene
    cameras = [PLAIN.with_focal_scale(0.9 + 0.1 * i) for i in range(len(poses))]
    assume(all(bool(c.contains(c.project(p.to_camera(target)), 1.0)[0])
               for c, p in zip(cameras, poses, strict=True)))
    result = triangulate_views(cameras, poses, pixels_of(target, cameras, poses),
                               min_angle_deg=0.5)
    assert_exact(result, target, poses)


@settings(max_examples=25, deadline=None)
@given(scene=scenes(n_views=st.integers(3, 5), mount=True))
def test_mixed_distorted_and_plain_cameras(scene):
    _, poses, target = scene
    pool = [DISTORTED, PLAIN, DISTORTED.with_focal_scale(1.05), PLAIN.with_focal_scale(0.95)]
    cameras = [pool[i % len(pool)] for i in range(len(poses))]
    assume(all(bool(c.contains(c.project(p.to_camera(target)), 1.0)[0])
               for c, p in zip(cameras, poses, strict=True)))
    result = triangulate_views(cameras, poses, pixels_of(target, cameras, poses),
                               min_angle_deg=0.5)
    assert_exact(result, target, poses)


def test_refined_estimate_has_the_cramer_rao_covariance():
    """With Gaussian pixel noise the refined point is the maximum-likelihood estimate: its
    scatter matches sigma^2 (J^T J)^-1 and its normalised squared error averages 3. The
    linear (midpoint) step weighs rays in metres, not pixels, so with one view four times
    further away than the other it is far from efficient."""
    rng = np.random.default_rng(2024)
    target = np.array([2.0, 12.0, 1.0])
    poses = [camera_pose(e, n, float(bearing_deg(target[0] - e, target[1] - n)), MOUNT)
             for e, n in ((-1.0, 8.0), (3.0, -30.0))]
    cameras = [DISTORTED] * 2
    truth_px = pixels_of(target, cameras, poses)
    jac = np.vstack([np.reshape(_project_view(v, *target)[3], (2, 3))
                     for v in _make_views(cameras, poses)])
    sigma_px = 0.5
    cov = sigma_px ** 2 * np.linalg.inv(jac.T @ jac)
    trials = 1500
    noise = rng.normal(0.0, sigma_px, (trials,) + truth_px.shape)

    def errors(refine: bool) -> np.ndarray:
        return np.array([triangulate_views(cameras, poses, truth_px + e, refine=refine)
                         .point_enu_m - target for e in noise])

    refined = errors(True)
    nees = np.einsum("ki,ij,kj->k", refined, np.linalg.inv(cov), refined)
    assert float(np.mean(nees)) == pytest.approx(3.0, abs=0.25)   # sd of the mean ~0.06
    np.testing.assert_allclose(np.sqrt(np.diag(np.cov(refined.T))), np.sqrt(np.diag(cov)),
                               rtol=0.08)
    assert np.all(np.abs(refined.mean(axis=0)) < 4 * np.sqrt(np.diag(cov) / trials) + 1e-3)
    linear = errors(False)
    assert float(np.mean(np.einsum("ki,ij,kj->k", linear, np.linalg.inv(cov), linear))) > 6.0


@settings(max_examples=30, deadline=None)
@given(scene=scenes(n_views=st.integers(2, 5), distortion=True, mount=True),
       seed=st.integers(0, 2**31 - 1))
def test_noisy_solution_is_equivariant_and_order_free(scene, seed):
    """Moving the whole world rigidly moves the answer with it, and the order of the
    views does not matter (with noisy pixels, so the answer is a true least squares)."""
    cameras, poses, target = scene
    rng = np.random.default_rng(seed)
    noisy = pixels_of(target, cameras, poses) + rng.normal(0.0, 1.0, (len(poses), 2))
    base = triangulate_views(cameras, poses, noisy, min_angle_deg=0.5)
    rot, shift = random_rotation(rng), rng.uniform(-1e3, 1e3, 3)
    moved = [CameraPose(center_enu_m=rot @ p.center_enu_m + shift,
                        r_world_camera=rot @ p.r_world_camera) for p in poses]
    result = triangulate_views(cameras, moved, noisy, min_angle_deg=0.5)
    np.testing.assert_allclose(result.point_enu_m, rot @ base.point_enu_m + shift, atol=1e-6)
    np.testing.assert_allclose(result.ranges_m, base.ranges_m, rtol=1e-9)
    order = rng.permutation(len(poses))
    shuffled = triangulate_views([cameras[i] for i in order], [poses[i] for i in order],
                                 noisy[order], min_angle_deg=0.5)
    np.testing.assert_allclose(shuffled.point_enu_m, base.point_enu_m, atol=1e-9)
    np.testing.assert_allclose(shuffled.residuals_px, base.residuals_px[order], atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(scene=scenes(n_views=st.integers(2, 5), distortion=True, mount=True),
       seed=st.integers(0, 2**31 - 1))
def test_refinement_lowers_the_reprojection_error_and_reports_it(scene, seed):
    cameras, poses, target = scene
    noisy = pixels_of(target, cameras, poses) + np.random.default_rng(seed).normal(
        0.0, 1.0, (len(poses), 2))
    linear = triangulate_views(cameras, poses, noisy, min_angle_deg=0.5, refine=False)
    refined = triangulate_views(cameras, poses, noisy, min_angle_deg=0.5)
    assert refined.reprojection_rms_px <= linear.reprojection_rms_px + 1e-9
    # The residuals are what the camera model says they are.
    reproj = pixels_of(refined.point_enu_m, cameras, poses)
    np.testing.assert_allclose(refined.residuals_px, noisy - reproj, atol=1e-9)
    assert refined.reprojection_rms_px == pytest.approx(
        math.sqrt(np.mean(np.sum(refined.residuals_px ** 2, axis=1))), rel=1e-9)
    # At the minimum the gradient J^T r vanishes: nudging the point never lowers the cost.
    cost = np.sum(refined.residuals_px ** 2)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            nudged = refined.point_enu_m + sign * 1e-4 * np.eye(3)[axis]
            assert np.sum((noisy - pixels_of(nudged, cameras, poses)) ** 2) >= cost - 1e-9


@settings(max_examples=40, deadline=None)
@given(scene=scenes(n_views=st.integers(2, 4), distortion=True, mount=True))
def test_triangulation_angle_is_the_widest_pair_at_the_target(scene):
    cameras, poses, target = scene
    result = triangulate_views(cameras, poses, pixels_of(target, cameras, poses),
                               min_angle_deg=0.5)
    rays = [(p.center_enu_m - target) / np.linalg.norm(p.center_enu_m - target) for p in poses]
    widest = max(math.degrees(math.acos(np.clip(a @ b, -1, 1))) for a in rays for b in rays)
    assert result.triangulation_angle_deg == pytest.approx(widest, abs=1e-6)


@settings(max_examples=40, deadline=None)
@given(scene=scenes(n_views=st.integers(2, 4), distortion=True, mount=True))
def test_projection_and_its_jacobian_match_the_camera_model(scene):
    cameras, poses, target = scene
    expected = pixels_of(target, cameras, poses)
    step = 1e-5
    for view, pose, px in zip(_make_views(cameras, poses), poses, expected, strict=True):
        u, v, depth, jac = _project_view(view, *target)
        np.testing.assert_allclose((u, v), px, atol=1e-9)
        assert depth == pytest.approx(pose.to_camera(target)[0, 2], rel=1e-12)
        for axis in range(3):
            e = step * np.eye(3)[axis]
            plus = _project_view(view, *(target + e), jacobian=False)
            minus = _project_view(view, *(target - e), jacobian=False)
            numeric = ((plus[0] - minus[0]) / (2 * step), (plus[1] - minus[1]) / (2 * step))
            np.testing.assert_allclose((jac[axis], jac[3 + axis]), numeric, rtol=1e-5,
                                       atol=1e-6)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), log_cond=st.floats(0.0, 11.0, allow_nan=False),
       scale=st.floats(1e-3, 1e6, allow_nan=False))
def test_closed_form_condition_number_matches_numpy(seed, log_cond, scale):
    rng = np.random.default_rng(seed)
    q = random_rotation(rng)
    eig = scale * np.array([1.0, 10 ** (log_cond * rng.uniform()), 10 ** log_cond])
    m = q @ np.diag(eig) @ q.T
    got = _condition_sym3(m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2])
    assert got == pytest.approx(np.linalg.cond(m), rel=1e-3)


def test_condition_number_of_singular_and_indefinite_matrices_is_infinite():
    assert _condition_sym3(1.0, 0.0, 0.0, 1.0, 0.0, 0.0) == math.inf
    assert _condition_sym3(1.0, 0.0, 0.0, -1.0, 0.0, 1.0) == math.inf
    assert _condition_sym3(2.0, 0.0, 0.0, 2.0, 0.0, 2.0) == 1.0
    assert _condition_sym3(np.nan, 0.0, 0.0, 1.0, 0.0, 1.0) == math.inf


# ---- the linear batch -------------------------------------------------------------------

def test_batch_matches_the_linear_step_and_flags_parallel_rays():
    rng = np.random.default_rng(7)
    problems, centers, directions = [], [], []
    for _ in range(30):
        target = rng.uniform([-20, 10, 0], [20, 60, 2])
        poses = [camera_pose(x, 0.0, float(bearing_deg(target[0] - x, target[1])), MOUNT)
                 for x in (-3.0, 0.5, 3.0)]
        px = pixels_of(target, [PLAIN] * 3, poses) + rng.normal(0, 0.7, (3, 2))
        problems.append(triangulate_views([PLAIN] * 3, poses, px, refine=False).point_enu_m)
        rays = PLAIN.rays_from_pixels(px)
        centers.append([p.center_enu_m for p in poses])
        directions.append([p.r_world_camera @ r * 3.0 for p, r in zip(poses, rays, strict=True)])
    centers.append([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    directions.append([[0, 1, 0]] * 3)
    out = triangulate_points_batch(np.array(centers), np.array(directions))
    assert out.shape == (31, 3)
    np.testing.assert_allclose(out[:30], np.array(problems), atol=1e-9)
    assert np.all(np.isnan(out[30]))


def test_batch_rejects_bad_shapes():
    with pytest.raises(InputError):
        triangulate_points_batch(np.zeros((4, 2, 3)), np.zeros((4, 3, 3)))
    with pytest.raises(DegenerateGeometryError):
        triangulate_points_batch(np.zeros((4, 1, 3)), np.ones((4, 1, 3)))


@pytest.mark.parametrize("camera", [PLAIN, DISTORTED], ids=["plain", "distorted"])
def test_refined_batch_matches_triangulate_views_row_by_row(camera):
    # Monte-Carlo-like draws: 1-degree compass noise, 0.5 m GPS noise, 2 % focal noise,
    # 0.5 px pixel noise about a 2 m baseline at 20 m; a few draws are degenerate.
    rng = np.random.default_rng(5)
    target = np.array([3.0, 20.0, 0.5])
    nominal = [camera_pose(0.0, 0.0, 10.0, MOUNT), camera_pose(2.0, 0.0, 5.0, MOUNT)]
    truth_px = pixels_of(target, [camera] * 2, nominal)
    centers, rotations, pixels, scales, expected = [], [], [], [], []
    for _ in range(300):
        poses = [camera_pose(e + rng.normal(0, 0.5), rng.normal(0, 0.5), h + rng.normal(0, 1.0),
                             MOUNT) for e, h in ((0.0, 10.0), (2.0, 5.0))]
        scale = 1.0 + rng.normal(0.0, 0.02)
        px = truth_px + rng.normal(0.0, 0.5, (2, 2))
        centers.append([p.center_enu_m for p in poses])
        rotations.append([p.r_world_camera for p in poses])
        pixels.append(px)
        scales.append(scale)
        cam = camera.with_focal_scale(scale)
        try:
            expected.append(triangulate_views([cam, cam], poses, px, min_angle_deg=0.0,
                                              max_condition=math.inf).point_enu_m)
        except DegenerateGeometryError:
            expected.append([np.nan] * 3)
    expected = np.array(expected)
    out = triangulate_batch(camera, np.array(centers), np.array(rotations), np.array(pixels),
                            focal_scale=np.array(scales))
    assert out.shape == (300, 3)
    assert 0 < np.count_nonzero(np.isnan(expected[:, 0])) < 60     # some degenerate draws
    np.testing.assert_array_equal(np.isnan(out), np.isnan(expected))
    np.testing.assert_allclose(out, expected, atol=1e-9, equal_nan=True)
    linear = triangulate_batch(camera, np.array(centers), np.array(rotations), np.array(pixels),
                               focal_scale=np.array(scales), refine=False)
    good = ~np.isnan(expected[:, 0])
    assert np.max(np.abs(linear[good] - expected[good])) > 1e-3   # refinement did something


def test_refined_batch_rejects_bad_shapes():
    c, r, px = np.zeros((4, 2, 3)), np.tile(np.eye(3), (4, 2, 1, 1)), np.zeros((4, 2, 2))
    with pytest.raises(InputError):
        triangulate_batch(PLAIN, c, r[:, :, :2], px)
    with pytest.raises(InputError):
        triangulate_batch(PLAIN, c, r, px[:3])
    with pytest.raises(InputError):
        triangulate_batch(PLAIN, c, r, px, focal_scale=np.ones(3))
    with pytest.raises(DegenerateGeometryError):
        triangulate_batch(PLAIN, c[:, :1], r[:, :1], px[:, :1])


# ---- the thesis's two-view forms --------------------------------------------------------

def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_two_view_depths_recovers_both_depths(seed):
    rng = np.random.default_rng(seed)
    x1 = rng.uniform([-5, -5, 2], [5, 5, 50])
    rot = random_rotation(rng)
    t = rng.uniform(-3, 3, 3)
    x2 = rot @ x1 + t
    assume(x2[2] > 0.5)
    m1, m2 = x1 / x1[2], x2 / x2[2]
    angle = math.acos(np.clip((rot @ m1) @ m2 / np.linalg.norm(rot @ m1) / np.linalg.norm(m2),
                              -1, 1))
    assume(angle > 1e-3)
    z1, z2 = two_view_depths(m1, m2, rot, t)
    assert z1 == pytest.approx(x1[2], rel=1e-7)
    assert z2 == pytest.approx(x2[2], rel=1e-7)
    np.testing.assert_allclose(two_view_depths_lstsq(m1, m2, rot, t), (z1, z2), rtol=1e-7)
    # Taking (x'/f, y'/f) as a 2-vector means the same as (x'/f, y'/f, 1).
    assert two_view_depths(m1[:2], m2[:2], rot, t) == pytest.approx((z1, z2), rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(scene=scenes(mount=True))
def test_two_view_depths_agrees_with_triangulate_views(scene):
    cameras, poses, target = scene
    px = pixels_of(target, cameras, poses)
    rot, t = relative_pose(poses[0], poses[1])
    m = PLAIN.normalized_from_pixels(px)
    z1, z2 = two_view_depths(m[0], m[1], rot, t)
    result = triangulate_views(cameras, poses, px, min_angle_deg=0.5)
    np.testing.assert_allclose((z1, z2), result.depths_m, rtol=1e-9)


def test_two_view_depths_rejects_parallel_rays_and_bad_input():
    with pytest.raises(DegenerateGeometryError):
        two_view_depths([0.1, 0.0, 1.0], [0.1, 0.0, 1.0], np.eye(3), [-1.0, 0, 0])
    with pytest.raises(InputError):
        two_view_depths([0.1, np.nan], [0.1, 0.0], np.eye(3), [-1.0, 0, 0])
    with pytest.raises(InputError):
        two_view_depths([0.1, 0.0], [0.1, 0.0], np.eye(2), [-1.0, 0, 0])


@settings(max_examples=60, deadline=None)
@given(x=st.floats(-10, 10, **finite), y=st.floats(-3, 3, **finite),
       z=st.floats(2, 100, **finite), baseline=st.floats(0.1, 3, **finite),
       focal_mm=st.floats(3.5, 91, **finite))
def test_parallel_stereo_inverts_the_pinhole(x, y, z, baseline, focal_mm):
    f = focal_mm * 1e-3
    xl, yl = f * x / z, f * y / z
    xr = f * (x - baseline) / z      # the right camera sits +b along x
    assert parallel_stereo(xl, xr, yl, baseline, f) == pytest.approx((x, y, z), rel=1e-9,
                                                                      abs=1e-9)


def test_parallel_stereo_agrees_with_triangulate_views():
    # Heading 0 (facing north): camera x is East, so the right view is +b East.
    cam = CameraModel.from_focal_mm(4.76, 5.6, 640, 480)
    poses = [camera_pose(0.0, 0.0, 0.0, CameraMount()), camera_pose(0.5, 0.0, 0.0, CameraMount())]
    target = np.array([0.7, 6.0, -0.2])
    px = pixels_of(target, [cam, cam], poses)
    pitch = cam.pixel_pitch_m
    xl, xr = (px[:, 0] - cam.cx) * pitch
    yl = (px[0, 1] - cam.cy) * pitch
    x, y, z = parallel_stereo(xl, xr, yl, 0.5, cam.focal_length_m())
    result = triangulate_views([cam, cam], poses, px)
    # left camera frame (x East, y down, z North) -> ENU
    np.testing.assert_allclose((x, z, -y), result.point_enu_m, atol=1e-9)
    np.testing.assert_allclose((x, z, -y), target, atol=1e-9)


def test_parallel_stereo_refuses_non_positive_disparity():
    with pytest.raises(DegenerateGeometryError, match="disparity"):
        parallel_stereo(1e-4, 1e-4, 0.0, 0.4, 4e-3)
    with pytest.raises(DegenerateGeometryError):
        parallel_stereo(-1e-4, 1e-4, 0.0, 0.4, 4e-3)
    with pytest.raises(InputError):
        parallel_stereo(1e-4, 0.0, 0.0, 0.4, 0.0)
    with pytest.raises(InputError):
        parallel_stereo(float("nan"), 0.0, 0.0, 0.4, 4e-3)


# ---- degenerate geometry and bad input --------------------------------------------------

def side_by_side(heading_deg: float = 0.0, baseline_m: float = 2.0) -> list[CameraPose]:
    return [camera_pose(0.0, 0.0, heading_deg, CameraMount()),
            camera_pose(baseline_m, 0.0, heading_deg, CameraMount())]


def test_one_view_is_refused():
    with pytest.raises(DegenerateGeometryError, match="at least 2 views"):
        triangulate_views([PLAIN], side_by_side()[:1], [[320.0, 240.0]])


def test_parallel_rays_are_refused():
    poses = side_by_side()
    with pytest.raises(DegenerateGeometryError, match="near parallel"):
        triangulate_views([PLAIN, PLAIN], poses, [[319.5, 239.5], [319.5, 239.5]])


def test_rays_below_the_minimum_angle_are_refused_and_the_minimum_is_configurable():
    poses = side_by_side(baseline_m=2.0)
    target = np.array([1.0, 200.0, 0.0])     # about 0.57 degrees between the rays
    px = pixels_of(target, [PLAIN] * 2, poses)
    with pytest.raises(DegenerateGeometryError, match="near parallel"):
        triangulate_views([PLAIN] * 2, poses, px)
    result = triangulate_views([PLAIN] * 2, poses, px, min_angle_deg=0.5)
    np.testing.assert_allclose(result.point_enu_m, target, atol=1e-6)
    assert result.triangulation_angle_deg == pytest.approx(
        math.degrees(2 * math.atan2(1.0, 200.0)), rel=1e-9)


def test_target_behind_the_cameras_is_refused():
    # Diverging rays: the left view sees the target to the left, the right view to the
    # right, so the rays meet behind the cameras.
    poses = side_by_side()
    with pytest.raises(DegenerateGeometryError, match="behind camera"):
        triangulate_views([PLAIN] * 2, poses, [[200.0, 239.5], [440.0, 239.5]])


def test_same_centre_pure_rotation_is_refused():
    poses = [camera_pose(0.0, 0.0, 0.0, CameraMount()), camera_pose(0.0, 0.0, 10.0, CameraMount())]
    target = np.array([2.0, 20.0, 0.0])
    with pytest.raises(DegenerateGeometryError):
        triangulate_views([PLAIN] * 2, poses, pixels_of(target, [PLAIN] * 2, poses))


def test_ill_conditioned_systems_are_refused():
    poses = side_by_side()
    target = np.array([1.0, 30.0, 0.0])
    px = pixels_of(target, [PLAIN] * 2, poses)
    triangulate_views([PLAIN] * 2, poses, px)   # fine with the default limit
    with pytest.raises(DegenerateGeometryError, match="ill-conditioned"):
        triangulate_views([PLAIN] * 2, poses, px, max_condition=100.0)


@pytest.mark.parametrize("pixels", [
    [[320.0, 240.0]],
    [[320.0, 240.0, 1.0], [300.0, 240.0, 1.0]],
    [[320.0, np.nan], [300.0, 240.0]],
    [[320.0, np.inf], [300.0, 240.0]],
    [["a", 240.0], [300.0, 240.0]],
])
def test_malformed_pixels_are_input_errors(pixels):
    with pytest.raises(InputError):
        triangulate_views([PLAIN] * 2, side_by_side(), pixels)


def test_mismatched_cameras_and_poses_is_an_input_error():
    with pytest.raises(InputError, match="one per view"):
        triangulate_views([PLAIN] * 3, side_by_side(), [[300.0, 240.0]] * 3)


def test_non_finite_pose_is_an_input_error():
    bad = CameraPose(center_enu_m=np.array([np.nan, 0.0, 0.0]), r_world_camera=np.eye(3))
    with pytest.raises(InputError):
        triangulate_views([PLAIN] * 2, [side_by_side()[0], bad], [[300.0, 240.0]] * 2)


# ---- real images: OpenCV's chessboard sequence -------------------------------------------

CHESSBOARD = (Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "images"
              / "opencv_stereo_chessboard")


def test_real_chessboard_corners_triangulate_to_the_board():
    """OpenCV's 13 left images of a 9x6 chessboard (25 mm squares), with the intrinsics,
    distortion and per-view board poses of OpenCV's calibration sample: the board is the
    world and the camera moves round it, i.e. motion stereo with 13 views. Each detected
    corner, triangulated from all views, must land on the board's known corner."""
    calib = CHESSBOARD / "left_intrinsics.yml"
    if not calib.is_file():
        pytest.skip(f"real chessboard data not found at {CHESSBOARD}")
    fs = cv2.FileStorage(str(calib), cv2.FILE_STORAGE_READ)
    k = fs.getNode("camera_matrix").mat()
    cam = CameraModel(fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2],
                      width=int(fs.getNode("image_width").real()),
                      height=int(fs.getNode("image_height").real()),
                      distortion=tuple(fs.getNode("distortion_coefficients").mat().ravel()))
    extrinsics = fs.getNode("extrinsic_parameters").mat()
    square_m = fs.getNode("square_size").real()
    names = [f"left{i:02d}.jpg" for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)]
    assert extrinsics.shape == (len(names), 6)
    board = np.array([[j * square_m, i * square_m, 0.0] for i in range(6) for j in range(9)])
    poses, corners = [], []
    for name, ext in zip(names, extrinsics, strict=True):
        img = cv2.imread(str(CHESSBOARD / name), cv2.IMREAD_GRAYSCALE)
        found, c = cv2.findChessboardCorners(img, (9, 6))
        assert found, name
        c = cv2.cornerSubPix(img, c, (11, 11), (-1, -1),
                             (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01))
        r_cb, _ = cv2.Rodrigues(ext[:3])            # board -> camera
        poses.append(CameraPose(center_enu_m=-r_cb.T @ ext[3:], r_world_camera=r_cb.T))
        corners.append(c.reshape(-1, 2))
    corners = np.array(corners)                     # (views, 54, 2)
    errors_m, rms_px = [], []
    for corner in range(len(board)):
        tri = triangulate_views([cam] * len(poses), poses, corners[:, corner])
        errors_m.append(np.linalg.norm(tri.point_enu_m - board[corner]))
        rms_px.append(tri.reprojection_rms_px)
    # Measured: max 0.52 mm, median 0.13 mm at 0.3-0.4 m; reprojection rms ~0.3 px,
    # in line with the calibration's own 0.39 px.
    assert max(errors_m) < 1e-3
    assert float(np.median(errors_m)) < 0.3e-3
    assert float(np.median(rms_px)) < 0.5
    # Two views at a time, a few corners: still about a third of a millimetre typically.
    pair_errors = [np.linalg.norm(triangulate_views(
        [cam, cam], [poses[a], poses[b]], corners[[a, b], c]).point_enu_m - board[c])
        for a in range(len(poses)) for b in range(a + 1, len(poses)) for c in (0, 26, 53)]
    assert float(np.median(pair_errors)) < 0.6e-3
