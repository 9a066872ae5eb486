"""vision/detect: both detectors on rendered scenes (with truth) and on real photos."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from config.compose import load_detect_config
from config.errors import InputError, validate
from vision.camera import CameraModel
from vision.detect import DetectConfig, HoughConfig, PatternConfig, as_gray, detect
from vision.render import SceneOptions, facing_target, render_scene
from vision.target import TargetSpec

CAM = CameraModel.from_focal_mm(5.4, 5.6, 640, 480)
CAM_HI = CameraModel.from_focal_mm(5.4, 2.8, 1280, 960)
REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "images" \
    / "circles_real"
OUTDOOR = SceneOptions(noise_sigma_dn=2.0, blur_sigma_px=0.5)


def scene(dist, obliq=0.0, *, camera=CAM, seed=0, options=OUTDOOR, lateral=0.0, roll=20.0,
          up=0.7):
    pose, placement = facing_target(dist, obliq, lateral_m=lateral, roll_deg=roll,
                                    center_up_m=up)
    return render_scene(camera, pose, placement, options, np.random.default_rng(seed))


def assert_found(frame, result, center_tol_px, diam_tol=0.06):
    t = frame.truth
    assert result.found, "target not found"
    best = result.best
    err = float(np.hypot(*(best.center_px - t.center_px)))
    assert err < center_tol_px, f"centre off by {err:.3f} px"
    assert best.diameter_px == pytest.approx(t.diameter_px, rel=diam_tol)
    assert best.center_method == "lines"
    x0, y0, x1, y1 = best.bbox
    assert x0 < t.center_px[0] < x1 and y0 < t.center_px[1] < y1


@pytest.mark.parametrize("dist,tol", [(20.0, 0.15), (30.0, 0.15), (50.0, 0.2), (80.0, 0.3),
                                      (100.0, 0.4)])
def test_pattern_finds_the_target_straight_on(dist, tol) -> None:
    frame = scene(dist, seed=int(dist), lateral=0.1 * dist)
    result = detect(frame.image, "pattern")
    assert_found(frame, result, tol, diam_tol=0.06 if dist < 80 else 0.12)
    assert result.best.score > 0.7


@pytest.mark.parametrize("dist,obliq", [(20.0, 30.0), (30.0, -60.0), (50.0, 60.0),
                                        (80.0, 30.0)])
def test_pattern_finds_oblique_targets(dist, obliq) -> None:
    frame = scene(dist, obliq, seed=3, roll=35.0)
    result = detect(frame.image, "pattern")
    assert_found(frame, result, 0.3, diam_tol=0.08)
    # the ellipse is foreshortened; the line crossing, not the ellipse centre, is the
    # projected centre (the ellipse's centre is biased on an oblique view)
    t = frame.truth
    ratio = result.best.axes_px[1] / result.best.axes_px[0]
    assert ratio == pytest.approx(t.axes_px[1] / t.axes_px[0], abs=0.08)


def test_line_crossing_beats_the_ellipse_centre_when_oblique_and_close() -> None:
    pose, placement = facing_target(4.0, 60.0, center_up_m=1.5, lateral_m=0.5)
    frame = render_scene(CAM, pose, placement, OUTDOOR, np.random.default_rng(1))
    t = frame.truth
    bias = float(np.hypot(*(t.ellipse_center_px - t.center_px)))
    assert bias > 1.0  # the perspective bias of the ellipse centre is real here
    best = detect(frame.image, "pattern").best
    assert float(np.hypot(*(best.center_px - t.center_px))) < 0.3 * bias
    assert float(np.hypot(*(best.ellipse_center_px - t.ellipse_center_px))) < 1.0


def test_pattern_at_high_resolution_and_with_noise() -> None:
    frame = scene(50.0, 30.0, camera=CAM_HI, seed=4)
    assert_found(frame, detect(frame.image, "pattern"), 0.2)
    noisy = SceneOptions(noise_sigma_dn=4.0, shot_noise=0.2, blur_sigma_px=0.8,
                         jpeg_quality=80, exposure=0.8)
    frame = scene(30.0, 0.0, seed=5, options=noisy)
    assert_found(frame, detect(frame.image, "pattern"), 0.3)


def test_partially_occluded_target_is_found() -> None:
    for seed in range(3):
        frame = scene(20.0, seed=seed, options=SceneOptions(occlusion_fraction=0.15))
        assert 0.03 < frame.truth.occluded_fraction < 0.3
        result = detect(frame.image, "pattern")
        assert result.found
        assert float(np.hypot(*(result.best.center_px - frame.truth.center_px))) < 1.0


def test_no_detection_on_target_free_scenes_with_distractors() -> None:
    pose, _ = facing_target(30.0)
    options = SceneOptions(plain_discs=3, dark_blobs=3, bright_circles=2, crossing_lines=1,
                           noise_sigma_dn=2.0)
    for seed in range(8):
        frame = render_scene(CAM, pose, None, options, np.random.default_rng(100 + seed))
        result = detect(frame.image, "pattern")
        assert not result.found, f"false positive {result.best}"
        assert result.best is None and result.candidates == ()


def test_plain_black_disc_is_not_the_target() -> None:
    plain = TargetSpec(line_count=0)
    for dist in (20.0, 40.0):  # 48 and 24 px: the cross would be 5 and 2.4 px wide
        pose, placement = facing_target(dist, roll_deg=10.0, center_up_m=0.7, spec=plain)
        frame = render_scene(CAM, pose, placement, OUTDOOR, np.random.default_rng(2))
        assert not detect(frame.image, "pattern").found
        # ... while the plain-disc target spec finds it
        found = detect(frame.image, "pattern", target=plain)
        assert found.found and found.best.center_method == "ellipse"
        assert float(np.hypot(*(found.best.center_px - frame.truth.center_px))) < 0.5


def test_roi_and_expected_diameter() -> None:
    frame = scene(30.0, seed=6, lateral=4.0)
    t = frame.truth
    full = detect(frame.image, "pattern")
    x0, y0, x1, y1 = t.bbox
    roi = (x0 - 20, y0 - 20, x1 + 20, y1 + 20)
    crop = detect(frame.image, "pattern", roi=roi)
    # (the local background is estimated over the crop, so the levels differ a little)
    np.testing.assert_allclose(crop.best.center_px, full.best.center_px, atol=0.02)
    elsewhere = (0, 0, 100, 100) if t.center_px[0] > 200 else (500, 0, 640, 100)
    assert not detect(frame.image, "pattern", roi=elsewhere).found
    assert not detect(frame.image, "pattern", roi=(5, 5, 6, 6)).found  # degenerate ROI
    sized = detect(frame.image, "pattern", expected_diameter_px=t.diameter_px)
    assert sized.found and sized.best.diameter_px == pytest.approx(t.diameter_px, rel=0.05)
    assert not detect(frame.image, "pattern", expected_diameter_px=4 * t.diameter_px).found


def test_colour_and_float_images_are_accepted() -> None:
    frame = scene(30.0, seed=11)
    bgr = cv2.cvtColor(frame.image, cv2.COLOR_GRAY2BGR)
    a = detect(bgr, "pattern").best
    b = detect(frame.image.astype(np.float32) / 255.0, "pattern").best
    np.testing.assert_allclose(a.center_px, b.center_px, atol=0.05)
    np.testing.assert_array_equal(as_gray(bgr), frame.image)
    with pytest.raises(ValueError):
        as_gray(np.zeros((4, 4, 2)))
    with pytest.raises(ValueError):
        detect(frame.image, "sift")


def test_hough_finds_a_large_clean_disc() -> None:
    frame = scene(20.0, seed=8)
    result = detect(frame.image, "hough")
    assert result.found
    t = frame.truth
    errs = [float(np.hypot(*(d.center_px - t.center_px))) for d in result.candidates]
    assert min(errs) < 2.0
    best = result.candidates[int(np.argmin(errs))]
    assert best.diameter_px == pytest.approx(t.diameter_px, rel=0.1)
    assert best.center_method == "circle" and 0.0 <= best.score <= 1.0
    sized = detect(frame.image, "hough", expected_diameter_px=t.diameter_px)
    assert any(float(np.hypot(*(d.center_px - t.center_px))) < 2.0 for d in sized.candidates)
    for d in sized.candidates:
        assert 0.6 * t.diameter_px <= d.diameter_px <= 1.4 * t.diameter_px


def test_hough_sees_any_circle_including_plain_discs() -> None:
    # the thesis's caveat: Hough assumes the target is the only circle around
    pose, _ = facing_target(30.0)
    frame = render_scene(CAM, pose, None, SceneOptions(plain_discs=3),
                         np.random.default_rng(9))
    result = detect(frame.image, "hough")
    assert result.found
    centres = np.array([d["center_px"] for d in frame.distractors])
    near = [np.min(np.hypot(*(centres - c.center_px).T)) for c in result.candidates]
    assert min(near) < 3.0


def _real(name: str) -> np.ndarray:
    path = REAL / name
    if not path.exists():
        pytest.skip(f"real test image {path} is absent (../shared/realdata)")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None
    return img


def test_hough_on_opencv_smarties_photo() -> None:
    img = _real("smarties.png")
    # OpenCV's houghcircles sample settings: median 5, dp 1, minDist 10, 100/30, r 1..30
    cfg = DetectConfig(hough=HoughConfig(median_blur_px=5, canny_high=100,
                                         accumulator_threshold=30, min_radius_px=1,
                                         max_radius_px=30, min_dist_px=10, max_candidates=50))
    result = detect(img, "hough", cfg)
    assert 9 <= len(result.candidates) <= 16  # ~15 sweets; OpenCV's sample finds about 12
    radii = np.array([d.diameter_px / 2 for d in result.candidates])
    assert np.all((radii > 15) & (radii <= 30))  # the sweets are ~20-28 px in radius


def test_hough_on_coins_photo() -> None:
    img = _real("skimage_coins.png")
    cfg = DetectConfig(hough=HoughConfig(min_radius_px=10, max_radius_px=40,
                                         accumulator_threshold=30, min_dist_px=20,
                                         max_candidates=60))
    result = detect(img, "hough", cfg)
    assert 12 <= len(result.candidates) <= 40


@pytest.mark.parametrize("name", ["smarties.png", "board.jpg", "stuff.jpg",
                                  "skimage_coins.png"])
def test_pattern_finds_no_target_in_real_photos(name) -> None:
    img = _real(name)
    assert not detect(img, "pattern").found


def test_detect_config_loads_and_rejects_unknown_keys(tmp_path) -> None:
    assert load_detect_config() == DetectConfig()
    bad = tmp_path / "detect.yaml"
    bad.write_text("detect:\n  pattern:\n    treshold: otsu\n", encoding="utf-8")
    with pytest.raises(InputError, match="treshold"):
        load_detect_config(bad)
    with pytest.raises(InputError, match="max_diameter_px"):
        validate(PatternConfig, {"min_diameter_px": 50, "max_diameter_px": 20}, "x")
    with pytest.raises(InputError, match="median_blur_px"):
        validate(HoughConfig, {"median_blur_px": 4}, "x")


@pytest.mark.parametrize("threshold", ["otsu", "fixed"])
def test_other_thresholds_work_on_a_simple_scene(threshold) -> None:
    frame = scene(30.0, seed=10, options=SceneOptions(background="flat", noise_sigma_dn=2.0))
    cfg = DetectConfig(pattern=PatternConfig(threshold=threshold, fixed_threshold_dn=80))
    assert_found(frame, detect(frame.image, "pattern", cfg), 0.2)



def test_small_crossing_lines_on_dark_squares_are_not_targets() -> None:
    # the small-disc path's outline check: a cross on a dark square is not a disc
    pose, _ = facing_target(50.0)
    found = 0
    for seed in range(10):
        opts = SceneOptions(noise_sigma_dn=2.0, blur_sigma_px=0.5, crossing_lines=6,
                            dark_blobs=3)
        frame = render_scene(CAM, pose, None, opts, np.random.default_rng(500 + seed))
        found += detect(frame.image, "pattern").found
    assert found == 0


def _drawn(shape: str, size_px: float, angle_deg: float, cross_deg: float = 90.0,
           seed: int = 0) -> np.ndarray:
    """A dark disc or square of `size_px` with two white lines crossing at its centre
    (`cross_deg` apart), drawn at 8x and reduced (antialiased), blurred, with noise."""
    ss, n = 8, 96
    big = np.full((n * ss, n * ss), 170, np.uint8)
    c = np.array([n * ss / 2.0 + 3.0, n * ss / 2.0 - 2.0])  # pixel (387, 382) of the 8x
    half = 0.5 * size_px * ss
    if shape == "disc":
        cv2.circle(big, tuple(int(v) for v in c), int(half), 25, -1)
    else:
        t = np.radians(angle_deg + np.array([45.0, 135.0, 225.0, 315.0]))
        corners = c + np.sqrt(2.0) * half * np.column_stack((np.cos(t), np.sin(t)))
        cv2.fillConvexPoly(big, corners.astype(np.int32), 25)
    for a in (angle_deg, angle_deg + cross_deg):
        d = np.array([np.cos(np.radians(a)), np.sin(np.radians(a))]) * half
        cv2.line(big, tuple((c - d).astype(int)), tuple((c + d).astype(int)), 235,
                 max(1, int(0.1 * size_px * ss)))
    img = cv2.resize(big, (n, n), interpolation=cv2.INTER_AREA).astype(float)
    img = cv2.GaussianBlur(img, (0, 0), 0.6)
    img += np.random.default_rng(seed).normal(0.0, 2.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _under_the_horizon(seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """A 48 px target just under the horizon (the sky across its top) on blotchy ground
    (smooth noise, 14 DN sigma about 92 DN), drawn at 8x and reduced, blurred, with pixel
    noise: the image, the disc's centre and its radius (px)."""
    ss, n, r = 8, 120, 24.0
    cy = 60.0
    horizon = cy - 0.85 * r
    rng = np.random.default_rng(100 + seed)
    tex = cv2.GaussianBlur(rng.normal(0.0, 1.0, (n, n)), (0, 0), 2.5)
    tex = cv2.resize(tex / tex.std(), (n * ss, n * ss), interpolation=cv2.INTER_LINEAR)
    y = (np.arange(n * ss) + 0.5) / ss
    big = np.where(y[:, None] < horizon, 215.0, 92.0 + 14.0 * tex).astype(np.float32)
    c = np.array([n * ss / 2.0, cy * ss])
    cv2.circle(big, (int(c[0]), int(c[1])), int(r * ss), 55.0, -1)
    for a in (0.0, 90.0):
        d = np.array([math.cos(math.radians(a)), math.sin(math.radians(a))]) * r * ss
        cv2.line(big, tuple((c - d).astype(int)), tuple((c + d).astype(int)), 235.0,
                 int(0.2 * r * ss))
    img = cv2.resize(big, (n, n), interpolation=cv2.INTER_AREA).astype(float)
    img = cv2.GaussianBlur(img, (0, 0), 0.7) + rng.normal(0.0, 2.0, (n, n))
    return np.clip(img, 0, 255).astype(np.uint8), np.array([n / 2.0 - 0.5, cy - 0.5]), r


def test_the_rim_of_a_disc_under_the_horizon_is_traced_at_each_sectors_level() -> None:
    # the sky over a third of the ring lifts its level above the ground's blotches by the
    # disc's lower rim: one level for all rays (the ring's darker side) traced 54 of these
    # 60 rims on their ellipse; each ray at its sector's own level (not over the ring's)
    # traces 57, the fitted size within a pixel
    from vision import detect_fit as pf
    from vision.detect_pattern import _REACH_PAD_PX, _REACH_Q, _check_rim, _fit_rim

    cfg = load_detect_config(None).pattern
    passed, errors_px = 0, []
    for seed in range(60):
        img, centre, r = _under_the_horizon(seed)
        start = np.eye(2) * 0.9 * r  # (a start a tenth small and off centre)
        win = pf.window(img, centre, 0.5 * _REACH_Q * 1.8 * r + _REACH_PAD_PX, 3)
        fitted = _fit_rim(img, win, centre + np.array([1.0, -1.5]), start, TargetSpec(), cfg)
        if not isinstance(fitted, str) and _check_rim(*fitted, cfg, None) is None:
            passed += 1
            errors_px.append(abs(fitted[0].major_px - 2.0 * r))
    assert passed >= 55
    assert float(np.median(errors_px)) < 1.0


@pytest.mark.parametrize("size_px", [16.0, 19.0, 23.0])
def test_crossing_lines_on_a_dark_square_are_not_a_disc(size_px) -> None:
    # the rim's 4th angular harmonic: a square's corners stand out from the fitted
    # ellipse, a disc's rim does not (the same lines on a disc of the same size are found)
    for k, angle in enumerate((0.0, 20.0, 35.0)):
        for cross in (90.0, 65.0):
            square = _drawn("square", size_px, angle, cross, seed=k)
            assert not detect(square, "pattern").found, (size_px, angle, cross)
        disc = _drawn("disc", size_px, angle, seed=k)
        result = detect(disc, "pattern")
        assert result.found, (size_px, angle)
        centre = (np.array([387.0, 382.0]) + 0.5) / 8.0 - 0.5  # in the reduced image
        assert float(np.hypot(*(result.best.center_px - centre))) < 0.5


@pytest.mark.parametrize("size_px", [16.0, 23.0])
def test_rim_squareness_separates_a_square_from_a_disc(size_px) -> None:
    from vision.detect_pattern import _rim_ellipse

    centre = (np.array([387.0, 382.0]) + 0.5) / 8.0 - 0.5
    for k, angle in enumerate((0.0, 20.0, 35.0)):
        sq = {}
        for shape in ("square", "disc"):
            img = _drawn(shape, size_px, angle, seed=k).astype(np.float32)
            fit = _rim_ellipse(img, 0, 0, centre, np.eye(2) * 0.5 * size_px, 97.5)
            assert fit is not None
            sq[shape] = fit.squareness
        # corners ~41 % further than the sides (blurred: less) against a round rim
        assert sq["disc"] < 0.02 < 0.05 < sq["square"], (angle, sq)


def test_track_verifies_at_the_prediction_and_falls_back() -> None:
    from vision.detect import track

    frame = scene(30.0, 20.0, seed=12, lateral=3.0)
    full = detect(frame.image, "pattern")
    assert full.found
    best = full.best
    # at the previous detection: verified there, the same answer as the full search
    near = track(frame.image, best)
    assert near.search == "verify" and near.found
    np.testing.assert_allclose(near.best.center_px, best.center_px, atol=0.05)
    assert near.best.diameter_px == pytest.approx(best.diameter_px, rel=0.01)
    # a prediction a diameter off: the window search finds it
    off = track(frame.image, best, center_px=best.center_px + [best.diameter_px, 0.0])
    assert off.search in ("verify", "window") and off.found
    np.testing.assert_allclose(off.best.center_px, best.center_px, atol=0.05)
    # a prediction across the image: the full search
    far = np.array([frame.image.shape[1] - best.center_px[0], 40.0])
    lost = track(frame.image, center_px=far, diameter_px=best.diameter_px)
    assert lost.search == "full" and lost.found
    np.testing.assert_allclose(lost.best.center_px, best.center_px, atol=0.05)
    # nothing there: not found, after the full search
    pose, _ = facing_target(30.0)
    empty = render_scene(CAM, pose, None, OUTDOOR, np.random.default_rng(13))
    gone = track(empty.image, best)
    assert not gone.found and gone.search == "full"


def test_track_recentres_a_prediction_off_the_cross_but_not_onto_a_plain_disc() -> None:
    from vision.detect import track
    from vision.detect_pattern import verify_at

    frame = scene(50.0, 0.0, seed=5, lateral=0.5, roll=70.0)  # a ~19 px disc
    best = detect(frame.image, "pattern").best
    assert best is not None
    semi_minor = 0.5 * best.axes_px[1]
    for frac, ang in ((0.35, 30.0), (0.5, 135.0), (0.7, 250.0)):
        off = frac * semi_minor * np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang))])
        got = track(frame.image, best, center_px=best.center_px + off)
        # verified (not searched for in a window), at the full search's centre
        assert got.search == "verify", (frac, ang)
        np.testing.assert_allclose(got.best.center_px, best.center_px, atol=0.05)
    # a plain black disc (no lines) under the prediction is not made a target
    plain = TargetSpec(line_count=0)
    pose, placement = facing_target(50.0, roll_deg=10.0, center_up_m=0.7, spec=plain)
    disc = render_scene(CAM, pose, placement, OUTDOOR, np.random.default_rng(2))
    ref = detect(disc.image, "pattern", target=plain).best
    assert ref is not None
    cfg = DetectConfig().pattern
    for off in ([0.0, 0.0], [0.4 * 0.5 * ref.axes_px[1], 0.0]):
        assert verify_at(disc.image, ref.center_px + np.array(off), ref.axes_px, ref.angle_deg,
                         cfg, TargetSpec()) is None


def test_diameter_sigma_keeps_known_size_ranging_honest() -> None:
    # the range from the detected diameter (eq. 5.2) and its 1-sigma from diameter_sigma_px
    # cover the range the true apparent diameter gives ~95 % of the time, 20-100 m, both
    # noise levels of the bench (the small discs' size bias included in their sigma)
    from tools import bench_vision as bv
    from vision.ranging import range_from_known_size

    rng = np.random.default_rng(2024)
    pose0, _ = facing_target(50.0, camera_height_m=bv.CAMERA_HEIGHT_M)
    backgrounds = bv._backgrounds(CAM, pose0, rng)[:4]
    inside = n = 0
    for k in range(200):
        dist = (20.0, 30.0, 50.0, 80.0, 100.0)[k % 5]
        pose, placement = bv._scene(CAM, dist, 30.0 * (k % 2), rng, TargetSpec())
        opts = bv._options(("low", "high")[(k // 2) % 2], "none", backgrounds[k % 4], rng)
        frame = render_scene(CAM, pose, placement, opts, rng)
        best = detect(frame.image, "pattern").best
        t = frame.truth
        if best is None or np.hypot(*(best.center_px - t.center_px)) > max(2, t.diameter_px / 4):
            continue
        assert 0 < best.diameter_sigma_px < 0.5 * best.diameter_px
        r_true, _ = range_from_known_size(1.0, t.diameter_px, CAM)
        r, sigma = range_from_known_size(1.0, best.diameter_px, CAM,
                                         sigma_size_px=best.diameter_sigma_px)
        n += 1
        inside += abs(r - r_true) <= 1.96 * sigma
    assert n >= 180
    # 95 % expected; +-2.5 % is about two binomial sigmas at this count
    assert 0.925 <= inside / n <= 0.975, f"coverage {inside}/{n}"


CHESSBOARDS = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "images" \
    / "opencv_stereo_chessboard"


def test_pattern_finds_no_target_in_the_chessboard_photos() -> None:
    """OpenCV's 26 stereo-calibration photos (../shared/realdata): a chessboard's white
    crossings between dark squares have the cross's angular harmonic, as does a small
    chessboard's every square seen from afar; none is the target (the small-disc path's
    crossing candidates and the line-end test are what these guard)."""
    paths = sorted(CHESSBOARDS.glob("*.jpg"))
    if not paths:
        pytest.skip("../shared/realdata/images/opencv_stereo_chessboard is absent")
    found = [p.name for p in paths if detect(cv2.imread(str(p)), "pattern").found]
    assert found == []


@pytest.mark.slow
def test_diameter_is_unbiased_and_its_sigma_honest_per_distance() -> None:
    # The long form: bench vision's in-scope scenes straight on and at 30 degrees, both
    # noise levels, 24 frames a cell (480; a seed apart from the sigma model's fit, 200
    # and 300, and from the measurement quoted in the README, 100). Issue #12's targets: the
    # diameter within 2 % of the true apparent diameter to 80 m and 5 % at 100 m, per
    # cell; the 95 % interval of diameter_sigma_px holding the truth 93-97 % pooled, and
    # per distance (96 frames) no less than 89 % (95 % less ~2.5 binomial sigmas).
    from tools import bench_vision as bv

    rng = np.random.default_rng([400, 7])
    pose0, _ = facing_target(50.0, camera_height_m=bv.CAMERA_HEIGHT_M)
    backgrounds = bv._backgrounds(CAM, pose0, rng)
    inside: dict[float, list[bool]] = {}
    for dist in (20.0, 30.0, 50.0, 80.0, 100.0):
        for obliq in (0.0, 30.0):
            for noise in ("low", "high"):
                errs = []
                for _ in range(24):
                    pose, placement = bv._scene(CAM, dist, obliq, rng, TargetSpec())
                    bg = backgrounds[int(rng.integers(len(backgrounds)))]
                    frame = render_scene(CAM, pose, placement,
                                         bv._options(noise, "none", bg, rng), rng)
                    best = detect(frame.image, "pattern").best
                    t = frame.truth
                    if best is None or np.hypot(*(best.center_px - t.center_px)) > max(
                            2.0, t.diameter_px / 4):
                        continue
                    errs.append(best.diameter_px / t.diameter_px - 1.0)
                    inside.setdefault(dist, []).append(
                        abs(best.diameter_px - t.diameter_px) <= 1.96 * best.diameter_sigma_px)
                # the cell's mean error not significantly past the bound (2 standard
                # errors of the mean: at 80 m in high noise one frame's error is ~3 %)
                bound = 0.02 if dist <= 80.0 else 0.05
                assert len(errs) >= 12  # (at 100 m and 30 degrees in high noise ~75 % are found)
                sem = float(np.std(errs)) / math.sqrt(len(errs))
                assert abs(float(np.mean(errs))) < bound + 2.0 * sem, (dist, obliq, noise,
                                                                       np.mean(errs), sem)
    pooled = [v for vs in inside.values() for v in vs]
    assert 0.93 <= float(np.mean(pooled)) <= 0.97, f"pooled {np.mean(pooled):.3f}"
    for dist, vs in inside.items():
        assert float(np.mean(vs)) >= 0.89, f"{dist} m: {np.mean(vs):.3f} of {len(vs)}"
