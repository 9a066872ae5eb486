"""The compiled kernels (vision.detect_kernels) against the numpy forms they replace."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import ndtr

from vision import detect_fit as pf
from vision import detect_kernels as kn
from vision import detect_regions as rg
from vision import disc_diameter as dd
from vision.camera import CameraModel
from vision.detect_types import PatternConfig
from vision.render import SceneOptions, facing_target, render_scene
from vision.target import TargetSpec

CAM = CameraModel.from_focal_mm(5.4, 5.6, 640, 480)
SPEC = TargetSpec()
HALF_WIDTH_Q = 0.5 * SPEC.line_width_m / SPEC.radius_m


@given(st.floats(-40.0, 40.0, allow_nan=False))
def test_ndtr_is_scipys(u: float) -> None:
    # to a unit in the last place of 1 (the model adds it to 1 - it), and the tails to
    # 1e-9 relative (erfc keeps the digits 1 - erf would lose; libm's and scipy's erfc
    # differ there by ~1e-11)
    assert kn._ndtr(u) == pytest.approx(float(ndtr(u)), rel=1e-9, abs=2e-16)


def test_a_singular_normal_matrix_is_reported_not_inverted() -> None:
    assert not kn._inv3(np.ones((3, 3)))[1]
    assert not kn._inv2(np.array([[1.0, 2.0], [2.0, 4.0]]))[1]
    m = np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]])
    inv, ok = kn._inv3(m)
    assert ok and np.allclose(inv @ m, np.eye(3), atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 100_000), singular=st.booleans())
def test_a_frames_scaled_columns_are_its_product_with_the_scales(seed, singular) -> None:
    # m diag(s) entry for entry as numpy forms it (the same products, so the same bits),
    # its inverse against numpy's, and a singular frame reported
    rng = np.random.default_rng(seed)
    m = rng.normal(size=(2, 2)) * 10.0 ** rng.uniform(-2.0, 2.0)
    if singular:
        m[:, 1] = m[:, 0] * rng.uniform(-3.0, 3.0)
    s0, s1 = rng.uniform(0.05, 20.0, size=2)
    e, inv, ok = kn._columns_scaled(m, s0, s1)
    assert np.array_equal(e, m * np.array([s0, s1]))
    det = e[0, 0] * e[1, 1] - e[0, 1] * e[1, 0]
    assert ok == (det != 0.0)
    if not singular:
        assert ok and np.allclose(inv, np.linalg.inv(e), rtol=1e-9, atol=0.0)


def _disc_case(dist_m: float, obliq_deg: float, roll_deg: float, seed: int, lines: bool
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[float]]:
    """A noisy textured render of a disc and fit_diameter's inputs about it: the image, a
    first centre (0.3 px off) and ellipse (5 % large), the lines' crossing and angles."""
    pose, placement = facing_target(dist_m, obliq_deg, center_up_m=0.75, roll_deg=roll_deg,
                                    lateral_m=0.03 * dist_m, spec=SPEC)
    options = SceneOptions(background="outdoor", noise_sigma_dn=4.0, blur_sigma_px=0.7)
    frame = render_scene(CAM, pose, placement, options, np.random.default_rng(seed))
    t = frame.truth
    th = math.radians(t.angle_deg)
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    e = rot @ np.diag([0.5 * t.axes_px[0] * 1.05, 0.5 * t.axes_px[1] * 1.05])
    thetas = []
    if lines:
        for a in SPEC.line_angles_rad():
            p = placement.center_m + 0.3 * (math.cos(a) * placement.x_axis
                                            + math.sin(a) * placement.y_axis)
            d = CAM.project(pose.to_camera(p[None, :]))[0] - t.center_px
            thetas.append(math.atan2(d[1], d[0]))
    return frame.image, t.ellipse_center_px + 0.3, e, t.center_px, thetas


def _problems(dist_m: float, obliq_deg: float, roll_deg: float, seed: int, lines: bool,
              rough: bool) -> list[tuple[dd._Problem, np.ndarray, bool]]:
    """The problems (and the points they were evaluated at) of one disc fit on a noisy
    textured render, as fit_diameter's numpy form builds them."""
    image, c0, e, lines_c, thetas = _disc_case(dist_m, obliq_deg, roll_deg, seed, lines)
    seen: list[tuple[dd._Problem, np.ndarray, bool]] = []
    original, original_lm = dd._Problem.evaluate, dd._levenberg_marquardt

    def record(self, theta, with_jac):
        seen.append((self, theta.copy(), with_jac))
        return original(self, theta, with_jac)

    def record_lm(prob, theta):  # (the compiled fit evaluates without _Problem.evaluate)
        seen.append((prob, theta.copy(), True))
        return original_lm(prob, theta)

    dd._Problem.evaluate, dd._levenberg_marquardt = record, record_lm
    try:
        dd._fit_diameter_numpy(image, c0, e, lines_c, thetas, HALF_WIDTH_Q, 2.2, 0.8, rough)
    finally:
        dd._Problem.evaluate, dd._levenberg_marquardt = original, original_lm
    return seen


@settings(max_examples=12, deadline=None)
@given(dist_m=st.sampled_from([15.0, 30.0, 60.0, 90.0]), obliq_deg=st.floats(0.0, 55.0),
       roll_deg=st.floats(0.0, 90.0), seed=st.integers(0, 10_000), lines=st.booleans(),
       rough=st.booleans(), step=st.floats(-0.3, 0.3))
def test_the_disc_models_kernel_is_its_numpy_form(dist_m, obliq_deg, roll_deg, seed, lines,
                                                  rough, step) -> None:
    """Residuals, projected Jacobian and light levels to float noise, at the fit's own
    points and at points moved off them (centre, scales, blur), with and without the
    lines, the small disc's size scan (no Jacobian) included."""
    problems = _problems(dist_m, obliq_deg, roll_deg, seed, lines, rough)
    assert problems
    for prob, theta, with_jac in problems:
        for t in (theta, theta + step * np.array([1.0, -1.0, 0.1, 0.05, 0.2])):
            r, jw, x = prob.evaluate(t, with_jac)
            r0, jw0, x0 = prob.evaluate_numpy(t, with_jac)
            np.testing.assert_allclose(r, r0, rtol=1e-9, atol=1e-9 * np.abs(r0).max())
            np.testing.assert_allclose(x, x0, rtol=1e-9, atol=1e-12)
            assert (jw is None) == (jw0 is None)
            if jw0 is not None:
                np.testing.assert_allclose(jw, jw0, rtol=1e-9, atol=1e-9 * np.abs(jw0).max())


@settings(max_examples=12, deadline=None)
@given(dist_m=st.sampled_from([15.0, 30.0, 60.0, 90.0]), obliq_deg=st.floats(0.0, 55.0),
       roll_deg=st.floats(0.0, 90.0), seed=st.integers(0, 10_000), lines=st.booleans(),
       bar_ends=st.booleans(), scale=st.floats(0.7, 1.3), band_px=st.floats(2.0, 6.0))
def test_the_disc_problems_kernel_is_its_numpy_form(dist_m, obliq_deg, roll_deg, seed, lines,
                                                    bar_ends, scale, band_px) -> None:
    """A problem's band pixels, light, weights, background (the rows' and columns' fill),
    pixels near the lines, their bar offsets, and the bars' ends' shift and curvature,
    compiled, are _Problem's and _Window.background's to float noise."""
    image, c0, e, lines_c, thetas = _disc_case(dist_m, obliq_deg, roll_deg, seed, lines)
    u_mat, sv, _ = np.linalg.svd(e)
    e0 = u_mat * sv
    s = np.array([scale, scale * 1.03])
    win = dd._Window(image, c0, 1.4 * sv[0] + band_px + 5.0, 2.2)
    sel = dd._band(win.pix, c0, dd._inv2(e0), s, -band_px, band_px)
    assert len(sel) > 0
    sigma0, fill_px = 0.8, 2.0
    e_fill = u_mat * (sv * s + fill_px)
    ref = dd._Problem(win, sel, c0, e0, s, sigma0, win.background(sel, c0, e_fill), lines_c,
                      thetas, HALF_WIDTH_Q, bar_ends=bar_ends)
    p_sv = np.hypot(e0[0], e0[1])
    got = kn.disc_problem(win.pix, win.lin, win.sw, win.lin_img, win.x0, win.y0, sel,
                          c0[0], c0[1], u_mat, sv * s + fill_px, e0 / p_sv, p_sv, s[0], s[1],
                          sigma0, lines_c[0], lines_c[1],
                          np.array([-math.sin(t) for t in thetas], dtype=float),
                          np.array([math.cos(t) for t in thetas], dtype=float),
                          np.array(ref.half_widths, dtype=float), bar_ends, dd.EDGE_PX,
                          dd.FILL_AGREE_FLOOR)
    pix, lin, sw, bg, near_idx, edges, shift, half_kappa, ok = got
    assert ok
    np.testing.assert_array_equal(pix, ref.pix)
    np.testing.assert_array_equal(lin, ref.lin)
    np.testing.assert_array_equal(sw, ref.sw)
    np.testing.assert_allclose(bg, ref.bg, rtol=1e-12, atol=0.0)
    np.testing.assert_array_equal(near_idx, ref.near_idx)
    assert len(near_idx) > 0 or not lines
    np.testing.assert_allclose(edges, ref._k_edges, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(shift, ref._k_shift, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(half_kappa, ref._k_half_kappa, rtol=1e-12, atol=0.0)
    assert bar_ends and lines or not np.any(shift)


@settings(max_examples=12, deadline=None)
@given(dist_m=st.sampled_from([15.0, 30.0, 60.0, 90.0, 110.0]), obliq_deg=st.floats(0.0, 55.0),
       roll_deg=st.floats(0.0, 90.0), seed=st.integers(0, 10_000), lines=st.booleans(),
       rough=st.booleans())
def test_the_diameter_fit_with_compiled_problems_is_its_numpy_form(dist_m, obliq_deg,
                                                                   roll_deg, seed, lines,
                                                                   rough) -> None:
    """fit_diameter (each round's band, problem and fit in vision.detect_kernels.
    disc_fit_round, the small disc's size scan by disc_problem) is _fit_diameter_numpy's
    fit: the same axes, centre, blur, covariance and contrast to float noise, or both
    None."""
    image, c0, e, lines_c, thetas = _disc_case(dist_m, obliq_deg, roll_deg, seed, lines)
    got = dd.fit_diameter(image, c0, e, lines_c, thetas, HALF_WIDTH_Q, 2.2, 0.8, rough)
    want = dd._fit_diameter_numpy(image, c0, e, lines_c, thetas, HALF_WIDTH_Q, 2.2, 0.8,
                                  rough)
    assert (got is None) == (want is None)
    if want is not None:
        for f in ("major_px", "minor_px", "blur_sigma_px", "residual_dn", "contrast_dn"):
            assert getattr(got, f) == pytest.approx(getattr(want, f), rel=1e-9), f
        np.testing.assert_allclose(got.center_px, want.center_px, rtol=1e-12)
        np.testing.assert_allclose(got.e_mat, want.e_mat, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(got.axes_cov_px2, want.axes_cov_px2, rtol=1e-8)
        assert got.pixels == want.pixels


_LINES = dict(n_lines=st.integers(1, 4), seed=st.integers(0, 10_000),
              sigma=st.floats(0.3, 3.0), n_px=st.integers(1, 400))


def _lines_case(n_lines: int, seed: int, n_px: int):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-20.0, 20.0, (n_px, 2))
    c = rng.uniform(-2.0, 2.0, 2)
    thetas = rng.uniform(0.0, math.pi, n_lines)
    half_widths = rng.uniform(0.3, 3.0, n_lines)
    return rng, pts, c, thetas, half_widths


@settings(max_examples=40, deadline=None)
@given(**_LINES)
def test_the_lines_brightness_kernel_is_lines_model(n_lines, seed, sigma, n_px) -> None:
    _, pts, c, thetas, half_widths = _lines_case(n_lines, seed, n_px)
    got = kn.lines_brightness(pts, float(c[0]), float(c[1]), thetas, half_widths, sigma)
    np.testing.assert_allclose(got, pf.lines_model(pts, c, thetas, half_widths, sigma),
                               rtol=1e-12, atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(**_LINES)
def test_the_line_fits_kernel_is_its_numpy_form(n_lines, seed, sigma, n_px) -> None:
    """Residuals, projected Jacobian and beta, on grey levels of the lines' model (beta
    ~40 DN) plus noise; and with the lines moved 500 px off (a model flat or nearly)."""
    rng, pts, c, thetas, half_widths = _lines_case(n_lines, seed, n_px)
    g = 40.0 * pf.lines_model(pts, c + 0.3, thetas + 0.02, half_widths, sigma) \
        + rng.normal(0.0, 3.0, n_px)
    g_c = g - g.mean()
    for p in (np.concatenate((c, thetas)), np.concatenate((c + 500.0, thetas))):
        r, jac, beta = kn.lines_fit_model(pts, g_c, p, half_widths, sigma)
        r0, jac0, beta0 = pf.lines_fit_numpy(pts, g_c, p, half_widths, sigma)
        assert beta == pytest.approx(beta0, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(r, r0, rtol=1e-9, atol=1e-9 * (np.abs(r0).max() + 1.0))
        np.testing.assert_allclose(jac, jac0, rtol=1e-9,
                                   atol=1e-9 * (np.abs(jac0).max() + 1e-12))


@settings(max_examples=40, deadline=None)
@given(**{**_LINES, "n_px": st.integers(50, 400)}, iterations=st.integers(1, 8),
       off_px=st.floats(-1.5, 1.5))
def test_the_line_fits_lm_kernel_is_its_numpy_form(n_lines, seed, sigma, n_px, iterations,
                                                   off_px) -> None:
    """The compiled Levenberg-Marquardt (steps, damping, stops) against vision.
    least_squares over the same model: the same crossing, angles and beta, from starts
    off the truth and on a flat model (lines 500 px off). (Fits of a few pixels, as many
    as the parameters, are left out: their normal matrix is near-singular, and the
    summation order's last bits, BLAS's or the loop's, then pick different steps; the
    detector's fits take hundreds.)"""
    rng, pts, c, thetas, half_widths = _lines_case(n_lines, seed, n_px)
    g = 40.0 * pf.lines_model(pts, c + 0.3, thetas + 0.02, half_widths, sigma) \
        + rng.normal(0.0, 3.0, n_px)
    for c0 in (c + off_px, c + 500.0):
        got = pf.fit_lines(pts, g, c0, thetas - 0.03, half_widths, sigma, iterations)
        want = pf.fit_lines_numpy(pts, g, c0, thetas - 0.03, half_widths, sigma, iterations)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)


@settings(max_examples=12, deadline=None)
@given(dist_m=st.sampled_from([15.0, 30.0, 60.0, 90.0]), obliq_deg=st.floats(0.0, 55.0),
       roll_deg=st.floats(0.0, 90.0), seed=st.integers(0, 10_000), lines=st.booleans(),
       step=st.floats(-0.3, 0.3))
def test_the_disc_fits_lm_kernel_is_its_numpy_form(dist_m, obliq_deg, roll_deg, seed, lines,
                                                   step) -> None:
    """The rim fit's compiled Levenberg-Marquardt against vision.least_squares over the
    same problems (the fit's own, started at its points and moved off them): the same
    parameters, residuals, Jacobian, levels and cost, or both singular."""
    problems = [(p, t) for p, t, with_jac in _problems(dist_m, obliq_deg, roll_deg, seed,
                                                        lines, False) if with_jac]
    assert problems
    for prob, theta in problems:
        start = theta + step * np.array([1.0, -1.0, 0.1, 0.05, 0.2])
        got = dd._levenberg_marquardt(prob, start.copy())
        want = dd._levenberg_marquardt_numpy(prob, start.copy())
        assert (got is None) == (want is None)
        if want is not None:
            for a, b in zip(got, want, strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-8,
                                           atol=1e-8 * (np.abs(b).max() + 1e-12))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(0, 60), spread_px=st.floats(0.5, 200.0))
def test_the_dedupe_kernel_is_its_numpy_form(seed, n, spread_px) -> None:
    """Regions crowded at a few places with a few sizes (repeats, near-repeats, ties of
    shape cost): the same regions kept, in the same order."""
    rng = np.random.default_rng(seed)
    places = rng.uniform(0.0, spread_px, (3, 2))
    regions = []
    for _ in range(n):
        a, b = rng.choice([4.0, 4.5, 9.0, 30.0]) * rng.uniform(0.9, 1.1, 2)
        t = rng.uniform(0.0, math.pi)
        rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
        center = places[rng.integers(0, 3)] + rng.normal(0.0, 1.0, 2)
        regions.append(rg.Region(center, rot @ np.diag([a, b]) @ rot.T, (0, 0, 0, 0),
                                 float(rng.choice([0.0, 0.1, rng.uniform(0.0, 0.3)]))))
    assert [id(r) for r in rg.dedupe(regions)] == [id(r) for r in rg.dedupe_numpy(regions)]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 100_000))
def test_a_filled_regions_moments_are_cv2s_of_its_filled_outline(seed) -> None:
    """Rings, blobs, diagonals and specks, regions inside others' holes: the kernel's pixel
    count is the 8-connected label's, its moments cv2.moments of the outer contour drawn
    filled (the form it replaces in detect_regions)."""
    rng = np.random.default_rng(seed)
    mask = np.zeros((60, 80), np.uint8)
    for _ in range(int(rng.integers(1, 15))):
        c = (int(rng.integers(0, 80)), int(rng.integers(0, 60)))
        r = int(rng.integers(1, 12))
        cv2.circle(mask, c, r, 1, -1 if rng.random() < 0.5 else int(rng.integers(1, 3)))
    cv2.line(mask, (int(rng.integers(0, 80)), 0), (int(rng.integers(0, 80)), 59), 1, 1)
    mask |= (rng.random(mask.shape) < 0.02).astype(np.uint8)
    found, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    for i in np.nonzero(hierarchy[0][:, 3] < 0)[0]:
        x, y, w, h = cv2.boundingRect(found[i])
        canvas = np.zeros((h, w), np.uint8)
        cv2.drawContours(canvas, found, int(i), 1, cv2.FILLED, offset=(-x, -y))
        mo = cv2.moments(canvas, binaryImage=True)
        px, py = found[i][0, 0]
        got = kn.filled_region_moments(mask, x, y, w, h, int(px), int(py))
        assert got[0] == stats[labels[py, px], 4]
        want = (mo["m00"], mo["m10"], mo["m01"], mo["mu20"], mo["mu11"], mo["mu02"])
        np.testing.assert_allclose(got[1:], want, rtol=1e-12, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), h=st.integers(1, 70), w=st.integers(1, 90),
       density=st.floats(0.0, 0.7), lo=st.floats(0.0, 12.0), span=st.floats(0.0, 60.0),
       grown_px=st.integers(0, 4), eroded_px=st.integers(0, 2))
def test_the_mask_regions_kernel_is_its_numpy_form(seed, h, w, density, lo, span, grown_px,
                                                   eroded_px) -> None:
    """Specks, blobs, rings (regions inside others' holes), lines and regions on the
    mask's border: the kernel's regions are those of cv2.findContours and numpy's filters
    (detect_regions._candidate_rows_numpy), in the same order, the same boxes and counts
    and the same filled moments."""
    rng = np.random.default_rng(seed)
    mask = (rng.random((h, w)) < density).astype(np.uint8)
    for _ in range(int(rng.integers(0, 8))):
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        cv2.circle(mask, c, int(rng.integers(1, 15)), 1,
                   -1 if rng.random() < 0.5 else int(rng.integers(1, 3)))
    if rng.random() < 0.5:
        cv2.line(mask, (int(rng.integers(0, w)), 0), (int(rng.integers(0, w)), h - 1), 1, 1)
    cfg = PatternConfig()
    want = rg._candidate_rows_numpy(mask, True, lo, lo + span, grown_px, eroded_px, cfg)
    got = rg._candidate_rows(mask, True, lo, lo + span, grown_px, eroded_px, cfg)
    assert got.shape == want.reshape(-1, 11).shape
    if len(want):
        assert np.array_equal(got[:, :5], want[:, :5])
        np.testing.assert_allclose(got[:, 5:], want[:, 5:], rtol=1e-12, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), cx=st.floats(-5.0, 45.0), cy=st.floats(-5.0, 35.0),
       a_px=st.floats(0.5, 15.0), b_px=st.floats(0.5, 15.0), angle=st.floats(0.0, 3.2))
def test_the_background_fill_kernel_is_line_fill(seed, cx, cy, a_px, b_px, angle) -> None:
    """Rows and columns through ellipses inside, across and off a window's edge (one end
    only, none): the same values, differences and insides as `_Window._line_fill`."""
    rng = np.random.default_rng(seed)
    gray = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    win = dd._Window(gray, np.array([30.0, 20.0]), 18.0, 2.2)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    e_inv = np.linalg.inv(rot @ np.diag([a_px, b_px]))
    quad = e_inv.T @ e_inv
    c = np.array([cx + win.x0, cy + win.y0])
    sel = rng.choice(len(win.pix), size=min(200, len(win.pix)), replace=False)
    px, py = win.pix[sel, 0].astype(int), win.pix[sel, 1].astype(int)
    for axis, (sa, sb) in enumerate(((px, py), (py, px))):
        want = win._line_fill(sa, sb, c, quad, axis)
        a0, b0 = (win.x0, win.y0) if axis == 0 else (win.y0, win.x0)
        got = kn.line_fill(win.lin_img, a0, b0, sa, sb, c[axis], c[1 - axis],
                           quad[axis, axis], quad[1 - axis, 1 - axis], quad[0, 1], axis,
                           dd.EDGE_PX)
        assert np.array_equal(got[2], want[2])
        np.testing.assert_allclose(got[0], want[0], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got[1], want[1], rtol=1e-12, atol=1e-15)


def _rim_points_numpy(prof, level, s, ctr, dirs):
    """The numpy form detect_pattern._rim_ellipse had (the reference)."""
    dark = prof < level
    bright = ~dark
    j = np.argmax(bright, axis=1)
    ok = dark[:, :4].all(axis=1) & bright[np.arange(len(prof)), j]
    rows = np.nonzero(ok)[0]
    j = j[rows]
    a, b = prof[rows, j - 1].astype(np.float64), prof[rows, j].astype(np.float64)
    f = np.where(b != a, (level - a) / np.where(b != a, b - a, 1.0), 0.5)
    sj = s[j - 1] + f * (s[j] - s[j - 1])
    return ctr + dirs[rows] * sj[:, None]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), level=st.floats(20.0, 200.0),
       as_numpy_scalar=st.booleans())
def test_the_rim_points_kernel_is_the_ray_crossings_numpy_form(seed, level,
                                                               as_numpy_scalar) -> None:
    """Rays that start dark, bright, never cross, cross at once or with equal samples; the
    level a Python float (numpy compares it in the profile's float32) or a float64."""
    rng = np.random.default_rng(seed)
    s = np.arange(0.55, 1.6, 0.03)
    # dark to bright at a random step per ray, noisy, some rays held on the level itself
    edge = rng.integers(-3, len(s) + 3, 72)
    prof = np.where(np.arange(len(s))[None, :] < edge[:, None], level - 30.0, level + 30.0)
    prof = (prof + rng.normal(0.0, 25.0, prof.shape)).astype(np.float32)
    # rays that start on the level (float32) and then turn bright: dark or not by how
    # the level is compared
    prof[rng.random(72) < 0.2, :10] = np.float32(level)
    lvl = np.float64(level) if as_numpy_scalar else float(level)
    ctr, dirs = rng.uniform(10.0, 50.0, 2), rng.normal(0.0, 8.0, (72, 2))
    want = _rim_points_numpy(prof, lvl, s, ctr, dirs)
    cmp_level = float(np.float32(lvl)) if type(lvl) is float else float(lvl)
    got = kn.rim_points(prof, cmp_level, float(lvl), s, float(ctr[0]), float(ctr[1]), dirs)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)


@given(seed=st.integers(0, 100_000))
def test_the_rim_residuals_kernel_is_its_numpy_form(seed) -> None:
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 60.0, (50, 2))
    ecx, ecy, w_ax, h_ax = (float(v) for v in rng.uniform((20, 20, 2, 2), (40, 40, 40, 40)))
    th = float(rng.uniform(0.0, math.pi))
    cos_t, sin_t = math.cos(th), math.sin(th)
    dx, dy = p[:, 0] - ecx, p[:, 1] - ecy
    q0 = np.column_stack(((cos_t * dx + sin_t * dy) / (w_ax / 2.0),
                          (cos_t * dy - sin_t * dx) / (h_ax / 2.0)))
    q, resid = kn.rim_residuals(p, ecx, ecy, w_ax, h_ax, th)
    np.testing.assert_allclose(q, q0, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(resid, np.hypot(q0[:, 0], q0[:, 1]) - 1.0, rtol=1e-13,
                               atol=1e-14)


def _rim_points_about(rng: np.random.Generator, n: int, outliers: float
                      ) -> tuple[np.ndarray, tuple[float, float, float, float, float]]:
    """n points on an ellipse with radial noise, a share of them off it (clutter), and
    the ellipse (centre, full axes, angle rad)."""
    ecx, ecy = (float(v) for v in rng.uniform(20.0, 40.0, 2))
    w_ax, h_ax = (float(v) for v in rng.uniform(4.0, 40.0, 2))
    th = float(rng.uniform(0.0, math.pi))
    t = rng.uniform(0.0, 2.0 * math.pi, n)
    r = 1.0 + rng.normal(0.0, 0.03, n) + (rng.random(n) < outliers) * rng.uniform(-0.6, 0.6, n)
    x, y = 0.5 * w_ax * r * np.cos(t), 0.5 * h_ax * r * np.sin(t)
    p = np.column_stack((ecx + math.cos(th) * x - math.sin(th) * y,
                         ecy + math.sin(th) * x + math.cos(th) * y))
    return p, (ecx, ecy, w_ax, h_ax, th)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(1, 72), outliers=st.floats(0.0, 0.8))
def test_the_rim_inliers_kernel_is_the_rejection_steps_numpy_form(seed, n, outliers) -> None:
    """The rim points within ~1 px of the fitted ellipse, their count, whether they are
    the last step's, and they as the next fit's float32 points: the numpy steps' exactly
    (the same residuals, from rim_residuals)."""
    rng = np.random.default_rng(seed)
    p, ell = _rim_points_about(rng, n, outliers)
    keep = rng.random(n) < 0.7
    q, resid, new_keep, n_keep, same, pts = kn.rim_inliers(p, *ell, keep)
    q0, resid0 = kn.rim_residuals(p, *ell)
    want = np.abs(resid0) < max(0.06, 1.0 / (0.5 * min(ell[2], ell[3])))
    np.testing.assert_array_equal(q, q0)
    np.testing.assert_array_equal(resid, resid0)
    np.testing.assert_array_equal(new_keep, want)
    assert n_keep == np.count_nonzero(want)
    assert same == np.array_equal(want, keep)
    assert kn.rim_inliers(p, *ell, want)[4]
    assert pts.dtype == np.float32
    np.testing.assert_array_equal(pts, p[want].astype(np.float32))


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(6, 72), outliers=st.floats(0.0, 0.5),
       offset_px=st.floats(0.0, 1200.0))
def test_the_fit_ellipse_kernel_is_cv2s_fit_ellipse(seed, n, outliers, offset_px) -> None:
    """Rim-like float32 points (noisy ellipses of 2-20 px semi-axes, some points off them,
    anywhere in a 1280 x 960 frame): the compiled fit's centre, axes and angle are
    cv2.fitEllipse's, every float32 bit of them, wherever it solves the fit."""
    rng = np.random.default_rng(seed)
    p, _ = _rim_points_about(rng, n, outliers)
    pts = (p + offset_px * np.array([1.0, 0.75])).astype(np.float32)
    solved, ecx, ecy, w_ax, h_ax, ang = kn.fit_ellipse(pts)
    (cx0, cy0), (w0, h0), ang0 = cv2.fitEllipse(pts)
    assert solved
    assert (ecx, ecy, w_ax, h_ax, ang) == (cx0, cy0, w0, h0, ang0)


def test_the_fit_ellipse_kernel_leaves_collinear_points_to_cv2() -> None:
    pts = np.column_stack((np.arange(8.0), 2.0 * np.arange(8.0))).astype(np.float32)
    assert not kn.fit_ellipse(pts)[0]


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(8, 72), outliers=st.floats(0.0, 0.8),
       square=st.floats(0.0, 0.1))
def test_the_rim_fit_kernel_is_its_numpy_form(seed, n, outliers, square) -> None:
    """The rim's ellipse, the points kept, the near points and the squareness (of rims,
    some with a 4th harmonic, many points off them), compiled, are _rim_fit_numpy's
    (cv2.fitEllipse and the rejection steps) exactly, no ellipse alike; a fit left to
    cv2.fitEllipse is reported as such."""
    from vision import detect_pattern as dp
    rng = np.random.default_rng(seed)
    p, (ecx, ecy, w_ax, h_ax, th) = _rim_points_about(rng, n, outliers)
    t = np.arctan2(p[:, 1] - ecy, p[:, 0] - ecx)
    p = p + square * 0.5 * min(w_ax, h_ax) * np.cos(4.0 * t)[:, None] * np.column_stack(
        (np.cos(t), np.sin(t)))
    status, *fitted = kn.rim_fit(p, dp._RIM_NEAR, dp._RIM_NEAR_MIN)
    want = dp._rim_fit_numpy(p)
    assert status != 2
    if want is None:
        assert status == 1
        return
    assert status == 0
    assert tuple(fitted[:6]) == tuple(want[:6])
    np.testing.assert_array_equal(fitted[6], want[6])
    np.testing.assert_array_equal(fitted[7], want[7])
    assert fitted[8] == want[8]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(1, 72), outliers=st.floats(0.0, 0.8),
       square=st.floats(0.0, 0.1))
def test_the_rim_squareness_kernel_is_its_numpy_form(seed, n, outliers, square) -> None:
    """The near rim points' angles and residuals, and the squareness (here of rims with a
    4th harmonic added), compiled, are _rim_squareness_numpy's (to the last bits of its
    pairwise sums and numpy's cos and sin); none and 0 under 8 near points alike."""
    from vision import detect_pattern as dp
    rng = np.random.default_rng(seed)
    p, ell = _rim_points_about(rng, n, outliers)
    q, resid = kn.rim_residuals(p, *ell)
    resid = resid + square * np.cos(4.0 * np.arctan2(q[:, 1], q[:, 0]) + rng.uniform(0, 6))
    phi, rr, sq = kn.rim_squareness(q, resid, dp._RIM_NEAR, dp._RIM_NEAR_MIN)
    phi0, rr0, sq0 = dp._rim_squareness_numpy(q, resid)
    np.testing.assert_allclose(phi, phi0, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(rr, rr0)
    assert sq == pytest.approx(sq0, rel=1e-9, abs=1e-15)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), radius_px=st.floats(2.0, 12.0), ratio=st.floats(0.4, 1.0),
       angle=st.floats(0.0, 3.2), fast=st.booleans(), with_support=st.booleans(),
       window_px=st.integers(4, 20))
def test_the_small_fit_kernel_is_its_numpy_form(seed, radius_px, ratio, angle, fast,
                                                with_support, window_px) -> None:
    """A small disc with a cross on a sloped background plus noise, through ellipses of
    any shape, with and without a support, windows too small for a fit included: the same
    fit (or None) as detect_small._small_fit_numpy."""
    from vision import detect_small as sp
    from vision.detect_fit import Blur

    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.arange(-window_px, window_px + 1.0),
                         np.arange(-window_px, window_px + 1.0))
    pix = np.column_stack((xs.ravel(), ys.ravel())) + 100.0
    ctr = np.array([100.0, 100.0]) + rng.uniform(-1.0, 1.0, 2)
    u = np.array([math.cos(angle), math.sin(angle)])
    e = np.column_stack((u * radius_px, np.array([-u[1], u[0]]) * radius_px * ratio))
    r = np.hypot(*(pix - ctr).T)
    bg = 0.4 + 0.002 * (pix[:, 1] - 100.0)
    on_lines = pf.lines_model(pix, ctr, np.array([0.3, 0.3 + math.pi / 2]),
                              np.array([0.6, 0.6]), 0.8)
    lin = np.where(r < radius_px, 0.05 + 0.5 * on_lines, bg) + rng.normal(0.0, 0.02, len(r))
    g = 255.0 * np.clip(lin, 0.0, 1.0) ** (1 / 2.2)
    support = r < 1.9 * radius_px if with_support else None
    blur = Blur(ramp_px=2.0, sigma_px=0.8)
    got = sp._small_fit(lin, pix, g, bg, ctr, e, SPEC, blur, fast, support)
    want = sp._small_fit_numpy(lin, pix, g, bg, ctr, e, SPEC, blur, fast, support)
    assert (got is None) == (want is None)
    if want is not None:
        for f in ("ncc", "disc_ratio", "line_ratio", "corner", "ncc_support",
                  "background_light"):
            assert getattr(got, f) == pytest.approx(getattr(want, f), rel=1e-9, abs=1e-12), f
        np.testing.assert_allclose(got.thetas, want.thetas, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got.half_widths, want.half_widths, rtol=1e-12)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 100_000), n_cand=st.integers(1, 12), reach=st.floats(0.5, 1.0))
def test_the_first_look_kernel_is_its_numpy_form(seed, n_cand, reach) -> None:
    """Candidates of any size and shape about a rendered target and elsewhere, the lines'
    reach short of the core or not: the same correlations as _first_looks_numpy."""
    import dataclasses

    from vision import detect_pattern as dp
    from vision.detect_fit import Blur

    rng = np.random.default_rng(seed)
    pose, placement = facing_target(float(rng.uniform(10.0, 60.0)), 0.0, center_up_m=0.75,
                                    roll_deg=float(rng.uniform(0.0, 90.0)), spec=SPEC)
    frame = render_scene(CAM, pose, placement, SceneOptions(noise_sigma_dn=3.0),
                         np.random.default_rng(seed))
    centers = frame.truth.center_px + rng.normal(0.0, 20.0, (n_cand, 2))
    e_mats = rng.normal(0.0, 6.0, (n_cand, 2, 2)) + np.eye(2) * 8.0
    spec = dataclasses.replace(SPEC, line_reach=reach) if reach < 1.0 else SPEC
    blur = Blur(ramp_px=2.0, sigma_px=0.8)
    got = dp._first_looks(frame.image, centers, e_mats, spec, blur)
    q = dp._FIRST_LOOK_Q
    dx = e_mats[:, 0, 0:1] * q[None, :, 0] + e_mats[:, 0, 1:2] * q[None, :, 1]
    dy = e_mats[:, 1, 0:1] * q[None, :, 0] + e_mats[:, 1, 1:2] * q[None, :, 1]
    g = cv2.remap(frame.image, (centers[:, 0:1] + dx).astype(np.float32),
                  (centers[:, 1:2] + dy).astype(np.float32), cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    want = dp._first_looks_numpy(g, dx, dy, e_mats, spec, blur)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), h=st.integers(16, 90), w=st.integers(16, 120),
       radius_px=st.floats(2.0, 12.0), levels=st.integers(2, 40), noise=st.floats(0.0, 30.0))
def test_the_cross_points_maximum_test_is_the_dilations(seed, h, w, radius_px, levels,
                                                        noise) -> None:
    """Crossing candidates' points (vision.detect_candidates._points: the lift test over
    the image, then the compiled local-maximum test on the points that pass it) are
    `_points_numpy`'s (a dilation over the whole image), in the same order: images with
    plateaus (few grey levels: ties at the maximum), noise, bright crosses, the image's
    edges."""
    from vision import detect_candidates as dc

    rng = np.random.default_rng(seed)
    img = rng.integers(0, levels, (h, w)) * (255 // max(levels - 1, 1))
    img = np.clip(img + noise * rng.standard_normal((h, w)), 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(0, 4))):  # bright crosses, some at the edges
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        cv2.line(img, (x - 6, y - 6), (x + 6, y + 6), 255, 1)
        cv2.line(img, (x - 6, y + 6), (x + 6, y - 6), 255, 1)
    ratios = (1.0, 0.45)
    got, want = dc._points(img, radius_px, ratios), dc._points_numpy(img, radius_px, ratios)
    assert len(got) == len(want) == 2
    for g, wnt in zip(got, want, strict=True):
        assert g.dtype == wnt.dtype == np.float64
        np.testing.assert_array_equal(g, wnt)


def test_the_cross_points_of_a_frame_are_the_dilations() -> None:
    """The same on a rendered 640 x 480 frame (a 50 m target, outdoor texture, noise), at
    full and half resolution: hundreds of points, not a vacuous match."""
    from vision import detect_candidates as dc

    pose, placement = facing_target(50.0, 30.0, center_up_m=0.75, roll_deg=20.0, spec=SPEC)
    options = SceneOptions(background="outdoor", noise_sigma_dn=4.0, blur_sigma_px=0.7)
    img = render_scene(CAM, pose, placement, options, np.random.default_rng(3)).image
    n = 0
    for im in (img, cv2.resize(img, (320, 240), interpolation=cv2.INTER_AREA)):
        for g, wnt in zip(dc._points(im, 5.66, (1.0, 0.45)),
                          dc._points_numpy(im, 5.66, (1.0, 0.45)), strict=True):
            np.testing.assert_array_equal(g, wnt)
            n += len(g)
    assert n > 300


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), h=st.integers(2, 70), w=st.integers(2, 90),
       n_blocks=st.integers(1, 150), radius_px=st.floats(2.0, 9.0), levels=st.integers(2, 40),
       smooth=st.booleans(), ratio=st.sampled_from([1.0, 0.65, 0.45]))
def test_the_fine_windows_kernels_are_their_numpy_form(seed, h, w, n_blocks, radius_px,
                                                      levels, smooth, ratio) -> None:
    """The coarse-to-fine search's fine tests (vision.detect_candidates._fine_points: the
    windows cut and tiled by a kernel, the blocks' lift and maximum tests read by another)
    give `_fine_points_numpy`'s points (a bordered copy of the image, numpy's gathers), in
    the same order, to the bit: images smaller than a window (OpenCV's border reflected
    more than once), plateaus (ties at the maximum), blocks on and past every edge and
    repeated (the windows overlap), round and narrow shapes."""
    from vision import detect_candidates as dc

    rng = np.random.default_rng(seed)
    img = (rng.integers(0, levels, (h, w)) * (255 // max(levels - 1, 1))).astype(np.uint8)
    if smooth:
        img = cv2.GaussianBlur(img, (0, 0), 1.0)
    # (pixels of the 2x-reduced level, as its coarse tests give them)
    q = np.column_stack((rng.integers(0, max(1, w // 2), n_blocks),
                         rng.integers(0, max(1, h // 2), n_blocks))).astype(np.int64)
    got = dc._fine_points(img, q, radius_px, ratio)
    want = dc._fine_points_numpy(img, q, radius_px, ratio)
    assert got.dtype == want.dtype == np.float64
    np.testing.assert_array_equal(got, want)


def test_the_fine_windows_of_a_frame_are_their_numpy_form() -> None:
    """The same on a rendered 640 x 480 frame (outdoor texture, noise) at every place its
    coarse lift test passes (hundreds of windows, hundreds of points): not a vacuous
    match."""
    from vision import detect_candidates as dc

    pose, placement = facing_target(80.0, 0.0, center_up_m=0.75, roll_deg=20.0, spec=SPEC)
    options = SceneOptions(background="outdoor", noise_sigma_dn=4.0, blur_sigma_px=0.7)
    img = render_scene(CAM, pose, placement, options, np.random.default_rng(4)).image
    coarse = rg.Pyramid(img).level(1)
    lift = cv2.subtract(cv2.GaussianBlur(coarse, (0, 0), 0.6), cv2.blur(coarse, (5, 5)))
    q = cv2.findNonZero(cv2.compare(lift, 6, cv2.CMP_GT)).reshape(-1, 2).astype(np.int64)
    got = dc._fine_points(img, q, 5.66)
    np.testing.assert_array_equal(got, dc._fine_points_numpy(img, q, 5.66))
    assert len(q) > 500 and len(got) > 200


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n_pts=st.integers(1, 80), radius_px=st.floats(2.0, 12.0),
       ratio=st.sampled_from([1.0, 0.45, 0.7]), harmonic=st.sampled_from([4, 6]),
       radii=st.sampled_from([(0.55,), (0.35, 0.55, 0.75), (0.5, 0.9)]))
def test_the_ring_harmonic_kernels_are_its_numpy_form(seed, n_pts, radius_px, ratio,
                                                     harmonic, radii) -> None:
    """Crossing candidates' ring harmonic (vision.detect_candidates: compiled maps and
    harmonic, OpenCV's sampling) is `_ring_harmonic_numpy`'s to the bit, float32 and all:
    points inside the image, at its edges and outside it, on noise and on bright crosses."""
    from vision import detect_candidates as dc

    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(16, 80)), int(rng.integers(16, 100))
    img = np.clip(rng.normal(120.0, 40.0, (h, w)), 0, 255).astype(np.uint8)
    cv2.line(img, (0, 0), (w - 1, h - 1), 250, 2)
    cv2.line(img, (0, h - 1), (w - 1, 0), 250, 2)
    pts = rng.uniform(-10.0, 10.0, (n_pts, 2)) + rng.uniform(0.0, 1.0, (n_pts, 2)) * (w, h)
    got = dc._ring_harmonic(img, pts, radius_px, ratio, harmonic, radii)
    want = dc._ring_harmonic_numpy(img, pts, radius_px, ratio, harmonic, radii)
    for g, wnt in zip(got, want, strict=True):
        assert g.dtype == wnt.dtype == np.float32
        np.testing.assert_array_equal(g, wnt)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(0, 400), semi_px=st.floats(0.5, 60.0),
       ratio=st.floats(0.05, 1.0), angle=st.floats(-math.pi, math.pi),
       shear=st.floats(-0.5, 0.5))
def test_the_q_coords_kernel_is_its_numpy_form(seed, n, semi_px, ratio, angle, shear) -> None:
    """The pixels in an ellipse's frame and their radius, compiled, are numpy's to the
    bit (any ellipse matrix, not only orthogonal columns)."""
    rng = np.random.default_rng(seed)
    pix = rng.uniform(-100.0, 700.0, (n, 2))
    u = np.array([math.cos(angle), math.sin(angle)])
    v = np.array([-u[1], u[0]]) + shear * u
    e_mat = np.column_stack((u * semi_px, v * semi_px * ratio))
    center = rng.uniform(0.0, 600.0, 2)
    q, rq = pf.q_coords(pix, center, e_mat)
    q_ref, rq_ref = pf.q_coords_numpy(pix, center, e_mat)
    assert np.array_equal(q, q_ref) and np.array_equal(rq, rq_ref)
    assert q.shape == (n, 2) and rq.shape == (n,)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), cx=st.floats(-5.0, 700.0), cy=st.floats(-5.0, 500.0),
       scale_px=st.floats(0.5, 80.0), x0=st.integers(0, 600), y0=st.integers(0, 400))
def test_the_ray_maps_kernel_is_numpys_broadcast(seed, cx, cy, scale_px, x0, y0) -> None:
    """The rim rays' remap maps, compiled, are numpy's broadcast and float32 cast to the
    bit (`_rim_ellipse`'s form)."""
    rng = np.random.default_rng(seed)
    dirs = rng.normal(0.0, scale_px, (72, 2))
    steps = np.arange(0.55, 1.6, 0.03)
    mx, my = kn.ray_maps(cx, cy, dirs, steps, float(x0), float(y0))
    ctr = np.array([cx, cy])
    ref_x = (ctr[0] + dirs[:, 0:1] * steps[None, :] - x0).astype(np.float32)
    ref_y = (ctr[1] + dirs[:, 1:2] * steps[None, :] - y0).astype(np.float32)
    assert np.array_equal(mx, ref_x) and np.array_equal(my, ref_y)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(0, 300), min_count=st.integers(1, 6),
       levels=st.integers(2, 256))
def test_the_sector_medians_kernel_is_np_median_by_sector(seed, n, min_count, levels) -> None:
    """Each sector's median, compiled, is np.median's to the bit (ties and repeated grey
    levels included), and the default where a sector has too few values."""
    from vision import detect_pattern as dp
    rng = np.random.default_rng(seed)
    values = rng.integers(0, levels, n).astype(np.float64)
    sector = rng.integers(0, dp._N_SECTORS, n)
    got = dp._sector_medians(values, sector, 77.5, min_count)
    ref = dp._sector_levels(values, sector, np.ones(n, dtype=bool), 77.5, min_count,
                            np.median)
    assert np.array_equal(got, ref)
    assert np.array_equal(got, dp._sector_medians_numpy(values, sector, 77.5, min_count))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(0, 600), levels=st.integers(2, 256),
       off=st.sampled_from(["none", "fraction", "negative zero", "over 255", "nan"]))
def test_the_ring_core_quantiles_kernel_is_quantiles_of_the_masks(seed, n, levels, off
                                                                 ) -> None:
    """The core's and the ring's counts and nearest-rank quantiles, compiled, are
    pf.quantiles' of the masked pixels to the bit (ties, repeated grey levels and ranks
    that round half to even included), by counting grey levels and, where one value is
    not a grey level 0..255 (`off`: a fraction, -0.0, 256, NaN), by partitions."""
    rng = np.random.default_rng(seed)
    g = rng.integers(0, levels, n).astype(np.float64)
    rq = rng.uniform(0.0, 2.0, n)
    if n and off != "none":
        g[rng.integers(n)] = {"fraction": 17.5, "negative zero": -0.0, "over 255": 256.0,
                              "nan": math.nan}[off]
    ps_core, ps_ring = np.array([0.25, 0.97, 0.5]), np.array([0.3, 0.25, 0.75])
    n_core, n_ring, q_core, q_ring = kn.ring_core_quantiles(g, rq, 1.25, 1.6, 0.85,
                                                            ps_core, ps_ring)
    core, ring = rq < 0.85, (rq > 1.25) & (rq < 1.6)
    assert (n_core, n_ring) == (np.count_nonzero(core), np.count_nonzero(ring))
    # (np.array_equal with equal_nan: pf.quantiles' NaN where numpy's partition puts one;
    # the bit patterns compared, so -0.0 is not +0.0)
    if n_core:
        ref = np.array(pf.quantiles(g[core], tuple(ps_core)))
        assert np.array_equal(q_core.view(np.int64), ref.view(np.int64)) \
            or np.array_equal(q_core, ref, equal_nan=True)
    if n_ring:
        ref = np.array(pf.quantiles(g[ring], tuple(ps_ring)))
        assert np.array_equal(q_ring.view(np.int64), ref.view(np.int64)) \
            or np.array_equal(q_ring, ref, equal_nan=True)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(0, 400), levels=st.integers(1, 256),
       whole=st.booleans(), p=st.floats(0.0, 1.0))
def test_the_nearest_rank_quantiles_are_quantiles_counted_or_partitioned(seed, n, levels,
                                                                         whole, p) -> None:
    """The kernels' nearest-rank quantiles (kn._nearest_rank_quantiles: counted by grey
    level where all values are levels 0..255, else partitioned) are pf.quantiles' to the
    bit, and NaN of no values."""
    rng = np.random.default_rng(seed)
    vals = rng.integers(0, levels, n).astype(np.float64)
    if not whole:
        vals = vals + rng.uniform(-0.5, 0.5, n)
    ps = np.array([p, 0.5, 0.0, 1.0])
    got = kn._nearest_rank_quantiles(vals, ps)
    if n == 0:
        assert np.all(np.isnan(got))
        return
    ref = np.array(pf.quantiles(vals, tuple(ps)))
    assert np.array_equal(got.view(np.int64), ref.view(np.int64))


def _disc_window(rng: np.random.Generator, semi_px: float, ratio: float, angle: float,
                 reach_px: float) -> tuple[np.ndarray, np.ndarray, pf.Window, np.ndarray,
                                           np.ndarray]:
    """The kernels' scene: a disc of `semi_px` by `ratio` turned by `angle` (rad) about
    (40, 35) +- 0.5 px (drawn from `rng`, first) in an 80 x 90 image, and a window `reach_px`
    px about it: (centre, ellipse matrix, window, q, rq)."""
    ctr = np.array([40.0, 35.0]) + rng.uniform(-0.5, 0.5, 2)
    e_mat = pf.ellipse_matrix((2.0 * semi_px, 2.0 * semi_px * ratio), math.degrees(angle))
    win = pf.window(np.zeros((80, 90), np.uint8), ctr, reach_px, 3)
    q, rq = pf.q_coords(win.pix, ctr, e_mat)
    return ctr, e_mat, win, q, rq


def _painted(win: pf.Window, g: np.ndarray) -> pf.Window:
    """`win` with the grey levels `g` (rounded, clipped to 0..255) as its pixels' values."""
    return pf.Window(win.x0, win.y0, win.x1, win.y1, win.pix, np.clip(np.round(g), 0, 255))


def _cross_checks_scene(seed: int, semi_px: float, ratio: float, angle: float, n_lines: int,
                        noise: float, offset_px: float, background: float) -> tuple:
    """The cross checks' inputs (win, q, rq, rim, levels, cross, spec, cfg) on the kernels'
    scene: a dark disc (40 DN) with `n_lines` bright lines (190 DN) crossing up to
    `offset_px` off its centre, on a `background` (DN), with `noise` (DN, 1 sigma)."""
    from vision import detect_pattern as dp
    rng = np.random.default_rng(seed)
    spec = TargetSpec(line_count=n_lines)
    cfg = PatternConfig()
    ctr, e_mat, win, q, rq = _disc_window(rng, semi_px, ratio, angle, 1.4 * semi_px + 3.0)
    c_lines = ctr + rng.uniform(-offset_px, offset_px, 2)
    thetas = angle + np.arange(n_lines) * math.pi / n_lines + rng.normal(0.0, 0.05, n_lines)
    hws = np.full(n_lines, max(0.5, 0.15 * semi_px * ratio))
    lines = pf.lines_within(win.pix, rq, spec.line_reach, c_lines, thetas, hws, 0.8)
    g = np.where(rq < 1.0, 40.0 + 150.0 * lines, background) + rng.normal(0.0, noise, len(rq))
    win = _painted(win, g)
    rim = dp.RimFit(ctr, e_mat, 2.0 * semi_px, 2.0 * semi_px * ratio, math.degrees(angle),
                    1.0, 0.0)
    lv = dp._Levels(background, 40.0, 190.0, 5.0)
    cross = dp._CrossFit(c_lines, "lines", thetas, hws, lines, 0.9)
    return win, q, rq, rim, lv, cross, spec, cfg


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), semi_px=st.floats(3.0, 30.0), ratio=st.floats(0.3, 1.0),
       angle=st.floats(0.0, math.pi), n_lines=st.integers(1, 3), noise=st.floats(0.0, 40.0),
       offset_px=st.floats(0.0, 3.0))
def test_the_cross_checks_kernel_is_the_four_tests_numpy_forms(seed, semi_px, ratio, angle,
                                                               n_lines, noise,
                                                               offset_px) -> None:
    """The four per-pixel tests of the fitted lines, compiled in one pass, read the
    numpy forms' values: the arms' share to the bit (sums of whole grey levels), the
    outer arms' and sectors' least squares and the wide lines' correlation to 1e-9 (sums
    in another order), on a dark disc with bright lines, noise, and lines off its centre
    (arms with too few pixels and singular fits included)."""
    from vision import detect_pattern as dp
    win, q, rq, rim, lv, cross, spec, cfg = _cross_checks_scene(
        seed, semi_px, ratio, angle, n_lines, noise, offset_px, 160.0)
    share, outer, dark, ncc_wide = dp._cross_check_values(win, q, rq, rim, lv, cross, spec, cfg)
    assert share == dp._weakest_arm_share(win, rq, cross, lv)
    assert outer == pytest.approx(dp._weakest_outer_arm(win, rq, cross, pf.blur(cfg).sigma_px),
                                  abs=1e-9)
    assert dark == pytest.approx(dp._lightest_sector_darkness(win, q, rq, rim, lv, cross),
                                 abs=1e-9)
    assert ncc_wide == pytest.approx(dp._wide_lines_gain(win, rq, cross, spec, cfg, 0.0),
                                     abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), semi_px=st.floats(3.0, 30.0), ratio=st.floats(0.3, 1.0),
       angle=st.floats(0.0, math.pi), n_lines=st.integers(1, 3), noise=st.floats(0.0, 40.0),
       offset_px=st.floats(0.0, 3.0), semi_known=st.booleans(), whole=st.booleans())
def test_the_line_extension_kernel_is_its_numpy_form(seed, semi_px, ratio, angle, n_lines,
                                                     noise, offset_px, semi_known,
                                                     whole) -> None:
    """line_extension, its arms' differences compiled in one pass, is line_extension_numpy's
    to the bit on whole grey levels (sums of integers) and to 1e-9 on linear light, with
    lines that run on past the rim or stop at it, and with the band's rq bound or
    without."""
    rng = np.random.default_rng(seed)
    ctr, e_mat, win, _, rq = _disc_window(rng, semi_px, ratio, angle, 1.6 * semi_px + 6.0)
    c_lines = ctr + rng.uniform(-offset_px, offset_px, 2)
    thetas = angle + np.arange(n_lines) * math.pi / n_lines + rng.normal(0.0, 0.05, n_lines)
    hws = np.full(n_lines, max(0.5, 0.15 * semi_px * ratio))
    reach = 1.6 if rng.random() < 0.5 else 1.0
    lines = pf.lines_within(win.pix, rq, reach, c_lines, thetas, hws, 0.8)
    g = np.where(rq < 1.0, 40.0, 160.0) + 60.0 * lines + rng.normal(0.0, noise, len(rq))
    g = np.clip(np.round(g), 0, 255) if whole else g / 255.0
    semi = 0.5 * 2.0 * semi_px * ratio if semi_known else None
    got = pf.line_extension(win.pix, g, ctr, c_lines, rq, thetas, hws, semi)
    ref = pf.line_extension_numpy(win.pix, g, ctr, c_lines, rq, thetas, hws, semi)
    if ref is None or got is None:
        assert got is ref
    elif whole:
        assert got == ref
    else:
        assert got == pytest.approx(ref, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 100_000), n_lines=st.integers(1, 4), flip=st.booleans())
def test_the_line_spacing_error_is_the_inverse_ellipses(seed, n_lines, flip) -> None:
    """line_spacing_error_deg in closed form reads the lines' angles through numpy's
    inverse of the ellipse to 1e-9 deg (an ellipse of either handedness)."""
    rng = np.random.default_rng(seed)
    e_mat = rng.normal(0.0, 10.0, (2, 2))
    if flip:
        e_mat = e_mat[:, ::-1].copy()
    if abs(np.linalg.det(e_mat)) < 1e-3:
        return
    thetas = rng.uniform(-math.pi, math.pi, n_lines)
    e_inv = np.linalg.inv(e_mat)
    ang = np.sort([math.atan2(*(e_inv @ [math.cos(t), math.sin(t)])[::-1]) % math.pi
                   for t in thetas])
    gaps = np.diff(np.concatenate((ang, [ang[0] + math.pi])))
    ref = math.degrees(float(np.max(np.abs(gaps - math.pi / n_lines))))
    got = pf.line_spacing_error_deg(e_mat, thetas, n_lines)
    assert got == pytest.approx(ref, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), semi_px=st.floats(3.0, 30.0), ratio=st.floats(0.3, 1.0),
       angle=st.floats(0.0, math.pi), noise=st.floats(0.0, 40.0), sky=st.floats(0.0, 80.0))
def test_the_rim_ncc_kernel_is_its_numpy_form(seed, semi_px, ratio, angle, noise, sky) -> None:
    """_rim_ncc, compiled, reads _rim_ncc_numpy's correlation to 1e-9 (sums in another
    order): small discs (three sizes) and large, a background brighter above (the sectors'
    own levels), lines through the band left out."""
    from vision import detect_pattern as dp
    rng = np.random.default_rng(seed)
    ctr, e_mat, win, q, rq = _disc_window(rng, semi_px, ratio, angle, 1.7 * semi_px + 3.0)
    thetas = angle + np.array([0.0, 0.5 * math.pi])
    hws = np.full(2, max(0.5, 0.15 * semi_px * ratio))
    lines = pf.lines_within(win.pix, rq, 1.0, ctr, thetas, hws, 0.8)
    bg = 150.0 + sky * (win.pix[:, 1] < ctr[1])
    g = np.where(rq < 1.0, 40.0 + 150.0 * lines, bg) + rng.normal(0.0, noise, len(rq))
    win = _painted(win, g)
    rim = dp.RimFit(ctr, e_mat, 2.0 * semi_px, 2.0 * semi_px * ratio, math.degrees(angle),
                    1.0, 0.0)
    lv = dp._Levels(150.0, 40.0, 190.0, 5.0)
    blur = pf.blur(PatternConfig())
    got = dp._rim_ncc(win, q, rq, rim, lv, lines, blur)
    assert got == pytest.approx(dp._rim_ncc_numpy(win, q, rq, rim, lv, lines, blur), abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), semi_px=st.floats(2.0, 60.0), ratio=st.floats(0.3, 1.0),
       angle=st.floats(0.0, math.pi), scale=st.floats(0.5, 1.5), band_px=st.floats(1.0, 8.0),
       open_end=st.booleans())
def test_the_rim_band_kernel_is_its_numpy_form(seed, semi_px, ratio, angle, scale, band_px,
                                               open_end) -> None:
    """The fit's band of pixels about the rim, compiled, is _band_numpy's (its distances
    in other products: a pixel taken by one and not the other lies within 1e-9 px of a
    bound), subsampled alike past MAX_BAND_PX; a band open outward (the size scan's)."""
    rng = np.random.default_rng(seed)
    c = np.array([50.0, 40.0]) + rng.uniform(-0.5, 0.5, 2)
    e0 = pf.ellipse_matrix((2.0 * semi_px, 2.0 * semi_px * ratio), math.degrees(angle))
    win = pf.window(np.zeros((100, 110), np.uint8), c, 1.5 * semi_px + 4.0, 3)
    e0_inv = np.linalg.inv(e0)
    s = np.array([scale, scale * rng.uniform(0.9, 1.1)])
    lo, hi = (-band_px, math.inf) if open_end else (-band_px, band_px)
    got = dd._band(win.pix, c, e0_inv, s, lo, hi)
    ref = dd._band_numpy(win.pix, c, e0_inv, s, lo, hi)
    if not np.array_equal(got, ref):
        dist = dd._rim_distance((win.pix - c) @ e0_inv.T, e0_inv, s)[3]
        odd = np.setxor1d(got, ref)
        assert np.all(np.minimum(np.abs(dist[odd] - lo), np.abs(dist[odd] - hi)) < 1e-9)
        assert abs(len(got) - len(ref)) <= len(odd)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), semi_px=st.floats(2.5, 30.0), ratio=st.floats(0.3, 1.0),
       angle=st.floats(0.0, math.pi), n_lines=st.integers(1, 3), noise=st.floats(0.0, 40.0),
       disc_dn=st.floats(60.0, 160.0))
def test_the_off_lines_contrast_kernel_is_its_numpy_form(seed, semi_px, ratio, angle,
                                                         n_lines, noise, disc_dn) -> None:
    """The disc's contrast off its lines, compiled, is _off_lines_contrast_numpy's (an
    order statistic of whole grey levels: the same, the lines' turn read in another
    order), -inf alike where no core pixel is dark enough or too few lie off the lines."""
    from vision import detect_pattern as dp
    rng = np.random.default_rng(seed)
    spec = TargetSpec(line_count=n_lines)
    cfg = PatternConfig()
    ctr, e_mat, win, _, rq = _disc_window(rng, semi_px, ratio, angle, 1.7 * semi_px + 3.0)
    thetas = angle + np.arange(n_lines) * math.pi / n_lines
    hws = np.full(n_lines, max(0.5, 0.15 * semi_px * ratio))
    lines = pf.lines_within(win.pix, rq, 1.0, ctr, thetas, hws, 0.8)
    g = np.where(rq < 1.0, disc_dn + 90.0 * lines, 150.0) + rng.normal(0.0, noise, len(rq))
    win = _painted(win, g)
    got = dp._off_lines_contrast_dn(win, rq, ctr, e_mat, spec, cfg, 150.0)
    ref = dp._off_lines_contrast_numpy(win, rq, ctr, e_mat, spec, cfg, 150.0)
    assert got == ref or got == pytest.approx(ref, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), semi_px=st.floats(3.0, 30.0), ratio=st.floats(0.3, 1.0),
       angle=st.floats(0.0, math.pi), n_lines=st.integers(1, 3), noise=st.floats(0.0, 40.0),
       line_dn=st.floats(0.0, 150.0), off_px=st.floats(-1.0, 1.0))
def test_the_cross_fit_kernel_is_its_numpy_form(seed, semi_px, ratio, angle, n_lines, noise,
                                                line_dn, off_px) -> None:
    """_fit_cross, compiled, is _fit_cross_numpy's: the same verdict (no fit under the
    template's ncc, the fit taken or not), the template's ncc, angles and half-widths,
    the crossing and the lines' model to float noise: discs with 1-3 lines, faint or
    none (the ncc's rejection), the rim's centre off the crossing (the fit's move)."""
    from vision import detect_pattern as dp
    rng = np.random.default_rng(seed)
    spec = TargetSpec(line_count=n_lines)
    cfg = PatternConfig()
    truth, e_mat, win, _, rq = _disc_window(rng, semi_px, ratio, angle, 1.7 * semi_px + 3.0)
    thetas = angle + 0.3 + np.arange(n_lines) * math.pi / n_lines
    hws = np.full(n_lines, max(0.5, 0.15 * semi_px * ratio))
    lines = pf.lines_within(win.pix, rq, 1.0, truth, thetas, hws, 0.8)
    g = np.where(rq < 1.0, 40.0 + line_dn * lines, 150.0) + rng.normal(0.0, noise, len(rq))
    win = _painted(win, g)
    ctr = truth + off_px * 0.2 * semi_px * ratio
    rim = dp.RimFit(ctr, e_mat, 2.0 * semi_px, 2.0 * semi_px * ratio, math.degrees(angle),
                    1.0, 0.0)
    q, rq = pf.q_coords(win.pix, ctr, e_mat)
    blur = pf.blur(cfg)
    got = dp._fit_cross(win, q, rq, rim, spec, cfg, blur)
    want = dp._fit_cross_numpy(win, q, rq, rim, spec, cfg, blur)
    assert isinstance(got, str) == isinstance(want, str)
    if isinstance(want, str):
        assert got == want
        return
    assert got.method == want.method
    assert got.ncc_template == pytest.approx(want.ncc_template, abs=1e-9)
    np.testing.assert_allclose(got.center_px, want.center_px, rtol=0.0, atol=1e-7)
    np.testing.assert_allclose(got.thetas, want.thetas, rtol=0.0, atol=1e-8)
    np.testing.assert_allclose(got.half_widths, want.half_widths, rtol=1e-12)
    np.testing.assert_allclose(got.lines, want.lines, rtol=0.0, atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), semi_px=st.floats(3.0, 30.0), ratio=st.floats(0.3, 1.0),
       angle=st.floats(0.0, math.pi), n_lines=st.integers(1, 3), noise=st.floats(0.0, 40.0),
       offset_px=st.floats(0.0, 3.0), background=st.sampled_from([160.0, 45.0, 40.0]))
def test_the_cross_check_shares_kernel_is_its_numpy_form(seed, semi_px, ratio, angle, n_lines,
                                                         noise, offset_px,
                                                         background) -> None:
    """`_cross_check_values` compiled whole (the sectors' bounds and the outer arms' and
    sectors' fits from their normal equations) reads `_cross_check_values_numpy`'s
    values (the four tests' numpy forms): the arms' share to the bit (sums of whole grey
    levels), the two fits and the wide lines' correlation to 1e-9 (sums in another order;
    LAPACK's SVD and solve called from numba, the bounds' inverse in closed form), on a
    dark disc with bright lines, noise, lines off its centre, and a
    background as dark as the disc (the fits' ill-conditioned and singular cases)."""
    from vision import detect_pattern as dp
    win, q, rq, rim, lv, cross, spec, cfg = _cross_checks_scene(
        seed, semi_px, ratio, angle, n_lines, noise, offset_px, background)
    got = dp._cross_check_values(win, q, rq, rim, lv, cross, spec, cfg)
    want = dp._cross_check_values_numpy(win, q, rq, rim, lv, cross, spec, cfg)
    assert got[0] == want[0]
    assert got[1:] == pytest.approx(want[1:], rel=1e-9, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(0, 80), amp=st.floats(0.0, 0.2),
       noise=st.floats(0.0, 0.05), spread=st.sampled_from([2.0 * math.pi, 1.0, 0.0]),
       k=st.integers(1, 4))
def test_the_rim_harmonic_kernel_is_its_numpy_form(seed, n, amp, noise, spread, k) -> None:
    """The rim radius's k-th harmonic compiled (its 3 x 3 normal equations by their
    adjugate) reads `_harmonic_numpy`'s amplitude and standard error to 1e-9, and gives
    up where it does, (0, inf): under 8 points, or the points all at one angle (a
    singular fit)."""
    from vision import detect_pattern as dp
    rng = np.random.default_rng(seed)
    phi = rng.uniform(-0.5 * spread, 0.5 * spread, n)
    r = amp * np.cos(k * (phi - 0.3)) + noise * rng.standard_normal(n)
    got, want = dp._harmonic(phi, r, k), dp._harmonic_numpy(phi, r, k)
    if want[1] == math.inf:
        assert got == (0.0, math.inf)
    else:
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(6, 400), s0=st.floats(0.5, 1.6),
       s1=st.floats(0.5, 1.6), sigma=st.floats(0.05, 4.0), turn=st.floats(0.0, math.pi),
       gamma=st.sampled_from([1.0, 2.2]))
def test_the_diameter_fits_tail_is_its_numpy_form(seed, n, s0, s1, sigma, turn, gamma) -> None:
    """The diameter fit's result from its last round in plain floats (`_diameter_fit`) is
    `_diameter_fit_numpy`'s to the bit: axes, their covariance, E, the levels and the
    verdict off the scale and blur limits (scales and blurs drawn across them) or on a
    singular Jacobian."""
    rng = np.random.default_rng(seed)
    theta = np.array([30.0, 20.0, s0, s1, sigma]) + rng.normal(0.0, 0.01, 5)
    jac = rng.normal(0.0, 1.0, (n, 5))
    if seed % 7 == 0:
        jac[:, 3] = 0.0  # (singular)
    r = rng.normal(0.0, 2.0, n)
    x = np.array([rng.uniform(0.5, 1.5), rng.uniform(-0.1, 0.4), rng.uniform(0.0, 1.0)])
    sv = np.sort(rng.uniform(2.0, 40.0, 2))[::-1]
    u = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    e0 = u * sv
    bg = rng.uniform(0.0, 1.0, int(rng.integers(1, 50)))
    fitted = (theta, r, jac, x, float(r @ r))
    got = dd._diameter_fit(fitted, bg, sv, e0, gamma)
    want = dd._diameter_fit_numpy(fitted, bg, sv, e0, gamma)
    assert (got is None) == (want is None)
    if want is not None:
        for name in ("center_px", "e_mat", "major_px", "minor_px", "blur_sigma_px",
                     "axes_cov_px2", "residual_dn", "contrast_dn", "pixels"):
            assert np.array_equal(getattr(got, name), getattr(want, name)), name


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 100_000), a0=st.floats(2.0, 20.0), h=st.integers(6, 70),
       w=st.integers(6, 70), fx=st.floats(-0.2, 1.2), fy=st.floats(-0.2, 1.2),
       gamma=st.sampled_from([1.0, 1.7, 2.2]), horizon=st.booleans())
def test_the_small_models_pixels_kernel_is_its_numpy_form(seed, a0, h, w, fx, fy, gamma,
                                                          horizon) -> None:
    """The small model's pixels, grey levels, linear light, rings and row background,
    compiled (detect_kernels.small_model_pixels), are `_model_pixels_numpy`'s to the bit,
    on noise with and without a horizon, in images smaller than the model's window and
    about centres off the image (windows cut by its edges, rings too small, row rings
    empty: the numpy form's verdict, an error, the same)."""
    from vision import detect_small as sp

    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (h, w)).astype(np.uint8)
    if horizon:
        img[: h // 3] = np.clip(img[: h // 3].astype(int) // 4 + 180, 0, 255)
    ctr = np.array([fx * w, fy * h]) + rng.uniform(-0.5, 0.5, 2)
    cfg = PatternConfig(camera_gamma=gamma)
    reach = sp._SMALL_REACH_Q * a0 + sp._SMALL_REACH_PAD_PX
    win = pf.window(img, ctr, reach, 5)
    if win is None:
        return
    try:
        want = sp._model_pixels_numpy(win, ctr, a0, reach, cfg)
    except ValueError:
        with pytest.raises(ValueError):
            sp._SmallModel(win, ctr, a0, reach, cfg)
        return
    m = sp._SmallModel(win, ctr, a0, reach, cfg)
    for name, ref in zip(("pix", "g", "lin", "ring", "support"), want[:5], strict=True):
        assert np.array_equal(getattr(m, name), ref), name
        assert getattr(m, name).dtype == ref.dtype, name
    assert hasattr(m, "bg") == (want[5] is not None)
    if want[5] is not None:
        assert np.array_equal(m.bg, want[5])


@settings(max_examples=300, deadline=None)
@given(a0=st.floats(0.5, 80.0), scale=st.floats(0.3, 2.0),
       ratio=st.one_of(st.sampled_from([1.0, 0.85, 0.65, 0.45, 0.3]), st.floats(0.05, 1.5)),
       angle=st.one_of(st.sampled_from([0.0, 0.25 * math.pi, 0.5 * math.pi, 0.75 * math.pi]),
                       st.floats(-7.0, 7.0)))
def test_the_small_models_shape_ellipse_is_its_numpy_form(a0, scale, ratio, angle) -> None:
    """A small-model shape's ellipse E (detect_small._SmallModel.ellipse, in plain floats) is
    its numpy form's to the bit, signed zeros too: the small path's and the lines-end look's
    shapes (sizes, axis ratios, the four angles) and any other."""
    from vision import detect_small as sp

    m = object.__new__(sp._SmallModel)
    m.a0 = a0
    got, want = m.ellipse((scale, ratio, angle)), m.ellipse_numpy((scale, ratio, angle))
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.signbit(got), np.signbit(want))
    assert got.dtype == want.dtype and got.shape == want.shape


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n_cand=st.integers(1, 60), diagonal=st.booleans())
def test_the_first_look_maps_kernel_is_numpys_offsets_and_maps(seed, n_cand, diagonal) -> None:
    """The first look's sample offsets and remap maps, compiled (detect_kernels.
    first_look_maps), are numpy's two products, sum and float32 rounding, to the bit: any
    ellipse, the crossing-led search's diagonal ones too, centres in and off the image."""
    from vision import detect_pattern as dp

    rng = np.random.default_rng(seed)
    centers = rng.uniform(-50.0, 1300.0, (n_cand, 2))
    e_mats = rng.normal(0.0, 25.0, (n_cand, 2, 2))
    if diagonal:
        e_mats[:, 0, 0] = e_mats[:, 1, 1] = 0.0
    q = dp._FIRST_LOOK_Q
    dx = e_mats[:, 0, 0:1] * q[None, :, 0] + e_mats[:, 0, 1:2] * q[None, :, 1]
    dy = e_mats[:, 1, 0:1] * q[None, :, 0] + e_mats[:, 1, 1:2] * q[None, :, 1]
    want = (dx, dy, (centers[:, 0:1] + dx).astype(np.float32),
            (centers[:, 1:2] + dy).astype(np.float32))
    for got, ref in zip(kn.first_look_maps(centers, e_mats, q), want, strict=True):
        assert got.dtype == ref.dtype
        np.testing.assert_array_equal(got, ref)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n_pts=st.integers(1, 12), ratio=st.sampled_from([1.0,
       0.45, 0.65]), radius_px=st.floats(2.0, 12.0), flat=st.booleans())
def test_the_refined_points_kernel_is_its_numpy_form(seed, n_pts, ratio, radius_px,
                                                     flat) -> None:
    """The crossing candidates' sub-pixel refinement, compiled (vision.detect_candidates.
    _refined: detect_kernels.refined_points), moves each point as `_refined_numpy` does,
    to the bit: about bright crosses, on noise, and on flat patches (no peak: not moved)."""
    from vision import detect_candidates as dc

    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(24, 90)), int(rng.integers(24, 120))
    img = np.full((h, w), 90, np.uint8) if flat else \
        np.clip(rng.normal(120.0, 40.0, (h, w)), 0, 255).astype(np.uint8)
    cv2.line(img, (0, 0), (w - 1, h - 1), 250, 2)
    cv2.line(img, (0, h - 1), (w - 1, 0), 250, 2)
    pts = rng.uniform(0.0, 1.0, (n_pts, 2)) * (w, h)
    pts[0] = (0.5 * (w - 1), 0.5 * (h - 1))  # (the lines' crossing)
    got = dc._refined(img, pts, radius_px, ratio, 4)
    np.testing.assert_array_equal(got, dc._refined_numpy(img, pts, radius_px, ratio, 4))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(1, 12), semi_px=st.floats(1.0, 40.0),
       disc_dn=st.floats(40.0, 200.0), line_dn=st.floats(0.0, 255.0),
       noise=st.floats(0.0, 40.0))
def test_the_levels_verdicts_kernel_is_the_verifications_levels(seed, n, semi_px, disc_dn,
                                                                line_dn, noise) -> None:
    """The crossing-led search's levels pre-test (vision.detect_pattern._levels_verdicts,
    compiled: the ring's bounding box only) gives each start the verdict the region
    verification's first levels give it through its whole window (`_levels`: "outside the
    image", "too few pixels", the contrast to its value, "no bright lines"), or None where
    they pass: starts of any size, shape and place, the image's edges and beyond, on dark
    discs with bright lines, dim ones or none, and on noise."""
    from vision import detect_pattern as dp

    rng = np.random.default_rng(seed)
    cfg = PatternConfig()
    h, w = int(rng.integers(40, 160)), int(rng.integers(40, 200))
    img = np.clip(rng.normal(150.0, noise, (h, w)), 0, 255).astype(np.uint8)
    cx, cy = rng.uniform(0.0, w), rng.uniform(0.0, h)
    cv2.ellipse(img, (int(cx), int(cy)), (int(semi_px), int(semi_px * 0.6)), 0.0, 0.0, 360.0,
                int(disc_dn), -1)
    cv2.line(img, (int(cx - semi_px), int(cy)), (int(cx + semi_px), int(cy)), int(line_dn), 2)
    regions = []
    for _ in range(n):
        a, b = semi_px * rng.uniform(0.5, 1.5), semi_px * rng.uniform(0.3, 1.5)
        ang = rng.uniform(0.0, math.pi)
        rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        cov = rot @ np.diag([0.25 * a * a, 0.25 * b * b]) @ rot.T
        c = np.array([cx, cy]) + rng.normal(0.0, 0.3 * semi_px, 2) if rng.random() < 0.7 \
            else rng.uniform(-0.2, 1.2, 2) * (w, h)
        regions.append(rg.Region(c, cov, (0, 0, 0, 0), 0.0))
    got = dp._levels_verdicts(img, regions, SPEC, cfg)
    for r, verdict in zip(regions, got, strict=True):
        e_mat, major_px = pf.ellipse_frame(r.cov)[:2]
        win = pf.window(img, r.center, 0.5 * dp._REACH_Q * major_px + dp._REACH_PAD_PX, 3)
        if win is None:
            assert verdict == "outside the image"
            continue
        lv = dp._levels(win, pf.q_coords(win.pix, r.center, e_mat)[1], r.center, e_mat, SPEC,
                        cfg)
        assert verdict == (lv if isinstance(lv, str) else None)


@settings(max_examples=200, deadline=None)
@given(semi_a=st.floats(0.25, 400.0), ratio=st.one_of(
    st.sampled_from([1.0, 0.65, 0.45, 0.325, 0.3]), st.floats(0.05, 1.0)))
def test_a_crossing_starts_region_frame_is_its_ellipse_to_the_bit(semi_a, ratio) -> None:
    """The crossing-led search's levels pre-test reads its starts' ellipses as they are
    (vision.detect_pattern._levels_verdicts_at): a start's region's ellipse frame (the
    eigen-decomposition the region verification makes of it) is E = [[0, B], [A, 0]] and
    the full axes 2A, 2B, to the bit, round (A = B) and narrow."""
    from vision import detect_pattern as dp

    semi_b = semi_a * ratio
    e_mat, major_px, minor_px, angle_deg = pf.ellipse_frame(
        dp._start_region(np.array([3.0, 4.0]), semi_a, semi_b).cov)
    want = np.array([[0.0, semi_b], [semi_a, 0.0]])
    np.testing.assert_array_equal(e_mat, want)
    assert not np.signbit(e_mat).any()
    assert (major_px, minor_px, angle_deg) == (2.0 * semi_a, 2.0 * semi_b, 90.0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), h=st.integers(2, 40), w=st.integers(1, 90),
       crop=st.booleans())
def test_the_halved_rows_kernel_is_cv2s_weighted_sum(seed, h, w, crop) -> None:
    """Each pair of rows' mean, compiled (detect_kernels.halved_rows), is cv2.addWeighted's
    (0.5 each, rounded half to even) to the bit, odd heights' last row left out, on whole
    images and on crops (not contiguous), every pair of grey levels among them."""
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (h, w + 3 * crop)).astype(np.uint8)
    img[: min(h, 2), : min(w, 2)] = 255  # (the brightest pair: its sum's carry)
    img = img[:, :w]
    n = h // 2 * 2
    want = cv2.addWeighted(img[0:n:2], 0.5, img[1:n:2], 0.5, 0.0)
    np.testing.assert_array_equal(kn.halved_rows(img), want)
    levels = np.arange(256, dtype=np.uint8)
    pairs = np.stack((np.repeat(levels, 256), np.tile(levels, 256)))  # every pair of levels
    np.testing.assert_array_equal(kn.halved_rows(pairs),
                                  cv2.addWeighted(pairs[0:1], 0.5, pairs[1:2], 0.5, 0.0))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 100_000), semi_px=st.floats(1.5, 60.0), ratio=st.floats(0.2, 1.0),
       angle=st.floats(0.0, math.pi), scale=st.floats(0.5, 1.5), band_px=st.floats(0.5, 12.0),
       open_end=st.booleans(), shift_px=st.floats(-30.0, 30.0), max_px=st.sampled_from([50, 300]))
def test_the_rim_bands_grid_kernel_is_rim_band_over_the_grid(seed, semi_px, ratio, angle,
                                                             scale, band_px, open_end,
                                                             shift_px, max_px) -> None:
    """rim_band_grid's indices over a window's grid are rim_band's over its pixels, exactly
    (the rows' spans leave out only pixels its pre-test refuses): windows cut by the
    image's edge, centres off the window, bands open outward and ones as wide as the disc."""
    rng = np.random.default_rng(seed)
    c = np.array([55.0 + shift_px, 45.0]) + rng.uniform(-0.5, 0.5, 2)
    e0 = pf.ellipse_matrix((2.0 * semi_px, 2.0 * semi_px * ratio), math.degrees(angle))
    win = pf.window(np.zeros((90, 110), np.uint8), np.array([55.0, 45.0]),
                    1.5 * semi_px + 4.0, 3)
    assert win is not None
    e0_inv = np.linalg.inv(e0)
    s = (scale, scale * rng.uniform(0.9, 1.1))
    lo, hi = (-band_px, math.inf) if open_end else (-band_px, band_px)
    args = (float(c[0]), float(c[1]), float(e0_inv[0, 0]), float(e0_inv[0, 1]),
            float(e0_inv[1, 0]), float(e0_inv[1, 1]), s[0], s[1], lo, hi, max_px)
    ref = kn.rim_band(win.pix, *args)
    got = kn.rim_band_grid(win.x0, win.y0, win.x1 - win.x0, win.y1 - win.y0, *args)
    assert np.array_equal(got, ref)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(1, 400), levels=st.integers(1, 300),
       grey=st.booleans())
def test_the_median_kernel_is_np_median(seed, n, levels, grey) -> None:
    """_median by selection is np.median to the bit, _upper_median np.partition's element
    of rank n // 2: odd and even counts, many ties (grey levels) or none; their input left
    as it was."""
    rng = np.random.default_rng(seed)
    v = rng.integers(0, levels, n).astype(float) if grey else rng.normal(0.3, 1.0, n)
    before = v.copy()
    assert kn._median(v) == np.median(v)
    assert kn._upper_median(v) == np.partition(v, n // 2)[n // 2]
    assert np.array_equal(v, before)


@given(st.floats(-40.0, 40.0, allow_nan=False))
def test_the_erf_kernel_is_math_erf(z: float) -> None:
    """_erf is math.erf to the bit, its +-1 from |z| = _ERF_ONE_Z on too."""
    assert kn._erf(z) == math.erf(z)
    assert kn._erf(z + kn._ERF_ONE_Z) == math.erf(z + kn._ERF_ONE_Z)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 100_000), k=st.integers(1, 12), major=st.floats(0.5, 2000.0),
       ratio=st.sampled_from([1.0, 0.999999, 0.9, 0.5, 0.1, 1e-3, 0.0, -0.2]),
       angle=st.sampled_from([0.0, 0.5 * math.pi, None]))
def test_the_region_frames_kernel_is_its_numpy_form(seed, k, major, ratio, angle) -> None:
    """The regions' ellipse frames, compiled in closed form, are the batched eigh's
    ellipses: degenerate alike (an eigenvalue <= 0: a line, a point or no region; where the
    smaller one is within rounding of 0 either may say so), and E E^T the same to 1e-9 of
    the larger eigenvalue, E's columns orthogonal, the major axis first; round regions,
    axis-aligned ones and any turn."""
    from vision import detect_pattern as dp
    rng = np.random.default_rng(seed)
    turns = rng.uniform(0.0, math.pi, k) if angle is None else np.full(k, angle)
    covs = np.empty((k, 2, 2))
    for i, t in enumerate(turns):
        u = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
        covs[i] = u @ np.diag([major, major * ratio]) @ u.T
        covs[i, 0, 1] = covs[i, 1, 0]  # (exactly symmetric, as a region's moments are)
    ok, e_mats = kn.region_frames(covs)
    ok_ref, e_ref = dp._region_frames_numpy(covs)
    lam = np.linalg.eigvalsh(covs)
    clear = np.abs(lam[:, 0]) > 1e-9 * np.abs(lam[:, 1])
    np.testing.assert_array_equal(ok[clear], ok_ref[clear])
    assert not np.any(e_mats[~ok])
    for e, e_r, l1 in zip(e_mats[ok & ok_ref], e_ref[ok & ok_ref], lam[ok & ok_ref, 1],
                          strict=True):
        np.testing.assert_allclose(e @ e.T, e_r @ e_r.T, rtol=0.0, atol=1e-9 * 4.0 * l1)
        assert abs(e[:, 0] @ e[:, 1]) <= 1e-9 * 4.0 * l1
        assert np.hypot(*e[:, 0]) >= np.hypot(*e[:, 1])


def _side_by_angle(q0: float, q1: float, n_sides: int) -> int:
    """kn._side_of's formula: the side by q's angle (math.atan2, libm's as numba's)."""
    return min(int((math.atan2(q1, q0) + math.pi) / (2.0 * math.pi) * n_sides), n_sides - 1)


@settings(max_examples=300, deadline=None)
@given(turn=st.floats(-4.0, 4.0), radius=st.floats(1e-6, 1e3),
       bound=st.integers(-4, 4), off=st.sampled_from([0.0, 1e-15, -1e-15, 1e-11, -1e-11,
                                                      1e-9, -1e-9, 1e-6, -1e-6, None]),
       n_sides=st.sampled_from([8, 8, 8, 6, 12]))
def test_the_side_of_kernel_is_the_angle_formula(turn, radius, bound, off, n_sides) -> None:
    """_side_of's eight sides by comparisons are the atan2 formula's to the side: any
    angle, and angles on a side's bound (the axes, the diagonals) or a hair either side of
    it (within _OCTANT_MARGIN, where atan2 decides, and just past it); other side counts
    by the formula itself."""
    t = turn if off is None else bound * 0.25 * math.pi + off
    q0, q1 = radius * math.cos(t), radius * math.sin(t)
    assert kn._side_of(q0, q1, n_sides) == _side_by_angle(q0, q1, n_sides)


def test_the_side_of_kernel_on_the_sides_bounds_is_the_angle_formula() -> None:
    """On the bounds themselves (|q0| = |q1|, a coordinate 0 or -0, q = 0), next to them
    by one ulp, and at q's largest and smallest values: the formula's side."""
    pts = [(0.0, 0.0), (-0.0, 0.0), (0.0, -0.0), (-0.0, -0.0)]
    for a in (1.0, 3.7, 1e-300, 1e300, 5e-324):
        for s0 in (1.0, -1.0):
            for s1 in (1.0, -1.0):
                b = np.nextafter(a, np.inf)
                pts += [(s0 * a, s1 * a), (s0 * a, s1 * b), (s0 * b, s1 * a), (s0 * a, 0.0),
                        (s0 * a, -0.0), (0.0, s1 * a), (-0.0, s1 * a)]
    for q0, q1 in pts:
        assert kn._side_of(q0, q1, 8) == _side_by_angle(q0, q1, 8), (q0, q1)


@settings(max_examples=60, deadline=None)
@given(n_lines=st.integers(1, 3), seed=st.integers(0, 100_000), sigma=st.floats(0.3, 2.5),
       reach_q=st.sampled_from([1.0, 0.6]))
def test_the_cross_fits_bars_are_its_lines_model(n_lines, seed, sigma, reach_q) -> None:
    """The cross fit's lines with each line's bar kept: the lines' brightness is
    `_lines_at`'s (lines_brightness's) to the bit, each bar is that line's alone
    (detect_fit.lines_within of one line) and 0 past the reach, and 1 - prod(1 - bar) is
    the lines' brightness."""
    rng = np.random.default_rng(seed)
    pix = rng.uniform(-20.0, 20.0, (400, 2))
    rq = rng.uniform(0.0, 1.4, 400)
    c = rng.uniform(-2.0, 2.0, 2)
    thetas = rng.uniform(0.0, math.pi, n_lines)
    hws = rng.uniform(0.3, 3.0, n_lines)
    lines, bars = kn._lines_and_bars_at(pix, rq, reach_q, c[0], c[1], thetas, hws, sigma)
    assert np.array_equal(lines, kn._lines_at(pix, rq, reach_q, c[0], c[1], thetas, hws,
                                              sigma))
    inside = rq <= reach_q
    assert np.array_equal(lines[inside], kn.lines_brightness(pix[inside], c[0], c[1], thetas,
                                                             hws, sigma))
    assert bars.shape == (400, n_lines) and not np.any(bars[~inside])
    for b in range(n_lines):
        one = pf.lines_within(pix, rq, reach_q, c, thetas[b:b + 1], hws[b:b + 1], sigma)
        np.testing.assert_allclose(bars[:, b], one, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(1.0 - np.prod(1.0 - bars, axis=1), lines, rtol=0.0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), semi_px=st.floats(3.0, 30.0), ratio=st.floats(0.3, 1.0),
       angle=st.floats(0.0, math.pi), n_lines=st.integers(1, 3), noise=st.floats(0.0, 40.0),
       offset_px=st.floats(0.0, 3.0), background=st.sampled_from([160.0, 45.0]))
def test_the_cross_checks_read_from_the_cross_fits_bars_are_the_same(
        seed, semi_px, ratio, angle, n_lines, noise, offset_px, background) -> None:
    """The cross checks' four values with the lines' bars the compiled cross fit kept are,
    to the bit, those with the bars computed in the checks' own pass (a cross fitted on
    the kernels' scene: the fit taken, with bars, or not, without)."""
    from dataclasses import replace

    from vision import detect_pattern as dp
    win, q, rq, rim, lv, _, spec, cfg = _cross_checks_scene(
        seed, semi_px, ratio, angle, n_lines, noise, offset_px, background)
    cross = dp._fit_cross(win, q, rq, rim, spec, cfg, pf.blur(cfg))
    if isinstance(cross, str):
        return
    assert cross.bars is not None
    assert cross.bars.shape == ((len(rq), n_lines) if cross.method == "lines" else (0, n_lines))
    got = dp._cross_check_values(win, q, rq, rim, lv, cross, spec, cfg)
    assert got == dp._cross_check_values(win, q, rq, rim, lv, replace(cross, bars=None), spec,
                                         cfg)
