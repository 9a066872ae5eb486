"""The outline's disc-or-square verdict (vision.detect_square, detect_pattern._square_outline)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.vision.test_detect_pattern import CAM, HIGH_NOISE, LOW_NOISE, _cross_on_square
from vision import detect_fit as pf
from vision import detect_kernels as kn
from vision import detect_pattern as dp
from vision import detect_square as ds
from vision.detect import PatternConfig
from vision.detect_square import square_log_ratio
from vision.render import RenderedFrame, SceneOptions, facing_target, render_scene
from vision.target import TargetSpec

DATA = Path(__file__).resolve().parents[1] / "data"

# crosses along the sides of dark squares (render's clutter, low noise) that every other
# test of the main path takes: (disc of equal area, px; seed)
_PASSING_SQUARES = ((17.0, 0), (17.0, 4), (17.0, 10), (18.0, 0), (19.0, 0), (20.0, 10))


def test_crosses_on_dark_squares_that_pass_every_other_test_read_square(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Squares of 15-18 px with a cross along their sides, corners off the lines: found with
    the outline's verdict off (every other test passes them), none with it on; their
    outlines read square well over the bound."""
    spec, cfg = TargetSpec(), PatternConfig()
    frames = [_cross_on_square(s, disc, 1.0, 45.0, noise=LOW_NOISE)
              for disc, s in _PASSING_SQUARES]
    assert not any(dp.detect_pattern(f, cfg, spec) for f in frames)
    monkeypatch.setattr(dp, "_square_outline", lambda *a: None)
    found = [dp.detect_pattern(f, cfg, spec) for f in frames]
    assert all(found)
    for f, dets in zip(frames, found, strict=True):
        fit = square_log_ratio(f, dets[0], spec, cfg)
        assert fit is not None
        assert fit.log_ratio > dp._OUTLINE_MAX_LOG_RATIO
        assert fit.sides_seen >= dp._OUTLINE_MIN_SIDES


def _targets_of_14_to_28_px(noise: dict, spec: TargetSpec
                            ) -> Iterator[tuple[tuple[float, float], RenderedFrame]]:
    """The target at 35-65 m, straight on and at +-30 degrees, turned about its normal, on an
    outdoor background: ((distance m, obliquity deg), rendered frame), 12 of them, the same
    draws for each caller."""
    for i, (dist, obl) in enumerate((d, o) for d in (35.0, 45.0, 55.0, 65.0)
                                    for o in (0.0, 30.0, -30.0)):
        rng = np.random.default_rng(100 + i)
        pose, placement = facing_target(dist, obl, camera_height_m=1.5,
                                        center_up_m=float(rng.uniform(0.5, 1.0)),
                                        roll_deg=float(rng.uniform(0.0, 90.0)), spec=spec)
        yield (dist, obl), render_scene(CAM, pose, placement,
                                        SceneOptions(background="outdoor", **noise), rng)


@pytest.mark.parametrize("noise", [LOW_NOISE, HIGH_NOISE], ids=["low", "high"])
def test_targets_of_14_to_28_px_read_disc(noise: dict) -> None:
    """The target at 35-65 m (28-15 px at 640 x 480; 14 px at 65 m and 30 degrees),
    straight on and at 30 degrees, turned about its normal, is found (the verdict on) and
    its outline reads a disc, under the bound by a margin."""
    spec, cfg = TargetSpec(), PatternConfig()
    ratios = []
    for (dist, obl), frame in _targets_of_14_to_28_px(noise, spec):
        dets = dp.detect_pattern(frame.image, cfg, spec)
        assert dets, (dist, obl)
        assert np.hypot(*(dets[0].center_px - frame.truth.center_px)) < 2.0
        fit = square_log_ratio(frame.image, dets[0], spec, cfg)
        if fit is not None:
            ratios.append(fit.log_ratio)
    assert len(ratios) >= 10
    assert max(ratios) < dp._OUTLINE_MAX_LOG_RATIO - 0.05


def test_the_log_ratio_is_steady_under_sub_pixel_changes_of_the_ellipse() -> None:
    """The targets of `test_targets_of_14_to_28_px_read_disc` in high noise, their found
    ellipse's centre moved 0.1 px eight ways: the log ratio moves by under 0.1 on each (a
    regular subsample of the outline's pixels, before, moved 0.06-0.34: another sample of
    the rim for each move, 0.2 on 3 of 12)."""
    spec, cfg = TargetSpec(), PatternConfig()
    spreads = []
    for _, frame in _targets_of_14_to_28_px(HIGH_NOISE, spec):
        det = dp.detect_pattern(frame.image, cfg, spec)[0]
        ratios = []
        for a in np.arange(8) * math.pi / 4.0:
            moved = dataclasses.replace(det, ellipse_center_px=det.ellipse_center_px
                                        + 0.1 * np.array([math.cos(a), math.sin(a)]))
            fit = square_log_ratio(frame.image, moved, spec, cfg)
            assert fit is not None
            ratios.append(fit.log_ratio)
        spreads.append(max(ratios) - min(ratios))
    assert max(spreads) < 0.1, np.round(spreads, 3)


def _outline_frame(seed: int, semi_px: float, ratio: float, angle_deg: float
                   ) -> tuple[np.random.Generator, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                              np.ndarray]:
    """A window's pixels about an ellipse (rng, pix, centre, E, q, |q|)."""
    rng = np.random.default_rng(seed)
    n_side = int(2.0 * semi_px * 1.8) + 4
    xs, ys = np.meshgrid(np.arange(n_side, dtype=float), np.arange(n_side, dtype=float))
    pix = np.column_stack((xs.ravel(), ys.ravel()))
    c = np.array([0.5 * n_side + rng.uniform(-1, 1), 0.5 * n_side + rng.uniform(-1, 1)])
    e_mat = pf.ellipse_matrix((2.0 * semi_px, 2.0 * semi_px * ratio), angle_deg)
    q, rq = pf.q_coords(pix, c, e_mat)
    return rng, pix, c, e_mat, q, rq


_OUTLINE = dict(seed=st.integers(0, 100_000), semi_px=st.floats(3.0, 25.0),
                ratio=st.floats(0.3, 1.0), angle_deg=st.floats(0.0, 180.0))


@settings(max_examples=40, deadline=None)
@given(**_OUTLINE, levels=st.integers(2, 256))
def test_the_outline_sides_kernel_is_its_numpy_form(seed, semi_px, ratio, angle_deg,
                                                     levels) -> None:
    """The ring's and the core's counts and the sides seen, compiled, are the numpy form's
    (repeated grey levels, ties in the medians and the quantile's rank included)."""
    rng, _, _, _, q, rq = _outline_frame(seed, semi_px, ratio, angle_deg)
    g = rng.integers(0, levels, len(rq)).astype(np.float64)
    g[rq < 1.0] *= rng.uniform(0.0, 1.0)  # (a disc darker than its ring, by some)
    g = np.floor(g)
    got = kn.outline_sides(g, q, rq, ds.SIDE_RING_Q[0], ds.SIDE_RING_Q[1], pf.CORE_Q,
                           ds.N_SIDES, ds.MIN_SIDE_PX, ds.DISC_QUANTILE, ds.MIN_SIDE_CONTRAST)
    ref = ds._outline_sides_numpy(g, q, rq)
    assert got[:2] == ref[:2]
    assert np.array_equal(got[2], ref[2])


@settings(max_examples=40, deadline=None)
@given(**_OUTLINE, n_lines=st.integers(0, 3), hw_px=st.floats(0.3, 3.0))
def test_the_outline_band_kernel_is_its_numpy_form(seed, semi_px, ratio, angle_deg, n_lines,
                                                    hw_px) -> None:
    """The outline's pixels and their px per |q|, compiled, are the
    numpy form's."""
    rng, pix, c, e_mat, q, rq = _outline_frame(seed, semi_px, ratio, angle_deg)
    seen = rng.uniform(size=ds.N_SIDES) < 0.8
    e_inv = np.linalg.inv(e_mat)
    thetas = rng.uniform(0.0, math.pi, n_lines)
    clear = np.full(n_lines, hw_px)
    lc = c + rng.uniform(-1.0, 1.0, 2)
    big_q = 1.4
    args = (seen, e_inv, big_q + 2.0 / semi_px, 3.5, big_q, lc, thetas, clear)
    idx, ppq = kn.outline_band(pix, q, rq, seen, *e_inv.ravel(), ds.INNER_Q, args[2], args[3],
                               big_q, lc[0], lc[1], thetas, clear)
    ref_idx, ref_ppq = ds._outline_band_numpy(pix, q, rq, *args)
    assert np.array_equal(idx, ref_idx)
    assert np.allclose(ppq, ref_ppq, rtol=1e-12, atol=0.0)


@settings(max_examples=30, deadline=None)
@given(**_OUTLINE, n_px=st.integers(0, 2500), contrast=st.floats(0.0, 1.0),
       square=st.booleans(), ramp_px=st.floats(0.8, 3.0))
def test_the_outline_shape_search_kernel_is_its_numpy_form(seed, semi_px, ratio, angle_deg,
                                                           n_px, contrast, square, ramp_px
                                                           ) -> None:
    """The best disc's and the best square's residual sums, compiled, are the numpy form's
    to rounding (NaN alike where nothing can be fitted: no pixels, or no contrast), on a
    dark disc or a dark square turned some way (the searches led elsewhere)."""
    rng, _, _, e_mat, q, rq = _outline_frame(seed, semi_px, ratio, angle_deg)
    sel = rng.choice(len(rq), size=min(n_px, len(rq)), replace=False)
    qs, r = q[sel], rq[sel]
    e_inv = np.linalg.inv(e_mat)
    per_ramp = rng.uniform(0.5, 10.0, len(sel))
    w = rng.uniform(0.5, 2.0, len(sel))
    bg = rng.uniform(0.2, 0.8, len(sel))
    turn = rng.uniform(0.0, 0.5 * math.pi)
    inside = (np.maximum(np.abs(math.cos(turn) * qs[:, 0] + math.sin(turn) * qs[:, 1]),
                         np.abs(-math.sin(turn) * qs[:, 0] + math.cos(turn) * qs[:, 1]))
              < rng.uniform(0.7, 1.0)) if square else r < rng.uniform(0.8, 1.15)
    light = np.where(inside, bg * (1.0 - contrast), bg) + rng.normal(0.0, 0.01, len(sel))
    got = kn.outline_rss(qs, r, per_ramp, bg * w, w, light * w, ds.SCALES, ds.SQUARE_SCALES,
                         ds.SQUARE_TURNS_RAD, ds.SQUARE_HALF_SIDE_Q, e_inv, ramp_px,
                         float(ds.SCALES[0]), float(ds.SCALES[-1]), ds.DISC_HALVINGS,
                         ds.SQUARE_HALVINGS)
    ref = ds._outline_rss_numpy(qs, r, per_ramp, bg * w, w, light * w, e_inv, ramp_px)
    for a, b in zip(got, ref, strict=True):
        assert (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-7,
                                                                 abs_tol=1e-12)


@settings(max_examples=40, deadline=None)
@given(**_OUTLINE, n_lines=st.integers(1, 3), noise=st.floats(0.0, 40.0),
       line_dn=st.floats(0.0, 150.0), off_px=st.floats(-1.5, 1.5))
def test_the_outline_lines_kernel_is_its_numpy_form(seed, semi_px, ratio, angle_deg, n_lines,
                                                    noise, line_dn, off_px) -> None:
    """The outline's lines, compiled (kn.line_refit), are `_outline_lines_numpy`'s: the
    crossing, angles and half-widths to float noise, the fit taken or not alike (the
    detection's crossing kept exactly when not), on discs with 1-3 lines, faint or none
    (the fit refused), their crossing off the detection's (the fit's move, up to past
    its bound)."""
    rng, pix, c, e_mat, q, rq = _outline_frame(seed, semi_px, ratio, angle_deg)
    spec, cfg = TargetSpec(line_count=n_lines), PatternConfig()
    thetas = math.radians(angle_deg) + 0.3 + np.arange(n_lines) * math.pi / n_lines
    hws = np.full(n_lines, max(0.5, 0.15 * semi_px * ratio))
    lines = pf.lines_within(pix, rq, 1.0, c, thetas, hws, 0.8)
    g = np.where(rq < 1.0, 40.0 + line_dn * lines, 150.0) + rng.normal(0.0, noise, len(rq))
    g = np.clip(np.round(g), 0, 255)
    lc = c + off_px * 0.2 * semi_px * ratio * np.array([1.0, -0.5])
    minor_px = 2.0 * semi_px * ratio
    got = ds._outline_lines(pix, g, q, rq, e_mat, lc, minor_px, spec, cfg)
    want = ds._outline_lines_numpy(pix, g, q, rq, e_mat, lc, minor_px, spec, cfg)
    assert np.array_equal(got[0], lc) == np.array_equal(want[0], lc)
    np.testing.assert_allclose(got[0], want[0], rtol=0.0, atol=1e-7)
    np.testing.assert_allclose(got[1], want[1], rtol=0.0, atol=1e-8)
    np.testing.assert_allclose(got[2], want[2], rtol=1e-12)


def test_crosses_along_a_dark_squares_diagonals_read_square(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """64 x 64 tiles (tests/data/fp_cross_on_square_diagonals.png, 2 rows of 5) about 12-21
    px dark squares crossed along their diagonals (render's crossing_lines with the angles
    fixed there; 640 x 480, low and high noise, dev seed 302): the lines hide the corners.
    With the outline's pixels 2 blur sigmas + 0.5 px clear of the lines (before) each was
    taken (8 of 10 since the square's finer search: the other two read 0.21 and 0.24);
    with them 0.5 sigma + 0.5 px clear, the corners' wedges beside the lines' ends seen,
    none is."""
    spec, cfg = TargetSpec(), PatternConfig()
    img = cv2.imread(str(DATA / "fp_cross_on_square_diagonals.png"), cv2.IMREAD_GRAYSCALE)
    tiles = [np.ascontiguousarray(img[r:r + 64, c:c + 64]) for r in (0, 64)
             for c in range(0, 320, 64)]
    assert not any(dp.detect_pattern(t, cfg, spec) for t in tiles)
    monkeypatch.setattr(ds, "LINE_PAD_SIGMAS", 2.0)
    assert sum(bool(dp.detect_pattern(t, cfg, spec)) for t in tiles) >= 8
