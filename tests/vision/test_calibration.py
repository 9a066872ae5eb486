"""Calibration: focal length (eq. 5.1), chessboard intrinsics, DLT (seeds 000/001), mount."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from config.errors import DegenerateGeometryError, InputError
from nav.frames import rot_x, rot_y, rot_z
from vision.calibration import (
    MOUNT_NAMES,
    CalibrationLimits,
    CalibrationRejected,
    ChessboardCalibration,
    board_object_points,
    calibrate_chessboard,
    calibrate_dlt,
    check_calibration,
    find_chessboard_corners,
    focal_from_known_object,
    mount_covariance,
    mount_from_camera_pose,
    pose_from_control_points,
    render_chessboard,
)
from vision.camera import CameraModel
from vision.pose import CameraMount, CameraPose, camera_pose
from vision.render import facing_target, render_scene

REALDATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata"
OPENCV_BOARDS = REALDATA / "images" / "opencv_stereo_chessboard"
PATTERN = (9, 6)
SQUARE_M = 0.025


def _grid(camera: CameraModel, seen_px: np.ndarray | None, step_px: int) -> np.ndarray:
    """Pixel grid over the image, or over the convex hull of the pixels `seen_px`."""
    u, v = np.meshgrid(np.arange(0, camera.width, step_px), np.arange(0, camera.height, step_px))
    px = np.column_stack((u.ravel(), v.ravel())).astype(float)
    if seen_px is None:
        return px
    hull = cv2.convexHull(np.asarray(seen_px, np.float32).reshape(-1, 1, 2))
    inside = [cv2.pointPolygonTest(hull, (float(x), float(y)), False) >= 0 for x, y in px]
    return px[np.array(inside)]


def max_model_difference_px(a: CameraModel, b: CameraModel, seen_px: np.ndarray | None = None,
                            step_px: int = 10) -> float:
    """Largest pixel displacement between two camera models: a pixel's ray under model `a`,
    projected with model `b`, over the image (or where the boards were seen, `seen_px`).
    Compares the whole mapping, so strongly correlated coefficients (k2 against k3) do not
    make two equivalent calibrations look different."""
    px = _grid(a, seen_px, step_px)
    back = b.pixels_from_normalized(a.normalized_from_pixels(px))
    return float(np.max(np.linalg.norm(back - px, axis=1)))


# ------------------------------------------------------------------------ focal (eq. 5.1)


def test_focal_recovers_true_focal_from_noisy_shots() -> None:
    rng = np.random.default_rng(51)
    f_px, size_m, distance_m, sigma_px = 968.0, 1.0, 20.0, 0.3
    shots = f_px * size_m / distance_m + rng.normal(0.0, sigma_px, 12)
    est = focal_from_known_object(shots, size_m, distance_m, sigma_px=sigma_px,
                                  pixel_pitch_m=5.6e-6)
    assert est.n_shots == 12
    assert abs(est.focal_px - f_px) < 4.0 * est.sigma_px
    assert est.sigma_px == pytest.approx(distance_m / size_m * sigma_px / math.sqrt(12), rel=0.5)
    assert est.focal_mm == pytest.approx(est.focal_px * 5.6e-3)
    assert est.sigma_mm == pytest.approx(est.sigma_px * 5.6e-3)
    np.testing.assert_allclose(est.per_shot_px, shots * distance_m / size_m)


def test_focal_exact_shots_give_exact_focal_and_only_systematic_sigma() -> None:
    est = focal_from_known_object([48.4, 48.4, 48.4], 1.0, 20.0, sigma_distance_m=0.2,
                                  sigma_size_m=0.01)
    assert est.focal_px == pytest.approx(968.0)
    assert est.sigma_random_px == 0.0
    assert est.sigma_systematic_px == pytest.approx(968.0 * math.hypot(0.2 / 20.0, 0.01))
    assert est.sigma_px == pytest.approx(est.sigma_systematic_px)
    assert est.focal_mm is None


def test_focal_per_shot_distances() -> None:
    est = focal_from_known_object([96.8, 48.4, 32.2667], 1.0, [10.0, 20.0, 30.0])
    assert est.focal_px == pytest.approx(968.0, abs=0.01)


def test_focal_uncertainty_holds_the_truth_as_often_as_it_claims() -> None:
    """Monte Carlo over shots: a shared distance and size error plus per-shot pixel noise.
    The 1-sigma interval must hold the truth ~68 % of the time and 2-sigma ~95 %."""
    rng = np.random.default_rng(7)
    f_true, size_m, z_m = 968.0, 1.0, 30.0
    s_z, s_y, s_px, n_shots, trials = 0.3, 0.01, 0.4, 6, 3000
    errors, sigmas = np.empty(trials), np.empty(trials)
    for i in range(trials):
        z_meas = z_m + rng.normal(0.0, s_z)        # what the tape said
        y_meas = size_m + rng.normal(0.0, s_y)     # what the drawing said
        shots = f_true * size_m / z_m + rng.normal(0.0, s_px, n_shots)
        est = focal_from_known_object(shots, y_meas, z_meas, sigma_size_m=s_y,
                                      sigma_distance_m=s_z, sigma_px=s_px)
        errors[i], sigmas[i] = est.focal_px - f_true, est.sigma_px
    within_1 = np.mean(np.abs(errors) < sigmas)
    within_2 = np.mean(np.abs(errors) < 2.0 * sigmas)
    assert 0.64 < within_1 < 0.76, within_1
    assert 0.93 < within_2 < 0.985, within_2


@pytest.mark.parametrize("kwargs", [
    {"size_px": [], "size_m": 1.0, "distance_m": 20.0},
    {"size_px": [48.0, -1.0], "size_m": 1.0, "distance_m": 20.0},
    {"size_px": [48.0], "size_m": 0.0, "distance_m": 20.0},
    {"size_px": [48.0], "size_m": 1.0, "distance_m": float("nan")},
    {"size_px": [48.0, 48.0], "size_m": 1.0, "distance_m": [20.0, 20.0, 20.0]},
    {"size_px": [48.0], "size_m": 1.0, "distance_m": 20.0, "sigma_px": -1.0},
])
def test_focal_bad_inputs_are_input_errors(kwargs: dict) -> None:
    with pytest.raises(InputError):
        focal_from_known_object(**kwargs)


def _rendered_target(cam: CameraModel, distance_m: float, seed: int):
    pose, placement = facing_target(distance_m)
    return render_scene(cam, pose, placement, rng=np.random.default_rng(seed))


@pytest.mark.parametrize("distance_m", [20.0, 30.0, 50.0])
def test_focal_round_trip_with_the_renderers_apparent_size(distance_m: float) -> None:
    """The renderer (independent code) draws the 1 m target at a known distance; its true
    apparent diameter through eq. 5.1 gives the renderer's camera focal back."""
    cam = CameraModel.from_focal_mm(5.42, 5.6, 640, 480)
    sizes = [_rendered_target(cam, distance_m, seed).truth.diameter_px for seed in range(2)]
    est = focal_from_known_object(sizes, 1.0, distance_m, pixel_pitch_m=5.6e-6)
    assert est.focal_px == pytest.approx(cam.fx, rel=1e-3)
    assert est.focal_mm == pytest.approx(5.42, rel=1e-3)


@pytest.mark.parametrize("distance_m", [20.0, 30.0])
def test_focal_round_trip_on_rendered_target_images(distance_m: float) -> None:
    """Rendered straight-on images of the 1 m target measured by the detector: eq. 5.1
    recovers the renderer's focal length within 1 % (what ranging by eq. 5.2 needs to stay
    near the thesis's 2 %), i.e. the detector's diameter is unbiased to ~0.3-0.5 px."""
    from tools.calibrate import detect_diameter_px

    cam = CameraModel.from_focal_mm(5.42, 5.6, 640, 480)
    sizes = []
    for seed in range(5):
        d = detect_diameter_px(_rendered_target(cam, distance_m, seed).image)
        assert d is not None, f"target not detected at {distance_m} m (seed {seed})"
        sizes.append(d)
    est = focal_from_known_object(sizes, 1.0, distance_m)
    assert est.focal_px == pytest.approx(cam.fx, rel=0.01)


# ------------------------------------------------------------------------ chessboard

TRUE_CAMERA = CameraModel(fx=700.0, fy=703.0, cx=322.0, cy=236.5, width=640, height=480,
                          distortion=(-0.25, 0.08, 0.001, -0.0005, 0.0))


def _board_views(n: int, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Board poses (rvec, tvec) tilted up to ~30 deg, spread over the field of view."""
    views = []
    centre = board_object_points(PATTERN, SQUARE_M).mean(axis=0)
    for _ in range(n):
        rvec = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        rot, _ = cv2.Rodrigues(rvec)
        # where the board's centre should land: anywhere in the middle 60 % of the image
        aim = np.array([rng.uniform(-0.3, 0.3) * 640 / 700, rng.uniform(-0.25, 0.25) * 480 / 700,
                        1.0])
        tvec = aim * rng.uniform(0.45, 0.6) - rot @ centre
        views.append((rvec, tvec))
    return views


@pytest.fixture(scope="module")
def rendered_boards() -> tuple[list[np.ndarray | None], list[np.ndarray], list]:
    rng = np.random.default_rng(2024)
    images = []
    views = _board_views(12, rng)
    for rvec, tvec in views:
        img = render_chessboard(TRUE_CAMERA, rvec, tvec, PATTERN, SQUARE_M).astype(float)
        img = cv2.GaussianBlur(img, (0, 0), 0.6) + rng.normal(0.0, 2.0, img.shape)
        images.append(np.clip(img, 0, 255).astype(np.uint8))
    images.append(np.full((480, 640), 120, np.uint8))  # no board in this one
    return [find_chessboard_corners(im, PATTERN) for im in images], images, views


def test_rendered_board_corners_match_the_projection() -> None:
    rvec, tvec = np.array([0.2, -0.3, 0.05]), np.array([-0.1, -0.06, 0.45])
    img = render_chessboard(TRUE_CAMERA, rvec, tvec, PATTERN, SQUARE_M)
    corners = find_chessboard_corners(img, PATTERN)
    assert corners is not None
    truth, _ = cv2.projectPoints(board_object_points(PATTERN, SQUARE_M), rvec, tvec,
                                 TRUE_CAMERA.matrix, TRUE_CAMERA.dist_coeffs)
    err = corners - truth.reshape(-1, 2)
    # The detector may start at either end of the symmetric board; these poses keep OpenCV's
    # order, which the residual checks: sub-pixel agreement, no bias.
    assert np.max(np.linalg.norm(err, axis=1)) < 0.4
    assert np.all(np.abs(err.mean(axis=0)) < 0.05)


def test_chessboard_recovers_known_intrinsics_and_distortion(rendered_boards) -> None:
    corners, _, views = rendered_boards
    result = calibrate_chessboard(corners, PATTERN, SQUARE_M, (640, 480))
    cam = result.camera
    assert result.not_found[-1] == len(corners) - 1
    assert len(result.used) >= 10
    assert result.rms_px < 0.2
    assert len(result.per_image_rms_px) == len(result.used)
    # Each parameter within 4 of OpenCV's own 1-sigma for it (about 0.8 px on fx, fy, cx and
    # cy here: 11 views of 54 corners with ~0.1 px corner noise), and those sigmas small.
    sig = result.sigma_intrinsics
    for i, name in enumerate(("fx", "fy", "cx", "cy")):
        assert 0.0 < sig[i] < 1.5, name
        assert abs(getattr(cam, name) - getattr(TRUE_CAMERA, name)) < 4.0 * sig[i], name
    for i in range(5):
        assert abs(cam.distortion[i] - TRUE_CAMERA.distortion[i]) < 4.0 * sig[4 + i] + 1e-6
    # The calibrated model (intrinsics, distortion and each view's pose together, so that
    # correlated coefficients such as k2 and k3 may trade off) predicts the noise-free
    # corners to well under the corner noise, i.e. it is right wherever boards were seen.
    obj = board_object_points(PATTERN, SQUARE_M)
    errors = []
    for j, i in enumerate(result.used):
        truth, _ = cv2.projectPoints(obj, *views[i], TRUE_CAMERA.matrix, TRUE_CAMERA.dist_coeffs)
        model, _ = cv2.projectPoints(obj, np.array(result.rvecs[j]), np.array(result.tvecs[j]),
                                     cam.matrix, cam.dist_coeffs)
        truth, model = truth.reshape(-1, 2), model.reshape(-1, 2)
        # the detector may number a symmetric board from either end: match nearest corners
        nearest = np.linalg.norm(model[:, None] - truth[None], axis=2).min(axis=1)
        errors.append(nearest)
    assert float(np.sqrt(np.mean(np.concatenate(errors) ** 2))) < 0.1
    assert max_model_difference_px(cam, TRUE_CAMERA) < 3.0
    assert result.image_size == (640, 480)


def test_chessboard_rejects_too_few_boards(rendered_boards) -> None:
    corners, _, _ = rendered_boards
    few = corners[:3] + [None, None]
    with pytest.raises(CalibrationRejected, match="found in 3 of 5 images"):
        calibrate_chessboard(few, PATTERN, SQUARE_M, (640, 480))


def test_chessboard_rejects_a_poor_fit(rendered_boards) -> None:
    corners, _, _ = rendered_boards
    rng = np.random.default_rng(3)
    noisy = [None if c is None else c + rng.normal(0.0, 2.0, c.shape) for c in corners]
    with pytest.raises(CalibrationRejected, match="RMS reprojection error"):
        calibrate_chessboard(noisy, PATTERN, SQUARE_M, (640, 480))


def _result_with(camera: CameraModel) -> ChessboardCalibration:
    return ChessboardCalibration(camera=camera, rms_px=0.2, per_image_rms_px=(0.2,) * 6,
                                 used=tuple(range(6)), not_found=(), sigma_intrinsics=(0.0,) * 9,
                                 rvecs=(), tvecs=())


@pytest.mark.parametrize("changes, message", [
    ({"fx": 1000.0, "fy": 600.0}, "fx/fy"),
    ({"cx": 500.0}, "principal point cx"),
    ({"cy": 10.0}, "principal point cy"),
    ({"fx": 50.0, "fy": 50.0}, "field of view"),
    ({"distortion": (-1.2, 0.0, 0.0, 0.0, 0.0)}, "folds back"),    # no pixel reaches corners
    ({"distortion": (0.0, 0.0, 0.0, 0.0, -3.0)}, "folds back"),    # k3 turns it round
])
def test_check_calibration_refuses_implausible_parameters(changes: dict, message: str) -> None:
    base = {"fx": 700.0, "fy": 700.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}
    good = CameraModel(**base)
    check_calibration(_result_with(good), CalibrationLimits())  # passes
    with pytest.raises(CalibrationRejected, match=message):
        check_calibration(_result_with(CameraModel(**{**base, **changes})), CalibrationLimits())


def test_no_board_in_blank_or_noise_images() -> None:
    rng = np.random.default_rng(0)
    assert find_chessboard_corners(np.full((480, 640), 200, np.uint8), PATTERN) is None
    noise = rng.integers(0, 256, (240, 320)).astype(np.uint8)
    assert find_chessboard_corners(noise, PATTERN) is None


def _opencv_reference() -> dict:
    path = OPENCV_BOARDS / "left_intrinsics.yml"
    if not path.exists():
        pytest.skip(f"OpenCV sample chessboards not found at {OPENCV_BOARDS}")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    k = fs.getNode("camera_matrix").mat()
    ref = {"camera": CameraModel(fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2], width=640,
                                 height=480, distortion=tuple(
                                     fs.getNode("distortion_coefficients").mat().ravel())),
           "rms_px": fs.getNode("avg_reprojection_error").real(),
           "per_view": fs.getNode("per_view_reprojection_errors").mat().ravel()}
    fs.release()
    return ref


def _opencv_left_corners(**kwargs) -> list[np.ndarray | None]:
    files = sorted(OPENCV_BOARDS.glob("left*.jpg"))
    assert len(files) == 13
    return [find_chessboard_corners(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE), PATTERN, **kwargs)
            for f in files]


def test_real_opencv_images_reproduce_left_intrinsics_yml() -> None:
    """OpenCV's calibration sample (fixed aspect ratio, cornerSubPix half window 11) on the
    13 left images wrote left_intrinsics.yml; the same settings here must reproduce it.

    Tolerances: OpenCV's own 1-sigma on fx/cx/cy for this data is ~1 px (from
    calibrateCameraExtended), and the corner detector changed between OpenCV 3 and 5, so
    1 px on fx, fy, cx, cy; the distortion coefficients are compared through the mapping
    they define (k2 and k3 trade off), to 0.3 px wherever the boards were seen (the image
    corners outside are extrapolation: k3 alone moves them by ~1 px); RMS to 0.05 px.
    """
    ref = _opencv_reference()
    corners = _opencv_left_corners(subpix_half_window=11)
    result = calibrate_chessboard(corners, PATTERN, SQUARE_M, (640, 480), fix_aspect_ratio=True)
    cam, rc = result.camera, ref["camera"]
    assert result.not_found == ()
    assert cam.fx == cam.fy
    for name in ("fx", "fy", "cx", "cy"):
        assert abs(getattr(cam, name) - getattr(rc, name)) < 1.0, name
    assert cam.distortion[0] == pytest.approx(rc.distortion[0], abs=0.005)
    seen = np.vstack(corners)
    assert max_model_difference_px(cam, rc, seen) < 0.3
    assert result.rms_px == pytest.approx(ref["rms_px"], abs=0.05)
    # the same image is the worst, and by about as much (left02: 1.18 px in the reference)
    assert int(np.argmax(result.per_image_rms_px)) == int(np.argmax(ref["per_view"])) == 1
    assert result.per_image_rms_px[1] == pytest.approx(ref["per_view"][1], abs=0.15)


def test_real_opencv_images_default_settings_fit_better_and_agree() -> None:
    """The default sub-pixel window follows the square size; on left02 (squares ~22 px) the
    sample's fixed 23 px window reaches into neighbouring squares, which is what makes that
    view 1.18 px in the reference. With the adaptive window every view fits to < 0.3 px, and
    fx, fy, cx, cy differ from the reference by less than 4 combined sigmas (OpenCV's own
    sigmas of both calibrations; the reference's recomputed with its settings)."""
    ref = _opencv_reference()
    corners = _opencv_left_corners()
    result = calibrate_chessboard(corners, PATTERN, SQUARE_M, (640, 480))
    sample = calibrate_chessboard(_opencv_left_corners(subpix_half_window=11), PATTERN,
                                  SQUARE_M, (640, 480), fix_aspect_ratio=True)
    cam, rc = result.camera, ref["camera"]
    assert result.rms_px < 0.25 < ref["rms_px"]
    assert max(result.per_image_rms_px) < 0.3
    assert cam.fx == pytest.approx(rc.fx, rel=0.01) and cam.fy == pytest.approx(rc.fy, rel=0.01)
    ref_sigma_f = sample.sigma_intrinsics[1]  # fx = fy there: OpenCV reports fy's sigma
    for i, name in enumerate(("fx", "fy", "cx", "cy")):
        ref_sigma = ref_sigma_f if i < 2 else sample.sigma_intrinsics[i]
        combined = math.hypot(result.sigma_intrinsics[i], ref_sigma)
        assert abs(getattr(cam, name) - getattr(rc, name)) < 4.0 * combined, name


# ------------------------------------------------------------------------ DLT


def _random_camera_and_points(seed: int, n_points: int):
    """A camera somewhere, looking at a non-coplanar cloud of control points 4-12 m away."""
    rng = np.random.default_rng(seed)
    k = dict(fx=rng.uniform(500, 1500), cx=rng.uniform(300, 340), cy=rng.uniform(220, 260))
    k["fy"] = k["fx"] * rng.uniform(0.97, 1.03)
    r_wc = rot_z(rng.uniform(-np.pi, np.pi)) @ rot_y(rng.uniform(-0.5, 0.5)) \
        @ rot_x(rng.uniform(-np.pi, np.pi))
    centre = rng.uniform(-50, 50, 3)
    pose = CameraPose(center_enu_m=centre, r_world_camera=r_wc)
    cam = CameraModel(width=640, height=480, **k)
    pts_cam = []
    while len(pts_cam) < n_points:
        p = np.array([rng.uniform(-4, 4), rng.uniform(-3, 3), rng.uniform(4, 12)])
        if cam.contains(cam.project(p))[0]:
            pts_cam.append(p)
    world = np.asarray(pts_cam) @ r_wc.T + centre
    return cam, pose, world, cam.project(pose.to_camera(world))


def _physical(cam_params: np.ndarray, world: np.ndarray) -> np.ndarray:
    """Pixels from [fx, fy, cx, cy, skew, rotation vector (3), centre (3)]."""
    fx, fy, cx, cy, s = cam_params[:5]
    r_cw, _ = cv2.Rodrigues(cam_params[5:8])
    xc = (world - cam_params[8:11]) @ r_cw.T
    x, y = xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2]
    return np.column_stack((fx * x + s * y + cx, fy * y + cy))


def _truth_vector(cam: CameraModel, pose: CameraPose) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(pose.r_world_camera.T)
    return np.concatenate(([cam.fx, cam.fy, cam.cx, cam.cy, 0.0], rvec.ravel(),
                           pose.center_enu_m))


def _predicted_sigmas(truth: np.ndarray, world: np.ndarray, sigma_px: float) -> np.ndarray:
    """1-sigma of each physical parameter for pixel noise sigma_px: sigma^2 (J^T J)^-1, the
    Cramer-Rao bound the least-squares estimate reaches to first order."""
    jac = np.empty((2 * len(world), 11))
    for i in range(11):
        h = 1e-6 * max(1.0, abs(truth[i]))
        up, down = truth.copy(), truth.copy()
        up[i] += h
        down[i] -= h
        jac[:, i] = (_physical(up, world) - _physical(down, world)).ravel() / (2 * h)
    return sigma_px * np.sqrt(np.diag(np.linalg.inv(jac.T @ jac)))


def _estimate_vector(res) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(res.pose.r_world_camera.T)
    return np.concatenate(([res.fx, res.fy, res.cx, res.cy, res.skew], rvec.ravel(),
                           res.pose.center_enu_m))


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31), n_points=st.integers(6, 30))
def test_dlt_recovers_a_known_camera_exactly_without_noise(seed: int, n_points: int) -> None:
    cam, pose, world, pixels = _random_camera_and_points(seed, n_points)
    res = calibrate_dlt(world, pixels)
    assert res.rms_px < 1e-6
    np.testing.assert_allclose([res.fx, res.fy, res.cx, res.cy], [cam.fx, cam.fy, cam.cx, cam.cy],
                               rtol=1e-7, atol=1e-5)
    assert abs(res.skew) < 1e-5
    np.testing.assert_allclose(res.pose.center_enu_m, pose.center_enu_m, atol=1e-6)
    np.testing.assert_allclose(res.pose.r_world_camera, pose.r_world_camera, atol=1e-8)
    r = res.pose.r_world_camera
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31), n_points=st.integers(12, 40),
       sigma_px=st.sampled_from([0.2, 0.5, 1.0]))
def test_dlt_with_noisy_points_is_within_the_noise_bound(seed: int, n_points: int,
                                                         sigma_px: float) -> None:
    cam, pose, world, pixels = _random_camera_and_points(seed, n_points)
    rng = np.random.default_rng(seed + 1)
    res = calibrate_dlt(world, pixels + rng.normal(0.0, sigma_px, pixels.shape))
    # 2N residuals, 11 parameters: E[sum |e|^2] = sigma^2 (2N - 11)
    expected_rms = sigma_px * math.sqrt((2 * n_points - 11) / n_points)
    assert 0.3 * expected_rms < res.rms_px < 1.7 * expected_rms
    assert res.rms_px <= res.linear_rms_px + 1e-9  # refinement never makes the fit worse
    truth = _truth_vector(cam, pose)
    err = _estimate_vector(res) - truth
    # each parameter within 6 of its own predicted sigmas (first-order Cramer-Rao)
    predicted = _predicted_sigmas(truth, world, sigma_px)
    bound = 6.0 * predicted + 1e-9
    assert np.all(np.abs(err) < bound), (err / bound * 6.0).round(2)
    # the sigmas the DLT reports (from its own residuals, >= 13 degrees of freedom) are the
    # predicted ones up to the chi-square scatter of the residuals
    ratio = np.array(list(res.sigmas.values())) / predicted
    assert np.all((ratio > 0.4) & (ratio < 2.0)), ratio.round(2)
    r = res.pose.r_world_camera
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


def test_dlt_fix_skew_keeps_skew_zero_and_projects_like_the_dlt_parameters() -> None:
    cam, pose, world, pixels = _random_camera_and_points(5, 15)
    rng = np.random.default_rng(9)
    noisy = pixels + rng.normal(0.0, 0.5, pixels.shape)
    res = calibrate_dlt(world, noisy, fix_skew=True)
    assert res.skew == 0.0
    assert res.rms_px < 1.0
    np.testing.assert_allclose(res.project(world), noisy - res.residuals_px, atol=1e-9)
    # L1..L11 with L12 = 1 (seed 001 eq. 7) reproduce the linear fit's pixels
    lin = calibrate_dlt(world, pixels)
    big_l = np.append(lin.dlt_parameters, 1.0).reshape(3, 4)
    h = np.column_stack((world, np.ones(len(world)))) @ big_l.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:3], pixels, atol=1e-6)


def test_dlt_and_pnp_work_on_utm_sized_coordinates() -> None:
    """Surveyed markers in UTM (easting ~5e5, northing ~5e6): the same answer, shifted."""
    cam, _, world, pixels = _random_camera_and_points(3, 15)
    noisy = pixels + np.random.default_rng(0).normal(0.0, 0.3, pixels.shape)
    offset = np.array([512345.0, 5412345.0, 230.0])
    for solve in (lambda w: calibrate_dlt(w, noisy),
                  lambda w: pose_from_control_points(cam, w, noisy)):
        local, utm = solve(world), solve(world + offset)
        np.testing.assert_allclose(utm.pose.center_enu_m - offset, local.pose.center_enu_m,
                                   atol=1e-6)
        np.testing.assert_allclose(utm.pose.r_world_camera, local.pose.r_world_camera, atol=1e-9)
        assert utm.sigmas["center_x"] == pytest.approx(local.sigmas["center_x"], rel=1e-3)


def test_dlt_refuses_coplanar_points() -> None:
    _, _, world, pixels = _random_camera_and_points(3, 12)
    flat = world.copy()
    flat[:, 2] = 1.0  # all control points on one level floor
    with pytest.raises(DegenerateGeometryError, match="coplanar"):
        calibrate_dlt(flat, pixels)


def test_dlt_refuses_too_few_points_and_bad_shapes() -> None:
    _, _, world, pixels = _random_camera_and_points(4, 8)
    with pytest.raises(DegenerateGeometryError, match="at least 6"):
        calibrate_dlt(world[:5], pixels[:5])
    with pytest.raises(InputError):
        calibrate_dlt(world, pixels[:7])
    bad = world.copy()
    bad[2, 1] = np.nan
    with pytest.raises(InputError, match="finite"):
        calibrate_dlt(bad, pixels)


# ------------------------------------------------------------------------ camera mount

mounts = st.builds(
    CameraMount,
    forward_m=st.floats(-1.0, 1.0), left_m=st.floats(-1.0, 1.0), up_m=st.floats(0.0, 3.0),
    yaw_deg=st.floats(-179.0, 179.0), pitch_deg=st.floats(-80.0, 80.0),
    roll_deg=st.floats(-179.0, 179.0))


@settings(max_examples=60, deadline=None)
@given(mount=mounts, easting=st.floats(-1e3, 1e3), northing=st.floats(-1e3, 1e3),
       heading=st.floats(0.0, 359.99), origin_e=st.floats(-100, 100),
       origin_n=st.floats(-100, 100))
def test_mount_round_trips_through_camera_pose(mount: CameraMount, easting: float,
                                               northing: float, heading: float,
                                               origin_e: float, origin_n: float) -> None:
    origin = (origin_e, origin_n)
    pose = camera_pose(easting, northing, heading, mount, origin_en=origin)
    back = mount_from_camera_pose(pose, easting, northing, heading, origin_en=origin)
    for name in ("forward_m", "left_m", "up_m", "pitch_deg"):
        assert getattr(back, name) == pytest.approx(getattr(mount, name), abs=1e-7), name
    for name in ("yaw_deg", "roll_deg"):
        diff = (getattr(back, name) - getattr(mount, name) + 180.0) % 360.0 - 180.0
        assert abs(diff) < 1e-7, name
    again = camera_pose(easting, northing, heading, back, origin_en=origin)
    np.testing.assert_allclose(again.r_world_camera, pose.r_world_camera, atol=1e-12)
    np.testing.assert_allclose(again.center_enu_m, pose.center_enu_m, atol=1e-7)


def test_mount_from_surveyed_markers_end_to_end() -> None:
    """The use case: the robot parked at a surveyed pose, markers around it surveyed in
    local ENU, their pixels clicked (0.3 px noise): the DLT's pose gives back the mount."""
    rng = np.random.default_rng(11)
    mount = CameraMount(forward_m=0.25, left_m=-0.1, up_m=1.5, yaw_deg=3.0, pitch_deg=-5.0,
                        roll_deg=0.5)
    e, n, heading, origin, up0 = 5012.0, 2030.0, 57.0, (5000.0, 2000.0), 101.3
    true_pose = camera_pose(e, n, heading, mount, origin_en=origin)
    # surveyed heights are above a datum in which the robot's antenna stands at up0
    surveyed = CameraPose(center_enu_m=true_pose.center_enu_m + [0.0, 0.0, up0],
                          r_world_camera=true_pose.r_world_camera)
    cam = CameraModel.from_focal_mm(5.42, 5.6, 640, 480)
    pts_cam = np.column_stack((rng.uniform(-2.5, 2.5, 20), rng.uniform(-1.5, 1.8, 20),
                               rng.uniform(5.0, 15.0, 20)))
    world = pts_cam @ surveyed.r_world_camera.T + surveyed.center_enu_m
    pixels = cam.project(surveyed.to_camera(world)) + rng.normal(0.0, 0.3, (20, 2))
    res = calibrate_dlt(world, pixels, fix_skew=True)
    got = mount_from_camera_pose(res.pose, e, n, heading, origin_en=origin, reference_up_m=up0)
    # Tolerances: 4 of the predicted (first-order) sigmas for this geometry, which are
    # about 1 cm on the centre and 0.1-0.2 deg on the attitude: with the intrinsics free,
    # the principal point (sigma ~3 px) trades off against the camera's pitch and yaw.
    sig = _predicted_sigmas(_truth_vector(cam, surveyed), world, 0.3)
    tol_m, tol_deg = 4.0 * sig[8:11].max(), 4.0 * math.degrees(sig[5:8].max())
    assert 0.01 < tol_m < 0.1 and 0.2 < tol_deg < 1.0  # the geometry is what we think it is
    for name in ("forward_m", "left_m", "up_m"):
        assert abs(getattr(got, name) - getattr(mount, name)) < tol_m, name
    for name in ("yaw_deg", "pitch_deg", "roll_deg"):
        assert abs(getattr(got, name) - getattr(mount, name)) < tol_deg, name


@settings(max_examples=20, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31), n_points=st.integers(4, 20))
def test_pnp_recovers_the_pose_with_known_distorted_intrinsics(seed: int, n_points: int) -> None:
    cam, pose, world, _ = _random_camera_and_points(seed, n_points)
    distorted = CameraModel(fx=cam.fx, fy=cam.fy, cx=cam.cx, cy=cam.cy, width=640, height=480,
                            distortion=(-0.2, 0.05, 0.001, -0.001, 0.0))
    pixels = distorted.project(pose.to_camera(world))
    res = pose_from_control_points(distorted, world, pixels)
    # OpenCV's Levenberg-Marquardt stops a few micro-pixels from the exact pose
    assert res.method == "pnp" and res.rms_px < 1e-4
    np.testing.assert_allclose(res.pose.center_enu_m, pose.center_enu_m, atol=1e-4)
    np.testing.assert_allclose(res.pose.r_world_camera, pose.r_world_camera, atol=1e-6)


def test_pnp_refuses_too_few_or_collinear_points() -> None:
    cam, _, world, pixels = _random_camera_and_points(8, 10)
    with pytest.raises(DegenerateGeometryError, match="at least 4"):
        pose_from_control_points(cam, world[:3], pixels[:3])
    line = world[0] + np.outer(np.arange(6.0), [1.0, 2.0, 0.5])
    with pytest.raises(DegenerateGeometryError, match="collinear"):
        pose_from_control_points(cam, line, pixels[:6])


@pytest.mark.parametrize("method", ["dlt", "pnp"])
def test_mount_covariance_is_honest(method: str) -> None:
    """Monte Carlo over pixel noise (0.3 px, 20 markers 5-15 m away): the mount's normalised
    squared error (NEES, 6 dimensions) averages about 6 when the covariance is honest."""
    rng = np.random.default_rng(21 if method == "dlt" else 22)
    mount = CameraMount(forward_m=0.25, left_m=-0.1, up_m=1.5, yaw_deg=3.0, pitch_deg=-5.0,
                        roll_deg=0.5)
    e, n, heading = 12.0, 30.0, 57.0
    pose = camera_pose(e, n, heading, mount)
    cam = CameraModel.from_focal_mm(5.42, 5.6, 640, 480)
    pts_cam = np.column_stack((rng.uniform(-2.5, 2.5, 20), rng.uniform(-1.5, 1.8, 20),
                               rng.uniform(5.0, 15.0, 20)))
    world = pts_cam @ pose.r_world_camera.T + pose.center_enu_m
    clean = cam.project(pose.to_camera(world))
    truth = np.array([getattr(mount, k) for k in MOUNT_NAMES])
    nees = []
    for _ in range(150):
        pixels = clean + rng.normal(0.0, 0.3, clean.shape)
        res = (calibrate_dlt(world, pixels, fix_skew=True) if method == "dlt"
               else pose_from_control_points(cam, world, pixels))
        got = mount_from_camera_pose(res.pose, e, n, heading)
        d = np.array([getattr(got, k) for k in MOUNT_NAMES]) - truth
        nees.append(d @ np.linalg.solve(mount_covariance(res, e, n, heading), d))
    # E[NEES] = 6 (x dof/(dof-2) ~ 1.07 for the estimated noise level); the mean of 150 has
    # a standard error of ~0.3
    assert 4.8 < np.mean(nees) < 8.0, np.mean(nees)
