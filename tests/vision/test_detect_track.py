"""vision/detect_track: tracking's cheap check, on rendered sequences and on what it must
refuse (a stale prediction, a distractor under the prediction, a target partly hidden or
leaving the image)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from tests.vision.test_detect import CAM, _drawn
from vision.detect import DetectConfig, detect, track
from vision.detect_track import TrackedDetection, anchor, track_cheap
from vision.render import SceneOptions, facing_target, render_scene
from vision.target import TargetSpec

CFG = DetectConfig().pattern
SPEC = TargetSpec()
LOW = SceneOptions(noise_sigma_dn=2.0, blur_sigma_px=0.5)
HIGH = SceneOptions(noise_sigma_dn=4.0, shot_noise=0.2, blur_sigma_px=0.8)


def _sequence(dist_m: float, frames: int, seed: int, options: SceneOptions = LOW):
    """A target approached 0.5 % of the distance a frame while the camera sways a few px
    a frame and rolls a degree (bench vision's tracking sequences, in small)."""
    rng = np.random.default_rng(seed)
    sway_px, phase = rng.uniform(2.0, 6.0), rng.uniform(0.0, 2 * math.pi)
    for k in range(frames):
        d_k = dist_m * (1.0 - 0.005 * k)
        lateral = sway_px * 4.0 * d_k / CAM.fx * math.sin(phase + 0.4 * k)
        pose, placement = facing_target(d_k, 0.0, lateral_m=lateral, roll_deg=20.0 + k,
                                        center_up_m=0.7)
        yield render_scene(CAM, pose, placement, options, rng)


def _tracked(frames):
    """Each frame tracked from the constant-velocity prediction of the last two answers,
    as bench vision does: (frame, result) pairs."""
    history = []
    for frame in frames:
        pred_c = pred_d = None
        if len(history) >= 2:
            a, b = history[-2], history[-1]
            pred_c = 2.0 * b.center_px - a.center_px
            pred_d = b.diameter_px * b.diameter_px / a.diameter_px
        got = track(frame.image, history[-1] if history else None, center_px=pred_c,
                    diameter_px=pred_d)
        yield frame, got
        history = (history + [got.best])[-2:] if got.best is not None else []


@pytest.mark.parametrize("dist,options", [(20.0, LOW), (50.0, HIGH)])
def test_cheap_check_gives_the_full_search_s_detection(dist, options) -> None:
    cheap = 0
    for frame, got in _tracked(_sequence(dist, 9, seed=int(dist), options=options)):
        assert got.found
        if got.search != "cheap":
            continue
        cheap += 1
        det, truth = got.best, frame.truth
        full = detect(frame.image, "pattern").best
        assert isinstance(det, TrackedDetection)
        # the same crossing as the full search (bench vision's "same detections": 0.05 px);
        # where the full search misses the target (one frame of this 50 m high-noise
        # sequence) the cheap check's crossing is on the truth
        ref = full.center_px if full is not None else truth.center_px
        assert float(np.hypot(*(det.center_px - ref))) <= 0.05
        assert det.center_method == "lines" and det.score >= CFG.ncc_cross_min
        assert det.diameter_px == pytest.approx(truth.diameter_px, rel=0.04)
        assert 0.0 < det.diameter_sigma_px < 0.1 * det.diameter_px
        assert det.axes_px[0] >= det.axes_px[1] > 0
        x0, y0, x1, y1 = det.bbox
        assert x0 < truth.center_px[0] < x1 and y0 < truth.center_px[1] < y1
    # the first two frames are searched; after them the cheap check answers (a full
    # verification every FULL_EVERY frames)
    assert cheap >= 6


def _anchored(frame) -> TrackedDetection:
    det = detect(frame.image, "pattern").best
    assert det is not None
    prev = anchor(frame.image, det, SPEC, CFG)
    assert math.isfinite(prev.anchor_rim_px)
    return prev


def test_a_stale_prediction_on_target_free_frames_is_refused() -> None:
    frames = list(_sequence(30.0, 2, seed=3))
    prev = _anchored(frames[0])
    # the check passes where the target is (so the refusals below are the check's)
    assert track_cheap(frames[1].image, prev, prev.center_px, 1.0, CFG, SPEC) is not None
    pose, _ = facing_target(30.0, center_up_m=0.7)
    for seed in range(6):
        options = SceneOptions(noise_sigma_dn=2.0, blur_sigma_px=0.5, plain_discs=2 * seed,
                               dark_blobs=seed, crossing_lines=seed)
        empty = render_scene(CAM, pose, None, options, np.random.default_rng(40 + seed))
        assert track_cheap(empty.image, prev, prev.center_px, 1.0, CFG, SPEC) is None
        assert not track(empty.image, prev, center_px=prev.center_px,
                         diameter_px=prev.diameter_px).found


@pytest.mark.parametrize("angle", [0.0, 20.0, 35.0])
def test_a_cross_on_a_dark_square_or_lines_alone_under_the_prediction_are_refused(angle
                                                                                 ) -> None:
    disc = _drawn("disc", 30.0, angle, seed=0)
    prev = _anchored_image(disc)
    # another noise draw of the same disc passes the cheap check ...
    again = track_cheap(_drawn("disc", 30.0, angle, seed=1), prev, prev.center_px, 1.0, CFG,
                        SPEC)
    assert again is not None
    assert float(np.hypot(*(again.center_px - prev.center_px))) < 0.1
    # ... the same lines on a dark square do not, nor the lines on the background alone
    for cross in (90.0, 70.0):
        square = _drawn("square", 30.0, angle, cross, seed=1)
        assert track_cheap(square, prev, prev.center_px, 1.0, CFG, SPEC) is None
    lines = disc.copy()
    lines[disc < 120] = 170  # the disc painted over with the background, the lines kept
    assert track_cheap(lines, prev, prev.center_px, 1.0, CFG, SPEC) is None


def _anchored_image(image: np.ndarray) -> TrackedDetection:
    det = detect(image, "pattern").best
    assert det is not None
    return anchor(image, det, SPEC, CFG)


def test_a_plain_disc_under_the_prediction_is_refused() -> None:
    frames = list(_sequence(30.0, 1, seed=5))
    prev = _anchored(frames[0])
    plain = TargetSpec(line_count=0)
    pose, placement = facing_target(30.0, 0.0, roll_deg=20.0, center_up_m=0.7, spec=plain)
    disc = render_scene(CAM, pose, placement, LOW, np.random.default_rng(6))
    centre = disc.truth.center_px
    shifted = dataclass_moved(prev, centre)
    assert track_cheap(disc.image, shifted, centre, 1.0, CFG, SPEC) is None


def dataclass_moved(det: TrackedDetection, centre: np.ndarray) -> TrackedDetection:
    import dataclasses

    d = centre - det.center_px
    return dataclasses.replace(det, center_px=centre, ellipse_center_px=det.ellipse_center_px + d)


def test_a_partly_hidden_or_leaving_target_goes_to_the_full_verification() -> None:
    frames = list(_sequence(20.0, 2, seed=7))
    prev = _anchored(frames[0])
    image = frames[1].image
    assert track_cheap(image, prev, prev.center_px, 1.0, CFG, SPEC) is not None
    cx, cy = (int(round(v)) for v in prev.ellipse_center_px)
    r = int(0.5 * prev.diameter_px)
    # a post in front of the disc's right third, at the background's level
    hidden = image.copy()
    level = int(np.median(image[cy - 2 * r:cy - r, cx - r:cx + r]))
    hidden[cy - 2 * r:cy + 2 * r, cx + r // 3:cx + 2 * r] = level
    assert track_cheap(hidden, prev, prev.center_px, 1.0, CFG, SPEC) is None
    # leaving the image: its right side cut off
    cut = np.ascontiguousarray(image[:, :cx + r // 2])
    assert track_cheap(cut, prev, prev.center_px, 1.0, CFG, SPEC) is None
    # track() still answers them (by the full verification or search), never "cheap"
    assert track(hidden, prev, center_px=prev.center_px).search != "cheap"
    assert track(cut, prev, center_px=prev.center_px).search != "cheap"


def test_a_prediction_that_is_not_finite_is_refused_before_any_pixel_is_read() -> None:
    # the compiled kernels index pixels by the prediction: NaN or inf never reaches them
    frames = list(_sequence(20.0, 2, seed=7))
    prev = _anchored(frames[0])
    image = frames[1].image
    for bad in ((math.nan, 100.0), (100.0, math.inf), (-math.inf, math.nan)):
        trace: list[str] = []
        assert track_cheap(image, prev, np.array(bad), 1.0, CFG, SPEC, trace) is None
        assert trace == ["prediction not finite"]
    assert track_cheap(image, prev, prev.center_px, math.nan, CFG, SPEC) is None
    got = track(image, prev, center_px=np.array([math.nan, 100.0]))
    assert got.search == "full" and got.found


def test_tracked_diameter_sigma_holds_the_truth() -> None:
    # Monte Carlo of the tracked frames' diameter sigma (the anchor's and the rim ratio's):
    # the 95 % interval holds the true apparent diameter about 95 % of the time (seeds
    # apart from RADIUS_SIGMA_SCALE's fit, 11 and 12); with the rays' formal scatter
    # alone (RADIUS_SIGMA_SCALE 1) it held ~70-80 %
    inside, z2 = [], []
    for k in range(6):
        dist, options = ((20.0, LOW), (50.0, HIGH), (30.0, LOW))[k % 3]
        for frame, got in _tracked(_sequence(dist, 10, seed=300 + k, options=options)):
            if got.search != "cheap":
                continue
            det, truth = got.best, frame.truth
            z = (det.diameter_px - truth.diameter_px) / det.diameter_sigma_px
            inside.append(abs(z) <= 1.96)
            z2.append(z * z)
    assert len(inside) >= 36
    assert np.mean(inside) >= 0.88, f"{sum(inside)}/{len(inside)} inside"
    # not inflated either: the z-scores' rms about 1 (over ~1.3, or under 0.5, it is not)
    assert 0.5 <= math.sqrt(np.mean(z2)) <= 1.3


def test_track_without_an_anchor_verifies_in_full() -> None:
    # a plain Detection (not tracked) as `previous`: the full verification, then anchored
    frames = list(_sequence(30.0, 2, seed=9))
    det = detect(frames[0].image, "pattern").best
    got = track(frames[1].image, det)
    assert got.search == "verify" and isinstance(got.best, TrackedDetection)
    assert math.isfinite(got.best.anchor_rim_px)
    assert got.best.frames_since_full == 0
    # and a grey frame (cv2's colour order) is taken as detect takes it
    colour = cv2.cvtColor(frames[1].image, cv2.COLOR_GRAY2BGR)
    again = track(colour, got.best)
    assert again.search == "cheap"
    np.testing.assert_allclose(again.best.center_px, got.best.center_px, atol=0.05)


def test_a_small_disc_is_tracked_by_the_window_search_as_the_full_search_finds_it() -> None:
    # 80 m at 640 x 480: a ~12 px disc, the small-disc path's; its verification at the
    # prediction is skipped (costlier than the window search), never the cheap check
    searches = []
    for frame, got in _tracked(_sequence(80.0, 5, seed=21)):
        assert got.found
        full = detect(frame.image, "pattern").best
        assert full is not None and got.best.diameter_px <= CFG.small_max_diameter_px
        searches.append(got.search)
        np.testing.assert_allclose(got.best.center_px, full.center_px, atol=0.05)
    assert searches[0] == "full" and set(searches[1:]) == {"window"}, searches
