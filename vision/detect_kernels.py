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

_SQRT1_2 = math.sqrt(0.5)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_INV_SQRT2 = 1.0 / math.sqrt(2.0)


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
                m_b[b] = 1.0 - 0.5 * (math.erf(z1) + math.erf(z2))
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
def lines_brightness(pts: NDArray, cx: float, cy: float, thetas: NDArray,
                     half_widths: NDArray, sigma: float) -> NDArray:
    """vision.detect_fit.lines_model in one loop: the lines' brightness (0..1) at `pts`
    (N, 2), blurred bars through (cx, cy) at `thetas`, 1 - prod_k (1 - bar_k)."""
    n = pts.shape[0]
    k = 1.0 / (math.sqrt(2.0) * sigma)
    sins, coss = np.sin(thetas), np.cos(thetas)
    out = np.empty(n)
    for i in range(n):
        dx, dy = pts[i, 0] - cx, pts[i, 1] - cy
        miss = 1.0
        for b in range(thetas.shape[0]):
            dist = -sins[b] * dx + coss[b] * dy
            hw = half_widths[b]
            miss *= 1.0 - 0.5 * (math.erf((hw - dist) * k) + math.erf((hw + dist) * k))
        out[i] = 1.0 - miss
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
            miss_k[b] = 1.0 - 0.5 * (math.erf(lo) + math.erf(hi))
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
