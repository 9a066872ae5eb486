"""Compiled kernels for the pattern detector's hot loops (numba, `@njit(cache=True)`).

The detector's profile is flat: a 640 x 480 target frame makes ~3000 numpy/OpenCV calls
at 3-5 us each, and a candidate's few hundred pixels cost less to compute than to
dispatch. Each kernel here is one loop over a candidate's pixels or samples that replaces
tens of numpy calls, with the numpy form it replaces kept beside its caller (and compared
in tests/vision/test_detect_kernels.py). Pure: no I/O, no state but the compiled code.
Nothing compiles at import: a kernel compiles (or loads from numba's on-disk cache) on
its first call, so `avloc`'s start-up does not pay for a detector it does not run.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from vision.least_squares import (
    DIAGONAL_FLOOR,
    LAMBDA_DOWN,
    LAMBDA_START,
    LAMBDA_UP,
    TRIES_PER_STEP,
)

# The kernels the detector calls from Python (the rest are called only from these):
# vision.detect.warm_up compiles each, and tests/vision/test_detect_warm_up.py checks
# that every kernel a detector module imports is listed here.
__all__ = ["area_mean", "cross_check_shares", "cross_fit", "dedupe_kept",
           "disc_fit", "disc_fit_lm", "disc_fit_result", "disc_fit_round", "disc_model",
           "disc_problem",
           "filled_region_moments", "first_look_ncc", "line_extension_diffs", "line_fill",
           "line_refit", "lines_brightness", "lines_fit_lm", "local_peaks", "mask_regions",
           "mosaic_peaks", "off_lines_contrast", "outline_band", "outline_rss",
           "outline_sides", "q_coords", "ray_maps", "rim_band", "rim_fit", "rim_harmonic",
           "rim_inliers", "rim_ncc", "rim_points", "rim_squareness", "ring_core_quantiles",
           "ring_harmonic", "ring_maps", "sector_medians", "small_fit", "track_line_fit",
           "track_pre_centre", "track_read_rim", "window_mosaic"]

_SQRT1_2 = math.sqrt(0.5)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_INV_SQRT2 = 1.0 / math.sqrt(2.0)
_SQRT2 = math.sqrt(2.0)
_SQRT_2PI = math.sqrt(2.0 * math.pi)


@njit(cache=True)
def _ndtr(u: float) -> float:
    """The normal CDF, as scipy.special.ndtr computes it (cephes: erf near 0, erfc in the
    tails, where 1 - erf would lose the digits)."""
    x = u * _SQRT1_2
    z = abs(x)
    if z < _SQRT1_2:
        return 0.5 + 0.5 * math.erf(x)
    y = 0.5 * math.erfc(z)
    return 1.0 - y if x > 0.0 else y


@njit(cache=True)
def _inv3(m: NDArray) -> tuple[NDArray, bool]:
    """The inverse of a 3 x 3 matrix by its adjugate (vision.disc_diameter._inv3), and
    False if singular (det 0 or not finite)."""
    a, b, c = m[0, 0], m[0, 1], m[0, 2]
    d, e, f = m[1, 0], m[1, 1], m[1, 2]
    g, h, i = m[2, 0], m[2, 1], m[2, 2]
    c00, c01, c02 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c00 + b * c01 + c * c02
    out = np.empty((3, 3))
    if det == 0.0 or not math.isfinite(det):
        return out, False
    out[0, 0], out[0, 1], out[0, 2] = c00, c * h - b * i, b * f - c * e
    out[1, 0], out[1, 1], out[1, 2] = c01, a * i - c * g, c * d - a * f
    out[2, 0], out[2, 1], out[2, 2] = c02, b * g - a * h, a * e - b * d
    return out / det, True


@njit(cache=True)
def _inv2(m: NDArray) -> tuple[NDArray, bool]:
    """The inverse of a 2 x 2 matrix in closed form, and False if singular."""
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    out = np.empty((2, 2))
    if det == 0.0 or not math.isfinite(det):
        return out, False
    out[0, 0], out[0, 1] = m[1, 1] / det, -m[0, 1] / det
    out[1, 0], out[1, 1] = -m[1, 0] / det, m[0, 0] / det
    return out, True


@njit(cache=True)
def disc_model(pix: NDArray, lin: NDArray, sw: NDArray, bg: NDArray, u_mat: NDArray,
               sv: NDArray, theta: NDArray, near_idx: NDArray, edges: NDArray,
               bar_shift: NDArray, half_kappa_bar: NDArray, has_lines: bool,
               with_jac: bool) -> tuple[NDArray, NDArray, NDArray, bool]:
    """vision.disc_diameter._Problem.evaluate in one pass over the band's N pixels: the
    weighted residuals r (N,), the Jacobian in (cx, cy, s1, s2, sigma) with the light
    levels projected out (N, 5; zeros unless `with_jac`), the light levels x (2 or 3,),
    and False where the normal matrix is singular (r, J, x then moot: the caller takes
    its least-squares form). The model and its derivatives are the numpy form's, term
    for term (see its comments: module docstring's light(p), the rim distance
    (1 - |q|) |q| / |w|, the curvature's shift kappa sigma / 2, the bars' blur(disc x
    bar)); `near_idx` the M pixels near the lines, `edges` (2 x bars, M) their offsets
    to the bars' edges, `bar_shift` and `half_kappa_bar` (M,) the bars' ends' inward
    shift and half the curvature there."""
    n = pix.shape[0]
    cx, cy, s0, s1, sigma = theta[0], theta[1], theta[2], theta[3], theta[4]
    a0, a1 = sv[0] * s0, sv[1] * s1
    n_cols = 3 if has_lines else 2
    a_w = np.zeros((n, n_cols))
    dist = np.empty(n)
    kappa = np.empty(n)
    u = np.empty(n)
    rq_a = np.empty(n)
    wn_a = np.empty(n)
    q_a = np.empty((n, 2))
    w_a = np.empty((n, 2))
    for i in range(n):
        dx, dy = pix[i, 0] - cx, pix[i, 1] - cy
        p0 = dx * u_mat[0, 0] + dy * u_mat[1, 0]
        p1 = dx * u_mat[0, 1] + dy * u_mat[1, 1]
        q0, q1 = p0 / a0, p1 / a1
        rq = max(math.hypot(q0, q1), 1e-9)
        w0, w1 = p0 / (a0 * a0), p1 / (a1 * a1)
        wn = max(math.hypot(w0, w1), 1e-12)
        d = (1.0 - rq) * rq / wn
        ct, st = q0 / rq, q1 / rq
        k = a0 * a1 / max((a0 * st) ** 2 + (a1 * ct) ** 2, 1e-18) ** 1.5
        ui = d / sigma - 0.5 * k * sigma
        disc = _ndtr(ui)
        a_w[i, 0] = bg[i] * (1.0 - disc) * sw[i]
        a_w[i, 1] = disc * sw[i]
        dist[i], kappa[i], u[i], rq_a[i], wn_a[i] = d, k, ui, rq, wn
        q_a[i, 0], q_a[i, 1], w_a[i, 0], w_a[i, 1] = q0, q1, w0, w1
    m = near_idx.shape[0]
    n_bars = edges.shape[0] // 2
    lines = np.zeros(m)
    dlines = np.zeros(m)
    disc_bar = np.zeros(m)
    u_bar = np.zeros(m)
    if has_lines:
        # the bars' union blurred, 1 - prod(1 - bar_j), and its derivative in sigma
        # (vision.disc_diameter._bars)
        kk = _INV_SQRT2 / sigma
        dscale = -kk / sigma / math.sqrt(math.pi)
        m_b = np.empty(n_bars)  # each bar's miss, 1 - bar_b, at the pixel
        d_b = np.empty(n_bars)  # each bar's derivative in sigma
        for j in range(m):
            miss = 1.0
            for b in range(n_bars):
                e1, e2 = edges[b, j], edges[n_bars + b, j]
                z1, z2 = e1 * kk, e2 * kk
                m_b[b] = 1.0 - 0.5 * (_erf(z1) + _erf(z2))
                d_b[b] = (math.exp(-z1 * z1) * e1 + math.exp(-z2 * z2) * e2) * dscale
                miss *= m_b[b]
            dmiss = 0.0
            for b in range(n_bars):
                others = 1.0
                for c in range(n_bars):
                    if c != b:
                        others *= m_b[c]
                dmiss -= others * d_b[b]
            lines[j], dlines[j] = 1.0 - miss, -dmiss
            i = near_idx[j]
            ub = (dist[i] - bar_shift[j]) / sigma
            u_bar[j] = ub
            disc_bar[j] = _ndtr(ub)
            a_w[i, 2] = disc_bar[j] * lines[j] * sw[i]
    normal = np.zeros((n_cols, n_cols))
    aty = np.zeros(n_cols)
    for i in range(n):
        yw = lin[i] * sw[i]
        for a in range(n_cols):
            aty[a] += a_w[i, a] * yw
            for b in range(a, n_cols):
                normal[a, b] += a_w[i, a] * a_w[i, b]
    for a in range(n_cols):
        for b in range(a):
            normal[a, b] = normal[b, a]
    jw = np.zeros((n, 5))
    if n_cols == 3:
        normal_inv, ok = _inv3(normal)
    else:
        normal_inv, ok = _inv2(normal)
    x = np.zeros(n_cols)
    r = np.empty(n)
    if not ok:
        return r, jw, x, False
    for a in range(n_cols):
        for b in range(n_cols):
            x[a] += normal_inv[a, b] * aty[b]
    for i in range(n):
        fit = 0.0
        for a in range(n_cols):
            fit += a_w[i, a] * x[a]
        r[i] = lin[i] * sw[i] - fit
    if not with_jac:
        return r, jw, x, True
    dl_du = np.empty(n)
    for i in range(n):
        dl_du[i] = (x[1] - x[0] * bg[i]) * (math.exp(-0.5 * u[i] * u[i]) * _INV_SQRT_2PI)
    dsig_bar = np.zeros(n)
    if has_lines:
        for j in range(m):
            i = near_idx[j]
            dlb = x[2] * lines[j] * (math.exp(-0.5 * u_bar[j] * u_bar[j]) * _INV_SQRT_2PI)
            dl_du[i] += dlb
            dsig_bar[i] += dlb * (bar_shift[j] / sigma ** 2 + half_kappa_bar[j]) \
                + disc_bar[j] * x[2] * dlines[j]
    scales = (s0, s1)
    for i in range(n):
        rq, wn = rq_a[i], wn_a[i]
        wn2 = wn * wn
        g = -(dl_du[i] / sigma) * sw[i]
        c_q = (1.0 - 2.0 * rq) * wn / wn2 * g
        c_w = (1.0 - rq) * rq / wn2 * g
        # d|q|, d|w| in the centre (through U^T) and in the scales
        vq0, vq1 = q_a[i, 0] / (a0 * rq), q_a[i, 1] / (a1 * rq)
        vw0, vw1 = w_a[i, 0] / (a0 * a0 * wn), w_a[i, 1] / (a1 * a1 * wn)
        for j in range(2):
            drq = -(vq0 * u_mat[j, 0] + vq1 * u_mat[j, 1])
            dwn = -(vw0 * u_mat[j, 0] + vw1 * u_mat[j, 1])
            jw[i, j] = c_q * drq - c_w * dwn
        for j in range(2):
            qj, wj = q_a[i, j], w_a[i, j]
            drq = -(qj * qj) / (scales[j] * rq)
            dwn = (-2.0 * (wj * wj)) / (scales[j] * wn)
            jw[i, 2 + j] = c_q * drq - c_w * dwn
        dsig = dl_du[i] * (-dist[i] / sigma ** 2 - 0.5 * kappa[i]) + dsig_bar[i]
        jw[i, 4] = -dsig * sw[i]
    # the projection: jw -= A (N^-1 (A^T jw))
    atj = np.zeros((n_cols, 5))
    for i in range(n):
        for a in range(n_cols):
            for b in range(5):
                atj[a, b] += a_w[i, a] * jw[i, b]
    coef = np.zeros((n_cols, 5))
    for a in range(n_cols):
        for b in range(5):
            acc = 0.0
            for c in range(n_cols):
                acc += normal_inv[a, c] * atj[c, b]
            coef[a, b] = acc
    for i in range(n):
        for b in range(5):
            acc = 0.0
            for a in range(n_cols):
                acc += a_w[i, a] * coef[a, b]
            jw[i, b] -= acc
    return r, jw, x, True


@njit(cache=True)
def _bars_light(dx: float, dy: float, sins: NDArray, coss: NDArray, half_widths: NDArray,
                k: float) -> float:
    """The lines' brightness (0..1) at (dx, dy) px from their crossing: blurred bars of
    `half_widths` at angles of sines `sins` and cosines `coss`, 1 - prod_b (1 - bar_b),
    each bar's edges erf((hw -+ dist) k), k = 1 / (sqrt 2 sigma)."""
    miss = 1.0
    for b in range(sins.shape[0]):
        dist = -sins[b] * dx + coss[b] * dy
        hw = half_widths[b]
        miss *= 1.0 - 0.5 * (_erf((hw - dist) * k) + _erf((hw + dist) * k))
    return 1.0 - miss


@njit(cache=True)
def lines_brightness(pts: NDArray, cx: float, cy: float, thetas: NDArray,
                     half_widths: NDArray, sigma: float) -> NDArray:
    """vision.detect_fit.lines_model in one loop: the lines' brightness (0..1) at `pts`
    (N, 2), blurred bars through (cx, cy) at `thetas`, 1 - prod_k (1 - bar_k)."""
    n = pts.shape[0]
    k = 1.0 / (math.sqrt(2.0) * sigma)
    sins, coss = np.sin(thetas), np.cos(thetas)
    out = np.empty(n)
    for i in range(n):
        out[i] = _bars_light(pts[i, 0] - cx, pts[i, 1] - cy, sins, coss, half_widths, k)
    return out


@njit(cache=True)
def lines_fit_model(pts: NDArray, g_c: NDArray, p: NDArray, half_widths: NDArray,
                    sigma: float) -> tuple[NDArray, NDArray, float]:
    """vision.detect_fit.fit_lines' evaluation in one pass: the lines' model m and its
    Jacobian dm/dp in p = (cx, cy, thetas) (detect_fit.lines_model_jac: dm/db_k =
    prod_(j != k) (1 - b_j)), then the grey levels' best affine map of the model
    projected out (Kaufman's variable projection): residuals g_c - beta m_c, Jacobian
    -beta (dm - mean dm), and beta (0 where the model is flat)."""
    n = pts.shape[0]
    n_lines = p.shape[0] - 2
    cx, cy = p[0], p[1]
    k = 1.0 / (math.sqrt(2.0) * sigma)
    c_slope = k / math.sqrt(math.pi)
    sins, coss = np.sin(p[2:]), np.cos(p[2:])
    m = np.empty(n)
    dm = np.zeros((n, 2 + n_lines))
    miss_k = np.empty(n_lines)
    slope = np.empty(n_lines)
    axial = np.empty(n_lines)
    m_sum = 0.0
    dm_sum = np.zeros(2 + n_lines)
    for i in range(n):
        dx, dy = pts[i, 0] - cx, pts[i, 1] - cy
        miss = 1.0
        for b in range(n_lines):
            s, co, hw = sins[b], coss[b], half_widths[b]
            dist = -s * dx + co * dy
            lo, hi = (hw - dist) * k, (hw + dist) * k
            miss_k[b] = 1.0 - 0.5 * (_erf(lo) + _erf(hi))
            slope[b] = c_slope * (math.exp(-hi * hi) - math.exp(-lo * lo))
            axial[b] = co * dx + s * dy  # -d dist / d theta
            miss *= miss_k[b]
        for b in range(n_lines):
            others = 1.0
            for j in range(n_lines):
                if j != b:
                    others *= miss_k[j]
            dm_ddist = others * slope[b]
            dm[i, 0] += dm_ddist * sins[b]  # d dist / d cx = sin(theta)
            dm[i, 1] -= dm_ddist * coss[b]  # d dist / d cy = -cos(theta)
            dm[i, 2 + b] = -dm_ddist * axial[b]
        m[i] = 1.0 - miss
        m_sum += m[i]
        for j in range(2 + n_lines):
            dm_sum[j] += dm[i, j]
    m_mean = m_sum / n
    den = 0.0
    num = 0.0
    for i in range(n):
        mc = m[i] - m_mean
        m[i] = mc
        den += mc * mc
        num += mc * g_c[i]
    beta = num / den if den > 0 else 0.0
    r = np.empty(n)
    for i in range(n):
        r[i] = g_c[i] - beta * m[i]
        for j in range(2 + n_lines):
            dm[i, j] = -beta * (dm[i, j] - dm_sum[j] / n)
    return r, dm, beta


@njit(cache=True)
def filled_region_moments(mask: NDArray, x0: int, y0: int, w: int, h: int, seed_x: int,
                          seed_y: int) -> tuple[float, float, float, float, float, float,
                                                float]:
    """One region of a 0/1 mask, the 8-connected one through pixel (seed_x, seed_y) whose
    bounding box is (x0, y0, w, h): its own pixel count, and the moments of the region
    with its holes filled (cv2.moments of its outer contour drawn filled, binary, in the
    box's coordinates): m00, m10, m01 and the central mu20, mu11, mu02. Filled is
    everything in the box that the box's border cannot reach 4-connected without
    crossing the region's own pixels (scipy.ndimage.binary_fill_holes of the region).
    One pass each for the region, the fill and the sums, instead of drawContours,
    bitwise_and, countNonZero, a loop over the regions in its holes and cv2.moments."""
    own = np.zeros((h, w), np.uint8)
    stack = np.empty(w * h, np.int64)
    sx, sy = seed_x - x0, seed_y - y0
    own[sy, sx] = 1
    stack[0] = sy * w + sx
    top = 1
    area = 0
    while top > 0:
        top -= 1
        j = stack[top]
        yy, xx = j // w, j % w
        area += 1
        for dy in range(-1, 2):
            ny = yy + dy
            if ny < 0 or ny >= h:
                continue
            for dx in range(-1, 2):
                nx = xx + dx
                if nx < 0 or nx >= w or own[ny, nx] or mask[y0 + ny, x0 + nx] == 0:
                    continue
                own[ny, nx] = 1
                stack[top] = ny * w + nx
                top += 1
    # the outside: 4-connected from the box's border through pixels not the region's
    # (own 1: region, 2: reached from outside)
    top = 0
    for xx in range(w):
        for yy in (0, h - 1):
            if own[yy, xx] == 0:
                own[yy, xx] = 2
                stack[top] = yy * w + xx
                top += 1
    for yy in range(1, h - 1):
        for xx in (0, w - 1):
            if own[yy, xx] == 0:
                own[yy, xx] = 2
                stack[top] = yy * w + xx
                top += 1
    while top > 0:
        top -= 1
        j = stack[top]
        yy, xx = j // w, j % w
        if yy > 0 and own[yy - 1, xx] == 0:
            own[yy - 1, xx] = 2
            stack[top] = j - w
            top += 1
        if yy < h - 1 and own[yy + 1, xx] == 0:
            own[yy + 1, xx] = 2
            stack[top] = j + w
            top += 1
        if xx > 0 and own[yy, xx - 1] == 0:
            own[yy, xx - 1] = 2
            stack[top] = j - 1
            top += 1
        if xx < w - 1 and own[yy, xx + 1] == 0:
            own[yy, xx + 1] = 2
            stack[top] = j + 1
            top += 1
    m00 = m10 = m01 = m20 = m11 = m02 = 0.0
    for yy in range(h):
        for xx in range(w):
            if own[yy, xx] != 2:
                m00 += 1.0
                m10 += xx
                m01 += yy
                m20 += xx * xx
                m11 += xx * yy
                m02 += yy * yy
    if m00 == 0.0:
        return float(area), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    # (cv2.moments' central moments: mu20 = m20 - m10 x_mean, ...)
    inv_m00 = 1.0 / m00
    cx, cy = m10 * inv_m00, m01 * inv_m00
    return (float(area), m00, m10, m01, m20 - m10 * cx, m11 - m10 * cy, m02 - m01 * cy)


@njit(cache=True)
def line_fill(lin_img: NDArray, a0: int, b0: int, sel_a: NDArray, sel_b: NDArray,
              c_a: float, c_b: float, qa: float, qb: float, qab: float, axis: int,
              edge_px: int) -> tuple[NDArray, NDArray, NDArray]:
    """vision.disc_diameter._Window._line_fill in one pass: along the window's rows (axis
    0: x varies, a = x) or columns (axis 1, a = y), each line's span inside the ellipse
    qa da^2 + 2 qab da db + qb db^2 <= 1 about (c_a, c_b) filled linearly between the means
    of the `edge_px` pixels past either end (one side only at the window's edge); at the
    pixels (sel_a, sel_b): (value, the ends' difference, whether inside)."""
    n_b = lin_img.shape[0] if axis == 0 else lin_img.shape[1]
    n_a = lin_img.shape[1] if axis == 0 else lin_img.shape[0]
    lo = np.empty(n_b, np.int64)
    hi = np.empty(n_b, np.int64)
    has = np.zeros(n_b, np.bool_)
    v_l = np.empty(n_b)
    v_r = np.empty(n_b)
    for line in range(n_b):
        db = line + b0 - c_b
        disc = qab * qab * db * db - qa * (qb * db * db - 1.0)
        root = math.sqrt(max(disc, 0.0))
        lo_i = int(math.ceil(c_a + (-qab * db - root) / qa)) - a0
        hi_i = int(math.floor(c_a + (-qab * db + root) / qa)) - a0
        lo[line], hi[line] = lo_i, hi_i
        has[line] = disc > 0 and hi_i >= lo_i
        # (each end's sum and count as plain scalars: two arrays a line cost more than
        # the line's arithmetic)
        sum_l, sum_r, n_l, n_r = 0.0, 0.0, 0, 0
        if has[line]:
            for k in range(1, edge_px + 1):
                idx = lo_i - k
                if 0 <= idx < n_a:
                    sum_l += lin_img[line, idx] if axis == 0 else lin_img[idx, line]
                    n_l += 1
            for k in range(1, edge_px + 1):
                idx = hi_i + k
                if 0 <= idx < n_a:
                    sum_r += lin_img[line, idx] if axis == 0 else lin_img[idx, line]
                    n_r += 1
        m0 = sum_l / max(n_l, 1)
        m1 = sum_r / max(n_r, 1)
        v_l[line] = m0 if n_l > 0 else m1
        v_r[line] = m1 if n_r > 0 else m0
    n = sel_a.shape[0]
    value = np.empty(n)
    diff = np.empty(n)
    inside = np.empty(n, np.bool_)
    half = 0.5 * (edge_px + 1)
    for i in range(n):
        b = sel_b[i] - b0
        a = sel_a[i] - a0
        inside[i] = has[b] and lo[b] <= a <= hi[b]
        x_l, x_r = lo[b] - half, hi[b] + half
        t = (a - x_l) / max(x_r - x_l, 1e-9)
        value[i] = v_l[b] + (v_r[b] - v_l[b]) * t
        diff[i] = abs(v_r[b] - v_l[b])
    return value, diff, inside


@njit(cache=True)
def rim_points(prof: NDArray, cmp_level: float, level: float, steps: NDArray, cx: float,
               cy: float, dirs: NDArray) -> NDArray:
    """vision.detect_pattern._rim_ellipse's rim points: on each ray (a row of `prof`, the
    samples at `steps` along `dirs` from (cx, cy)) that starts dark for 4 samples (below
    `cmp_level`: the level as the numpy form compares it, in the profile's float32 where
    it is a Python float) and then turns bright, the point where it crosses `level`,
    linearly between the two samples about the crossing (the middle where they are
    equal). (K, 2), the rays in order."""
    n_rays, n_s = prof.shape
    out = np.empty((n_rays, 2))
    k = 0
    for r in range(n_rays):
        j = -1
        for i in range(n_s):
            if not prof[r, i] < cmp_level:
                j = i
                break
        if j < 4:  # (no crossing, or not dark for the first 4 samples)
            continue
        a, b = np.float64(prof[r, j - 1]), np.float64(prof[r, j])
        f = (level - a) / (b - a) if b != a else 0.5
        sj = steps[j - 1] + f * (steps[j] - steps[j - 1])
        out[k, 0] = cx + dirs[r, 0] * sj
        out[k, 1] = cy + dirs[r, 1] * sj
        k += 1
    return out[:k]


@njit(cache=True)
def rim_residuals(p: NDArray, ecx: float, ecy: float, w_ax: float, h_ax: float,
                  th: float) -> tuple[NDArray, NDArray]:
    """The rim points `p` in the frame of cv2.fitEllipse's ellipse (centre, full axes,
    angle `th` rad): q = diag(w/2, h/2)^-1 rot(th)^T (p - c), and |q| - 1."""
    n = p.shape[0]
    q = np.empty((n, 2))
    resid = np.empty(n)
    cos_t, sin_t = math.cos(th), math.sin(th)
    for i in range(n):
        dx, dy = p[i, 0] - ecx, p[i, 1] - ecy
        q[i, 0] = (cos_t * dx + sin_t * dy) / (w_ax / 2.0)
        q[i, 1] = (cos_t * dy - sin_t * dx) / (h_ax / 2.0)
        resid[i] = math.hypot(q[i, 0], q[i, 1]) - 1.0
    return q, resid


@njit(cache=True)
def _ncc_sel(x: NDArray, y: NDArray, sel: NDArray) -> float:
    """vision.detect_fit.ncc of x[sel] and y[sel] (eq. 4.7; 0 under 4 samples)."""
    n = 0
    sx = sy = 0.0
    for i in range(x.shape[0]):
        if sel[i]:
            n += 1
            sx += x[i]
            sy += y[i]
    if n < 4:
        return 0.0
    mx, my = sx / n, sy / n
    sxx = syy = sxy = 0.0
    for i in range(x.shape[0]):
        if sel[i]:
            xd, yd = x[i] - mx, y[i] - my
            sxx += xd * xd
            syy += yd * yd
            sxy += xd * yd
    den = math.sqrt(sxx * syy)
    return sxy / den if den > 0 else 0.0


@njit(cache=True)
def small_fit(lin: NDArray, pix: NDArray, g: NDArray, bg: NDArray, cx: float, cy: float,
              e_mat: NDArray, n_lines: int, hw_q: float, reach_q: float, sigma: float,
              ramp_per_sigma: float, fast: bool, support: NDArray, has_support: bool,
              fit_q: float, out_q0: float, out_q1: float, min_fit_px: int
              ) -> tuple[int, float, float, NDArray, NDArray, float, float, float, float]:
    """vision.detect_small._small_fit in one pass per stage: the pixels in the ellipse's
    frame (detect_fit.q_coords), the lines' turn from the 2n-th angular harmonic and their
    template (detect_fit.line_template; `fast`: its linear ramp, `ramp_per_sigma` wide), the
    blurred rim, the disc's two light levels by least squares, the correlations (eq. 4.7)
    and the corner test. (status: 1 fitted, 0 too few pixels or singular; ncc, ncc over
    the support, thetas, half-widths, a, b, mean background light, corner.)"""
    n = pix.shape[0]
    e00, e01, e10, e11 = e_mat[0, 0], e_mat[0, 1], e_mat[1, 0], e_mat[1, 1]
    det = e00 * e11 - e01 * e10
    q0 = np.empty(n)
    q1 = np.empty(n)
    rq = np.empty(n)
    own = np.zeros(n, np.bool_)
    n_own = n_use = 0
    g_sum = 0.0
    n_sel = 0
    for i in range(n):
        dx, dy = pix[i, 0] - cx, pix[i, 1] - cy
        q0[i] = (e11 * dx - e01 * dy) / det
        q1[i] = (e00 * dy - e10 * dx) / det
        rq[i] = math.sqrt(q0[i] * q0[i] + q1[i] * q1[i])
        own[i] = rq[i] < fit_q
        n_own += own[i]
        if 0.2 < rq[i] < 0.85:
            g_sum += g[i]
            n_sel += 1
    use = support if has_support else own
    for i in range(n):
        n_use += use[i]
    thetas = np.zeros(n_lines)
    hws = np.zeros(n_lines)
    if n_own < min_fit_px or n_use < min_fit_px:
        return 0, 0.0, 0.0, thetas, hws, 0.0, 0.0, 0.0, 0.0
    # the pattern's turn: the 2n-th harmonic of the grey levels over 0.2 < |q| < 0.85
    harm = 2 * n_lines
    g_mean = g_sum / n_sel if n_sel > 0 else np.nan
    zs = zc = 0.0
    for i in range(n):
        if 0.2 < rq[i] < 0.85:
            zw = g[i] - g_mean
            ang = harm * math.atan2(q1[i], q0[i])
            zs += zw * math.sin(ang)
            zc += zw * math.cos(ang)
    beta0 = math.atan2(zs, zc) / harm
    i00, i01, i10, i11 = e11 / det, -e01 / det, -e10 / det, e00 / det  # E^-1
    for k in range(n_lines):
        b = beta0 + k * math.pi / n_lines
        cb, sb = math.cos(b), math.sin(b)
        thetas[k] = math.atan2(e10 * cb + e11 * sb, e00 * cb + e01 * sb)
        # E^-T (-sin b, cos b)
        gv0 = i00 * -sb + i10 * cb
        gv1 = i01 * -sb + i11 * cb
        hws[k] = hw_q / math.sqrt(gv0 * gv0 + gv1 * gv1)
    sins, coss = np.sin(thetas), np.cos(thetas)
    kk = 1.0 / (math.sqrt(2.0) * sigma)
    lines = np.zeros(n)
    disc = np.empty(n)
    read = np.empty(n, np.bool_)  # (the pixels whose model a sum below reads)
    for i in range(n):
        read[i] = own[i] or use[i] or out_q0 < rq[i] < out_q1
        if not read[i]:
            # (in neither the fit's support, the correlation's ellipse nor the corner's
            # band: its model is never read, so not computed; ~40 % of the small model's
            # circle)
            continue
        if rq[i] <= reach_q:
            dx, dy = pix[i, 0] - cx, pix[i, 1] - cy
            if fast:
                part = 0.0
                for k in range(n_lines):
                    dist = abs(-sins[k] * dx + coss[k] * dy)
                    part = max(part, min(max((hws[k] - dist) / (ramp_per_sigma * sigma) + 0.5,
                                             0.0), 1.0))
                lines[i] = part
            else:
                lines[i] = _bars_light(dx, dy, sins, coss, hws, kk)
        # the rim blurred by a Gaussian, its distance to first order (1 - |q|) / |grad |q||
        r9 = max(rq[i], 1e-9)
        gr0 = (q0[i] * i00 + q1[i] * i10) / r9
        gr1 = (q0[i] * i01 + q1[i] * i11) / r9
        px_per_q = 1.0 / max(math.hypot(gr0, gr1), 1e-9)
        disc[i] = 0.5 * (1.0 + _erf((1.0 - rq[i]) * px_per_q / (math.sqrt(2.0) * sigma)))
    # lin ~ (1 - disc) bg + disc (a + b lines): a and b by least squares
    m00 = m01 = m11 = r0 = r1 = 0.0
    for i in range(n):
        if use[i]:
            y = lin[i] - (1.0 - disc[i]) * bg[i]
            a1, a2 = disc[i], disc[i] * lines[i]
            m00 += a1 * a1
            m01 += a1 * a2
            m11 += a2 * a2
            r0 += a1 * y
            r1 += a2 * y
    d2 = m00 * m11 - m01 * m01
    if abs(d2) < 1e-12:
        return 0, 0.0, 0.0, thetas, hws, 0.0, 0.0, 0.0, 0.0
    a = (m11 * r0 - m01 * r1) / d2
    b = (m00 * r1 - m01 * r0) / d2
    model = np.empty(n)
    bg_sum = 0.0
    out_sum = 0.0
    n_out = 0
    for i in range(n):
        if not read[i]:
            continue
        model[i] = (1.0 - disc[i]) * bg[i] + disc[i] * (a + b * lines[i])
        if own[i]:
            bg_sum += bg[i]
        if out_q0 < rq[i] < out_q1:
            out_sum += lin[i] - model[i]
            n_out += 1
    ncc = _ncc_sel(lin, model, own)
    ncc_support = _ncc_sel(lin, model, use) if has_support else ncc
    bg_all = bg_sum / n_own
    # just outside the rim the model is background: a dark square's corners are not
    corner = (out_sum / n_out) / max(bg_all - a, 1e-6) if n_out >= 8 else 0.0
    return 1, ncc, ncc_support, thetas, hws, a, b, bg_all, corner


@njit(cache=True)
def first_look_ncc(g: NDArray, dx: NDArray, dy: NDArray, e_mats: NDArray, t: NDArray,
                   harm_sel: NDArray, r: NDArray, n_lines: int, hw_q: float,
                   ramp_px: float, line_reach: float) -> NDArray:
    """vision.detect_pattern._first_looks after its one remap, a candidate a row: eq. 4.7
    of the samples g (K, S) (at image offsets dx, dy from the centre; polar angle t and
    radius r of each sample in the disc's frame) against the lines' template turned by
    the 2n-th angular harmonic of the samples at `harm_sel`, the lines' edges a linear
    ramp `ramp_px` wide (px per unit of the ramp: RAMP_PER_SIGMA sigma). (K,)."""
    n_k, n_s = g.shape
    harm = 2 * n_lines
    out = np.zeros(n_k)
    lines = np.empty(n_s)
    sin_h = np.sin(harm * t)
    cos_h = np.cos(harm * t)
    for c in range(n_k):
        n_sel = 0
        g_sum = 0.0
        for i in range(n_s):
            if harm_sel[i]:
                g_sum += g[c, i]
                n_sel += 1
        g_mean = g_sum / n_sel
        zs = zc = 0.0
        for i in range(n_s):
            if harm_sel[i]:
                zw = g[c, i] - g_mean
                zs += zw * sin_h[i]
                zc += zw * cos_h[i]
        beta0 = math.atan2(zs, zc) / harm
        e00, e01, e10, e11 = e_mats[c, 0, 0], e_mats[c, 0, 1], e_mats[c, 1, 0], e_mats[c, 1, 1]
        det = e00 * e11 - e01 * e10
        i00, i01, i10, i11 = e11 / det, -e01 / det, -e10 / det, e00 / det  # E^-1
        for i in range(n_s):
            lines[i] = 0.0
        for k in range(n_lines):
            b = beta0 + k * math.pi / n_lines
            cb, sb = math.cos(b), math.sin(b)
            theta = math.atan2(e10 * cb + e11 * sb, e00 * cb + e01 * sb)
            gv0 = i00 * -sb + i10 * cb  # E^-T (-sin b, cos b)
            gv1 = i01 * -sb + i11 * cb
            hw = hw_q / math.hypot(gv0, gv1)
            st, ct = math.sin(theta), math.cos(theta)
            for i in range(n_s):
                dist = abs(-st * dx[c, i] + ct * dy[c, i])
                ramp = min(max((hw - dist) / ramp_px + 0.5, 0.0), 1.0)
                lines[i] = max(lines[i], ramp)
        for i in range(n_s):
            if r[i] > line_reach:
                lines[i] = 0.0
        gm = lm = 0.0
        for i in range(n_s):
            gm += g[c, i]
            lm += lines[i]
        gm /= n_s
        lm /= n_s
        sgg = sll = sgl = 0.0
        for i in range(n_s):
            gd, ld = g[c, i] - gm, lines[i] - lm
            sgg += gd * gd
            sll += ld * ld
            sgl += gd * ld
        den = math.sqrt(sgg * sll)
        out[c] = sgl / den if den > 0 else 0.0
    return out


# ---- tracking (vision.detect_track)
# Tracking's cheap check as three kernels: the pre-centring's profiles across the lines,
# the line fit on the core's pixels near the lines with its correlation, and the rim read
# on rays. Grey levels are sampled by exact bilinear interpolation (cv2.remap's samples
# are rounded to whole DN and its coordinates to 1/32 px).

_SINGULAR_PIVOT = 100.0 * np.finfo(np.float64).eps  # cv2.solve's LU test, absolute
# the smallest pivot that is not 0: a pivot under it is exactly 0 (np.linalg.solve's LAPACK
# gesv fails only then)
_ZERO_PIVOT = float(np.nextafter(0.0, 1.0))
_ERF_ONE = 6.0  # erf(z) is 1.0 in float64 from z ~ 5.9 on, and exp(-z^2) under 3e-16


@njit(cache=True)
def bilinear(gray: np.ndarray, x: float, y: float) -> float:
    """The grey level at (x, y) px (pixel centres at integers), bilinear, the border
    replicated (as cv2.remap's INTER_LINEAR, BORDER_REPLICATE, without its rounding)."""
    h, w = gray.shape
    fx, fy = math.floor(x), math.floor(y)
    ax, ay = x - fx, y - fy
    ix, iy = int(fx), int(fy)
    x0, x1 = min(max(ix, 0), w - 1), min(max(ix + 1, 0), w - 1)
    y0, y1 = min(max(iy, 0), h - 1), min(max(iy + 1, 0), h - 1)
    top = (1.0 - ax) * gray[y0, x0] + ax * gray[y0, x1]
    bottom = (1.0 - ax) * gray[y1, x0] + ax * gray[y1, x1]
    return (1.0 - ay) * top + ay * bottom


@njit(cache=True)
def track_pre_centre(gray: np.ndarray, c0x: float, c0y: float, thetas: np.ndarray,
                     semi_minor_px: float, along_q: np.ndarray, across_q: np.ndarray
                     ) -> tuple[bool, float, float, np.ndarray]:
    """detect_track._pre_centre's start for the line fit: profiles across each line (at
    `along_q` x `across_q` semi-minor axes about c0), each profile's bright centroid (the
    samples above half-way between its maximum and mean), each line's offset and turn by
    least squares over its profiles, the lines' crossing. (ok, x, y, thetas); not ok if a
    profile has no bright part or the lines do not cross."""
    n, n_a, n_b = thetas.shape[0], along_q.shape[0], across_q.shape[0]
    new_thetas = np.empty(n)
    prof = np.empty(n_b)
    a_var = 0.0
    for ia in range(n_a):
        a_var += (semi_minor_px * along_q[ia]) ** 2
    s_xx = s_xy = s_yy = b_x = b_y = 0.0
    for i in range(n):
        co, sn = math.cos(thetas[i]), math.sin(thetas[i])
        off_sum = off_a = 0.0
        for ia in range(n_a):
            a = along_q[ia]
            v_max, v_sum = -np.inf, 0.0
            for ib in range(n_b):
                b = across_q[ib]
                v = bilinear(gray, c0x + semi_minor_px * (co * a - sn * b),
                             c0y + semi_minor_px * (sn * a + co * b))
                prof[ib] = v
                v_max = max(v_max, v)
                v_sum += v
            level = 0.5 * (v_max + v_sum / n_b)
            w_sum = w_b = 0.0
            for ib in range(n_b):
                wv = prof[ib] - level
                if wv > 0.0:
                    w_sum += wv
                    w_b += wv * across_q[ib]
            if not w_sum > 0.0:
                return False, 0.0, 0.0, new_thetas
            off = w_b / w_sum * semi_minor_px
            off_sum += off
            off_a += semi_minor_px * a * off
        p = off_sum / n_a
        th = thetas[i] + math.atan(off_a / a_var)
        # the line through c0 + p n (n = (-sin, cos) of the old angle) at the new angle
        nx, ny = -math.sin(th), math.cos(th)
        rhs = nx * (c0x - p * sn) + ny * (c0y + p * co)
        s_xx += nx * nx
        s_xy += nx * ny
        s_yy += ny * ny
        b_x += nx * rhs
        b_y += ny * rhs
        new_thetas[i] = th
    det = s_xx * s_yy - s_xy * s_xy
    if abs(det) < 1e-12:
        return False, 0.0, 0.0, new_thetas
    return True, (s_yy * b_x - s_xy * b_y) / det, (s_xx * b_y - s_xy * b_x) / det, new_thetas


@njit(cache=True)
def erf_of(z: float, exp_minus_z2: float) -> float:
    """erf(z) from exp(-z^2), which the caller has (Abramowitz & Stegun 7.1.26, |error|
    < 1.5e-7): numba's math.erf costs ~3x an exp, and at 1.5e-7 of a bar's contrast the
    line model's error is ~1e-5 DN, far under the images' noise (the fitted crossing
    moves by < 1e-4 px: tests/vision/test_detect_kernels.py)."""
    t = 1.0 / (1.0 + 0.3275911 * abs(z))
    y = 1.0 - t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (
        -1.453152027 + t * 1.061405429)))) * exp_minus_z2
    return y if z >= 0.0 else -y


@njit(cache=True)
def _solve_in_place(a: np.ndarray, b: np.ndarray, min_pivot: float) -> bool:
    """a x = b for a small system by Gaussian elimination with partial pivoting, x left in
    b (a overwritten); False if a pivot's size is under `min_pivot` (or not a number):
    _SINGULAR_PIVOT is cv2.solve's DECOMP_LU test, _ZERO_PIVOT LAPACK gesv's exact zero."""
    m = b.shape[0]
    for k in range(m):
        p = k
        for i in range(k + 1, m):
            if abs(a[i, k]) > abs(a[p, k]):
                p = i
        if not abs(a[p, k]) >= min_pivot:
            return False
        if p != k:
            for j in range(m):
                a[k, j], a[p, j] = a[p, j], a[k, j]
            b[k], b[p] = b[p], b[k]
        for i in range(k + 1, m):
            f = a[i, k] / a[k, k]
            for j in range(k, m):
                a[i, j] -= f * a[k, j]
            b[i] -= f * b[k]
    for k in range(m - 1, -1, -1):
        s = b[k]
        for j in range(k + 1, m):
            s -= a[k, j] * b[j]
        b[k] = s / a[k, k]
    return True


@njit(cache=True)
def track_gn_crossing(px: np.ndarray, py: np.ndarray, g: np.ndarray, cx: float, cy: float,
                      thetas: np.ndarray, half_widths_px: np.ndarray, sigma_px: float,
                      iterations: int, tol_px: float, model: np.ndarray
                      ) -> tuple[bool, float, float, np.ndarray, float]:
    """detect_track's crossing fit: detect_fit.fit_lines's model (blurred bars of
    half-widths `half_widths_px` through (cx, cy) at `thetas`, g ~ alpha + beta (1 - prod
    (1 - bar)), alpha and beta projected out) by Gauss-Newton on the pixels (px, py),
    all lines at once; stops when the centre moves by less than `tol_px`. (ok, x, y,
    thetas, beta); `model` gets the model (1 - prod) at the last step's start. Not ok if
    the model is flat or the normal equations singular."""
    n, n_px = thetas.shape[0], g.shape[0]
    k = 1.0 / (math.sqrt(2.0) * sigma_px)  # units of sqrt(2) blur sigmas
    c_slope = k / math.sqrt(math.pi)
    g_mean = g.sum() / n_px
    th = thetas.copy()
    keep = np.empty((n, n_px))
    slope = np.empty((n, n_px))
    along = np.empty((n, n_px))
    miss = np.empty(n_px)
    m = n + 2
    jj = np.empty((m, m))
    jr = np.empty(m)
    jrow = np.empty(m)
    jsum = np.empty(m)
    sn, cs = np.empty(n), np.empty(n)
    beta = 0.0
    for _ in range(iterations):
        for i in range(n):
            sn[i], cs[i] = math.sin(th[i]), math.cos(th[i])
        miss_sum = 0.0
        for j in range(n_px):
            dx, dy = px[j] - cx, py[j] - cy
            mj = 1.0
            for i in range(n):
                d = k * (cs[i] * dy - sn[i] * dx)  # signed distance to line i
                hw = k * half_widths_px[i]
                along[i, j] = cs[i] * dx + sn[i] * dy
                if abs(d) - hw > _ERF_ONE:
                    # far off the bar (most pixels, for all lines but the nearest): its
                    # erfs are +-1 exactly, its slope under 1e-15
                    keep[i, j], slope[i, j] = 1.0, 0.0
                    continue
                z1, z2 = hw - d, hw + d  # the bar's two edges
                e1, e2 = math.exp(-z1 * z1), math.exp(-z2 * z2)
                kp = 1.0 - 0.5 * (erf_of(z1, e1) + erf_of(z2, e2))  # 1 - the bar
                keep[i, j] = kp
                slope[i, j] = e2 - e1
                mj *= kp
            miss[j] = mj
            miss_sum += mj
        miss_mean = miss_sum / n_px
        den = num = 0.0
        for j in range(n_px):
            m_c = miss_mean - miss[j]  # the model, centred
            den += m_c * m_c
            num += m_c * (g[j] - g_mean)
        if not den > 0.0:
            return False, cx, cy, th, beta
        beta = num / den
        # J J^T and J r of the centred Jacobian (over c_slope; d dist / d cx = -sin,
        # d dist / d cy = cos, d dist / d theta = -along): sum J J^T - N mu mu^T, and
        # sum J r (r sums to nil, both g and the model centred)
        jj[:, :] = 0.0
        jr[:] = 0.0
        jsum[:] = 0.0
        for j in range(n_px):
            jrow[0] = jrow[1] = 0.0
            for i in range(n):
                dm = slope[i, j]
                for l in range(n):
                    if l != i:
                        dm *= keep[l, j]
                jrow[0] += sn[i] * dm
                jrow[1] -= cs[i] * dm
                jrow[2 + i] = -dm * along[i, j]
            r = (g[j] - g_mean) - beta * (miss_mean - miss[j])
            for a in range(m):
                jsum[a] += jrow[a]
                jr[a] += jrow[a] * r
                for b in range(a + 1):
                    jj[a, b] += jrow[a] * jrow[b]
        for a in range(m):
            for b in range(a + 1):
                jj[a, b] -= jsum[a] * jsum[b] / n_px
                jj[b, a] = jj[a, b]
        if not _solve_in_place(jj, jr, _SINGULAR_PIVOT):
            return False, cx, cy, th, beta
        scale = 1.0 / (beta * c_slope)
        cx += jr[0] * scale
        cy += jr[1] * scale
        for i in range(n):
            th[i] += jr[2 + i] * scale
        if abs(jr[0]) < tol_px * beta * c_slope and abs(jr[1]) < tol_px * beta * c_slope:
            break  # (the model and beta of the last pass, tol_px off, serve the checks)
    for j in range(n_px):
        model[j] = 1.0 - miss[j]
    return True, cx, cy, th, beta


# track_line_fit's answers besides "ok"
FIT_AT_EDGE, FIT_FEW_PIXELS, FIT_SINGULAR = 1, 2, 3


@njit(cache=True)
def track_line_fit(gray: np.ndarray, ecx: float, ecy: float, inv: np.ndarray,
                   extent_x_px: float, extent_y_px: float, core_q: float, max_px: int,
                   start_x: float, start_y: float, thetas: np.ndarray,
                   half_widths_px: np.ndarray, pad_px: float, sigma_px: float,
                   min_fit_px: int, coarse_px: int, coarse_iterations: int,
                   iterations: int, tol_px: float
                   ) -> tuple[int, float, float, np.ndarray, float, float]:
    """detect_track's crossing: the core's pixels (q < core_q of the ellipse about (ecx,
    ecy), `inv` its E^-1 row by row, `extent_*` its half bounding box; a regular subsample
    of at most about `max_px`), those within a line's half-width + `pad_px` of the lines
    from (start, thetas), the line fit on them (`coarse_iterations` first steps on about
    `coarse_px` of them when they are over twice that many; an argument, not a literal 1,
    so the fit compiles once), and its correlation over the core (eq. 4.7: the
    model is nil off the lines' bands). (status, x, y, thetas, beta, ncc); status 0 or one
    of FIT_AT_EDGE, FIT_FEW_PIXELS, FIT_SINGULAR."""
    nan_th = np.full(thetas.shape[0], np.nan)
    x0, x1 = int(ecx - extent_x_px - 1.0), int(ecx + extent_x_px + 1.0) + 2
    y0, y1 = int(ecy - extent_y_px - 1.0), int(ecy + extent_y_px + 1.0) + 2
    h, w = gray.shape
    if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
        return FIT_AT_EDGE, np.nan, np.nan, nan_th, np.nan, np.nan
    ia, ib, ic, id_ = inv[0], inv[1], inv[2], inv[3]
    n_box = (x1 - x0) * (y1 - y0)
    inside = np.empty(n_box, dtype=np.int64)
    n_in = 0
    r2 = core_q * core_q
    for row in range(y1 - y0):
        yy = y0 + row - ecy
        for col in range(x1 - x0):
            xx = x0 + col - ecx
            q0, q1 = ia * xx + ib * yy, ic * xx + id_ * yy
            if q0 * q0 + q1 * q1 < r2:
                inside[n_in] = row * (x1 - x0) + col
                n_in += 1
    step = -(-n_in // max_px) if n_in > max_px else 1
    n_core = (n_in + step - 1) // step
    n_lines = thetas.shape[0]
    band = np.empty(n_lines)
    sn, cs = np.empty(n_lines), np.empty(n_lines)
    for i in range(n_lines):
        band[i] = max(1.0, half_widths_px[i] + pad_px)
        sn[i], cs[i] = math.sin(thetas[i]), math.cos(thetas[i])
    px, py, g = np.empty(n_core), np.empty(n_core), np.empty(n_core)
    g_sum = g_sq = 0.0
    n_near = 0
    for t in range(n_core):
        idx = inside[t * step]
        row, col = idx // (x1 - x0), idx % (x1 - x0)
        v = float(gray[y0 + row, x0 + col])
        g_sum += v
        g_sq += v * v
        x, y = float(x0 + col), float(y0 + row)
        for i in range(n_lines):
            if abs(cs[i] * (y - start_y) - sn[i] * (x - start_x)) <= band[i]:
                px[n_near], py[n_near], g[n_near] = x, y, v
                n_near += 1
                break
    if n_near < min_fit_px:
        return FIT_FEW_PIXELS, np.nan, np.nan, nan_th, np.nan, np.nan
    px, py, g = px[:n_near], py[:n_near], g[:n_near]
    model = np.empty(n_near)
    cx, cy, th = start_x, start_y, thetas
    if n_near > 2 * coarse_px:
        # a first step on a regular subsample (cheap, its answer biased by ~0.04 px by
        # aliasing with the pixel grid), the last on all of them, whose answer it is
        s = n_near // coarse_px
        n_c = (n_near + s - 1) // s
        px_c, py_c, g_c = np.empty(n_c), np.empty(n_c), np.empty(n_c)
        for t in range(n_c):
            px_c[t], py_c[t], g_c[t] = px[t * s], py[t * s], g[t * s]
        ok, x_c, y_c, th_c, _ = track_gn_crossing(px_c, py_c, g_c, cx, cy, th,
                                                  half_widths_px, sigma_px,
                                                  coarse_iterations, tol_px,
                                                  np.empty(n_c))
        if ok:
            cx, cy, th = x_c, y_c, th_c
    ok, cx, cy, th, beta = track_gn_crossing(px, py, g, cx, cy, th, half_widths_px, sigma_px,
                                             iterations, tol_px, model)
    if not ok:
        return FIT_SINGULAR, np.nan, np.nan, nan_th, np.nan, np.nan
    m_sum = m_sq = gm = 0.0
    for j in range(n_near):
        m_sum += model[j]
        m_sq += model[j] * model[j]
        gm += g[j] * model[j]
    cov = gm - g_sum * m_sum / n_core
    var_g = g_sq - g_sum * g_sum / n_core
    var_m = m_sq - m_sum * m_sum / n_core
    ncc = cov / math.sqrt(var_g * var_m) if var_g > 0.0 and var_m > 0.0 else 0.0
    return 0, cx, cy, th, beta, ncc


@njit(cache=True)
def _median(v: np.ndarray) -> float:
    """np.median's value: the middle one, or the mean of the middle two (order statistics,
    by `_kth_in_place` on a copy: the same numbers as a sort gives, where the insertion
    sort of a band's few hundred values cost ~15 us a call); NaN for no values. (np.sort's
    compiled code would cost seconds to compile for nothing gained here.)"""
    n = v.shape[0]
    if n == 0:
        return np.nan
    s = v.copy()
    k = n // 2
    upper = _kth_in_place(s, k)
    if n % 2:
        return upper
    lower = s[0]  # (the largest of those left below the k-th)
    for i in range(1, k):
        if s[i] > lower:
            lower = s[i]
    return 0.5 * (lower + upper)


@njit(cache=True)
def _upper_median(v: np.ndarray) -> float:
    """The element of rank n // 2 (np.partition(v, n // 2)[n // 2]), by `_kth_in_place` on
    a copy, as `_median` (finite values)."""
    return _kth_in_place(v.copy(), v.shape[0] // 2)


@njit(cache=True)
def track_read_rim(gray: np.ndarray, cx: float, cy: float, e: np.ndarray,
                   line_dirs_q: np.ndarray, clear_rad: float, gamma: float, n_rays: int,
                   samples_q: np.ndarray, n_inside: int, n_outside: int, rim_q0: float,
                   rim_dq: float, arm_min_q: float, arm_side_rad: float, tol_px: float,
                   tol_q: float, min_ray_contrast: float
                   ) -> tuple[bool, float, float, float, float, float, float, float]:
    """detect_track.read_rim's reading: `n_rays` rays from (cx, cy) equally spaced in the
    ellipse's frame (p = c + E q, `e` E row by row), those further than `clear_rad` from
    every line direction (either way along it), sampled at `samples_q` radii (n_inside
    inside, n_outside outside, then across the rim from rim_q0 by rim_dq); and each arm
    and its two sides (arm_side_rad either way) past arm_min_q. Each ray's rim where the
    grey crosses half-way in light between its inside and outside; the rays within
    tol_px or tol_q of their median are on it. (ok, radius_q, its sigma, the fraction of
    rays on the rim, squareness, disc DN, background DN, the arms' excess DN); not ok if
    fewer than 8 rays read a rim."""
    fail = (False, np.nan, np.nan, np.nan, np.nan, np.nan, np.nan, np.nan)
    half_turn = n_rays // 2
    ray_step = 2.0 * math.pi / n_rays
    clear = np.ones(n_rays, dtype=np.bool_)
    h = clear_rad / ray_step
    n_lines = line_dirs_q.shape[0]
    for i in range(n_lines):
        c = line_dirs_q[i] / ray_step
        c -= half_turn * math.floor(c / half_turn)  # (modulo half a turn)
        for kk in range(math.ceil(c - h), math.floor(c + h) + 1):
            kh = ((kk % half_turn) + half_turn) % half_turn
            clear[kh] = False
            clear[kh + half_turn] = False
    n_kept = 0
    for kk in range(n_rays):
        if clear[kk]:
            n_kept += 1
    if n_kept < 8:
        return fail
    a, b, c_, d = e[0], e[1], e[2], e[3]
    n_s = samples_q.shape[0]
    n_rim = n_s - n_inside - n_outside
    # the arms: each line's two arms and their sides, summed past arm_min_q
    n_arm_cols = 0
    for s in range(n_s):
        if samples_q[s] >= arm_min_q:
            n_arm_cols += 1
    arm_excess = 0.0
    if n_lines > 0:
        excess = np.empty(2 * n_lines)
        for i in range(n_lines):
            for half in range(2):
                sums = np.zeros(3)
                for side in range(3):
                    t = line_dirs_q[i] + half * math.pi \
                        + (0.0, arm_side_rad, -arm_side_rad)[side]
                    dx = a * math.cos(t) + b * math.sin(t)
                    dy = c_ * math.cos(t) + d * math.sin(t)
                    for s in range(n_s):
                        if samples_q[s] >= arm_min_q:
                            sums[side] += bilinear(gray, cx + dx * samples_q[s],
                                                   cy + dy * samples_q[s])
                excess[2 * i + half] = sums[0] - 0.5 * (sums[1] + sums[2])
        arm_excess = _median(excess) / n_arm_cols
    inside = np.empty(n_kept)
    outside = np.empty(n_kept)
    rim = np.empty((n_kept, n_rim))
    px_per_q = np.empty(n_kept)
    c4, s4 = np.empty(n_kept), np.empty(n_kept)
    r = 0
    for kk in range(n_rays):
        if not clear[kk]:
            continue
        t = kk * ray_step
        co, sn = math.cos(t), math.sin(t)
        dx, dy = a * co + b * sn, c_ * co + d * sn
        px_per_q[r] = math.hypot(dx, dy)
        c4[r], s4[r] = math.cos(4.0 * t), math.sin(4.0 * t)
        v_in = v_out = 0.0
        for s in range(n_s):
            v = bilinear(gray, cx + dx * samples_q[s], cy + dy * samples_q[s])
            if s < n_inside:
                v_in += v
            elif s < n_inside + n_outside:
                v_out += v
            else:
                rim[r, s - n_inside - n_outside] = v
        inside[r], outside[r] = v_in / n_inside, v_out / n_outside
        r += 1
    disc_dn, bg_dn = _median(inside), _median(outside)
    if not bg_dn > disc_dn:
        return fail
    radius = np.full(n_kept, np.nan)
    n_ok = 0
    for r in range(n_kept):
        if not outside[r] - inside[r] > min_ray_contrast * (bg_dn - disc_dn):
            continue
        # half-way in light between the two (the camera's gamma undone), in DN
        mid = 255.0 * (0.5 * ((inside[r] / 255.0) ** gamma + (outside[r] / 255.0) ** gamma)
                       ) ** (1.0 / gamma)
        j = 0
        while j < n_rim and not rim[r, j] > mid:
            j += 1
        if j == 0 or j == n_rim:
            continue
        lo, hi = rim[r, j - 1], rim[r, j]
        radius[r] = rim_q0 + rim_dq * (j - 1 + (mid - lo) / (hi - lo))
        n_ok += 1
    if n_ok < 8:
        return fail
    ok_radii = np.empty(n_ok)
    n_ok = 0
    for r in range(n_kept):
        if not math.isnan(radius[r]):
            ok_radii[n_ok] = radius[r]
            n_ok += 1
    r_med = _upper_median(ok_radii)
    n = 0
    r_sum = 0.0
    on = np.zeros(n_kept, dtype=np.bool_)
    for r in range(n_kept):
        if not math.isnan(radius[r]) \
                and abs(radius[r] - r_med) < max(tol_q, tol_px / px_per_q[r]):
            on[r] = True
            n += 1
            r_sum += radius[r]
    if n < 8:
        return fail
    r0 = r_sum / n
    res2 = cc = ss = 0.0
    for r in range(n_kept):
        if on[r]:
            res = radius[r] - r0
            res2 += res * res
            cc += c4[r] * res
            ss += s4[r] * res
    square = 2.0 * math.hypot(cc, ss) / n
    sigma = math.sqrt(res2 / max(n - 1, 1) / n)
    return True, r0, sigma, n / n_kept, square / r0, disc_dn, bg_dn, arm_excess


@njit(cache=True)
def _root(parent: NDArray, i: int) -> int:
    """The root of element i (a run, or a gap between runs) in a union-find forest (with
    path halving)."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def mask_regions(mask: NDArray, size_lo: float, size_hi: float, grown_px: float,
                 eroded_px: float, ar_min: float, ar_max: float, max_runs: int) -> NDArray:
    """The 8-connected regions of a mask (nonzero: dark) whose size and aspect may be a
    disc's: a row (x, y, w, h, own pixel count, then the moments of the region with its
    holes filled, in its box's coordinates: m00, m10, m01, mu20, mu11, mu02, as
    `filled_region_moments` computes them) for each region whose size (box's longer side
    - grown_px + 2 eroded_px) is in size_lo..size_hi, whose aspect w / h (eq. 4.6) is in
    ar_min..ar_max and whose box is 3 px or more each way; in raster order of the
    regions' first pixels, reversed (cv2.findContours' order of their outer contours,
    which the ranking's ties keep). The regions come from the mask's runs of dark
    pixels, each row's runs joined to the touching runs of the row above (union-find):
    one pass over the mask, where cv2.findContours, a boundingRect a region and numpy's
    filters over them cost ~10 Python calls a region; the filled moments from the
    region's runs (`_filled_run_moments`), where a flood of its box a region cost a call
    each. `max_runs`: at least the mask's number of runs (its count of dark pixels will
    do)."""
    h, w = mask.shape
    # (room for all the runs, allocated once: arrays grown inside the loop would make
    # numba count their references on every access, 10x slower; and no more than that:
    # a frame-sized allocation a call cost more than the pass)
    cap = min(max(max_runs, 1), h * ((w + 1) // 2))
    r_x0 = np.empty(cap, np.int64)  # the runs: first x, last x + 1, row
    r_x1 = np.empty(cap, np.int64)
    r_y = np.empty(cap, np.int64)
    parent = np.empty(cap, np.int64)
    # (8 pixels at a time where the rows are whole words: most of a mask is not dark)
    flat = mask.ravel()
    wide = w % 8 == 0
    words = flat.view(np.uint64) if wide else np.zeros(1, np.uint64)
    n = 0
    prev_lo = prev_hi = 0  # the previous row's runs
    for y in range(h):
        row = mask[y]
        row_lo = n
        j = prev_lo  # the first run above that may touch the current one
        x = 0
        base = y * w
        while x < w:
            if wide and (x & 7) == 0 and words[(base + x) >> 3] == 0:
                x += 8
                continue
            if row[x] == 0:
                x += 1
                continue
            xs = x
            while x < w and row[x] != 0:
                x += 1
            r_x0[n], r_x1[n], r_y[n], parent[n] = xs, x, y, n
            # 8-connected: a run above touches it if it spans xs - 1 .. x (inclusive)
            while j < prev_hi and r_x1[j] < xs:
                j += 1
            k = j
            while k < prev_hi and r_x0[k] <= x:
                a, b = _root(parent, k), _root(parent, n)
                if a != b:  # (the earlier run's root: a region's root is its first run)
                    if a < b:
                        parent[b] = a
                    else:
                        parent[a] = b
                k += 1
            # (the last run above this one touched may touch the next run too)
            if k > j:
                j = k - 1
            n += 1
        prev_lo, prev_hi = row_lo, n
    # each region's box and pixel count, on its root (its first run)
    bx0 = np.empty(n, np.int64)
    bx1 = np.empty(n, np.int64)
    by1 = np.empty(n, np.int64)
    area = np.zeros(n, np.int64)
    for i in range(n):
        p = _root(parent, i)
        parent[i] = p
        if p == i:
            bx0[i], bx1[i], by1[i] = r_x0[i], r_x1[i], r_y[i]
        else:
            bx0[p] = min(bx0[p], r_x0[i])
            bx1[p] = max(bx1[p], r_x1[i])
            by1[p] = max(by1[p], r_y[i])
        area[p] += r_x1[i] - r_x0[i]
    kept = np.zeros(n, np.bool_)
    rows = 0
    for i in range(n):
        if parent[i] != i:
            continue
        bw, bh = float(bx1[i] - bx0[i]), float(by1[i] - r_y[i] + 1)
        size = max(bw, bh) - grown_px + 2.0 * eroded_px
        ar = bw / bh
        if (size >= size_lo and size <= size_hi and ar >= ar_min and ar <= ar_max
                and bw >= 3.0 and bh >= 3.0):
            kept[i] = True
            rows += 1
    # each kept region's runs in raster order: a list from head[root] through nxt
    head = np.full(n, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    for i in range(n - 1, -1, -1):
        if kept[parent[i]]:
            nxt[i] = head[parent[i]]
            head[parent[i]] = i
    out = np.empty((rows, 11))
    row_i = 0
    for i in range(n - 1, -1, -1):
        if not kept[i]:
            continue
        bw, bh = bx1[i] - bx0[i], by1[i] - r_y[i] + 1
        out[row_i, 0], out[row_i, 1], out[row_i, 2], out[row_i, 3] = bx0[i], r_y[i], bw, bh
        out[row_i, 4] = area[i]
        m = _filled_run_moments(r_x0, r_x1, r_y, head[i], nxt, bx0[i], r_y[i], bw, bh)
        for c in range(6):
            out[row_i, 5 + c] = m[c]
        row_i += 1
    return out


# ------------------------------------------------ Levenberg-Marquardt (vision.least_squares)

@njit(cache=True)
def _dot(a: NDArray, b: NDArray) -> float:
    s = 0.0
    for i in range(len(a)):
        s += a[i] * b[i]
    return s


@njit(cache=True)
def _normal(jac: NDArray, r: NDArray) -> tuple[NDArray, NDArray]:
    """J^T J and J^T r."""
    n, p = jac.shape
    jtj = np.zeros((p, p))
    grad = np.zeros(p)
    for k in range(n):
        for i in range(p):
            v = jac[k, i]
            grad[i] += v * r[k]
            for j in range(i, p):
                jtj[i, j] += v * jac[k, j]
    for i in range(p):
        for j in range(i):
            jtj[i, j] = jtj[j, i]
    return jtj, grad


@njit(cache=True)
def _damped_step(jtj: NDArray, grad: NDArray, lam: float) -> tuple[NDArray, bool]:
    """least_squares.levenberg_marquardt's step: -(J^T J + lam (diag(J^T J) + floor))^-1
    J^T r by Gaussian elimination with partial pivoting, and False where a pivot is 0 (as
    np.linalg.solve's LAPACK gesv fails: a singular system)."""
    p = len(grad)
    a = jtj.copy()
    b = -grad
    for i in range(p):
        a[i, i] += lam * (jtj[i, i] + DIAGONAL_FLOOR)
    return b, _solve_in_place(a, b, _ZERO_PIVOT)


@njit(cache=True)
def lines_fit_lm(pts: NDArray, g_c: NDArray, x0: NDArray, half_widths: NDArray,
                 sigma: float, iterations: int, lambda_min: float, converged_px: float,
                 converged_rad: float) -> tuple[NDArray, float]:
    """vision.detect_fit.fit_lines' Levenberg-Marquardt (vision.least_squares.
    levenberg_marquardt, the same steps, damping and stops) over `lines_fit_model`, in
    one call instead of ~10 numpy calls a try: the parameters (cx, cy, angles) at the
    lowest cost found and the model's gain beta there."""
    x = x0.copy()
    r, jac, extra = lines_fit_model(pts, g_c, x, half_widths, sigma)
    cost = _dot(r, r)
    lam = LAMBDA_START
    for _ in range(iterations):
        jtj, grad = _normal(jac, r)
        taken = False
        done = False
        for _ in range(TRIES_PER_STEP):
            step, ok = _damped_step(jtj, grad, lam)
            if not ok:
                return x, extra
            trial = x + step
            rn, jn, en = lines_fit_model(pts, g_c, trial, half_widths, sigma)
            cn = _dot(rn, rn)
            if cn < cost:
                x, r, jac, extra, cost = trial, rn, jn, en, cn
                lam = max(lam / LAMBDA_DOWN, lambda_min)
                taken = True
                done = abs(step[0]) < converged_px and abs(step[1]) < converged_px
                for i in range(2, len(step)):
                    done = done and abs(step[i]) < converged_rad
                break
            lam *= LAMBDA_UP
        if not taken or done:
            break
    return x, extra


@njit(cache=True)
def disc_fit_lm(pix: NDArray, lin: NDArray, sw: NDArray, bg: NDArray, u_mat: NDArray,
                sv: NDArray, theta0: NDArray, r0: NDArray, jac0: NDArray, x0: NDArray,
                near_idx: NDArray, edges: NDArray, bar_shift: NDArray,
                half_kappa_bar: NDArray, has_lines: bool, iterations: int,
                lambda_min: float, blur_lo_px: float, blur_hi_px: float,
                converged_px: float, converged_scale: float, converged_blur_px: float
                ) -> tuple[NDArray, NDArray, NDArray, NDArray, float, int]:
    """vision.disc_diameter._levenberg_marquardt (vision.least_squares.
    levenberg_marquardt over `disc_model`, the blur clamped to blur_lo_px..blur_hi_px, the
    same steps, damping and stops) in one call, from theta0 and `disc_model`'s r0, jac0,
    x0 there: (theta, residuals, projected Jacobian, light levels, cost, status): status
    0 fitted, 1 a singular step (no fit), 2 a normal matrix `disc_model` could not invert
    (the caller then fits with the numpy form, which takes its least-squares solution
    there)."""
    theta, r, jac, x = theta0.copy(), r0, jac0, x0
    cost = _dot(r, r)
    lam = LAMBDA_START
    for _ in range(iterations):
        jtj, grad = _normal(jac, r)
        taken = False
        done = False
        for _ in range(TRIES_PER_STEP):
            step, ok = _damped_step(jtj, grad, lam)
            if not ok:
                return theta, r, jac, x, cost, 1
            trial = theta + step
            trial[4] = min(max(trial[4], blur_lo_px), blur_hi_px)
            rn, jn, xn, ok = disc_model(pix, lin, sw, bg, u_mat, sv, trial, near_idx, edges,
                                        bar_shift, half_kappa_bar, has_lines, True)
            if not ok:
                return theta, r, jac, x, cost, 2
            cn = _dot(rn, rn)
            if cn < cost:
                theta, r, jac, x, cost = trial, rn, jn, xn, cn
                lam = max(lam / LAMBDA_DOWN, lambda_min)
                taken = True
                done = (abs(step[0]) < converged_px and abs(step[1]) < converged_px
                        and abs(step[2]) < converged_scale
                        and abs(step[3]) < converged_scale
                        and abs(step[4]) < converged_blur_px)
                break
            lam *= LAMBDA_UP
        if not taken or done:
            break
    return theta, r, jac, x, cost, 0


@njit(cache=True)
def disc_problem(pix: NDArray, lin: NDArray, sw: NDArray, lin_img: NDArray, x0: int, y0: int,
                 sel: NDArray, cx: float, cy: float, fill_u: NDArray, fill_axes: NDArray,
                 u_mat: NDArray, sv: NDArray, s0: float, s1: float, sigma0: float,
                 lx: float, ly: float, neg_sin: NDArray, cos_t: NDArray,
                 half_widths: NDArray, bar_ends: bool, edge_px: int, agree_floor: float
                 ) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray, NDArray,
                            NDArray, bool]:
    """vision.disc_diameter._Problem's set-up (its __init__ with _Window.background) in one
    pass over the band `sel`: the band's pixels, light, weights and background, the pixels
    near the lines (indices into the band), their offsets to the bars' edges (2 x bars, M),
    the bars' ends' inward shift and half the curvature there (zeros unless `bar_ends`),
    and False where the fill's ellipse is singular (the caller then takes the numpy form).
    The fill's ellipse is fill_u diag(fill_axes) (`_columns_scaled`), the model's E0 = u_mat
    diag(sv), its scales (s0, s1); the lines cross at (lx, ly) at angles whose -sin and cos
    are given, `half_widths` their half-widths (px). Plain products where numpy's are
    BLAS's (the fill's quadratic form, the curvature's frame), and libm's erf and exp for
    scipy's and numpy's: the values agree to their last bits."""
    n = sel.shape[0]
    pix_s = np.empty((n, 2))
    lin_s = np.empty(n)
    sw_s = np.empty(n)
    px = np.empty(n, np.int64)
    py = np.empty(n, np.int64)
    for i in range(n):
        k = sel[i]
        pix_s[i, 0], pix_s[i, 1] = pix[k, 0], pix[k, 1]
        lin_s[i], sw_s[i] = lin[k], sw[k]
        px[i], py[i] = int(pix[k, 0]), int(pix[k, 1])
    n_bars = neg_sin.shape[0]
    empty_m = np.zeros(0, np.int64)
    # the background (`_Window.background`): rows' and columns' fills weighed by how well
    # each line's two ends agree
    _, qf, ok = _columns_scaled(fill_u, fill_axes[0], fill_axes[1])
    if not ok:
        return (pix_s, lin_s, sw_s, lin_s.copy(), empty_m, np.zeros((2 * n_bars, 0)),
                np.zeros(0), np.zeros(0), False)
    q00 = qf[0, 0] * qf[0, 0] + qf[1, 0] * qf[1, 0]
    q11 = qf[0, 1] * qf[0, 1] + qf[1, 1] * qf[1, 1]
    q01 = qf[0, 0] * qf[0, 1] + qf[1, 0] * qf[1, 1]
    v_r, d_r, inside = line_fill(lin_img, x0, y0, px, py, cx, cy, q00, q11, q01, 0, edge_px)
    v_c, d_c, _ = line_fill(lin_img, y0, x0, py, px, cy, cx, q11, q00, q01, 1, edge_px)
    n_out = 0
    for i in range(n):
        n_out += not inside[i]
    ref_vals = np.empty(n_out if n_out > 0 else n)
    m = 0
    for i in range(n):
        if n_out == 0 or not inside[i]:
            ref_vals[m] = lin_s[i]
            m += 1
    ref = _median(ref_vals)
    floor2 = (agree_floor * ref) * (agree_floor * ref)
    bg = np.empty(n)
    for i in range(n):
        if inside[i]:
            w_r = 1.0 / (d_r[i] * d_r[i] + floor2)
            w_c = 1.0 / (d_c[i] * d_c[i] + floor2)
            bg[i] = (w_r * v_r[i] + w_c * v_c[i]) / (w_r + w_c)
        else:
            bg[i] = lin_s[i]
    # the pixels near the lines (within LINE_REACH_SIGMAS of the widest blur a fit takes)
    reach = 4.0 * max(sigma0, 1.0) + 1.0
    near = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        dl0, dl1 = pix_s[i, 0] - lx, pix_s[i, 1] - ly
        for b in range(n_bars):
            if abs(neg_sin[b] * dl0 + cos_t[b] * dl1) <= half_widths[b] + reach:
                near[m] = i
                m += 1
                break
    near_idx = near[:m].copy()
    edges = np.empty((2 * n_bars, m))
    shift = np.zeros(m)
    half_kappa = np.zeros(m)
    a0, a1 = sv[0] * s0, sv[1] * s1
    for j in range(m):
        i = near_idx[j]
        dl0, dl1 = pix_s[i, 0] - lx, pix_s[i, 1] - ly
        for b in range(n_bars):
            dist = neg_sin[b] * dl0 + cos_t[b] * dl1
            edges[b, j] = half_widths[b] - dist
            edges[n_bars + b, j] = half_widths[b] + dist
        if n_bars > 0 and bar_ends:
            # the curvature at the pixel's angle on the problem's first ellipse, and the
            # bars' end moment m there (`_curvature`, `_bar_end_moment`)
            dx, dy = pix_s[i, 0] - cx, pix_s[i, 1] - cy
            q0 = (dx * u_mat[0, 0] + dy * u_mat[1, 0]) / a0
            q1 = (dx * u_mat[0, 1] + dy * u_mat[1, 1]) / a1
            rq = max(math.hypot(q0, q1), 1e-9)
            ct, st = q0 / rq, q1 / rq
            kap = a0 * a1 / max((a0 * st) ** 2 + (a1 * ct) ** 2, 1e-18) ** 1.5
            hk = 0.5 * kap
            kz = _SQRT2 * sigma0
            num = 0.0
            z_sum = 0.0
            for b in range(n_bars):
                e1, e2 = edges[b, j], edges[n_bars + b, j]
                z1, z2 = e1 / kz, e2 / kz
                num += e1 * math.exp(-z2 * z2) + e2 * math.exp(-z1 * z1)
                z_sum += _erf(z1) + _erf(z2)
            z_sum *= 0.5
            moment = sigma0 ** 2 - sigma0 * num / (_SQRT_2PI * max(z_sum, 1e-9))
            half_kappa[j] = hk
            shift[j] = hk * moment
    return pix_s, lin_s, sw_s, bg, near_idx, edges, shift, half_kappa, True


@njit(cache=True)
def disc_fit_round(pix: NDArray, lin: NDArray, sw: NDArray, lin_img: NDArray, x0: int,
                   y0: int, theta0: NDArray, e0_inv: NDArray, band_px: float, max_band_px: int,
                   min_band_px: int, fill_u: NDArray, fill_sv: NDArray, fill_px: float,
                   u_mat: NDArray, sv: NDArray, sigma0: float, lx: float, ly: float,
                   neg_sin: NDArray, cos_t: NDArray, half_widths: NDArray, edge_px: int,
                   agree_floor: float, iterations: int, lambda_min: float,
                   blur_lo_px: float, blur_hi_px: float, converged_px: float,
                   converged_scale: float, converged_blur_px: float
                   ) -> tuple[int, NDArray, NDArray, NDArray, NDArray, float, NDArray]:
    """One round of vision.disc_diameter.fit_diameter in one call: the band about the rim
    of c + E0 diag(s) q at theta0 = (cx, cy, s1, s2, sigma) (`rim_band`), its problem
    (`disc_problem`, the fill's ellipse fill_u diag(fill_sv s + fill_px)), the model there
    (`disc_model`) and the fit from it (`disc_fit_lm`): (status, theta, residuals,
    projected Jacobian, light levels, cost, the band's background); status 0 fitted, 1 a
    singular step (no fit), 2 a matrix the compiled forms cannot invert (the caller takes
    the numpy form), 3 fewer than min_band_px pixels in the band (no fit)."""
    cx, cy, s0, s1 = theta0[0], theta0[1], theta0[2], theta0[3]
    none = np.zeros(0)
    # (pix the window's grid, lin_img's pixels in raster order: rim_band's band by its rows'
    # spans, `rim_band_grid`)
    band = rim_band_grid(x0, y0, lin_img.shape[1], lin_img.shape[0], cx, cy, e0_inv[0, 0],
                         e0_inv[0, 1], e0_inv[1, 0], e0_inv[1, 1], s0, s1, -band_px, band_px,
                         max_band_px)
    if band.shape[0] < min_band_px:
        return 3, theta0, none, np.zeros((0, 5)), none, 0.0, none
    fill_axes = np.array([fill_sv[0] * s0 + fill_px, fill_sv[1] * s1 + fill_px])
    pix_s, lin_s, sw_s, bg, near_idx, edges, shift, half_kappa, ok = disc_problem(
        pix, lin, sw, lin_img, x0, y0, band, cx, cy, fill_u, fill_axes, u_mat, sv, s0, s1,
        sigma0, lx, ly, neg_sin, cos_t, half_widths, True, edge_px, agree_floor)
    if not ok:
        return 2, theta0, none, np.zeros((0, 5)), none, 0.0, none
    has_lines = neg_sin.shape[0] > 0
    r, jac, x, ok = disc_model(pix_s, lin_s, sw_s, bg, u_mat, sv, theta0, near_idx, edges,
                               shift, half_kappa, has_lines, True)
    if not ok:
        return 2, theta0, none, np.zeros((0, 5)), none, 0.0, none
    th, r, jac, x, cost, status = disc_fit_lm(
        pix_s, lin_s, sw_s, bg, u_mat, sv, theta0, r, jac, x, near_idx, edges, shift,
        half_kappa, has_lines, iterations, lambda_min, blur_lo_px, blur_hi_px,
        converged_px, converged_scale, converged_blur_px)
    return status, th, r, jac, x, cost, bg


@njit(cache=True)
def rim_inliers(p: NDArray, ecx: float, ecy: float, w_ax: float, h_ax: float, th: float,
                keep: NDArray) -> tuple[NDArray, NDArray, NDArray, int, bool, NDArray]:
    """One rejection step of vision.detect_pattern._rim_ellipse after cv2.fitEllipse's
    ellipse (centre, full axes, angle `th` rad): the points' q and radial residuals
    (`rim_residuals`), the points within ~1 px of it (|residual| under max(0.06, 1 / the
    minor semi-axis)), how many, whether those are `keep`, and they as float32 points
    (the next fit's input)."""
    q, resid = rim_residuals(p, ecx, ecy, w_ax, h_ax, th)
    tol = max(0.06, 1.0 / (0.5 * min(w_ax, h_ax)))
    n = p.shape[0]
    new_keep = np.empty(n, np.bool_)
    n_keep = 0
    same = True
    for i in range(n):
        k = abs(resid[i]) < tol
        new_keep[i] = k
        n_keep += k
        same = same and k == keep[i]
    pts = np.empty((n_keep, 2), np.float32)
    m = 0
    for i in range(n):
        if new_keep[i]:
            pts[m, 0], pts[m, 1] = np.float32(p[i, 0]), np.float32(p[i, 1])
            m += 1
    return q, resid, new_keep, n_keep, same, pts


@njit(cache=True)
def rim_squareness(q: NDArray, resid: NDArray, near_max: float, min_points: int
                   ) -> tuple[NDArray, NDArray, float]:
    """vision.detect_pattern._rim_ellipse's squareness in one pass: of the rim points
    within `near_max` radii of the ellipse (at least `min_points`, else none and 0), their
    angles about it and residuals, and twice the amplitude of the residuals' 4th angular
    harmonic by the uniform-sampling means. (Sums in order where numpy's are pairwise,
    and libm's cos and sin: the squareness agrees to its last bits.)"""
    n = resid.shape[0]
    n_near = 0
    for i in range(n):
        n_near += abs(resid[i]) < near_max
    if n_near < min_points:
        return np.zeros(0), np.zeros(0), 0.0
    phi = np.empty(n_near)
    rr = np.empty(n_near)
    m = 0
    total = 0.0
    for i in range(n):
        if abs(resid[i]) < near_max:
            phi[m] = math.atan2(q[i, 1], q[i, 0])
            rr[m] = resid[i]
            total += resid[i]
            m += 1
    mean = total / n_near
    c4 = 0.0
    s4 = 0.0
    for j in range(n_near):
        r_n = rr[j] - mean
        c4 += r_n * math.cos(4.0 * phi[j])
        s4 += r_n * math.sin(4.0 * phi[j])
    return phi, rr, 2.0 * math.hypot(c4 / n_near, s4 / n_near)


@njit(cache=True)
def _lines_at(pix: NDArray, rq: NDArray, reach_q: float, cx: float, cy: float,
              thetas: NDArray, half_widths: NDArray, sigma: float) -> NDArray:
    """vision.detect_fit.lines_within (erf edges): the lines' brightness where rq <=
    reach_q, 0 beyond (`lines_brightness`'s sums)."""
    n = pix.shape[0]
    k = 1.0 / (math.sqrt(2.0) * sigma)
    sins, coss = np.sin(thetas), np.cos(thetas)
    out = np.zeros(n)
    for i in range(n):
        if rq[i] <= reach_q:
            out[i] = _bars_light(pix[i, 0] - cx, pix[i, 1] - cy, sins, coss, half_widths, k)
    return out


@njit(cache=True)
def cross_fit(pix: NDArray, g: NDArray, q: NDArray, rq: NDArray, cx: float, cy: float,
              e_mat: NDArray, n_lines: int, half_width_q: float, reach_q: float,
              sigma: float, core_q: float, turn_lo_q: float, turn_hi_q: float,
              ncc_min: float, pad_px: float, min_fit_px: int, iterations: int,
              lambda_min: float, converged_px: float, converged_rad: float,
              max_shift_px: float
              ) -> tuple[int, float, NDArray, NDArray, NDArray, NDArray, NDArray, NDArray]:
    """vision.detect_pattern._fit_cross_numpy in one call (the lines' template through
    the ellipse (cx, cy) + E q, eq. 4.7 of it on the core, the crossing fitted to the
    pixels near its lines, the lines' model where the fit is taken): (status, the
    template's ncc, its angles, the half-widths, the fitted crossing, its angles, the
    lines' model over the window, each line's bar in that model (`_lines_and_bars_at`)
    where the fit is taken, else none (no rows)); status 0 the template's ncc under
    ncc_min (no fit), 1 the fit not taken (the rim's centre and the template's lines), 2
    taken. (The turn's sums and the 2 x 2
    inverse as loops where numpy's are BLAS's and LAPACK's: the angles agree to their
    last bits.)"""
    n = pix.shape[0]
    thetas, half_widths = _template_lines(g, q, rq, e_mat, n_lines, half_width_q, turn_lo_q,
                                          turn_hi_q)
    lines = _lines_at(pix, rq, reach_q, cx, cy, thetas, half_widths, sigma)
    no_bars = np.zeros((0, n_lines))
    # eq. 4.7 of the template on the core (vision.detect_fit.ncc)
    n_core = 0
    sx = 0.0
    sy = 0.0
    for i in range(n):
        if rq[i] < core_q:
            n_core += 1
            sx += g[i]
            sy += lines[i]
    ncc_t = 0.0
    if n_core >= 4:
        mx, my = sx / n_core, sy / n_core
        sxx = 0.0
        syy = 0.0
        sxy = 0.0
        for i in range(n):
            if rq[i] < core_q:
                xd, yd = g[i] - mx, lines[i] - my
                sxx += xd * xd
                syy += yd * yd
                sxy += xd * yd
        den = math.sqrt(sxx * syy)
        ncc_t = sxy / den if den > 0 else 0.0
    c_fit = np.array([cx, cy])
    if ncc_t < ncc_min:
        return 0, ncc_t, thetas, half_widths, c_fit, thetas.copy(), lines, no_bars
    # the fit on the core's pixels near the lines (their bands widened by pad_px), or on
    # the whole core where fewer than min_fit_px are
    near, n_near = _near_lines(pix, rq, core_q, cx, cy, thetas, half_widths, pad_px)
    if n_near < min_fit_px:
        n_near = n_core
        for i in range(n):
            near[i] = rq[i] < core_q
    x, beta = _lines_fit_on(pix, g, near, n_near, cx, cy, thetas, half_widths, sigma,
                            iterations, lambda_min, converged_px, converged_rad)
    th_fit = x[2:].copy()
    if beta > 0 and math.hypot(x[0] - cx, x[1] - cy) < max_shift_px:
        c_fit[0], c_fit[1] = x[0], x[1]
        lines_fit, bars_fit = _lines_and_bars_at(pix, rq, reach_q, x[0], x[1], th_fit,
                                                half_widths, sigma)
        return 2, ncc_t, thetas, half_widths, c_fit, th_fit, lines_fit, bars_fit
    return 1, ncc_t, thetas, half_widths, c_fit, th_fit, lines, no_bars


@njit(cache=True)
def dedupe_kept(ctr: NDArray, covs: NDArray) -> NDArray:
    """vision.detect_regions.dedupe's greedy pass: for regions in rank order (centres
    (N, 2), second-moment covariances (N, 2, 2)), whether each is kept: not within 0.3 of
    its own minor radius (2 sqrt(lambda_min)) of a kept one's centre with a trace within
    a factor e^0.5 of it. The same terms as the numpy form's all-pairs arrays, only the
    pairs the pass looks up."""
    n = ctr.shape[0]
    rad = np.empty(n)
    log_tr = np.empty(n)
    for i in range(n):
        tr = covs[i, 0, 0] + covs[i, 1, 1]
        det = covs[i, 0, 0] * covs[i, 1, 1] - covs[i, 0, 1] * covs[i, 0, 1]
        lam_min = 0.5 * tr - math.sqrt(max(0.25 * tr * tr - det, 0.0))
        rad[i] = 2.0 * math.sqrt(max(lam_min, 1e-9))
        log_tr[i] = math.log(max(tr, 1e-12))
    kept = np.zeros(n, np.bool_)
    for i in range(n):
        same = False
        for k in range(i):
            if kept[k] and math.hypot(ctr[k, 0] - ctr[i, 0], ctr[k, 1] - ctr[i, 1]) \
                    <= 0.3 * rad[i] and abs(log_tr[i] - log_tr[k]) <= 0.5:
                same = True
                break
        kept[i] = not same
    return kept


@njit(cache=True)
def q_coords(pix: NDArray, cx: float, cy: float, a: float, b: float, c: float, d: float
             ) -> tuple[NDArray, NDArray]:
    """The pixels (N, 2) in the frame of the ellipse p = (cx, cy) + E q, E = [[a, b], [c,
    d]]: q (N, 2) and |q| (N,) (vision.detect_fit.q_coords_numpy's operations, in its
    order: the same values to the bit), where numpy's seven calls over a verification
    window cost ~10x the arithmetic."""
    n = pix.shape[0]
    q = np.empty((n, 2))
    rq = np.empty(n)
    det = a * d - b * c
    # (over flat views of the (N, 2) arrays, q and then |q| in a loop each: the compiler
    # vectorises these, not the one loop over 2-d indices, ~3x the time; the same
    # operations, so the same values)
    p_flat = np.ascontiguousarray(pix).reshape(-1)
    q_flat = q.reshape(-1)
    for i in range(n):
        dx = p_flat[2 * i] - cx
        dy = p_flat[2 * i + 1] - cy
        q_flat[2 * i] = (d * dx - b * dy) / det
        q_flat[2 * i + 1] = (a * dy - c * dx) / det
    for i in range(n):
        q0, q1 = q_flat[2 * i], q_flat[2 * i + 1]
        rq[i] = math.sqrt(q0 * q0 + q1 * q1)
    return q, rq


@njit(cache=True)
def local_peaks(img: NDArray, pts: NDArray, half_px: int) -> NDArray:
    """The points (N, 2: x, y, whole px, as cv2.findNonZero gives them) where `img` is at
    least its maximum over the (2 half_px + 1)^2 square about them (clipped to the image:
    cv2.dilate's border), in their order, as float64 (M, 2): the local-maximum test of
    vision.detect_candidates._points on the few points that pass its lift test, instead
    of a dilation and two passes over the whole image."""
    h, w = img.shape
    out = np.empty((pts.shape[0], 2))
    n = 0
    for i in range(pts.shape[0]):
        x, y = pts[i, 0], pts[i, 1]
        v = img[y, x]
        peak = True
        for yy in range(max(0, y - half_px), min(h, y + half_px + 1)):
            for xx in range(max(0, x - half_px), min(w, x + half_px + 1)):
                if img[yy, xx] > v:
                    peak = False
                    break
            if not peak:
                break
        if peak:
            out[n, 0], out[n, 1] = x, y
            n += 1
    return out[:n]


@njit(cache=True)
def _pairwise_sum_f32(v: NDArray, lo: int, n: int) -> np.float32:
    """The float32 sum of v[lo:lo + n] (n <= 128) in numpy's order (its pairwise
    summation: eight running sums, then a tree), so a kernel's sums are numpy's to the
    bit."""
    if n < 8:
        res = np.float32(0.0)
        for i in range(n):
            res = np.float32(res + v[lo + i])
        return res
    r0, r1, r2, r3 = v[lo], v[lo + 1], v[lo + 2], v[lo + 3]
    r4, r5, r6, r7 = v[lo + 4], v[lo + 5], v[lo + 6], v[lo + 7]
    i = 8
    while i < n - (n % 8):
        j = lo + i
        r0, r1, r2, r3 = r0 + v[j], r1 + v[j + 1], r2 + v[j + 2], r3 + v[j + 3]
        r4, r5, r6, r7 = r4 + v[j + 4], r5 + v[j + 5], r6 + v[j + 6], r7 + v[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res = np.float32(res + v[lo + i])
        i += 1
    return res


@njit(cache=True)
def ring_core_quantiles(g: NDArray, rq: NDArray, ring_lo: float, ring_hi: float,
                        core_hi: float, ps_core: NDArray, ps_ring: NDArray
                        ) -> tuple[int, int, NDArray, NDArray]:
    """The pixels' grey levels `g` in the core (rq < core_hi) and on the ring (ring_lo <
    rq < ring_hi): their counts and nearest-rank quantiles at ps_core and ps_ring
    (vision.detect_fit.quantiles': rank round(p (n - 1)), rounded half to even as Python
    rounds; order statistics, so the same values whatever the selection), in one pass,
    where numpy's masks, gathers and partitions cost ~10 calls. The grey levels of an
    8-bit image counted by level in that pass (`_counted_quantiles`: no copies, no
    partitions); any other value met, the sets gathered and partitioned. NaN quantiles
    where a set is empty."""
    n = g.shape[0]
    core_counts = np.zeros(GREY_LEVELS, np.int64)
    ring_counts = np.zeros(GREY_LEVELS, np.int64)
    n_core = 0
    n_ring = 0
    whole = True
    for i in range(n):
        r = rq[i]
        in_ring = r > ring_lo and r < ring_hi
        in_core = r < core_hi
        if in_ring or in_core:
            v = g[i]
            if not _is_grey_level(v):
                whole = False
                break
            if in_ring:
                ring_counts[int(v)] += 1
                n_ring += 1
            if in_core:
                core_counts[int(v)] += 1
                n_core += 1
    if whole:
        return (n_core, n_ring, _counted_quantiles(core_counts, n_core, ps_core),
                _counted_quantiles(ring_counts, n_ring, ps_ring))
    core = np.empty(n)
    ring = np.empty(n)
    n_core = 0
    n_ring = 0
    for i in range(n):
        r = rq[i]
        if r > ring_lo and r < ring_hi:
            ring[n_ring] = g[i]
            n_ring += 1
        if r < core_hi:
            core[n_core] = g[i]
            n_core += 1
    return (n_core, n_ring, _partitioned_quantiles(core[:n_core], ps_core),
            _partitioned_quantiles(ring[:n_ring], ps_ring))


@njit(cache=True)
def _nearest_rank_quantiles(vals: NDArray, ps: NDArray) -> NDArray:
    """`vals`' nearest-rank quantiles at `ps` (rank round(p (n - 1)), half to even); NaN
    where `vals` is empty. Counted by level where `vals` are all grey levels of an 8-bit
    image (`_grey_counts`), else by partitions."""
    counts, whole = _grey_counts(vals)
    if whole:
        return _counted_quantiles(counts, vals.shape[0], ps)
    return _partitioned_quantiles(vals, ps)


@njit(cache=True)
def _partitioned_quantiles(vals: NDArray, ps: NDArray) -> NDArray:
    """`_nearest_rank_quantiles` by a partition a quantile (any values)."""
    q = np.full(ps.shape[0], np.nan)
    last = vals.shape[0] - 1
    if last >= 0:
        for j in range(ps.shape[0]):
            k = min(last, max(0, int(round(ps[j] * last))))
            q[j] = np.partition(vals, k)[k]
    return q


@njit(cache=True)
def sector_medians(values: NDArray, sector: NDArray, default: float, min_count: int,
                   n_sectors: int) -> NDArray:
    """Each sector's median of `values` (its sector index 0..n_sectors-1 in `sector`):
    the middle value, or the mean of the middle two, as np.median gives them (order
    statistics: the same numbers whatever the sort); `default` where a sector has fewer
    than `min_count`. One counting pass and a selection a sector (`_median`), where
    numpy's lexsort, bincount and a loop cost ~10 calls."""
    counts = np.zeros(n_sectors, np.int64)
    for i in range(sector.shape[0]):
        counts[sector[i]] += 1
    starts = np.zeros(n_sectors + 1, np.int64)
    for k in range(n_sectors):
        starts[k + 1] = starts[k] + counts[k]
    fill = starts[:n_sectors].copy()
    grouped = np.empty(values.shape[0])
    for i in range(sector.shape[0]):
        grouped[fill[sector[i]]] = values[i]
        fill[sector[i]] += 1
    levels = np.full(n_sectors, default)
    for k in range(n_sectors):
        n = counts[k]
        if n >= min_count and n > 0:
            levels[k] = _median(grouped[starts[k]:starts[k + 1]])
    return levels


@njit(cache=True)
def ray_maps(cx: float, cy: float, dirs: NDArray, steps: NDArray, x0: float, y0: float
             ) -> tuple[NDArray, NDArray]:
    """cv2.remap's maps (float32, rays x steps) of rays from (cx, cy) along `dirs` (R, 2,
    px per step unit) at `steps`, less the patch's origin (x0, y0): cx + dx s - x0, in
    float64 then rounded, as numpy's broadcast and astype do (`_rim_ellipse`'s maps)."""
    n, m = dirs.shape[0], steps.shape[0]
    mx = np.empty((n, m), np.float32)
    my = np.empty((n, m), np.float32)
    for i in range(n):
        for j in range(m):
            mx[i, j] = cx + dirs[i, 0] * steps[j] - x0
            my[i, j] = cy + dirs[i, 1] * steps[j] - y0
    return mx, my


@njit(cache=True)
def ring_maps(pts: NDArray, rx_px: float, ry_px: float, ox: NDArray, oy: NDArray
              ) -> tuple[NDArray, NDArray]:
    """cv2.remap's maps (float32, N x n) of the rings about each point (N, 2): x + rx_px
    ox, y + ry_px oy, in float64 then rounded, as numpy's broadcast and astype do."""
    n_pts, n = pts.shape[0], ox.shape[0]
    mx = np.empty((n_pts, n), np.float32)
    my = np.empty((n_pts, n), np.float32)
    for i in range(n_pts):
        for j in range(n):
            mx[i, j] = pts[i, 0] + rx_px * ox[j]
            my[i, j] = pts[i, 1] + ry_px * oy[j]
    return mx, my


@njit(cache=True)
def ring_harmonic(ring: NDArray, cos_k: NDArray, sin_k: NDArray, n_angles: int
                  ) -> tuple[NDArray, NDArray]:
    """vision.detect_candidates._ring_harmonic_numpy's amplitude and share (float32, to
    the bit) from the rings' samples (uint8, N x n, cv2.remap's): each ring (n_angles
    samples) less its mean, the harmonic's cos and sin sums and the power, each float32
    step rounded as numpy rounds it and each sum in numpy's order. One loop over a
    point's samples instead of ~12 numpy passes over a frame's thousands of points."""
    n_pts, n = ring.shape
    if n == _ONE_RING and n_angles == _ONE_RING:
        return _one_ring_harmonic(ring, cos_k, sin_k)
    amp = np.empty(n_pts, np.float32)
    share = np.empty(n_pts, np.float32)
    r = np.empty(n, np.float32)
    prod = np.empty(n, np.float32)
    count = np.float32(n_angles)
    for i in range(n_pts):
        for j in range(n):
            r[j] = ring[i, j]
        for lo in range(0, n, n_angles):
            mean = np.float32(_pairwise_sum_f32(r, lo, n_angles) / count)
            for j in range(lo, lo + n_angles):
                r[j] = np.float32(r[j] - mean)
        for j in range(n):
            prod[j] = np.float32(r[j] * cos_k[j])
        re = _pairwise_sum_f32(prod, 0, n)
        for j in range(n):
            prod[j] = np.float32(r[j] * sin_k[j])
        im = _pairwise_sum_f32(prod, 0, n)
        for j in range(n):
            prod[j] = np.float32(r[j] * r[j])
        power = np.float32(_pairwise_sum_f32(prod, 0, n) + np.float32(1e-6))
        f2 = np.float32(np.float32(re * re) + np.float32(im * im))
        amp[i] = np.float32(np.float32(np.float32(2.0) * np.sqrt(f2)) / np.float32(n))
        share[i] = np.float32(np.float32(np.float32(2.0) * f2)
                              / np.float32(np.float32(n) * power))
    return amp, share


_ONE_RING = 16  # samples of one ring (detect_candidates.CROSS_RING_ANGLES): its fast path


@njit(cache=True)
def _sum16(x0: float, x1: float, x2: float, x3: float, x4: float, x5: float, x6: float,
           x7: float, x8: float, x9: float, x10: float, x11: float, x12: float, x13: float,
           x14: float, x15: float) -> float:
    """The sum of 16 float32 values in numpy's pairwise order (`_pairwise_sum_f32` at n =
    16: eight running sums x_k + x_(k+8), then their tree)."""
    return (((x0 + x8) + (x1 + x9)) + ((x2 + x10) + (x3 + x11))) \
        + (((x4 + x12) + (x5 + x13)) + ((x6 + x14) + (x7 + x15)))


@njit(cache=True)
def _one_ring_harmonic(ring: NDArray, cos_k: NDArray, sin_k: NDArray
                       ) -> tuple[NDArray, NDArray]:
    """`ring_harmonic` of one ring of _ONE_RING samples a point (the small path's coarse
    pass and the crossing-led search's middle-ring test: ~2000-5500 points a frame): the
    same float32 steps in the same order, the samples and sums held in registers rather
    than in scratch arrays (~3.5x faster)."""
    n_pts = ring.shape[0]
    amp = np.empty(n_pts, np.float32)
    share = np.empty(n_pts, np.float32)
    n = np.float32(_ONE_RING)
    c0, c1, c2, c3, c4, c5, c6, c7 = cos_k[0], cos_k[1], cos_k[2], cos_k[3], cos_k[4], \
        cos_k[5], cos_k[6], cos_k[7]
    c8, c9, c10, c11, c12, c13, c14, c15 = cos_k[8], cos_k[9], cos_k[10], cos_k[11], \
        cos_k[12], cos_k[13], cos_k[14], cos_k[15]
    s0, s1, s2, s3, s4, s5, s6, s7 = sin_k[0], sin_k[1], sin_k[2], sin_k[3], sin_k[4], \
        sin_k[5], sin_k[6], sin_k[7]
    s8, s9, s10, s11, s12, s13, s14, s15 = sin_k[8], sin_k[9], sin_k[10], sin_k[11], \
        sin_k[12], sin_k[13], sin_k[14], sin_k[15]
    for i in range(n_pts):
        v0, v1, v2, v3 = np.float32(ring[i, 0]), np.float32(ring[i, 1]), \
            np.float32(ring[i, 2]), np.float32(ring[i, 3])
        v4, v5, v6, v7 = np.float32(ring[i, 4]), np.float32(ring[i, 5]), \
            np.float32(ring[i, 6]), np.float32(ring[i, 7])
        v8, v9, v10, v11 = np.float32(ring[i, 8]), np.float32(ring[i, 9]), \
            np.float32(ring[i, 10]), np.float32(ring[i, 11])
        v12, v13, v14, v15 = np.float32(ring[i, 12]), np.float32(ring[i, 13]), \
            np.float32(ring[i, 14]), np.float32(ring[i, 15])
        m = np.float32(_sum16(v0, v1, v2, v3, v4, v5, v6, v7, v8, v9, v10, v11, v12, v13,
                              v14, v15) / n)
        d0, d1, d2, d3 = v0 - m, v1 - m, v2 - m, v3 - m
        d4, d5, d6, d7 = v4 - m, v5 - m, v6 - m, v7 - m
        d8, d9, d10, d11 = v8 - m, v9 - m, v10 - m, v11 - m
        d12, d13, d14, d15 = v12 - m, v13 - m, v14 - m, v15 - m
        re = _sum16(d0 * c0, d1 * c1, d2 * c2, d3 * c3, d4 * c4, d5 * c5, d6 * c6, d7 * c7,
                    d8 * c8, d9 * c9, d10 * c10, d11 * c11, d12 * c12, d13 * c13, d14 * c14,
                    d15 * c15)
        im = _sum16(d0 * s0, d1 * s1, d2 * s2, d3 * s3, d4 * s4, d5 * s5, d6 * s6, d7 * s7,
                    d8 * s8, d9 * s9, d10 * s10, d11 * s11, d12 * s12, d13 * s13, d14 * s14,
                    d15 * s15)
        power = np.float32(_sum16(d0 * d0, d1 * d1, d2 * d2, d3 * d3, d4 * d4, d5 * d5,
                                  d6 * d6, d7 * d7, d8 * d8, d9 * d9, d10 * d10, d11 * d11,
                                  d12 * d12, d13 * d13, d14 * d14, d15 * d15)
                           + np.float32(1e-6))
        f2 = np.float32(np.float32(re * re) + np.float32(im * im))
        amp[i] = np.float32(np.float32(np.float32(2.0) * np.sqrt(f2)) / n)
        share[i] = np.float32(np.float32(np.float32(2.0) * f2) / np.float32(n * power))
    return amp, share


@njit(cache=True)
def _bar(dist: float, hw: float, k: float) -> float:
    """One blurred bar's brightness at `dist` from its axis (k = 1 / (sqrt 2 sigma)), as
    `lines_brightness` takes it: 1 - (1 - bar)."""
    return 1.0 - (1.0 - 0.5 * (_erf((hw - dist) * k) + _erf((hw + dist) * k)))


@njit(cache=True)
def cross_checks(pix: NDArray, g: NDArray, q: NDArray, rq: NDArray, lines: NDArray,
                 cx: float, cy: float, thetas: NDArray, half_widths: NDArray, sigma: float,
                 disc_dn: float, arm_q_lo: float, arm_q_hi: float, arm_hw_px: float,
                 arm_hw_frac: float, min_arm_px: int, outer_q: float, core_q: float,
                 sector_bounds: NDArray, reach_q: float, wide_factor: float,
                 bars: NDArray) -> tuple[float, int, NDArray, NDArray, NDArray, NDArray, float]:
    """vision.detect_pattern's four per-pixel tests of the fitted lines in one pass over
    the verification window (their numpy forms: `_weakest_arm_share`,
    `_weakest_outer_arm`, `_lightest_sector_darkness`, `_wide_lines_gain`), where numpy
    takes ~120 calls for them: (the weakest arm's share; the outer arms' least squares:
    pixel count, normal matrix and right side; the sectors' normal matrix and right side;
    eq. 4.7 of the core against the lines at `wide_factor` times their width). Sums in
    loop order, not numpy's pairwise order (the last bits of the fits may differ; the
    arms' sums are of whole grey levels, exact either way). `bars`: each line's bar
    where rq <= reach_q (`_lines_and_bars_at`'s, (n, lines)), its values to the bit, if
    the cross fit's; with no rows, each computed. The outer arms' normal sums add only
    the row's nonzero entries (the rest add +0: the same sums)."""
    n = g.shape[0]
    has_bars = bars.shape[0] == n
    n_lines = thetas.shape[0]
    k = 1.0 / (math.sqrt(2.0) * sigma)
    sins, coss = np.sin(thetas), np.cos(thetas)
    wide_hws = wide_factor * half_widths  # (the wide lines' test's bars)
    # the arms' sums (line l, side 0: ahead of the crossing, 1: behind)
    arm_sum = np.zeros((n_lines, 2))
    arm_cnt = np.zeros((n_lines, 2), np.int64)
    on_px = np.empty(n_lines)
    for b in range(n_lines):
        on_px[b] = max(arm_hw_px, arm_hw_frac * half_widths[b])
    # the outer arms' model: [1, the crossing's light within outer_q, each arm beyond]
    n_out = 2 + 2 * n_lines
    ata_o = np.zeros((n_out, n_out))
    atg_o = np.zeros(n_out)
    row = np.empty(n_out)
    nz = np.empty(n_out, np.int64)  # (the row's entries that can be nonzero)
    n_disc = 0
    # the sectors' model: [each sector's level x (1 - lines), the lines' light x lines]
    n_sec = sector_bounds.shape[0]
    ata_s = np.zeros((n_sec + 1, n_sec + 1))
    atg_s = np.zeros(n_sec + 1)
    # the wide lines on the core's pixels (eq. 4.7 after the pass)
    wide = np.empty(n)
    g_core = np.empty(n)
    n_core = 0
    two_pi = 2.0 * math.pi
    for i in range(n):
        r = rq[i]
        if r >= 1.0:
            continue
        dx, dy = pix[i, 0] - cx, pix[i, 1] - cy
        gi = g[i]
        in_ring = r > arm_q_lo and r < arm_q_hi
        outer = r >= outer_q
        row[0] = 1.0
        row[1] = 0.0
        for b in range(n_lines):
            along = coss[b] * dx + sins[b] * dy
            signed = -sins[b] * dx + coss[b] * dy
            if in_ring and abs(signed) <= on_px[b]:
                if along > 0:
                    arm_sum[b, 0] += gi
                    arm_cnt[b, 0] += 1
                elif along < 0:
                    arm_sum[b, 1] += gi
                    arm_cnt[b, 1] += 1
            one = bars[i, b] if has_bars and r <= reach_q else _bar(signed, half_widths[b], k)
            row[1] = max(row[1], one)
            ahead = along > 0
            row[2 + 2 * b] = one if outer and ahead else 0.0
            row[3 + 2 * b] = one if outer and not ahead else 0.0
        nz[0] = 0
        n_nz = 1
        if outer:
            row[1] = 0.0
            for b in range(n_lines):
                nz[n_nz] = 2 + 2 * b if row[2 + 2 * b] != 0.0 else 3 + 2 * b
                n_nz += 1
        else:
            nz[1] = 1
            n_nz = 2
        for ja in range(n_nz):
            a = nz[ja]
            atg_o[a] += row[a] * gi
            for jc in range(n_nz):
                c = nz[jc]
                ata_o[a, c] += row[a] * row[c]
        n_disc += 1
        if r < core_q:
            li = lines[i]
            phi = math.atan2(q[i, 1], q[i, 0]) % two_pi
            s = 0  # (np.searchsorted's left side: the first bound >= phi, wrapped)
            while s < n_sec and sector_bounds[s] < phi:
                s += 1
            s = s % n_sec
            off = 1.0 - li
            ata_s[s, s] += off * off
            ata_s[s, n_sec] += off * li
            ata_s[n_sec, n_sec] += li * li
            atg_s[s] += off * gi
            atg_s[n_sec] += li * gi
            w = 0.0
            if r <= reach_q:
                w = _bars_light(dx, dy, sins, coss, wide_hws, k)
            wide[n_core] = w
            g_core[n_core] = gi
            n_core += 1
    for s in range(n_sec):
        ata_s[n_sec, s] = ata_s[s, n_sec]
    share = 1.0
    few = False
    total = 0.0
    weakest = math.inf
    for b in range(n_lines):
        for side in range(2):
            if arm_cnt[b, side] < min_arm_px:
                few = True
            else:
                v = arm_sum[b, side] / arm_cnt[b, side] - disc_dn
                total += v
                weakest = min(weakest, v)
    if not few and n_lines > 0:
        mean = total / (2 * n_lines)
        share = weakest / mean if mean > 0 else 1.0
    ncc_wide = 0.0
    if n_core >= 4:
        mx = 0.0
        my = 0.0
        for j in range(n_core):
            mx += g_core[j]
            my += wide[j]
        mx /= n_core
        my /= n_core
        sxy = 0.0
        sxx = 0.0
        syy = 0.0
        for j in range(n_core):
            xd, yd = g_core[j] - mx, wide[j] - my
            sxy += xd * yd
            sxx += xd * xd
            syy += yd * yd
        den = math.sqrt(sxx * syy)
        ncc_wide = sxy / den if den > 0 else 0.0
    return share, n_disc, ata_o, atg_o, ata_s, atg_s, ncc_wide


@njit(cache=True)
def line_extension_diffs(pix: NDArray, g: NDArray, cx: float, cy: float, lx: float, ly: float,
                         rq: NDArray, rq_max: float, thetas: NDArray, half_widths: NDArray,
                         band_from_px: float, band_to_px: float, band_to_radii: float,
                         min_side_px: int) -> NDArray:
    """vision.detect_fit.line_extension_numpy's arms' differences (DN, in its order: each
    line, ahead then behind the crossing (lx, ly); arms with too few pixels left out) in
    one pass over the pixels past the rim (1 < rq <= rq_max) about the ellipse's centre
    (cx, cy), where numpy takes ~60 calls: the same values (sums of the arms' and sides'
    grey levels, each divided by its count once)."""
    n_lines = thetas.shape[0]
    sins, coss = np.sin(thetas), np.cos(thetas)
    # per line and side (0: ahead, 1: behind): on the arm, beside it, beside it on the
    # positive and the negative side of the line
    sums = np.zeros((n_lines, 2, 4))
    cnts = np.zeros((n_lines, 2, 4), np.int64)
    on_px = np.empty(n_lines)
    side_lo = np.empty(n_lines)
    side_hi = np.empty(n_lines)
    for b in range(n_lines):
        on_px[b] = max(1.0, half_widths[b])
        side_lo[b] = on_px[b] + 1.5
        side_hi[b] = on_px[b] + 1.5 + max(3.0, 2 * half_widths[b])
    for i in range(g.shape[0]):
        r = rq[i]
        if not (r > 1.0 and r <= rq_max):
            continue
        px, py = pix[i, 0], pix[i, 1]
        r_all = math.hypot(px - cx, py - cy) / r
        out_px = (r - 1.0) * r_all
        if not (out_px >= band_from_px and out_px <= max(band_to_px, band_to_radii * r_all)):
            continue
        dx, dy = px - lx, py - ly
        gi = g[i]
        for b in range(n_lines):
            along = coss[b] * dx + sins[b] * dy
            signed = -sins[b] * dx + coss[b] * dy
            across = abs(signed)
            if along > 0:
                side = 0
            elif along < 0:
                side = 1
            else:
                continue
            if across <= on_px[b]:
                sums[b, side, 0] += gi
                cnts[b, side, 0] += 1
            elif across > side_lo[b] and across <= side_hi[b]:
                sums[b, side, 1] += gi
                cnts[b, side, 1] += 1
                h = 2 if signed > 0 else (3 if signed < 0 else -1)
                if h > 0:
                    sums[b, side, h] += gi
                    cnts[b, side, h] += 1
    diffs = np.empty(2 * n_lines)
    n = 0
    for b in range(n_lines):
        for side in range(2):
            if cnts[b, side, 0] < 2 or cnts[b, side, 1] < 4:
                continue
            on_mean = sums[b, side, 0] / cnts[b, side, 0]
            diff = on_mean - sums[b, side, 1] / cnts[b, side, 1]
            if diff < 0 and min(cnts[b, side, 2], cnts[b, side, 3]) >= min_side_px:
                diff = min(0.0, max(on_mean - sums[b, side, 2] / cnts[b, side, 2],
                                    on_mean - sums[b, side, 3] / cnts[b, side, 3]))
            diffs[n] = diff
            n += 1
    return diffs[:n]


@njit(cache=True)
def rim_ncc(g: NDArray, q: NDArray, rq: NDArray, lines: NDArray, i00: float, i01: float,
            i10: float, i11: float, disc_dn: float, background_dn: float, ramp_px: float,
            sizes: NDArray, band_lo: float, band_hi: float, ring_lo: float, ring_hi: float,
            off_lines: float, n_sectors: int, min_count: int) -> float:
    """vision.detect_pattern._rim_ncc_numpy in two passes over the verification window
    (E^-1 = [[i00, i01], [i10, i11]]): the ring's sector medians (`sector_medians`), then
    eq. 4.7 of the band's pixels against the disc's antialiased outline at each of
    `sizes`, the best; numpy's ~40 calls in one. Sums in loop order (the last bits of the
    correlation may differ from numpy's pairwise sums and BLAS products)."""
    n = g.shape[0]
    ring_vals = np.empty(n)
    ring_sec = np.empty(n, np.int64)
    band = np.empty(n, np.int64)
    n_ring = 0
    n_band = 0
    two_pi = 2.0 * math.pi
    for i in range(n):
        r = rq[i]
        if lines[i] >= off_lines:
            continue
        if r > ring_lo and r < ring_hi:
            s = int((math.atan2(q[i, 1], q[i, 0]) + math.pi) / two_pi * n_sectors)
            ring_vals[n_ring] = g[i]
            ring_sec[n_ring] = min(s, n_sectors - 1)
            n_ring += 1
        if r > band_lo and r < band_hi:
            band[n_band] = i
            n_band += 1
    sec_bg = sector_medians(ring_vals[:n_ring], ring_sec[:n_ring], background_dn, min_count,
                            n_sectors)
    if n_band < 4:
        return 0.0
    gb = np.empty(n_band)
    bgb = np.empty(n_band)
    scale = np.empty(n_band)  # px per unit of q across the rim
    rb = np.empty(n_band)
    mean_g = 0.0
    for j in range(n_band):
        i = band[j]
        q0, q1 = q[i, 0], q[i, 1]
        r = max(rq[i], 1e-9)
        gx = (q0 * i00 + q1 * i10) / r
        gy = (q0 * i01 + q1 * i11) / r
        s = int((math.atan2(q1, q0) + math.pi) / two_pi * n_sectors)
        bgb[j] = sec_bg[min(s, n_sectors - 1)]
        scale[j] = 1.0 / max(math.hypot(gx, gy), 1e-9)
        rb[j] = rq[i]
        gb[j] = g[i]
        mean_g += g[i]
    mean_g /= n_band
    sxx = 0.0
    for j in range(n_band):
        sxx += (gb[j] - mean_g) * (gb[j] - mean_g)
    model = np.empty(n_band)
    best = -1.0
    for size in sizes:
        mean_m = 0.0
        for j in range(n_band):
            cov = min(max((size - rb[j]) * scale[j] / ramp_px + 0.5, 0.0), 1.0)
            model[j] = disc_dn + (bgb[j] - disc_dn) * (1.0 - cov)
            mean_m += model[j]
        mean_m /= n_band
        sxy = 0.0
        syy = 0.0
        for j in range(n_band):
            md = model[j] - mean_m
            sxy += (gb[j] - mean_g) * md
            syy += md * md
        den = math.sqrt(sxx * syy)
        best = max(best, sxy / den if den > 0 else 0.0)
    return best


_RIM_BAND_MARGIN = 1e-4  # rim_band's pre-test's relative margin (rounding is ~1e-16)


@njit(cache=True)
def _rim_band_prebounds(i00: float, i01: float, i10: float, i11: float, s0: float, s1: float,
                        lo_px: float, hi_px: float) -> tuple[float, float]:
    """rim_band's pre-test on |q|^2, (low, high), that takes no pixel the test leaves:
    |grad |q|| is at most the largest singular value of M = diag(1 / s) E0^-1 (grad = M^T
    q / |q|), so a pixel in the band has |1 - |q|| <= max(|lo|, |hi|) sigma_max(M); with a
    wide margin for rounding. It spares most of the window's pixels the two hypot and
    divisions (low -1: no inner bound)."""
    m00, m01, m10, m11 = i00 / s0, i01 / s0, i10 / s1, i11 / s1
    frob2 = m00 * m00 + m01 * m01 + m10 * m10 + m11 * m11
    det_m = m00 * m11 - m01 * m10
    sig2 = 0.5 * (frob2 + math.sqrt(max(frob2 * frob2 - 4.0 * det_m * det_m, 0.0)))
    reach = max(abs(lo_px), abs(hi_px)) * max(math.sqrt(sig2), 1e-12) \
        * (1.0 + _RIM_BAND_MARGIN) + _RIM_BAND_MARGIN
    rq2_hi = (1.0 + reach) ** 2 * (1.0 + _RIM_BAND_MARGIN)
    rq2_lo = (1.0 - reach) ** 2 * (1.0 - _RIM_BAND_MARGIN) if reach < 1.0 else -1.0
    return rq2_lo, rq2_hi


@njit(cache=True)
def _in_rim_band(dx: float, dy: float, i00: float, i01: float, i10: float, i11: float,
                 s0: float, s1: float, rq2_lo: float, rq2_hi: float, lo_px: float,
                 hi_px: float) -> bool:
    """Whether the pixel at (dx, dy) from the centre lies in rim_band's band: its |q|^2
    within the pre-test's bounds, then its signed distance inside the rim, (1 - |q|) /
    |grad |q||, within [lo_px, hi_px]."""
    q0 = (dx * i00 + dy * i01) / s0
    q1 = (dx * i10 + dy * i11) / s1
    rq2 = q0 * q0 + q1 * q1
    if rq2 > rq2_hi or rq2 < rq2_lo:
        return False
    rq = max(math.hypot(q0, q1), 1e-9)
    a, b = q0 / s0, q1 / s1
    gx = (a * i00 + b * i10) / rq
    gy = (a * i01 + b * i11) / rq
    dist = (1.0 - rq) / max(math.hypot(gx, gy), 1e-12)
    return dist >= lo_px and dist <= hi_px


@njit(cache=True)
def rim_band(pix: NDArray, cx: float, cy: float, i00: float, i01: float, i10: float,
             i11: float, s0: float, s1: float, lo_px: float, hi_px: float, max_px: int
             ) -> NDArray:
    """vision.disc_diameter._band_numpy in one pass: the pixels (indices into `pix`, N x 2)
    whose signed distance inside the rim of the ellipse (cx, cy) + E0 diag(s) q (E0^-1 =
    [[i00, i01], [i10, i11]]; to first order, `_rim_distance`'s (1 - |q|) / |grad |q||)
    lies in [lo_px, hi_px], every k-th of them where more than max_px (`_subsample`).
    Plain products where numpy's are BLAS's: a distance can differ in its last bits, so
    only a pixel within them of a bound could be taken or left otherwise."""
    n = pix.shape[0]
    idx = np.empty(n, np.int64)
    m = 0
    rq2_lo, rq2_hi = _rim_band_prebounds(i00, i01, i10, i11, s0, s1, lo_px, hi_px)
    for i in range(n):
        dx, dy = pix[i, 0] - cx, pix[i, 1] - cy
        if _in_rim_band(dx, dy, i00, i01, i10, i11, s0, s1, rq2_lo, rq2_hi, lo_px, hi_px):
            idx[m] = i
            m += 1
    if m > max_px:
        return idx[:m:int(math.ceil(m / max_px))].copy()
    return idx[:m].copy()


@njit(cache=True)
def off_lines_contrast(pix: NDArray, g: NDArray, rq: NDArray, cx: float, cy: float, a: float,
                       b: float, c: float, d: float, background_dn: float,
                       min_contrast_dn: float, core_q: float, turn_q_lo: float,
                       turn_q_hi: float, n_lines: int, half_width_q: float, reach_q: float,
                       ramp_px: float, off_lines: float, min_px: int, p: float) -> float:
    """vision.detect_pattern._off_lines_contrast_numpy in one pass over the core (rq <
    core_q) of the ellipse p = (cx, cy) + E q, E = [[a, b], [c, d]], and one over its
    pixels: the lines' turn from the 2n-th angular harmonic of the grey levels (turn_q_lo
    < rq < turn_q_hi; vision.detect_fit.line_template's), their linear-ramp template
    (ramp_px wide; `lines_within`'s fast form), then the background less the p-quantile
    (nearest rank) of the core's grey levels off the lines (template < off_lines), -inf
    with fewer than min_px of them or no core pixel dark enough; numpy's ~45 calls in
    one. Sums in loop order (the turn's last bits may differ: a gate's value)."""
    n = g.shape[0]
    idx = np.empty(n, np.int64)
    n_core = 0
    g_min = math.inf
    for i in range(n):
        if rq[i] < core_q:
            idx[n_core] = i
            n_core += 1
            g_min = min(g_min, g[i])
    if n_core == 0 or background_dn - g_min < min_contrast_dn:
        return -math.inf
    det = a * d - b * c
    harm = 2 * n_lines
    n_sel = 0
    g_sum = 0.0
    for j in range(n_core):
        r = rq[idx[j]]
        if r < turn_q_hi and r > turn_q_lo:
            g_sum += g[idx[j]]
            n_sel += 1
    g_mean = g_sum / n_sel if n_sel > 0 else 0.0
    s_sin = 0.0
    s_cos = 0.0
    for j in range(n_core):
        i = idx[j]
        r = rq[i]
        if r < turn_q_hi and r > turn_q_lo:
            dx, dy = pix[i, 0] - cx, pix[i, 1] - cy
            ang = harm * math.atan2((a * dy - c * dx) / det, (d * dx - b * dy) / det)
            zw = g[i] - g_mean
            s_sin += zw * math.sin(ang)
            s_cos += zw * math.cos(ang)
    beta0 = math.atan2(s_sin, s_cos) / harm
    sins = np.empty(n_lines)
    coss = np.empty(n_lines)
    hws = np.empty(n_lines)
    for k in range(n_lines):
        bk = beta0 + k * math.pi / n_lines
        cb, sb = math.cos(bk), math.sin(bk)
        th = math.atan2(c * cb + d * sb, a * cb + b * sb)
        sins[k], coss[k] = math.sin(th), math.cos(th)
        # (E^-T (-sin, cos): the line's normal in q seen in the image)
        hws[k] = half_width_q / math.hypot((-d * sb - c * cb) / det, (b * sb + a * cb) / det)
    free = np.empty(n_core)
    n_free = 0
    for j in range(n_core):
        i = idx[j]
        part = 0.0
        if rq[i] <= reach_q:
            dx, dy = pix[i, 0] - cx, pix[i, 1] - cy
            for k in range(n_lines):
                dist = abs(-sins[k] * dx + coss[k] * dy)
                part = max(part, min(max((hws[k] - dist) / ramp_px + 0.5, 0.0), 1.0))
        if part < off_lines:
            free[n_free] = g[i]
            n_free += 1
    if n_free < min_px:
        return -math.inf
    return background_dn - _nearest_rank_quantiles(free[:n_free], np.array([p]))[0]


# ----------------------------------------------------------------- indep: the outline test
# (vision.detect_square: a detection's outline, disc or square; numpy forms there)


# _side_of's eight sides from q's signs and its larger coordinate, without atan2, where
# q is farther from every side's bound (the axes, the diagonals) than this share of |q0|
# + |q1| (an angle of ~1e-9 rad): atan2's and the formula's rounding (~1e-15 of a side)
# cannot carry the angle across a bound there, so both give the same side; nearer, atan2
# decides
_OCTANT_MARGIN = 1e-9


@njit(cache=True)
def _side_of(q0: float, q1: float, n_sides: int) -> int:
    """The side (sector 0..n_sides-1) of a point q of the ellipse's frame, by its angle:
    int((atan2(q1, q0) + pi) / 2 pi n_sides), at most n_sides - 1; for eight sides by
    comparisons off the sides' bounds (`_OCTANT_MARGIN`: the same side)."""
    if n_sides == 8:
        a0, a1 = abs(q0), abs(q1)
        margin = _OCTANT_MARGIN * (a0 + a1)
        if a0 > margin and a1 > margin and abs(a0 - a1) > margin:
            steep = a1 > a0  # (within 45 deg of the q1 axis)
            if q1 > 0.0:
                if q0 > 0.0:
                    return 5 if steep else 4
                return 6 if steep else 7
            if q0 > 0.0:
                return 2 if steep else 3
            return 1 if steep else 0
    k = int((math.atan2(q1, q0) + math.pi) / (2.0 * math.pi) * n_sides)
    return min(k, n_sides - 1)


@njit(cache=True)
def outline_sides(g: NDArray, q: NDArray, rq: NDArray, ring_lo: float, ring_hi: float,
                  core_q: float, n_sides: int, min_side_px: int, disc_p: float,
                  min_side_contrast: float) -> tuple[int, int, NDArray]:
    """vision.detect_square._outline_sides_numpy in one pass: the ring's (ring_lo < rq <
    ring_hi) and the core's (rq < core_q) pixel counts, and which of n_sides sides of
    the ring contrast with the disc (its median less the core's disc_p-quantile, nearest
    rank, at least min_side_contrast of the whole ring's median less it, that at least
    1; a side of fewer than min_side_px pixels is not seen)."""
    n = g.shape[0]
    ring = np.empty(n)
    side = np.empty(n, np.int64)
    core = np.empty(n)
    n_ring = 0
    n_core = 0
    for i in range(n):
        r = rq[i]
        if r > ring_lo and r < ring_hi:
            ring[n_ring] = g[i]
            side[n_ring] = _side_of(q[i, 0], q[i, 1], n_sides)
            n_ring += 1
        if r < core_q:
            core[n_core] = g[i]
            n_core += 1
    seen = np.zeros(n_sides, np.bool_)
    if n_ring == 0 or n_core == 0:
        return n_ring, n_core, seen
    levels = sector_medians(ring[:n_ring], side[:n_ring], -math.inf, min_side_px, n_sides)
    disc_dn = _nearest_rank_quantiles(core[:n_core], np.array([disc_p]))[0]
    ring_dn = _median(ring[:n_ring])  # (np.median's, by selection)
    bound = min_side_contrast * max(ring_dn - disc_dn, 1.0)
    for k in range(n_sides):
        seen[k] = levels[k] - disc_dn >= bound
    return n_ring, n_core, seen


@njit(cache=True)
def outline_band(pix: NDArray, q: NDArray, rq: NDArray, seen: NDArray, ia: float, ib: float,
                 ic: float, id_: float, inner_q: float, band_q: float, pad_px: float,
                 big_q: float, lcx: float, lcy: float, thetas: NDArray, clear_px: NDArray
                 ) -> tuple[NDArray, NDArray]:
    """vision.detect_square._outline_band_numpy in one pass: the outline's pixels (their
    indices) and their px per unit of |q| (1 / |grad
    |q||, E^-1 = [[ia, ib], [ic, id_]]): inner_q < rq < band_q, within pad_px past
    big_q's ellipse (to first order), on a side seen, and clear_px and more across every
    line (image angles thetas) through (lcx, lcy)."""
    n = rq.shape[0]
    n_sides = seen.shape[0]
    idx = np.empty(n, np.int64)
    ppq = np.empty(n)
    sins, coss = np.sin(thetas), np.cos(thetas)
    m = 0
    for i in range(n):
        r = rq[i]
        if not (r > inner_q and r < band_q):
            continue
        u0, u1 = q[i, 0] / r, q[i, 1] / r
        per_q = 1.0 / max(math.hypot(u0 * ia + u1 * ic, u0 * ib + u1 * id_), 1e-9)
        if (big_q - r) * per_q < -pad_px or not seen[_side_of(q[i, 0], q[i, 1], n_sides)]:
            continue
        dx, dy = pix[i, 0] - lcx, pix[i, 1] - lcy
        clear = True
        for k in range(thetas.shape[0]):
            if not abs(-sins[k] * dx + coss[k] * dy) > clear_px[k]:
                clear = False
                break
        if clear:
            idx[m] = i
            ppq[m] = per_q
            m += 1
    return idx[:m].copy(), ppq[:m].copy()


@njit(cache=True)
def _shape_rss(s: NDArray, j: int, yy: float) -> float:
    """Shape j's least residual sum of squares (vision.detect_square._residual_sums'
    closed form from its terms s[j]), NaN where its equations are singular."""
    s11, s12, s22, b1, b2 = s[j, 0], s[j, 1], s[j, 2], s[j, 3], s[j, 4]
    det = s11 * s22 - s12 * s12
    if not det > 1e-12 * s11 * s22:
        return math.nan
    return yy - ((s22 * b1 - s12 * b2) / det * b1 + (s11 * b2 - s12 * b1) / det * b2)


@njit(cache=True)
def _shape_sums(cover: NDArray, bg_w: NDArray, w: NDArray, y_w: NDArray, s: NDArray,
                j: int) -> None:
    """Shape j's 2 x 2 normal equations' terms over the pixels (s: shapes x 5), coverages
    `cover`."""
    s11 = s12 = s22 = b1 = b2 = 0.0
    for i in range(cover.shape[0]):
        a1 = bg_w[i] * (1.0 - cover[i])
        a2 = w[i] * cover[i]
        s11 += a1 * a1
        s12 += a1 * a2
        s22 += a2 * a2
        b1 += a1 * y_w[i]
        b2 += a2 * y_w[i]
    s[j, 0], s[j, 1], s[j, 2], s[j, 3], s[j, 4] = s11, s12, s22, b1, b2


@njit(cache=True)
def _disc_rss(rq: NDArray, per_ramp: NDArray, scale: float, bg_w: NDArray, w: NDArray,
              y_w: NDArray, yy: float, cover: NDArray, s: NDArray) -> float:
    """The disc |q| <= scale's least residual sum of squares (its coverages into `cover`,
    its terms into s[0])."""
    for i in range(rq.shape[0]):
        cover[i] = min(max((scale - rq[i]) * per_ramp[i] + 0.5, 0.0), 1.0)
    _shape_sums(cover, bg_w, w, y_w, s, 0)
    return _shape_rss(s, 0, yy)


@njit(cache=True)
def _square_rss(q0: NDArray, q1: NDArray, e_inv: NDArray, ramp_px: float, half_q: float,
                turn: float, bg_w: NDArray, w: NDArray, y_w: NDArray, yy: float,
                cover: NDArray, s: NDArray) -> float:
    """The square max(|u|, |v|) <= half_q, (u, v) q = (q0, q1) turned by `turn`, its edges
    ramps of ramp_px across (ramp_px |grad u| in q), least residual sum of squares
    (coverages into `cover`, terms into s[0]). (q's two columns as their own arrays: the
    coverages' loop is then vectorised, ~2x faster than over q's (N, 2) rows.)"""
    ct, st = math.cos(turn), math.sin(turn)
    inv_u = 1.0 / (ramp_px * math.hypot(ct * e_inv[0, 0] + st * e_inv[1, 0],
                                        ct * e_inv[0, 1] + st * e_inv[1, 1]))
    inv_v = 1.0 / (ramp_px * math.hypot(-st * e_inv[0, 0] + ct * e_inv[1, 0],
                                        -st * e_inv[0, 1] + ct * e_inv[1, 1]))
    for i in range(q0.shape[0]):
        u = abs(ct * q0[i] + st * q1[i])
        v = abs(-st * q0[i] + ct * q1[i])
        cover[i] = min(max((half_q - u) * inv_u + 0.5, 0.0), 1.0) \
            * min(max((half_q - v) * inv_v + 0.5, 0.0), 1.0)
    _shape_sums(cover, bg_w, w, y_w, s, 0)
    return _shape_rss(s, 0, yy)


@njit(cache=True)
def outline_rss(q: NDArray, rq: NDArray, per_ramp: NDArray, bg_w: NDArray, w: NDArray,
                y_w: NDArray, disc_scales: NDArray, square_scales: NDArray,
                square_turns: NDArray, half_side_q: float, e_inv: NDArray, ramp_px: float,
                scale_lo: float, scale_hi: float, disc_halvings: int, square_halvings: int
                ) -> tuple[float, float]:
    """vision.detect_square's disc and square searches over its pixels: the least weighted
    residual sum of squares of light = k B (1 - S) + a S, (k, a) by least squares, over
    the discs |q| <= s (S: a ramp of 1 / per_ramp across the rim) and over the squares
    max(|u|, |v|) <= half_side_q s, (u, v) q turned by psi (ramps of ramp_px across, E^-1
    = e_inv); (disc's, square's), NaN where none can be fitted. Each from its grid
    (disc_scales; square_scales x square_turns, evenly spaced), then its steps halved
    `*_halvings` times, the best's neighbours at each (the disc's two, the square's
    eight) tried, scales within scale_lo..scale_hi (`_outline_rss_numpy`'s search; sums
    in loop order and the ramps' division a product: the last bits differ)."""
    n = rq.shape[0]
    s = np.zeros((1, 5))
    cover = np.empty(n)
    q0, q1 = q[:, 0].copy(), q[:, 1].copy()
    yy = 0.0
    for i in range(n):
        yy += y_w[i] * y_w[i]
    best_disc, best_s = math.nan, math.nan
    for j in range(disc_scales.shape[0]):
        rss = _disc_rss(rq, per_ramp, disc_scales[j], bg_w, w, y_w, yy, cover, s)
        if not math.isnan(rss) and (math.isnan(best_disc) or rss < best_disc):
            best_disc, best_s = rss, disc_scales[j]
    step = disc_scales[1] - disc_scales[0] if disc_scales.shape[0] > 1 else 0.0
    for _ in range(disc_halvings if not math.isnan(best_disc) else 0):
        step *= 0.5
        centre = best_s
        for sign in (-1.0, 1.0):
            sc = centre + sign * step
            if sc < scale_lo or sc > scale_hi:
                continue
            rss = _disc_rss(rq, per_ramp, sc, bg_w, w, y_w, yy, cover, s)
            if not math.isnan(rss) and rss < best_disc:
                best_disc, best_s = rss, sc
    best_square, best_sc, best_t = math.nan, math.nan, math.nan
    for j in range(square_scales.shape[0]):
        for t in range(square_turns.shape[0]):
            rss = _square_rss(q0, q1, e_inv, ramp_px, half_side_q * square_scales[j],
                              square_turns[t], bg_w, w, y_w, yy, cover, s)
            if not math.isnan(rss) and (math.isnan(best_square) or rss < best_square):
                best_square, best_sc, best_t = rss, square_scales[j], square_turns[t]
    step_s = square_scales[1] - square_scales[0] if square_scales.shape[0] > 1 else 0.0
    step_t = square_turns[1] - square_turns[0] if square_turns.shape[0] > 1 else 0.0
    for _ in range(square_halvings if not math.isnan(best_square) else 0):
        step_s *= 0.5
        step_t *= 0.5
        c_s, c_t = best_sc, best_t
        for ds in (-1.0, 0.0, 1.0):
            sc = c_s + ds * step_s
            if sc < scale_lo or sc > scale_hi:
                continue
            for dt in (-1.0, 0.0, 1.0):
                if ds == 0.0 and dt == 0.0:
                    continue
                rss = _square_rss(q0, q1, e_inv, ramp_px, half_side_q * sc, c_t + dt * step_t,
                                  bg_w, w, y_w, yy, cover, s)
                if not math.isnan(rss) and rss < best_square:
                    best_square, best_sc, best_t = rss, sc, c_t + dt * step_t
    return best_disc, best_square


@njit(cache=True)
def _reflect_101(p: int, n: int) -> int:
    """Index `p` of a row or column of `n` pixels with OpenCV's default border (reflected
    without the edge pixel: cv::borderInterpolate's BORDER_REFLECT_101)."""
    if n == 1:
        return 0
    while p < 0 or p >= n:
        p = -p if p < 0 else 2 * n - 2 - p
    return p


@njit(cache=True)
def window_mosaic(img: NDArray, x0: NDArray, y0: NDArray, margin: int, w: int, cols: int
                  ) -> NDArray:
    """The w x w windows of `img` from (x0[i] - margin, y0[i] - margin), tiled `cols` a
    row into one uint8 image (window i at row i // cols, column i % cols; the rest 0),
    pixels off the image as OpenCV's default border: vision.detect_candidates.
    _fine_points_numpy's mosaic (a bordered copy of the whole frame, then a gather and a
    transpose) from the few windows' pixels alone."""
    n = x0.shape[0]
    rows = (n + cols - 1) // cols
    out = np.zeros((rows * w, cols * w), np.uint8)
    h_img, w_img = img.shape
    xs = np.empty(w, np.int64)
    for i in range(n):
        oy, ox = (i // cols) * w, (i % cols) * w
        for xx in range(w):
            xs[xx] = _reflect_101(x0[i] - margin + xx, w_img)
        for yy in range(w):
            sy = _reflect_101(y0[i] - margin + yy, h_img)
            for xx in range(w):
                out[oy + yy, ox + xx] = img[sy, xs[xx]]
    return out


@njit(cache=True)
def mosaic_peaks(lift: NDArray, sm: NDArray, x0: NDArray, y0: NDArray, margin: int, w: int,
                 cols: int, block: int, h_img: int, w_img: int, min_lift: float,
                 half_px: int) -> NDArray:
    """The image points (N, 2: x, y as float64, in raster order, each once) of the
    windows' blocks (`block` x `block` px from (x0[i], y0[i]), those inside the image)
    where the mosaic's `lift` exceeds `min_lift` and `sm` is at least its maximum over the
    (2 half_px + 1)^2 square (clipped to the mosaic, as `local_peaks`): vision.
    detect_candidates._fine_points_numpy's points without its index arrays."""
    n = x0.shape[0]
    hm, wm = sm.shape
    lin = np.empty(n * block * block, np.int64)
    k = 0
    for i in range(n):
        oy, ox = (i // cols) * w + margin, (i % cols) * w + margin
        for by in range(block):
            iy = y0[i] + by
            if iy < 0 or iy >= h_img:
                continue
            my = oy + by
            for bx in range(block):
                ix = x0[i] + bx
                mx = ox + bx
                if ix < 0 or ix >= w_img or not lift[my, mx] > min_lift:
                    continue
                v = sm[my, mx]
                peak = True
                for yy in range(max(0, my - half_px), min(hm, my + half_px + 1)):
                    for xx in range(max(0, mx - half_px), min(wm, mx + half_px + 1)):
                        if sm[yy, xx] > v:
                            peak = False
                            break
                    if not peak:
                        break
                if peak:
                    lin[k] = iy * w_img + ix
                    k += 1
    u = np.unique(lin[:k])  # (the blocks overlap)
    out = np.empty((u.shape[0], 2))
    for j in range(u.shape[0]):
        out[j, 0] = u[j] % w_img
        out[j, 1] = u[j] // w_img
    return out


# ------------------------------------------------ particle analysis (vision.detect_regions)

@njit(cache=True)
def area_mean(img: NDArray, s: int) -> NDArray:
    """`img` (uint8) reduced s times each way by s x s block means, as cv2.resize's
    INTER_AREA computes them where the size divides by s and s >= 3 (its integer-scale
    path: the block's sum times 1.f / (s * s) in float32, rounded half to even; at s = 2
    its SIMD path rounds half up instead). Each block row's column sums in one
    vectorised pass, then the blocks' sums: the scale-8 reduction of a 1280 x 960 frame
    cost OpenCV's generic loop ~3x this."""
    h, w = img.shape[0] // s, img.shape[1] // s
    out = np.empty((h, w), np.uint8)
    inv = np.float32(1.0) / np.float32(s * s)
    n = w * s
    cols = np.empty(n, np.int32)  # the block row's column sums
    for y in range(h):
        r0 = img[y * s]
        for x in range(n):
            cols[x] = r0[x]
        for dy in range(1, s):
            row = img[y * s + dy]
            for x in range(n):
                cols[x] += row[x]
        for xo in range(w):
            acc = 0
            for dx in range(s):
                acc += cols[xo * s + dx]
            out[y, xo] = np.uint8(np.rint(np.float32(acc) * inv))
    return out


# ------------------------------- the particle analysis' filled moments (vision.detect_regions)

@njit(cache=True)
def _sum_squares(t: int) -> int:
    """0^2 + 1^2 + ... + t^2 (0 for t = -1)."""
    return t * (t + 1) * (2 * t + 1) // 6


@njit(cache=True)
def _add_row_span_sums(sums: NDArray, a: int, b: int, yy: int) -> None:
    """Add to `sums` (int64: m00, m10, m01, m20, m11, m02) the raw moment sums of the pixels
    a .. b - 1 of row yy: a run of the region or a hole between its runs (whole numbers,
    exact)."""
    n = b - a
    sx = (a + b - 1) * n // 2
    sums[0] += n
    sums[1] += sx
    sums[2] += yy * n
    sums[3] += _sum_squares(b - 1) - _sum_squares(a - 1)
    sums[4] += yy * sx
    sums[5] += yy * yy * n


@njit(cache=True)
def _filled_run_moments(r_x0: NDArray, r_x1: NDArray, r_y: NDArray, first: int,
                        nxt: NDArray, x0: int, y0: int, w: int, h: int) -> NDArray:
    """The moments of one region with its holes filled, from its runs (the list from run
    `first` through `nxt`, in raster order; its box x0, y0, w, h): m00, m10, m01, mu20,
    mu11, mu02 in the box's coordinates, those of `filled_region_moments` to the bit.
    Filled: the region's runs and every gap between them (a row's run of the box's
    pixels that are not the region's) that no chain of gaps, each sharing a column with
    the next on the row above or below (4-connected), joins to the box's border. The
    sums are of whole numbers (exact in float64 in any order), each run's in closed form;
    the central moments are the flood's own formula."""
    # (room for every gap: a row has one more than it has runs)
    n_runs = 0
    j = first
    while j != -1:
        n_runs += 1
        j = nxt[j]
    cap = n_runs + h
    g_x0 = np.empty(cap, np.int64)
    g_x1 = np.empty(cap, np.int64)
    g_y = np.empty(cap, np.int64)
    parent = np.empty(cap + 1, np.int64)
    outside = cap  # (the box's border: the node every gap that touches it joins)
    parent[outside] = outside
    sums = np.zeros(6, np.int64)
    ng = 0
    prev_lo = prev_hi = 0
    j = first
    for yy in range(h):
        row_lo = ng
        k = prev_lo  # the first gap above that may share a column with the next one
        x = 0
        while True:
            if j != -1 and r_y[j] - y0 == yy:
                a, b = r_x0[j] - x0, r_x1[j] - x0
                _add_row_span_sums(sums, a, b, yy)
                j = nxt[j]
            else:
                a = b = w  # (the row's last gap, to the box's right edge)
            if a > x:  # the gap x .. a - 1
                g_x0[ng], g_x1[ng], g_y[ng], parent[ng] = x, a, yy, ng
                if yy == 0 or yy == h - 1 or x == 0 or a == w:
                    r = _root(parent, ng)
                    if r != outside:
                        parent[r] = outside
                while k < prev_hi and g_x1[k] <= x:
                    k += 1
                kk = k
                while kk < prev_hi and g_x0[kk] < a:
                    ra, rb = _root(parent, kk), _root(parent, ng)
                    if ra != rb:  # (the outside stays a root)
                        if rb == outside:
                            parent[ra] = rb
                        else:
                            parent[rb] = ra
                    kk += 1
                if kk > k:  # (the last gap above it touched may touch the next one too)
                    k = kk - 1
                ng += 1
            x = b
            if b >= w:
                break
        prev_lo, prev_hi = row_lo, ng
    out_root = _root(parent, outside)
    for g in range(ng):  # the holes: gaps the border does not reach
        if _root(parent, g) == out_root:
            continue
        _add_row_span_sums(sums, g_x0[g], g_x1[g], g_y[g])
    m00, m10, m01 = float(sums[0]), float(sums[1]), float(sums[2])
    # (cv2.moments' central moments: mu20 = m20 - m10 x_mean, ...)
    inv_m00 = 1.0 / m00
    cx, cy = m10 * inv_m00, m01 * inv_m00
    res = np.empty(6)
    res[0], res[1], res[2] = m00, m10, m01
    res[3] = float(sums[3]) - m10 * cx
    res[4] = float(sums[4]) - m10 * cy
    res[5] = float(sums[5]) - m01 * cy
    return res


# ------------------------------- the crossing-led search's levels pre-test (detect_pattern)

__all__ += ["levels_verdicts"]  # (this section's kernels)


@njit(cache=True)
def levels_verdicts(gray: NDArray, cx: NDArray, cy: NDArray, e_mats: NDArray,
                    reach_px: NDArray, min_side_px: int, ring_lo: float, ring_hi: float,
                    core_q: float, ps_core: NDArray, ps_ring: NDArray, min_level_px: int,
                    min_contrast_dn: float, has_lines: bool, min_line_contrast: float,
                    turn_q_lo: float, turn_q_hi: float, n_lines: int, half_width_q: float,
                    line_reach_q: float, ramp_px: float, off_lines: float,
                    off_lines_p: float) -> tuple[NDArray, NDArray]:
    """For each start i (centre (cx, cy), ellipse E = e_mats[i], window half-width
    reach_px[i]): the region verification's first levels (vision.detect_pattern._levels at
    the start, inside vision.detect_fit.window's window, its pixels in its order) as a
    code - 0 they pass, 1 no window ("outside the image"), 2 "too few pixels", 3 the
    contrast (its value, DN, in the second array), 4 "no bright lines on the disc", -1 a
    singular ellipse (not read here) - on the same values: a start these refuse is refused
    by the verification, before any rim is fitted, with this verdict. Read over the ring's
    bounding box only, the core's pixels alone kept (a target-free frame's ~5 starts a
    call read ~4x the ring's pixels in their windows, and built the window's arrays), so
    q_coords' arithmetic and ring_core_quantiles' counting are written out in the loop
    below (their twins: a change to either must be made here too;
    tests/vision/test_detect_kernels.py checks every verdict against `_levels`), then
    `_counted_quantiles` and off_lines_contrast as the verification calls them."""
    h, w = gray.shape
    n = cx.shape[0]
    code = np.zeros(n, np.int64)
    value = np.zeros(n)
    core_counts = np.zeros(GREY_LEVELS, np.int64)
    ring_counts = np.zeros(GREY_LEVELS, np.int64)
    for i in range(n):
        a, b = e_mats[i, 0, 0], e_mats[i, 0, 1]
        c, d = e_mats[i, 1, 0], e_mats[i, 1, 1]
        if not a * d - b * c != 0.0:
            code[i] = -1
            continue
        x0, x1 = max(0, int(cx[i] - reach_px[i])), min(w, int(cx[i] + reach_px[i]) + 2)
        y0, y1 = max(0, int(cy[i] - reach_px[i])), min(h, int(cy[i] + reach_px[i]) + 2)
        if x1 - x0 < min_side_px or y1 - y0 < min_side_px:
            code[i] = 1
            continue
        # only the pixels of the ring's bounding box (a pixel beyond it, a px of margin
        # for the rounding, is past the ring: in neither set), each read as q_coords reads
        # it, and of them only the core's kept, in the window's raster order: the sets,
        # their counts and the core's order as the whole window's (the ring and core
        # counted by grey level as ring_core_quantiles counts them)
        r_max = max(ring_hi, core_q)
        reach_x = r_max * math.sqrt(a * a + b * b) + 1.0  # (|E q|'s x and y for |q| <= r_max)
        reach_y = r_max * math.sqrt(c * c + d * d) + 1.0
        bx0, bx1 = max(x0, int(cx[i] - reach_x)), min(x1, int(cx[i] + reach_x) + 2)
        by0, by1 = max(y0, int(cy[i] - reach_y)), min(y1, int(cy[i] + reach_y) + 2)
        det = a * d - b * c
        m = max(0, by1 - by0) * max(0, bx1 - bx0)
        pix = np.empty((m, 2))
        g = np.empty(m)
        rq = np.empty(m)
        core_counts[:] = 0
        ring_counts[:] = 0
        n_core = n_ring = 0
        for y in range(by0, by1):
            for x in range(bx0, bx1):
                dx = x - cx[i]
                dy = y - cy[i]
                q0 = (d * dx - b * dy) / det
                q1 = (a * dy - c * dx) / det
                r = math.sqrt(q0 * q0 + q1 * q1)
                in_ring = r > ring_lo and r < ring_hi
                if in_ring or r < core_q:
                    v = gray[y, x]
                    if in_ring:
                        ring_counts[v] += 1
                        n_ring += 1
                    if r < core_q:
                        pix[n_core, 0] = x
                        pix[n_core, 1] = y
                        g[n_core] = v
                        rq[n_core] = r
                        core_counts[v] += 1
                        n_core += 1
        if n_ring < min_level_px or n_core < min_level_px:
            code[i] = 2
            continue
        q_core = _counted_quantiles(core_counts, n_core, ps_core)
        q_ring = _counted_quantiles(ring_counts, n_ring, ps_ring)
        disc_dn, lines_dn, bg_dn = q_core[0], q_core[1], q_ring[0]
        plain = bg_dn - disc_dn
        contrast = plain
        if contrast < min_contrast_dn and has_lines:
            off = off_lines_contrast(pix[:n_core], g[:n_core], rq[:n_core], cx[i], cy[i], a,
                                     b, c, d, bg_dn, min_contrast_dn, core_q, turn_q_lo,
                                     turn_q_hi, n_lines, half_width_q, line_reach_q, ramp_px,
                                     off_lines, min_level_px, off_lines_p)
            if off > contrast:  # (Python's max(contrast, off): the first unless exceeded)
                contrast = off
        if contrast < min_contrast_dn:
            code[i] = 3
            value[i] = contrast
        elif has_lines and lines_dn - disc_dn < min_line_contrast * plain:
            code[i] = 4
    return code, value


# ------------------------------------- verify: the verification's small least squares
# (vision.detect_pattern's checks whose numbers are verdicts only: the outer arms', the
# sectors' and the rim's 4th harmonic's fits, where numpy's linalg calls on 3 x 3 to
# 6 x 6 matrices cost ~10-30 us each in their Python wrappers)

@njit(cache=True)
def _cond(a: NDArray) -> float:
    """np.linalg.cond's value (the 2-norm's: the largest singular value over the
    smallest; inf where the smallest is 0), by LAPACK's SVD as numpy's (its last bits may
    differ: numpy's takes the values only)."""
    s = np.linalg.svd(a)[1]
    if not s[-1] > 0.0:
        return math.inf
    return s[0] / s[-1]


@njit(cache=True)
def _outer_share(ata: NDArray, atg: NDArray, max_cond: float) -> float:
    """vision.detect_pattern._outer_arm_share: the weakest arm's light over the
    crossing's from the normal equations (columns: the disc's level, the crossing's
    light, each arm's light); 1.0 when they are worse conditioned than max_cond or the
    crossing has no light."""
    if _cond(ata) > max_cond:
        return 1.0
    coef = np.linalg.solve(ata, atg)
    if coef[1] <= 0.0:
        return 1.0
    return np.min(coef[2:]) / coef[1]


@njit(cache=True)
def _sector_dark(ata: NDArray, atg: NDArray, max_cond: float, background_dn: float,
                 contrast_dn: float) -> float:
    """vision.detect_pattern._sector_darkness: the lightest sector's level below the
    background as a share of the contrast (at least 1 DN) from the normal equations
    (columns: each sector's level, the lines' light); 1.0 when worse conditioned than
    max_cond."""
    if _cond(ata) > max_cond:
        return 1.0
    levels = np.linalg.solve(ata, atg)
    lightest = math.inf
    for s in range(levels.shape[0] - 1):
        lightest = min(lightest, background_dn - levels[s])
    return lightest / max(contrast_dn, 1.0)


@njit(cache=True)
def _arm_bounds(e00: float, e01: float, e10: float, e11: float, thetas: NDArray) -> NDArray:
    """vision.detect_pattern._sector_bounds: the lines' arms' angles in the frame of the
    ellipse E (rad, 0..2 pi, sorted), E^-1 in closed form (numpy's LAPACK inverse's last
    bits may differ)."""
    det = e00 * e11 - e01 * e10
    i00, i01, i10, i11 = e11 / det, -e01 / det, -e10 / det, e00 / det
    two_pi = 2.0 * math.pi
    arms = np.empty(2 * thetas.shape[0])
    for k in range(thetas.shape[0]):
        c, s = math.cos(thetas[k]), math.sin(thetas[k])
        b = math.atan2(i10 * c + i11 * s, i00 * c + i01 * s)
        arms[2 * k] = b % two_pi
        arms[2 * k + 1] = (b + math.pi) % two_pi
    return np.sort(arms)


@njit(cache=True)
def cross_check_shares(pix: NDArray, g: NDArray, q: NDArray, rq: NDArray, lines: NDArray,
                       cx: float, cy: float, thetas: NDArray, half_widths: NDArray,
                       sigma: float, disc_dn: float, arm_q_lo: float, arm_q_hi: float,
                       arm_hw_px: float, arm_hw_frac: float, min_arm_px: int,
                       outer_q: float, core_q: float, e00: float, e01: float, e10: float,
                       e11: float, reach_q: float, wide_factor: float,
                       outer_max_cond: float, sector_max_cond: float,
                       background_dn: float, contrast_dn: float, bars: NDArray
                       ) -> tuple[float, float, float, float]:
    """vision.detect_pattern._cross_check_values in one call: `cross_checks`' pass with
    the sectors' bounds from the rim's ellipse E (`_arm_bounds`), then the outer arms'
    and the sectors' fits from their normal equations (`_outer_share`, `_sector_dark`):
    (the weakest arm's share, the weakest outer arm's, the lightest sector's darkness,
    eq. 4.7 at the wide width). Verdicts' numbers: their fits' last bits may differ from
    numpy's. `bars`: the cross fit's (`cross_checks`)."""
    bounds = _arm_bounds(e00, e01, e10, e11, thetas)
    share, n_disc, ata_o, atg_o, ata_s, atg_s, ncc_wide = cross_checks(
        pix, g, q, rq, lines, cx, cy, thetas, half_widths, sigma, disc_dn, arm_q_lo,
        arm_q_hi, arm_hw_px, arm_hw_frac, min_arm_px, outer_q, core_q, bounds, reach_q,
        wide_factor, bars)
    outer = 1.0
    if n_disc >= 4 * thetas.shape[0] + 2:
        outer = _outer_share(ata_o, atg_o, outer_max_cond)
    dark = _sector_dark(ata_s, atg_s, sector_max_cond, background_dn, contrast_dn)
    return share, outer, dark, ncc_wide


@njit(cache=True)
def rim_harmonic(phi: NDArray, r: NDArray, k: int, min_points: int, min_det: float
                 ) -> tuple[float, float]:
    """vision.detect_pattern._harmonic's least squares r = c0 + a cos k phi + b sin k phi
    in one pass (its 3 x 3 normal equations by their adjugate, `_inv3`, where numpy
    solves them by LU: the last bits may differ): the amplitude and its standard error,
    (0, inf) with fewer than min_points points, |det| under min_det or no amplitude."""
    n = phi.shape[0]
    xtx = np.zeros((3, 3))
    xtr = np.zeros(3)
    cs = np.empty(n)
    sn = np.empty(n)
    for i in range(n):
        c, s = math.cos(k * phi[i]), math.sin(k * phi[i])
        cs[i], sn[i] = c, s
        xtx[0, 1] += c
        xtx[0, 2] += s
        xtx[1, 1] += c * c
        xtx[1, 2] += c * s
        xtx[2, 2] += s * s
        xtr[0] += r[i]
        xtr[1] += c * r[i]
        xtr[2] += s * r[i]
    xtx[0, 0] = n
    xtx[1, 0], xtx[2, 0], xtx[2, 1] = xtx[0, 1], xtx[0, 2], xtx[1, 2]
    inv, ok = _inv3(xtx)
    c00 = xtx[1, 1] * xtx[2, 2] - xtx[1, 2] * xtx[2, 1]
    c01 = xtx[1, 2] * xtx[2, 0] - xtx[1, 0] * xtx[2, 2]
    c02 = xtx[1, 0] * xtx[2, 1] - xtx[1, 1] * xtx[2, 0]
    det = xtx[0, 0] * c00 + xtx[0, 1] * c01 + xtx[0, 2] * c02
    if n < min_points or not abs(det) >= min_det or not ok:
        return 0.0, math.inf
    beta = np.zeros(3)
    for a in range(3):
        for b in range(3):
            beta[a] += inv[a, b] * xtr[b]
    ss = 0.0
    for i in range(n):
        res = r[i] - (beta[0] + beta[1] * cs[i] + beta[2] * sn[i])
        ss += res * res
    s2 = ss / (n - 3)
    amp = math.hypot(beta[1], beta[2])
    if not amp > 0.0:
        return 0.0, math.inf
    u1, u2 = beta[1] / amp, beta[2] / amp
    var = (u1 * (inv[1, 1] * u1 + inv[1, 2] * u2) + u2 * (inv[2, 1] * u1 + inv[2, 2] * u2)) * s2
    return amp, math.sqrt(max(var, 0.0))


# --------------------------------- the small model's pixels (detect_small._SmallModel)

__all__ += ["small_model_pixels"]  # (this section's kernels)


@njit(cache=True)
def small_model_pixels(win_pix: NDArray, win_g: NDArray, lin_of_dn: NDArray, cx: float,
                       cy: float, reach_px: float, ring_lo_px: float, ring_hi_px: float,
                       support_px: float, row_lo_px: float, row_hi_px: float,
                       min_ring_px: int) -> tuple[int, NDArray, NDArray, NDArray, NDArray,
                                                  NDArray, NDArray]:
    """vision.detect_small._SmallModel's pixels in one pass, where its numpy form costs
    ~30 calls (~0.3 ms a model, the lines-end look's and each small candidate's): the
    window's pixels within `reach_px` of (cx, cy) in its order, their grey levels and
    linear light (`lin_of_dn`, the light of each grey level 0-255), the background ring
    (ring_lo_px < r < ring_hi_px), the support (r < support_px) and each pixel's
    background light (detect_small.row_background over the row ring, row_lo_px < r <
    row_hi_px: the same sums in the same order). Status: 1 with a background, 0 without
    (a ring of fewer than min_ring_px pixels: none is asked for), 2 the row ring empty
    (none read here: the numpy form's, which refuses it)."""
    n = win_pix.shape[0]
    idx = np.empty(n, np.int64)
    r_all = np.empty(n)
    m = 0
    for i in range(n):
        r = math.hypot(win_pix[i, 0] - cx, win_pix[i, 1] - cy)
        if r < reach_px:
            idx[m] = i
            r_all[m] = r
            m += 1
    pix = np.empty((m, 2))
    g = np.empty(m)
    lin = np.empty(m)
    ring = np.empty(m, np.bool_)
    support = np.empty(m, np.bool_)
    n_ring = 0
    y_min = np.inf
    for k in range(m):
        i = idx[k]
        pix[k, 0], pix[k, 1] = win_pix[i, 0], win_pix[i, 1]
        g[k] = win_g[i]
        lin[k] = lin_of_dn[int(win_g[i])]
        ring[k] = r_all[k] > ring_lo_px and r_all[k] < ring_hi_px
        n_ring += ring[k]
        support[k] = r_all[k] < support_px
        y_min = min(y_min, pix[k, 1])
    bg = np.empty(0)
    if n_ring < min_ring_px:
        return 0, pix, g, lin, ring, support, bg
    # the row background: each side's count and sums by row (np.bincount's, in order)
    row = np.empty(m, np.int64)
    n_rows = 0
    for k in range(m):
        row[k] = int(pix[k, 1] - y_min)
        n_rows = max(n_rows, row[k] + 1)
    n_side = np.zeros((2, n_rows), np.int64)
    v_side = np.zeros((2, n_rows))
    x_side = np.zeros((2, n_rows))
    for k in range(m):
        if r_all[k] > row_lo_px and r_all[k] < row_hi_px:
            s = 0 if pix[k, 0] < cx else 1
            n_side[s, row[k]] += 1
            v_side[s, row[k]] += lin[k]
            x_side[s, row[k]] += pix[k, 0]
    v_l, v_r = np.empty(n_rows), np.empty(n_rows)
    x_l, x_r = np.empty(n_rows), np.empty(n_rows)
    n_have = 0
    for j in range(n_rows):
        n_l, n_r = n_side[0, j], n_side[1, j]
        v_l[j], x_l[j] = v_side[0, j] / max(n_l, 1), x_side[0, j] / max(n_l, 1)
        v_r[j], x_r[j] = v_side[1, j] / max(n_r, 1), x_side[1, j] / max(n_r, 1)
        if n_l > 0 and n_r == 0:  # (one side only: its mean on both, a px apart)
            v_r[j], x_r[j] = v_l[j], x_l[j] + 1.0
        elif n_r > 0 and n_l == 0:
            v_l[j], x_l[j] = v_r[j], x_r[j] - 1.0
        n_have += n_l > 0 or n_r > 0
    if n_have == 0:
        return 2, pix, g, lin, ring, support, bg
    # rows with neither side: the nearest row that has one (the upper on a tie)
    near = np.empty(n_rows, np.int64)
    for j in range(n_rows):
        best, best_d = -1, 0
        for h in range(n_rows):
            if n_side[0, h] > 0 or n_side[1, h] > 0:
                dist = abs(j - h)
                if best < 0 or dist < best_d:
                    best, best_d = h, dist
        near[j] = best
    bg = np.empty(m)
    for k in range(m):
        j = near[row[k]]
        t = (pix[k, 0] - x_l[j]) / max(x_r[j] - x_l[j], 1e-6)
        t = min(max(t, 0.0), 1.0)
        bg[k] = v_l[j] + (v_r[j] - v_l[j]) * t
    return 1, pix, g, lin, ring, support, bg


# ------------------------------------------- order statistics of grey levels, by counting
# An 8-bit image's grey levels (whole numbers 0..255 as float64) are counted by level: a
# rank's value is then the level where the counts' running sum passes it, one pass over
# the values and at most GREY_LEVELS steps a rank, where a partition copies the values
# and selects among them (the values the same: order statistics; +0.0 only, as -0.0 would
# come back as the level's +0.0).

GREY_LEVELS = 256  # the levels counted (0..255)


@njit(cache=True)
def _is_grey_level(v: float) -> bool:
    """Whether `v` is a whole number 0..GREY_LEVELS - 1 (not -0.0, not NaN)."""
    if not (v >= 0.0 and v <= GREY_LEVELS - 1 and v == math.floor(v)):
        return False
    return v != 0.0 or math.copysign(1.0, v) > 0.0


@njit(cache=True)
def _grey_counts(vals: NDArray) -> tuple[NDArray, bool]:
    """How many of `vals` are at each grey level, and True; False (counts moot) at the
    first value that is not a grey level (`_is_grey_level`)."""
    counts = np.zeros(GREY_LEVELS, np.int64)
    for i in range(vals.shape[0]):
        v = vals[i]
        if not _is_grey_level(v):
            return counts, False
        counts[int(v)] += 1
    return counts, True


@njit(cache=True)
def _counted_quantiles(counts: NDArray, n: int, ps: NDArray) -> NDArray:
    """The nearest-rank quantiles at `ps` (rank round(p (n - 1)), half to even, as
    `_partitioned_quantiles`) of the n values counted by grey level in `counts`; NaN
    where n is 0."""
    q = np.full(ps.shape[0], np.nan)
    last = n - 1
    if last < 0:
        return q
    for j in range(ps.shape[0]):
        k = min(last, max(0, int(round(ps[j] * last))))
        below = 0
        for level in range(GREY_LEVELS):
            below += counts[level]
            if below > k:
                q[j] = level
                break
    return q


# ------------------------------------------------- the rim's ellipse: cv2.fitEllipse's fit
# cv2.fitEllipse (OpenCV 4-5's fitEllipseNoDirect, Weiss's method) on a rim's few dozen
# points costs ~13 us, most of it two SVDs of (n, 5) and (n, 3) systems and the call; the
# same least squares by their normal equations (Cholesky) cost ~1.5 us. The fit's
# results are float32, as OpenCV rounds them: the normal equations' few ulps of double
# vanish in that rounding (0 of 5000 rim fits of the bench's frames differed), so the
# same ellipse comes out. Where the normal matrix is near singular (collinear points)
# the caller falls back to cv2.fitEllipse, whose SVD stands it.

FIT_ELLIPSE_MIN_PIVOT = 1e-9  # the normal matrices' smallest Cholesky pivot over their
# largest, under which the fit is left to cv2.fitEllipse (a rim's: ~1e-3)
_FLT_EPSILON = 1.1920928955078125e-07  # float32's machine epsilon (OpenCV's FLT_EPSILON)


@njit(cache=True)
def _cholesky_solve(nm: NDArray, rhs: NDArray) -> tuple[NDArray, float]:
    """x solving nm x = rhs (nm symmetric positive definite) by Cholesky, and the smallest
    pivot over the largest (0 if one is not positive: not solved)."""
    k = nm.shape[0]
    low = np.zeros((k, k))
    p_min, p_max = np.inf, 0.0
    for j in range(k):
        s = nm[j, j]
        for m in range(j):
            s -= low[j, m] * low[j, m]
        if not s > 0.0:
            return np.zeros(k), 0.0
        p_min, p_max = min(p_min, s), max(p_max, s)
        d = math.sqrt(s)
        low[j, j] = d
        for i in range(j + 1, k):
            t = nm[i, j]
            for m in range(j):
                t -= low[i, m] * low[j, m]
            low[i, j] = t / d
    y = np.empty(k)
    for i in range(k):
        t = rhs[i]
        for m in range(i):
            t -= low[i, m] * y[m]
        y[i] = t / low[i, i]
    x = np.empty(k)
    for i in range(k - 1, -1, -1):
        t = y[i]
        for m in range(i + 1, k):
            t -= low[m, i] * x[m]
        x[i] = t / low[i, i]
    return x, p_min / p_max


@njit(cache=True)
def _add_normal_row(nm: NDArray, rhs: NDArray, row: NDArray, rhs_weight: float) -> None:
    """One least-squares row into the normal equations' lower triangle, in place:
    nm += row row^T (j >= m only), rhs += rhs_weight row."""
    for j in range(len(row)):
        rhs[j] += row[j] * rhs_weight
        for m in range(j + 1):
            nm[j, m] += row[j] * row[m]


@njit(cache=True)
def _mirror_lower(nm: NDArray) -> None:
    """The lower triangle copied onto the upper, in place (a symmetric matrix whole)."""
    for j in range(nm.shape[0]):
        for m in range(j + 1, nm.shape[0]):
            nm[j, m] = nm[m, j]


@njit(cache=True)
def fit_ellipse(pts: NDArray) -> tuple[bool, float, float, float, float, float]:
    """cv2.fitEllipse of float32 points (n >= 6): (solved, centre x, y, full axes w, h,
    angle deg), OpenCV's steps in its order and roundings: the points less their float32
    mean, scaled to a sum of |dx| + |dy| of 100; the conic -A x^2 - C y^2 - B x y + D x +
    E y = 10^4 by least squares; its centre; A, C, B again about that centre = 1; the
    axes and angle from them (the angle 0 where the first axis comes out the shorter:
    OpenCV leaves it unset there). Not solved (False) where a normal matrix is near
    singular (FIT_ELLIPSE_MIN_PIVOT) or the centre's matrix is singular: cv2.fitEllipse's
    SVD then."""
    n = pts.shape[0]
    cx, cy = np.float32(0.0), np.float32(0.0)
    for i in range(n):
        cx, cy = np.float32(cx + pts[i, 0]), np.float32(cy + pts[i, 1])
    cx, cy = np.float32(cx / np.float32(n)), np.float32(cy / np.float32(n))
    dx, dy = np.empty(n), np.empty(n)
    s = 0.0
    for i in range(n):
        dx[i], dy[i] = np.float32(pts[i, 0] - cx), np.float32(pts[i, 1] - cy)
        s += abs(dx[i]) + abs(dy[i])
    scale = 100.0 / (s if s > _FLT_EPSILON else _FLT_EPSILON)
    nm, rhs, row = np.zeros((5, 5)), np.zeros(5), np.empty(5)
    for i in range(n):
        px, py = dx[i] * scale, dy[i] * scale
        row[0], row[1], row[2], row[3], row[4] = -px * px, -py * py, -px * py, px, py
        _add_normal_row(nm, rhs, row, 10000.0)
    _mirror_lower(nm)
    gfp, pivots = _cholesky_solve(nm, rhs)
    m00, m01, m11 = 2.0 * gfp[0], gfp[2], 2.0 * gfp[1]
    det = m00 * m11 - m01 * m01
    if pivots < FIT_ELLIPSE_MIN_PIVOT or det == 0.0 or not math.isfinite(det):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0
    r0 = (m11 * gfp[3] - m01 * gfp[4]) / det
    r1 = (m00 * gfp[4] - m01 * gfp[3]) / det
    nm3, rhs3, row3 = np.zeros((3, 3)), np.zeros(3), np.empty(3)
    for i in range(n):
        ux, uy = dx[i] * scale - r0, dy[i] * scale - r1
        row3[0], row3[1], row3[2] = ux * ux, uy * uy, ux * uy
        _add_normal_row(nm3, rhs3, row3, 1.0)
    _mirror_lower(nm3)
    g, pivots = _cholesky_solve(nm3, rhs3)
    if pivots < FIT_ELLIPSE_MIN_PIVOT:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0
    rot = -0.5 * math.atan2(g[2], g[1] - g[0])
    t = g[2] / math.sin(-2.0 * rot) if abs(g[2]) > 1e-8 else g[1] - g[0]
    ra, rb = abs(g[0] + g[1] - t), abs(g[0] + g[1] + t)
    if ra > 1e-8:
        ra = math.sqrt(2.0 / ra)
    if rb > 1e-8:
        rb = math.sqrt(2.0 / rb)
    ecx, ecy = np.float32(np.float32(r0 / scale) + cx), np.float32(np.float32(r1 / scale) + cy)
    w, h = np.float32(ra * 2.0 / scale), np.float32(rb * 2.0 / scale)
    ang = np.float32(0.0)
    if w > h:
        w, h = h, w
        ang = np.float32(90.0 + rot * 180.0 / math.pi)
    if ang < -180.0:
        ang = np.float32(ang + 360.0)
    if ang > 360.0:
        ang = np.float32(ang - 360.0)
    return True, float(ecx), float(ecy), float(w), float(h), float(ang)


@njit(cache=True)
def rim_fit(p: NDArray, near_max: float, near_min: int
            ) -> tuple[int, float, float, float, float, float, int, NDArray, NDArray, float]:
    """vision.detect_pattern._rim_ellipse's fit of its rim points `p` (K >= 8, px) in one
    call (`_rim_fit_numpy`'s steps: cv2.fitEllipse by `fit_ellipse`, then `rim_inliers`,
    three times at most, then `rim_squareness` with `near_max`, `near_min`): (status,
    centre x, y, full axes w, h, angle deg as cv2.fitEllipse gives them, the points kept,
    the near points' angles and residuals, the squareness). Status 0: fitted; 1: none (an
    axis not positive, or under 6 points kept); 2: a fit `fit_ellipse` leaves to
    cv2.fitEllipse (the numpy form then)."""
    n = p.shape[0]
    keep = np.ones(n, np.bool_)
    n_kept = n
    pts = np.empty((n, 2), np.float32)
    for i in range(n):
        pts[i, 0], pts[i, 1] = np.float32(p[i, 0]), np.float32(p[i, 1])
    ecx = ecy = w_ax = h_ax = ang = 0.0
    q, resid = np.zeros((0, 2)), np.zeros(0)
    for it in range(3):
        if pts.shape[0] < 6:
            return 2, 0.0, 0.0, 0.0, 0.0, 0.0, 0, np.zeros(0), np.zeros(0), 0.0
        ok, ecx, ecy, w_ax, h_ax, ang = fit_ellipse(pts)
        if not ok:
            return 2, 0.0, 0.0, 0.0, 0.0, 0.0, 0, np.zeros(0), np.zeros(0), 0.0
        if not (w_ax > 0.0 and h_ax > 0.0):
            return 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0, np.zeros(0), np.zeros(0), 0.0
        q, resid, new_keep, n_new, same, pts = rim_inliers(
            p, ecx, ecy, w_ax, h_ax, ang * (math.pi / 180.0), keep)
        if same:
            break
        keep, n_kept = new_keep, n_new
        if it < 2 and n_kept < 6:
            return 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0, np.zeros(0), np.zeros(0), 0.0
    phi, rr, squareness = rim_squareness(q, resid, near_max, near_min)
    return 0, ecx, ecy, w_ax, h_ax, ang, n_kept, phi, rr, squareness


# ------------------------------------------------ the diameter fit's rounds in one call
@njit(cache=True)
def disc_fit(gray: NDArray, cx: float, cy: float, u_mat: NDArray, sv: NDArray,
             reach_px: float, lin_lut: NDArray, sw_lut: NDArray, lx: float, ly: float,
             thetas: NDArray, line_half_width: float, sigma0: float, band_px: float,
             fill_px: float, max_band_px: int, min_band_px: int, edge_px: int,
             agree_floor: float, rounds: int, refit_px: float, iterations: int,
             lambda_min: float, blur_lo_px: float, blur_hi_px: float, converged_px: float,
             converged_scale: float, converged_blur_px: float
             ) -> tuple[int, NDArray, NDArray, NDArray, NDArray, float, NDArray]:
    """vision.disc_diameter.fit_diameter's fit without the size scan, in one call: the
    window of `reach_px` about (cx, cy) (`_Window`: the grey levels' light and weights by
    `lin_lut`, `sw_lut`, the pixels' coordinates), the frame E0 = u_mat diag(sv), then
    up to `rounds` rounds of `disc_fit_round` from (cx, cy, 1, 1, sigma0), each with the
    lines' half-widths through its start (`_half_widths`), until one moves the axes by
    less than `refit_px`: (status, theta, residuals, projected Jacobian, light levels,
    cost, the band's background) of the last round; status 0 fitted, 1 none (a window
    under 5 px, a round with no fit), 2 a matrix the compiled forms cannot invert (the
    caller takes the numpy form). Plain floats in fit_diameter's order: its values."""
    none = np.zeros(0)
    theta = np.array([cx, cy, 1.0, 1.0, sigma0])
    h, w = gray.shape
    x0, x1 = max(0, int(cx - reach_px)), min(w, int(cx + reach_px) + 2)
    y0, y1 = max(0, int(cy - reach_px)), min(h, int(cy + reach_px) + 2)
    if x1 - x0 < 5 or y1 - y0 < 5:
        return 1, theta, none, np.zeros((0, 5)), none, 0.0, none
    n_x, n_y = x1 - x0, y1 - y0
    lin_img = np.empty((n_y, n_x))
    sw = np.empty(n_x * n_y)
    pix = np.empty((n_x * n_y, 2))
    # (the pixels' light in raster order is lin_img's own (a flat view), their
    # coordinates written over a flat view of pix: the 2-d writes did not vectorise)
    lin = lin_img.reshape(-1)
    pix_flat = pix.reshape(-1)
    k = 0
    for r in range(n_y):
        for c in range(n_x):
            v = gray[y0 + r, x0 + c]
            lin[k], sw[k] = lin_lut[v], sw_lut[v]
            pix_flat[2 * k], pix_flat[2 * k + 1] = x0 + c, y0 + r
            k += 1
    e0, e0_inv, ok = _columns_scaled(u_mat, sv[0], sv[1])
    if not ok:
        return 2, theta, none, np.zeros((0, 5)), none, 0.0, none
    p_sv = np.array([math.hypot(e0[0, 0], e0[1, 0]), math.hypot(e0[0, 1], e0[1, 1])])
    p_u = np.empty((2, 2))
    for a in range(2):
        for b in range(2):
            p_u[a, b] = e0[a, b] / p_sv[b]
    n_lines = thetas.shape[0]
    neg_sin, cos_t = np.empty(n_lines), np.empty(n_lines)
    for b in range(n_lines):
        neg_sin[b], cos_t[b] = -math.sin(thetas[b]), math.cos(thetas[b])
    r_fit, jac, x, cost, bg = none, np.zeros((0, 5)), none, 0.0, none
    for _ in range(rounds):
        start = theta.copy()
        half_widths = _line_half_widths(e0, theta[2], theta[3], thetas, line_half_width)
        status, theta, r_fit, jac, x, cost, bg = disc_fit_round(
            pix, lin, sw, lin_img, x0, y0, theta, e0_inv, band_px, max_band_px,
            min_band_px, u_mat, sv, fill_px, p_u, p_sv, sigma0, lx, ly, neg_sin, cos_t,
            half_widths, edge_px, agree_floor, iterations, lambda_min, blur_lo_px,
            blur_hi_px, converged_px, converged_scale, converged_blur_px)
        if status == 2:
            return 2, theta, r_fit, jac, x, cost, bg
        if status != 0:
            return 1, theta, r_fit, jac, x, cost, bg
        if max(abs(theta[2] - start[2]) * sv[0], abs(theta[3] - start[3]) * sv[1]) < refit_px:
            break
    return 0, theta, r_fit, jac, x, cost, bg


@njit(cache=True)
def disc_fit_result(theta: NDArray, r: NDArray, jac: NDArray, x: NDArray, cost: float,
                    bg: NDArray, u_mat: NDArray, sv: NDArray, gamma: float,
                    scale_lo: float, scale_hi: float, blur_lo_px: float, blur_hi_px: float,
                    formal_scale: float, formal_ref_px: float, formal_power: float
                    ) -> tuple[bool, NDArray, float, float, float, float, float, float]:
    """vision.disc_diameter._diameter_fit and _axes_fit on a fit's last round (theta,
    residuals, projected Jacobian, light levels, cost, the band's background; the frame
    E0 = u_mat diag(sv)): (fitted, E of the fitted rim, major and minor axes px, the major
    axis's variance and its covariance with the minor px^2, the residual's RMS and the
    contrast DN); not fitted off scale_lo..scale_hi or blur_lo_px..blur_hi_px or where
    J^T J is singular. The covariance's entries from J^T J by loops and elimination where
    numpy's are BLAS's and LAPACK's (~1e-15 relative), the rest in _diameter_fit's
    order."""
    e_fit = np.zeros((2, 2))
    s0, s1 = theta[2], theta[3]
    if not (scale_lo <= s0 <= scale_hi and scale_lo <= s1 <= scale_hi):
        return False, e_fit, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if not blur_lo_px < theta[4] < blur_hi_px:
        return False, e_fit, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    n_r, n_p = jac.shape
    res_var = cost / max(n_r - n_p - x.shape[0], 1)
    sv0, sv1 = sv[0], sv[1]
    scale = formal_scale * (max(2.0 * max(sv0 * s0, sv1 * s1), 1.0) / formal_ref_px) \
        ** formal_power
    jtj = np.zeros((n_p, n_p))
    for i in range(n_r):
        for a in range(n_p):
            for b in range(a, n_p):
                jtj[a, b] += jac[i, a] * jac[i, b]
    for a in range(n_p):
        for b in range(a):
            jtj[a, b] = jtj[b, a]
    cols = np.empty((2, n_p))  # the inverse's columns 2 and 3 (the axis scales')
    for j in range(2):
        a_m = jtj.copy()
        rhs = np.zeros(n_p)
        rhs[2 + j] = 1.0
        if not _solve_in_place(a_m, rhs, _ZERO_PIVOT):
            return False, e_fit, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        cols[j] = rhs
    k = scale ** 2 * res_var
    c22, c23, c33 = k * cols[0, 2], k * cols[1, 2], k * cols[1, 3]
    d0, d1 = 2.0 * sv0, 2.0 * sv1
    ax0, ax1 = d0 * s0, d1 * s1
    ca00, ca11, ca01 = d0 * c22 * d0, d1 * c33 * d1, d0 * c23 * d1
    var_half = 0.25 * (ca00 + ca11 - 2.0 * ca01)
    var_mean = 0.25 * (ca00 + ca11 + 2.0 * ca01)
    mean = 0.5 * (ax0 + ax1)
    half = math.sqrt(max(0.25 * (ax0 - ax1) ** 2 - var_half, 0.0))
    major, minor = mean + half, mean - half
    first = 1 if ax1 > ax0 else 0
    axes = (major, minor)
    for j in range(2):
        col = first if j == 0 else 1 - first
        e0_a, e0_b = u_mat[0, col] * sv[col] * theta[2 + col], u_mat[1, col] * sv[col] \
            * theta[2 + col]
        norm2 = 2.0 * math.hypot(e0_a, e0_b)
        e_fit[0, j], e_fit[1, j] = e0_a * axes[j] / norm2, e0_b * axes[j] / norm2
    bg_level = x[0] * _median(bg)
    contrast_dn = 255.0 * (max(bg_level, 0.0) ** (1.0 / gamma)
                           - max(x[1], 0.0) ** (1.0 / gamma))
    return True, e_fit, major, minor, var_mean + var_half, var_mean - var_half, \
        math.sqrt(res_var), contrast_dn


@njit(cache=True)
def _line_half_widths(e0: NDArray, s0: float, s1: float, thetas: NDArray,
                      half_width_q: float) -> NDArray:
    """vision.disc_diameter._half_widths through E0 diag(s0, s1): each line's half-width
    (px), `half_width_q` radii over |E^-T n|, n its unit normal in the disc's frame."""
    _, inv, _ = _columns_scaled(e0, s0, s1)
    i00, i01, i10, i11 = inv[0, 0], inv[0, 1], inv[1, 0], inv[1, 1]
    out = np.empty(thetas.shape[0])
    for b in range(thetas.shape[0]):
        ct, st = math.cos(thetas[b]), math.sin(thetas[b])
        u0, u1 = i00 * ct + i01 * st, i10 * ct + i11 * st
        un = max(math.hypot(u0, u1), 1e-12)
        n0, n1 = -u1 / un, u0 / un
        out[b] = half_width_q / max(math.hypot(i00 * n0 + i10 * n1, i01 * n0 + i11 * n1),
                                    1e-12)
    return out


@njit(cache=True)
def _columns_scaled(m: NDArray, s0: float, s1: float) -> tuple[NDArray, NDArray, bool]:
    """m diag(s0, s1) (a 2 x 2 frame's columns scaled: E = U diag(sv), the fill's ellipse,
    E0 diag(s)), its inverse by `_inv2` and False if that is singular (the inverse then
    unset). Each entry one product, as the loops it replaces formed them."""
    e = np.empty((2, 2))
    e[0, 0], e[0, 1] = m[0, 0] * s0, m[0, 1] * s1
    e[1, 0], e[1, 1] = m[1, 0] * s0, m[1, 1] * s1
    inv, ok = _inv2(e)
    return e, inv, ok


# ------------------------------------------------- tfree: the first look's sample maps
# (vision.detect_pattern._first_looks: its offsets and cv2.remap's maps in one pass)

__all__ += ["first_look_maps", "halved_rows", "refined_points"]  # (these three sections')


@njit(cache=True)
def first_look_maps(centers: NDArray, e_mats: NDArray, q: NDArray
                    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The first look's samples p = c + E q of each candidate (centres (K, 2), ellipses
    (K, 2, 2), sample points q (S, 2)): their image offsets dx, dy (K, S, float64: E q's
    two products and their sum, numpy's operations in its order) and cv2.remap's maps
    (c + offset, rounded to float32 as numpy's astype), in one pass instead of numpy's
    eight over (K, S) arrays."""
    n_k, n_s = e_mats.shape[0], q.shape[0]
    dx = np.empty((n_k, n_s))
    dy = np.empty((n_k, n_s))
    mx = np.empty((n_k, n_s), np.float32)
    my = np.empty((n_k, n_s), np.float32)
    for c in range(n_k):
        e00, e01, e10, e11 = e_mats[c, 0, 0], e_mats[c, 0, 1], e_mats[c, 1, 0], e_mats[c, 1, 1]
        cx, cy = centers[c, 0], centers[c, 1]
        for i in range(n_s):
            a = e00 * q[i, 0]
            b = e01 * q[i, 1]
            x = a + b
            a = e10 * q[i, 0]
            b = e11 * q[i, 1]
            y = a + b
            dx[c, i] = x
            dy[c, i] = y
            mx[c, i] = np.float32(cx + x)
            my[c, i] = np.float32(cy + y)
    return dx, dy, mx, my


# ------------------------------------- tfree: the crossing candidates' sub-pixel refinement
# (vision.detect_candidates._refined: its parabola vertices, numpy's float32 steps)

@njit(cache=True)
def _vertex_f32(a: np.float32, b: np.float32, c: np.float32) -> np.float32:
    """The parabola vertex through (-1, a), (0, b), (1, c) within half a step, 0 where the
    three do not peak (vision.detect_candidates._refined's `vertex`, each step rounded to
    float32 as numpy rounds a float32 array's operations with a Python float)."""
    den = np.float32(np.float32(a - np.float32(np.float32(2.0) * b)) + c)
    if not den < np.float32(0.0):
        return np.float32(0.0)
    v = np.float32(np.float32(np.float32(0.5) * np.float32(a - c)) / den)
    return min(max(v, np.float32(-0.5)), np.float32(0.5))


@njit(cache=True)
def refined_points(pts: NDArray, amp: NDArray, share: NDArray) -> NDArray:
    """vision.detect_candidates._refined's points from the harmonic's amplitude and share
    (float32, 9 a point: its 3 x 3 neighbours, rows of dy, columns of dx): each moved by
    the vertex of the parabola through its row's and its column's amplitude x share
    (float32 products), in x and in y. (N, 2) float64."""
    n = pts.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        s = np.empty(9, np.float32)
        for j in range(9):
            s[j] = np.float32(amp[9 * i + j] * share[9 * i + j])
        out[i, 0] = pts[i, 0] + np.float64(_vertex_f32(s[3], s[4], s[5]))
        out[i, 1] = pts[i, 1] + np.float64(_vertex_f32(s[1], s[4], s[7]))
    return out


# ------------------------------------------- tfree: the narrow crossings' halved rows
# (vision.detect_candidates.narrow_cross_candidates: each pair of rows' mean)

@njit(cache=True)
def halved_rows(gray: NDArray) -> NDArray:
    """Each pair of rows' mean (rows 2k and 2k + 1; an odd last row left out), rounded half
    to even as cv2.addWeighted(even, 0.5, odd, 0.5, 0) rounds it (its float32 sum of two
    halves is exact): the same uint8 image, without its two strided views' copies."""
    h, w = gray.shape[0] // 2, gray.shape[1]
    out = np.empty((h, w), np.uint8)
    for k in range(h):
        for x in range(w):
            s = np.int32(gray[2 * k, x]) + np.int32(gray[2 * k + 1, x])
            q = s >> 1
            out[k, x] = q + (s & q & 1)
    return out


# ------------------------------------------ verify: the outline's lines (detect_square)
# (vision.detect_square._outline_lines: the template's angles through the detection's
# ellipse and the crossing fitted near them, in one call; cross_fit's steps, shared)

@njit(cache=True)
def _template_lines(g: NDArray, q: NDArray, rq: NDArray, e_mat: NDArray, n_lines: int,
                    half_width_q: float, turn_lo_q: float, turn_hi_q: float
                    ) -> tuple[NDArray, NDArray]:
    """vision.detect_fit.line_template's angles and half-widths (px): the pattern's turn
    from the 2n-th angular harmonic of the grey levels g between the radii turn_lo_q and
    turn_hi_q (pixels q in the ellipse's frame, rq = |q|), each line through E (the
    harmonic's sums and E's inverse as loops: the angles to their last bits)."""
    n = g.shape[0]
    harm = 2 * n_lines
    n_sel = 0
    g_sum = 0.0
    for i in range(n):
        if turn_lo_q < rq[i] < turn_hi_q:
            n_sel += 1
            g_sum += g[i]
    g_mean = g_sum / n_sel if n_sel > 0 else 0.0
    s_sum = 0.0
    c_sum = 0.0
    for i in range(n):
        if turn_lo_q < rq[i] < turn_hi_q:
            ang = harm * math.atan2(q[i, 1], q[i, 0])
            zw = g[i] - g_mean
            s_sum += zw * math.sin(ang)
            c_sum += zw * math.cos(ang)
    beta0 = math.atan2(s_sum, c_sum) / harm
    e_inv, _ = _inv2(e_mat)
    thetas = np.empty(n_lines)
    half_widths = np.empty(n_lines)
    for k in range(n_lines):
        b = beta0 + k * math.pi / n_lines
        cb, sb = math.cos(b), math.sin(b)
        thetas[k] = math.atan2(e_mat[1, 0] * cb + e_mat[1, 1] * sb,
                               e_mat[0, 0] * cb + e_mat[0, 1] * sb)
        g0 = e_inv[0, 0] * -sb + e_inv[1, 0] * cb
        g1 = e_inv[0, 1] * -sb + e_inv[1, 1] * cb
        half_widths[k] = half_width_q / math.sqrt(g0 * g0 + g1 * g1)
    return thetas, half_widths


@njit(cache=True)
def _near_lines(pix: NDArray, rq: NDArray, core_q: float, cx: float, cy: float,
                thetas: NDArray, half_widths: NDArray, pad_px: float
                ) -> tuple[NDArray, int]:
    """The core's pixels (rq < core_q) within max(1, half-width + pad_px) of a line
    through (cx, cy) (vision.detect_fit.lines_band's test), and their count."""
    n = pix.shape[0]
    n_lines = thetas.shape[0]
    sins, coss = np.empty(n_lines), np.empty(n_lines)
    for k in range(n_lines):
        sins[k], coss[k] = math.sin(thetas[k]), math.cos(thetas[k])
    near = np.zeros(n, np.bool_)
    n_near = 0
    for i in range(n):
        if rq[i] < core_q:
            dx, dy = pix[i, 0] - cx, pix[i, 1] - cy
            for k in range(n_lines):
                if abs(-sins[k] * dx + coss[k] * dy) <= max(1.0, half_widths[k] + pad_px):
                    near[i] = True
                    n_near += 1
                    break
    return near, n_near


@njit(cache=True)
def _lines_fit_on(pix: NDArray, g: NDArray, near: NDArray, n_near: int, cx: float,
                  cy: float, thetas: NDArray, half_widths: NDArray, sigma: float,
                  iterations: int, lambda_min: float, converged_px: float,
                  converged_rad: float) -> tuple[NDArray, float]:
    """vision.detect_fit.fit_lines on the `near` pixels (n_near of them) from the crossing
    (cx, cy) and `thetas`: (cx, cy, angles) fitted and the model's gain beta."""
    pts = np.empty((n_near, 2))
    g_c = np.empty(n_near)
    m = 0
    g_sum = 0.0
    for i in range(pix.shape[0]):
        if near[i]:
            pts[m, 0], pts[m, 1] = pix[i, 0], pix[i, 1]
            g_c[m] = g[i]
            g_sum += g[i]
            m += 1
    g_c -= g_sum / n_near
    x0 = np.empty(2 + thetas.shape[0])
    x0[0], x0[1] = cx, cy
    x0[2:] = thetas
    return lines_fit_lm(pts, g_c, x0, half_widths, sigma, iterations, lambda_min,
                        converged_px, converged_rad)


@njit(cache=True)
def line_refit(pix: NDArray, g: NDArray, q: NDArray, rq: NDArray, e_mat: NDArray,
               lcx: float, lcy: float, n_lines: int, half_width_q: float, core_q: float,
               turn_lo_q: float, turn_hi_q: float, pad_px: float, min_fit_px: int,
               sigma: float, iterations: int, lambda_min: float, converged_px: float,
               converged_rad: float, max_shift_px: float
               ) -> tuple[float, float, NDArray, NDArray]:
    """vision.detect_square._outline_lines_numpy in one call: the lines' template through
    the ellipse E (pixels q in its frame, rq = |q|: its angles and half-widths), then
    the crossing and the angles fitted from (lcx, lcy) to the core's pixels near the
    lines, if min_fit_px or more are; (crossing x, y, angles, half-widths), the fit's
    where it is taken (its gain beta > 0 and its crossing within max_shift_px of (lcx,
    lcy)), else (lcx, lcy) and the template's angles."""
    thetas, half_widths = _template_lines(g, q, rq, e_mat, n_lines, half_width_q, turn_lo_q,
                                          turn_hi_q)
    near, n_near = _near_lines(pix, rq, core_q, lcx, lcy, thetas, half_widths, pad_px)
    if n_near < min_fit_px:
        return lcx, lcy, thetas, half_widths
    x, beta = _lines_fit_on(pix, g, near, n_near, lcx, lcy, thetas, half_widths, sigma,
                            iterations, lambda_min, converged_px, converged_rad)
    if beta > 0 and math.hypot(x[0] - lcx, x[1] - lcy) < max_shift_px:
        return x[0], x[1], x[2:].copy(), half_widths
    return lcx, lcy, thetas, half_widths


# ------------------------------------------- fit: order statistics by selection
# (_median's: a band's few hundred values selected, not sorted)

@njit(cache=True)
def _kth_in_place(a: NDArray, k: int) -> float:
    """The k-th smallest of `a` (0-based, 0 <= k < len(a)), `a` reordered in place so that
    a[:k] <= a[k] <= a[k + 1:] (Wirth's selection: Hoare's partition about a[k], narrowed
    to the side that holds k). For finite values (a NaN's rank is moot)."""
    lo, hi = 0, a.shape[0] - 1
    while lo < hi:
        x = a[k]
        i, j = lo, hi
        while i <= j:
            while a[i] < x:
                i += 1
            while x < a[j]:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if j < k:
            lo = i
        if k < i:
            hi = j
    return a[k]


# ------------------------------------------- fit: erf where it is +-1
# libm's erf (glibc's, which numba's math.erf calls) is exactly +-1 from |z| = 6 on (its
# own branch there returns 1 - tiny; checked from 5.92 on): a pixel near one of the
# cross's lines is far from the other, whose two edges' erf are then +-1 without a call
_ERF_ONE_Z = 6.0


@njit(cache=True)
def _erf(z: float) -> float:
    """math.erf(z), its value to the bit: +-1 without the call from |z| = _ERF_ONE_Z on."""
    if z >= _ERF_ONE_Z:
        return 1.0
    if z <= -_ERF_ONE_Z:
        return -1.0
    return math.erf(z)


# ------------------------------------------- fit: the rim's band over a window's grid
# (rim_band's pixels, each row's span about the band found first: ~half a disc fit's
# window lies outside the band's outer ellipse, and a large disc's inside its inner one)
_GRID_SPAN_SLACK = 1e-9  # the spans' bounds on |q|^2 widened by this (relative) ...
_GRID_SPAN_PAD = 1       # ... and by this many pixels either end


@njit(cache=True)
def _grid_span(a_xx: float, b_xy: float, c_yy: float, bound: float, cx_rel: float,
               n_x: int, wider: bool) -> tuple[int, int]:
    """The columns (first, last; first > last: none) of a row where the quadratic form
    a_xx dx^2 + 2 b_xy dx + c_yy (dx the pixel's x less the centre, cx_rel the centre's x
    in columns) is at most `bound`, widened (`wider`) or narrowed by _GRID_SPAN_SLACK and
    _GRID_SPAN_PAD so that rounding never moves a pixel across."""
    t = bound * (1.0 + _GRID_SPAN_SLACK) if wider else bound * (1.0 - _GRID_SPAN_SLACK)
    disc = b_xy * b_xy - a_xx * (c_yy - t)
    if not disc > 0.0:
        return (0, -1) if not wider or disc < -_GRID_SPAN_SLACK * b_xy * b_xy else (0, n_x - 1)
    root = math.sqrt(disc)
    lo = cx_rel + (-b_xy - root) / a_xx
    hi = cx_rel + (-b_xy + root) / a_xx
    if wider:
        first = max(int(math.floor(lo)) - _GRID_SPAN_PAD, 0)
        last = min(int(math.ceil(hi)) + _GRID_SPAN_PAD, n_x - 1)
    else:
        first = int(math.ceil(lo)) + _GRID_SPAN_PAD
        last = int(math.floor(hi)) - _GRID_SPAN_PAD
    return first, last


@njit(cache=True)
def rim_band_grid(x0: int, y0: int, n_x: int, n_y: int, cx: float, cy: float, i00: float,
                  i01: float, i10: float, i11: float, s0: float, s1: float, lo_px: float,
                  hi_px: float, max_px: int) -> NDArray:
    """`rim_band` over the window's pixels in raster order (x0 + column, y0 + row; the
    grid of n_x x n_y that `pix` holds): the same indices (row n_x + column), each row's
    pixels tested only within the span where its |q|^2 can pass rim_band's pre-test
    (`_grid_span` of the pre-test's bounds, widened), less the span where it cannot
    (narrowed); the same arithmetic for every pixel tested."""
    idx = np.empty(n_x * n_y, np.int64)
    m = 0
    rq2_lo, rq2_hi = _rim_band_prebounds(i00, i01, i10, i11, s0, s1, lo_px, hi_px)
    m00, m01, m10, m11 = i00 / s0, i01 / s0, i10 / s1, i11 / s1
    # |q|^2 along a row: a_xx dx^2 + 2 (b dy) dx + c dy^2 (q = M (p - c))
    a_xx = m00 * m00 + m10 * m10
    b_c = m00 * m01 + m10 * m11
    c_c = m01 * m01 + m11 * m11
    # (no spans for a band open outward or a degenerate frame: every pixel tested)
    spans = a_xx > 0.0 and math.isfinite(a_xx) and math.isfinite(b_c) \
        and math.isfinite(c_c) and math.isfinite(rq2_hi)
    cx_rel = cx - x0
    for r in range(n_y):
        dy = (y0 + r) - cy
        first, last, hole_lo, hole_hi = 0, n_x - 1, 0, -1
        if spans:
            first, last = _grid_span(a_xx, b_c * dy, c_c * dy * dy, rq2_hi, cx_rel, n_x, True)
            if rq2_lo > 0.0:
                hole_lo, hole_hi = _grid_span(a_xx, b_c * dy, c_c * dy * dy, rq2_lo, cx_rel,
                                              n_x, False)
        for c in range(first, last + 1):
            if hole_lo <= c <= hole_hi:
                continue
            dx = (x0 + c) - cx
            if _in_rim_band(dx, dy, i00, i01, i10, i11, s0, s1, rq2_lo, rq2_hi, lo_px, hi_px):
                idx[m] = r * n_x + c
                m += 1
    if m > max_px:
        return idx[:m:int(math.ceil(m / max_px))].copy()
    return idx[:m].copy()


# ------------------------------------------------- verify: the regions' ellipse frames
# (vision.detect_pattern._looked: every region's E for the first look at once)

__all__ += ["region_frames"]  # (this section's kernel)

@njit(cache=True)
def region_frames(covs: NDArray) -> tuple[NDArray, NDArray]:
    """Each region's ellipse frame from its second moments (covs (K, 2, 2), the lower
    triangle read, as numpy's eigh): E = [v1 2 sqrt(l1), v0 2 sqrt(l0)] (l1 >= l0 the
    eigenvalues, v1, v0 their unit vectors; `_region_frames_numpy`'s eigh in closed form:
    the major axis at half the angle atan2(2 b, a - c), l0 as det / l1), and whether l0
    > 0 (E left 0 where not). (K,) bool, (K, 2, 2). The axes' signs and, for a round
    region, their directions are not numpy's: E's ellipse is (E E^T to rounding)."""
    n = covs.shape[0]
    ok = np.zeros(n, np.bool_)
    e_mats = np.zeros((n, 2, 2))
    for k in range(n):
        a, b, c = covs[k, 0, 0], covs[k, 1, 0], covs[k, 1, 1]
        half_diff = 0.5 * (a - c)
        r = math.hypot(half_diff, b)
        l1 = 0.5 * (a + c) + r
        if not l1 > 0.0:
            continue
        l0 = (a * c - b * b) / l1
        if not l0 > 0.0:
            continue
        ok[k] = True
        phi = 0.5 * math.atan2(b, half_diff)
        cp, sp = math.cos(phi), math.sin(phi)
        s1, s0 = 2.0 * math.sqrt(l1), 2.0 * math.sqrt(l0)
        e_mats[k, 0, 0], e_mats[k, 1, 0] = cp * s1, sp * s1
        e_mats[k, 0, 1], e_mats[k, 1, 1] = -sp * s0, cp * s0
    return ok, e_mats


# ------------------------------------------- cross fit: each line's bar kept
# (cross_checks reads the fitted lines' bars one by one over the disc: the cross fit's
# model has them already)

@njit(cache=True)
def _lines_and_bars_at(pix: NDArray, rq: NDArray, reach_q: float, cx: float, cy: float,
                      thetas: NDArray, half_widths: NDArray, sigma: float
                      ) -> tuple[NDArray, NDArray]:
    """`_lines_at`'s lines' brightness (to the bit: `_bars_light`'s products) and each
    line's bar in it, 1 - (1 - bar) as `_bar` takes it ((n, lines), 0 beyond reach_q)."""
    n = pix.shape[0]
    n_lines = thetas.shape[0]
    k = 1.0 / (math.sqrt(2.0) * sigma)
    sins, coss = np.sin(thetas), np.cos(thetas)
    out = np.zeros(n)
    bars = np.zeros((n, n_lines))
    for i in range(n):
        if rq[i] <= reach_q:
            dx, dy = pix[i, 0] - cx, pix[i, 1] - cy
            miss = 1.0
            for b in range(n_lines):
                dist = -sins[b] * dx + coss[b] * dy
                hw = half_widths[b]
                miss_b = 1.0 - 0.5 * (_erf((hw - dist) * k) + _erf((hw + dist) * k))
                bars[i, b] = 1.0 - miss_b
                miss *= miss_b
            out[i] = 1.0 - miss
    return out, bars
