"""A cross on a dark square told from the target: the outline's likelihood ratio.

The bench's clutter (vision.render, `crossing_lines`) draws two bright lines across a dark
square of the target's darkness. At 12-30 px such a square passes every test of a disc
with lines: its rim's 4th harmonic (vision.detect_pattern's square test) is at the rim
noise's under ~14 px and read 0.01-0.11 on crossed squares where targets' own rims read up
to 0.12-0.13 (the lines blur the rim where they end), the sectors are dark and the lines
cross at the centre. What a square does that a disc's rim cannot is the outline between
the lines: straight sides and corners. A disc's outline, at any pose, is an ellipse (the
affine image of a circle); a square's is a parallelogram (the affine image of a square, to
first order in perspective). So both outlines are fitted to the pixels about the detection
and compared:

    light(p) = k B(p) (1 - S(p)) + a S(p)

in linear light (the camera's gamma undone: blur acts there), S the shape's blurred
coverage, B the background behind it filled in along rows and columns
(vision.disc_diameter's fill: it carries a horizon across), k and a by least squares, the
residuals weighed to grey levels (the sensor noise is about even there). The disc: the
detection's ellipse p = c + E q, |q| <= s, over scales s. The square: the square of the
unit disc's second moments in the same frame (half-side sqrt(3)/2), max(|u|, |v|) <=
s sqrt(3)/2 with (u, v) q turned by psi, over the same scales and every turn (so any
square seen at any pose). Each shape is searched from a coarse grid, its steps then halved
about the best (to 0.0125 of the size and 1.9 deg: a square's fit falls off fast off its
turn). Every pixel of the band about the outline is fitted (a subsample makes the statistic
jump with the ellipse: another sample of the rim for a sub-pixel change). The pixels on
the lines (their template through the ellipse, the crossing fitted as the
verification's) are left out: the lines' light is the same in both and their width and
reach differ between a target and the clutter. The statistic is the log of the ratio of
the best disc's residual sum of squares to the best square's (a Gaussian likelihood ratio
per pixel, n / 2 times it the whole): a square's outline leaves the disc model its
corners and sides' middles to miss.
Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vision import detect_fit as pf
from vision import detect_kernels as kn
from vision import disc_diameter as dd
from vision.detect_types import Detection, PatternConfig
from vision.target import TargetSpec

SQUARE_HALF_SIDE_Q = math.sqrt(3.0) / 2.0  # the square of the unit disc's second moments
# (a square of half-side h has h^2 / 3 along each axis, the unit disc 1 / 4)
SCALES = np.arange(0.8, 1.151, 0.05)      # the outlines' sizes, times the detection's
# (the disc's first grid and both shapes' range)
SQUARE_SCALES = SCALES[::2]               # the square's first grid: these sizes ...
SQUARE_TURNS_RAD = np.radians(np.arange(0.0, 90.0, 15.0))  # ... at these turns (in the
# ellipse's frame)
DISC_HALVINGS, SQUARE_HALVINGS = 2, 3     # then the best's neighbours at half the steps,
# this many times: the disc to 0.0125 of its size, the square to 0.0125 and 1.9 deg
INNER_Q = 0.45         # pixels from this radius (the core is lines and disc in both models)
LINE_PAD_SIGMAS = 0.5  # the lines' pixels: their half-width + this many blur sigmas ...
LINE_PAD_PX = 0.5      # ... + this many px are left out. A cross along a square's diagonals
# hides its corners under the lines, and what tells the square from a disc is left in the
# wedges beside the lines' ends (a corner's dark reaches along its line, a rim's crosses it):
# 2 sigmas + 0.5 px (1.5-2.1 px either side of 1-4 px lines) left those wedges out of 12-20 px
# squares (dev frames of rendered squares crossed along their diagonals: 60 -> 45 taken of
# 1600; the lines' light still left there is the same in both outlines' models)
BAND_SIGMAS, BAND_PAD_PX = 3.0, 2.0  # out to the largest square's corners + this much
# Every pixel of the band is fitted (500-2400 of them from 13 to 40 px). A regular
# subsample of at most 300 (before) made the statistic another sample of the rim's pixels
# for a sub-pixel change of the ellipse (the band's pixel count moves its stride and
# phase): on one detection it read 0.003 or 0.204 for a 0.07 px change of the seed region.
# Over 221 targets of 13-35 px (dev seed 1101, 640 x 480, the in-scope cells at 30-80 m),
# each moved by 12 random shifts of up to 0.15 px and scalings of up to 0.5 %, its
# standard deviation a target was 0.076 (0.013 now) and its largest value 0.26 (0.11): a
# target's own rim over vision.detect_pattern's bound. (A finer grid alone changed neither.)
MIN_PX = 40            # fewer: no verdict
SIDE_RING_Q = (1.45, 1.8)  # the background's ring for its sides' levels: clear of the
# largest square's corners (big_q ~1.41)
N_SIDES = 8            # ... its sectors (in the ellipse's frame, as the outline's pixels)
MIN_SIDE_PX = 3        # ... with at least this many pixels (else left out)
MIN_SIDE_CONTRAST = 0.5  # a side's background at least this share of the ring's contrast
# to the disc: only there is the outline in the pixels (a side about as dark as the disc,
# dark grass under a horizon or a dark part of a photograph, has none, and its own edges
# would read as a square's side)
DISC_QUANTILE = 0.25   # the disc's level: its core's darker quartile (the lines lift the rest)


@dataclass(frozen=True)
class OutlineFit:
    """The outline's verdict numbers: log(RSS of the best disc / RSS of the best square)
    over the sides seen (over 0: the square explains the outline better), and how many of
    the N_SIDES sides were seen: a side's background (the median of a ring clear of the
    shapes, in that sector) less the disc's level (its core's darker quartile) at least
    MIN_SIDE_CONTRAST of the whole ring's median less it (DN)."""

    log_ratio: float
    sides_seen: int


def _residual_sums(cover: NDArray, bg_w: NDArray, w: NDArray, y_w: NDArray) -> NDArray:
    """For each row of coverages `cover` (shapes x pixels): the weighted residual sum of
    squares of light = k B (1 - S) + a S with (k, a) by least squares (the 2 x 2 normal
    equations in closed form; NaN where singular). `bg_w`: B times the weights."""
    a1 = bg_w * (1.0 - cover)
    a2 = w * cover
    s11 = np.einsum("mn,mn->m", a1, a1)
    s12 = np.einsum("mn,mn->m", a1, a2)
    s22 = np.einsum("mn,mn->m", a2, a2)
    b1, b2 = a1 @ y_w, a2 @ y_w
    det = s11 * s22 - s12 * s12
    with np.errstate(divide="ignore", invalid="ignore"):
        det = np.where(det > 1e-12 * s11 * s22, det, np.nan)
        k = (s22 * b1 - s12 * b2) / det
        a = (s11 * b2 - s12 * b1) / det
    return float(y_w @ y_w) - (k * b1 + a * b2)


def _sides_of(q: NDArray) -> NDArray:
    """The side (0..N_SIDES-1, by angle in the ellipse's frame) of each point q."""
    side = (np.arctan2(q[:, 1], q[:, 0]) + math.pi) / (2.0 * math.pi) * N_SIDES
    return np.minimum(side.astype(np.int64), N_SIDES - 1)


def _outline_sides_numpy(g: NDArray, q: NDArray, rq: NDArray) -> tuple[int, int, NDArray]:
    """The ring's and the core's pixel counts and the sides seen (`OutlineFit`'s; compiled:
    vision.detect_kernels.outline_sides)."""
    in_ring = (rq > SIDE_RING_Q[0]) & (rq < SIDE_RING_Q[1])
    ring = g[in_ring]
    core_g = g[rq < pf.CORE_Q]
    if len(ring) == 0 or len(core_g) == 0:
        return len(ring), len(core_g), np.zeros(N_SIDES, dtype=bool)
    sides = kn.sector_medians(ring, _sides_of(q[in_ring]), -np.inf, MIN_SIDE_PX, N_SIDES)
    disc_dn = pf.quantile(core_g, DISC_QUANTILE)
    seen = (sides - disc_dn) >= MIN_SIDE_CONTRAST * max(float(np.median(ring)) - disc_dn, 1.0)
    return len(ring), len(core_g), seen


def _outline_band_numpy(pix: NDArray, q: NDArray, rq: NDArray, seen: NDArray, e_inv: NDArray,
                        band_q: float, pad_px: float, big_q: float, lc: NDArray,
                        thetas: NDArray, clear_px: NDArray) -> tuple[NDArray, NDArray]:
    """The outline's pixels (window indices) and their px per unit of |q| (compiled:
    vision.detect_kernels.outline_band)."""
    band = np.flatnonzero((rq > INNER_Q) & (rq < band_q))
    grad = (q[band] / rq[band, None]) @ e_inv  # grad_p |q|
    px_per_q = 1.0 / np.maximum(np.hypot(grad[:, 0], grad[:, 1]), 1e-9)
    keep = (big_q - rq[band]) * px_per_q >= -pad_px
    keep &= seen[_sides_of(q[band])]
    d = pix[band] - lc
    for th, clear in zip(thetas, clear_px, strict=True):
        keep &= np.abs(-math.sin(th) * d[:, 0] + math.cos(th) * d[:, 1]) > clear
    return band[keep], px_per_q[keep]


def _disc_cover(r: NDArray, per_ramp: NDArray, scale: float) -> NDArray:
    """The disc |q| <= scale's blurred coverage of the pixels (a ramp across its rim)."""
    return np.clip((scale - r) * per_ramp + 0.5, 0.0, 1.0)


def _square_cover(qs: NDArray, e_inv: NDArray, ramp_px: float, scale: float, turn: float
                  ) -> NDArray:
    """The square max(|u|, |v|) <= SQUARE_HALF_SIDE_Q scale, (u, v) q turned by `turn`:
    its blurred coverage (ramps of ramp_px across its sides, ramp_px |grad u| in q)."""
    ct, st = math.cos(turn), math.sin(turn)
    ramp_u = ramp_px * math.hypot(*(ct * e_inv[0] + st * e_inv[1]))
    ramp_v = ramp_px * math.hypot(*(-st * e_inv[0] + ct * e_inv[1]))
    half = SQUARE_HALF_SIDE_Q * scale
    u = np.abs(ct * qs[:, 0] + st * qs[:, 1])
    v = np.abs(-st * qs[:, 0] + ct * qs[:, 1])
    return np.clip((half - u) / ramp_u + 0.5, 0.0, 1.0) * np.clip((half - v) / ramp_v + 0.5,
                                                                   0.0, 1.0)


def _outline_rss_numpy(qs: NDArray, r: NDArray, per_ramp: NDArray, bg_w: NDArray,
                       w: NDArray, y_w: NDArray, e_inv: NDArray, ramp_px: float
                       ) -> tuple[float, float]:
    """The best disc's and the best square's residual sums of squares (NaN where none can
    be fitted): each from its grid (SCALES; SQUARE_SCALES x SQUARE_TURNS_RAD), then its
    steps halved DISC_HALVINGS / SQUARE_HALVINGS times, the best's neighbours tried at
    each (the disc's two sizes, the square's eight of size and turn), sizes within SCALES'
    range (compiled: vision.detect_kernels.outline_rss)."""
    def rss(cover: NDArray) -> float:
        return float(_residual_sums(cover[None, :], bg_w, w, y_w)[0])

    lo, hi = float(SCALES[0]), float(SCALES[-1])
    best_disc, best_s = math.nan, math.nan
    for sc in SCALES:
        val = rss(_disc_cover(r, per_ramp, float(sc)))
        if not math.isnan(val) and (math.isnan(best_disc) or val < best_disc):
            best_disc, best_s = val, float(sc)
    step = float(SCALES[1] - SCALES[0])
    for _ in range(DISC_HALVINGS if not math.isnan(best_disc) else 0):
        step *= 0.5
        centre = best_s
        for sc in (centre - step, centre + step):
            val = rss(_disc_cover(r, per_ramp, sc)) if lo <= sc <= hi else math.nan
            if not math.isnan(val) and val < best_disc:
                best_disc, best_s = val, sc
    best_square, best_sc, best_t = math.nan, math.nan, math.nan
    for sc in SQUARE_SCALES:
        for turn in SQUARE_TURNS_RAD:
            val = rss(_square_cover(qs, e_inv, ramp_px, float(sc), float(turn)))
            if not math.isnan(val) and (math.isnan(best_square) or val < best_square):
                best_square, best_sc, best_t = val, float(sc), float(turn)
    step_s = float(SQUARE_SCALES[1] - SQUARE_SCALES[0])
    step_t = float(SQUARE_TURNS_RAD[1] - SQUARE_TURNS_RAD[0])
    for _ in range(SQUARE_HALVINGS if not math.isnan(best_square) else 0):
        step_s, step_t = 0.5 * step_s, 0.5 * step_t
        c_s, c_t = best_sc, best_t
        for d_s in (-1.0, 0.0, 1.0):
            sc = c_s + d_s * step_s
            if not lo <= sc <= hi:
                continue
            for d_t in (-1.0, 0.0, 1.0):
                if d_s == 0.0 and d_t == 0.0:
                    continue
                val = rss(_square_cover(qs, e_inv, ramp_px, sc, c_t + d_t * step_t))
                if not math.isnan(val) and val < best_square:
                    best_square, best_sc, best_t = val, sc, c_t + d_t * step_t
    return best_disc, best_square


def _outline_lines(pix: NDArray, g: NDArray, q: NDArray, rq: NDArray, e_mat: NDArray,
                   lc: NDArray, minor_px: float, spec: TargetSpec, cfg: PatternConfig
                   ) -> tuple[NDArray, NDArray, NDArray]:
    """The lines the outline's pixels keep clear of (window pixels `pix`, grey levels g,
    q and rq in the detection's ellipse E's frame): their template through the ellipse,
    then the crossing and angles fitted from the detection's crossing `lc` to the grey
    levels near them over the core's pixels (as the verification's cross fit), taken as
    it takes them (minor_px: the ellipse's minor axis); (crossing, angles, half-widths).
    Compiled: vision.detect_kernels.line_refit (`_outline_lines_numpy`'s values, the
    template's harmonic summed in another order: to the last bits)."""
    sig = pf.blur(cfg).sigma_px
    x, y, thetas, half_widths = kn.line_refit(
        pix, g, q, rq, np.ascontiguousarray(e_mat, dtype=np.float64), float(lc[0]),
        float(lc[1]), spec.line_count, 0.5 * spec.line_width_m / spec.radius_m, pf.CORE_Q,
        pf.TEMPLATE_TURN_Q[0], pf.TEMPLATE_TURN_Q[1],
        pf.LINE_BAND_SIGMAS * sig + pf.LINE_BAND_PAD_PX, pf.MIN_LINE_FIT_PX, sig,
        cfg.refine_iterations, pf.LINE_FIT_LAMBDA_MIN, pf.LINE_FIT_CONVERGED_PX,
        pf.LINE_FIT_CONVERGED_RAD, pf.MAX_CENTRE_SHIFT * 0.5 * minor_px)
    return np.array([x, y]), thetas, half_widths


def _outline_lines_numpy(pix: NDArray, g: NDArray, q: NDArray, rq: NDArray, e_mat: NDArray,
                         lc: NDArray, minor_px: float, spec: TargetSpec, cfg: PatternConfig
                         ) -> tuple[NDArray, NDArray, NDArray]:
    """`_outline_lines` in numpy."""
    sig = pf.blur(cfg).sigma_px
    core = np.flatnonzero(rq < pf.CORE_Q)
    g_c, pix_c = g[core], pix[core]
    # (its angles and widths only: the template's image is not used here)
    thetas, half_widths, _ = pf.line_template(pix_c, lc, e_mat, q[core], rq[core], g_c, spec,
                                              sig, image=False)
    near = pf.lines_band(pix_c, lc, thetas, half_widths + pf.LINE_BAND_SIGMAS * sig
                         + pf.LINE_BAND_PAD_PX) > 0
    if np.count_nonzero(near) >= pf.MIN_LINE_FIT_PX:
        c_fit, th_fit, beta = pf.fit_lines(pix_c[near], g_c[near], lc, thetas, half_widths,
                                           sig, cfg.refine_iterations)
        if beta > 0 and np.hypot(*(c_fit - lc)) < pf.MAX_CENTRE_SHIFT * 0.5 * minor_px:
            return c_fit, th_fit, half_widths
    return lc, thetas, half_widths


def square_log_ratio(gray: NDArray[np.uint8], det: Detection, spec: TargetSpec,
                     cfg: PatternConfig, min_sides: int = 0) -> OutlineFit | None:
    """The disc and the square fitted about `det` (`OutlineFit`), or None where it cannot
    be said (a window cut by the image, too few pixels off the lines or in the ring, fewer
    than `min_sides` sides seen). Compiled: the sides, the outline's pixels and the shape
    grid each in one pass, the lines in one call (vision.detect_kernels.outline_sides,
    outline_band, outline_rss, line_refit; `_outline_sides_numpy`, `_outline_band_numpy`,
    `_outline_rss_numpy`, `_outline_lines_numpy` their numpy forms)."""
    c = np.asarray(det.ellipse_center_px, dtype=float)
    e_mat = pf.ellipse_matrix(det.axes_px, det.angle_deg)
    blur = pf.blur(cfg)
    sig = blur.sigma_px
    big_q = SQUARE_HALF_SIDE_Q * math.sqrt(2.0) * float(SCALES[-1])  # the corners' reach
    fill_px = dd.FILL_SIGMAS * sig + dd.FILL_PAD_PX
    reach = big_q * 0.5 * det.axes_px[0] + fill_px + dd.EDGE_PX + 2.0
    win = dd._Window(gray, c, reach, cfg.camera_gamma)
    if not win.ok:
        return None
    q, rq = pf.q_coords(win.pix, c, e_mat)
    g_win = gray[win.y0:win.y1, win.x0:win.x1].ravel().astype(np.float64)
    n_ring, n_core, seen = kn.outline_sides(g_win, q, rq, SIDE_RING_Q[0],
                                            SIDE_RING_Q[1], pf.CORE_Q, N_SIDES, MIN_SIDE_PX,
                                            DISC_QUANTILE, MIN_SIDE_CONTRAST)
    if n_ring < MIN_PX or n_core < MIN_PX // 4 or np.count_nonzero(seen) < min_sides:
        return None
    e_inv = dd._inv2(e_mat)
    # E's singular values and left vectors are the semi-axes and their directions (its
    # columns; an SVD call costs ~10x that)
    semi_px = 0.5 * np.asarray(det.axes_px, dtype=float)
    u_mat = e_mat / semi_px
    # the band: from INNER_Q out to the largest square's corners and their blur (the
    # distance past the rim to first order, (|q| - big_q) / |grad |q||), on the sides seen
    pad_px = BAND_SIGMAS * sig + BAND_PAD_PX
    lc, thetas, half_widths = np.asarray(det.center_px, dtype=float), np.zeros(0), np.zeros(0)
    if spec.has_lines:
        lc, thetas, half_widths = _outline_lines(win.pix, g_win, q, rq, e_mat, lc,
                                                 det.axes_px[1], spec, cfg)
    # (the outline's pixels clear of the lines only)
    clear_px = np.asarray(half_widths, dtype=np.float64) + (LINE_PAD_SIGMAS * sig + LINE_PAD_PX)
    (ia, ib), (ic, id_) = e_inv
    band_q = big_q + pad_px / float(semi_px.min())
    sel, px_per_q = kn.outline_band(win.pix, q, rq, seen, float(ia), float(ib), float(ic),
                                    float(id_), INNER_Q, band_q, pad_px, big_q, float(lc[0]),
                                    float(lc[1]),
                                    np.ascontiguousarray(thetas, dtype=np.float64), clear_px)
    if len(sel) < MIN_PX:
        return None
    bg = win.background(sel, c, u_mat * (semi_px * big_q + fill_px))
    w = win.sw[sel]
    y_w, bg_w = win.lin[sel] * w, bg * w
    # the blurred edges as the verification's outline model: a ramp of blur.ramp_px across
    # the edge, the distance to it to first order (the rim's: (s - |q|) / |grad |q||; a
    # strip's: (h - |u|) / |grad u|)
    best_disc, best_square = kn.outline_rss(
        q[sel], rq[sel], px_per_q / blur.ramp_px, bg_w, w, y_w, SCALES, SQUARE_SCALES,
        SQUARE_TURNS_RAD, SQUARE_HALF_SIDE_Q, np.ascontiguousarray(e_inv), blur.ramp_px,
        float(SCALES[0]), float(SCALES[-1]), DISC_HALVINGS, SQUARE_HALVINGS)
    if not (best_disc > 0.0 and best_square > 0.0):  # (NaN: none could be fitted)
        return None
    return OutlineFit(math.log(best_disc / best_square), int(np.count_nonzero(seen)))
