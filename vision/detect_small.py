"""The pattern detector's small-disc path (<= 16 px, 80-100 m at 640 x 480; step 5 of
vision.detect_pattern): candidates where the lines cross on a disc darker than its sides,
each verified by fitting the whole target model in linear light over a few sizes and
shapes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from vision import detect_fit as pf
from vision import detect_kernels as kn
from vision.detect_candidates import CROSS_NARROW_D_PX, cross_candidates
from vision.detect_regions import Pyramid
from vision.detect_types import Detection, PatternConfig
from vision.target import TargetSpec

_CROSS_SAME_PX = 2.0        # two crossings this near are the same place
_UNDARK_RANKS = 2  # the strongest crossings kept when their disc is no darker than its sides
# (the target's crossing is the second now and then: 4 of dev far 640's 10 misses)
# The coarse pass's lift bound (DN, the 2x-reduced level's smoothed point over its box mean;
# vision.detect_candidates' COARSE_MIN_LIFT_DN, 6, for the crossing-led search): the points
# over it are most of what the whole-image pass costs (~6000 a cluttered 1280 x 960 frame,
# each through the coarse ring harmonic and many through the full-resolution windows), and
# the candidates' own coarse lift reads 10 DN and more (see detect_candidates). At 8 DN
# the candidates are the same on every frame but 3 of 1224 of dev seed 1102 at 640 x 480 (a
# second crossing 4-6 px from an 80-100 m target's, the target's kept first) and on all
# 344 of dev seed 1101 at 1280 x 960.
SMALL_COARSE_MIN_LIFT_DN = 8.0


def _dark_against_sides(gray: NDArray[np.uint8], center: NDArray, d_px: float) -> float:
    """How much darker (DN) a small disc about `center` is, its lines erased by a grey
    erosion (which keeps the dark corners between them), than the darkest of its four
    sides (which a horizon does not mimic)."""
    k_e = 5 if d_px >= 9 else 3
    k_in = max(3, int(round(0.6 * d_px)) | 1)
    off = int(round(0.5 * d_px + 0.5 * k_in + 1))
    half = off + k_in // 2 + k_e // 2 + 1
    h, w = gray.shape
    x, y = int(round(center[0])), int(round(center[1]))
    if not (half <= x < w - half and half <= y < h - half):
        return -math.inf
    patch = gray[y - half:y + half + 1, x - half:x + half + 1]
    # (the mean in float: cv2.blur of uint8 rounds it to whole DN, and a 100 m disc 5.2
    # DN darker read 5, not over small_min_contrast_dn 5)
    eroded = cv2.erode(patch, np.ones((k_e, k_e), np.uint8)).astype(np.float32)
    inner = cv2.blur(eroded, (k_in, k_in)).astype(np.float64)
    c = half
    sides = (inner[c, c + off], inner[c, c - off], inner[c + off, c], inner[c - off, c])
    return float(min(sides) - inner[c, c])


def candidates(gray: NDArray[np.uint8], cfg: PatternConfig, d_px: float,
               d_min: float, n_lines: int, pyramid: Pyramid | None = None
               ) -> list[tuple[NDArray, bool]]:
    """The small-disc path's candidates, best first, each as (centre, undark): where the
    lines cross (vision.detect_candidates, at full resolution, share of the rings' variance
    over small_min_share) on a disc darker than its four sides by over small_min_contrast_dn
    (without it a circuit board's crossing traces got through), each place once; at most
    `small_candidates`. The two strongest crossings stay (undark True) when its disc, measured,
    is not that dark: on dark grass at 80-100 m the grass's blotches are as dark as the disc
    (168 of 8704 far targets of dev seeds 71/72/81/82/91/92/101/102/111-114 failed the dark
    test and passed the small checks); `verify_small` then asks more of it. (They replace the
    local-contrast peaks: on the bench's cells they found every target those did, and those
    cost ~3 ms a target-free frame.) `pyramid`: `gray`'s levels, if made already (the
    particle analysis': its 2x-reduced level is the coarse search's)."""
    # (its full-resolution level coarse to fine: the whole-image search there was most of
    # what a target-free frame cost more than one with a target at 1280 x 960)
    cands = cross_candidates(gray, d_min, cfg.small_max_diameter_px, n_lines,
                             cfg.small_candidates, min_share=cfg.small_min_share,
                             pyramid=pyramid, coarse_first=True,
                             coarse_min_lift_dn=SMALL_COARSE_MIN_LIFT_DN)
    out: list[tuple[NDArray, bool]] = []
    places: list[NDArray] = []  # (the distinct places, in the crossings' order)
    for c in cands:
        same = [i for i, p in enumerate(places) if np.hypot(*(c.center_px - p)) <= _CROSS_SAME_PX]
        if not same:
            places.append(c.center_px)
        rank = same[0] if same else len(places) - 1
        # (the same place as a dark one taken already; not as an undark one, whose
        # neighbour may be darker)
        if any(np.hypot(*(c.center_px - p)) <= _CROSS_SAME_PX for p, u in out if not u):
            continue
        dark = _dark_against_sides(gray, c.center_px, d_px)
        if dark > cfg.small_min_contrast_dn:
            out.append((c.center_px, False))
        elif rank < _UNDARK_RANKS and math.isfinite(dark) and not any(
                u and np.hypot(*(c.center_px - p)) <= _CROSS_SAME_PX for p, u in out):
            # (not where the darkness cannot be measured, within ~3 radii of the border:
            # the dark test is the candidates' guard, and a crossing there has no sides;
            # ranked by place, each once: a place's crossing found twice, 0.4 px apart,
            # took both undark ranks and the target's, the next place, was not looked at,
            # dev seed 1306 at 100 m)
            out.append((c.center_px, True))
    return out[: cfg.small_candidates]


# ---------------------------------------------------------------- small discs (< ~16 px)
# At 80-100 m the 1 m disc is 10-12 px across and its 0.1 m lines, blurred and lifted by
# the camera's gamma, cover most of it: the dark mask of the disc falls apart and the rim
# cannot be traced. Small discs get their own candidates (local contrast of the darkest
# parts against the darkest of four sides, which a horizon does not mimic) and their own
# verification: the whole target model, fitted in linear light.

# Small-disc verification: sizes and shapes tried, in units of the candidate's radius
_SMALL_REACH_Q, _SMALL_REACH_PAD_PX = 1.25 * 1.6, 3.0  # the window (a circle), radii + px
_SMALL_RING_Q, _SMALL_RING_PX = 1.4, 3.0  # the background ring: from 1.4 radii, 3 px wide
_SMALL_ROW_RING_Q = 1.8   # the ring the background's rows are read from: from 1.8 radii
_SMALL_MIN_RING_PX = 16
_SMALL_FIT_Q = 1.6        # the model is fitted within this radius
_SMALL_SUPPORT_Q = 1.6 * 1.2  # ... of the largest size tried, for every shape
_SMALL_MIN_FIT_PX = 30
_SMALL_OUTSIDE_Q = (1.15, 1.5)  # just outside the rim: background in the model
_SMALL_FIRST_SIZES = (0.85, 1.05)  # a first look (linear ramps), round
_SMALL_SIZES = (0.8, 1.0, 1.2)     # the size, round
_SMALL_RATIOS = (0.85, 0.65)       # then the shape: axis ratios x major-axis angles
_SMALL_ANGLES_DEG = (0.0, 45.0, 90.0, 135.0)
_SMALL_FINE_SIZES = (0.93, 1.07)   # then the size again, about the fitted crossing
_SMALL_FIRST_NCC_SLACK = 0.2  # the first look may score this far below small_ncc_min
_SMALL_SIZED_SLACK = 0.1      # ... and the sized fit (and its levels) this far
_SMALL_MIN_DISC_RATIO = 0.05  # the lines must be at least twice max(disc ratio, this) bright


@dataclass(frozen=True)
class _SmallFit:
    """The whole target model fitted in linear light through one ellipse: eq. 4.7 over
    the disc and its surround (`ncc`) and over the model's fixed support (`ncc_support`,
    which compares shapes), the lines' angles and half-widths, disc and line light /
    background light, and the mean residual just outside the rim / the disc's contrast
    (a dark square's corners)."""

    ncc: float
    thetas: NDArray
    half_widths: NDArray
    disc_ratio: float
    line_ratio: float
    corner: float
    ncc_support: float
    background_light: float  # the mean background light about the disc


def _small_fit(lin: NDArray, pix: NDArray, g: NDArray, bg: NDArray, ctr: NDArray,
               e_mat: NDArray, spec: TargetSpec, blur: pf.Blur, fast: bool = False,
               support: NDArray | None = None) -> _SmallFit | None:
    """The target model fitted in linear light through the ellipse p = ctr + E q, or
    None. `bg`: each pixel's background light (from around the disc). `fast`: a linear
    ramp for the lines. `support`: the pixels it is fitted to (default: those within
    _SMALL_FIT_Q of the ellipse); its correlation is also taken within _SMALL_FIT_Q.
    `_small_fit_numpy`'s, computed by vision.detect_kernels.small_fit (one kernel for
    its ~50 numpy calls: the small path fits 10-15 shapes a candidate)."""
    ok, ncc, ncc_support, thetas, hws, a, b, bg_all, corner = kn.small_fit(
        lin, pix, g, bg, float(ctr[0]), float(ctr[1]), np.ascontiguousarray(e_mat, np.float64),
        spec.line_count, 0.5 * spec.line_width_m / spec.radius_m, spec.line_reach,
        blur.sigma_px, pf.RAMP_PER_SIGMA, fast,
        support if support is not None else _NO_SUPPORT, support is not None, _SMALL_FIT_Q,
        _SMALL_OUTSIDE_Q[0], _SMALL_OUTSIDE_Q[1], _SMALL_MIN_FIT_PX)
    if not ok:
        return None
    return _SmallFit(ncc, thetas, hws, a / max(bg_all, 1e-6), (a + b) / max(bg_all, 1e-6),
                     corner, ncc_support, bg_all)


_NO_SUPPORT = np.zeros(0, dtype=bool)  # (the kernel's `support` when there is none)


def _blurred_disc(q: NDArray, rq: NDArray, e_mat: NDArray, sigma_px: float) -> NDArray:
    """The disc's share of each pixel (1 inside, 0 outside) with its rim blurred by a
    Gaussian of `sigma_px` across the rim (q, rq: the pixels' ellipse coordinates). Not a
    linear ramp of the same slope: that ends ~1 px out, where the blur still leaves 5-20 %
    of the disc's darkness ("dark outside the rim" on a clear target in the bench's high
    noise)."""
    grad = q @ np.linalg.inv(e_mat) / np.maximum(rq, 1e-9)[:, None]
    px_per_q = 1.0 / np.maximum(np.hypot(grad[:, 0], grad[:, 1]), 1e-9)
    return 0.5 * (1.0 + erf((1.0 - rq) * px_per_q / (math.sqrt(2.0) * sigma_px)))


def _small_fit_numpy(lin: NDArray, pix: NDArray, g: NDArray, bg: NDArray, ctr: NDArray,
                     e_mat: NDArray, spec: TargetSpec, blur: pf.Blur, fast: bool = False,
                     support: NDArray | None = None) -> _SmallFit | None:
    """`_small_fit` in numpy (the reference of its kernel's test)."""
    q, rq = pf.q_coords(pix, ctr, e_mat)
    own = rq < _SMALL_FIT_Q
    use = own if support is None else support
    if own.sum() < _SMALL_MIN_FIT_PX or use.sum() < _SMALL_MIN_FIT_PX:
        return None
    thetas, hws, lines = pf.line_template(pix, ctr, e_mat, q, rq, g, spec, blur.sigma_px, fast)
    disc = _blurred_disc(q, rq, e_mat, blur.sigma_px)
    # lin ~ (1 - disc) bg + disc (a + b lines): a and b by least squares
    y = (lin - (1.0 - disc) * bg)[use]
    a1, a2 = disc[use], (disc * lines)[use]
    m = np.array([[a1 @ a1, a1 @ a2], [a1 @ a2, a2 @ a2]])
    if abs(np.linalg.det(m)) < 1e-12:
        return None
    a, b = np.linalg.solve(m, np.array([a1 @ y, a2 @ y]))
    model = (1.0 - disc) * bg + disc * (a + b * lines)
    ncc = pf.ncc(lin[own], model[own])
    ncc_support = ncc if support is None else pf.ncc(lin[use], model[use])
    bg_all = float(bg[own].mean())
    # just outside the rim the model is background: a dark square's corners are not
    out = (rq > _SMALL_OUTSIDE_Q[0]) & (rq < _SMALL_OUTSIDE_Q[1])
    corner = float((lin[out] - model[out]).mean()) / max(bg_all - a, 1e-6) \
        if out.sum() >= 8 else 0.0
    return _SmallFit(ncc, thetas, hws, a / max(bg_all, 1e-6), (a + b) / max(bg_all, 1e-6),
                     corner, ncc_support, bg_all)


@dataclass(frozen=True)
class _SmallBest:
    """The best small fit so far: its ellipse and its (size, axis ratio, angle rad)."""

    fit: _SmallFit
    e_mat: NDArray
    shape: tuple[float, float, float]


def row_background(pix: NDArray, lin: NDArray, ring: NDArray, center: NDArray) -> NDArray:
    """Each pixel's background light: on its row, interpolated in x between the mean of
    the ring's pixels left of the centre and of those right of it (rows with one side
    only: its mean; rows with none: the nearest row that has). A small disc at 80-100 m
    sits a few pixels under the horizon: a background by sectors of the ring puts the
    sky's level on the grass just above the rim ("dark outside the rim", a correlation
    of 0.6-0.8 on a clear target), a background by rows keeps the horizon where it is."""
    row = (pix[:, 1] - pix[:, 1].min()).astype(int)
    n_rows = int(row.max()) + 1
    x = pix[:, 0]
    sides = []
    for side in (ring & (x < center[0]), ring & (x >= center[0])):
        n = np.bincount(row[side], minlength=n_rows)
        sum_v = np.bincount(row[side], weights=lin[side], minlength=n_rows)
        sum_x = np.bincount(row[side], weights=x[side], minlength=n_rows)
        sides.append((n, sum_v / np.maximum(n, 1), sum_x / np.maximum(n, 1)))
    (n_l, v_l, x_l), (n_r, v_r, x_r) = sides
    one_l, one_r = (n_l > 0) & (n_r == 0), (n_r > 0) & (n_l == 0)
    v_r, x_r = np.where(one_l, v_l, v_r), np.where(one_l, x_l + 1.0, x_r)
    v_l, x_l = np.where(one_r, v_r, v_l), np.where(one_r, x_r - 1.0, x_l)
    have = np.nonzero((n_l > 0) | (n_r > 0))[0]
    nearest = have[np.abs(np.arange(n_rows)[:, None] - have[None, :]).argmin(axis=1)]
    v_l, v_r, x_l, x_r = v_l[nearest], v_r[nearest], x_l[nearest], x_r[nearest]
    t = np.clip((x - x_l[row]) / np.maximum(x_r[row] - x_l[row], 1e-6), 0.0, 1.0)
    return v_l[row] + (v_r[row] - v_l[row]) * t


_NOISE_TRIM = 0.9  # the neighbours' differences' lowest share that gives the noise
# (a half-normal's mean below its 0.9 quantile, 1.645 scales: 0.6575 of its scale)
_TRIMMED_MEAN_PER_SCALE = 0.6575
_MIN_NOISE_PX = 30


def _pixel_noise_dn(win: pf.Window, center: NDArray, r_lo_px: float, r_hi_px: float
                    ) -> float:
    """The pixel noise's standard deviation (DN) about a small disc, from the differences
    of horizontal and of vertical neighbours between `r_lo_px` and `r_hi_px` of `center`
    (clear of the disc): a smooth background's differences are its noise, sqrt(2) of it;
    the mean of their magnitude's lowest _NOISE_TRIM (a line or an edge among them is
    not noise), the smaller of the two directions (a texture's streaks run one way).
    0 when too few pixels. Correlated noise (blur, JPEG) reads low: the bound it sets
    is the stricter."""
    g = win.g.reshape(win.y1 - win.y0, win.x1 - win.x0)
    xy = win.pix.reshape(g.shape + (2,))
    r_px = np.hypot(xy[..., 0] - center[0], xy[..., 1] - center[1])
    use = (r_px > r_lo_px) & (r_px < r_hi_px)
    sigmas = []
    for d, ok in ((np.diff(g, axis=1), use[:, 1:] & use[:, :-1]),
                  (np.diff(g, axis=0), use[1:] & use[:-1])):
        a = np.sort(np.abs(d[ok]))
        if len(a) < _MIN_NOISE_PX:
            return 0.0
        a = a[: int(_NOISE_TRIM * len(a))]
        sigmas.append(float(a.mean()) / (_TRIMMED_MEAN_PER_SCALE * math.sqrt(2.0)))
    return min(sigmas)


def _noise_free_ncc(m: _SmallModel, best: _SmallBest, ctr: NDArray, cfg: PatternConfig
                    ) -> float:
    """The small fit's correlation (eq. 4.7, within _SMALL_FIT_Q) corrected for the pixel
    noise's attenuation (Spearman's): over its reliability, the share of the pixels'
    variance that is not noise. Noise of variance s^2 alone takes a perfect model's
    correlation down to sqrt(1 - s^2 / var): at 80-100 m in the bench's high noise (~5 DN
    on a 10 px disc) clear targets read 0.77-0.80 against small_ncc_min 0.8, their
    reliability ~0.9. The noise in linear light: each pixel's (DN) through the camera's
    response at its level."""
    _, rq = pf.q_coords(m.pix, ctr, best.e_mat)
    own = rq < _SMALL_FIT_Q
    var = float(np.var(m.lin[own]))
    noise_dn = m.noise_dn()
    if noise_dn <= 0 or var <= 0:
        return best.fit.ncc
    gam = cfg.camera_gamma
    dlin_dn = gam / 255.0 * np.maximum(m.g[own] / 255.0, 1e-3) ** (gam - 1.0)
    noise_var = float(np.mean((noise_dn * dlin_dn) ** 2))
    return best.fit.ncc / math.sqrt(max(1.0 - noise_var / var, _MIN_RELIABILITY))


_MIN_RELIABILITY = 0.5  # (the noise at most half the variance: beyond it no correction)


def _model_radii_px(a0: float) -> tuple[float, float, float, float, float]:
    """The small model's radii (px) about its centre for a disc of semi-axis a0: the
    background ring's bounds, the support's, the row ring's bounds."""
    return (_SMALL_RING_Q * a0, _SMALL_RING_Q * a0 + _SMALL_RING_PX, _SMALL_SUPPORT_Q * a0,
            _SMALL_ROW_RING_Q * a0, _SMALL_ROW_RING_Q * a0 + _SMALL_RING_PX)


@functools.lru_cache(maxsize=4)
def _lin_of_dn(gamma: float) -> NDArray:
    """The linear light of each grey level 0-255, (g / 255) ** gamma (read-only)."""
    out = (np.arange(256, dtype=np.float64) / 255.0) ** gamma
    out.setflags(write=False)
    return out


def _model_pixels_numpy(win: pf.Window, center: NDArray, a0: float, reach: float,
                        cfg: PatternConfig) -> tuple[NDArray, NDArray, NDArray, NDArray,
                                                     NDArray, NDArray | None]:
    """`_SmallModel`'s pixels in numpy (the reference of its kernel's test): pix, g, lin,
    the ring, the support and the background (None under _SMALL_MIN_RING_PX ring
    pixels)."""
    inside = np.hypot(win.pix[:, 0] - center[0], win.pix[:, 1] - center[1]) < reach
    pix, g = win.pix[inside], win.g[inside]  # (the corners are never used)
    lin = (g / 255.0) ** cfg.camera_gamma
    d = pix - center
    r_px = np.hypot(d[:, 0], d[:, 1])
    ring = (r_px > _SMALL_RING_Q * a0) & (r_px < _SMALL_RING_Q * a0 + _SMALL_RING_PX)
    # every shape is fitted on the same pixels, so that their correlations compare
    support = r_px < _SMALL_SUPPORT_Q * a0
    bg = None
    if ring.sum() >= _SMALL_MIN_RING_PX:
        # (from a ring clear of the largest disc tried and of a dark square's corners)
        row_ring = (r_px > _SMALL_ROW_RING_Q * a0) \
            & (r_px < _SMALL_ROW_RING_Q * a0 + _SMALL_RING_PX)
        bg = row_background(pix, lin, row_ring, center)
    return pix, g, lin, ring, support, bg


class _SmallModel:
    """A small candidate's pixels (a circle about it), in grey and linear light, with each
    pixel's background light from the ring outside the disc, row by row."""

    def __init__(self, win: pf.Window, center: NDArray, a0: float, reach: float,
                 cfg: PatternConfig) -> None:
        # (compiled: vision.detect_kernels.small_model_pixels, `_model_pixels_numpy`'s
        # values in one pass)
        status, self.pix, self.g, self.lin, self.ring, self.support, bg = \
            kn.small_model_pixels(win.pix, win.g, _lin_of_dn(cfg.camera_gamma),
                                  float(center[0]), float(center[1]), reach,
                                  *_model_radii_px(a0), _SMALL_MIN_RING_PX)
        self.a0 = a0
        self._win, self._center, self._reach = win, center, reach
        self._noise_dn: float | None = None
        if status == 1:
            self.bg = bg
        elif status == 2:  # (no row ring: the numpy form's verdict on it, whatever it is)
            self.bg = _model_pixels_numpy(win, center, a0, reach, cfg)[5]

    def noise_dn(self) -> float:
        """The pixel noise about the disc (`_pixel_noise_dn`, clear of the largest disc
        tried), DN; computed once, when first asked (by the final checks only)."""
        if self._noise_dn is None:
            self._noise_dn = _pixel_noise_dn(self._win, self._center,
                                             _SMALL_ROW_RING_Q * self.a0, self._reach)
        return self._noise_dn

    def ellipse(self, shape: tuple[float, float, float]) -> NDArray:
        """E of a (size, axis ratio, major-axis angle rad) shape, sizes in radii."""
        scale, ratio, ang = shape
        # (the columns u a0 s and v a0 s r, u = (cos, sin), v = (-sin, cos), each product
        # in that order in plain floats: the same values as numpy's, ~6 against ~30 us)
        c, s, a0 = math.cos(ang), math.sin(ang), self.a0
        return np.array([[c * a0 * scale, -s * a0 * scale * ratio],
                         [s * a0 * scale, c * a0 * scale * ratio]])

    def ellipse_numpy(self, shape: tuple[float, float, float]) -> NDArray:
        """`ellipse` in numpy (the reference of its test)."""
        scale, ratio, ang = shape
        u = np.array([math.cos(ang), math.sin(ang)])
        v = np.array([-u[1], u[0]])
        return np.column_stack((u * self.a0 * scale, v * self.a0 * scale * ratio))

    def best_of(self, shapes, ctr: NDArray, spec: TargetSpec, blur: pf.Blur, fast: bool,
                best: _SmallBest | None = None) -> _SmallBest | None:
        """The best-correlating of `shapes` (and `best`, if given) about `ctr`."""
        for shape in shapes:
            e = self.ellipse(shape)
            fit = _small_fit(self.lin, self.pix, self.g, self.bg, ctr, e, spec, blur, fast,
                             self.support)
            if fit is not None and (best is None or fit.ncc_support > best.fit.ncc_support):
                best = _SmallBest(fit, e, shape)
        return best


def _lines_crossing(m: _SmallModel, ctr: NDArray, best: _SmallBest, blur: pf.Blur,
                    cfg: PatternConfig, max_shift_px: float) -> NDArray | None:
    """The lines' crossing fitted to the grey levels on the lines' bands inside the core of
    `best`'s ellipse about `ctr`; None where too few pixels lie there, the lines read no
    lighter than the disc, or the crossing moved `max_shift_px` or more."""
    _, rq = pf.q_coords(m.pix, ctr, best.e_mat)
    pad = pf.LINE_BAND_SIGMAS * blur.sigma_px + pf.LINE_BAND_PAD_PX
    near = (rq < pf.CORE_Q) & (pf.lines_band(m.pix, ctr, best.fit.thetas,
                                             best.fit.half_widths + pad) > 0)
    if near.sum() < pf.MIN_LINE_FIT_PX:
        return None
    c_fit, _, beta = pf.fit_lines(m.pix[near], m.g[near], ctr, best.fit.thetas,
                                  best.fit.half_widths, blur.sigma_px, cfg.refine_iterations)
    return c_fit if beta > 0 and np.hypot(*(c_fit - ctr)) < max_shift_px else None


def _small_search(m: _SmallModel, center: NDArray, spec: TargetSpec, cfg: PatternConfig,
                  blur: pf.Blur, trace: list[str] | None) -> tuple[_SmallBest, NDArray] | str:
    """The small model's size, then shape (obliquity), then size again about the fitted
    crossing, with cheap tests between (they reject most candidates before the costly
    shape search and centre fit): (best fit, centre) or the reason to reject."""
    ctr = np.asarray(center, dtype=float)
    best = _cheap_stages(m, ctr, (1.0, 0.0), spec, cfg, blur, trace, softer_levels=True)
    if isinstance(best, str):
        return best
    s = best.shape[0]
    best = m.best_of([(s, rr, aa) for rr in _SMALL_RATIOS
                      for aa in np.radians(_SMALL_ANGLES_DEG)], ctr, spec, blur, False, best)
    s, r, an = best.shape
    shapes = [(s * f, r, an) for f in _SMALL_FINE_SIZES]
    # the centre: the lines' crossing fitted to the grey levels
    c_fit = _lines_crossing(m, ctr, best, blur, cfg, pf.MAX_CENTRE_SHIFT * m.a0 * r)
    if c_fit is not None:
        ctr = c_fit
        shapes.append((s, r, an))
        best = m.best_of(shapes, ctr, spec, blur, False)
        return (_sharper_or_softer(m, best, ctr, spec, cfg), ctr) \
            if best is not None else "no fit"
    return _sharper_or_softer(m, m.best_of(shapes, ctr, spec, blur, False, best), ctr,
                              spec, cfg), ctr


_SMALL_SOFT_BLUR_PX = 1.0  # the softer edge blur a small disc may have (config's: 0.7)


def _soft_blur() -> pf.Blur:
    """The model's blur at the softer edge, _SMALL_SOFT_BLUR_PX (as `pf.blur` builds the
    configured one)."""
    ramp = math.sqrt(1.0 + (pf.RAMP_PER_SIGMA * _SMALL_SOFT_BLUR_PX) ** 2)
    return pf.Blur(ramp, ramp / pf.RAMP_PER_SIGMA)


def _sharper_or_softer(m: _SmallModel, best: _SmallBest, ctr: NDArray, spec: TargetSpec,
                       cfg: PatternConfig) -> _SmallBest:
    """The best fit, or, when it reads "dark outside the rim" or "disc not dark", the best
    at a softer edge (_SMALL_SOFT_BLUR_PX) if that one reads neither: the bench's high
    noise (0.8 px and JPEG 80's smoothing) spreads a 10-12 px disc's rim and its lines
    wider than the configured blur. The model's disc, too sharp, left the blur's tail dark
    outside it (corner -0.12 to -0.17 on clear 80-100 m targets of held-out seed 11, -0.03
    to -0.11 at 0.9-1.1 px); its lines, too narrow, left their spill on the disc (disc
    0.60-0.75 of the background on 9 of dev seeds 72/112/113's misses, all found at the
    softer edge). A dark square's corners reach ~0.4 of the radius out, and a grey blob
    stays grey, which no blur explains."""
    def edge_fits(fit: _SmallFit) -> bool:
        return fit.corner >= -cfg.small_max_corner and fit.disc_ratio <= cfg.small_max_disc_ratio

    if edge_fits(best.fit):
        return best
    s, r, an = best.shape
    soft = m.best_of([(s * f, r, an) for f in (*_SMALL_FINE_SIZES, 1.0)], ctr, spec,
                     _soft_blur(), False)
    return soft if soft is not None and edge_fits(soft.fit) else best


def _check_small(best: _SmallBest, spec: TargetSpec, cfg: PatternConfig,
                 ncc: float | None = None) -> str | None:
    """The small fit's tests: its correlation (`ncc`, default the fit's), a dark disc,
    bright lines, nothing dark just outside the rim, equally spaced lines, the size."""
    fit = best.fit
    if ncc is None:
        if fit.ncc < cfg.small_ncc_min:
            return f"small ncc {fit.ncc:.2f}"
    elif ncc < cfg.small_ncc_min:
        return f"small ncc {ncc:.2f} ({fit.ncc:.2f} with the noise)"
    if fit.disc_ratio > cfg.small_max_disc_ratio:
        return f"disc not dark ({fit.disc_ratio:.2f} of the background)"
    if fit.line_ratio < max(cfg.small_min_line_ratio,
                            2.0 * max(fit.disc_ratio, _SMALL_MIN_DISC_RATIO)):
        return f"lines not bright ({fit.line_ratio:.2f})"
    if fit.corner < -cfg.small_max_corner:
        return f"dark outside the rim ({fit.corner:.2f})"
    if spec.line_count > 1:
        worst = pf.line_spacing_error_deg(best.e_mat, fit.thetas, spec.line_count)
        if worst > cfg.max_line_angle_error_deg:
            return f"lines {worst:.0f} deg off their spacing"
    major = 2.0 * float(np.linalg.svd(best.e_mat, compute_uv=False)[0])
    if major < cfg.min_diameter_px:
        return f"too small ({major:.1f} px)"
    return None


def _small_line_end(m: _SmallModel, best: _SmallBest, ctr: NDArray) -> float | None:
    """How much the lines go on past a small disc's rim (`detect_fit.line_extension` in linear
    light, over the lines' light less the background's), or None if unmeasurable: the
    target's lines end at the rim, a grid's, a chessboard's or crossing lines' do not."""
    fit = best.fit
    scale = fit.background_light * (fit.line_ratio - 1.0)
    if scale <= 0:
        return None
    _, rq = pf.q_coords(m.pix, ctr, best.e_mat)
    ext = pf.line_extension(m.pix, m.lin, ctr, ctr, rq, fit.thetas, fit.half_widths)
    return None if ext is None else ext / scale


def _lines_end_gain(m: _SmallModel, best: _SmallBest, ctr: NDArray, spec: TargetSpec,
                    blur: pf.Blur) -> float:
    """How much better the fitted target explains its support than the same model with its
    lines running on past the rim (lines crossing over a dark blob: clutter lines, a
    window's bars, a letter's strokes): the ratio of their residual sums of squares in
    linear light. Each is the background (`_SmallModel.bg`) plus, by least squares, an
    offset (the background's own error), the disc's darkening (`_blurred_disc`, as in
    `_small_fit`) and the lines' light: the same pixels and parameter count, so n/2 times
    the ratio's log is their likelihood ratio for Gaussian residuals. The target's lines
    end at the rim."""
    ended, running_on, _ = _support_residuals(m, best, ctr, spec, blur)
    return float(running_on @ running_on) / max(float(ended @ ended), 1e-12)


def _support_residuals(m: _SmallModel, best: _SmallBest, ctr: NDArray, spec: TargetSpec,
                       blur: pf.Blur) -> tuple[NDArray, NDArray, NDArray]:
    """`_lines_end_gain`'s two models' residuals in linear light over the model's support
    (the fitted target, its lines ending at the rim; the same with them running on), and
    the support's pixels' ellipse radius rq."""
    use = m.support
    pix, lin, bg = m.pix[use], m.lin[use], m.bg[use]
    q, rq = pf.q_coords(pix, ctr, best.e_mat)
    disc = _blurred_disc(q, rq, best.e_mat, blur.sigma_px)
    th, hw = best.fit.thetas, best.fit.half_widths
    out = []
    for lines in (disc * pf.lines_within(pix, rq, spec.line_reach, ctr, th, hw,
                                         blur.sigma_px),
                  pf.lines_within(pix, rq, math.inf, ctr, th, hw, blur.sigma_px)):
        a = np.column_stack((np.ones(len(pix)), disc, lines))
        coef, *_ = np.linalg.lstsq(a, lin - bg, rcond=None)
        out.append(lin - bg - a @ coef)
    return out[0], out[1], rq


# The support's pixels this far out (ellipse radii) are background only to the fitted
# target: clear of its rim's blur (the model's own "just outside the rim" ring ends here)
_TEXTURE_Q = _SMALL_OUTSIDE_Q[1]
_MIN_TEXTURE_PX = 30
# The texture explains a fit's shortfall only where the fit explains the disc as well as
# the ground: the residual's mean square within _TEXTURE_Q (about the ground's residual
# mean) at most this many times the ground's residual variance. 50 m targets at 60 degrees
# on blotchy grass read 0.7-1.9 (dev seeds 1301-1309); an X on a dark rectangle 3.8
# (target-free seed 1357, its plain ncc_support 0.90), other target-free crossings the
# lines-end look fitted 3.4-22, one 1.4 (its lines running on, lines-end gain 1.2)
_MAX_DISC_RESIDUAL_PER_TEXTURE = 2.5


def _texture_free_ncc_support(m: _SmallModel, best: _SmallBest, residual: NDArray,
                              rq: NDArray) -> float:
    """The fit's ncc_support corrected for what its background cannot explain (Spearman's
    correction, as `_noise_free_ncc`, with the error's variance the fitted target's
    residual over the support's background pixels, rq over _TEXTURE_Q: the pixel noise and
    the ground's texture, which the row background (`row_background`) does not model). A
    narrow disc's support (a circle of 1.92 of its semi-major axis) is ~85 % background:
    on blotchy dark grass with no sky in it, that texture alone held clear 50 m targets
    at 60 degrees to an ncc_support of 0.65-0.90; with the sky's step in the support (which
    the rows do model) they read 0.93-0.99. Not corrected where the disc's residual is over
    _MAX_DISC_RESIDUAL_PER_TEXTURE times the ground's (the model does not explain the disc:
    a dark rectangle's corners). `residual`, `rq`: `_support_residuals`' first and last."""
    lin = m.lin[m.support]
    var = float(np.var(lin))
    bg = rq > _TEXTURE_Q
    if var <= 0 or int(bg.sum()) < _MIN_TEXTURE_PX or bg.all():
        return best.fit.ncc_support
    ground = residual[bg]
    texture_var = float(np.var(ground))
    disc_ms = float(np.mean((residual[~bg] - ground.mean()) ** 2))
    if texture_var <= 0 or disc_ms > _MAX_DISC_RESIDUAL_PER_TEXTURE * texture_var:
        return best.fit.ncc_support
    return best.fit.ncc_support / math.sqrt(max(1.0 - texture_var / var, _MIN_RELIABILITY))


def _undark_rejects(m: _SmallModel, best: _SmallBest, ctr: NDArray, spec: TargetSpec,
                    cfg: PatternConfig, texture_free: bool = False) -> str | None:
    """Why a crossing whose disc is no darker than its sides is not taken, or None. Its
    darkness says nothing then, so the whole model must explain the pixels (eq. 4.7 over the
    model's support at least small_undark_min_ncc_support) and its lines must end at the
    rim (`_lines_end_gain` at least small_undark_min_lines_end_gain). Both: of 59 crossings
    of target-free frames and real photos (seeds 34/35/75/83/93/103, the photos at their
    size and as the bench's 640 crops) that passed the small checks, one read 0.95 (a
    clutter line, gain 1.01) and one a gain of 1.66 (an X on a dark blob, 0.90); none passed
    both. 167 of the dev seeds' 168 dark-grass targets did (gain 1.66 and over, ncc_support
    0.94 and over but one). `texture_free`: ncc_support corrected for the ground's texture
    (`_texture_free_ncc_support`; the lines-end look's narrow discs)."""
    blur = pf.blur(cfg)
    if texture_free:
        ended, running_on, rq = _support_residuals(m, best, ctr, spec, blur)
        ncc_support = _texture_free_ncc_support(m, best, ended, rq)
        if ncc_support < cfg.small_undark_min_ncc_support:
            return (f"disc no darker than its sides, ncc_support {ncc_support:.2f} "
                    f"({best.fit.ncc_support:.2f} with the texture)")
        gain = float(running_on @ running_on) / max(float(ended @ ended), 1e-12)
    else:
        if best.fit.ncc_support < cfg.small_undark_min_ncc_support:
            return f"disc no darker than its sides, ncc_support {best.fit.ncc_support:.2f}"
        gain = _lines_end_gain(m, best, ctr, spec, blur)
    if gain < cfg.small_undark_min_lines_end_gain:
        return f"disc no darker than its sides, lines end gain {gain:.2f}"
    return None


def small_model_rejects(gray: NDArray[np.uint8], center: NDArray,
                        axes_px: tuple[float, float], angle_deg: float, spec: TargetSpec,
                        cfg: PatternConfig, trace: list | None = None) -> str | None:
    """Why the small model's cheap stages reject a small disc another path found (the
    whole target fitted in linear light through its ellipse - full axes, major-axis angle
    - first with linear ramps, then sized: `_small_search`'s first two tests, with their
    slack), or None if they pass. Under ~12 px the region verification's own tests thin
    out (no square test, no line-end test) and dark grass blobs with a brighter streak
    across them passed them; the small model's final correlation is not asked for (80-100
    m targets at 60 degrees and on real photographs, which the region verification finds,
    read 0.73-0.79 there)."""
    major, minor = float(max(axes_px)), float(min(axes_px))
    ctr = np.asarray(center, dtype=float)
    m = _small_model(gray, ctr, 0.5 * major, cfg)
    if isinstance(m, str):
        return m
    best = _cheap_stages(m, ctr, (minor / major, math.radians(angle_deg)), spec, cfg,
                         pf.blur(cfg), trace)
    return best if isinstance(best, str) else None


def _small_model(gray: NDArray[np.uint8], ctr: NDArray, a0: float, cfg: PatternConfig
                 ) -> _SmallModel | str:
    """The small model's pixels about `ctr` for a disc of semi-axis ~a0 (px), or why
    there are none to fit."""
    reach = _SMALL_REACH_Q * a0 + _SMALL_REACH_PAD_PX
    win = pf.window(gray, ctr, reach, 5)
    if win is None:
        return "outside the image"
    m = _SmallModel(win, ctr, a0, reach, cfg)
    if m.ring.sum() < _SMALL_MIN_RING_PX:
        return "too few pixels"
    return m


def _cheap_stages(m: _SmallModel, ctr: NDArray, shape: tuple[float, float], spec: TargetSpec,
                  cfg: PatternConfig, blur: pf.Blur, trace: list[str] | None,
                  softer_levels: bool = False) -> _SmallBest | str:
    """The small model's first two stages at one shape (axis ratio, major-axis angle rad):
    the first look over its sizes (linear ramps), then the sized fit, each with its test
    and slack: the sized fit, or the reason to reject. `softer_levels`: the sized fit's
    levels read at the softer edge too (the small path's own search, whose final checks
    refit there; not where these stages are the whole check, `small_model_rejects`: a
    cross on a 14 px dark square in high noise, which the region verification passed, got
    through its levels at the softer edge, seed 34's target-free frames)."""
    best = m.best_of([(s, *shape) for s in _SMALL_FIRST_SIZES], ctr, spec, blur, True)
    if best is None:
        return "no fit"
    pf.note(trace, f"first look {best.fit.ncc:.3f}")
    if best.fit.ncc < cfg.small_ncc_min - _SMALL_FIRST_NCC_SLACK:
        return f"small ncc {best.fit.ncc:.2f} (first look)"
    sized = [(s, *shape) for s in _SMALL_SIZES]
    best = m.best_of(sized, ctr, spec, blur, False)
    if best is None:
        return "no fit"
    why = _sized_rejects(best, cfg)
    if softer_levels and why is not None and why.startswith(_SIZED_LEVELS):
        # (the levels' test at the softer edge too, which the final checks refit a disc
        # too light at (`_sharper_or_softer`): the lines' spill, too narrow in the model,
        # put on the disc read 0.72 of the background here on a clear 100 m target in
        # high noise, dev seed 112, which passes every check at the softer edge)
        soft = m.best_of(sized, ctr, spec, _soft_blur(), False)
        if soft is not None and _sized_rejects(soft, cfg) is None:
            return best
    return best if why is None else why


_SIZED_LEVELS = "disc "  # (the sized fit's levels verdict's text)


def _sized_rejects(best: _SmallBest, cfg: PatternConfig) -> str | None:
    """The sized fit's tests (with their slack): its correlation, a dark disc, bright
    lines."""
    if best.fit.ncc < cfg.small_ncc_min - _SMALL_SIZED_SLACK:
        return f"small ncc {best.fit.ncc:.2f} (sized)"
    if best.fit.disc_ratio > cfg.small_max_disc_ratio + _SMALL_SIZED_SLACK \
            or best.fit.line_ratio < cfg.small_min_line_ratio - _SMALL_SIZED_SLACK:
        return (f"{_SIZED_LEVELS}{best.fit.disc_ratio:.2f} lines {best.fit.line_ratio:.2f} of the "
                "background (sized)")
    return None


# A narrow disc larger than the small path's (a 50 m target at 60 degrees, 19 x 6-12 px at
# 640 x 480) that the region verification missed can still pass every small check: the
# small model's shapes reach a major axis of ~14.5 px (its sizes about a 5.66 px radius)
# and an axis ratio of 0.65, and its support, 1.92 of that radius, ends inside the disc's
# ends, so the fit settles on a smaller disc (8 of 576 dev targets at 50 m / 60 degrees,
# seeds 3031-3039, found 13-50 % small; all 8 found, and sized within -14..+4 %, by the
# crossing-led search's narrow look when the small path does not take them). The test:
# the narrow look's own model pixels (its nominal radius, CROSS_NARROW_D_PX, whose row
# ring is clear of a 24 px disc's ends) fitted with the small fit's ellipse and with
# narrow discs over the small path's largest accepted size (17.6 px: small_max_diameter_px
# 16 x vision.detect_pattern's _SMALL_ACCEPT 1.1), their major axis vertical (a standing
# target turned about the vertical) and the small fit's minor axis.
_LARGER_A0_PX = 0.25 * math.sqrt(CROSS_NARROW_D_PX[0] * CROSS_NARROW_D_PX[1])
_LARGER_MAJORS_PX = (18.0, 20.0, 22.0)
# The larger disc is the better explanation when the pixels' variance it leaves unexplained
# (1 - ncc_support^2, the support's affine regression on the model) is under this share of
# the small fit's: the 8 targets above read 0.56-0.84 (two more 50 m targets the region
# path found first, 0.52 and 0.71); the 184 80-100 m targets the small path took on the
# same seeds (0 and 30 degrees) 1.005 and over (1.005 and 1.03 where clutter held the
# small fit to 0.72 and 0.87, the next 1.12)
_LARGER_MAX_UNEXPLAINED = 0.9


def _larger_disc_unexplained(gray: NDArray[np.uint8], best: _SmallBest, ctr: NDArray,
                             spec: TargetSpec, cfg: PatternConfig) -> float:
    """The least share of the pixels' variance (1 - ncc_support^2) that a narrow disc larger
    than the small path's (_LARGER_MAJORS_PX, see there) leaves unexplained, over the small
    fit's (`best`) on the same pixels: under 1 where the larger disc explains them better;
    inf where it cannot be measured."""
    m = _small_model(gray, ctr, _LARGER_A0_PX, cfg)
    if isinstance(m, str):
        return math.inf
    blur = pf.blur(cfg)
    own = _small_fit(m.lin, m.pix, m.g, m.bg, ctr, best.e_mat, spec, blur, False, m.support)
    if own is None:
        return math.inf
    semi_minor = float(np.linalg.svd(best.e_mat, compute_uv=False)[1])
    least = math.inf
    for major_px in _LARGER_MAJORS_PX:
        e_mat = np.array([[semi_minor, 0.0], [0.0, 0.5 * major_px]])  # (major axis vertical)
        fit = _small_fit(m.lin, m.pix, m.g, m.bg, ctr, e_mat, spec, blur, False, m.support)
        if fit is not None:
            least = min(least, 1.0 - fit.ncc_support ** 2)
    return least / max(1.0 - own.ncc_support ** 2, 1e-12)


def verify_small(gray: NDArray[np.uint8], center: NDArray, e_mat0: NDArray,
                  spec: TargetSpec, cfg: PatternConfig, trace: list | None = None,
                  undark: bool = False) -> Detection | None:
    """A small candidate (centre, ellipse E) as a Detection, or None: its pixels ->
    the model's size and shape search -> checks (`undark`, a crossing whose disc is no
    darker than its sides: `_undark_rejects` too) -> the detection."""
    a0 = float(np.max(np.linalg.svd(e_mat0, compute_uv=False)))
    m = _small_model(gray, np.asarray(center, dtype=float), a0, cfg)
    if isinstance(m, str):
        return pf.note(trace, m)
    found = _small_search(m, center, spec, cfg, pf.blur(cfg), trace)
    if isinstance(found, str):
        return pf.note(trace, found)
    best, ctr = found
    why = _check_small(best, spec, cfg, _noise_free_ncc(m, best, ctr, cfg))
    if why is not None:
        return pf.note(trace, why)
    ext = _small_line_end(m, best, ctr)
    if ext is not None and ext > cfg.max_line_extension:
        return pf.note(trace, f"lines do not end at the rim ({ext:.2f})")
    why = _undark_rejects(m, best, ctr, spec, cfg) if undark else None
    if why is not None:
        return pf.note(trace, why)
    unexplained = _larger_disc_unexplained(gray, best, ctr, spec, cfg)
    if unexplained < _LARGER_MAX_UNEXPLAINED:
        return pf.note(trace, f"a disc larger than the small path's ({unexplained:.2f})")
    e_mat = best.e_mat
    u = np.linalg.svd(e_mat)[0][:, 0]
    angle = math.degrees(math.atan2(u[1], u[0])) % 180.0
    bbox = pf.bbox_inside(ctr, e_mat, gray.shape)
    if bbox is None:
        return pf.note(trace, "not wholly inside the image")
    fit = best.fit
    pf.note(trace, f"ok small ncc {fit.ncc:.2f} disc {fit.disc_ratio:.2f} lines "
                 f"{fit.line_ratio:.2f} corner {fit.corner:.2f}")
    size = pf.disc_size(gray, ctr, e_mat, angle, ctr, fit.thetas, spec, cfg, pf.blur(cfg),
                        rough=True)
    return Detection(center_px=np.asarray(ctr, dtype=float), diameter_px=size.major_px,
                     axes_px=(size.major_px, size.minor_px), angle_deg=angle,
                     score=float(fit.ncc), bbox=bbox,
                     ellipse_center_px=np.asarray(ctr, dtype=float), center_method="lines",
                     diameter_sigma_px=size.sigma_px)
