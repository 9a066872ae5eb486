"""vision/detect_kernels (tracking's part): each kernel against a numpy formulation of the
same computation (the numpy code the kernels replaced, sampling by scipy's bilinear
interpolation), on rendered targets and on random inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import map_coordinates
from scipy.special import erf

from tests.vision.test_detect import CAM
from vision import detect_track as dt
from vision.detect import DetectConfig, detect
from vision.detect_fit import LINE_BAND_PAD_PX, LINE_BAND_SIGMAS, blur
from vision.detect_kernels import (
    bilinear,
    erf_of,
    track_gn_crossing,
    track_line_fit,
    track_pre_centre,
    track_read_rim,
)
from vision.render import SceneOptions, facing_target, render_scene
from vision.target import TargetSpec

CFG = DetectConfig().pattern
SPEC = TargetSpec()
SIGMA_PX = blur(CFG).sigma_px


def _sample(gray: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Exact bilinear samples, the border replicated (scipy's order-1 spline)."""
    return map_coordinates(gray.astype(np.float64), [np.ravel(y), np.ravel(x)], order=1,
                           mode="nearest").reshape(np.shape(x))


@pytest.fixture(scope="module")
def scene():
    """A rendered target at 20 m, rolled, in noise, and its full verification's answer."""
    rng = np.random.default_rng(5)
    pose, placement = facing_target(20.0, 0.0, lateral_m=0.4, roll_deg=27.0, center_up_m=0.7)
    frame = render_scene(CAM, pose, placement, SceneOptions(noise_sigma_dn=3.0,
                                                            blur_sigma_px=0.6), rng)
    det = detect(frame.image).best
    assert det is not None
    return frame.image, det


@settings(max_examples=200, deadline=None)
@given(st.floats(-5.0, 45.0), st.floats(-5.0, 35.0), st.integers(0, 2**31))
def test_bilinear_is_scipy_s_order_1_interpolation(x: float, y: float, seed: int) -> None:
    gray = np.random.default_rng(seed).integers(0, 256, (30, 40), dtype=np.uint8)
    assert bilinear(gray, x, y) == pytest.approx(_sample(gray, np.array(x), np.array(y)),
                                                 abs=1e-9)


def test_erf_of_is_erf_to_its_stated_error() -> None:
    z = np.linspace(-8.0, 8.0, 20001)
    got = np.array([erf_of(v, math.exp(-v * v)) for v in z])
    err = np.abs(got - erf(z))
    assert err.max() < 1.5e-7
    assert err.max() > 1e-9  # (an approximation: were it exact, this test would say so)


def _numpy_pre_centre(gray, c0, thetas, semi_minor):
    """detect_track._pre_centre as numpy (before the kernel)."""
    along, across = np.array(dt.ARM_ALONG_Q), np.array(dt.ARM_ACROSS_Q)
    new_thetas, rows, rhs = [], [], []
    for th in thetas:
        u, n = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
        pts = c0[:, None, None] + semi_minor * (u[:, None, None] * along[None, :, None]
                                                + n[:, None, None] * across[None, None, :])
        prof = _sample(gray, pts[0], pts[1])
        level = 0.5 * (prof.max(axis=1) + prof.mean(axis=1))
        w = np.maximum(prof - level[:, None], 0.0)
        assert w.sum(axis=1).min() > 0
        off = (w @ across) / w.sum(axis=1) * semi_minor
        a_pos = semi_minor * along
        th_new = th + math.atan(float(a_pos @ off) / float(a_pos @ a_pos))
        n_new = np.array([-math.sin(th_new), math.cos(th_new)])
        rows.append(n_new)
        rhs.append(float(n_new @ (c0 + off.mean() * n)))
        new_thetas.append(th_new)
    return np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0], new_thetas


@settings(max_examples=25, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.08, 0.08))
def test_pre_centre_kernel_is_its_numpy_form(scene, dx_q: float, dy_q: float, dth: float
                                             ) -> None:
    gray, det = scene
    anchor = dt.anchor(gray, det, SPEC, CFG)
    semi_minor = 0.5 * det.axes_px[1]
    c0 = det.center_px + semi_minor * np.array([dx_q, dy_q])
    thetas = np.array(anchor.line_angles_rad) + dth
    ok, x, y, th = track_pre_centre(gray, float(c0[0]), float(c0[1]), thetas, semi_minor,
                                    np.array(dt.ARM_ALONG_Q), np.array(dt.ARM_ACROSS_Q))
    assert ok
    ref_c, ref_th = _numpy_pre_centre(gray, c0, thetas, semi_minor)
    np.testing.assert_allclose([x, y], ref_c, atol=1e-9)
    np.testing.assert_allclose(th, ref_th, atol=1e-12)


def _numpy_fit_crossing(px, py, g, c0, thetas, hws, sigma_px, iterations):
    """detect_track._fit_crossing as numpy (before the kernel; scipy's erf, a float64
    Jacobian, no early stop): the centre, angles, beta and model."""
    k = 1.0 / (math.sqrt(2.0) * sigma_px)
    c_slope = k / math.sqrt(math.pi)
    n = len(thetas)
    g_c = g - g.mean()
    x = np.array([c0[0], c0[1], *thetas], dtype=np.float64)
    hwk = np.asarray(hws)[:, None] * k
    for _ in range(iterations):
        sn, cs = np.sin(x[2:]), np.cos(x[2:])
        dist = k * (cs[:, None] * (py - x[1]) - sn[:, None] * (px - x[0]))
        along = cs[:, None] * (px - x[0]) + sn[:, None] * (py - x[1])
        z1, z2 = hwk - dist, hwk + dist
        keep = 1.0 - 0.5 * (erf(z1) + erf(z2))
        miss = np.prod(keep, axis=0)
        m_c = miss.mean() - miss
        beta = float(m_c @ g_c) / float(m_c @ m_c)
        slope = np.exp(-z2 * z2) - np.exp(-z1 * z1)
        dm = np.stack([slope[i] * np.prod(np.delete(keep, i, axis=0), axis=0)
                       for i in range(n)])
        jac = np.concatenate(((sn[:, None] * dm).sum(0)[None], (-cs[:, None] * dm).sum(0)[None],
                              -dm * along))
        jac -= jac.mean(axis=1)[:, None]
        step = np.linalg.solve(jac @ jac.T, jac @ (g_c - beta * m_c))
        x = x + step / (beta * c_slope)
    return x[:2], x[2:], beta, 1.0 - miss


def _core_near(gray, det, anchor):
    """The pixels near the lines in the detection's core (as detect_track takes them)."""
    frame = dt._Frame.of(det.axes_px, det.angle_deg)
    hw_q = 0.5 * SPEC.line_width_m / SPEC.radius_m
    hws = [frame.half_width_px(frame.q_angle(t), hw_q) for t in anchor.line_angles_rad]
    ys, xs = np.mgrid[0:gray.shape[0], 0:gray.shape[1]].astype(np.float64)
    ia, ib, ic, id_ = frame.inv
    dx, dy = xs - det.ellipse_center_px[0], ys - det.ellipse_center_px[1]
    core = (ia * dx + ib * dy) ** 2 + (ic * dx + id_ * dy) ** 2 < 0.85 ** 2
    near = np.zeros_like(core)
    for t, hw in zip(anchor.line_angles_rad, hws, strict=True):
        d = math.cos(t) * (ys - det.center_px[1]) - math.sin(t) * (xs - det.center_px[0])
        near |= np.abs(d) <= max(1.0, hw + LINE_BAND_SIGMAS * SIGMA_PX + LINE_BAND_PAD_PX)
    sel = core & near
    return xs[sel], ys[sel], gray[sel].astype(np.float64), hws, frame, core


@settings(max_examples=10, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-0.02, 0.02))
def test_crossing_fit_kernel_reaches_the_numpy_fit_s_fixed_point(scene, dx: float, dy: float,
                                                                 dth: float) -> None:
    gray, det = scene
    anchor = dt.anchor(gray, det, SPEC, CFG)
    px, py, g, hws, _, _ = _core_near(gray, det, anchor)
    c0 = det.center_px + np.array([dx, dy])
    thetas = np.array(anchor.line_angles_rad) + dth
    model = np.empty(len(g))
    ok, x, y, th, beta = track_gn_crossing(px, py, g, float(c0[0]), float(c0[1]), thetas,
                                           np.array(hws), SIGMA_PX, 12, 0.0, model)
    assert ok
    ref_c, ref_th, ref_beta, ref_model = _numpy_fit_crossing(px, py, g, c0, thetas, hws,
                                                             SIGMA_PX, 12)
    # the kernel's erf is erf_of (1.5e-7): the fixed points agree to far under 1e-4 px
    np.testing.assert_allclose([x, y], ref_c, atol=1e-4)
    np.testing.assert_allclose(th, ref_th, atol=1e-5)
    assert beta == pytest.approx(ref_beta, rel=1e-5)
    np.testing.assert_allclose(model, ref_model, atol=1e-5)
    # and the crossing is the full verification's, to its noise
    assert math.hypot(x - det.center_px[0], y - det.center_px[1]) < 0.1


def _line_fit_inputs(scene):
    """The scene's frame, detection and the line fit's inputs as detect_track gives them."""
    gray, det = scene
    anchor = dt.anchor(gray, det, SPEC, CFG)
    px, py, g, hws, frame, core = _core_near(gray, det, anchor)
    ex, ey = frame.extent_px(0.85)
    return gray, det, np.array(anchor.line_angles_rad), px, py, g, hws, frame, core, ex, ey


def test_line_fit_kernel_takes_the_core_and_correlates_over_it(scene) -> None:
    gray, det, thetas, px, py, g, hws, frame, core, ex, ey = _line_fit_inputs(scene)
    status, x, y, th, beta, ncc = track_line_fit(
        gray, float(det.ellipse_center_px[0]), float(det.ellipse_center_px[1]),
        np.array(frame.inv), ex, ey, 0.85, 10**6, float(det.center_px[0]),
        float(det.center_px[1]), thetas, np.array(hws),
        LINE_BAND_SIGMAS * SIGMA_PX + LINE_BAND_PAD_PX, SIGMA_PX, 12, 10**6, 1, 12, 0.0)
    assert status == 0
    ref_c, _, ref_beta, ref_model = _numpy_fit_crossing(px, py, g, det.center_px, thetas, hws,
                                                        SIGMA_PX, 12)
    np.testing.assert_allclose([x, y], ref_c, atol=1e-4)
    # eq. 4.7 over the whole core, the model nil off the lines' bands
    g_core = gray[core].astype(np.float64)
    m_core = np.zeros(len(g_core))
    ys, xs = np.nonzero(core)
    sel = np.isin(ys * gray.shape[1] + xs, (py * gray.shape[1] + px).astype(int))
    m_core[sel] = ref_model
    ref_ncc = np.corrcoef(g_core, m_core)[0, 1]
    assert ncc == pytest.approx(ref_ncc, abs=1e-5)
    assert ncc > CFG.ncc_cross_min
    # off the image's edge it says so
    status = track_line_fit(gray, 3.0, 3.0, np.array(frame.inv), ex, ey, 0.85, 10**6, 3.0,
                            3.0, thetas, np.array(hws), 2.0, SIGMA_PX, 12, 700, 1, 4, 0.3)[0]
    assert status != 0


def test_line_fit_kernel_subsamples_the_core_regularly(scene) -> None:
    # a core over max_px pixels: every ceil(n / max_px)-th in raster order, then the near
    # ones (a 1280 x 960 frame's 100 px disc); and the coarse first step on fewer still
    gray, det, thetas, _, _, _, hws, frame, core, ex, ey = _line_fit_inputs(scene)
    pad = LINE_BAND_SIGMAS * SIGMA_PX + LINE_BAND_PAD_PX
    ys, xs = np.nonzero(core)  # (raster order)
    max_px = len(xs) // 3 + 1
    step = -(-len(xs) // max_px)
    xs, ys = xs[::step].astype(np.float64), ys[::step].astype(np.float64)
    near = np.zeros(len(xs), bool)
    for t, hw in zip(thetas, hws, strict=True):
        d = math.cos(t) * (ys - det.center_px[1]) - math.sin(t) * (xs - det.center_px[0])
        near |= np.abs(d) <= max(1.0, hw + pad)
    g = gray[ys.astype(int), xs.astype(int)].astype(np.float64)
    ref_c, _, _, ref_model = _numpy_fit_crossing(xs[near], ys[near], g[near], det.center_px,
                                                 thetas, hws, SIGMA_PX, 12)
    status, x, y, _, _, ncc = track_line_fit(
        gray, float(det.ellipse_center_px[0]), float(det.ellipse_center_px[1]),
        np.array(frame.inv), ex, ey, 0.85, max_px, float(det.center_px[0]),
        float(det.center_px[1]), thetas, np.array(hws), pad, SIGMA_PX, 12, 50, 1, 12, 0.0)
    assert status == 0
    np.testing.assert_allclose([x, y], ref_c, atol=1e-4)
    m = np.zeros(len(g))
    m[near] = ref_model
    assert ncc == pytest.approx(np.corrcoef(g, m)[0, 1], abs=1e-5)


def _numpy_read_rim(gray, center, frame, line_dirs_q, clear_q, gamma):
    """detect_track.read_rim as numpy (before the kernel): a tuple of the _Rim's fields,
    or None."""
    t_all = np.linspace(0.0, 2.0 * math.pi, dt.RIM_RAYS, endpoint=False)
    half_rad = math.asin(min(1.0, clear_q / dt.INSIDE_Q[0]))
    # a ray is clear when further than half_rad from every line, either way along it
    dist = [np.abs((t_all[:, None] - np.array(line_dirs_q)[None, :] + math.pi / 2)
                   % math.pi - math.pi / 2)]
    kept = np.all(dist[0] > half_rad, axis=1) if line_dirs_q else np.ones(len(t_all),
                                                                                   bool)
    t = t_all[kept]
    if len(t) < 8:
        return None
    a, b, c, d = frame.e
    s = np.array(dt.INSIDE_Q + dt.OUTSIDE_Q + dt.RIM_Q)

    def rays(angles):
        dx, dy = a * np.cos(angles) + b * np.sin(angles), c * np.cos(angles) + d * np.sin(angles)
        return _sample(gray, center[0] + dx[:, None] * s, center[1] + dy[:, None] * s), dx, dy

    prof, dx, dy = rays(t)
    arm_excess = 0.0
    if line_dirs_q:
        arms = np.array([bb + k * math.pi + side for bb in line_dirs_q for k in (0, 1)
                         for side in (0.0, dt.ARM_SIDE_RAD, -dt.ARM_SIDE_RAD)])
        arm = rays(arms)[0][:, s >= dt.ARM_MIN_Q]
        sums = arm.sum(axis=1)
        arm_excess = np.median(sums[0::3] - 0.5 * (sums[1::3] + sums[2::3])) / arm.shape[1]
    n_in, n_out = len(dt.INSIDE_Q), len(dt.OUTSIDE_Q)
    inside, outside = prof[:, :n_in].mean(axis=1), prof[:, n_in:n_in + n_out].mean(axis=1)
    disc, bg = np.median(inside), np.median(outside)
    if not bg > disc:
        return None
    rim = prof[:, n_in + n_out:]
    mid = 255.0 * (0.5 * ((inside / 255) ** gamma + (outside / 255) ** gamma)) ** (1 / gamma)
    bright = rim > mid[:, None]
    j = np.argmax(bright, axis=1)
    rows = np.arange(len(t))
    ok = (outside - inside > dt.MIN_RAY_CONTRAST * (bg - disc)) & (j > 0) \
        & (rim[rows, j] > mid)
    if ok.sum() < 8:
        return None
    lo, hi = rim[rows, j - 1], rim[rows, j]
    with np.errstate(all="ignore"):
        r = dt.RIM_Q[0] + (dt.RIM_Q[1] - dt.RIM_Q[0]) * (j - 1 + (mid - lo) / (hi - lo))
    r_med = np.sort(r[ok])[ok.sum() // 2]
    tol = np.maximum(dt.RIM_TOL_Q, dt.RIM_TOL_PX / np.hypot(dx, dy))
    keep = ok & (np.abs(r - r_med) < tol)
    n = keep.sum()
    if n < 8:
        return None
    r0 = r[keep].mean()
    res = r[keep] - r0
    square = 2.0 * abs(np.sum(np.exp(4j * t[keep]) * res)) / n
    sigma = math.sqrt(float(res @ res) / max(n - 1, 1) / n)
    return r0, sigma, n / len(t), square / r0, disc, bg, arm_excess


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.15, 0.15), st.floats(-0.15, 0.15), st.floats(0.9, 1.1),
       st.floats(-0.3, 0.3), st.floats(0.6, 1.6))
def test_rim_kernel_is_its_numpy_form(scene, dx_q: float, dy_q: float, scale: float,
                                      dth: float, clear_q: float) -> None:
    gray, det = scene
    anchor = dt.anchor(gray, det, SPEC, CFG)
    frame = dt._Frame.of((det.axes_px[0] * scale, det.axes_px[1] * scale), det.angle_deg)
    center = det.ellipse_center_px + 0.5 * det.axes_px[1] * np.array([dx_q, dy_q])
    dirs = [frame.q_angle(t) + dth for t in anchor.line_angles_rad]
    got = dt.read_rim(gray, center, frame, dirs, clear_q * 0.3, CFG.camera_gamma)
    ref = _numpy_read_rim(gray, center, frame, dirs, clear_q * 0.3, CFG.camera_gamma)
    assert (got is None) == (ref is None)
    if got is not None:
        np.testing.assert_allclose(
            [got.radius_q, got.radius_sigma_q, got.inliers, got.squareness, got.disc_dn,
             got.background_dn, got.arm_excess_dn], ref, rtol=1e-9, atol=1e-9)


def test_rim_kernel_reads_a_rendered_rim_where_it_is(scene) -> None:
    gray, det = scene
    anchor = dt.anchor(gray, det, SPEC, CFG)
    frame = dt._Frame.of(det.axes_px, det.angle_deg)
    dirs = [frame.q_angle(t) for t in anchor.line_angles_rad]
    ok, radius_q, sigma_q, inliers, square, disc, bg, arm = track_read_rim(
        gray, float(det.ellipse_center_px[0]), float(det.ellipse_center_px[1]),
        np.array(frame.e), np.array(dirs), 0.5, CFG.camera_gamma, dt.RIM_RAYS, dt._S,
        dt._N_IN, dt._N_OUT, dt._RIM_Q0, dt._RIM_DQ, dt.ARM_MIN_Q, dt.ARM_SIDE_RAD,
        dt.RIM_TOL_PX, dt.RIM_TOL_Q, dt.MIN_RAY_CONTRAST)
    assert ok
    assert abs(radius_q - 1.0) < 0.03 and sigma_q < 0.01 and inliers > 0.9
    assert bg - disc > 50.0 and abs(arm) < 0.2 * (bg - disc)
