"""vision/detect_pattern internals: the line fit's Jacobian, the contour-based regions, and a
narrow oblique disc the pyramid used to lose."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from vision import detect_pattern as dp
from vision.camera import CameraModel
from vision.detect import DetectConfig, PatternConfig, detect
from vision.render import SceneOptions, facing_target, render_scene
from vision.target import TargetSpec

CAM = CameraModel.from_focal_mm(5.4, 5.6, 640, 480)


@settings(max_examples=20, deadline=None)
@given(cx=st.floats(-3, 3), cy=st.floats(-3, 3), th0=st.floats(0, np.pi),
       th1=st.floats(0, np.pi), sigma=st.floats(0.4, 2.0))
def test_line_model_jacobian_matches_central_differences(cx, cy, th0, th1, sigma) -> None:
    pts = np.random.default_rng(0).uniform(-12, 12, (400, 2))
    hw = np.array([1.3, 0.9])
    x = np.array([cx, cy, th0, th1])
    model, jac = dp._lines_model_jac(pts, x[:2], x[2:], hw, sigma)
    assert np.allclose(model, dp._lines_model(pts, x[:2], x[2:], hw, sigma), atol=1e-12)
    step = 1e-6
    for j in range(4):
        e = np.zeros(4)
        e[j] = step
        hi = dp._lines_model(pts, (x + e)[:2], (x + e)[2:], hw, sigma)
        lo = dp._lines_model(pts, (x - e)[:2], (x - e)[2:], hw, sigma)
        assert np.allclose(jac[:, j], (hi - lo) / (2 * step), atol=1e-6)


def test_contour_regions_are_the_labelled_regions_with_holes_filled() -> None:
    """The filled regions from outer contours: the same boxes, and the same pixels as the
    8-connected labels with their holes filled (rings, blobs, thin diagonals, specks)."""
    rng = np.random.default_rng(4)
    mask = np.zeros((120, 160), np.uint8)
    for _ in range(25):
        c = (int(rng.integers(0, 160)), int(rng.integers(0, 120)))
        r = int(rng.integers(1, 12))
        cv2.circle(mask, c, r, 1, -1 if rng.random() < 0.6 else int(rng.integers(1, 3)))
    cv2.line(mask, (5, 5), (40, 40), 1, 1)  # 8-connected only
    mask |= (rng.random(mask.shape) < 0.01).astype(np.uint8)
    rects, pixels = dp._components(mask, filled=True)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    assert len(rects) == n - 1
    by_box = {tuple(int(v) for v in r[:4]): i for i, r in enumerate(rects)}
    for k in range(1, n):
        x, y, w, h = (int(v) for v in stats[k, :4])
        own = labels[y:y + h, x:x + w] == k
        i = by_box[(x, y, w, h)]
        assert np.array_equal(pixels(i).astype(bool), ndimage.binary_fill_holes(own))
        assert pixels.area(i) == stats[k, 4]  # its own pixels, not those in its holes
    outermost = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0]
    inside_holes = (n - 1) - len(outermost)
    assert inside_holes > 0  # the case that matters: regions lying in another's hole


def test_a_narrow_oblique_disc_is_one_region_and_found() -> None:
    """30 m at 60 degrees (32 x 16 px) in high noise: one pyramid level up its lines blur
    over most of it and its dark mask falls apart, so the level below keeps regions up to
    36 px (before: only its halves were found there, and the target was missed)."""
    rng = np.random.default_rng(8)
    options = SceneOptions(noise_sigma_dn=4.0, shot_noise=0.2, blur_sigma_px=0.8,
                           jpeg_quality=80, exposure=float(rng.uniform(0.7, 1.3)))
    pose, placement = facing_target(30.0, -60.0, camera_height_m=1.5,
                                    lateral_m=float(rng.uniform(-0.23, 0.23)) * 30,
                                    roll_deg=float(rng.uniform(0, 90)), center_up_m=0.75)
    frame = render_scene(CAM, pose, placement, options, rng)
    truth = frame.truth
    cfg, spec = PatternConfig(), TargetSpec()
    regions = dp._regions(frame.image, cfg, spec.line_width_fraction, cfg.min_diameter_px,
                          cfg.max_diameter_px)
    whole = [r for r in regions if np.hypot(*(r.center - truth.center_px)) < 2.0
             and abs(4.0 * np.sqrt(np.linalg.eigvalsh(r.cov)[1]) / truth.diameter_px - 1) < 0.25]
    assert whole, "no region holds the whole disc"
    result = detect(frame.image)
    assert result.found
    assert np.hypot(*(result.best.center_px - truth.center_px)) < 0.3


def _far_scene(seed: int):
    """100 m at 30 degrees in the bench's high noise (4 DN + shot noise, blur 0.8 px, JPEG
    80): a 10 px disc a few pixels under the horizon, its lines over most of it."""
    rng = np.random.default_rng(seed)
    options = SceneOptions(noise_sigma_dn=4.0, shot_noise=0.2, blur_sigma_px=0.8,
                           jpeg_quality=80, exposure=float(rng.uniform(0.7, 1.3)))
    pose, placement = facing_target(100.0, 30.0 if seed % 2 else -30.0, camera_height_m=1.5,
                                    lateral_m=float(rng.uniform(-0.2, 0.2)) * 100,
                                    roll_deg=float(rng.uniform(0, 90)),
                                    center_up_m=float(rng.uniform(0.5, 1.0)))
    return render_scene(CAM, pose, placement, options, rng)


def test_far_targets_in_high_noise_that_were_missed_are_found() -> None:
    """Missed before (the small-disc model's background by sectors put the sky on the grass
    above the rim, a larger disc won the shape search, the local-contrast candidate was a
    pixel off or absent, the rim's linear ramp left the blur's tail "dark outside"): found,
    within 0.5 px."""
    for seed in (3, 8, 14, 16, 35, 37):
        frame = _far_scene(seed)
        result = detect(frame.image)
        assert result.found, seed
        assert np.hypot(*(result.best.center_px - frame.truth.center_px)) < 0.5, seed


def test_small_disc_background_follows_the_horizon() -> None:
    """The row background: a horizontal edge through the ring (sky above, grass below) is
    kept where it is, where the ring's sectors would spread the sky's level over rows of
    grass."""
    yy, xx = np.mgrid[0:31, 0:31].astype(float)
    pix = np.column_stack((xx.ravel(), yy.ravel()))
    lin = np.where(pix[:, 1] < 9, 0.8, 0.2)  # the horizon 6 px above the centre (15, 15)
    r = np.hypot(pix[:, 0] - 15, pix[:, 1] - 15)
    ring = (r > 10) & (r < 13)
    bg = dp._row_background(pix, lin, ring, np.array([15.0, 15.0]))
    near = r < 9
    assert np.allclose(bg[near], lin[near])


REAL_IMAGES = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "images"


def test_a_target_on_a_dark_real_photo_is_found_from_its_crossing() -> None:
    """A 20 m target composited onto a chessboard photograph (../shared/realdata) that the
    dark-mask regions lose (the disc is not darker than local_ratio of its surround): found
    from its lines' crossing with cross_max_diameter_px 64, not without (the default)."""
    path = REAL_IMAGES / "opencv_stereo_chessboard" / "left01.jpg"
    if not path.is_file():
        pytest.skip("../shared/realdata/images is absent")
    img = cv2.resize(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), (640, 480),
                     interpolation=cv2.INTER_AREA)
    radiance = np.clip((img.astype(np.float32) / 255.0) ** 2.2, 0.02, 1.0)
    rng = np.random.default_rng(4)
    pose, placement = facing_target(20.0, 0.0, camera_height_m=1.5,
                                    lateral_m=float(rng.uniform(-0.2, 0.2)) * 20,
                                    roll_deg=float(rng.uniform(0, 90)), center_up_m=0.75)
    frame = render_scene(CAM, pose, placement, SceneOptions(background_radiance=radiance,
                                                            noise_sigma_dn=2.0,
                                                            blur_sigma_px=0.5), rng)
    on = DetectConfig(pattern=PatternConfig(cross_max_diameter_px=64.0))
    result = detect(frame.image, "pattern", on)
    assert result.found
    assert np.hypot(*(result.best.center_px - frame.truth.center_px)) < 0.5
    assert not detect(frame.image, "pattern").found  # (off by default)
