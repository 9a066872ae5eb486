"""Cross-led candidates (vision.detect_candidates): the lines' crossing found from its
angular harmonic, whatever the disc's darkness against its background."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.vision.test_detect_pattern import _far_scene  # 100 m / 30 deg, high noise
from vision.detect_candidates import COARSE_MIN_LIFT_DN, cross_candidates
from vision.detect_small import SMALL_COARSE_MIN_LIFT_DN


def test_a_far_targets_crossing_is_the_best_candidate_to_a_fraction_of_a_pixel() -> None:
    for seed in (3, 8, 14):  # (missed by the detector before these candidates)
        frame = _far_scene(seed)
        cands = cross_candidates(frame.image, 7.0, 16.0, 2, 6)
        assert cands, seed
        err = float(np.hypot(*(cands[0].center_px - frame.truth.center_px)))
        assert err < 0.6, (seed, err)


def test_a_plain_disc_and_plain_noise_give_no_candidate() -> None:
    rng = np.random.default_rng(1)
    img = np.clip(120 + 4.0 * rng.standard_normal((240, 320)), 0, 255).astype(np.uint8)
    assert cross_candidates(img, 7.0, 64.0, 2, 6) == []
    disc = img.copy()
    cv2.circle(disc, (160, 120), 12, 30, -1, lineType=cv2.LINE_AA)  # no lines on it
    near = [c for c in cross_candidates(disc, 7.0, 64.0, 2, 6)
            if np.hypot(*(c.center_px - (160.0, 120.0))) < 12.0]
    assert near == []


def test_the_lines_turn_does_not_matter() -> None:
    """The crossing is found whatever the cross's turn (a drawn 12 px disc with two 1.2 px
    lines, turned in 15 degree steps), and the harmonic's amplitude barely changes: within
    25 % (it is read at the whole pixel nearest the crossing, on 16 samples a ring)."""
    amps = []
    for turn in range(0, 90, 15):
        ss, n = 8, 64
        big = np.full((n * ss, n * ss), 150, np.uint8)
        c = np.array([n * ss / 2.0, n * ss / 2.0])
        cv2.circle(big, (int(c[0]), int(c[1])), 6 * ss, 20, -1)
        for a in (turn, turn + 90):
            d = 6 * ss * np.array([np.cos(np.radians(a)), np.sin(np.radians(a))])
            cv2.line(big, tuple((c - d).astype(int)), tuple((c + d).astype(int)), 235,
                     int(1.2 * ss))
        img = cv2.GaussianBlur(cv2.resize(big, (n, n), interpolation=cv2.INTER_AREA),
                               (0, 0), 0.6)
        cands = cross_candidates(img, 7.0, 16.0, 2, 6)
        assert cands and np.hypot(*(cands[0].center_px - (31.5, 31.5))) < 0.6, turn
        amps.append(cands[0].amplitude_dn)
    assert max(amps) < 1.25 * min(amps), amps


@pytest.mark.parametrize(("ratio", "seed"), [(1.0, 5), (0.65, 28)])
def test_coarse_first_points_are_the_full_searchs_to_the_bit(ratio: float, seed: int) -> None:
    """The coarse-to-fine search's points (the small path's round shape; the narrow pass's
    0.65 at 1280 x 960, its own coarse bounds) are points of the whole-image search, in its
    raster order, to the bit, those by the image's border included (its windows are
    filtered with OpenCV's border); on clutter it keeps a small part of them."""
    from vision import detect_candidates as dc
    from vision.detect_regions import Pyramid

    rng = np.random.default_rng(seed)
    # clutter of bright and dark blobs and lines over noise: many lift-test points
    img = cv2.GaussianBlur(rng.integers(0, 256, (120, 160)).astype(np.uint8), (0, 0), 1.2)
    img = cv2.resize(img, (320, 240), interpolation=cv2.INTER_LINEAR)
    img = np.clip(img.astype(np.float64) + 6.0 * rng.standard_normal(img.shape), 0, 255
                  ).astype(np.uint8)
    r = 0.5 * np.sqrt(8.0 * 16.0)
    old = dc._points(img, r, (ratio,))[0]
    bounds = () if ratio == 1.0 else (dc.NARROW_COARSE_MIN_LIFT_DN, dc.NARROW_COARSE_MIN_SHARE)
    new = dc._points_coarse_first(img, Pyramid(img).level(1), r, 4, ratio, *bounds)
    assert len(new) > 0 and len(new) < len(old)
    assert set(map(tuple, new)) <= set(map(tuple, old))
    key = new[:, 1] * img.shape[1] + new[:, 0]
    assert np.all(np.diff(key) > 0)
    h, w = img.shape
    edge_old = {tuple(p) for p in old if min(p[0], p[1], w - 1 - p[0], h - 1 - p[1]) < 3}
    edge_new = {tuple(p) for p in new if min(p[0], p[1], w - 1 - p[0], h - 1 - p[1]) < 3}
    assert edge_new and edge_new <= edge_old


def test_coarse_first_keeps_far_targets_candidates() -> None:
    """The small path's coarse-to-fine search gives the whole-image search's candidates on
    far targets in high noise (100 m / 30 deg: 10 px discs), the target's first: at the
    coarse lift bound of the crossing-led search and at the small path's own."""
    for seed in (3, 8, 14, 16):
        frame = _far_scene(seed)
        full = cross_candidates(frame.image, 7.0, 16.0, 2, 6)
        for lift_dn in (COARSE_MIN_LIFT_DN, SMALL_COARSE_MIN_LIFT_DN):
            coarse = cross_candidates(frame.image, 7.0, 16.0, 2, 6, coarse_first=True,
                                      coarse_min_lift_dn=lift_dn)
            assert [tuple(c.center_px) for c in coarse] == [tuple(c.center_px) for c in full], \
                (seed, lift_dn)
            assert np.hypot(*(coarse[0].center_px - frame.truth.center_px)) < 0.6, seed


def test_at_1280_the_crossing_led_searchs_coarse_first_keeps_far_narrow_targets(
        monkeypatch) -> None:
    """At 1280 x 960 the crossing-led search's round shape on the level of 16-32 px discs
    and the narrow pass run coarse to fine (COARSE_FIRST_MIN_LEVEL_PX): on 80 m targets at
    60 degrees in high noise (24 x 8-11 px discs, the narrow pass's) their candidates are
    the whole-level search's, the target's among them where the whole-level search has it
    (seeds 3 and 4: at this noise the narrow pass finds 2 of seeds 1-8)."""
    from tools import bench_vision as bv
    from vision import detect_candidates as dc
    from vision.render import SceneOptions, facing_target, render_scene

    cam = bv.camera_for("1280x960")
    for seed in (1, 2, 3, 4, 5, 6):
        rng = np.random.default_rng(seed)
        options = SceneOptions(noise_sigma_dn=4.0, shot_noise=0.2, blur_sigma_px=0.8,
                               jpeg_quality=80)
        pose, placement = facing_target(80.0, 60.0 if seed % 2 else -60.0,
                                        camera_height_m=1.5,
                                        roll_deg=float(rng.uniform(0, 90)))
        frame = render_scene(cam, pose, placement, options, rng)
        img, truth = frame.image, np.asarray(frame.truth.center_px)
        coarse = dc.narrow_cross_candidates(img, 16.0, 128.0, 2, 4), \
            dc.cross_candidates(img, 16.0, 128.0, 2, 4, coarse_first=True)
        monkeypatch.setattr(dc, "COARSE_FIRST_MIN_LEVEL_PX", 10**9)
        full = dc.narrow_cross_candidates(img, 16.0, 128.0, 2, 4), \
            dc.cross_candidates(img, 16.0, 128.0, 2, 4, coarse_first=True)
        monkeypatch.undo()
        for a, b in zip(coarse, full, strict=True):
            assert [tuple(c.center_px) for c in a] == [tuple(c.center_px) for c in b], seed
        if seed in (3, 4):
            assert min(np.hypot(*(c.center_px - truth)) for c in coarse[0]) < 1.5, seed
