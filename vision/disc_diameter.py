"""The apparent diameter of a detected disc: the target's image model fitted to its rim.

The detector's rim ellipse (vision.detect_pattern: rays crossing the level half-way
between the disc and the background) reads a small disc large: the disc's level comes
from a core that its blurred white lines lift (at 80-100 m at 640 x 480 the 10 px disc is
mostly line), so the half-way level sits too high and the rays cross it too far out
(+7-15 % at 100 m). Here the rim is fitted instead, in linear light (the camera's gamma
undone, where blur and the pixel's footprint act), by one least squares over a band
about it:

    light(p) = k B(p) (1 - D(p)) + D(p) (a + b L(p))

with D the disc's blurred coverage (a Gaussian blur of sigma, fitted, of the ellipse
c + E diag(s) q; the curved edge's half-light point moves inward by kappa sigma^2 / 2, kappa
its curvature, which D includes), L the lines' blurred bars (from the cross fit: their
crossing and angles; their widths from the target's) and B the background behind the
disc, filled in from around it along rows and columns (it carries a horizon across the
disc, which one level per sector cannot: at 100 m the horizon runs a few pixels above the
10 px disc, and a level per sector read the disc 3-6 % large there). The light levels
(k, a, b) enter linearly and are projected out (variable projection); the nonlinear part
is the two axis scales and the blur (the centre is the first ellipse's: a centre error
moves the rim on opposite sides oppositely, the size to second order). The residuals are
weighted by the camera's slope (grey levels per unit light), so that the fit is one in
grey levels, where the sensor's noise is about even. The axes' 1-sigma comes from the
fit's residuals and its Jacobian, scaled by a factor measured on rendered scenes.
Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.special import erf, ndtr

from vision import detect_kernels as kn
from vision.least_squares import levenberg_marquardt

BAND_SIGMAS = 3.0      # the fit's band about the rim: +- this many blur sigmas ...
BAND_PAD_PX = 2.0      # ... plus this many px (the first rim may be a pixel or so off)
MAX_BAND_PX = 300      # pixels fitted at most (a large disc's band: a regular subsample)
MIN_BAND_PX = 40       # fewer pixels in the band: no fit
ITERATIONS = 4         # Levenberg-Marquardt steps at most (a fit)
# A fit stops after a step under these (the centre and the blur, px; the axis scales,
# relative): near the minimum Gauss-Newton's steps shrink quadratically, so the step just
# taken bounds what is left (the next is ~ its square). The blur counts too: a sharp rim's
# blur moves slowly, and the axes with it. The centre's step is looser: the size, all that
# is kept, moves with it only to second order.
CONVERGED_CENTRE_PX = 0.05
CONVERGED_SCALE = 1e-3
CONVERGED_BLUR_PX = 5e-3
FIT_ROUNDS = 2         # fits at most, each with the band and background about the last
REFIT_PX = 0.5         # ... until a fit moves the axes by less than this (px)
SCALE_LIMITS = (0.5, 1.5)     # the fitted axes within these factors of the first rim's
BLUR_LIMITS_PX = (0.25, 3.0)  # the fitted blur sigma (optics + pixel footprint), px
# a rough first size (the small-disc path's size grid) of a disc up to this (px): the
# fit starts from the best of these sizes, each with the background filled in behind it
SCAN_MAX_PX = 20.0
SCAN_SCALES = (0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3)
MIN_DN = 4.0           # grey levels below this weigh as this (the gamma's slope at 0)
# The background is filled in over the disc and its blurred rim (out to this many blur
# sigmas + px beyond the rim, where the disc's blur has faded to < 1 %) ...
FILL_SIGMAS, FILL_PAD_PX = 2.5, 1.0
EDGE_PX = 2            # ... from the mean of this many pixels past either end of a row
FILL_AGREE_FLOOR = 0.05  # ... row and column fills weighed 1 / (ends' difference^2 +
# (this x the background's median light)^2)
# The formal covariance (the residuals' variance through the Jacobian) understates the
# axes' scatter: the residuals are not the white noise it assumes (grass texture and the
# background's fill, JPEG's 8 x 8 blocks, the model's approximations), and more so for a
# small disc. Its 1-sigma times FORMAL_SCALE (D / FORMAL_SCALE_REF_PX) ** FORMAL_SCALE_POWER
# (D the major axis, px) is the measured scatter: on bench vision's scenes (20-100 m, 0-30
# deg, and 60 deg to 50 m; both noise levels; 1428 detections of seeds 200 and 300), the
# line (log-log) through each distance's 95th percentile of |major axis error| / formal
# sigma, over 1.96, so that the 95 % interval holds the truth 95 % of the time at each
# size (a factor 1.8 at 48 px to 2.35 at 10 px); checked on other seeds
# (tests/vision/test_detect.py).
FORMAL_SCALE = 2.07
FORMAL_SCALE_REF_PX = 20.0
FORMAL_SCALE_POWER = -0.17
LINE_REACH_SIGMAS = 4.0  # the lines' model out to this many blur sigmas (+ 1 px) of them
_SQRT2 = math.sqrt(2.0)
_SQRT_2PI = math.sqrt(2.0 * math.pi)


@dataclass(frozen=True)
class DiameterFit:
    """The fitted rim: centre (px), E (p = centre + E q; columns the major and minor
    semi-axes), full axes (px), the blur sigma (px), the covariance of the full axes
    (major, minor; px^2: the fit's, scaled by formal_scale), the residual's RMS (grey
    levels), the disc's contrast
    (background minus disc, grey levels) and the pixels fitted."""

    center_px: NDArray
    e_mat: NDArray
    major_px: float
    minor_px: float
    blur_sigma_px: float
    axes_cov_px2: NDArray
    residual_dn: float
    contrast_dn: float
    pixels: int

    @property
    def major_sigma_px(self) -> float:
        """The 1-sigma of the major axis (px)."""
        return math.sqrt(max(float(self.axes_cov_px2[0, 0]), 0.0))


@lru_cache(maxsize=4)
def _luts(gamma: float) -> tuple[NDArray, NDArray]:
    """Per grey level: its light, and the camera's slope there (grey levels per unit
    light), the residuals' weight that makes the fit one in grey levels."""
    g = np.maximum(np.arange(256, dtype=np.float64), MIN_DN) / 255.0
    return g ** gamma, (255.0 / gamma) * g ** (1.0 - gamma)


def _bar_offsets(d: NDArray, thetas: Sequence[float], half_widths: Sequence[float]
                 ) -> NDArray:
    """For unbounded bars through the origin of the offsets d (N, 2) (angles rad,
    half-widths px): each pixel's distances to the bars' two edges, (hw - dist, hw + dist)
    with dist its signed distance across the bar, as rows [edge 1 of each bar, edge 2 of
    each bar] (2 x bars, N). They do not change with the blur: computed once a problem."""
    dist = [-math.sin(th) * d[:, 0] + math.cos(th) * d[:, 1] for th in thetas]
    return np.array([hw - di for hw, di in zip(half_widths, dist, strict=True)]
                    + [hw + di for hw, di in zip(half_widths, dist, strict=True)])


def _bars(edges: NDArray, sigma_px: float) -> tuple[NDArray, NDArray]:
    """The bars of `_bar_offsets` (`edges`) blurred by a Gaussian of `sigma_px`: their
    union's brightness 0..1 and its derivative in sigma. (The disc's coverage ends them at
    the rim: a Gaussian is separable, so blur(disc x bar) = blur(disc) x blur(bar) where a
    bar meets a straight rim square on.) One erf and one exp over all the edges at once."""
    k = 1.0 / (_SQRT2 * sigma_px)
    n_bars = len(edges) // 2
    z = edges * k
    ez = erf(z)
    # d bar / d sigma = d bar / d k * d k / d sigma, dk/dsigma = -k / sigma
    ex = np.exp(-z * z) * edges
    dscale = -k / sigma_px / math.sqrt(math.pi)
    if n_bars == 2:
        # (the cross's two lines, written out: 1 - miss, miss = (1 - bar_0)(1 - bar_1))
        m_0 = 1.0 - 0.5 * (ez[0] + ez[2])
        m_1 = 1.0 - 0.5 * (ez[1] + ez[3])
        return 1.0 - m_0 * m_1, m_1 * ((ex[0] + ex[2]) * dscale) \
            + m_0 * ((ex[1] + ex[3]) * dscale)
    parts = []
    miss = np.ones(edges.shape[1])
    for i in range(n_bars):
        bar = 0.5 * (ez[i] + ez[n_bars + i])
        dbar = (ex[i] + ex[n_bars + i]) * dscale
        parts.append((1.0 - bar, dbar))
        miss *= 1.0 - bar
    dmiss = np.zeros(edges.shape[1])
    for i, (_, dbar) in enumerate(parts):
        others = np.ones(edges.shape[1])
        for j, (m_j, _) in enumerate(parts):
            if j != i:
                others *= m_j
        dmiss -= others * dbar
    return 1.0 - miss, -dmiss


def _bar_end_moment(edges: NDArray, sigma_px: float) -> NDArray:
    """For the pixels of `_bar_offsets` (`edges`): m = E[y^2 - d^2 | y in a bar] (px^2),
    over the blur's offsets that land in a bar (weighed by each bar's brightness), d the
    pixel's distance across the bar, y = d + t the sample's, t ~ N(0, sigma^2). A pixel n
    inside the rim sees the (radial) bar's end at n + kappa (d^2 - y^2) / 2 along the bar,
    to second order: the blurred end moves inward by kappa m / 2 (the whole rim's, y
    unbounded, is the disc's kappa sigma^2 / 2). With t cut to the bar's edges
    e_1 = hw - d, e_2 = hw + d away (its mass Z the bar's brightness):
    E[t] = sigma (phi_2 - phi_1) / Z, E[t^2] = sigma^2 - sigma (e_1 phi_1 + e_2 phi_2) / Z
    (phi_i = phi(e_i / sigma)), so m = E[t^2] + 2 d E[t] = sigma^2 - sigma (e_1 phi_2 +
    e_2 phi_1) / Z. For a bar narrower than the blur m hardly moves with sigma (the
    samples are held to the bar): it is taken once a problem."""
    n_bars = len(edges) // 2
    z = edges / (_SQRT2 * sigma_px)
    ez, expz = erf(z), np.exp(-z * z)
    num = (edges[:n_bars] * expz[n_bars:] + edges[n_bars:] * expz[:n_bars]).sum(axis=0)
    z_sum = 0.5 * (ez[:n_bars] + ez[n_bars:]).sum(axis=0)
    # (where no bar is lit the moment is moot, the lines' light nil: the floor keeps it
    # finite)
    return sigma_px ** 2 - sigma_px * num / (_SQRT_2PI * np.maximum(z_sum, 1e-9))


def median(v: NDArray) -> float:
    """np.median's value (the middle one, or the mean of the middle two) by one partition:
    np.median's own checks cost more than the partition on a band's few hundred pixels."""
    n = len(v)
    if n % 2:
        return float(np.partition(v, n // 2)[n // 2])
    part = np.partition(v, (n // 2 - 1, n // 2))
    return float((part[n // 2 - 1] + part[n // 2]) / 2.0)


def _inv2(m: NDArray) -> NDArray:
    """The inverse of a 2 x 2 matrix in closed form (np.linalg.inv's call costs ~10x the
    arithmetic); LinAlgError if singular."""
    a, b, c, d = float(m[0, 0]), float(m[0, 1]), float(m[1, 0]), float(m[1, 1])
    det = a * d - b * c
    if det == 0.0 or not math.isfinite(det):
        raise np.linalg.LinAlgError("singular matrix")
    return np.array([[d / det, -b / det], [-c / det, a / det]])


def _inv3(m: NDArray) -> NDArray:
    """The inverse of a 3 x 3 matrix by its adjugate; LinAlgError if singular."""
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    c00, c01, c02 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c00 + b * c01 + c * c02
    if det == 0.0 or not math.isfinite(det):
        raise np.linalg.LinAlgError("singular matrix")
    return np.array([[c00, c * h - b * i, b * f - c * e],
                     [c01, a * i - c * g, c * d - a * f],
                     [c02, b * g - a * h, a * e - b * d]]) / det


def _half_widths(e_mat: NDArray, thetas: Sequence[float], half_width_q: float) -> list[float]:
    """The lines' half-widths (px) seen through the ellipse p = c + E q: a line of
    half-width `half_width_q` (in radii) along image angle theta is |E^-T n|^-1 times that,
    n its unit normal in the disc's frame."""
    (i00, i01), (i10, i11) = _inv2(e_mat).tolist()
    out = []
    for th in thetas:
        ct, st = math.cos(th), math.sin(th)
        u0, u1 = i00 * ct + i01 * st, i10 * ct + i11 * st  # the line's direction in q
        un = max(math.hypot(u0, u1), 1e-12)
        n0, n1 = -u1 / un, u0 / un
        out.append(half_width_q / max(math.hypot(i00 * n0 + i10 * n1, i01 * n0 + i11 * n1),
                                      1e-12))
    return out


def _rim_distance(q0: NDArray, e0_inv: NDArray, s: NDArray
                  ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """For the ellipse c + E0 diag(s) q, pixels given by q0 = E0^-1 (p - c): each pixel's
    scaled q, |q|, the norm of grad_p |q| (per px) and the signed distance inside the rim
    to first order, (1 - |q|) / |grad |q|| (px)."""
    q = q0 / s
    rq = np.maximum(np.hypot(q[:, 0], q[:, 1]), 1e-9)
    grad = ((q / s) @ e0_inv) / rq[:, None]  # grad_p |q| = M^T q / |q|, M = diag(1/s) E0^-1
    gnorm = np.maximum(np.hypot(grad[:, 0], grad[:, 1]), 1e-12)
    return q, rq, gnorm, (1.0 - rq) / gnorm


def _curvature(q: NDArray, axes: NDArray, rq: NDArray | None = None) -> NDArray:
    """The rim's curvature (1/px) at each point's angle t on the ellipse of semi-axes
    `axes` (q the points over the axes, rq |q|): A0 A1 / (A0^2 sin^2 t + A1^2 cos^2 t)^1.5."""
    if rq is None:
        rq = np.maximum(np.hypot(q[:, 0], q[:, 1]), 1e-9)
    ct, st = q[:, 0] / rq, q[:, 1] / rq
    return axes[0] * axes[1] / np.maximum(
        (axes[0] * st) ** 2 + (axes[1] * ct) ** 2, 1e-18) ** 1.5


class _Window:
    """The pixels about the disc: coordinates (px), light and weights, by a look-up."""

    def __init__(self, gray: NDArray[np.uint8], c0: NDArray, reach_px: float,
                 gamma: float) -> None:
        h, w = gray.shape
        self.x0, self.x1 = max(0, int(c0[0] - reach_px)), min(w, int(c0[0] + reach_px) + 2)
        self.y0, self.y1 = max(0, int(c0[1] - reach_px)), min(h, int(c0[1] + reach_px) + 2)
        self.ok = self.x1 - self.x0 >= 5 and self.y1 - self.y0 >= 5
        lin_lut, sw_lut = _luts(gamma)
        patch = gray[self.y0:self.y1, self.x0:self.x1]
        # (the look-ups by take, the pixels' coordinates by broadcasting: the same arrays
        # as fancy indexing and np.tile / np.repeat, at half their calls' cost)
        self.lin_img = lin_lut.take(patch)
        self.lin, self.sw = self.lin_img.ravel(), sw_lut.take(patch).ravel()
        n_x, n_y = max(0, self.x1 - self.x0), max(0, self.y1 - self.y0)  # (0: not ok)
        pix = np.empty((n_y, n_x, 2))
        pix[:, :, 0] = np.arange(self.x0, self.x1)
        pix[:, :, 1] = np.arange(self.y0, self.y1)[:, None]
        self.pix = pix.reshape(-1, 2)

    def _line_fill(self, sel_a: NDArray, sel_b: NDArray, c: NDArray, quad: NDArray,
                   axis: int) -> tuple[NDArray, NDArray, NDArray]:
        """Fill along rows (axis 0: x varies) or columns (axis 1) of the ellipse
        (p - c)^T Q (p - c) <= 1, at pixels (along sel_a, across sel_b): each line's span,
        linearly between the means of the EDGE_PX pixels past either end (one side only
        at the window's edge); (value, the ends' difference, whether inside)."""
        img = self.lin_img if axis == 0 else self.lin_img.T
        a0, b0 = (self.x0, self.y0) if axis == 0 else (self.y0, self.x0)
        n_a, n_b = img.shape[1], img.shape[0]
        qa, qb, qab = quad[axis, axis], quad[1 - axis, 1 - axis], quad[0, 1]
        lines = np.arange(n_b)
        db = lines + b0 - c[1 - axis]
        disc = qab * qab * db * db - qa * (qb * db * db - 1.0)
        root = np.sqrt(np.maximum(disc, 0.0))
        lo = np.ceil(c[axis] + (-qab * db - root) / qa).astype(int) - a0
        hi = np.floor(c[axis] + (-qab * db + root) / qa).astype(int) - a0
        has = (disc > 0) & (hi >= lo)
        # the EDGE_PX pixels past either end of each line, gathered at once by their flat
        # index in the window ([side, k, line]); those off the window count for nothing
        steps = np.arange(1, EDGE_PX + 1)[:, None]
        idx = np.stack((lo - steps, hi + steps))
        ok = has & (idx >= 0) & (idx < n_a)
        idx = np.clip(idx, 0, n_a - 1)
        width = self.lin_img.shape[1]
        flat = lines * width + idx if axis == 0 else idx * width + lines
        vals = np.where(ok, self.lin[flat], 0.0)
        sums, counts = vals.sum(axis=1), ok.sum(axis=1)
        means = sums / np.maximum(counts, 1)
        v_l = np.where(counts[0] > 0, means[0], means[1])
        v_r = np.where(counts[1] > 0, means[1], means[0])
        x_l, x_r = lo - 0.5 * (EDGE_PX + 1), hi + 0.5 * (EDGE_PX + 1)
        b_i = sel_b - b0
        a_i = sel_a - a0
        inside = has[b_i] & (a_i >= lo[b_i]) & (a_i <= hi[b_i])
        t = (a_i - x_l[b_i]) / np.maximum(x_r[b_i] - x_l[b_i], 1e-9)
        value = v_l[b_i] + (v_r[b_i] - v_l[b_i]) * t
        return value, np.abs(v_r - v_l)[b_i], inside

    def background(self, sel: NDArray, c: NDArray, e_fill: NDArray) -> NDArray:
        """The light behind the disc at pixels `sel`: inside the ellipse c + E_fill q
        (the disc and its blurred rim) filled in along the pixel's row and its column,
        each weighed by how well its two ends agree (1 / (difference^2 + floor^2)): a
        horizon is carried across along the rows (a column's ends, sky and grass,
        disagree), a vertical edge along the columns, even grass by both alike. (A
        diffusion fill, cv2.inpaint, pours the sky down into the disc, a linear ramp
        down a column across the horizon is as wrong.) Outside it, the pixel's own light."""
        lin = self.lin[sel]
        qf = _inv2(e_fill)
        quad = qf.T @ qf
        px = self.pix[sel, 0].astype(int)
        py = self.pix[sel, 1].astype(int)
        # (compiled: vision.detect_kernels.line_fill is `_line_fill` in one pass)
        v_r, d_r, inside = kn.line_fill(self.lin_img, self.x0, self.y0, px, py, c[0], c[1],
                                        quad[0, 0], quad[1, 1], quad[0, 1], 0, EDGE_PX)
        v_c, d_c, _ = kn.line_fill(self.lin_img, self.y0, self.x0, py, px, c[1], c[0],
                                   quad[1, 1], quad[0, 0], quad[0, 1], 1, EDGE_PX)
        outside = ~inside
        ref = median(lin[outside]) if outside.any() else median(lin)
        floor2 = (FILL_AGREE_FLOOR * ref) ** 2
        w_r, w_c = 1.0 / (d_r * d_r + floor2), 1.0 / (d_c * d_c + floor2)
        return np.where(inside, (w_r * v_r + w_c * v_c) / (w_r + w_c), lin)


def _as_array(v: NDArray | float, n: int) -> NDArray:
    """`v` as a float64 array of n (a scalar repeated)."""
    return v if isinstance(v, np.ndarray) else np.full(n, float(v))


class _Problem:
    """The band's pixels, their light, weights and background, and the model with its
    Jacobian in (cx, cy, s1, s2, sigma)."""

    def __init__(self, win: _Window, sel: NDArray, c: NDArray, e0: NDArray, s: NDArray,
                 sigma0: float, bg: NDArray, lines_center: NDArray,
                 thetas: Sequence[float], half_width_q: float, bar_ends: bool = True
                 ) -> None:
        self.sigma0 = sigma0
        self.lin, self.sw, self.bg = win.lin[sel], win.sw[sel], bg
        self.e0 = e0
        self.sv = np.hypot(e0[0], e0[1])  # the semi-axes (E0's columns are orthogonal)
        self.u_mat = e0 / self.sv
        self.pix = win.pix[sel]
        self.d_lines = win.pix[sel] - lines_center
        self.thetas = list(thetas)
        # (the lines' widths through the first ellipse of the problem: a fit moves the
        # axes by a few per cent, the widths' effect on the rim by far less)
        self.half_widths = _half_widths(e0 * s, self.thetas, half_width_q)
        # the lines' model only where they reach (their blur's tail past LINE_REACH_SIGMAS
        # of the widest blur a fit takes is nil): most of a large disc's band is off them
        reach = LINE_REACH_SIGMAS * max(self.sigma0, 1.0) + 1.0
        near = np.zeros(len(self.pix), dtype=bool)
        for th, hw in zip(self.thetas, self.half_widths, strict=True):
            dist = -math.sin(th) * self.d_lines[:, 0] + math.cos(th) * self.d_lines[:, 1]
            near |= np.abs(dist) <= hw + reach
        self.near_lines = near
        self.near_idx = np.flatnonzero(near)
        self.sw_near = self.sw[near]
        self.edges = _bar_offsets(self.d_lines[near], self.thetas, self.half_widths)
        self.bar_shift: NDArray | float = 0.0
        self.half_kappa_bar: NDArray | float = 0.0
        if self.thetas and bar_ends:
            # the bars' ends' inward shift at the rim, kappa m / 2 (`_bar_end_moment`; the
            # curvature through the problem's first ellipse, as the widths). (Not for the
            # rough size scan, which only ranks sizes 10 % apart: the ends left unshifted,
            # a few hundredths of a pixel, and a scan's problem costs less.)
            pr = (self.pix[near] - c) @ self.u_mat
            axes = self.sv * s
            self.half_kappa_bar = 0.5 * _curvature(pr / axes, axes)
            self.bar_shift = self.half_kappa_bar * _bar_end_moment(self.edges, sigma0)
        # the compiled kernel's inputs: arrays throughout (a bar shift left at 0 as zeros)
        n_near = len(self.near_idx)
        self._k_edges = self.edges if self.thetas else np.zeros((0, n_near))
        self._k_shift = _as_array(self.bar_shift, n_near)
        self._k_half_kappa = _as_array(self.half_kappa_bar, n_near)

    def evaluate(self, theta: NDArray, with_jac: bool
                 ) -> tuple[NDArray, NDArray | None, NDArray]:
        """Weighted residuals (grey levels); the Jacobian with the light levels projected
        out, or None; the light levels x = [k, a, b]: `evaluate_numpy`'s, computed by the
        compiled kernel (vision.detect_kernels.disc_model: one loop over the band instead
        of ~60 numpy calls), the numpy form where its normal matrix is singular."""
        r, jw, x, ok = kn.disc_model(self.pix, self.lin, self.sw, self.bg, self.u_mat,
                                     self.sv, theta, self.near_idx, self._k_edges,
                                     self._k_shift, self._k_half_kappa, bool(self.thetas),
                                     with_jac)
        if not ok:
            return self.evaluate_numpy(theta, with_jac)
        return r, (jw if with_jac else None), x

    def evaluate_numpy(self, theta: NDArray, with_jac: bool
                       ) -> tuple[NDArray, NDArray | None, NDArray]:
        """Weighted residuals (grey levels); the Jacobian with the light levels projected
        out (variable projection, Kaufman's form; analytic, the slow dependences of the
        curvature and the lines' widths on the axes left out) or None; the light levels
        x = [k, a, b]."""
        s, sigma = theta[2:4], theta[4]
        # in the frame of the ellipse's axes (E0 = U diag(sv)): p' = U^T (p - c), semi-axes
        # A = sv s, q = p' / A, w = p' / A^2 (= |q| grad_p |q|, rotated), the distance
        # inside the rim (1 - |q|) |q| / |w|
        pr = (self.pix - theta[:2]) @ self.u_mat
        axes = self.sv * s
        q = pr / axes
        rq = np.maximum(np.hypot(q[:, 0], q[:, 1]), 1e-9)
        w = pr / axes ** 2
        wn = np.maximum(np.hypot(w[:, 0], w[:, 1]), 1e-12)
        dist = (1.0 - rq) * rq / wn
        # the rim's curvature at each pixel's angle t: A0 A1 / (A0^2 sin^2 t + A1^2 cos^2 t)^1.5
        kappa = _curvature(q, axes, rq)
        u = dist / sigma - 0.5 * kappa * sigma
        disc = ndtr(u)  # (the normal CDF: 0.5 (1 + erf(u / sqrt 2)) in one call)
        n_cols = 3 if self.thetas else 2
        a_w = np.empty((len(self.pix), n_cols))
        np.multiply(self.bg * (1.0 - disc), self.sw, out=a_w[:, 0])
        np.multiply(disc, self.sw, out=a_w[:, 1])
        lines = dlines = None
        if self.thetas:
            # The lines' light is blur(disc x bars), not blur(disc) x blur(bars): where a
            # bar ends at the rim only the blur's offsets that stay in the bar see the rim's
            # bend, so its end moves inward by kappa E[y^2 - d^2 | bar] / 2
            # (`_bar_end_moment`), not the disc's kappa sigma^2 / 2 (at 80 m, a 6 px radius
            # and 0.85 px blur, the 1.2 px bar's blurred end sits 0.05 px further out than
            # the disc's rim, by the integral; beside the bar its light is 10-20 % above
            # the product's)
            # (on the pixels near the lines only: elsewhere the column is 0)
            near = self.near_idx
            lines, dlines = _bars(self.edges, sigma)
            u_bar = (dist.take(near) - self.bar_shift) / sigma
            disc_bar = ndtr(u_bar)
            a_w[:, 2] = 0.0
            a_w[near, 2] = disc_bar * lines * self.sw_near
        y_w = self.lin * self.sw
        normal = a_w.T @ a_w
        # (one inverse of the 3 x 3 normal matrix serves the levels and the projection)
        try:
            normal_inv = _inv3(normal) if len(normal) == 3 else np.linalg.inv(normal)
            x = normal_inv @ (a_w.T @ y_w)
        except np.linalg.LinAlgError:
            normal_inv = None
            x = np.linalg.lstsq(a_w, y_w, rcond=None)[0]
        r = y_w - a_w @ x
        if not with_jac:
            return r, None, x
        dens = np.exp(-0.5 * u * u) / _SQRT_2PI
        dl_du = (x[1] - x[0] * self.bg) * dens  # d light / d u (u_bar - u is u-free)
        if lines is not None:
            dl_du_bar = x[2] * lines * (np.exp(-0.5 * u_bar * u_bar) / _SQRT_2PI)
            dl_du[self.near_idx] += dl_du_bar
        # the distance's derivatives (exact but for the curvature's slow change), columns
        # (cx, cy, s1, s2): in the centre (dp'_i/dc_j = -U_ji; d|q|/dp'_i = q_i / (A_i |q|),
        # d|w|/dp'_i = w_i / (A_i^2 |w|)) and in s_i (d|q|/ds_i = -q_i^2 / (s_i |q|),
        # d|w|/ds_i = -2 w_i^2 / (s_i |w|))
        drq = np.empty((len(self.pix), 4))
        dwn = np.empty((len(self.pix), 4))
        drq[:, :2] = -((q / (axes * rq[:, None])) @ self.u_mat.T)
        dwn[:, :2] = -((w / (axes ** 2 * wn[:, None])) @ self.u_mat.T)
        drq[:, 2:] = -(q * q) / (s * rq[:, None])
        dwn[:, 2:] = (-2.0 * (w * w)) / (s * wn[:, None])
        wn2 = wn * wn
        jw = np.empty((len(self.pix), 5))
        # d light / d theta_j = dl_du * ddist_j / sigma, ddist = ((1 - 2|q|) d|q| |w| -
        # (1 - |q|) |q| d|w|) / |w|^2; the residuals' sign and weight folded in
        g = -(dl_du / sigma) * self.sw
        jw[:, :4] = (((1.0 - 2.0 * rq) * wn / wn2 * g)[:, None] * drq
                     - ((1.0 - rq) * rq / wn2 * g)[:, None] * dwn)
        dsig = dl_du * (-dist / sigma ** 2 - 0.5 * kappa)
        if lines is not None:
            # (d u_bar / d sigma = -u_bar / sigma, the shift fixed: d u / d sigma less
            # kappa m / (2 sigma^2) + kappa / 2)
            dsig[self.near_idx] += dl_du_bar * (self.bar_shift / sigma ** 2
                                                + self.half_kappa_bar) \
                + disc_bar * x[2] * dlines
        jw[:, 4] = -dsig * self.sw
        if normal_inv is not None:
            jw -= a_w @ (normal_inv @ (a_w.T @ jw))
        return r, jw, x


def formal_scale(major_px: float) -> float:
    """The factor from the fit's formal 1-sigma to the measured scatter, for a disc whose
    major axis is `major_px`."""
    return FORMAL_SCALE * (max(major_px, 1.0) / FORMAL_SCALE_REF_PX) ** FORMAL_SCALE_POWER


def _subsample(idx: NDArray) -> NDArray:
    return idx[:: int(math.ceil(len(idx) / MAX_BAND_PX))] if len(idx) > MAX_BAND_PX else idx


def _band(pix: NDArray, c: NDArray, e0_inv: NDArray, s: NDArray, lo_px: float, hi_px: float
          ) -> NDArray:
    """The pixels (indices, `_subsample`d) whose distance inside the rim of the ellipse
    c + E0 diag(s) q (`_rim_distance`'s, px) lies in [lo_px, hi_px]: compiled
    (vision.detect_kernels.rim_band, `_band_numpy` in one pass over the window, where
    numpy's ~15 calls cost ~10x its arithmetic)."""
    return kn.rim_band(pix, float(c[0]), float(c[1]), float(e0_inv[0, 0]),
                       float(e0_inv[0, 1]), float(e0_inv[1, 0]), float(e0_inv[1, 1]),
                       float(s[0]), float(s[1]), float(lo_px), float(hi_px), MAX_BAND_PX)


def _band_numpy(pix: NDArray, c: NDArray, e0_inv: NDArray, s: NDArray, lo_px: float,
                hi_px: float) -> NDArray:
    """`_band` in numpy."""
    dist = _rim_distance((pix - c) @ e0_inv.T, e0_inv, s)[3]
    return _subsample(np.nonzero((dist >= lo_px) & (dist <= hi_px))[0])


def _levenberg_marquardt(prob: _Problem, theta: NDArray
                         ) -> tuple[NDArray, NDArray, NDArray, NDArray, float] | None:
    """Minimise the problem's weighted squares from theta (cx, cy, s1, s2, sigma): (theta,
    residuals, projected Jacobian, light levels, cost), or None if singular. Compiled
    (vision.detect_kernels.disc_fit_lm: `_levenberg_marquardt_numpy`'s steps over the
    compiled model); where that model meets a normal matrix it cannot invert, the
    numpy form's fit (whose model then takes the least-squares levels). (The start is
    evaluated here, from Python, so that vision.detect.warm_up's main-path fits compile
    `disc_model`'s own entry too: the rough size scan calls it.)"""
    theta = np.asarray(theta, dtype=np.float64)
    r, jac, x, ok = kn.disc_model(prob.pix, prob.lin, prob.sw, prob.bg, prob.u_mat, prob.sv,
                                  theta, prob.near_idx, prob._k_edges, prob._k_shift,
                                  prob._k_half_kappa, bool(prob.thetas), True)
    if not ok:
        return _levenberg_marquardt_numpy(prob, theta)
    th, r, jac, x, cost, status = kn.disc_fit_lm(
        prob.pix, prob.lin, prob.sw, prob.bg, prob.u_mat, prob.sv, theta, r, jac, x,
        prob.near_idx, prob._k_edges, prob._k_shift,
        prob._k_half_kappa, bool(prob.thetas), ITERATIONS, _LAMBDA_MIN,
        BLUR_LIMITS_PX[0], BLUR_LIMITS_PX[1], CONVERGED_CENTRE_PX, CONVERGED_SCALE,
        CONVERGED_BLUR_PX)
    if status == 0:
        return th, r, jac, x, cost
    return None if status == 1 else _levenberg_marquardt_numpy(prob, theta)


def _levenberg_marquardt_numpy(prob: _Problem, theta: NDArray
                               ) -> tuple[NDArray, NDArray, NDArray, NDArray, float] | None:
    """`_levenberg_marquardt` by vision.least_squares.levenberg_marquardt."""
    def constrain(trial: NDArray) -> NDArray:
        trial[4] = min(max(trial[4], BLUR_LIMITS_PX[0]), BLUR_LIMITS_PX[1])
        return trial

    def converged(delta: NDArray) -> bool:
        return bool(abs(delta[0]) < CONVERGED_CENTRE_PX and abs(delta[1]) < CONVERGED_CENTRE_PX
                    and abs(delta[2]) < CONVERGED_SCALE and abs(delta[3]) < CONVERGED_SCALE
                    and abs(delta[4]) < CONVERGED_BLUR_PX)

    fit = levenberg_marquardt(lambda t: prob.evaluate(t, True), theta, ITERATIONS,
                              converged=converged, lambda_min=_LAMBDA_MIN,
                              constrain=constrain)
    if fit.singular:
        return None
    return fit.x, fit.residuals, fit.jacobian, fit.extra, fit.cost


_LAMBDA_MIN = 1e-7  # the rim fit's damping floor


def _fit_setup(gray: NDArray[np.uint8], center_px: NDArray, e_mat: NDArray, gamma: float,
               blur_sigma_px: float, rough: bool
               ) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, float, float, bool,
                          _Window] | None:
    """`fit_diameter`'s and `_fit_diameter_numpy`'s common start: (U, the semi-axes, E0 = U
    diag(semi-axes) and its inverse, the centre, the band's and the fill's half-widths px,
    whether the sizes are scanned first, the window), or None for a degenerate ellipse or
    a window off the image."""
    u_mat, sv, _ = np.linalg.svd(np.asarray(e_mat, dtype=float))
    e0 = u_mat * sv  # the same ellipse, columns the major and minor semi-axes
    c = np.asarray(center_px, dtype=float)
    if not sv[1] > 0:
        return None
    band_px = BAND_SIGMAS * blur_sigma_px + BAND_PAD_PX
    fill_px = FILL_SIGMAS * blur_sigma_px + FILL_PAD_PX
    small = rough and 2.0 * sv[0] <= SCAN_MAX_PX
    reach = sv[0] * (max(SCAN_SCALES) if small else 1.0) + band_px + EDGE_PX + 2.0
    win = _Window(gray, c, reach, gamma)
    if not win.ok:
        return None
    return u_mat, sv, e0, _inv2(e0), c, band_px, fill_px, small, win


def fit_diameter(gray: NDArray[np.uint8], center_px: NDArray, e_mat: NDArray,
                 lines_center_px: NDArray, thetas: Sequence[float], line_half_width: float,
                 gamma: float, blur_sigma_px: float, rough: bool = False
                 ) -> DiameterFit | None:
    """The disc's rim fitted in `gray` about a first ellipse (centre, E: p = c + E q),
    with the lines from the cross fit (their crossing and image angles; none for a plain
    disc) and their half-width (a fraction of the radius; they run to the rim), the
    camera's gamma and a first blur sigma (px); `rough`: the first size may be far off
    (a scan of sizes starts the fit, for discs up to SCAN_MAX_PX). None if it cannot be
    fitted (too few pixels, degenerate, or the fit leaves SCALE_LIMITS /
    BLUR_LIMITS_PX). `_fit_diameter_numpy`'s fit, each problem set up and fitted by the
    compiled kernels (vision.detect_kernels.disc_problem, disc_fit_round: a round's band,
    background, problem and fit in one call instead of ~60 numpy calls; its set-up cost
    more than its fit), the numpy form where one meets a matrix it cannot invert."""
    u_mat, sv, _ = np.linalg.svd(np.asarray(e_mat, dtype=float))
    if not sv[1] > 0:
        return None
    band_px = BAND_SIGMAS * blur_sigma_px + BAND_PAD_PX
    if not (rough and 2.0 * sv[0] <= SCAN_MAX_PX):
        # (no size scan: the window and the rounds in one compiled call, _fit_setup's
        # window and the rounds below, the same values)
        c = np.asarray(center_px, dtype=float)
        lines_c = np.asarray(lines_center_px, dtype=float)
        lin_lut, sw_lut = _luts(gamma)
        status, theta, r, jac, x, cost, bg = kn.disc_fit(
            gray, float(c[0]), float(c[1]), u_mat, sv, sv[0] * 1.0 + band_px + EDGE_PX + 2.0,
            lin_lut, sw_lut, float(lines_c[0]), float(lines_c[1]),
            np.asarray(list(thetas), dtype=float), line_half_width, blur_sigma_px, band_px,
            FILL_SIGMAS * blur_sigma_px + FILL_PAD_PX, MAX_BAND_PX, MIN_BAND_PX, EDGE_PX,
            FILL_AGREE_FLOOR, FIT_ROUNDS, REFIT_PX, ITERATIONS, _LAMBDA_MIN,
            BLUR_LIMITS_PX[0], BLUR_LIMITS_PX[1], CONVERGED_CENTRE_PX, CONVERGED_SCALE,
            CONVERGED_BLUR_PX)
        if status == 2:
            return _fit_diameter_numpy(gray, center_px, e_mat, lines_center_px, thetas,
                                       line_half_width, gamma, blur_sigma_px, rough)
        if status != 0:
            return None
        # (compiled: kn.disc_fit_result, `_diameter_fit`'s values, its covariance's from
        # J^T J by elimination where numpy's are BLAS's and LAPACK's: ~1e-15 relative)
        ok, e_fit, major, minor, var_major, cov_mm, residual_dn, contrast_dn = \
            kn.disc_fit_result(theta, r, jac, x, cost, bg, u_mat, sv, gamma,
                               SCALE_LIMITS[0], SCALE_LIMITS[1], BLUR_LIMITS_PX[0],
                               BLUR_LIMITS_PX[1], FORMAL_SCALE, FORMAL_SCALE_REF_PX,
                               FORMAL_SCALE_POWER)
        if not ok:
            return None
        return DiameterFit(theta[:2].copy(), e_fit, major, minor, float(theta[4]),
                           np.array([[var_major, cov_mm], [cov_mm, var_major]]),
                           residual_dn, contrast_dn, len(r))
    setup = _fit_setup(gray, center_px, e_mat, gamma, blur_sigma_px, rough)
    if setup is None:
        return None
    u_mat, sv, e0, e0_inv, c, band_px, fill_px, small, win = setup
    # the problems' frame as _Problem takes it (E0 = U diag(sv), from E0's columns)
    p_sv = np.hypot(e0[0], e0[1])
    p_u = e0 / p_sv
    lines_c = np.asarray(lines_center_px, dtype=float)
    th = list(thetas)
    neg_sin = np.array([-math.sin(t) for t in th], dtype=float)
    cos_t = np.array([math.cos(t) for t in th], dtype=float)

    def half_widths(s: NDArray) -> NDArray:
        # (the lines' widths through the problem's first ellipse, as _Problem's)
        return np.array(_half_widths(e0 * s, th, line_half_width), dtype=float)

    def numpy_form() -> DiameterFit | None:
        return _fit_diameter_numpy(gray, center_px, e_mat, lines_center_px, thetas,
                                   line_half_width, gamma, blur_sigma_px, rough)

    theta = np.array([c[0], c[1], 1.0, 1.0, blur_sigma_px])
    if small:
        # the scan (`_fit_diameter_numpy`'s): each size's problem over the same pixels
        common = _band(win.pix, c, e0_inv, np.ones(2),
                       -band_px - (max(SCAN_SCALES) - 1.0) * sv[0], math.inf)
        costs = []
        for scale in SCAN_SCALES:
            s = np.array([scale, scale])
            pix, lin, sw, bg, near_idx, edges, shift, half_kappa, ok = kn.disc_problem(
                win.pix, win.lin, win.sw, win.lin_img, win.x0, win.y0, common, c[0], c[1],
                u_mat, sv * s + fill_px, p_u, p_sv, scale, scale, blur_sigma_px, lines_c[0],
                lines_c[1], neg_sin, cos_t, half_widths(s), False, EDGE_PX,
                FILL_AGREE_FLOOR)
            if not ok:
                return numpy_form()
            rs, _, _, ok = kn.disc_model(pix, lin, sw, bg, p_u, p_sv,
                                         np.array([c[0], c[1], scale, scale, blur_sigma_px]),
                                         near_idx, edges, shift, half_kappa, bool(th), False)
            if not ok:
                return numpy_form()
            costs.append(float(rs @ rs))
        theta[2:4] = SCAN_SCALES[int(np.argmin(costs))]
    fitted, bg = None, None
    for _ in range(FIT_ROUNDS):
        start = theta.copy()
        status, theta, r, jac, x, cost, bg = kn.disc_fit_round(
            win.pix, win.lin, win.sw, win.lin_img, win.x0, win.y0, theta, e0_inv, band_px,
            MAX_BAND_PX, MIN_BAND_PX, u_mat, sv, fill_px, p_u, p_sv, blur_sigma_px,
            lines_c[0], lines_c[1], neg_sin, cos_t, half_widths(theta[2:4]), EDGE_PX,
            FILL_AGREE_FLOOR, ITERATIONS, _LAMBDA_MIN, BLUR_LIMITS_PX[0], BLUR_LIMITS_PX[1],
            CONVERGED_CENTRE_PX, CONVERGED_SCALE, CONVERGED_BLUR_PX)
        if status == 2:
            return numpy_form()
        if status != 0:
            return None
        fitted = (theta, r, jac, x, cost)
        if float(np.max(np.abs(theta[2:4] - start[2:4]) * sv)) < REFIT_PX:
            break
    return _diameter_fit(fitted, bg, sv, e0, gamma)


def _fit_diameter_numpy(gray: NDArray[np.uint8], center_px: NDArray, e_mat: NDArray,
                        lines_center_px: NDArray, thetas: Sequence[float],
                        line_half_width: float, gamma: float, blur_sigma_px: float,
                        rough: bool = False) -> DiameterFit | None:
    """`fit_diameter` with each problem set up in numpy (`_Problem`, `_Window.background`)."""
    setup = _fit_setup(gray, center_px, e_mat, gamma, blur_sigma_px, rough)
    if setup is None:
        return None
    u_mat, sv, e0, e0_inv, c, band_px, fill_px, small, win = setup
    lines = (np.asarray(lines_center_px, dtype=float), thetas, line_half_width)

    def problem(sel: NDArray, cc: NDArray, s: NDArray, bar_ends: bool = True) -> _Problem:
        e_fill = u_mat * (sv * s + fill_px)
        return _Problem(win, sel, cc, e0, s, blur_sigma_px, win.background(sel, cc, e_fill),
                        *lines, bar_ends=bar_ends)

    theta = np.array([c[0], c[1], 1.0, 1.0, blur_sigma_px])
    if small:
        # the scan: each size with the background filled in behind it, over the same
        # pixels (all out to the largest size's band)
        common = _band(win.pix, c, e0_inv, np.ones(2),
                       -band_px - (max(SCAN_SCALES) - 1.0) * sv[0], math.inf)
        costs = []
        for scale in SCAN_SCALES:
            s = np.array([scale, scale])
            rs = problem(common, c, s, bar_ends=False).evaluate(
                np.array([c[0], c[1], scale, scale, blur_sigma_px]), False)[0]
            costs.append(float(rs @ rs))
        theta[2:4] = SCAN_SCALES[int(np.argmin(costs))]
    fitted, prob = None, None
    for _ in range(FIT_ROUNDS):
        band = _band(win.pix, theta[:2], e0_inv, theta[2:4], -band_px, band_px)
        if len(band) < MIN_BAND_PX:
            return None
        start = theta.copy()
        prob = problem(band, theta[:2], theta[2:4])
        fitted = _levenberg_marquardt(prob, theta.copy())
        if fitted is None:
            return None
        theta = fitted[0]
        if float(np.max(np.abs(theta[2:4] - start[2:4]) * sv)) < REFIT_PX:
            break
    return _diameter_fit(fitted, prob.bg, sv, e0, gamma)


def _diameter_fit(fitted: tuple[NDArray, NDArray, NDArray, NDArray, float], bg: NDArray,
                  sv: NDArray, e0: NDArray, gamma: float) -> DiameterFit | None:
    """The fit's result from its last round (theta, residuals, projected Jacobian, light
    levels, cost; `bg` its band's background), or None off SCALE_LIMITS / BLUR_LIMITS_PX
    or singular. (Plain floats for the 2-vectors and the diagonal products, where numpy's
    ~25 small calls cost several times their arithmetic: the same products in the same
    order, `_diameter_fit_numpy`'s values to the bit.)"""
    theta, r, jac, x, cost = fitted
    s0, s1 = float(theta[2]), float(theta[3])
    lo, hi = SCALE_LIMITS
    if not (lo <= s0 <= hi and lo <= s1 <= hi):
        return None
    if not BLUR_LIMITS_PX[0] < theta[4] < BLUR_LIMITS_PX[1]:
        return None
    res_var = cost / max(len(r) - jac.shape[1] - len(x), 1)
    sv0, sv1 = float(sv[0]), float(sv[1])
    scale = formal_scale(2.0 * max(sv0 * s0, sv1 * s1))
    try:
        inv = np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return None
    k = scale ** 2 * res_var
    c22, c23, c33 = k * float(inv[2, 2]), k * float(inv[2, 3]), k * float(inv[3, 3])
    # The axes as their mean and half-difference: the half-difference's magnitude is
    # inflated by the noise (E|d|^2 = d^2 + var d), which for a round disc would read the
    # larger of two noisy axes as the major one (~0.56 sigma large): its square less its
    # variance is taken instead. (The axes' covariance diag(2 sv) C diag(2 sv) entry by
    # entry, (2 sv_i C_ij) 2 sv_j: the matrix products' only non-zero terms.)
    d0, d1 = 2.0 * sv0, 2.0 * sv1
    ax0, ax1 = d0 * s0, d1 * s1
    ca00, ca11, ca01 = d0 * c22 * d0, d1 * c33 * d1, d0 * c23 * d1
    var_half = 0.25 * (ca00 + ca11 - 2.0 * ca01)
    var_mean = 0.25 * (ca00 + ca11 + 2.0 * ca01)
    return _axes_fit(theta, e0, ax0, ax1, var_mean, var_half, x, bg, gamma, res_var, len(r))


def _axes_fit(theta: NDArray, e0: NDArray, ax0: float, ax1: float, var_mean: float,
              var_half: float, x: NDArray, bg: NDArray, gamma: float, res_var: float,
              n_px: int) -> DiameterFit:
    """The result from the fitted axes (ax0, ax1 along e0's columns), their mean's and
    half-difference's variances, the light levels x and the band's background; shared by
    `_diameter_fit` and its numpy form (the same operations in the same order)."""
    mean = 0.5 * (ax0 + ax1)
    half = math.sqrt(max(0.25 * (ax0 - ax1) ** 2 - var_half, 0.0))
    major, minor = mean + half, mean - half
    var_major = var_mean + var_half
    cov_mm = var_mean - var_half  # cov(mean + half, mean - half)
    e_fit = e0 * theta[2:4]
    if ax1 > ax0:
        e_fit = e_fit[:, ::-1]
    e_fit = e_fit * np.array([major, minor]) / (2.0 * np.hypot(*e_fit))
    bg_level = float(x[0]) * median(bg)
    contrast_dn = 255.0 * (max(bg_level, 0.0) ** (1.0 / gamma)
                           - max(float(x[1]), 0.0) ** (1.0 / gamma))
    return DiameterFit(theta[:2].copy(), e_fit, major, minor, float(theta[4]),
                       np.array([[var_major, cov_mm], [cov_mm, var_major]]),
                       math.sqrt(res_var), contrast_dn, n_px)


def _diameter_fit_numpy(fitted: tuple[NDArray, NDArray, NDArray, NDArray, float],
                        bg: NDArray, sv: NDArray, e0: NDArray, gamma: float) -> DiameterFit | None:
    """`_diameter_fit` in numpy."""
    theta, r, jac, x, cost = fitted
    s = theta[2:4]
    if not (SCALE_LIMITS[0] <= s.min() and s.max() <= SCALE_LIMITS[1]):
        return None
    if not BLUR_LIMITS_PX[0] < theta[4] < BLUR_LIMITS_PX[1]:
        return None
    res_var = cost / max(len(r) - jac.shape[1] - len(x), 1)
    scale = formal_scale(2.0 * float(np.max(sv * s)))
    try:
        cov = scale ** 2 * res_var * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return None
    # The axes as their mean and half-difference: the half-difference's magnitude is
    # inflated by the noise (E|d|^2 = d^2 + var d), which for a round disc would read the
    # larger of two noisy axes as the major one (~0.56 sigma large): its square less its
    # variance is taken instead.
    axes = 2.0 * sv * s
    cov_axes = np.diag(2.0 * sv) @ cov[2:4, 2:4] @ np.diag(2.0 * sv)
    var_half = 0.25 * float(cov_axes[0, 0] + cov_axes[1, 1] - 2.0 * cov_axes[0, 1])
    var_mean = 0.25 * float(cov_axes[0, 0] + cov_axes[1, 1] + 2.0 * cov_axes[0, 1])
    return _axes_fit(theta, e0, float(axes[0]), float(axes[1]), var_mean, var_half, x, bg,
                     gamma, res_var, len(r))
