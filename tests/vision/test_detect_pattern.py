"""vision/detect_pattern internals: the line fit's Jacobian, the contour-based regions, and a
narrow oblique disc the pyramid used to lose."""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy import ndimage

from vision import detect_fit as pf
from vision import detect_kernels as kn
from vision import detect_pattern as dp
from vision import detect_regions as rg
from vision import detect_small as sp
from vision.camera import CameraModel
from vision.detect import DetectConfig, Detection, PatternConfig, detect
from vision.render import SceneOptions, facing_target, make_background, render_scene
from vision.target import TargetSpec

CAM = CameraModel.from_focal_mm(5.4, 5.6, 640, 480)


@settings(max_examples=20, deadline=None)
@given(cx=st.floats(-3, 3), cy=st.floats(-3, 3), th0=st.floats(0, np.pi),
       th1=st.floats(0, np.pi), sigma=st.floats(0.4, 2.0))
def test_line_model_jacobian_matches_central_differences(cx, cy, th0, th1, sigma) -> None:
    pts = np.random.default_rng(0).uniform(-12, 12, (400, 2))
    hw = np.array([1.3, 0.9])
    x = np.array([cx, cy, th0, th1])
    model, jac = pf.lines_model_jac(pts, x[:2], x[2:], hw, sigma)
    assert np.allclose(model, pf.lines_model(pts, x[:2], x[2:], hw, sigma), atol=1e-12)
    step = 1e-6
    for j in range(4):
        e = np.zeros(4)
        e[j] = step
        hi = pf.lines_model(pts, (x + e)[:2], (x + e)[2:], hw, sigma)
        lo = pf.lines_model(pts, (x - e)[:2], (x - e)[2:], hw, sigma)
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
    rects, pixels = rg._components(mask, filled=True)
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
    regions = rg.find_regions(frame.image, cfg, spec.line_width_fraction, cfg.min_diameter_px,
                          cfg.max_diameter_px)
    whole = [r for r in regions if np.hypot(*(r.center - truth.center_px)) < 2.0
             and abs(4.0 * np.sqrt(np.linalg.eigvalsh(r.cov)[1]) / truth.diameter_px - 1) < 0.25]
    assert whole, "no region holds the whole disc"
    result = detect(frame.image)
    assert result.found
    assert np.hypot(*(result.best.center_px - truth.center_px)) < 0.3


def _high_noise_scene(seed: int, distance_m: float, obliquity_deg: float):
    """A target at `distance_m` and +-`obliquity_deg` (by the seed's parity) in the bench's
    high noise (4 DN + shot noise, blur 0.8 px, JPEG 80), its place and roll drawn."""
    rng = np.random.default_rng(seed)
    options = SceneOptions(noise_sigma_dn=4.0, shot_noise=0.2, blur_sigma_px=0.8,
                           jpeg_quality=80, exposure=float(rng.uniform(0.7, 1.3)))
    pose, placement = facing_target(distance_m, obliquity_deg if seed % 2 else -obliquity_deg,
                                    camera_height_m=1.5,
                                    lateral_m=float(rng.uniform(-0.2, 0.2)) * distance_m,
                                    roll_deg=float(rng.uniform(0, 90)),
                                    center_up_m=float(rng.uniform(0.5, 1.0)))
    return render_scene(CAM, pose, placement, options, rng)


def _far_scene(seed: int):
    """100 m at 30 degrees in high noise: a 10 px disc a few pixels under the horizon, its
    lines over most of it."""
    return _high_noise_scene(seed, 100.0, 30.0)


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


def test_small_candidates_darkness_is_not_rounded_to_whole_dn() -> None:
    """The small-disc candidates' darkness against the sides is the mean of the grey
    erosion in float: a dark pixel of 90 DN on 100 DN, eroded (5 x 5) and averaged (7 x 7)
    about the centre, is (25 x 10) / 49 = 5.10 DN darker, over small_min_contrast_dn 5
    (uint8's blur rounded it to 5 DN, and 100 m discs 5.1-5.3 DN darker on dark grass,
    dev seeds 71/72, were no candidates)."""
    gray = np.full((41, 41), 100, np.uint8)
    gray[20, 20] = 90
    dark = sp._dark_against_sides(gray, np.array([20.0, 20.0]), math.sqrt(8.0 * 16.0))
    assert dark == pytest.approx(250.0 / 49.0, abs=1e-4)


def test_small_disc_background_follows_the_horizon() -> None:
    """The row background: a horizontal edge through the ring (sky above, grass below) is
    kept where it is, where the ring's sectors would spread the sky's level over rows of
    grass."""
    yy, xx = np.mgrid[0:31, 0:31].astype(float)
    pix = np.column_stack((xx.ravel(), yy.ravel()))
    lin = np.where(pix[:, 1] < 9, 0.8, 0.2)  # the horizon 6 px above the centre (15, 15)
    r = np.hypot(pix[:, 0] - 15, pix[:, 1] - 15)
    ring = (r > 10) & (r < 13)
    bg = sp.row_background(pix, lin, ring, np.array([15.0, 15.0]))
    near = r < 9
    assert np.allclose(bg[near], lin[near])


REAL_IMAGES = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "images"


def test_a_target_on_a_dark_real_photo_is_found_from_its_crossing() -> None:
    """A 20 m target composited onto a chessboard photograph (../shared/realdata) that the
    dark-mask regions lose (the disc is not darker than local_ratio of its surround): found
    from its lines' crossing with cross_max_diameter_px 64 (the default), not without."""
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
    off = DetectConfig(pattern=PatternConfig(cross_max_diameter_px=0.0))
    assert not detect(frame.image, "pattern", off).found


# a 256 x 256 crop of a bench-vision 1280 x 960 target frame (dev seed 111: 20 m at 30
# degrees, low noise, a 96 px disc just under the horizon): the truth's centre
_CROSS_LED_20M_TRUTH_PX = (128.061, 127.767)


def test_a_20_m_target_at_1280_is_reached_by_the_crossing_led_search(monkeypatch) -> None:
    """At 1280 x 960 a 20 m disc is 96 px. This one forms no whole dark-mask region (the
    sky above it takes the local background's level), and the crossing-led search, its
    sizes in proportion to the image's width (cross_max_diameter_px 64 at 640: 128 px),
    finds it within 0.5 px; at a fixed 64 px it started from a disc a third the size, read
    its "background" inside the disc, and found nothing (with the rim fit's one level for
    all rays: its fallback by background sector, `_fit_rim`, finds it from there too)."""
    tile = _found_on_1280_tile("cross_led_20m_1280.png", _CROSS_LED_20M_TRUTH_PX, 0.5, 96.47,
                               0.05)
    fixed = PatternConfig(cross_max_diameter_px=32.0)  # (64 px at 1280)
    monkeypatch.setattr(dp, "_fit_rim", lambda gray, win, c0, e_mat, spec, cfg:
                        dp._fit_rim_levels(win, c0, e_mat, spec, cfg, False))
    assert not dp.detect_pattern(tile, fixed, TargetSpec(), full_width_px=1280)


def _found_on_1280_tile(png: str, truth_px: tuple[float, float], max_off_px: float,
                        diameter_px: float, max_diameter_error: float) -> np.ndarray:
    """The tile `png` of tests/data (cut from a 1280 x 960 frame), after asserting that the
    pattern detector finds its target within `max_off_px` of `truth_px` and its diameter
    within `max_diameter_error` (relative) of `diameter_px`."""
    tile = cv2.imread(str(FP_DATA / png), cv2.IMREAD_GRAYSCALE)
    assert tile is not None
    found = dp.detect_pattern(tile, PatternConfig(), TargetSpec(), full_width_px=1280)
    assert found
    assert np.hypot(*(found[0].center_px - truth_px)) < max_off_px
    assert abs(found[0].diameter_px / diameter_px - 1.0) < max_diameter_error
    return tile


# a 192 x 192 tile of a bench-vision target frame (dev seed 161, 1280 x 960, 20 m at 60
# degrees, low noise, no clutter; a 96 x 38 px disc whose top is ~15 px under the horizon):
# the truth's centre, px
_CROSS_LED_20M_60DEG_TRUTH_PX = (96.407, 96.239)


def test_a_narrow_20_m_target_at_1280_is_verified_at_the_next_octaves_sizes(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Its dark mask merged with the ground's below the horizon (in its frame a region 108 px
    long, 11 px off, whose first look failed), this 96 x 38 px disc is left to the
    crossing-led search, whose crossing at the truth comes from the level below the disc's
    own (at its own, 12 x 5 px, the lines average away): tried at 0.75-1.33 times that
    level's radius, every start lay inside the disc ("contrast"). With the narrow shapes of
    the next octave too it is found within 0.1 px and its diameter within 2 %; without
    them, not."""
    tile = _found_on_1280_tile("cross_led_20m_60deg_1280.png", _CROSS_LED_20M_60DEG_TRUTH_PX,
                               0.1, 96.496, 0.02)
    monkeypatch.setattr(dp, "_CROSS_NEXT_OCTAVE", ())
    assert not dp.detect_pattern(tile, PatternConfig(), TargetSpec(), full_width_px=1280)


HIGH_NOISE = {"noise_sigma_dn": 4.0, "shot_noise": 0.2, "blur_sigma_px": 0.8,
              "jpeg_quality": 80}  # the bench's high noise (tools/bench_vision.NOISE)


def _cross_on_square(seed: int, disc_px: float, width_factor: float, turn_deg: float,
                     to_corners: bool = False, noise: dict | None = None,
                     crossing_deg: float = 90.0) -> np.ndarray:
    """A target-free frame with the bench's "crossing lines on a dark square" clutter
    (vision.render's crossing_lines): a square of the target's darkness, as large as a disc
    of `disc_px` (equal area), and two perpendicular bright lines through it `width_factor`
    times the target's line width at that disc, `turn_deg` from the square's diagonals
    (0: along them), as long as render's (d on a 0.7 d square) or, `to_corners`, ending at
    its corners, in the bench's high noise (or `noise`), drawn 4x finer and averaged
    down; the second line `crossing_deg` from the first (render's 34-92 degrees)."""
    spec, rng = TargetSpec(), np.random.default_rng(seed)
    pose0, _ = facing_target(50.0, camera_height_m=1.5)
    radiance = make_background(CAM, pose0, SceneOptions(), rng)
    k = 4
    side = disc_px * np.sqrt(np.pi) / 2.0  # the square of the disc's area
    width = width_factor * spec.line_width_fraction * disc_px
    # (corner to corner: cv2's round caps included)
    length = side * np.sqrt(2.0) - width if to_corners else side / 0.7
    c = np.array([rng.uniform(0.3, 0.7) * CAM.width, rng.uniform(0.3, 0.7) * CAM.height])
    big = cv2.resize(radiance, None, fx=k, fy=k, interpolation=cv2.INTER_NEAREST)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * side / 2 + c
    cv2.fillPoly(big, [np.round(corners * k).astype(np.int32)], spec.disc_reflectance)
    for a in np.radians([45.0 + turn_deg, 45.0 + turn_deg + crossing_deg]):
        d = 0.5 * length * np.array([np.cos(a), np.sin(a)])
        p0, p1 = (np.round((c + s * d) * k).astype(int) for s in (-1, 1))
        cv2.line(big, tuple(int(v) for v in p0), tuple(int(v) for v in p1),
                 spec.line_reflectance, max(1, int(round(width * k))))
    radiance = cv2.resize(big, (CAM.width, CAM.height), interpolation=cv2.INTER_AREA)
    options = SceneOptions(background_radiance=np.clip(radiance, 0.0, 1.0),
                           **(HIGH_NOISE if noise is None else noise))
    return render_scene(CAM, pose0, None, options, rng).image


def test_a_wide_cross_on_a_dark_square_is_not_a_target(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    """Crossing lines twice the target's width along a dark square's diagonals (a 20 px
    square disc: its rim's squareness is at the noise's, the lines end at the corners) got
    through the main path (seed 11's bench, high clutter): with the wide-lines test off
    (and the rim's square-beyond-doubt verdict, which now reads these corners through the
    lines' gaps too, and the outline's disc-or-square verdict) some frames still do; with
    either, none."""
    spec = TargetSpec()
    frames = [_cross_on_square(s, 20.0, 2.0, 0.0, to_corners=True) for s in range(8)]
    assert not any(dp.detect_pattern(f, PatternConfig(), spec) for f in frames)
    monkeypatch.setattr(dp, "_SQUARE_SIGMAS", np.inf)
    assert not any(dp.detect_pattern(f, PatternConfig(), spec) for f in frames)
    off = dataclasses.replace(PatternConfig(), max_wide_lines_gain=2.0)
    monkeypatch.setattr(dp, "_square_outline", lambda *a: None)  # (it takes these too)
    assert any(dp.detect_pattern(f, off, spec) for f in frames)


LOW_NOISE = {"noise_sigma_dn": 2.0, "blur_sigma_px": 0.5}  # the bench's low noise


def test_a_cross_on_a_dark_square_is_ruled_out_by_its_rim(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """Crosses of the target's width on 15 px dark squares in low noise, along the
    square's axes past its sides (as vision.render draws them; the rim rays miss the
    sides' middles and fit the corners) and along its diagonals to its corners (the rays
    miss the corners), 12 frames each: the bench's commonest false positives (held-out
    seeds 34-36, 400 target-free frames a condition). Main at d1e5948 took 22 of the 24;
    the square beyond doubt (the rim's least-squares 4th harmonic) and the crossing-led
    search's respect for it leave at most 6; without the two (and the outline's
    disc-or-square verdict, which takes some of them too), over 15."""
    spec, cfg = TargetSpec(), PatternConfig()
    frames = [_cross_on_square(s, 15.0, 1.0, turn, to_corners=turn == 0.0, noise=LOW_NOISE)
              for turn in (45.0, 0.0) for s in range(12)]

    def taken() -> int:
        return sum(bool(dp.detect_pattern(f, cfg, spec)) for f in frames)

    assert taken() <= 6
    monkeypatch.setattr(dp, "_SQUARE_SIGMAS", np.inf)
    monkeypatch.setattr(dp, "_RULED_OUT_SIZES", (np.inf, 0.0))
    monkeypatch.setattr(dp, "_square_outline", lambda *a: None)  # (it takes these too)
    assert taken() > 15


def _ruled_out(gray: np.ndarray, cfg: PatternConfig, spec: TargetSpec) -> list[np.ndarray]:
    """The centres of the main path's regions its verification ruled out as no target."""
    out = []
    regions = rg.dedupe(rg.find_regions(gray, cfg, spec.line_width_fraction, cfg.min_diameter_px,
                                     cfg.max_diameter_px, None))
    for r in dp._looked(gray, regions[: cfg.max_candidates], spec, cfg):
        why: list[str] = []
        if dp._verify(gray, r, spec, cfg, why, looked=True) is None \
                and why[-1].startswith(dp._NOT_A_TARGET):
            out.append(r.center)
    return out


def test_the_small_path_does_not_take_what_the_main_path_ruled_out(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A target-width cross past the sides of a 15 px dark square: where the main path
    found the rim not elliptical, the small-disc path (no such test) took it (seed 12's
    bench, high clutter) until it stopped looking where the main path ruled a target out
    (the outline's disc-or-square verdict, which takes them too, off for the latter)."""
    spec, cfg = TargetSpec(), PatternConfig()
    frames = [_cross_on_square(s, 15.0, 1.0, 25.0) for s in range(12)]
    ruled = [(f, _ruled_out(f, cfg, spec)) for f in frames]
    ruled = [(f, c) for f, c in ruled if c]
    assert ruled  # (the fixture makes such places)

    def taken(f: np.ndarray, centres: list[np.ndarray]) -> bool:
        return any(np.hypot(*(d.center_px - c)) < 0.5 * d.diameter_px
                   for d in dp.detect_pattern(f, cfg, spec) for c in centres)

    assert not any(taken(f, c) for f, c in ruled)
    monkeypatch.setattr(dp, "_NOT_A_TARGET", ())
    monkeypatch.setattr(dp, "_square_outline", lambda *a: None)  # (it takes these too)
    assert any(taken(f, c) for f, c in ruled)


def test_targets_the_size_of_those_squares_are_still_found() -> None:
    """The target at the two squares' sizes (20 px: ~48 m; 15 px: ~64 m), straight on and
    at 30 degrees, in the same high noise: found, each frame."""
    for dist, obl in ((48.0, 0.0), (48.0, 30.0), (64.0, 0.0), (64.0, 30.0)):
        for seed in range(2):
            rng = np.random.default_rng(seed)
            pose, placement = facing_target(dist, obl, camera_height_m=1.5,
                                            roll_deg=float(rng.uniform(0, 90)),
                                            center_up_m=0.75)
            frame = render_scene(CAM, pose, placement, SceneOptions(**HIGH_NOISE), rng)
            found = dp.detect_pattern(frame.image, PatternConfig(), TargetSpec())
            assert found, (dist, obl, seed)
            assert np.hypot(*(found[0].center_px - frame.truth.center_px)) < 1.0


def _disc_with_lines(horizon_y: float, reach_px: float):
    """Pixels of an 81 px square: a 12 px radius disc (40 DN) at (40, 40) on grass (110 DN)
    under sky (200 DN) above `horizon_y`, two 2.4 px lines (200 DN) at 45 and 135 degrees
    reaching `reach_px` from the centre; (pix, grey, centre, rq, thetas, half-widths)."""
    yy, xx = np.mgrid[0:81, 0:81].astype(float)
    pix = np.column_stack((xx.ravel(), yy.ravel()))
    c = np.array([40.0, 40.0])
    d = pix - c
    r = np.hypot(d[:, 0], d[:, 1])
    g = np.where(pix[:, 1] < horizon_y, 200.0, 110.0)
    g[r <= 12.0] = 40.0
    thetas = np.radians([45.0, 135.0])
    for th in thetas:
        across = np.abs(-np.sin(th) * d[:, 0] + np.cos(th) * d[:, 1])
        g[(across <= 1.2) & (r <= reach_px)] = 200.0
    return pix, g, c, r / 12.0, thetas, np.array([1.2, 1.2])


def test_the_line_end_test_is_not_fooled_by_a_horizon_beside_the_arms() -> None:
    """A horizon a few pixels above the disc runs through the upper arms' side bands, the
    sky beside each arm on one side only: lines that end at the rim read as ending (an arm
    counts as dark only against each side; the mean of both sides read -8 to -22 DN here,
    and a bench target 2 px under the horizon -0.68 of its contrast, rejected), and lines
    that go on past the rim still read as going on, horizon or not."""
    for horizon_y in (27.0, 28.0, 29.0, 30.0):
        pix, g, c, rq, thetas, hws = _disc_with_lines(horizon_y, 12.0)
        ext = pf.line_extension(pix, g, c, c, rq, thetas, hws)
        assert abs(ext) < 0.05 * (110.0 - 40.0), horizon_y
    for horizon_y in (-1.0, 30.0):  # (no horizon; a horizon)
        pix, g, c, rq, thetas, hws = _disc_with_lines(horizon_y, 20.0)
        assert pf.line_extension(pix, g, c, c, rq, thetas, hws) > 0.25 * (200.0 - 110.0)


@settings(max_examples=60, deadline=None)
@given(semi_major=st.floats(3.0, 40.0), ratio=st.floats(0.25, 1.0),
       angle=st.floats(0.0, math.pi), shift=st.floats(-2.0, 2.0),
       seed=st.integers(0, 2 ** 31 - 1))
def test_the_line_end_test_reads_the_same_band_given_the_minor_semi_axis(
        semi_major: float, ratio: float, angle: float, shift: float, seed: int) -> None:
    """`line_extension` with the ellipse's minor semi-axis looks only at the pixels that
    can lie in its band past the rim: the same value as without (bit for bit), on any
    ellipse, lines and grey levels."""
    rng = np.random.default_rng(seed)
    semi_minor = semi_major * ratio
    u = np.array([math.cos(angle), math.sin(angle)])
    e_mat = np.column_stack((u * semi_major, np.array([-u[1], u[0]]) * semi_minor))
    reach = int(1.65 * semi_major + 3)
    c = np.array([reach + 0.3, reach - 0.2])
    ys, xs = np.mgrid[0:2 * reach + 1, 0:2 * reach + 1]
    pix = np.column_stack((xs.ravel(), ys.ravel())).astype(np.float64)
    _, rq = pf.q_coords(pix, c, e_mat)
    thetas = np.array([angle + 0.3, angle + 0.3 + math.pi / 2])
    hws = np.array([0.1, 0.1]) * semi_minor
    g = rng.normal(110.0, 20.0, len(pix))
    lit = pf.lines_band(pix, c + shift, thetas, hws) > 0
    g[lit & (rng.random(len(pix)) < 0.7)] += 60.0
    full = pf.line_extension(pix, g, c, c + shift, rq, thetas, hws)
    assert pf.line_extension(pix, g, c, c + shift, rq, thetas, hws, semi_minor) == full


def _det(cx: float, cy: float, axes: tuple[float, float], angle_deg: float, score: float):
    c = np.array([cx, cy])
    return Detection(center_px=c, diameter_px=axes[0], axes_px=axes, angle_deg=angle_deg,
                        score=score, bbox=(0.0, 0.0, 1.0, 1.0), ellipse_center_px=c,
                        center_method="lines")


def test_a_part_of_a_disc_does_not_outrank_the_whole_disc() -> None:
    """The half of a 19 px disc above its horizontal line, fitted as a 17 x 6 px ellipse
    with the crossing at its edge, scored 0.82 against the whole disc's 0.79 and was the
    best detection, 5 px off (50 m, high noise): the whole disc is kept in its place. The
    same disc twice keeps the better; two discs apart are both kept."""
    whole = _det(100.0, 100.0, (19.6, 19.4), 0.0, 0.79)
    part = _det(100.1, 94.8, (17.0, 5.9), 0.0, 0.82)
    assert dp._distinct([part, whole]) == [whole]
    again = _det(100.3, 100.2, (19.5, 19.3), 0.0, 0.70)
    apart = _det(300.0, 100.0, (19.6, 19.4), 0.0, 0.75)
    assert dp._distinct([whole, again, apart]) == [whole, apart]


def test_a_small_rim_off_its_ellipse_does_not_rule_the_place_out() -> None:
    """Rim points off the ellipse rule a place out for the small-disc path only from a
    mean rim diameter of 14 px (an 80 m, 12 px target's rim read 0.73 of its points on it
    in high noise, and the small path, which finds it, did not look)."""
    cfg = PatternConfig()
    uniform = dp._Levels(120.0, 20.0, 200.0, 5.0)  # (spread 0.05 of the contrast)
    for size_px, ruled_out in ((12.0, False), (20.0, True)):
        rim = dp.RimFit(np.zeros(2), np.eye(2) * 0.5 * size_px, size_px, size_px, 0.0,
                        0.7, 0.0)
        why = dp._check_rim(rim, uniform, cfg, None)
        assert why is not None
        assert why.startswith(dp._NOT_A_TARGET) == ruled_out


# Two rims as _fit_rim fitted them (angles about the ellipse, deg; radial residuals, radii):
# a 50 m target at 60 degrees in high noise (19.6 x 10.7 px; dev seed 1303, frames.py --per
# 64 --dist 50 --obl 60 --cond high/none,high/clutter, frame 24), whose points beside one
# line's end read up to 0.22 radii inward, and a cross on a dark square (23.4 x 21.6 px;
# dev seed 1302's target-free frames, frame 541)
_TARGET_RIM_DEG = [69.4, 64.4, 59.3, 54.3, 49.3, 44.3, 355.1, 350.1, 345.2, 340.3, 335.4, 330.4,
                   325.4, 320.4, 259.4, 254.3, 249.2, 244.2, 239.1, 234.1, 229.1, 224.1, 179.8,
                   175.0, 170.1, 165.2, 160.2, 155.3, 150.4, 145.4, 140.4, 135.4, 130.4]
_TARGET_RIM_RESID = [-0.006, -0.000, 0.005, 0.014, 0.009, 0.008, -0.015, -0.018, -0.015, -0.007,
                     0.027, 0.010, -0.028, -0.020, 0.018, 0.008, 0.006, 0.005, 0.001, 0.007,
                     -0.007, -0.030, -0.216, -0.133, -0.099, -0.036, 0.120, 0.138, 0.032,
                     -0.018, -0.024, -0.047, -0.112]
_SQUARE_RIM_DEG = [72.9, 67.9, 62.8, 57.8, 52.8, 47.8, 42.8, 37.8, 32.9, 27.9, 338.6, 333.6, 328.6,
                   323.7, 318.6, 313.6, 308.6, 252.8, 247.8, 242.8, 237.7, 232.7, 227.7, 222.8,
                   217.8, 212.8, 163.6, 158.6, 153.7, 148.7, 143.7, 138.7, 133.7, 128.7]
_SQUARE_RIM_RESID = [0.058, 0.039, 0.017, -0.019, -0.031, -0.044, -0.036, -0.034, 0.007, 0.026,
                     0.063, 0.024, -0.006, -0.016, -0.024, -0.035, -0.042, 0.068, 0.029, 0.003,
                     -0.016, -0.016, -0.032, -0.035, -0.023, 0.000, 0.118, 0.070, 0.034, 0.001,
                     -0.017, -0.036, -0.043, -0.038]


def test_a_rim_read_off_in_one_place_is_no_square_beyond_doubt() -> None:
    """A square's rim keeps its 4th harmonic over the bound whichever quarter of it is
    left out (its four corners); a target's rim whose points beside one line's end read
    inward does not, and is not a square beyond doubt, though its harmonic over all its
    points is 3 standard errors over the bound (the plain bound still rules its region
    out: the lines-end look, which found it, may take it)."""
    cfg = PatternConfig()
    uniform = dp._Levels(120.0, 20.0, 200.0, 5.0)
    for deg, resid, beyond_doubt in ((_TARGET_RIM_DEG, _TARGET_RIM_RESID, False),
                                     (_SQUARE_RIM_DEG, _SQUARE_RIM_RESID, True)):
        rim = dp.RimFit(np.zeros(2), np.eye(2) * 10.0, 20.0, 20.0, 0.0, 1.0, 0.06,
                        np.radians(deg), np.asarray(resid))
        amp, se = rim.square_harmonic()
        assert amp - cfg.max_rim_squareness > dp._SQUARE_SIGMAS * se
        why = dp._check_rim(rim, uniform, cfg, None)
        assert why is not None
        assert why.startswith(dp._SQUARE_OUTLINE) == beyond_doubt
        assert why.startswith(dp._SQUARE_RIM) != beyond_doubt


def test_a_rim_fitted_beside_a_detection_gives_no_verdict_on_it(monkeypatch) -> None:
    """`_square_beyond_doubt`'s verdicts are read through the rim fitted about the
    detection only when that rim is the detection's disc (`_same_disc`): a rim a square
    beyond doubt at the detection's place refuses it; the same rim settled 4.5 px off it
    (a 50 m target at 60 degrees whose rim fitted a darker blotch beside it, dev seed
    1309) says nothing of it."""
    spec, cfg = TargetSpec(), PatternConfig()
    gray = np.full((120, 120), 100, np.uint8)
    det = _det(60.0, 60.0, (20.0, 10.0), 90.0, 0.9)
    uniform = dp._Levels(120.0, 20.0, 200.0, 5.0)

    def rim_at(cx: float, cy: float):
        return dp.RimFit(np.array([cx, cy]), np.eye(2) * 10.0, 20.0, 20.0, 0.0, 1.0, 0.06,
                         np.radians(_SQUARE_RIM_DEG), np.asarray(_SQUARE_RIM_RESID))
    for rim, refused in ((rim_at(60.5, 60.0), True), (rim_at(62.0, 64.0), False)):
        assert dp._same_disc(det, rim) == refused
        monkeypatch.setattr(dp, "_fit_rim", lambda *a, rim=rim: (rim, uniform))
        why = dp._square_beyond_doubt(gray, det, spec, cfg)
        assert (why is not None and why.startswith(dp._SQUARE_OUTLINE)) == refused
        assert refused or why is None


def test_a_rim_off_its_ellipse_on_a_varied_background_does_not_rule_the_place_out() -> None:
    """On a background whose spread is a good part of the disc's contrast (dark grass) a
    disc's rim is broken by the grass, and a rim off its ellipse does not rule the place
    out for the small-disc path (80 m targets on dark grass, dev seeds 71/72: their 14-16
    px rims read 0.57-0.74 of their points on the ellipse, background spread 0.27-0.69
    of the contrast, and the small path, which finds them, did not look); on a uniform
    one it still does."""
    cfg = PatternConfig()
    rim = dp.RimFit(np.zeros(2), np.eye(2) * 8.0, 16.0, 16.0, 0.0, 0.7, 0.0)
    for spread_dn, ruled_out in ((2.0, True), (12.0, False)):  # (contrast 20 DN)
        why = dp._check_rim(rim, dp._Levels(100.0, 80.0, 200.0, spread_dn), cfg, None)
        assert why is not None
        assert why.startswith(dp._NOT_A_TARGET) == ruled_out


def test_rim_points_out_in_a_dark_patch_do_not_count_against_the_ellipse() -> None:
    """A rim whose points beyond the ellipse are a dark patch touching it (the rays still
    dark past the rim: dark grass at 20-30 m, 1280 x 960) is on its ellipse without them
    (`_rim_fit_hidden_out`), and the ellipse is the disc's (the fit through all points,
    `kn.rim_fit`'s, is pulled out towards the patch); points inside it still count (a ray
    that turns light before the rim), and under half of all the points on it is no fit."""
    centre = np.array([60.0, 50.0])

    def points(n_on: int, n_off: int, off_radius_px: float) -> NDArray:
        on = np.linspace(0.0, 2.0 * math.pi, n_on, endpoint=False)
        off = np.linspace(0.2, 1.2, n_off)  # (a patch over a sixth of the rim)
        r = np.concatenate((np.full(n_on, 20.0), np.full(n_off, off_radius_px)))
        phi = np.concatenate((on, off))
        return centre + np.column_stack((r * np.cos(phi), r * np.sin(phi)))

    patch = points(40, 15, 26.0)
    status, *_, n_kept, _, _, _ = kn.rim_fit(patch, dp._RIM_NEAR, dp._RIM_NEAR_MIN)
    assert status == 0 and n_kept / len(patch) < PatternConfig().min_rim_inliers
    fit = dp._rim_fit_hidden_out(patch)
    assert fit is not None and fit.inlier_fraction == 1.0
    np.testing.assert_allclose(fit.center_px, centre, atol=0.05)
    assert fit.major_px == pytest.approx(40.0, abs=0.1)
    assert fit.minor_px == pytest.approx(40.0, abs=0.1)
    # every 4th point a fifth of the radius inside (a rim broken from inside): still off
    phi = np.linspace(0.0, 2.0 * math.pi, 55, endpoint=False)
    r = np.where(np.arange(55) % 4 == 0, 16.0, 20.0)
    inward = dp._rim_fit_hidden_out(centre + np.column_stack((r * np.cos(phi),
                                                               r * np.sin(phi))))
    assert inward is not None and inward.inlier_fraction < PatternConfig().min_rim_inliers
    # points all over (no rim): under half on any ellipse
    r = np.random.default_rng(0).uniform(12.0, 30.0, 55)
    assert dp._rim_fit_hidden_out(centre + np.column_stack((r * np.cos(phi),
                                                            r * np.sin(phi)))) is None


def test_a_target_turned_60_degrees_at_the_edge_of_the_view_is_found() -> None:
    """Turned 60 degrees and 0.23 of the width off the camera's axis (the bench's widest),
    a 20 m target reads an axis ratio of 0.30: min_axis_ratio 0.25 takes it in every
    frame, the former 0.3 lost some (measured 0.29-0.30)."""
    spec, cfg = TargetSpec(), PatternConfig()
    old = dataclasses.replace(cfg, min_axis_ratio=0.3)
    lost = 0
    for seed in range(8):
        rng = np.random.default_rng(seed)
        pose, placement = facing_target(20.0, 60.0, camera_height_m=1.5, lateral_m=-0.23 * 20,
                                        roll_deg=float(rng.uniform(0, 90)),
                                        center_up_m=float(rng.uniform(0.5, 1.0)))
        frame = render_scene(CAM, pose, placement,
                             SceneOptions(noise_sigma_dn=2.0, blur_sigma_px=0.5), rng)
        truth = frame.truth
        assert truth.axes_px[1] / truth.axes_px[0] < 0.305
        found = dp.detect_pattern(frame.image, cfg, spec)
        assert found, seed
        assert np.hypot(*(found[0].center_px - truth.center_px)) < 0.2, seed
        lost += not dp.detect_pattern(frame.image, old, spec)
    assert lost > 0


def test_the_small_path_keeps_to_its_own_sizes(monkeypatch: pytest.MonkeyPatch) -> None:
    """The small-disc path looks for discs up to small_max_diameter_px: what it verifies
    is accepted up to 1.1 of that, as the other paths' own ranges (it took a cross on a
    dark square at 18.7 px, 1280 x 960, where the main path had found the rim square)."""
    gray = np.full((120, 160), 128, np.uint8)  # (no dark region: the small path runs)
    cfg, spec = PatternConfig(), TargetSpec()
    monkeypatch.setattr(sp, "candidates", lambda *a, **k: [(np.array([80.0, 60.0]), False)])
    for size_px, kept in ((15.0, True), (1.1 * cfg.small_max_diameter_px + 1.0, False)):
        det = _det(80.0, 60.0, (size_px, size_px), 0.0, 0.9)
        monkeypatch.setattr(sp, "verify_small", lambda *a, det=det, **k: det)
        assert bool(dp.detect_pattern(gray, cfg, spec)) == kept, size_px


def test_a_far_target_in_high_noise_is_not_dark_outside_its_rim(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """80 and 100 m at 30 degrees in the bench's high noise (0.8 px blur, JPEG 80): the
    small model's disc at the configured 0.7 px edge is too sharp for these rims and left
    the blur's tail "dark outside the rim" (corner -0.12 to -0.17 on held-out seed 11's
    bench frames); refitted at the softer edge when it reads so, the target is found
    within 0.5 px, and was not without that refit."""
    for dist in (80.0, 100.0):
        rng = np.random.default_rng(118)
        options = SceneOptions(**HIGH_NOISE, exposure=float(rng.uniform(0.7, 1.3)))
        pose, placement = facing_target(dist, -30.0, camera_height_m=1.5,
                                        lateral_m=float(rng.uniform(-0.2, 0.2)) * dist,
                                        roll_deg=float(rng.uniform(0, 90)),
                                        center_up_m=float(rng.uniform(0.5, 1.0)))
        frame = render_scene(CAM, pose, placement, options, rng)
        result = detect(frame.image)
        assert result.found, dist
        assert np.hypot(*(result.best.center_px - frame.truth.center_px)) < 0.5, dist
        with monkeypatch.context() as m:
            m.setattr(sp, "_sharper_or_softer", lambda _m, best, *a: best)
            assert not detect(frame.image).found, dist


def test_a_region_larger_than_a_small_disc_does_not_rule_out_one_inside_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A region whose rim is not elliptical rules the place out for the small-disc path
    only if it is no larger than the discs that path takes (1.1 x small_max_diameter_px):
    an 80 m target merged with the grass under the horizon into a 28 px region (held-out
    seed 11, 30 deg, high noise, clutter) was not looked at, and the small path finds
    it; a 15 px cross on a dark square's region still rules its place out."""
    gray = np.full((120, 160), 128, np.uint8)
    cfg, spec = PatternConfig(), TargetSpec()
    centre = np.array([80.0, 60.0])
    monkeypatch.setattr(sp, "candidates", lambda *a, **k: [(centre + 1.0, False)])
    monkeypatch.setattr(sp, "verify_small", lambda *a, **k: _det(81.0, 61.0, (12.0, 12.0),
                                                                   0.0, 0.9))
    monkeypatch.setattr(dp, "_looked", lambda gray, regions, *a: regions)

    def not_elliptical(*a, trace=None, **k):
        a[4].append(f"{dp._NOT_ELLIPTICAL} (0.74 of its points on the ellipse)")

    monkeypatch.setattr(dp, "_verify", lambda g, r, s, c, why, **k: not_elliptical(
        g, r, s, c, why))
    for region_px, found in ((28.0, True), (15.0, False)):
        cov = np.eye(2) * (0.25 * region_px) ** 2  # a filled disc of that diameter
        region = rg.Region(centre, cov, (0, 0, 0, 0), 0.0)
        monkeypatch.setattr(rg, "find_regions", lambda *a, region=region, **k: [region])
        assert bool(dp.detect_pattern(gray, cfg, spec)) == found, region_px


def test_a_grass_blob_is_not_taken_for_a_small_target(monkeypatch: pytest.MonkeyPatch) -> None:
    """bench accuracy's closed loop at 8.4 m, seed 590, view 2 (the scene re-rendered from
    the trial's poses and its renderer's stream): the 115 px target is cut by the image's
    edge (29 % outside, rightly not taken) and the region verification took a 10 px dark
    grass blob for it (rim 0.82, cross 0.76: NEES 595, 7.8 m off). Under ~12 px its own
    tests thin out; the small model's cheap stages, which small main-path discs now pass
    too, reject the blob (sized fit 0.62). The target of view 1 is still found."""
    from vision.pose import CameraMount, camera_pose
    from vision.render import TargetPlacement

    cam = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480,
                      pixel_pitch_m=5.6e-6)
    mount = CameraMount(up_m=1.5)
    placement = TargetPlacement.standing(0.0, 8.4, 180.0, center_up_m=0.75)
    rng = np.random.default_rng(590 + 77)
    frames = [render_scene(cam, camera_pose(x, y, h, mount), placement,
                           SceneOptions(jpeg_quality=90), rng)
              for x, y, h in ((0.0, 0.0, 0.0),
                              (2.713554928668732, -0.09521701363095007, 358.6799076282834))]
    cfg, spec = PatternConfig(), TargetSpec()
    first, second = (dp.detect_pattern(f.image, cfg, spec) for f in frames)
    assert first and np.hypot(*(first[0].center_px - frames[0].truth.center_px)) < 0.5
    assert frames[1].truth.in_image_fraction < 0.75
    assert second == []
    monkeypatch.setattr(sp, "small_model_rejects", lambda *a, **k: None)
    blob = dp.detect_pattern(frames[1].image, cfg, spec)  # (without the small model's look)
    assert blob and np.hypot(*(blob[0].center_px - [207.5, 271.8])) < 1.0
    assert blob[0].diameter_px < 12.0


def test_small_targets_the_region_verification_finds_pass_the_small_model(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """80 m (12 px) targets straight on and at 30 degrees, low and high noise, with the
    small-disc path's candidates taken away (so what is found is the region
    verification's, confirmed by the small model's cheap stages): found within 0.5 px."""
    monkeypatch.setattr(sp, "candidates", lambda *a, **k: [])
    cfg, spec = PatternConfig(), TargetSpec()
    for seed, (obl, noise) in enumerate([(0.0, {"noise_sigma_dn": 2.0, "blur_sigma_px": 0.5}),
                                         (30.0, {"noise_sigma_dn": 2.0, "blur_sigma_px": 0.5}),
                                         (0.0, HIGH_NOISE), (30.0, HIGH_NOISE)]):
        rng = np.random.default_rng(seed)
        pose, placement = facing_target(80.0, obl, camera_height_m=1.5,
                                        roll_deg=float(rng.uniform(0, 90)), center_up_m=0.75)
        frame = render_scene(CAM, pose, placement, SceneOptions(**noise), rng)
        found = dp.detect_pattern(frame.image, cfg, spec)
        assert found, (obl, seed)
        assert found[0].diameter_px <= 1.1 * cfg.small_max_diameter_px
        assert np.hypot(*(found[0].center_px - frame.truth.center_px)) < 0.5, (obl, seed)


NARROW_DISCS = Path(__file__).resolve().parents[1] / "data" / "narrow_discs_50m_60deg.png"
# (80 x 80 crops of bench vision frames, 640 x 480, 50 m at 60 degrees in high noise, two
# with clutter, from a development seed; the truth's centres in each crop)
NARROW_CENTRES = ((40.446, 40.791), (40.029, 40.782), (40.575, 40.856))


def test_a_narrow_disc_cut_in_two_by_its_lines_is_found(monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    """50 m at 60 degrees (19 x 6.5 px, major axis vertical): the lines' bright crossing
    covers the middle of the narrow disc and its dark mask is two end caps, too small
    each, that the minimum filter (no wider than the disc) does not join. The vertical
    closing of the full-resolution mask joins them: found within 0.5 px, and not without
    it by the dark-mask regions (the crossing-led search, off here, finds these too)."""
    strip = cv2.imread(str(NARROW_DISCS), cv2.IMREAD_GRAYSCALE)
    cfg, spec = PatternConfig(cross_max_diameter_px=0.0), TargetSpec()
    for k, centre in enumerate(NARROW_CENTRES):
        crop = np.ascontiguousarray(strip[:, 80 * k:80 * (k + 1)])
        found = dp.detect_pattern(crop, cfg, spec, full_width_px=640)
        assert found, k
        assert np.hypot(*(found[0].center_px - centre)) < 0.5, k
        with monkeypatch.context() as m:
            m.setattr(rg, "_NARROW_JOIN_PX", 1)
            assert not dp.detect_pattern(crop, cfg, spec, full_width_px=640), k




def _narrow_disc(disc_dn: int, background_dn: int, turn_deg: float, seed: int,
                 dark_sector_deg: float = 360.0):
    """A 19.2 x 7.8 px disc (50 m at 60 degrees: a round one squeezed across by 26/64)
    with the target's two lines (a tenth of the diameter wide, 200 DN), turned by
    `turn_deg`, blurred 0.6 px, in 3 DN of noise: (image, centre, E of p = centre + E q).
    `dark_sector_deg`: only a sector of the disc this wide is dark (a blob under a cross)."""
    ss, n, side = 8, 64, 26
    big = np.full((n * ss, n * ss), background_dn, np.uint8)
    c = n * ss // 2
    cv2.ellipse(big, (c, c), (int(9.6 * ss), int(9.6 * ss)), 0.0, 0.0, dark_sector_deg,
                disc_dn, -1)
    for a in (turn_deg, turn_deg + 90.0):
        d = 9.6 * ss * np.array([np.cos(np.radians(a)), np.sin(np.radians(a))])
        cv2.line(big, tuple((c - d).astype(int)), tuple((c + d).astype(int)), 200,
                 int(1.9 * ss))
    img = cv2.copyMakeBorder(cv2.resize(big, (side, n), interpolation=cv2.INTER_AREA),
                             0, 0, 20, 20, cv2.BORDER_REPLICATE).astype(np.float32)
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(img, (0, 0), 0.6) + 3.0 * rng.standard_normal(img.shape)
    center = np.array([20.0 + (c + 0.5) * side / (n * ss) - 0.5, (c + 0.5) / ss - 0.5])
    e_mat = np.diag([9.6 * side / n, 9.6])
    return np.clip(img, 0, 255).astype(np.uint8), center, e_mat


def test_a_narrow_discs_contrast_is_read_off_its_lines() -> None:
    """A narrow disc 20 DN under its background: its two lines cover most of its core and
    lift the core's low quantile to within ~10 DN of the background (the contrast check
    refused such 50 m / 60 degree targets on dark grass); read off the lines (14-16 DN)
    it passes.
    The same lines on no disc still fail it, and so do they on a dark blob under a third
    of the disc (its core's off-line pixels are dark in part only: their median, not a
    low quantile)."""
    cfg, spec = PatternConfig(), TargetSpec()
    for turn in (10.0, 30.0, 60.0):
        for disc_dn, sector_deg, passes in ((100, 360.0, True), (120, 360.0, False),
                                            (80, 120.0, False)):
            img, c, e_mat = _narrow_disc(disc_dn, 120, turn, int(turn), sector_deg)
            win = pf.window(img, c, 2.0 * 9.6, 3)
            _, rq = pf.q_coords(win.pix, c, e_mat)
            lv = dp._levels(win, rq, c, e_mat, spec, cfg)
            assert isinstance(lv, str) != passes, (turn, disc_dn, lv)
            if passes:  # (and the whole core's quantile alone would have refused it)
                core_dn = np.quantile(win.g[rq < pf.CORE_Q], 0.25)
                assert lv.background_dn - core_dn < cfg.min_contrast_dn, (turn, core_dn)


def _narrow_scene(seed: int):
    """50 m at 60 degrees (19 x 6-9 px) in high noise, on procedural grass."""
    return _high_noise_scene(seed, 50.0, 60.0)


def test_a_narrow_discs_crossing_is_a_cross_led_candidate() -> None:
    """The crossing of a narrow disc's lines (50 m at 60 degrees, high noise) is among the
    cross-led candidates, within 1.5 px: these seeds had none there (the smoothed maximum
    sat a pixel or two along the near-vertical lines, where the rings' harmonic is lost)."""
    from vision.detect_candidates import cross_candidates
    for seed in (3, 25, 27, 28, 31):
        frame = _narrow_scene(seed)
        cands = cross_candidates(frame.image, 16.0, 64.0, 2, 4)
        err = [float(np.hypot(*(k.center_px - frame.truth.center_px))) for k in cands]
        assert min(err, default=np.inf) < 1.5, (seed, err)


def _off_centre_narrow_scene(seed: int):
    """50 m at 60 degrees in high noise, anywhere across the view as bench vision places
    it (up to 0.35 of the width off its centre): the bearing adds to the turn, and the
    disc is 0.3-0.67 as wide as high."""
    rng = np.random.default_rng(seed)
    half_fov = 0.35 * CAM.width / CAM.fx
    options = SceneOptions(noise_sigma_dn=4.0, shot_noise=0.2, blur_sigma_px=0.8,
                           jpeg_quality=80, exposure=float(rng.uniform(0.7, 1.3)))
    pose, placement = facing_target(50.0, 60.0 if seed % 2 else -60.0, camera_height_m=1.5,
                                    lateral_m=float(rng.uniform(-half_fov, half_fov)) * 50.0,
                                    roll_deg=float(rng.uniform(0, 90)),
                                    center_up_m=float(rng.uniform(0.5, 1.0)))
    return render_scene(CAM, pose, placement, options, rng)


# `_off_centre_narrow_scene`'s seeds whose disc (19 x 6-8 px) has no crossing among the
# candidates of its octave's pyramid level, where it is ~3 px across
_THIN_NARROW_SEEDS = (3, 8, 25, 31)


def _nearest_px(cands: list, truth_px: np.ndarray) -> float:
    return min((float(np.hypot(*(c.center_px - truth_px))) for c in cands), default=np.inf)


def test_a_thin_narrow_discs_crossing_is_a_narrow_candidate() -> None:
    """50 m at 60 degrees off the view's centre, high noise: no crossing within 1.5 px of
    the disc's centre among the octave's candidates (its lines, within a pixel of each
    other at its pyramid level, are averaged away), but one within 1 px among the narrow
    discs' (the rows halved, the columns kept)."""
    from vision.detect_candidates import cross_candidates, narrow_cross_candidates
    for seed in _THIN_NARROW_SEEDS:
        frame = _off_centre_narrow_scene(seed)
        truth = frame.truth.center_px
        assert _nearest_px(cross_candidates(frame.image, 16.0, 64.0, 2, 4), truth) > 1.5, seed
        assert _nearest_px(narrow_cross_candidates(frame.image, 16.0, 64.0, 2, 4),
                           truth) < 1.0, seed


def test_thin_narrow_discs_are_found_from_their_narrow_crossings(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The same scenes: found within 1 px (seeds 3 and 8 by the lines-end look at the
    narrow crossing), and not without the narrow discs' crossings; nor, for 3 and 8,
    with the lines-end look's outer-arm test failing."""
    cfg, spec = PatternConfig(), TargetSpec()

    def error_px(frame) -> float:
        found = dp.detect_pattern(frame.image, cfg, spec, full_width_px=640)
        return _nearest_px(found[:1], frame.truth.center_px)

    for seed in _THIN_NARROW_SEEDS:
        frame = _off_centre_narrow_scene(seed)
        assert error_px(frame) < 1.0, seed
        with monkeypatch.context() as m:
            m.setattr(dp, "narrow_cross_candidates", lambda *a, **k: [])
            assert error_px(frame) > 2.0, seed
        if seed in (3, 8):
            with monkeypatch.context() as m:
                m.setattr(dp, "_lines_end_outer_arm", lambda *a: 0.0)
                assert error_px(frame) > 2.0, seed


def test_a_crossing_is_verified_at_its_next_best_shapes(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    """Narrow targets that only the crossing-led search can find, missed when it verified
    each crossing at the best size of its own shape only (the first look over a grid of
    sizes and axis ratios ranks the disc's true shape below that one, and the verification
    started there fails): found within 0.5 px with the next best first looks verified, and
    not without them (nor the lines-end look, which finds seed 62 too)."""
    cfg, spec = PatternConfig(), TargetSpec()
    for seed in (62, 187):
        frame = _off_centre_narrow_scene(seed)
        found = dp.detect_pattern(frame.image, cfg, spec, full_width_px=640)
        assert found, seed
        assert np.hypot(*(found[0].center_px - frame.truth.center_px)) < 0.5, seed
        with monkeypatch.context() as m:
            m.setattr(dp, "_CROSS_MAX_LOOKS_VERIFIED", dp._CROSS_MAX_VERIFIED)
            m.setattr(dp, "_lines_end_led", lambda *args: None)
            found = dp.detect_pattern(frame.image, cfg, spec, full_width_px=640)
            assert not found or np.hypot(*(found[0].center_px - frame.truth.center_px)) \
                > 0.25 * frame.truth.diameter_px, seed


def test_a_verdict_on_the_lines_spacing_does_not_block_the_lines_end_look(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """50 m at 60 degrees in high noise (seed 9): the region verification started at the
    crossing refuses the disc on its lines' spacing (read through the ellipse of its own
    rim: 21 degrees off), and the lines-end look's whole model (its lines at the pattern's
    spacing through its own ellipse) finds it within 0.5 px; not when that verdict blocks
    the lines-end look as one on the disc's shape does."""
    cfg, spec = PatternConfig(), TargetSpec()
    frame = _narrow_scene(9)
    truth = frame.truth.center_px
    found = dp.detect_pattern(frame.image, cfg, spec, full_width_px=640)
    assert found and np.hypot(*(found[0].center_px - truth)) < 0.5

    class _NothingAdded(list):  # (no rim is ever read as refused on its spacing only)
        def __iadd__(self, other):
            return self

    verified = dp._crossings_verified
    monkeypatch.setattr(dp, "_crossings_verified",
                        lambda *args: verified(*args[:-1], _NothingAdded()))
    found = dp.detect_pattern(frame.image, cfg, spec, full_width_px=640)
    assert not found or np.hypot(*(found[0].center_px - truth)) \
        > 0.25 * frame.truth.diameter_px


def test_a_narrow_target_as_dark_as_its_surround_is_found_by_its_lines_ending_at_the_rim(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """50 m at 60 degrees in high noise, the disc no darker than the grass about it (these
    seeds' backgrounds): the region verification cannot trace its rim, but the whole
    model fitted at its crossing explains it, its lines ending at the rim. Found within
    0.5 px; not without the crossing-led search's lines-end look, nor with the lines-end
    gain it asks for out of reach (the narrow discs' crossings off: from seed 3's, found
    since, the region verification passes)."""
    cfg, spec = PatternConfig(), TargetSpec()
    out_of_reach = PatternConfig(small_undark_min_lines_end_gain=1e9)
    monkeypatch.setattr(dp, "narrow_cross_candidates", lambda *a, **k: [])
    for seed in (3, 11, 28):
        frame = _narrow_scene(seed)
        truth = frame.truth.center_px
        found = dp.detect_pattern(frame.image, cfg, spec, full_width_px=640)
        assert found and np.hypot(*(found[0].center_px - truth)) < 0.5, seed
        assert not dp.detect_pattern(frame.image, out_of_reach, spec, full_width_px=640), seed
        with monkeypatch.context() as m:
            m.setattr(dp, "_lines_end_led", lambda *args: None)
            assert not dp.detect_pattern(frame.image, cfg, spec, full_width_px=640), seed


# 96 x 96 tiles of bench-vision target frames (dev seeds 1307 and 1301, 640 x 480, 50 m at
# 60 degrees in high noise, on blotchy dark grass with no sky in the small model's support):
# the truth's centre, px
_TEXTURED_GRASS_TRUTH_PX = ((48.301, 48.366), (47.848, 48.067), (48.247, 48.253),
                            (47.976, 48.399))


def test_the_lines_end_look_reads_its_fit_clear_of_the_grass_texture(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Narrow targets on blotchy dark grass: the row background does not model the grass's
    texture, which fills ~85 % of a narrow disc's support, and the fit's plain ncc_support
    reads 0.83-0.87 at the narrow discs' crossing; corrected for the background's own
    residual the lines-end look finds each within 0.1 px, and without the correction
    refuses each on its ncc_support."""
    from vision.detect_candidates import narrow_cross_candidates
    img = cv2.imread(str(FP_DATA / "textured_grass_narrow_targets.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg, spec = PatternConfig(), TargetSpec()
    for k, truth in enumerate(_TEXTURED_GRASS_TRUTH_PX):
        tile = np.ascontiguousarray(img[:, 96 * k:96 * (k + 1)])
        cands = narrow_cross_candidates(tile, 16.0, 64.0, 2, 4)
        c = min(cands, key=lambda q: float(np.hypot(*(q.center_px - truth))))
        det = dp._lines_end_led(tile, c, spec, cfg)
        assert det is not None and np.hypot(*(det.center_px - truth)) < 0.1, k
        with monkeypatch.context() as m:
            m.setattr(sp, "_texture_free_ncc_support", lambda m_, best, *a: best.fit.ncc_support)
            trace: list = []
            assert dp._lines_end_led(tile, c, spec, cfg, trace) is None, k
            assert "ncc_support" in trace[-1], (k, trace[-1])


def test_the_lines_end_look_leaves_a_plainly_dark_disc_to_the_region_path(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The same look at the crossing of a narrow target plainly darker than its surround
    (43-63 DN on these seeds): refused, the region path's to verify (an X on a dark
    rectangle the region path had refused got through it); with no bound on the contrast
    it passes within 0.1 px."""
    from vision.detect_candidates import cross_candidates
    cfg, spec = PatternConfig(), TargetSpec()
    for seed in (4, 5, 6, 7):
        frame = _narrow_scene(seed)
        truth = frame.truth.center_px
        cands = cross_candidates(frame.image, 16.0, 64.0, 2, 4)
        c = min(cands, key=lambda k: float(np.hypot(*(k.center_px - truth))))
        trace: list = []
        assert dp._lines_end_led(frame.image, c, spec, cfg, trace) is None, seed
        assert "plainly dark" in trace[-1], (seed, trace[-1])
        with monkeypatch.context() as m:
            m.setattr(dp, "_LINES_END_MAX_CONTRAST", math.inf)
            det = dp._lines_end_led(frame.image, c, spec, cfg)
            assert det is not None and np.hypot(*(det.center_px - truth)) < 0.1, seed


def test_the_lines_end_look_takes_no_round_crossing(monkeypatch: pytest.MonkeyPatch
                                                     ) -> None:
    """Two 128 x 128 crops of target-free bench frames (seed 34, 640 x 480, clutter): a
    cross on grass under the horizon and a cross on a dark square (the frame's bottom rows
    replicated), each the first crossing. The lines-end look tries narrow shapes only and
    takes neither; with round shapes too (and the outline's disc-or-square verdict off,
    which takes the square), it takes both (as 22 and 29 px discs: in
    target-free frames of seeds 34 and 35, 7 of the 11 first crossings that passed the
    model's tests were round, and none narrower than 0.76)."""
    img = cv2.imread(str(FP_DATA / "round_crossings.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg, spec = PatternConfig(), TargetSpec()
    tiles = [np.ascontiguousarray(img[:, 128 * k:128 * (k + 1)]) for k in range(2)]
    for k, tile in enumerate(tiles):
        assert not dp.detect_pattern(tile, cfg, spec, full_width_px=640), k
    monkeypatch.setattr(dp, "_LINES_END_RATIOS", (1.0, *dp._LINES_END_RATIOS))
    monkeypatch.setattr(dp, "_square_outline", lambda *a: None)  # (it takes these too)
    for k, tile in enumerate(tiles):
        found = dp.detect_pattern(tile, cfg, spec, full_width_px=640)
        assert found and np.hypot(*(found[0].center_px - 64.0)) < 1.0, k


def test_the_lines_end_look_takes_no_star_on_black(monkeypatch: pytest.MonkeyPatch) -> None:
    """A 96 x 96 crop of a target-free bench vision frame cut from skimage's Hubble deep
    field (real-photo rows, 640 x 480, low noise, seed 1075, frame 64; its origin (116, 0)):
    a star, a bright blob on black at (47.7, 34.3), which the lines-end look fits as the
    short line across a narrow 18 x 5 px disc whose light it reads below black, nothing
    past the blob. Refused, as an arm short of the rim (0.28 of the crossing's light);
    with the region path's bound for that share instead of the look's own, found there
    (within 1 px, an 18 px target: as on main at b632b7c)."""
    img = cv2.imread(str(FP_DATA / "fp_star_deep_field.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg, spec = PatternConfig(), TargetSpec()
    star = np.array([47.7, 34.3])
    assert not dp.detect_pattern(img, cfg, spec, full_width_px=640)
    from vision.detect_candidates import narrow_cross_candidates
    c = min(narrow_cross_candidates(img, 16.0, 64.0, 2, 4),
            key=lambda k: float(np.hypot(*(k.center_px - star))))
    trace: list = []
    assert dp._lines_end_led(img, c, spec, cfg, trace) is None
    assert "an arm short of the rim" in trace[-1], trace[-1]
    monkeypatch.setattr(dp, "_LINES_END_MIN_OUTER_ARM", dp._MIN_OUTER_ARM_SHARE)
    found = dp.detect_pattern(img, cfg, spec, full_width_px=640)
    assert found and np.hypot(*(found[0].center_px - star)) < 1.0
    assert 16.0 < found[0].diameter_px < 20.0


FP_NARROW_START = Path(__file__).resolve().parents[1] / "data" / \
    "fp_cross_on_square_narrow_start.png"
# (a 96 x 96 crop of a target-free bench vision frame, 640 x 480, high noise with clutter,
# seed 35: a cross on a dark square, its centre near (55.5, 44.4))


def test_a_cross_led_start_that_settles_on_a_ruled_out_square_is_refused(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The region verification rules the square out (a square beyond doubt); a narrow
    start at its crossing, too high to be skipped as that region's shape, settles on the
    square (19.9 px), and the crossing-led search refuses the result as the ruled-out
    shape again (and as the disc its own first start refused on its outline, either test
    alone); it took it without both (and without the outline's disc-or-square verdict,
    which takes it too)."""
    crop = cv2.imread(str(FP_NARROW_START), cv2.IMREAD_GRAYSCALE)
    cfg, spec = PatternConfig(), TargetSpec()
    assert not dp.detect_pattern(crop, cfg, spec, full_width_px=640)
    for name in ("_settled_on_ruled_out", "_settled_on_refused"):
        with monkeypatch.context() as m:
            m.setattr(dp, name, lambda det, other: False)
            assert not dp.detect_pattern(crop, cfg, spec, full_width_px=640), name
    monkeypatch.setattr(dp, "_settled_on_ruled_out", lambda det, ruled_out: False)
    monkeypatch.setattr(dp, "_settled_on_refused", lambda det, refused: False)
    monkeypatch.setattr(dp, "_square_outline", lambda *a: None)  # (it takes these too)
    found = dp.detect_pattern(crop, cfg, spec, full_width_px=640)
    assert len(found) == 1 and np.hypot(*(found[0].center_px - (55.5, 44.4))) < 1.0


def _square_radius(phi: np.ndarray, turn_rad: float) -> np.ndarray:
    """A square's outline radius (half side 1) at angles phi, its sides turned turn_rad."""
    a = np.mod(phi - turn_rad + np.pi / 4, np.pi / 2) - np.pi / 4
    return 1.0 / np.cos(a)


@pytest.mark.parametrize("hidden", ["corners", "sides"])
def test_the_rim_harmonic_is_read_through_the_gaps_the_lines_leave(hidden: str) -> None:
    """A cross on a square hides its corners (lines along the diagonals) or its sides'
    middles (along its axes) from the rim rays (those within 14 deg of a line): the
    least-squares 4th harmonic reads at least 0.6 of the square's harmonic from all
    round, and twice the uniform-sampling mean (the squareness), which reads under 0.6
    of it (a 15 px square's cross along its diagonals: 0.041 against 0.091)."""
    phi_all = np.linspace(-np.pi, np.pi, 72, endpoint=False)
    r_all = _square_radius(phi_all, 0.3)
    full, _ = dp._harmonic(phi_all, r_all / r_all.mean() - 1.0, 4)
    centre = 0.3 + (np.pi / 4 if hidden == "corners" else 0.0)
    off = np.abs(np.mod(phi_all - centre + np.pi / 4, np.pi / 2) - np.pi / 4)
    seen = off > np.radians(14.0)
    phi, r = phi_all[seen], r_all[seen] / r_all[seen].mean() - 1.0
    amp, se = dp._harmonic(phi, r, 4)
    mean_form = 2.0 * np.hypot(np.mean(r * np.cos(4 * phi)), np.mean(r * np.sin(4 * phi)))
    assert amp > 0.6 * full and amp > 2.0 * mean_form, (amp, full, mean_form)
    assert mean_form < 0.6 * full
    assert se < 0.1 * amp


def test_the_rim_harmonic_standard_error_matches_monte_carlo() -> None:
    """Rim radii with a 4th harmonic of 0.1 and noise of 0.02, sampled with the gaps of a
    cross's lines: the amplitude's standard error from the fit's residuals is its Monte
    Carlo scatter over 2000 draws (within 10 %); on a round rim (no harmonic) a 3-sigma
    amplitude is as rare as for a Rayleigh variable (under 2 %, against 1.1 %)."""
    rng = np.random.default_rng(3)
    phi_all = np.linspace(-np.pi, np.pi, 72, endpoint=False)
    off = np.abs(np.mod(phi_all - 0.4 + np.pi / 4, np.pi / 2) - np.pi / 4)
    phi = phi_all[off > np.radians(14.0)]
    for amp_true in (0.1, 0.0):
        amps, ses = [], []
        for _ in range(2000):
            r = amp_true * np.cos(4 * (phi - 0.2)) + 0.02 * rng.standard_normal(len(phi))
            amp, se = dp._harmonic(phi, r, 4)
            amps.append(amp)
            ses.append(se)
        amps, ses = np.array(amps), np.array(ses)
        if amp_true > 0:
            assert np.sqrt(np.mean(ses ** 2)) == pytest.approx(float(np.std(amps)), rel=0.1)
        else:
            assert np.mean(amps / ses > 3.0) < 0.02


FP_DATA = Path(__file__).resolve().parents[1] / "data"

# Bench vision's target-free frames cut from real photographs are third-party pixels (the
# photo under ../shared/realdata or bundled with scikit-image): never copied into the repo,
# each is rebuilt here by the bench's own code from where its seeded stream stood before
# the frame. The stream: rng [seed, 0] (640 x 480) after its 6 procedural backgrounds, 400
# frames a condition, then the real frames before this one (400 a condition + 200 real, as
# the false-positive harvests that found them ran it); its position as 64-bit draws from
# the seeded state, and the 32-bit half it held (numpy buffers one for small integers).
# The photo was drawn from the bench's list then, this many long: the draw of its index
# takes the same bits whichever photo sits there.
_BENCH_REAL_IMAGES = 44


@functools.cache
def _bench_photos() -> dict[str, np.ndarray]:
    from tools import bench_vision as bv
    return dict(bv.real_images()[0])


def _bench_real_frame(seed: int, draws: int, half_u32: int | None, photo: str
                      ) -> np.ndarray:
    """The target-free bench vision frame cut from `photo` (a name of the bench's
    real_images()) where the stream [seed, 0] stood `draws` 64-bit draws in, holding the
    32-bit `half_u32`; skipped when the photo is absent."""
    from tools import bench_vision as bv
    image = _bench_photos().get(photo)
    if image is None:
        where = "../shared/realdata/images" if photo.startswith("realdata:") else "skimage.data"
        pytest.skip(f"the frame's photograph {photo} is absent ({where})")
    rng = np.random.default_rng([seed, 0])
    rng.bit_generator.advance(draws)
    if half_u32 is not None:
        rng.bit_generator.state = {**rng.bit_generator.state, "has_uint32": 1,
                                   "uinteger": half_u32}
    res = "640x480"
    plan = dataclasses.replace(bv.make_plan(False, None, None, (res,)), conditions=())
    pose0, _ = bv.facing_target(50.0, camera_height_m=bv.CAMERA_HEIGHT_M)
    frames = bv._negative_frames(plan, res, bv.camera_for(res), pose0, [],
                                 [(photo, image)] * _BENCH_REAL_IMAGES, rng)
    return next(iter(frames))[0]


def _tile(frame: np.ndarray, centre_px: tuple[int, int], side_px: int) -> np.ndarray:
    """A side_px square of frame about centre_px (x, y), its edges replicated past the
    frame's."""
    half = side_px // 2
    padded = np.pad(frame, half, mode="edge")
    x, y = centre_px
    return np.ascontiguousarray(padded[y:y + side_px, x:x + side_px])


# board.jpg x1.52 (seed 35, frame 1622) and x1.14 mirrored (frame 1759), 128 px crops at
# (x0, y0); skimage camera (seed 36, frame 1674), a 320 px crop
_BOARD = "realdata:circles_real/board.jpg"
_JUNCTION_OR_LETTER = {
    "board_letter_1": (35, (510_307_723, 1_445_810_058), _BOARD, (146, 19), 128),
    "board_letter_2": (35, (553_321_735, None), _BOARD, (399, 0), 128),
    "camera_junction": (36, (526_648_806, 295_919_923), "skimage:camera", (320, 50), 320),
}


@pytest.mark.parametrize("name", list(_JUNCTION_OR_LETTER))
def test_a_junction_or_a_letter_with_an_arm_missing_is_not_a_target(
        name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Target-free frames of bench vision (real photographs, low noise; cut about its false
    positives): a letter on the circuit board (board.jpg x1.52 and x1.14 mirrored, seed 35),
    11 and 8 px, its light strokes curved, and the cameraman's tripod (skimage camera, seed
    36), a bar ending at another, 20 px: the lines fitted through them have an arm that is
    not bright (their weakest arm 0.24 and -0.11 of the arms' mean, a target's 0.45 and
    more), nor, past 0.45 radii, as bright as at the crossing (the outer arms' test, which
    came later). Not found, with either test on its own; with both off, found (as on main
    at d1e5948)."""
    seed, (draws, half_u32), photo, (x0, y0), side_px = _JUNCTION_OR_LETTER[name]
    frame = _bench_real_frame(seed, draws, half_u32, photo)
    img = np.ascontiguousarray(frame[y0:y0 + side_px, x0:x0 + side_px])
    assert not detect(img, "pattern").found
    for test in ("_MIN_ARM_SHARE", "_MIN_OUTER_ARM_SHARE"):
        with monkeypatch.context() as m:
            m.setattr(dp, test, -np.inf)
            assert not detect(img, "pattern").found, test
    monkeypatch.setattr(dp, "_MIN_ARM_SHARE", -np.inf)
    monkeypatch.setattr(dp, "_MIN_OUTER_ARM_SHARE", -np.inf)
    assert detect(img, "pattern").found


def _tiles(name: str, side_px: int) -> list[np.ndarray]:
    """The square tiles of a fixture strip, left to right."""
    img = cv2.imread(str(FP_DATA / name), cv2.IMREAD_GRAYSCALE)
    assert img is not None and img.shape[1] % side_px == 0
    return [np.ascontiguousarray(img[:, k:k + side_px])
            for k in range(0, img.shape[1], side_px)]


# seed, frame, where its stream stood, the false positive's centre (rounded), px
_BOARD_VIAS = ((121, 1773, (557_727_105, None), (190, 50)),
               (122, 1634, (514_095_847, None), (480, 77)),
               (123, 1721, (541_405_049, None), (184, 69)),
               (124, 1730, (544_233_295, None), (162, 53)),
               (123, 1792, (563_697_648, 1_400_811_648), (586, 444)))


@pytest.mark.parametrize("source", ["board_vias", "grass_streak"])
def test_a_via_or_a_streak_on_a_blotch_is_not_a_target(
        source: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Target-free bench frames (dev seeds 121-124, cut 128 px about their false positives):
    five of board.jpg's vias, 7-11 px, a dark ring about a lighter hole in a bright pad (the
    photo x1-2, low noise, real backgrounds; rebuilt from ../shared), and a grass blotch
    with a light streak read as a 19 x 8 px disc (low noise, clutter; seed 121, frame 684,
    a 96 px tile). The lines fitted through them are bright at
    the crossing only: their weakest arm past 0.45 radii reads -0.6 to 0.2 of the lines'
    light at the crossing, a target's 1 less blur and noise (0.31 and more on 512 far
    targets of dev seed 125, 0.57 and more on 216 at 20-50 m of seed 126). Under ~12 px
    the other arm and sector tests have too few pixels to speak. None found; with the
    outer arms' test off, each (as on main at 022b941)."""
    if source == "board_vias":
        tiles = [_tile(_bench_real_frame(seed, draws, half_u32, _BOARD), centre, 128)
                 for seed, _frame, (draws, half_u32), centre in _BOARD_VIAS]
    else:
        tiles = _tiles("fp_grass_streak.png", 96)
    cfg, spec = PatternConfig(), TargetSpec()
    found = [bool(dp.detect_pattern(t, cfg, spec, full_width_px=640)) for t in tiles]
    assert not any(found)
    monkeypatch.setattr(dp, "_MIN_OUTER_ARM_SHARE", -np.inf)
    if source == "grass_streak":
        # (its 4 px semi-minor axis is under the line-end test's floor no more since session
        # 13, and that test refuses it too: void, so that the outer arms' test is tested)
        monkeypatch.setattr(dp.pf, "line_extension", lambda *a, **k: None)
    found = [bool(dp.detect_pattern(t, cfg, spec, full_width_px=640)) for t in tiles]
    assert all(found)


def test_grass_blotches_under_the_horizon_are_not_a_small_target() -> None:
    """An 11 x 9 px patch of grass blotches just under the horizon (one of dev seed 1409's
    procedural backgrounds at 640 x 480, three low-noise frames, one mirrored; cut 96 px
    about it): a lighter cross between four dark blotches passed every other test of the
    region verification (semi-minor axis 4.2 px, under the line-end test's old 6 px floor).
    Not found; with the line-end test void it is, about the blotches' crossing."""
    cfg, spec = PatternConfig(), TargetSpec()
    tiles = _tiles("fp_grass_blotches_horizon.png", 96)
    assert not any(dp.detect_pattern(t, cfg, spec, full_width_px=640) for t in tiles)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(dp.pf, "line_extension", lambda *a, **k: None)
        found = [dp.detect_pattern(t, cfg, spec, full_width_px=640) for t in tiles]
    assert all(found)
    assert all(9.0 < f[0].diameter_px < 12.0 for f in found)


def test_far_targets_whose_arms_read_weakest_are_still_found() -> None:
    """The four 100 m targets at 30 degrees in high noise (9.6 px) whose weakest outer arm
    read lowest on dev seed 125 (0.31-0.46 of the light at the crossing; cut 96 px about
    them): each found, within a pixel of its truth (the tile's centre, to the pixel)."""
    cfg, spec = PatternConfig(), TargetSpec()
    for tile in _tiles("far_targets_weak_arms.png", 96):
        found = dp.detect_pattern(tile, cfg, spec, full_width_px=640)
        assert found and np.hypot(*(found[0].center_px - 48.0)) < 1.0


def test_a_cross_over_a_dark_square_at_a_narrow_angle_is_not_a_target(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Lines crossing at 46 degrees over a 39 px dark square, as long as vision.render
    draws them, low noise, 12 frames: seen through a narrow ellipse about them the lines
    are equally spaced, and such an X got through (held-out seed 37, low noise with
    clutter, 50 px, from the crossing-led search); but the two sectors between the arms
    along the lines' narrow bisector lie mostly off the square, in the background (0.06
    of the disc's contrast there; 0.03-0.16 by the least-squares form), where a target's
    disc is dark in all four (0.69 and more over 896 hits of seeds 5 and 11; 0.83 and
    more by the least-squares form, dev seeds 125-126). None taken; without the sectors'
    test, some."""
    spec, cfg = TargetSpec(), PatternConfig()
    frames = [_cross_on_square(s, 44.0, 1.0, 90.0 - 45.0 - 23.0, noise=LOW_NOISE,
                               crossing_deg=46.0) for s in range(12)]

    def taken() -> int:
        return sum(bool(dp.detect_pattern(f, cfg, spec)) for f in frames)

    assert taken() == 0
    monkeypatch.setattr(dp, "_MIN_SECTOR_DARKNESS", -np.inf)
    assert taken() > 0


_GRASS = (522_254_173, 91_105_551)  # where seed 134's stream stood before its frame 1660


def test_grass_blades_crossing_over_a_gap_are_not_a_target(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A target-free bench frame (fresh seed 134, skimage grass at 1-2x, low noise): two
    grass blades crossing over a dark gap between others, read as a 21.6 x 16.9 px disc
    that passed every test; one of the sectors between the blades is grass, not disc. Its
    sectors' levels by least squares over the core (the lines' blur in the model) read it
    0.25 of the disc's contrast, where a target's read 0.83 and more (728 targets of dev
    seeds 125-126); the mean of the pixels off the lines, the test's earlier form, had
    read 0.66. Not found; with the sectors' test off, found (as on main at 7809c46). (The
    whole frame, 1660 of the stream: cut smaller it is not found even with the test off.)"""
    img = _bench_real_frame(134, *_GRASS, "skimage:grass")
    cfg, spec = PatternConfig(), TargetSpec()
    assert not dp.detect_pattern(img, cfg, spec, full_width_px=640)
    monkeypatch.setattr(dp, "_MIN_SECTOR_DARKNESS", -np.inf)
    assert dp.detect_pattern(img, cfg, spec, full_width_px=640)


def test_a_cross_past_a_dark_squares_sides_is_not_a_target(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """A bench frame (held-out seed 37, high noise with clutter, cut about its false
    positive): thick lines past a small dark square's sides, the rim fitted about their
    ends (21 px), two of the sectors between the arms the background's (0.20 and 0.28 of
    the disc's contrast; -0.04 by the least-squares form; a target's lightest read 0.69
    and more over 896 hits of seeds 5 and 11). Not found; with the sectors' test off (and
    the outline's disc-or-square verdict, which takes it too), found (as on main at
    476e9e9)."""
    img = cv2.imread(str(FP_DATA / "fp_cross_past_a_square.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    assert not detect(img, "pattern").found
    monkeypatch.setattr(dp, "_MIN_SECTOR_DARKNESS", -np.inf)
    monkeypatch.setattr(dp, "_square_outline", lambda *a: None)  # (it takes these too)
    assert detect(img, "pattern").found


@pytest.mark.parametrize("name, verdict", [("fp_small_cross_square_1.png", "region"),
                                           ("fp_small_cross_spacing_1.png", "spacing"),
                                           ("fp_small_cross_spacing_2.png", "spacing")])
def test_the_small_path_takes_no_cross_on_a_square_its_rim_rules_out(
        name: str, verdict: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Bench frames (held-out seeds 111-113, high noise with clutter, cut about their false
    positives): crosses on 16 px dark squares that the region verification rejected and
    the small-disc path then took, its model's ellipse shaped to the lines: the region's
    rim a square beyond doubt, but the region (17.9 px) larger than the small path's discs,
    so its place was not ruled out for it; or the lines 19-23 degrees off their spacing
    through the rim, which the small path's detection, its rim fitted again, now reads too.
    Not found; without the verdict that rejects it (and the outline's disc-or-square
    verdict, which takes two of them too), found (as on main at 476e9e9)."""
    img = cv2.imread(str(FP_DATA / name), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    assert not detect(img, "pattern").found
    if verdict == "region":
        monkeypatch.setattr(dp, "_RULES_OUT_ANY_SIZE", ())
    else:
        monkeypatch.setattr(dp, "_spacing_through_rim", lambda *args: None)
    monkeypatch.setattr(dp, "_square_outline", lambda *a: None)  # (it takes these too)
    assert detect(img, "pattern").found


# 96 x 96 tiles of bench-vision target frames on dark grass (dev seed 72, 640 x 480, high
# noise, 100 m): the truth's centre in each tile, px
_DARK_GRASS_TRUTH_PX = ((48.364, 47.740), (47.745, 48.120), (47.925, 47.996))
_SMALL_D_PX = math.sqrt(8.0 * 16.0)  # the small path's nominal disc with no expected size


def test_a_far_target_no_darker_than_the_dark_grass_is_found() -> None:
    """At 100 m on dark grass the disc is no darker than the grass's blotches beside it:
    the first crossing fails small_min_contrast_dn, is kept as undark, and the target is
    found within 0.5 px; with the undark crossing's lines-end test out of reach, not found
    (as on main before it)."""
    img = cv2.imread(str(FP_DATA / "dark_grass_100m_targets.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg = PatternConfig()
    off = DetectConfig(pattern=PatternConfig(small_undark_min_lines_end_gain=1e9))
    for k, truth in enumerate(_DARK_GRASS_TRUTH_PX):
        tile = np.ascontiguousarray(img[:, 96 * k:96 * (k + 1)])
        centre, undark = sp.candidates(tile, cfg, _SMALL_D_PX, cfg.min_diameter_px, 2)[0]
        assert np.hypot(*(centre - truth)) < 1.5, k
        assert undark, k  # it failed the dark test
        result = detect(tile, "pattern")
        assert result.found, k
        assert np.hypot(*(result.best.center_px - truth)) < 0.5, k
        assert not detect(tile, "pattern", off).found, k


# 64 x 128 rows of bench-vision target frames (dev seeds 112 #96 #98 and 115 #357 #375, 640 x
# 480, 100 m, high noise, clutter): on the left, the 64 x 64 tile about the frame's strongest
# small crossing, a grass or clutter crossing no darker than its sides that fails the small
# checks; on the right, the tile about the target, also no darker than its sides; the truth's
# centre in each row, px
_UNDARK_SECOND_TRUTH_PX = ((95.769, 31.847), (95.566, 31.711), (95.915, 31.559),
                           (95.779, 31.949))


def test_a_far_target_whose_crossing_is_the_second_undark_one_is_found(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """On dark grass the strongest crossing no darker than its sides is now and then the
    grass's or a clutter line's, which fails the small checks, and the target's is the
    second: both are kept as undark, and the target is found within 0.5 px; with only the
    strongest kept (as on main before 4dabca9), not found."""
    img = cv2.imread(str(FP_DATA / "undark_second_crossings.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg = PatternConfig()
    rows = [np.ascontiguousarray(img[64 * k:64 * (k + 1)]) for k in range(4)]
    for k, (row, truth) in enumerate(zip(rows, _UNDARK_SECOND_TRUTH_PX, strict=True)):
        cands = sp.candidates(row, cfg, _SMALL_D_PX, cfg.min_diameter_px, 2)
        (first, first_undark), (second, second_undark) = cands[:2]
        assert first_undark and np.hypot(*(first - truth)) > 30.0, k
        assert second_undark and np.hypot(*(second - truth)) < 1.5, k
        result = detect(row, "pattern")
        assert result.found, k
        assert np.hypot(*(result.best.center_px - truth)) < 0.5, k
    monkeypatch.setattr(sp, "_UNDARK_RANKS", 1)
    for k, row in enumerate(rows):
        assert not detect(row, "pattern").found, k


# 96 x 192 px of a bench-vision target frame (dev seed 1306 #109, 640 x 480, 100 m at 30
# degrees, high noise, clutter): on the left, a cross on a dark square no darker than its
# sides, whose crossing is found twice, 0.4 px apart; on the right, the target, also no
# darker than its sides; the truth's centre, px
_CROSSING_TWICE_TRUTH_PX = (144.4, 48.248)


def test_the_undark_ranks_are_of_distinct_places(monkeypatch: pytest.MonkeyPatch) -> None:
    """A crossing found twice (0.4 px apart) is one place: it takes one of the undark
    ranks, the target's crossing the other, and the target is found within 0.5 px; with
    every crossing its own place (as before: the one place took both ranks), not found."""
    img = cv2.imread(str(FP_DATA / "far_crossing_twice.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg = PatternConfig()
    (first, first_undark), (second, second_undark) = sp.candidates(
        img, cfg, _SMALL_D_PX, cfg.min_diameter_px, 2)[:2]
    assert first_undark and np.hypot(*(first - _CROSSING_TWICE_TRUTH_PX)) > 30.0
    assert second_undark and np.hypot(*(second - _CROSSING_TWICE_TRUTH_PX)) < 1.5
    result = detect(img, "pattern")
    assert result.found
    assert np.hypot(*(result.best.center_px - _CROSSING_TWICE_TRUTH_PX)) < 0.5
    monkeypatch.setattr(sp, "_CROSS_SAME_PX", 0.0)
    assert not detect(img, "pattern").found


def test_no_crossing_is_undark_where_its_darkness_cannot_be_measured() -> None:
    """A crossing within the dark test's reach of the border has no sides to be darker
    than: not a candidate at all, undark or not (a 9 px crossing of stripes at a photo's
    top edge got through as one)."""
    img = cv2.imread(str(FP_DATA / "dark_grass_100m_targets.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg = PatternConfig()
    tile = np.ascontiguousarray(img[:, :96])
    truth = np.array(_DARK_GRASS_TRUTH_PX[0])
    assert sp.candidates(tile, cfg, _SMALL_D_PX, cfg.min_diameter_px, 2)[0][1]
    top = np.ascontiguousarray(tile[40:])  # the same target 8 px from the top
    cands = sp.candidates(top, cfg, _SMALL_D_PX, cfg.min_diameter_px, 2)
    assert not any(np.hypot(*(c - (truth - (0.0, 40.0)))) < 3.0 for c, _ in cands)


# 64 x 64 tiles of target-free bench frames (seeds 34 and 75, 640 x 480): a small crossing
# that passes the small checks at the centre of each, px
_UNDARK_NULL_PX = ((32.5, 32.03), (32.5, 31.956))


def test_a_crossing_no_darker_than_its_sides_needs_the_whole_model_and_ended_lines(
        ) -> None:
    """Crossings that pass the small verification's checks as they are, and are turned
    down when their disc is no darker than its sides: a clutter line on grass (ncc_support
    0.95: the model fits, but its lines run on past the rim, lines-end gain 1.01) and an X
    on a dark blob (gain 1.66, but ncc_support 0.90). Neither test alone would do."""
    img = cv2.imread(str(FP_DATA / "undark_crossings.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg, spec = PatternConfig(), TargetSpec()
    e_mat0 = np.eye(2) * 0.5 * _SMALL_D_PX
    for k, (centre, why) in enumerate(zip(_UNDARK_NULL_PX, ("lines end gain", "ncc_support"),
                                          strict=True)):
        tile = np.ascontiguousarray(img[:, 64 * k:64 * (k + 1)])
        assert sp.verify_small(tile, np.array(centre), e_mat0, spec, cfg) is not None, k
        trace: list = []
        assert sp.verify_small(tile, np.array(centre), e_mat0, spec, cfg, trace,
                               undark=True) is None, k
        assert why in trace[-1], (k, trace[-1])


# 96 x 96 tiles of bench-vision target frames in high noise (dev seeds 113, 72 and 112, 640 x
# 480: 100 m and 80 m at 30 degrees, the last no darker than its sides): the truth's centre
_SOFT_EDGE_TRUTH_PX = ((48.139, 47.96), (47.752, 47.75), (48.242, 47.939))


def test_a_far_target_whose_lines_spill_over_its_disc_is_refitted_at_a_softer_edge(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """In the bench's high noise (0.8 px blur and JPEG 80) the lines of a 10-12 px disc
    spill wider than the configured edge, and at that edge the fit puts their light on the
    disc: "disc not dark" (0.60-0.65 of the background). Refitted at the softer edge, as
    for "dark outside the rim", each is found within 0.5 px; without the refit, not."""
    img = cv2.imread(str(FP_DATA / "soft_edge_far_targets.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg, spec = PatternConfig(), TargetSpec()
    tiles = [np.ascontiguousarray(img[:, 96 * k:96 * (k + 1)]) for k in range(3)]
    for k, (tile, truth) in enumerate(zip(tiles, _SOFT_EDGE_TRUTH_PX, strict=True)):
        result = detect(tile, "pattern")
        assert result.found, k
        assert np.hypot(*(result.best.center_px - truth)) < 0.5, k
    monkeypatch.setattr(sp, "_sharper_or_softer", lambda _m, best, *a: best)
    # (the small path's second look from a smaller size, dp._reads_light_disc, finds the
    # second and third without the refit too (session 12): off here, so that the refit is
    # what is tested)
    assert [detect(tile, "pattern").found for tile in tiles] == [False, True, True]
    monkeypatch.setattr(dp, "_reads_light_disc", lambda why: False)
    for k, tile in enumerate(tiles):
        assert not detect(tile, "pattern").found, k
        centre, undark = sp.candidates(tile, cfg, _SMALL_D_PX, cfg.min_diameter_px, 2)[0]
        trace: list = []
        sp.verify_small(tile, centre, np.eye(2) * 0.5 * _SMALL_D_PX, spec, cfg, trace,
                        undark=undark)
        assert "disc not dark" in trace[-1], (k, trace[-1])


# a 96 x 96 tile of a bench-vision target frame in high noise (dev seed 112, 640 x 480: 100 m
# at 30 degrees, no clutter): the truth's centre
_SIZED_SOFT_EDGE_TRUTH_PX = (47.502, 47.774)


def test_a_far_target_too_light_at_the_sized_stage_is_read_at_the_softer_edge_too(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The small path's sized fit, a cheap test before the shape search, refused this 100 m
    target in high noise on its levels (disc 0.72 of the background, the lines' spill put on
    it) before the final checks could refit it at the softer edge. Read at the softer edge
    too, the sized stage passes it, and it is found within 0.5 px; with no softer edge it
    is refused at the sized stage."""
    tile = cv2.imread(str(FP_DATA / "sized_soft_edge_far_target.png"), cv2.IMREAD_GRAYSCALE)
    assert tile is not None
    result = detect(tile, "pattern")
    assert result.found
    assert np.hypot(*(result.best.center_px - _SIZED_SOFT_EDGE_TRUTH_PX)) < 0.5
    cfg, spec = PatternConfig(), TargetSpec()
    monkeypatch.setattr(sp, "_soft_blur", lambda: pf.blur(cfg))
    # (the small path's second look from a smaller size, dp._reads_light_disc, finds this
    # target without the softer edge too (session 12): off here, so that the softer edge
    # is what is tested)
    assert detect(tile, "pattern").found
    monkeypatch.setattr(dp, "_reads_light_disc", lambda why: False)
    assert not detect(tile, "pattern").found
    centre, undark = sp.candidates(tile, cfg, _SMALL_D_PX, cfg.min_diameter_px, 2)[0]
    trace: list = []
    sp.verify_small(tile, centre, np.eye(2) * 0.5 * _SMALL_D_PX, spec, cfg, trace,
                    undark=undark)
    assert "(sized)" in trace[-1], trace[-1]


# a 96 x 96 tile of a bench-vision target frame in high noise (dev seed 114, 640 x 480: 100 m
# at 30 degrees, no clutter): the truth's centre
_NOISY_FAR_TRUTH_PX = (47.531, 47.764)


def test_a_far_target_in_high_noise_is_judged_by_its_noise_free_correlation(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The bench's high noise (~5 DN on a 10 px disc) takes even a perfect model's eq. 4.7
    down to sqrt(1 - noise / variance): this clear 100 m target's small fit reads 0.77,
    under small_ncc_min 0.8. Corrected for the noise's attenuation it passes, and it is
    found within 0.5 px; judged by the plain correlation, not."""
    tile = cv2.imread(str(FP_DATA / "noisy_far_target.png"), cv2.IMREAD_GRAYSCALE)
    assert tile is not None
    result = detect(tile, "pattern")
    assert result.found
    assert np.hypot(*(result.best.center_px - _NOISY_FAR_TRUTH_PX)) < 0.5
    monkeypatch.setattr(sp, "_noise_free_ncc", lambda _m, best, *a: best.fit.ncc)
    assert not detect(tile, "pattern").found
    cfg, spec = PatternConfig(), TargetSpec()
    centre, undark = sp.candidates(tile, cfg, _SMALL_D_PX, cfg.min_diameter_px, 2)[0]
    trace: list = []
    sp.verify_small(tile, centre, np.eye(2) * 0.5 * _SMALL_D_PX, spec, cfg, trace,
                    undark=undark)
    assert "small ncc 0.7" in trace[-1], trace[-1]


@pytest.mark.parametrize("sigma_dn", [2.0, 4.0, 8.0])
def test_the_small_models_pixel_noise_reads_the_noise_added(sigma_dn: float) -> None:
    """The small model's pixel noise (neighbours' differences about the disc) on a smooth
    ramp with white Gaussian noise of sigma_dn: within 10 % of it, whatever the ramp (a
    smooth background's differences are its noise); and on a lone bright line across it
    (the trimmed differences leave it out) within 15 %."""
    rng = np.random.default_rng(int(sigma_dn))
    yy, xx = np.mgrid[0:96, 0:96]
    ramp = 90.0 + 0.4 * xx + 0.2 * yy
    centre = np.array([48.0, 48.0])
    for k in range(5):
        img = np.clip(np.round(ramp + rng.normal(0.0, sigma_dn, ramp.shape)), 0, 255
                      ).astype(np.uint8)
        win = pf.window(img, centre, 20.0, 5)
        assert abs(sp._pixel_noise_dn(win, centre, 10.0, 20.0) / sigma_dn - 1.0) < 0.1, k
        lined = img.copy()
        lined[:, 30:32] = 200
        win = pf.window(lined, centre, 20.0, 5)
        assert abs(sp._pixel_noise_dn(win, centre, 10.0, 20.0) / sigma_dn - 1.0) < 0.15, k


def test_the_noise_free_correlation_undoes_the_noise_added_monte_carlo() -> None:
    """Monte Carlo over 8 draws of 6 DN white noise added to a clean rendered 100 m target
    (three scenes): the small fit's correlation corrected for the noise (`_noise_free_ncc`)
    averages within 0.01 of the clean image's, while the plain correlation drops over
    0.015 under it; the noise read is within 10 % of what was added (and the clean grass's
    own, 1-1.6 DN, in quadrature)."""
    cfg, spec = PatternConfig(), TargetSpec()

    def fit(img: np.ndarray, centre: np.ndarray) -> tuple[float, float, float]:
        m = sp._small_model(img, centre, 0.5 * _SMALL_D_PX, cfg)
        found = sp._small_search(m, centre, spec, cfg, pf.blur(cfg), None)
        assert not isinstance(found, str), found
        best, ctr = found
        return best.fit.ncc, sp._noise_free_ncc(m, best, ctr, cfg), m.noise_dn()

    for seed in range(3):
        rng = np.random.default_rng(seed)
        pose, placement = facing_target(100.0, 0.0, camera_height_m=1.5, center_up_m=0.75,
                                        roll_deg=float(rng.uniform(0, 90)))
        frame = render_scene(CAM, pose, placement,
                             SceneOptions(noise_sigma_dn=0.0, blur_sigma_px=0.8), rng)
        centre = np.asarray(frame.truth.center_px)
        ncc0, ncc0_free, noise0_dn = fit(frame.image, centre)
        draws = np.array([fit(np.clip(np.round(frame.image + rng.normal(0.0, 6.0,
                                                                       frame.image.shape)),
                                      0, 255).astype(np.uint8), centre) for _ in range(8)])
        assert abs(draws[:, 1].mean() - ncc0_free) < 0.01, seed
        assert draws[:, 0].mean() < ncc0 - 0.015, seed
        assert abs(draws[:, 2].mean() / math.hypot(6.0, noise0_dn) - 1.0) < 0.1, seed


# tests/data/small_discs_100m_30deg.png: five 64 x 64 tiles side by side about 100 m targets
# at 30 degrees in high noise (640 x 480, no clutter; session 12's development seeds 1/2/4 of
# /tmp/cells12/gen.py, frames 1#19 1#161 2#4 4#209 4#241), the truth's centre in each tile:
_SMALL_100M_30DEG_TRUTH_PX = ((32.43, 32.02), (31.91, 32.26), (32.12, 31.86), (32.31, 32.06),
                              (31.96, 31.64))


def test_a_small_disc_that_reads_too_light_from_the_nominal_size_is_verified_smaller(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A 100 m disc at 30 degrees (9.6 x 7.5 px) is smaller than the small path's nominal
    11.3 px disc: the verification from that size reads its disc too light (background
    inside the model's disc) and refuses it; from 0.8 of the size (dp._SMALL_RETRY_SIZE) it
    passes, and each target is found within 0.5 px (measured 0.01-0.14). Without the second
    look (main before session 12), none of the five is found."""
    img = cv2.imread(str(FP_DATA / "small_discs_100m_30deg.png"), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg = PatternConfig()
    tiles = [np.ascontiguousarray(img[:, 64 * k:64 * (k + 1)]) for k in range(5)]
    for k, (tile, truth) in enumerate(zip(tiles, _SMALL_100M_30DEG_TRUTH_PX, strict=True)):
        cands = sp.candidates(tile, cfg, _SMALL_D_PX, cfg.min_diameter_px, 2)
        near = [(c, u) for c, u in cands if np.hypot(*(c - truth)) < 1.0]
        assert near, k
        why: list[str] = []
        c, undark = near[0]
        assert sp.verify_small(tile, c, np.eye(2) * 0.5 * _SMALL_D_PX, TargetSpec(), cfg,
                               why, undark=undark) is None, k
        assert dp._reads_light_disc(why[-1]), (k, why[-1])
        result = detect(tile, "pattern")
        assert result.found, k
        assert np.hypot(*(result.best.center_px - truth)) < 0.5, k
    monkeypatch.setattr(dp, "_reads_light_disc", lambda why: False)
    for k, tile in enumerate(tiles):
        assert not detect(tile, "pattern").found, k


def test_light_disc_verdicts_are_the_small_models_levels_not_an_undark_crossings() -> None:
    """The second look is asked for by the verdicts of a disc too light (the small checks'
    "disc not dark", the sized fit's levels), as detect_small words them; not by the
    undark crossing's verdict, nor by a poor fit."""
    light = sp._check_small(_small_best(disc_ratio=0.77), TargetSpec(), PatternConfig())
    assert light is not None and dp._reads_light_disc(light)
    sized = sp._sized_rejects(_small_best(disc_ratio=0.89), PatternConfig())
    assert sized is not None and dp._reads_light_disc(sized)
    poor = sp._sized_rejects(_small_best(ncc=0.5), PatternConfig())
    assert poor is not None and not dp._reads_light_disc(poor)
    assert not dp._reads_light_disc("disc no darker than its sides, ncc_support 0.90")
    assert not dp._reads_light_disc("dark outside the rim (-0.20)")


def _small_best(ncc: float = 0.95, disc_ratio: float = 0.4) -> sp._SmallBest:
    """A small fit with these values (round, lines at the pattern's spacing)."""
    thetas = np.array([0.0, 0.5 * math.pi])
    fit = sp._SmallFit(ncc, thetas, np.array([0.5, 0.5]), disc_ratio, 4.0, 0.0, ncc, 100.0)
    return sp._SmallBest(fit, np.eye(2) * 5.0, (1.0, 1.0, 0.0))



# 96 x 96 crops of bench vision frames (640 x 480, 50 m at 60 degrees: 19.3 px high, 7-8
# px wide; low and high noise, one with clutter; development seeds 3032, 3033 and 3036)
# that the small path took, sized 9.7-13.0 px, before it let larger discs go; the truth's
# centres in each crop
_NARROW_SMALL_PATH_TRUTH_PX = ((48.426, 47.75), (47.548, 47.592), (48.306, 47.612),
                               (47.605, 48.372))
_NARROW_SMALL_PATH_MAJOR_PX = 19.29


def test_the_small_path_lets_a_narrow_disc_larger_than_its_own_go(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A 50 m disc at 60 degrees the region path missed passed every small check at a
    smaller size (its model reaches ~14.5 px): a narrow disc over the small path's sizes
    explains the pixels better (`detect_small._larger_disc_unexplained` under its bound),
    so the small path refuses it and the crossing-led search's narrow look finds it, within
    0.5 px and 10 % of its major axis (measured 0.02-0.18 px, -2.5..+2.6 %). Without the
    test the small path takes each at under 0.8 of its size (measured 0.50-0.67)."""
    img = cv2.imread(str(FP_DATA / "narrow_discs_small_path_50m_60deg.png"),
                     cv2.IMREAD_GRAYSCALE)
    assert img is not None
    cfg, spec = PatternConfig(), TargetSpec()
    tiles = [np.ascontiguousarray(img[:, 96 * k:96 * (k + 1)]) for k in range(4)]
    for k, (tile, truth) in enumerate(zip(tiles, _NARROW_SMALL_PATH_TRUTH_PX, strict=True)):
        found = dp.detect_pattern(tile, cfg, spec, full_width_px=640)
        assert found, k
        assert np.hypot(*(found[0].center_px - truth)) < 0.5, k
        assert abs(found[0].diameter_px / _NARROW_SMALL_PATH_MAJOR_PX - 1.0) < 0.1, k
    monkeypatch.setattr(sp, "_LARGER_MAX_UNEXPLAINED", 0.0)
    for k, (tile, truth) in enumerate(zip(tiles, _NARROW_SMALL_PATH_TRUTH_PX, strict=True)):
        found = dp.detect_pattern(tile, cfg, spec, full_width_px=640)
        assert found and np.hypot(*(found[0].center_px - truth)) < 0.5, k
        assert found[0].diameter_px < 0.8 * _NARROW_SMALL_PATH_MAJOR_PX, k
