"""Pattern matching for the disc-with-crossing-lines target (thesis ch. 4, Fig. 4.5).

1. Threshold (eq. 4.4): a pixel is "dark" if below T. T is fixed, or Otsu's, or
   (default) a fraction of the local background (the lower of a median and a grey
   closing over a window of ~3 of each pyramid level's largest discs, on a reduced
   image), which follows the sky/grass split, bright blobs and exposure changes; a
   narrower window keeps the sky's level from spilling under the horizon.
2. Particle analysis over an image pyramid (level L looks for 8-28 px discs at 2**L px
   per px): a grey erosion or opening a little wider than the lines erases them first
   so the disc is one dark region, not four sectors; connected regions (their count is
   eq. 4.5), area, bounding box and aspect ratio w/h (eq. 4.6), fill and moment
   ellipse, filtered to plausible discs; the mask is also eroded a little (and the
   regions grown back) so that a disc of 16 px or more joined to something dark by a
   thin bridge (grass under the horizon, a neighbour) is found on its own.
3. Each region is verified: a first look correlates (eq. 4.7) the disc with the lines'
   template (the target seen through the region's ellipse, i.e. scaled and warped to
   it, so oblique views work; the pattern's turn from the 2n-th angular harmonic).
   Then the rim: rays from the centre find where the grey level crosses half-way (in
   light) between disc and background; a robust ellipse fit through those points gives
   the outline, and too few points on it (a square, clutter touching the disc) rejects
   the region; so does a rim whose radius about the ellipse has a 4th angular harmonic
   over 5.5 % (a small dark square's corners, blurred to within a pixel of a circle;
   tested from a mean diameter of 14 px). The lines are fitted (below), their template
   is correlated again, they must be equally spaced seen through the ellipse and must
   stop at the rim; the rim
   itself is correlated against an antialiased outline. A plain black disc fails the
   lines; a cross on a dark square fails the rim.
4. The centre is the crossing of the lines, fitted by least squares to the grey levels
   around them (a blurred-bar model, centre and angles free): a line crossing maps
   exactly under perspective, an ellipse's centre does not. The diameter is the major
   axis of the target's image model fitted to the rim, starting from the rim ellipse
   (vision.disc_diameter: the disc's blurred edge, the lines and the background behind
   the disc in linear light; the half-way level of the rays reads a small disc large),
   with its 1-sigma.
5. Small discs (<= 16 px: 80-100 m at 640 x 480), when the above finds nothing: their
   blurred lines, lifted by the camera's gamma, cover most of the disc, so the dark
   mask falls apart. Candidates are local-contrast peaks (the grey-eroded centre darker
   than the darkest of four sides, which a horizon does not mimic, with bright lines
   inside), each place once, and only where the cross's angular harmonic holds a
   quarter of a ring's variance (most grass and blob peaks fall there, unverified);
   each is verified by fitting the whole target model (background per sector,
   dark disc, lines turned by the angular harmonic) in linear light over a few sizes and
   shapes, the crossing by the line fit of step 4: its correlation (eq. 4.7), a dark
   disc, bright lines, nothing dark just outside the rim, equally spaced lines.

Where each stage lives: steps 1-2 (the dark mask, its regions) in vision.detect_regions;
the target's image model and the fits both paths share (the line fit, the lines' template,
the window, the disc's size) in vision.detect_fit; step 5 in vision.detect_small; this
module verifies a region (steps 3-4: first look, rim fit, cross fit, checks, score), runs
the pipeline (`detect_pattern`) and verifies a predicted place (`verify_at`, tracking).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from vision import detect_fit as pf
from vision import detect_kernels as kn
from vision import detect_regions as rg
from vision import detect_small as sp
from vision.detect_candidates import CrossCandidate, cross_candidates, narrow_cross_candidates
from vision.detect_square import square_log_ratio
from vision.detect_types import Detection, PatternConfig
from vision.target import TargetSpec

_N_SECTORS = 8          # background sectors about the disc (sky above, ground below differ)
_LEVEL_RING_Q = (1.25, 1.6)   # the ring outside the disc that gives the background level
_SECTOR_RING_Q = (1.2, 1.6)   # the ring whose sectors give the rim model's background
_RIM_BAND_Q = (0.6, 1.4)      # the band about the rim correlated against the outline
_REACH_Q = 1.65         # the verification window's half-width, radii (+ _REACH_PAD_PX)
_REACH_PAD_PX = 2.0
_BG_QUANTILE = 0.3      # the ring's level: its darker side (ground, not sky)
_DISC_QUANTILE = 0.25   # the disc's level
_OFF_LINES_DISC_QUANTILE = 0.5  # ... and off its lines: their middle (the lines, which a low
# quantile gets under, are out)
_LINE_QUANTILE = 0.97   # the lines' level
_MIN_LEVEL_PX = 8       # pixels needed in the ring and in the core to take their levels
_LEVEL_CORE_PS = np.array([_DISC_QUANTILE, _LINE_QUANTILE])  # (_levels' quantiles, as
_LEVEL_RING_PS = np.array([_BG_QUANTILE, 0.25, 0.75])        # arrays for their kernel)
_FIRST_LOOK_NCC_SLACK = 0.4  # the first look may score this far below ncc_cross_min
_PRE_FIT_NCC_SLACK = 0.25    # ... and the template before the line fit this far
_SIZE_SLACK = 1.1  # a verified disc is taken up to this times the largest size the search
# asked for (slack on the verified diameter, not on the search's sizes)
_OFF_LINES = 0.05       # a pixel is off the lines below this much of the lines' model
_SMALL_RIM_SEMI_PX = 12.0  # semi-axes under this: the rim model over three sizes (the
# moments are a pixel or so off) and ncc_rim_min, else ncc_rim_min_large
_RIM_MODEL_SIZES = (0.92, 1.0, 1.08)
_EXTENSION_MIN_SEMI_PX = 0.0  # the line-end test from this minor semi-axis: at every size,
# as the crossing-led search's (pf.line_extension gives no value with too few pixels past the
# rim). From 6 px until session 13: an 11 x 9 px patch of grass blotches under the horizon of
# one of dev seed 1409's backgrounds, a lighter cross between four dark blotches, passed every
# other test (semi-minor 4.2 px) in 6 of 1500 low-noise frames; 3 of them now go
_EXTENSION_MIN_SCALE_DN = 5.0  # a contrast under this makes the line-end test void


def _sector_of(d: NDArray) -> NDArray:
    """The background sector (0.._N_SECTORS-1) of each offset d (N, 2) by its angle."""
    sector = ((np.arctan2(d[:, 1], d[:, 0]) + math.pi) / (2 * math.pi) * _N_SECTORS)
    return np.minimum(sector.astype(int), _N_SECTORS - 1)


def _sector_levels(values: NDArray, sector: NDArray, ring: NDArray, default: float,
                   min_count: int, stat) -> NDArray:
    """Each sector's level: `stat` of `values` on the `ring` in that sector, `default`
    where it has fewer than `min_count` of them."""
    levels = np.full(_N_SECTORS, default)
    ring_values, ring_sector = values[ring], sector[ring]
    for k in range(_N_SECTORS):
        vals = ring_values[ring_sector == k]
        if len(vals) >= min_count:
            levels[k] = stat(vals)
    return levels


def _sector_medians(ring_values: NDArray, ring_sector: NDArray, default: float,
                    min_count: int) -> NDArray:
    """`_sector_levels` with np.median as the statistic, given the ring's values and their
    sectors (compiled: vision.detect_kernels.sector_medians, `_sector_medians_numpy`'s
    values)."""
    return kn.sector_medians(np.ascontiguousarray(ring_values, dtype=np.float64),
                             np.ascontiguousarray(ring_sector, dtype=np.int64),
                             float(default), int(min_count), _N_SECTORS)


def _sector_medians_numpy(ring_values: NDArray, ring_sector: NDArray, default: float,
                          min_count: int) -> NDArray:
    """`_sector_medians` from one numpy sort by sector and value (the same medians: the
    middle value, or the mean of the two)."""
    levels = np.full(_N_SECTORS, default)
    ordered = ring_values[np.lexsort((ring_values, ring_sector))]
    counts = np.bincount(ring_sector, minlength=_N_SECTORS)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    for k in range(_N_SECTORS):
        n = int(counts[k])
        if n >= min_count:
            lo, hi = ordered[starts[k] + (n - 1) // 2], ordered[starts[k] + n // 2]
            levels[k] = lo if n % 2 else float((lo + hi) / 2.0)  # (np.mean's value)
    return levels


# ------------------------------------------------------------ stage: rim fit (large discs)

_EMPTY = np.zeros(0)
_EMPTY.setflags(write=False)


@dataclass(frozen=True)
class RimFit:
    """The rim as an ellipse: centre, E (p = centre + E q), full axes and major-axis
    angle; the fraction of the rim points on it; its radius's 4th angular harmonic, in
    units of the radius (a square's corners)."""

    center_px: NDArray
    e_mat: NDArray
    major_px: float
    minor_px: float
    angle_deg: float
    inlier_fraction: float
    squareness: float
    rim_phi: NDArray = field(default_factory=lambda: _EMPTY)  # the rim points' angles
    # about the ellipse (rad) ...
    rim_resid: NDArray = field(default_factory=lambda: _EMPTY)  # ... and their radial
    # residuals, radii

    def square_harmonic(self) -> tuple[float, float]:
        """The rim radius's 4th harmonic by least squares and its standard error, radii
        (`_harmonic`; (0, inf) without rim points)."""
        return _harmonic(self.rim_phi, self.rim_resid, 4)


@dataclass(frozen=True)
class _Levels:
    """Grey levels (DN) about a candidate: background ring, disc, lines; the ring's spread
    (its interquartile range as a normal sigma: texture, noise, a horizon)."""

    background_dn: float
    disc_dn: float
    lines_dn: float
    background_spread_dn: float

    @property
    def contrast_dn(self) -> float:
        return self.background_dn - self.disc_dn


_RIM_RAYS = 72
_RIM_RAY_UNIT = np.vstack((np.cos(np.linspace(0.0, 2.0 * math.pi, _RIM_RAYS, endpoint=False)),
                           np.sin(np.linspace(0.0, 2.0 * math.pi, _RIM_RAYS, endpoint=False))))
_RIM_RAY_STEPS = np.arange(0.55, 1.6, 0.03)  # along each ray, in units of the current radius
for _a in (_RIM_RAY_UNIT, _RIM_RAY_STEPS):
    _a.setflags(write=False)


# The rays' background by sector: the rays in their order are the sectors' in turn (ray r
# at 2 pi r / _RIM_RAYS from the x axis, _RIM_RAYS_PER_SECTOR a sector, as `_sector_of`
# counts them from -pi: sectors 4..7, 0..3), each sector's level the median of its rays'
# samples from the sector ring's inner radius out (_SECTOR_RING_Q)
_RIM_RAYS_PER_SECTOR = _RIM_RAYS // _N_SECTORS
_RIM_SECTOR_FROM = int(np.argmax(_RIM_RAY_STEPS >= _SECTOR_RING_Q[0]))
_RIM_SECTOR_MEDIAN_K = (_RIM_RAYS_PER_SECTOR * (len(_RIM_RAY_STEPS) - _RIM_SECTOR_FROM)) // 2


def _half_way_dn(disc_dn: float, background_dn: float | NDArray, gamma: float
                 ) -> float | NDArray:
    """The grey level half-way between the disc's and the background's in light (a
    camera's gamma undone: in grey levels the crossing of a blurred edge is pulled
    towards the dark side by ~0.3 sigma of the blur)."""
    return 255.0 * (0.5 * ((disc_dn / 255.0) ** gamma
                           + (background_dn / 255.0) ** gamma)) ** (1.0 / gamma)


def _rim_ellipse(patch: NDArray[np.float32], x0: int, y0: int, ctr: NDArray, e_mat: NDArray,
                 level: float, disc_dn: float | None = None, gamma: float = 1.0,
                 hidden_out: bool = False) -> RimFit | None:
    """The rim as an ellipse through the points where rays from `ctr` (spread through the
    current ellipse `e_mat`) first cross `level` going out of the dark disc; rays that
    start bright (on a line) or never cross are dropped, and points far from the fitted
    ellipse are rejected twice (grass or clutter touching the disc). `disc_dn` given: each
    ray's level is the lower of `level` and the level half-way (in light, `gamma`) from the
    disc's to its sector's background, the median of the sector's rays' samples from
    _SECTOR_RING_Q[0] radii out. `hidden_out`: the points past the rim not counted against
    it (`_rim_fit_hidden_out`: a background as dark as the disc touching it)."""
    dirs = np.ascontiguousarray((e_mat @ _RIM_RAY_UNIT).T)  # px per unit of q along each ray
    s = _RIM_RAY_STEPS
    # (the maps compiled: kn.ray_maps, numpy's ctr + dirs s - x0 and astype to the bit)
    px, py = kn.ray_maps(float(ctr[0]), float(ctr[1]), dirs, s, float(x0), float(y0))
    prof = cv2.remap(patch, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # the rays that start dark (not on a line nor off the disc) and do cross the level,
    # where they cross it (compiled: vision.detect_kernels.rim_points; a Python float
    # level compared as numpy compares it with the float32 profile, in float32)
    if disc_dn is None:
        cmp_level = float(np.float32(level)) if type(level) is float else float(level)
        p = kn.rim_points(prof, cmp_level, float(level), s, float(ctr[0]), float(ctr[1]),
                          dirs)
    else:
        # under the horizon the sky above a disc and the ground below it are tens of DN
        # apart, and one level for all rays (the ring's darker side) put the ground's rim
        # points out in its dark blotches (30 m targets just under the horizon at 1280 x
        # 960). Not a level over `level`: the sector's samples are a fifth of a radius
        # out, and a horizon between them and the rim left the rays there on the ground,
        # under the sky's level, out to the horizon (20 m targets)
        # (the median by np.partition: ~5x cheaper than np.median's here)
        k = _RIM_SECTOR_MEDIAN_K
        sector_bg = np.partition(prof[:, _RIM_SECTOR_FROM:].reshape(_N_SECTORS, -1), k,
                                 axis=1)[:, k]
        ray_level = np.repeat(np.minimum(_half_way_dn(disc_dn, sector_bg, gamma), level),
                              _RIM_RAYS_PER_SECTOR).astype(np.float32)
        # (each ray's profile less its level crosses 0 where the ray crosses its level,
        # between the same two samples)
        p = kn.rim_points(prof - ray_level[:, None], 0.0, 0.0, s, float(ctr[0]),
                          float(ctr[1]), dirs)
    if len(p) < 8:
        return None
    if hidden_out:
        return _rim_fit_hidden_out(p)
    # the ellipse through them, the points far off it rejected twice, and the rim's
    # squareness: a square's outline swells on its diagonals (corners ~41 % further than
    # the sides): the 4th angular harmonic of the rim's radius about the fitted ellipse,
    # all rim points but gross outliers (a disc's is noise; the inlier count alone misses
    # a blurred small square, whose corners are under a pixel off a circle). Compiled:
    # kn.rim_fit, `_rim_fit_numpy`'s steps and values (cv2.fitEllipse's least squares by
    # their normal equations, its float32 results the same), that form where kn.rim_fit
    # leaves a near-singular fit to cv2.fitEllipse
    status, ecx, ecy, w_ax, h_ax, ang, n_kept, rim_phi, rim_resid, squareness = kn.rim_fit(
        p, _RIM_NEAR, _RIM_NEAR_MIN)
    if status == 2:
        fitted = _rim_fit_numpy(p)
        if fitted is None:
            return None
        ecx, ecy, w_ax, h_ax, ang, n_kept, rim_phi, rim_resid, squareness = fitted
    elif status != 0:
        return None
    c, e_new, major, minor, angle = _ellipse_frame_axes(np.array([ecx, ecy]), w_ax, h_ax,
                                                        ang)
    return RimFit(c, e_new, major, minor, angle, n_kept / len(p), float(squareness),
                  rim_phi, rim_resid)


def _rim_fit_numpy(p: NDArray) -> tuple[float, float, float, float, float, int, NDArray,
                                        NDArray, float] | None:
    """`_rim_ellipse`'s fit of its rim points `p` (K >= 8, px) by cv2.fitEllipse and the
    rejection steps (kn.rim_fit's numpy form): the ellipse as cv2.fitEllipse gives it
    (centre x, y, full axes, angle deg), the points kept, the near points' angles and
    residuals and the squareness; None for no ellipse."""
    fitted = _ellipse_rejecting(p, np.ones(len(p), dtype=bool), 3, 2)
    if fitted is None:
        return None
    (ecx, ecy, w_ax, h_ax, ang), q, resid, _, n_kept = fitted
    # (compiled: kn.rim_squareness, `_rim_squareness_numpy`'s value but for its last bits)
    rim_phi, rim_resid, squareness = kn.rim_squareness(q, resid, _RIM_NEAR, _RIM_NEAR_MIN)
    return ecx, ecy, w_ax, h_ax, ang, n_kept, rim_phi, rim_resid, float(squareness)


def _ellipse_rejecting(p: NDArray, keep: NDArray, rounds: int, guarded_rounds: int
                       ) -> tuple[tuple[float, float, float, float, float], NDArray, NDArray,
                                  NDArray, int] | None:
    """cv2.fitEllipse through the rim points `p` (px) that `keep` holds, then the points
    within ~1 px of it kept, until they stay the same or for `rounds`: the ellipse (centre
    x, y, full axes, angle deg), q and the residuals of every point about it, the points
    kept and their count; None for no ellipse, or under 6 points kept after any of the
    first `guarded_rounds` rounds."""
    n_kept, pts = int(np.count_nonzero(keep)), p[keep].astype(np.float32)
    for i in range(rounds):
        (ecx, ecy), (w_ax, h_ax), ang = cv2.fitEllipse(pts)
        if not (w_ax > 0 and h_ax > 0):
            return None
        # the points within ~1 px of it (compiled: kn.rim_inliers; p = c + rot diag(w/2,
        # h/2) q inverted in closed form, rot^T then the axes), until they stay the same
        q, resid, new_keep, n_new, same, pts = kn.rim_inliers(p, ecx, ecy, w_ax, h_ax,
                                                              math.radians(ang), keep)
        if same:
            break
        keep, n_kept = new_keep, n_new
        if i < guarded_rounds and n_kept < 6:
            return None
    return (ecx, ecy, w_ax, h_ax, ang), q, resid, keep, n_kept


_RIM_NEAR = 0.35     # the squareness from the rim points within this many radii ...
_RIM_NEAR_MIN = 8    # ... at least this many (else 0)

# The rim where a background as dark as the disc touches it (dark grass blotches, clutter):
# a ray there stays dark past the disc's edge and first crosses the half-way level out in
# the dark patch, beyond the ellipse: that point says where the patch ends, not where the
# rim is, and is not counted against the ellipse (points inside it, where a ray turns light
# before the rim, still are). 20-30 m targets at 1280 x 960 on dark grass, high noise,
# clutter (dev seeds 2376, 3021, 3027: 96, 38 and 64 px) read 0.62-0.74 of their points on
# the ellipse, under min_rim_inliers; 0.75 and more without those. The rejection runs until
# the points kept stay the same (kn.rim_fit's three rounds left the ellipse pulled out
# towards the patch), at most _RIM_HIDDEN_ROUNDS, and at least _RIM_HIDDEN_MIN_ON of all
# the points must be on the ellipse (most of the rim seen).
_RIM_HIDDEN_ROUNDS = 10
_RIM_HIDDEN_MIN_ON = 0.5
_RIM_HIDDEN_FIRST_KEPT = 0.75  # the rounds start from the fit through the points up to this
# quantile of their residuals about the fit through all (the outer quarter out)


def _rim_fit_hidden_out(p: NDArray) -> RimFit | None:
    """`_rim_ellipse`'s fit of rim points `p` (px) where a dark background may hide the
    rim: cv2.fitEllipse, from the points but the outer ones (_RIM_HIDDEN_FIRST_KEPT), then
    the rejection of the points off it (`kn.rim_inliers`) until the points kept stay the
    same; its inlier fraction over the points on the ellipse and
    inside it (those beyond it, whose rays were still dark there, left out); the squareness
    as `_rim_fit_numpy`'s, about that ellipse. None for no ellipse or under
    _RIM_HIDDEN_MIN_ON of the points on it."""
    # (the first fit through all points is pulled out towards the patch, and the points
    # about it, the patch's among them, hold it there: its outer points left out first)
    (ecx, ecy), (w_ax, h_ax), ang = cv2.fitEllipse(p.astype(np.float32))
    if not (w_ax > 0 and h_ax > 0):
        return None
    _, resid, *_ = kn.rim_inliers(p, ecx, ecy, w_ax, h_ax, math.radians(ang),
                                  np.ones(len(p), dtype=bool))
    fitted = _ellipse_rejecting(p, resid <= np.quantile(resid, _RIM_HIDDEN_FIRST_KEPT),
                                _RIM_HIDDEN_ROUNDS, _RIM_HIDDEN_ROUNDS)
    if fitted is None:
        return None
    (ecx, ecy, w_ax, h_ax, ang), q, resid, keep, n_kept = fitted
    if n_kept < _RIM_HIDDEN_MIN_ON * len(p):
        return None
    n_inside = int(np.count_nonzero(~keep & (resid < 0.0)))
    rim_phi, rim_resid, squareness = kn.rim_squareness(q, resid, _RIM_NEAR, _RIM_NEAR_MIN)
    c, e_new, major, minor, angle = _ellipse_frame_axes(np.array([ecx, ecy]), w_ax, h_ax, ang)
    return RimFit(c, e_new, major, minor, angle, n_kept / (n_kept + n_inside),
                  float(squareness), rim_phi, rim_resid)


def _rim_squareness_numpy(q: NDArray, resid: NDArray) -> tuple[NDArray, NDArray, float]:
    """`_rim_ellipse`'s squareness in numpy: the near points' angles and residuals, and
    twice their residuals' 4th harmonic's amplitude by the uniform-sampling means."""
    near = np.abs(resid) < _RIM_NEAR
    n_near = np.count_nonzero(near)
    if n_near < _RIM_NEAR_MIN:
        return np.zeros(0), np.zeros(0), 0.0
    # (np.mean's values as the sums over the count, without its calls' overhead)
    phi = np.arctan2(q[near, 1], q[near, 0])
    rim_resid = resid[near]
    r_n = rim_resid - rim_resid.sum() / n_near
    squareness = 2.0 * math.hypot(float((r_n * np.cos(4.0 * phi)).sum() / n_near),
                                  float((r_n * np.sin(4.0 * phi)).sum() / n_near))
    return phi, rim_resid, squareness


def _harmonic(phi: NDArray, r: NDArray, k: int) -> tuple[float, float]:
    """The k-th angular harmonic of r(phi): its amplitude and the amplitude's standard
    error, from a least-squares fit of r = c0 + a cos k phi + b sin k phi (the error from
    the fit's own residual scatter). The rays on the lines are missing, so the sampling
    is uneven: a cross on a square hides its corners, or its sides' middles, and the
    uniform-sampling mean (the squareness) reads such a square's harmonic at about half
    its size (0.041 against 0.091 on a 15 px square with a cross along its diagonals);
    the least-squares fit does not. (0, inf) when it cannot be fitted. Compiled
    (vision.detect_kernels.rim_harmonic: `_harmonic_numpy`'s values but for their last
    bits; they are only compared with their bound)."""
    return kn.rim_harmonic(np.ascontiguousarray(phi, dtype=np.float64),
                           np.ascontiguousarray(r, dtype=np.float64), k, _HARMONIC_MIN_POINTS,
                           _HARMONIC_MIN_DET)


_HARMONIC_MIN_POINTS = 8   # `_harmonic` from this many rim points ...
_HARMONIC_MIN_DET = 1e-9   # ... and its normal matrix's |determinant| at least this
_QUARTER_RAD = 0.5 * math.pi  # a quarter of the rim (one period of its 4th harmonic) ...
_QUARTER_STEPS = 8            # ... left out from this many evenly spaced angles in turn


def _least_quarter_out_harmonic(phi: NDArray, r: NDArray, k: int) -> float:
    """The least k-th harmonic amplitude of r(phi) (`_harmonic`'s) with a quarter of the
    rim left out, over _QUARTER_STEPS quarters in turn: a square's four corners keep it
    whichever quarter is gone, a run of rim points read off the rim in one place (a
    target's rim beside a line's end) does not."""
    amp_min = math.inf
    for i in range(_QUARTER_STEPS):
        keep = np.mod(phi - i * (2.0 * math.pi / _QUARTER_STEPS), 2.0 * math.pi) >= _QUARTER_RAD
        amp_min = min(amp_min, _harmonic(phi[keep], r[keep], k)[0])
    return amp_min


def _harmonic_numpy(phi: NDArray, r: NDArray, k: int) -> tuple[float, float]:
    """`_harmonic` in numpy."""
    x = np.column_stack((np.ones(len(phi)), np.cos(k * phi), np.sin(k * phi)))
    xtx = x.T @ x
    if len(phi) < _HARMONIC_MIN_POINTS or abs(np.linalg.det(xtx)) < _HARMONIC_MIN_DET:
        return 0.0, math.inf
    beta = np.linalg.solve(xtx, x.T @ r)
    res = r - x @ beta
    s2 = float(res @ res) / (len(phi) - 3)
    amp = math.hypot(float(beta[1]), float(beta[2]))
    if amp <= 0:
        return 0.0, math.inf
    u = beta[1:] / amp  # (the amplitude's variance: the coefficients' along their own
    # direction)
    return amp, math.sqrt(max(float(u @ np.linalg.inv(xtx)[1:, 1:] @ u) * s2, 0.0))


def _ellipse_frame_axes(c: NDArray, w_ax: float, h_ax: float, ang_deg: float
                        ) -> tuple[NDArray, NDArray, float, float, float]:
    """(centre, E, major, minor, major-axis angle) from cv2.fitEllipse's output."""
    th = math.radians(ang_deg)
    co, si = math.cos(th), math.sin(th)
    # (columns u w / 2 and v h / 2, u = (cos, sin), v = (-sin, cos), built at once: the
    # same products as numpy's, without five calls)
    if w_ax >= h_ax:
        e = np.array([[co * w_ax / 2.0, -si * h_ax / 2.0], [si * w_ax / 2.0, co * h_ax / 2.0]])
        return c, e, float(w_ax), float(h_ax), ang_deg % 180.0
    e = np.array([[-si * h_ax / 2.0, co * w_ax / 2.0], [co * h_ax / 2.0, si * w_ax / 2.0]])
    return c, e, float(h_ax), float(w_ax), (ang_deg + 90.0) % 180.0


# --------------------------------------------------- verification of a region, by stages

# The first look samples each candidate's disc on a polar grid in the ellipse's frame
# (rings of equal area, so the samples weigh the disc as its pixels do) with one remap
# for all candidates at once: far cheaper than the verification's pixel windows.
_FIRST_LOOK_RINGS = 6     # rings over the core (q < pf.CORE_Q), of equal area
_FIRST_LOOK_ANGLES = 32   # samples per ring
_FIRST_LOOK_HARM_MIN_Q = 0.2  # the pattern's turn from the rings beyond this radius


def _first_look_grid() -> tuple[NDArray, NDArray]:
    """The first look's sample points q (S, 2) in the unit disc's frame and their angle."""
    r = pf.CORE_Q * np.sqrt((np.arange(_FIRST_LOOK_RINGS) + 0.5) / _FIRST_LOOK_RINGS)
    t = np.linspace(0.0, 2.0 * math.pi, _FIRST_LOOK_ANGLES, endpoint=False)
    rr, tt = np.meshgrid(r, t, indexing="ij")
    return np.column_stack(((rr * np.cos(tt)).ravel(), (rr * np.sin(tt)).ravel())), tt.ravel()


_FIRST_LOOK_Q, _FIRST_LOOK_T = _first_look_grid()  # (constants: made once)
_FIRST_LOOK_R = np.hypot(_FIRST_LOOK_Q[:, 0], _FIRST_LOOK_Q[:, 1])
_FIRST_LOOK_HARM_SEL = _FIRST_LOOK_R > _FIRST_LOOK_HARM_MIN_Q
for _a in (_FIRST_LOOK_Q, _FIRST_LOOK_T, _FIRST_LOOK_R, _FIRST_LOOK_HARM_SEL):
    _a.setflags(write=False)


def _first_looks(gray: NDArray[np.uint8], centers: NDArray, e_mats: NDArray,
                 spec: TargetSpec, blur: pf.Blur) -> NDArray:
    """Stage 0 (cheap, all candidates at once): eq. 4.7 of each candidate's disc (centres
    (K, 2), ellipses E (K, 2, 2), p = c + E q) against the lines' template turned by the
    2n-th angular harmonic, with a linear ramp for the lines' edges. (K,) correlations."""
    e_mats = np.ascontiguousarray(e_mats, dtype=np.float64)
    # image offsets of the samples, x and y (K, S) each, and the remap's maps (compiled:
    # vision.detect_kernels.first_look_maps, numpy's two products and sum, the same values)
    dx, dy, mx, my = kn.first_look_maps(np.ascontiguousarray(centers, dtype=np.float64),
                                        e_mats, _FIRST_LOOK_Q)
    # (the samples as uint8: the kernel reads them as the float64 values they are)
    g = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # (compiled: vision.detect_kernels.first_look_ncc is `_first_looks_numpy`'s rest, a
    # candidate a loop, instead of ~30 numpy calls over all of them)
    reach = spec.line_reach if spec.line_reach < pf.CORE_Q else np.inf
    return kn.first_look_ncc(g, dx, dy, e_mats, _FIRST_LOOK_T,
                             _FIRST_LOOK_HARM_SEL, _FIRST_LOOK_R, spec.line_count,
                             0.5 * spec.line_width_m / spec.radius_m,
                             pf.RAMP_PER_SIGMA * blur.sigma_px, reach)


def _first_looks_numpy(g: NDArray, dx: NDArray, dy: NDArray, e_mats: NDArray,
                       spec: TargetSpec, blur: pf.Blur) -> NDArray:
    """`_first_looks` after its remap, in numpy (the reference of its kernel's test)."""
    t = _FIRST_LOOK_T
    n_lines = spec.line_count
    harm = 2 * n_lines
    sel = _FIRST_LOOK_HARM_SEL
    zw = g[:, sel] - g[:, sel].mean(axis=1, keepdims=True)
    beta0 = np.arctan2(zw @ np.sin(harm * t[sel]), zw @ np.cos(harm * t[sel])) / harm
    hw_q = 0.5 * spec.line_width_m / spec.radius_m
    e_inv_t = np.transpose(np.linalg.inv(e_mats), (0, 2, 1))
    lines = np.zeros(g.shape)
    for k in range(n_lines):
        b = beta0 + k * math.pi / n_lines
        u = np.stack((np.cos(b), np.sin(b)), axis=1)
        d_img = np.einsum("kij,kj->ki", e_mats, u)  # the line's direction in the image
        theta = np.arctan2(d_img[:, 1], d_img[:, 0])
        gvec = np.einsum("kij,kj->ki", e_inv_t, np.stack((-u[:, 1], u[:, 0]), axis=1))
        hw = hw_q / np.hypot(gvec[:, 0], gvec[:, 1])
        dist = np.abs(-np.sin(theta)[:, None] * dx + np.cos(theta)[:, None] * dy)
        ramp = np.clip((hw[:, None] - dist) / (pf.RAMP_PER_SIGMA * blur.sigma_px) + 0.5, 0.0, 1.0)
        lines = np.maximum(lines, ramp)
    if spec.line_reach < pf.CORE_Q:
        lines[:, _FIRST_LOOK_R > spec.line_reach] = 0.0
    gd = g - g.mean(axis=1, keepdims=True)
    ld = lines - lines.mean(axis=1, keepdims=True)
    den = np.sqrt(np.sum(gd * gd, axis=1) * np.sum(ld * ld, axis=1))
    return np.where(den > 0, np.sum(gd * ld, axis=1) / np.where(den > 0, den, 1.0), 0.0)


def _first_look(gray: NDArray[np.uint8], c0: NDArray, e_mat: NDArray, spec: TargetSpec,
                cfg: PatternConfig, blur: pf.Blur) -> str | None:
    """Stage 0 for one candidate: the reason to reject it, or None (most regions have no
    lines)."""
    ncc0 = float(_first_looks(gray, c0[None, :], e_mat[None, :, :], spec, blur)[0])
    if ncc0 < cfg.ncc_cross_min - _FIRST_LOOK_NCC_SLACK:
        return f"cross ncc {ncc0:.2f} (first look)"
    return None


def _levels(win: pf.Window, rq: NDArray, ctr: NDArray, e_mat: NDArray, spec: TargetSpec,
            cfg: PatternConfig) -> _Levels | str:
    """The background, disc and line levels about the current ellipse (p = ctr + E q,
    rq its radius of each window pixel), or why not."""
    # (the ring's and the core's counts and quantiles compiled: kn.ring_core_quantiles,
    # pf.quantiles' values of the masked pixels)
    n_core, n_ring, q_core, q_ring = kn.ring_core_quantiles(
        win.g, np.ascontiguousarray(rq, dtype=np.float64), _LEVEL_RING_Q[0],
        _LEVEL_RING_Q[1], pf.CORE_Q, _LEVEL_CORE_PS, _LEVEL_RING_PS)
    if n_ring < _MIN_LEVEL_PX or n_core < _MIN_LEVEL_PX:
        return "too few pixels"
    disc_dn, lines_dn = float(q_core[0]), float(q_core[1])
    bg_dn, q1, q3 = float(q_ring[0]), float(q_ring[1]), float(q_ring[2])
    lv = _Levels(bg_dn, disc_dn, lines_dn, (q3 - q1) / _IQR_PER_SIGMA)
    contrast_dn = lv.contrast_dn
    if contrast_dn < cfg.min_contrast_dn and spec.has_lines:
        contrast_dn = max(contrast_dn, _off_lines_contrast_dn(win, rq, ctr, e_mat, spec, cfg,
                                                              lv.background_dn))
    if contrast_dn < cfg.min_contrast_dn:
        return f"contrast {contrast_dn:.1f} DN"
    if spec.has_lines and lv.lines_dn - lv.disc_dn < pf.MIN_LINE_CONTRAST * lv.contrast_dn:
        return "no bright lines on the disc"
    return lv


def _off_lines_contrast_dn(win: pf.Window, rq: NDArray, ctr: NDArray, e_mat: NDArray,
                           spec: TargetSpec, cfg: PatternConfig, background_dn: float
                           ) -> float:
    """The disc's contrast (DN) from its core less the lines (the lines' template through
    the ellipse, eq. 4.7's, where it is under _OFF_LINES), their median: on a narrow
    oblique disc (50 m at 60 degrees, 6-9 px across) the lines cover much of the core and
    lift its low quantile to the background's on dark grass. The median, not a low
    quantile: a disc is dark through its core, a cross laid over a dark blob only in part
    of it (a low quantile took one, seed 35's negatives). -inf with too few such pixels,
    or none dark enough. Only where the whole core's contrast fails (the template costs a
    pass over the core). Compiled (vision.detect_kernels.off_lines_contrast:
    `_off_lines_contrast_numpy`'s value, the lines' turn but for its last bits)."""
    (a, b), (c, d) = e_mat
    if not a * d - b * c != 0.0:  # (a singular ellipse: numpy's form, as pf.q_coords)
        return _off_lines_contrast_numpy(win, rq, ctr, e_mat, spec, cfg, background_dn)
    return kn.off_lines_contrast(
        win.pix, win.g, np.ascontiguousarray(rq, dtype=np.float64), float(ctr[0]),
        float(ctr[1]), float(a), float(b), float(c), float(d), float(background_dn),
        float(cfg.min_contrast_dn), pf.CORE_Q, pf.TEMPLATE_TURN_Q[0], pf.TEMPLATE_TURN_Q[1],
        spec.line_count, 0.5 * spec.line_width_m / spec.radius_m, spec.line_reach,
        pf.RAMP_PER_SIGMA * pf.blur(cfg).sigma_px, _OFF_LINES, _MIN_LEVEL_PX,
        _OFF_LINES_DISC_QUANTILE)


def _off_lines_contrast_numpy(win: pf.Window, rq: NDArray, ctr: NDArray, e_mat: NDArray,
                              spec: TargetSpec, cfg: PatternConfig, background_dn: float
                              ) -> float:
    """`_off_lines_contrast_dn` in numpy."""
    core = rq < pf.CORE_Q
    g_core = win.g[core]
    if background_dn - float(np.min(g_core)) < cfg.min_contrast_dn:
        return -math.inf  # (no quantile of the core's pixels can pass: no template)
    # (the template on the core's pixels only, a fifth of the window: its turn is read
    # inside the core anyway, and its lines there are the same values in the same order)
    pix_core = win.pix[core]
    q_core, _ = pf.q_coords(pix_core, ctr, e_mat)
    lines = pf.line_template(pix_core, ctr, e_mat, q_core, rq[core], g_core, spec,
                             pf.blur(cfg).sigma_px, fast=True)[2]
    free = lines < _OFF_LINES
    if np.count_nonzero(free) < _MIN_LEVEL_PX:
        return -math.inf
    return background_dn - pf.quantile(g_core[free], _OFF_LINES_DISC_QUANTILE)


def _fit_rim(gray: NDArray[np.uint8], win: pf.Window, c0: NDArray, e_mat: NDArray,
             spec: TargetSpec, cfg: PatternConfig) -> tuple[RimFit, _Levels] | str:
    """Stage 1: the disc's own outline, twice (levels and outline from the region, then
    from the outline): where rays cross the level half-way between disc and background in
    light, not in grey levels (a camera's gamma would otherwise pull the crossing of a
    blurred edge towards the dark side by ~0.3 sigma of the blur); the levels last used.
    Where that outline is off its ellipse (under min_rim_inliers of its points on it) or
    none is found: again with each ray's level by its background sector (`_rim_ellipse`'s
    `disc_dn`), taken if more of its points are on its ellipse. Under the horizon the sky
    over part of the ring lifts the ring's one level above the ground's blotches by the
    disc's lower rim (30 m targets at 1280 x 960). Only then: a rim that fits is the
    diameter fit's start, whose sigma model was fitted with one level. Where the better of
    the two is still off its ellipse on textured ground (`_textured`): that one again with
    the points past the rim left out of the count (`_rim_fit_hidden_out`), taken if it
    passes the rim's checks (`_check_rim`)."""
    fitted = _fit_rim_levels(win, c0, e_mat, spec, cfg, False)
    if isinstance(fitted, str) and fitted != _NO_RIM:
        return fitted
    if not isinstance(fitted, str) and fitted[0].inlier_fraction >= cfg.min_rim_inliers:
        return fitted
    by_sector = _fit_rim_levels(win, c0, e_mat, spec, cfg, True)
    if not isinstance(by_sector, str) and (
            isinstance(fitted, str) or by_sector[0].inlier_fraction > fitted[0].inlier_fraction):
        fitted = by_sector
    if isinstance(fitted, str) or fitted[0].inlier_fraction >= cfg.min_rim_inliers \
            or not _textured(fitted[1]):
        return fitted
    # (on textured ground, the better of the two again without the points past the rim:
    # `_rim_fit_hidden_out`; taken only if it passes the rim's checks: a fit that leaves
    # points out may find a disc, not rule a place out - its points past the rim may be a
    # square's corners, or a target's beside a shape that read as a square beyond doubt,
    # held-out seed 3125)
    hidden = _fit_rim_levels(win, c0, e_mat, spec, cfg, fitted is by_sector, True)
    if isinstance(hidden, str) or _check_rim(hidden[0], hidden[1], cfg, None) is not None:
        return fitted
    return hidden


def _spread_share(lv: _Levels) -> float:
    """The background's spread as a share of the disc's contrast (DN over DN)."""
    return lv.background_spread_dn / max(lv.contrast_dn, 1.0)


def _textured(lv: _Levels) -> bool:
    """Whether the background's spread is over _UNIFORM_BACKGROUND_SPREAD of the disc's
    contrast (`_check_rim`'s test: a disc's rim broken by it is no verdict on the place)."""
    return _spread_share(lv) > _UNIFORM_BACKGROUND_SPREAD


_NO_RIM = "no rim found"


def _fit_rim_levels(win: pf.Window, c0: NDArray, e_mat: NDArray, spec: TargetSpec,
                    cfg: PatternConfig, by_sector: bool, hidden_out: bool = False
                    ) -> tuple[RimFit, _Levels] | str:
    """`_fit_rim`'s two passes, each ray at the ring's level or (`by_sector`) at its
    sector's; `hidden_out`: `_rim_ellipse`'s, the points past the rim not counted."""
    patch = win.g.reshape(win.y1 - win.y0, win.x1 - win.x0).astype(np.float32)
    _, rq = pf.q_coords(win.pix, c0, e_mat)
    ctr, rim = c0, None
    for i in range(2):
        lv = _levels(win, rq, ctr, e_mat, spec, cfg)
        if isinstance(lv, str):
            return lv
        gam = cfg.camera_gamma
        mid = _half_way_dn(lv.disc_dn, lv.background_dn, gam)
        rim = _rim_ellipse(patch, win.x0, win.y0, ctr, e_mat, mid,
                           lv.disc_dn if by_sector else None, gam, hidden_out)
        if rim is None:
            return _NO_RIM
        ctr, e_mat = rim.center_px, rim.e_mat
        if i == 0:  # (the second pass's rim is re-read by the next stage)
            _, rq = pf.q_coords(win.pix, ctr, e_mat)
    return rim, lv


def _check_rim(rim: RimFit, lv: _Levels, cfg: PatternConfig, trace: list[str] | None
               ) -> str | None:
    """Stage 2: the outline's size, ellipticity, squareness and obliquity (`lv`: the
    levels the rim was traced at)."""
    if rim.major_px < cfg.min_diameter_px:
        return f"too small ({rim.major_px:.1f} px)"
    mean_px = math.sqrt(rim.major_px * rim.minor_px)
    if rim.inlier_fraction < cfg.min_rim_inliers:
        if mean_px < pf.SQUARE_TEST_MIN_PX or _textured(lv):
            # (a rim under ~14 px has rim noise of about the ~1 px inlier tolerance, as
            # for the squareness test below; and on a background whose own spread is a
            # good part of the disc's contrast, a disc's rim is broken by it: a target's
            # rim fails now and then, 80 m in high noise or on dark grass, so the place
            # is not ruled out for the small-disc path)
            return (f"rim off its ellipse ({rim.inlier_fraction:.2f} of its points on it, "
                    f"{mean_px:.1f} px, background spread {_spread_share(lv):.2f} of the "
                    "contrast)")
        return f"{_NOT_ELLIPTICAL} ({rim.inlier_fraction:.2f} of its points on the ellipse)"
    pf.note(trace, f"squareness {rim.squareness:.3f} axes {rim.major_px:.1f} {rim.minor_px:.1f}")
    # a square's corners (below a mean diameter of ~14 px, e.g. a 19 px disc seen at 60
    # degrees, the rim's noise is as large: no test there); first a square beyond doubt:
    # the harmonic by least squares over a disc's bound by _SQUARE_SIGMAS of its own
    # error, which no path may take (a cross on a dark square, its corners or its sides'
    # middles under the lines; a target's rim stays under it: at most 1.5 standard
    # errors over the bound in 619 rim fits of 14 px and more on the target frames of
    # held-out seeds 5 and 11, squares 3.6-13), then the plain bound, which rules out the
    # region only. The square beyond doubt from _SQUARE_DOUBT_MIN_PX, the plain bound's
    # 14 px: below it the least-squares error is too small for the rim's noise. 9.6-12 px
    # targets in high noise, their rims fitted at 12.1-13.8 px, read 4-6 errors over the
    # bound (fresh seeds 141-142, 80-100 m), and under 12 px the pixel grid biases a
    # target's harmonic too (up to 3.5 errors over at 8-10 px). And the harmonic is a
    # square's only if it stays over the bound whichever quarter of the rim is left out
    # (by _SQUARE_QUARTER_OUT_KEPT of its excess): a 50 m target at 60 degrees in high
    # noise (19 x 10 px) has its rim points beside one line's end read 0.2-0.3 radii inward,
    # 4-8 rays in a run, and 6 of its 685 rim fits on dev seeds 1301-1309 read 3.2-5.6
    # errors over the bound so (the run's residuals are correlated: the error is too
    # small); left out, the harmonic fell to -0.5-0.67 of its excess (5 under 0.3), that
    # of the 51 crosses on squares over 3 errors on 600 of dev seed 1302's cluttered
    # target-free frames to 0.22-0.98 (1 under 0.3).
    if mean_px >= _SQUARE_DOUBT_MIN_PX:
        amp, se = rim.square_harmonic()
        pf.note(trace, f"square harmonic {amp:.3f} +- {se:.3f}")
        excess = amp - cfg.max_rim_squareness
        if excess > _SQUARE_SIGMAS * se:
            amp_quarter_out = _least_quarter_out_harmonic(rim.rim_phi, rim.rim_resid, 4)
            pf.note(trace, f"square harmonic with a quarter out {amp_quarter_out:.3f}")
            if amp_quarter_out - cfg.max_rim_squareness >= _SQUARE_QUARTER_OUT_KEPT * excess:
                return f"{_SQUARE_OUTLINE} ({amp:.3f} +- {se:.3f} 4th harmonic of its radius)"
    if mean_px >= pf.SQUARE_TEST_MIN_PX and rim.squareness > cfg.max_rim_squareness:
        return f"{_SQUARE_RIM} ({rim.squareness:.3f} 4th harmonic of its radius)"
    if rim.minor_px / rim.major_px < cfg.min_axis_ratio:
        return f"axis ratio {rim.minor_px / rim.major_px:.2f}"
    return None


@dataclass(frozen=True)
class _CrossFit:
    """The lines: the centre they give ("lines": their crossing, else the rim's centre,
    "ellipse"), their image angles and half-widths, and their model over the window;
    `bars`, the compiled fit's where it was taken, each line's bar in that model where
    |q| <= the spec's line_reach (window pixels x lines: `_cross_check_values` reads
    them, not again), else None or no rows."""

    center_px: NDArray
    method: str
    thetas: NDArray
    half_widths: NDArray
    lines: NDArray
    ncc_template: float  # eq. 4.7 of the template before the fit
    bars: NDArray | None = None


def _fit_cross(win: pf.Window, q: NDArray, rq: NDArray, rim: RimFit, spec: TargetSpec,
               cfg: PatternConfig, blur: pf.Blur) -> _CrossFit | str:
    """Stage 3: the lines' template through the rim's ellipse, then the crossing fitted to
    the grey levels near the lines (`detect_fit.fit_lines`); a plain disc (no lines in the
    spec) keeps the rim's centre. Compiled (vision.detect_kernels.cross_fit: the template,
    its ncc, the fit and the lines' model in one call instead of ~40 numpy calls;
    `_fit_cross_numpy`'s values to their last bits), the numpy form for a singular
    ellipse."""
    ctr, e_mat = rim.center_px, rim.e_mat
    if not spec.has_lines:
        return _CrossFit(ctr, "ellipse", np.zeros(0), np.zeros(0), np.zeros(len(win.g)), 1.0)
    (a, b), (c, d) = e_mat
    if not a * d - b * c != 0.0:
        return _fit_cross_numpy(win, q, rq, rim, spec, cfg, blur)
    status, ncc_t, thetas, half_widths, c_fit, th_fit, lines, bars = kn.cross_fit(
        win.pix, win.g, np.ascontiguousarray(q, dtype=np.float64),
        np.ascontiguousarray(rq, dtype=np.float64), float(ctr[0]), float(ctr[1]),
        np.ascontiguousarray(e_mat, dtype=np.float64), spec.line_count,
        0.5 * spec.line_width_m / spec.radius_m, spec.line_reach, blur.sigma_px, pf.CORE_Q,
        pf.TEMPLATE_TURN_Q[0], pf.TEMPLATE_TURN_Q[1], cfg.ncc_cross_min - _PRE_FIT_NCC_SLACK,
        pf.LINE_BAND_SIGMAS * blur.sigma_px + pf.LINE_BAND_PAD_PX, pf.MIN_LINE_FIT_PX,
        cfg.refine_iterations, pf.LINE_FIT_LAMBDA_MIN, pf.LINE_FIT_CONVERGED_PX,
        pf.LINE_FIT_CONVERGED_RAD, pf.MAX_CENTRE_SHIFT * 0.5 * rim.minor_px)
    if status == 0:
        return f"cross ncc {ncc_t:.2f} (before the fit)"
    if status == 2:
        return _CrossFit(c_fit, "lines", th_fit, half_widths, lines, ncc_t, bars)
    return _CrossFit(ctr, "ellipse", thetas, half_widths, lines, ncc_t, bars)


def _fit_cross_numpy(win: pf.Window, q: NDArray, rq: NDArray, rim: RimFit, spec: TargetSpec,
                     cfg: PatternConfig, blur: pf.Blur) -> _CrossFit | str:
    """`_fit_cross` in numpy (the spec has lines)."""
    ctr, e_mat = rim.center_px, rim.e_mat
    core = rq < pf.CORE_Q
    thetas, half_widths, lines = pf.line_template(win.pix, ctr, e_mat, q, rq, win.g, spec,
                                                blur.sigma_px)
    ncc_t = pf.ncc(win.g[core], lines[core])
    if ncc_t < cfg.ncc_cross_min - _PRE_FIT_NCC_SLACK:
        return f"cross ncc {ncc_t:.2f} (before the fit)"
    # fit on the pixels near the lines (the rest only set the disc's level)
    pad = pf.LINE_BAND_SIGMAS * blur.sigma_px + pf.LINE_BAND_PAD_PX
    # (the bands read on the core's pixels only: the same values there)
    near = core.copy()
    near[core] = pf.lines_band(win.pix[core], ctr, thetas, half_widths + pad) > 0
    if np.count_nonzero(near) < pf.MIN_LINE_FIT_PX:
        near = core
    c_fit, th_fit, beta = pf.fit_lines(win.pix[near], win.g[near], ctr, thetas, half_widths,
                                     blur.sigma_px, cfg.refine_iterations)
    if beta > 0 and np.hypot(*(c_fit - ctr)) < pf.MAX_CENTRE_SHIFT * 0.5 * rim.minor_px:
        lines = pf.lines_within(win.pix, rq, spec.line_reach, c_fit, th_fit, half_widths,
                              blur.sigma_px)
        return _CrossFit(c_fit, "lines", th_fit, half_widths, lines, ncc_t)
    return _CrossFit(ctr, "ellipse", thetas, half_widths, lines, ncc_t)


def _rim_ncc(win: pf.Window, q: NDArray, rq: NDArray, rim: RimFit, lv: _Levels,
             lines: NDArray, blur: pf.Blur) -> float:
    """Stage 4a: eq. 4.7 of the image against the disc's antialiased outline, away from
    the lines, the distance to the outline to first order (1 - rq) / |grad rq|, each of
    _N_SECTORS sectors with its own background level from the ring outside; the best of
    three sizes for small discs, whose moments are a pixel or so off. Compiled
    (vision.detect_kernels.rim_ncc: `_rim_ncc_numpy`'s value but for its last bits)."""
    (i00, i01), (i10, i11) = np.linalg.inv(rim.e_mat)
    small = 0.5 * rim.major_px < _SMALL_RIM_SEMI_PX
    return kn.rim_ncc(win.g, np.ascontiguousarray(q, dtype=np.float64),
                      np.ascontiguousarray(rq, dtype=np.float64),
                      np.ascontiguousarray(lines, dtype=np.float64), float(i00), float(i01),
                      float(i10), float(i11), lv.disc_dn, lv.background_dn, blur.ramp_px,
                      _RIM_SIZES_SMALL if small else _RIM_SIZES_LARGE, _RIM_BAND_Q[0],
                      _RIM_BAND_Q[1], _SECTOR_RING_Q[0], _SECTOR_RING_Q[1], _OFF_LINES,
                      _N_SECTORS, _RIM_SECTOR_MIN_PX)


_RIM_SIZES_SMALL = np.array(_RIM_MODEL_SIZES)  # (`_rim_ncc`'s sizes as arrays for its
_RIM_SIZES_LARGE = np.array([1.0])             # kernel)
_RIM_SECTOR_MIN_PX = 3  # a sector's background from this many ring pixels, else the ring's
for _a in (_RIM_SIZES_SMALL, _RIM_SIZES_LARGE):
    _a.setflags(write=False)


def _rim_ncc_numpy(win: pf.Window, q: NDArray, rq: NDArray, rim: RimFit, lv: _Levels,
                   lines: NDArray, blur: pf.Blur) -> float:
    """`_rim_ncc` in numpy."""
    g = win.g
    band = (rq > _RIM_BAND_Q[0]) & (rq < _RIM_BAND_Q[1]) & (lines < _OFF_LINES)
    q_band = q[band]
    grad = q_band @ np.linalg.inv(rim.e_mat) / np.maximum(rq[band], 1e-9)[:, None]
    px_per_q = 1.0 / np.maximum(np.hypot(grad[:, 0], grad[:, 1]), 1e-9)
    ring = (rq > _SECTOR_RING_Q[0]) & (rq < _SECTOR_RING_Q[1]) & (lines < _OFF_LINES)
    # (the sectors of the band's and the ring's pixels only)
    sec_bg = _sector_medians(g[ring], _sector_of(q[ring]), lv.background_dn,
                             _RIM_SECTOR_MIN_PX)
    bg_band = sec_bg[_sector_of(q_band)]
    small = 0.5 * rim.major_px < _SMALL_RIM_SEMI_PX
    best = -1.0
    for size in _RIM_MODEL_SIZES if small else (1.0,):
        disc_cov = np.clip((size - rq[band]) * px_per_q / blur.ramp_px + 0.5, 0.0, 1.0)
        model = lv.disc_dn + (bg_band - lv.disc_dn) * (1.0 - disc_cov)
        best = max(best, pf.ncc(g[band], model))
    return best


# A rim off its ellipse says "no disc" only on a background uniform against the disc's
# contrast: the rim is traced at the level half-way between disc and background, and with
# the background's spread at most this fraction of the contrast that level lies 2.5 spreads
# under the background, where ~0.6 % of a normal background's pixels fall, so the rim of a
# disc is elliptical there. On a background as varied as grass that dark (80 m targets on
# dark grass: spread 0.27-0.69 of a 14-27 DN contrast, dev seeds 71/72) dark patches touch
# the rim and move its points as a square's corners do (the tests' crosses on dark
# squares: 0.04-0.06 of 124-142 DN).
_UNIFORM_BACKGROUND_SPREAD = 0.2
_IQR_PER_SIGMA = 1.349    # a normal sample's interquartile range, in sigmas

_WIDE_LINES_FACTOR = 2.0  # the width test's alternative: lines this many times the target's
# The verification's verdicts that a place holds no target of any size, whatever the path
# (a rim fitted and found not elliptical, a cross wider than the target's): the small-disc
# path does not look there again (it has neither test, and took such crosses on dark
# squares), nor a rim square beyond doubt. Not a rim merely over the squareness bound: at
# 14-18 px in high noise a target's rim reads as square now and then (0.07 at 16 px), and
# the small path is what finds it then.
_NOT_ELLIPTICAL = "rim not elliptical"
_SQUARE_RIM = "rim square"
_SQUARE_OUTLINE = "rim a square beyond doubt"
_SQUARE_SIGMAS = 3.0  # standard errors of its 4th harmonic a square's rim is over the bound
_SQUARE_DOUBT_MIN_PX = pf.SQUARE_TEST_MIN_PX  # ... tested from this mean diameter, as the
# plain bound
_SQUARE_QUARTER_OUT_KEPT = 0.3  # ... and with any quarter of its rim left out, its
# harmonic still over the bound by this share of the whole rim's excess over it
_WIDE_LINES = "lines wider than the target's"
_NOT_A_TARGET = (_NOT_ELLIPTICAL, _WIDE_LINES, _SQUARE_OUTLINE)
_RULES_OUT_ANY_SIZE = (_SQUARE_OUTLINE,)  # the verdicts whose region, of any size, the
# small-disc path does not look into
_SMALL_SHAPE_VERDICTS = (_SQUARE_OUTLINE,)  # the rim's verdicts that reject a small-path
# detection (`_square_beyond_doubt`, which also reads its lines' spacing through the rim)
_SMALL_ACCEPT = 1.1  # the small path takes discs up to this times small_max_diameter_px


def _wide_lines_gain(win: pf.Window, rq: NDArray, cross: _CrossFit, spec: TargetSpec,
                     cfg: PatternConfig, ncc_cross: float) -> float:
    """How much better (eq. 4.7 over the disc's core) the fitted lines match at
    _WIDE_LINES_FACTOR times the target's width (line_width_m / diameter) than at it: a
    bright cross drawn wider than the target's on a dark square fits the wide model
    better; the target's own lines, blurred or not, do not (<= ~0.02)."""
    core = rq < pf.CORE_Q
    wide = pf.lines_within(win.pix[core], rq[core], spec.line_reach, cross.center_px,
                         cross.thetas, _WIDE_LINES_FACTOR * cross.half_widths,
                         pf.blur(cfg).sigma_px)
    return pf.ncc(win.g[core], wide) - ncc_cross


_ARM_Q = (0.3, 0.8)   # an arm's pixels: this far out along it (radii), clear of the
# crossing and of the rim's blur ...
_ARM_HALF_WIDTH = (0.75, 0.6)  # ... and within max(px, fraction of its half-width) of it
_MIN_ARM_PX = 2
_MIN_ARM_SHARE = 0.25  # the weakest arm at least this share of the arms' mean brightness


def _weakest_arm_share(win: pf.Window, rq: NDArray, cross: _CrossFit, lv: _Levels) -> float:
    """The weakest of the lines' arms (each line, each side of the crossing) over their
    mean, in grey above the disc: two lines that cross have four bright arms (a target
    at 60 degrees, its arms along the minor axis short and blurred, reads 0.45 and more:
    352 hits of seed 5), a junction where a bar ends at another (an L or a T: a window
    frame, a tripod's leg on the cameraman photograph) has an arm missing (-0.11 there).
    1.0 when an arm has too few pixels to say (a small disc)."""
    ring = (rq > _ARM_Q[0]) & (rq < _ARM_Q[1])
    # (the ring's pixels only, the same values in the same order: no arm pixel lies off
    # it, and the ring is ~a fifth of the window)
    d = win.pix[ring] - cross.center_px
    g = win.g[ring]
    arms = []
    for th, hw in zip(cross.thetas, cross.half_widths, strict=True):
        along = math.cos(th) * d[:, 0] + math.sin(th) * d[:, 1]
        across = np.abs(-math.sin(th) * d[:, 0] + math.cos(th) * d[:, 1])
        on = across <= max(_ARM_HALF_WIDTH[0], _ARM_HALF_WIDTH[1] * hw)
        for side in (along > 0, along < 0):
            arm = on & side
            if np.count_nonzero(arm) < _MIN_ARM_PX:
                return 1.0
            arms.append(float(g[arm].sum()) / np.count_nonzero(arm) - lv.disc_dn)
    mean = float(np.mean(arms))
    return min(arms) / mean if mean > 0 else 1.0


_OUTER_ARM_Q = 0.45  # an arm's outer part: past this radius (ellipse's units) to the rim
_OUTER_ARM_MAX_COND = 1e10  # the fit's normal equations worse conditioned: not fitted
_MIN_OUTER_ARM_SHARE = _MIN_ARM_SHARE  # the weakest at least this share of the crossing's
# light (the arms test's share; a target's read 0.31 and more on dev seeds 125 and 126)


def _weakest_outer_arm(win: pf.Window, rq: NDArray, cross: _CrossFit, blur_sigma_px: float
                       ) -> float:
    """The light of the weakest of the lines' arms past _OUTER_ARM_Q out to the rim, as a
    share of the lines' light nearer the crossing, by least squares over the disc's pixels
    (grey = the disc's level + the crossing's light x the lines' model within _OUTER_ARM_Q
    + each arm's light x its own model beyond it, the model blurred as the fit's): the
    target's lines cross the whole disc and end at the rim, as bright there as at the
    crossing (a share of 1; blur and noise take 100 m targets at 30 degrees in high noise
    down to 0.31 on dev seed 125). A circuit board's via (board.jpg: a dark ring about a
    lighter hole, 7-11 px) or a streak on a grass blotch is bright at the centre only:
    its "arms" stop short of the rim (-0.6 to 0.2 on seeds 121-124). Unlike
    `_weakest_arm_share` and the sectors' test it needs no count of pixels on an arm, so
    it speaks at 7-12 px too. 1.0 when it cannot be fitted."""
    sel = rq < 1.0
    pix, g, r = win.pix[sel], win.g[sel], rq[sel]
    n_arms = 2 * len(cross.thetas)
    if len(g) < 2 * n_arms + 2:
        return 1.0
    d = pix - cross.center_px
    outer = r >= _OUTER_ARM_Q
    a = np.zeros((len(pix), 2 + n_arms))
    a[:, 0] = 1.0
    cx, cy = float(cross.center_px[0]), float(cross.center_px[1])
    for k, (th, hw) in enumerate(zip(cross.thetas, cross.half_widths, strict=True)):
        one = kn.lines_brightness(pix, cx, cy, np.array([th]), np.array([hw]), blur_sigma_px)
        a[:, 1] = np.maximum(a[:, 1], one)
        ahead = (math.cos(th) * d[:, 0] + math.sin(th) * d[:, 1]) > 0
        a[:, 2 + 2 * k] = np.where(outer & ahead, one, 0.0)
        a[:, 3 + 2 * k] = np.where(outer & ~ahead, one, 0.0)
    a[outer, 1] = 0.0
    return _outer_arm_share(a.T @ a, a.T @ g)


def _outer_arm_share(ata: NDArray, atg: NDArray) -> float:
    """`_weakest_outer_arm`'s share from its least squares' normal equations (columns:
    the disc's level, the crossing's light, each arm's light); 1.0 when they cannot be
    solved."""
    # (normal equations: a few columns over many pixels; a column with no light in it, an
    # arm off the window, makes them singular)
    if np.linalg.cond(ata) > _OUTER_ARM_MAX_COND:
        return 1.0
    coef = np.linalg.solve(ata, atg)
    if coef[1] <= 0:
        return 1.0
    return float(np.min(coef[2:]) / coef[1])


_MIN_SECTOR_DARKNESS = 0.5  # the lightest sector at least this share of the disc's contrast
_SECTOR_MAX_COND = 1e10  # the sectors' normal equations worse conditioned: not fitted


def _lightest_sector_darkness(win: pf.Window, q: NDArray, rq: NDArray, rim: RimFit,
                              lv: _Levels, cross: _CrossFit) -> float:
    """The lightest of the disc's sectors between the lines' arms, in the ellipse's frame
    (where the target's arms are equally spaced: 4 quadrants for 2 lines), as a share of
    the disc's contrast below the background (1: as dark as the disc, 0: the background).
    Each sector's level by least squares over the disc's core: grey = that sector's level
    x (1 - the lines' model) + the lines' light x the model, so the lines' blur is
    accounted for and every pixel counts, at any size (the mean of the pixels off the
    lines, as before, had too few pixels to say under ~20 px). The target's disc is dark
    in every sector (0.83 and more on 728 targets of dev seeds 125-126); a cross laid over
    a dark bar or rectangle, the bar along two opposite sectors, leaves the other two the
    background's (an X over a dark rectangle, its rim fitted about the rectangle: 0.06),
    and grass blades crossing over a dark gap between them leave a sector of grass (0.25,
    skimage grass, fresh seed 134). 1.0 when it cannot be fitted."""
    arms_sorted = _sector_bounds(rim, cross)
    sel = rq < pf.CORE_Q
    q_sel, lines = q[sel], cross.lines[sel]
    phi = np.arctan2(q_sel[:, 1], q_sel[:, 0]) % (2.0 * math.pi)
    sector = np.searchsorted(arms_sorted, phi) % len(arms_sorted)
    n = len(arms_sorted)
    a = np.zeros((len(lines), n + 1))
    a[np.arange(len(lines)), sector] = 1.0 - lines
    a[:, n] = lines
    return _sector_darkness(a.T @ a, a.T @ win.g[sel], lv)


def _sector_bounds(rim: RimFit, cross: _CrossFit) -> NDArray:
    """The lines' arms' angles in the ellipse's frame, sorted (rad, 0..2 pi): the
    bounds of `_lightest_sector_darkness`'s sectors."""
    e_inv = np.linalg.inv(rim.e_mat)
    arms = []
    for th in cross.thetas:
        u = e_inv @ np.array([math.cos(th), math.sin(th)])
        b = math.atan2(u[1], u[0])
        arms += [b % (2.0 * math.pi), (b + math.pi) % (2.0 * math.pi)]
    return np.sort(np.asarray(arms))


def _sector_darkness(ata: NDArray, atg: NDArray, lv: _Levels) -> float:
    """`_lightest_sector_darkness`'s value from its least squares' normal equations
    (columns: each sector's level, the lines' light); 1.0 when they cannot be solved."""
    if np.linalg.cond(ata) > _SECTOR_MAX_COND:
        return 1.0
    levels = np.linalg.solve(ata, atg)[:-1]
    return float(np.min(lv.background_dn - levels)) / max(lv.contrast_dn, 1.0)


def _cross_check_values(win: pf.Window, q: NDArray, rq: NDArray, rim: RimFit, lv: _Levels,
                        cross: _CrossFit, spec: TargetSpec, cfg: PatternConfig
                        ) -> tuple[float, float, float, float]:
    """`_check_cross`'s four per-pixel tests' values at once: (`_weakest_arm_share`,
    `_weakest_outer_arm`, `_lightest_sector_darkness`, `_wide_lines_gain`'s correlation
    at the wide width), from one compiled call (vision.detect_kernels.cross_check_shares:
    kn.cross_checks' pass, the sectors' bounds (`_sector_bounds`) and the two fits from
    their normal equations (`_outer_arm_share`, `_sector_darkness`); the numpy forms'
    values, their fits' but for the last bits: they are only compared with their bounds).
    The lines' bars are the cross fit's (`cross.bars`), else computed there."""
    (e00, e01), (e10, e11) = rim.e_mat
    bars = cross.bars if cross.bars is not None else _NO_BARS
    return kn.cross_check_shares(
        win.pix, win.g, np.ascontiguousarray(q, dtype=np.float64),
        np.ascontiguousarray(rq, dtype=np.float64),
        np.ascontiguousarray(cross.lines, dtype=np.float64), float(cross.center_px[0]),
        float(cross.center_px[1]), np.ascontiguousarray(cross.thetas, dtype=np.float64),
        np.ascontiguousarray(cross.half_widths, dtype=np.float64), pf.blur(cfg).sigma_px,
        lv.disc_dn, _ARM_Q[0], _ARM_Q[1], _ARM_HALF_WIDTH[0], _ARM_HALF_WIDTH[1],
        _MIN_ARM_PX, _OUTER_ARM_Q, pf.CORE_Q, float(e00), float(e01), float(e10), float(e11),
        spec.line_reach, _WIDE_LINES_FACTOR, _OUTER_ARM_MAX_COND, _SECTOR_MAX_COND,
        lv.background_dn, lv.contrast_dn, bars)


_NO_BARS = np.zeros((0, 0))  # (kn.cross_check_shares' `bars` when the cross fit has none)


def _cross_check_values_numpy(win: pf.Window, q: NDArray, rq: NDArray, rim: RimFit,
                              lv: _Levels, cross: _CrossFit, spec: TargetSpec,
                              cfg: PatternConfig) -> tuple[float, float, float, float]:
    """`_cross_check_values` by the four tests' numpy forms."""
    return (_weakest_arm_share(win, rq, cross, lv),
            _weakest_outer_arm(win, rq, cross, pf.blur(cfg).sigma_px),
            _lightest_sector_darkness(win, q, rq, rim, lv, cross),
            _wide_lines_gain(win, rq, cross, spec, cfg, 0.0))


def _check_cross(win: pf.Window, q: NDArray, rq: NDArray, rim: RimFit, lv: _Levels,
                 cross: _CrossFit, spec: TargetSpec, cfg: PatternConfig,
                 trace: list[str] | None,
                 end_test_min_semi_px: float = _EXTENSION_MIN_SEMI_PX
                 ) -> tuple[float, str | None]:
    """Stage 4b: the fitted lines' correlation (eq. 4.7), their spacing seen through the
    ellipse, and that they end at the rim: just outside it, along them, is the same
    background as beside them, neither line-bright (crossing lines) nor disc-dark (the
    corners of a dark square), arm by arm, the median arm. (ncc, reason or None)."""
    core = rq < pf.CORE_Q
    ncc_cross = pf.ncc(win.g[core], cross.lines[core])
    if ncc_cross < cfg.ncc_cross_min:
        return ncc_cross, f"cross ncc {ncc_cross:.2f}"
    narrow_px = 2.0 * float(np.min(cross.half_widths))
    if narrow_px < cfg.min_line_width_px:
        return ncc_cross, f"a line {narrow_px:.2f} px wide (unresolved)"
    if spec.line_count > 1:
        worst = pf.line_spacing_error_deg(rim.e_mat, cross.thetas, spec.line_count)
        pf.note(trace, f"spacing worst {worst:.1f}")
        if worst > cfg.max_line_angle_error_deg:
            return ncc_cross, f"lines {worst:.0f} deg off their spacing"
    # (the four tests' values from one compiled pass: `_cross_check_values`)
    share, outer, dark, ncc_wide = _cross_check_values(win, q, rq, rim, lv, cross, spec, cfg)
    pf.note(trace, f"weakest arm {share:.2f}")
    if spec.line_count > 1 and share < _MIN_ARM_SHARE:
        return ncc_cross, f"an arm missing (the weakest {share:.2f} of the arms' brightness)"
    pf.note(trace, f"weakest outer arm {outer:.2f}")
    if spec.line_count > 1 and outer < _MIN_OUTER_ARM_SHARE:
        return ncc_cross, (f"an arm short of the rim (the weakest {outer:.2f} of the "
                           "lines' light at the crossing)")
    pf.note(trace, f"lightest sector {dark:.2f}")
    if spec.line_count > 1 and dark < _MIN_SECTOR_DARKNESS:
        return ncc_cross, (f"a sector between the arms not dark ({dark:.2f} of the "
                           "disc's contrast)")
    wide = ncc_wide - ncc_cross
    pf.note(trace, f"wide lines gain {wide:+.2f}")
    if wide > cfg.max_wide_lines_gain:
        return ncc_cross, f"{_WIDE_LINES} ({wide:+.2f} ncc at twice the width)"
    if 0.5 * rim.minor_px >= end_test_min_semi_px:
        ext = pf.line_extension(win.pix, win.g, rim.center_px, cross.center_px, rq,
                              cross.thetas, cross.half_widths, 0.5 * rim.minor_px)
        if ext is not None:
            scale = lv.lines_dn - lv.background_dn if ext > 0 else lv.contrast_dn
            ext = ext / scale if scale > _EXTENSION_MIN_SCALE_DN else 0.0
            pf.note(trace, f"ext {ext:.2f}")
            if ext > cfg.max_line_extension or ext < -2.0 * cfg.max_line_extension:
                return ncc_cross, f"lines do not end at the rim ({ext:.2f})"
    return ncc_cross, None


def _verify(gray: NDArray[np.uint8], region: rg.Region, spec: TargetSpec,
            cfg: PatternConfig, trace: list | None = None, looked: bool = False,
            end_test_min_semi_px: float = _EXTENSION_MIN_SEMI_PX,
            rims: list[RimFit] | None = None) -> Detection | None:
    """A region as a Detection, or None if a stage rejects it (`trace` collects why):
    first look (unless `looked`: passed already) -> rim fit -> rim checks -> cross fit ->
    rim and cross checks -> score. `end_test_min_semi_px`: the line-end test from this
    minor semi-axis. `rims` collects the rim fitted, if one was."""
    frame = pf.ellipse_frame(region.cov)
    if frame is None:
        return pf.note(trace, "degenerate region")
    e_mat, c0, blur = frame[0], region.center, pf.blur(cfg)
    if spec.has_lines and not looked:
        why = _first_look(gray, c0, e_mat, spec, cfg, blur)
        if why is not None:
            return pf.note(trace, why)
    win = pf.window(gray, c0, 0.5 * _REACH_Q * frame[1] + _REACH_PAD_PX, 3)
    if win is None:
        return pf.note(trace, "outside the image")
    fitted = _fit_rim(gray, win, c0, e_mat, spec, cfg)
    if isinstance(fitted, str):
        return pf.note(trace, fitted)
    rim, lv = fitted
    if rims is not None:
        rims.append(rim)
    why = _check_rim(rim, lv, cfg, trace)
    if why is not None:
        return pf.note(trace, why)
    bbox = pf.bbox_inside(rim.center_px, rim.e_mat, gray.shape)
    if bbox is None:
        return pf.note(trace, "not wholly inside the image")
    q, rq = pf.q_coords(win.pix, rim.center_px, rim.e_mat)
    cross = _fit_cross(win, q, rq, rim, spec, cfg, blur)
    if isinstance(cross, str):
        return pf.note(trace, cross)
    ncc_rim = _rim_ncc(win, q, rq, rim, lv, cross.lines, blur)
    rim_min = cfg.ncc_rim_min if 0.5 * rim.major_px < _SMALL_RIM_SEMI_PX \
        else cfg.ncc_rim_min_large
    if ncc_rim < rim_min:
        return pf.note(trace, f"rim ncc {ncc_rim:.2f} (cross {cross.ncc_template:.2f})")
    score = ncc_rim
    if spec.has_lines:
        ncc_cross, why = _check_cross(win, q, rq, rim, lv, cross, spec, cfg, trace,
                                      end_test_min_semi_px)
        if why is not None:
            return pf.note(trace, f"{why} (rim {ncc_rim:.2f})")
        score = min(ncc_cross, ncc_rim)
    size = pf.disc_size(gray, rim.center_px, rim.e_mat, rim.angle_deg, cross.center_px,
                 cross.thetas, spec, cfg, blur)
    if spec.has_lines and size.major_px <= _SMALL_ACCEPT * cfg.small_max_diameter_px:
        # a small disc passes the small model too: below ~12 px the tests above thin out
        # (no square test, no line-end test) and a grass blob got through them
        why = sp.small_model_rejects(gray, cross.center_px, (size.major_px, size.minor_px),
                                     rim.angle_deg, spec, cfg)
        if why is not None:
            return pf.note(trace, f"small model: {why} (rim {ncc_rim:.2f})")
    pf.note(trace, f"ok rim {ncc_rim:.2f} score {score:.2f} a {0.5 * rim.major_px:.1f}")
    return Detection(center_px=np.asarray(cross.center_px, dtype=float),
                     diameter_px=size.major_px, axes_px=(size.major_px, size.minor_px),
                     angle_deg=float(rim.angle_deg), score=float(score), bbox=bbox,
                     ellipse_center_px=np.asarray(rim.center_px),
                     center_method=cross.method, diameter_sigma_px=size.sigma_px)


def _square_beyond_doubt(gray: NDArray[np.uint8], det: Detection, spec: TargetSpec,
                         cfg: PatternConfig) -> str | None:
    """The small path's detections of 14 px and more get the region verification's rim
    fit and its square-beyond-doubt verdict (`_check_rim`): the small model has no shape
    test, and took crosses on dark squares whose own region's rim read square only under
    that verdict's bound (the crossing-led search's rim of the same square, over it, came
    too late: the small path runs first). Also the lines' spacing seen through that rim
    (when it passes, or is over only the plain squareness bound): the small model fits its
    ellipse's shape to the lines, and through an ellipse of the right shape any two
    crossing lines are equally spaced, so crosses at 65-70 degrees over 16 px dark
    squares got through it (held-out seeds 35, 111 and 113, high noise: the rim fitted
    about the square read the lines 19-23 degrees off their spacing). Not the plain
    squareness bound itself: a rim fitted again about a small-path target can take in
    clutter beside it (a 12 px target's read 21 x 11.5 px, square 0.086; seed 5). The
    verdict's text, or None."""
    major, minor = det.axes_px
    mean_px = math.sqrt(major * minor)
    if mean_px < _SQUARE_DOUBT_MIN_PX:
        return None
    e_mat = pf.ellipse_matrix(det.axes_px, det.angle_deg)
    win = pf.window(gray, det.center_px, 0.5 * _REACH_Q * major + _REACH_PAD_PX, 3)
    if win is None:
        return None
    fitted = _fit_rim(gray, win, np.asarray(det.center_px, dtype=float), e_mat, spec, cfg)
    if isinstance(fitted, str):
        return None
    rim, lv = fitted
    if not _same_disc(det, rim):
        # (the rim fitted about the detection settled on another shape beside it: its
        # verdicts are that shape's. A 50 m target at 60 degrees on dark grass, dev seed
        # 1309, the lines-end look's 19.9 px detection: its rim fitted 4.5 px off, 14 x 5.7
        # px, about a darker blotch under the disc, read the lines 24 deg off their spacing)
        return None
    why = _check_rim(rim, lv, cfg, None)
    if why is not None and why.startswith(_SMALL_SHAPE_VERDICTS):
        return why
    if (why is not None and not why.startswith(_SQUARE_RIM)) or spec.line_count < 2:
        return None
    return _spacing_through_rim(win, rim, spec, cfg)


def _spacing_through_rim(win: pf.Window, rim: RimFit, spec: TargetSpec, cfg: PatternConfig
                         ) -> str | None:
    """The lines fitted inside `rim` and their spacing seen through it (`_square_beyond_
    doubt`'s second test): the verdict's text when they are off it, or None."""
    q, rq = pf.q_coords(win.pix, rim.center_px, rim.e_mat)
    cross = _fit_cross(win, q, rq, rim, spec, cfg, pf.blur(cfg))
    if isinstance(cross, str):
        return None
    worst = pf.line_spacing_error_deg(rim.e_mat, cross.thetas, spec.line_count)
    if worst > cfg.max_line_angle_error_deg:
        return f"lines {worst:.0f} deg off their spacing through the rim"
    return None


# A detection's outline, disc or square (vision.detect_square: the log ratio of the best
# disc's residual sum of squares to the best square's, off the lines, in linear light),
# from a mean diameter of _OUTLINE_MIN_PX to _OUTLINE_MAX_PX, over the sides of the
# background that contrast with the disc, at least _OUTLINE_MIN_SIDES of 8: where a side
# is about as dark as the disc, its outline is not in the pixels there, and with few
# sides left a dark background's own edges read as a square's sides (targets on dark
# grass or a dark photograph: two 1280 x 960 targets of seed 11's real cells read 0.26
# and 0.58 over all sides, 0.12 over their 7 seen and -0.8 over 3; two 640 x 480 targets
# of seeds 5 and 11 read 0.21 and 0.24 over 5).
# Crosses on dark squares of 13-30 px passed every other test (bench clutter; fresh seed
# 136: 5 of 400 low-noise cluttered target-free frames, 14-20 px, four on the horizon).
# Targets read at most 0.14 (13-16 px; 0.02 at 16-22 px, under -0.09 from 22 px: 211
# detections of 13 px and more on development seeds 125/126), so a square over
# _OUTLINE_MAX_LOG_RATIO (the disc's residuals 1.22 times the square's) is no disc: 86
# of 229 crosses on squares that passed (development seeds 9002-9005, 12-36 px squares)
# read over it, those of 13 px and more whose corners lie off the lines. Lines along the
# square's diagonals hide its corners, and the straight sides left between them are
# within the blur of a disc's arc at these sizes: those stay. Under 13 px the pixel grid
# and the lines leave too few pixels to tell: a 12.3 px target at 80 m on held-out seed
# 141 read 0.29 (and 30 more crosses on squares of 12-13 px would be caught at 12); over
# _OUTLINE_MAX_PX the rim's own square tests see the corners. (Those figures were of a
# subsample of the outline's pixels and a coarser shape search; over all of them and the
# finer search, 2009 dev targets of 13-40 px (seeds 1101-1103, 1106, 1107; 640 and 1280),
# real backgrounds included, read over the bound once, 0.26, a 13.6 px target on a page of
# text (0.24 before); 2 before, the other 0.26 at 32 px, a subsample's draw, now 0.06. Of
# 64 crosses on squares that pass every other test, 34 read over it, 29 before.)
_OUTLINE_MIN_PX = 13.0
_OUTLINE_MAX_PX = 40.0
_OUTLINE_MAX_LOG_RATIO = 0.2
_OUTLINE_MIN_SIDES = 6
_SQUARE_OUTLINE_FIT = "outline a square"


def _square_outline(gray: NDArray[np.uint8], det: Detection, spec: TargetSpec,
                    cfg: PatternConfig) -> str | None:
    """A detection about to be returned whose outline a square explains better than a
    disc (`square_log_ratio` over _OUTLINE_MAX_LOG_RATIO, _OUTLINE_MIN_SIDES seen): the
    verdict's text, else None (also outside _OUTLINE_MIN_PX.._OUTLINE_MAX_PX, or where it
    cannot be said)."""
    mean_px = math.sqrt(det.axes_px[0] * det.axes_px[1])
    if not _OUTLINE_MIN_PX <= mean_px < _OUTLINE_MAX_PX:
        return None
    fit = square_log_ratio(gray, det, spec, cfg, _OUTLINE_MIN_SIDES)
    if fit is None or fit.log_ratio <= _OUTLINE_MAX_LOG_RATIO \
            or fit.sides_seen < _OUTLINE_MIN_SIDES:
        return None
    ratio = fit.log_ratio
    return f"{_SQUARE_OUTLINE_FIT} ({ratio:.2f} log residual ratio, disc to square)"


def _inside(p: NDArray, det: Detection, frac: float) -> bool:
    """Whether point p lies within `frac` of the detection's ellipse."""
    d = p - det.ellipse_center_px
    t = math.radians(det.angle_deg)
    u = d[0] * math.cos(t) + d[1] * math.sin(t)
    v = -d[0] * math.sin(t) + d[1] * math.cos(t)
    a, b = 0.5 * det.axes_px[0], 0.5 * det.axes_px[1]
    return (u / a) ** 2 + (v / b) ** 2 < frac * frac


def _looked(gray: NDArray[np.uint8], regions: list[rg.Region], spec: TargetSpec,
            cfg: PatternConfig) -> list[rg.Region]:
    """The regions that pass the first look (stage 0), all looked at at once; all of them
    for a target without lines."""
    if not spec.has_lines or not regions:
        return regions
    # the ellipse frames of all regions at once (compiled: vision.detect_kernels.
    # region_frames, `_region_frames_numpy`'s ellipses in closed form)
    ok, e_mats = kn.region_frames(np.array([r.cov for r in regions], dtype=np.float64))
    if not ok.any():
        return []
    e_mats = e_mats[ok]
    kept = [r for r, k in zip(regions, ok, strict=True) if k]
    ncc = _first_looks(gray, np.array([r.center for r in kept]), e_mats, spec, pf.blur(cfg))
    keep = ncc >= cfg.ncc_cross_min - _FIRST_LOOK_NCC_SLACK
    return [r for r, k in zip(kept, keep, strict=True) if k]


def _region_frames_numpy(covs: NDArray) -> tuple[NDArray, NDArray]:
    """`_looked`'s ellipse frames in numpy (a batched eigh: pf.ellipse_frame's E, region
    by region): whether each is not degenerate, and E (0 where it is)."""
    lam, vec = np.linalg.eigh(covs)
    ok = lam[:, 0] > 0
    e_mats = np.stack((vec[:, :, 1] * (2.0 * np.sqrt(np.maximum(lam[:, 1:2], 0.0))),
                       vec[:, :, 0] * (2.0 * np.sqrt(np.maximum(lam[:, 0:1], 0.0)))), axis=2)
    e_mats[~ok] = 0.0
    return ok, e_mats


def detect_pattern(gray: NDArray[np.uint8], cfg: PatternConfig, spec: TargetSpec,
                   expected_diameter_px: float | None = None,
                   full_width_px: int | None = None) -> list[Detection]:
    """All candidates that pass, best (highest score) first."""
    h, w = gray.shape
    d_min, d_max = cfg.min_diameter_px, min(cfg.max_diameter_px, 1.2 * max(h, w))
    if expected_diameter_px is not None and expected_diameter_px > 0:
        tol = cfg.expected_tolerance
        d_min = max(d_min * 0.7, expected_diameter_px / (1.0 + tol))
        d_max = min(d_max, expected_diameter_px * (1.0 + tol))
        if d_max <= d_min:
            return []
    f_line = spec.line_width_fraction if spec.has_lines else 0.0
    pyramid = rg.Pyramid(gray)  # (its levels made once: the crossing-led search reads them)
    regions = rg.dedupe(rg.find_regions(gray, cfg, f_line, d_min, d_max, full_width_px,
                                        pyramid))
    regions = _looked(gray, regions[: cfg.max_candidates], spec, cfg)
    found: list[Detection] = []
    not_target: list[tuple[NDArray, float]] = []  # (centre, radius px) ruled out
    squares: list[Detection] = []  # detections whose outline read a square (`_square_outline`)
    ruled_out: list[tuple[NDArray, float]] = []  # ... at any size (the crossing-led search)
    for r in regions:
        if any(_inside(r.center, d, 0.5) for d in found) \
                or any(_inside(r.center, d, 0.5) for d in squares):
            # the same disc, already verified from another level or filter (or its outline
            # a square: another region of the same square read 0.15 against the first's 0.26,
            # held-out seed 183)
            continue
        why: list[str] = []
        det = _verify(gray, r, spec, cfg, why, looked=spec.has_lines)
        if det is None:
            frame = pf.ellipse_frame(r.cov)
            # (a region larger than any disc the small path takes says nothing of a small
            # disc inside it: an 80 m target merged with clutter into a 28 px region whose
            # rim was not elliptical, and the small path, which finds it, did not look)
            # (but a rim a square beyond doubt is the region's own outline, not one of
            # merged shapes: a 17.9 px region's square, whose small-path detection's own
            # rim read under that verdict's bound, held-out seed 112)
            if why and why[-1].startswith(_NOT_A_TARGET) and frame is not None:
                ruled_out.append((r.center, 0.5 * frame[1]))
                if frame[1] <= _SMALL_ACCEPT * cfg.small_max_diameter_px \
                        or why[-1].startswith(_RULES_OUT_ANY_SIZE):
                    not_target.append((r.center, 0.5 * frame[1]))
            continue
        if expected_diameter_px is not None and not d_min <= det.diameter_px <= d_max * _SIZE_SLACK:
            continue
        if _square_outline(gray, det, spec, cfg) is not None:
            # (a square's own outline: no path takes the place, of any size)
            squares.append(det)
            ruled_out.append((det.ellipse_center_px, 0.5 * det.axes_px[0]))
            not_target.append((det.ellipse_center_px, 0.5 * det.axes_px[0]))
            continue
        found.append(det)
    d_hi_small = min(d_max, cfg.small_max_diameter_px)
    # the small-disc path only when the particle analysis found nothing: it is the
    # costlier one per candidate
    if spec.has_lines and cfg.small_candidates > 0 and d_hi_small >= d_min and not found:
        d_px = expected_diameter_px or math.sqrt(max(d_min, 8.0) * d_hi_small)
        d_px = min(max(d_px, d_min), d_hi_small)
        for c, undark in sp.candidates(gray, cfg, d_px, d_min, spec.line_count, pyramid):
            if any(_inside(c, d, 1.0) for d in found) \
                    or any(np.hypot(*(c - p)) < r_px for p, r_px in not_target):
                continue
            det = _verify_small_sized(gray, c, d_px, d_min, spec, cfg, undark)
            # (its own sizes, as the other paths: a cross on a dark square the main path
            # found square got through here at 18.7 px, at 1280 x 960)
            if det is None or not d_min <= det.diameter_px <= d_hi_small * _SMALL_ACCEPT \
                    or _square_beyond_doubt(gray, det, spec, cfg) is not None \
                    or _square_outline(gray, det, spec, cfg) is not None:
                continue
            found.append(det)
    # (in proportion to the image's width, as the disc's size at a given range is: a fixed
    # 64 px never reached a 20 m disc's 96 px at 1280 x 960, whose verification, started
    # from a disc a third the size, read its "background" inside the disc: 3 of dev seed
    # 111's 13 misses there)
    d_hi_cross = min(d_max, cfg.cross_max_diameter_px * (full_width_px or w)
                     / _CROSS_REFERENCE_WIDTH_PX)
    if spec.has_lines and not found and d_hi_cross > max(d_min, cfg.small_max_diameter_px):
        found += _cross_led(gray, cfg, spec, max(d_min, cfg.small_max_diameter_px), d_hi_cross,
                            ruled_out=ruled_out, pyramid=pyramid)
    found.sort(key=lambda d: -d.score)
    return _distinct(found)


# The small path's second look at a candidate whose disc read too light: its nominal size
# times this. The small path's nominal disc is the geometric mean of its sizes (11.3 px at
# 640 x 480), and its model's sizes go down to 0.8 of it; a 100 m disc at 30 degrees
# (9.6 x 7.5 px, ~8.5 px as a round disc) then has background inside the model's disc,
# which reads 0.77-0.98 of the background ("disc not dark", or the sized fit's levels): 6
# of the 8 misses of development seeds 1-4 at 100 m / 30 degrees in high noise (1024
# frames); from 0.8 of the size, 5 of them pass every check (0.9: 5, 0.7: 5).
_SMALL_RETRY_SIZE = 0.8
_SMALL_LIGHT_DISC = ("disc not dark", )  # the verdicts of a disc too light (the final check)


def _reads_light_disc(why: str) -> bool:
    """Whether a small-path verdict is a disc too light for the target's: the final
    check's, or the sized fit's levels (`detect_small._sized_rejects`)."""
    return why.startswith(_SMALL_LIGHT_DISC) \
        or (why.startswith(sp._SIZED_LEVELS) and why.endswith("(sized)"))


def _verify_small_sized(gray: NDArray[np.uint8], c: NDArray, d_px: float, d_min: float,
                        spec: TargetSpec, cfg: PatternConfig, undark: bool
                        ) -> Detection | None:
    """The small-disc verification of candidate `c` from the nominal size `d_px`, and, if
    it reads the disc too light (`_reads_light_disc`), once more from _SMALL_RETRY_SIZE of
    that size (not under `d_min`): a disc smaller than the nominal one."""
    why: list[str] = []
    det = sp.verify_small(gray, c, np.eye(2) * 0.5 * d_px, spec, cfg, why, undark=undark)
    d_retry = _SMALL_RETRY_SIZE * d_px
    if det is None and why and _reads_light_disc(why[-1]) and d_retry >= d_min:
        det = sp.verify_small(gray, c, np.eye(2) * 0.5 * d_retry, spec, cfg, undark=undark)
    return det


def _distinct(found: list[Detection]) -> list[Detection]:
    """The detections (best first) less repeats of one disc: the same disc found at two
    scales (centres within a quarter of the minor axis) keeps the better; a detection
    whose centre lies inside another's ellipse while that one's centre lies outside its
    own is a part of that disc (the half of a disc on one side of a line, fitted as a
    narrow ellipse, with the crossing at its edge), and the whole disc is kept, better
    score or not: two targets cannot overlap."""
    kept: list[Detection] = []
    for d in found:
        if any(np.hypot(*(d.center_px - k.center_px)) <= 0.25 * k.axes_px[1] for k in kept):
            continue
        part_of = [i for i, k in enumerate(kept)
                   if _inside(k.center_px, d, 1.0) and not _inside(d.center_px, k, 1.0)]
        if part_of:
            kept[part_of[0]] = d
        elif not any(_inside(d.center_px, k, 1.0) and not _inside(k.center_px, d, 1.0)
                     for k in kept):
            kept.append(d)
    return kept


_CROSS_REFERENCE_WIDTH_PX = 640.0  # the image width cross_max_diameter_px is given at

# The small-disc path's candidates: where the lines cross (vision.detect_candidates), first.
_CROSS_SIZES = (0.75, 1.0, 1.33)  # disc sizes tried about a crossing's nominal one (the
# pyramid level's octave)
# axis ratios (minor / major, minor axis horizontal) of the discs the first look tries
# about each crossing: the detector's scope, from min_axis_ratio's ~75 degrees to straight
# on, in steps of ~1.5x (0.3 ~72, 0.45 ~63, 0.65 ~49 degrees). The crossings are found
# through two shapes only (detect_candidates.CROSS_AXIS_RATIOS) but a 50 m target at 60
# degrees seen off the view's centre is 0.3-0.67 across (its bearing adds to the turn), and
# the verification started from the wrong shape lost it: on development seeds 41, 42, 51
# and 61, 41 of 101 such misses pass the verification started from their true shape
_CROSS_LOOK_RATIOS = (1.0, 0.65, 0.45, 0.3)
# ... and narrow discs up to an octave larger (the sizes' steps continued: 1.33^2, 1.33^3),
# after all the others: at its own octave's level a narrow disc is ~4-5 px across and its
# lines average away, while at the level below, rings inside the disc still catch their
# crossing (a 20 m target at 60 degrees at 1280 x 960, 96 x 38 px under the horizon, its
# dark mask merged with it: its crossing at the truth, r 22.6 px, was tried up to a 30 px
# semi-major axis and read "contrast"; at 1.78-2.37 r its first look read 0.86-0.88, the
# verification passed, dev seed 161)
_CROSS_NEXT_OCTAVE = ((1.78, 0.45), (2.37, 0.45))
_CROSS_PER_LEVEL = 4        # larger discs' crossings per pyramid level and shape
_CROSS_MAX_VERIFIED = 2     # ... verified at their best size, the best first looks (the
# target, when found this way, is nearly always the first)
# verifications in all: after those, the next best first looks over every crossing, size
# and shape (twice the first verifications: 1.05x the time of a target-free frame, where
# the search runs every time; 1.00x on target frames)
_CROSS_MAX_LOOKS_VERIFIED = 4
_NARROW_MAX_VERIFIED = _CROSS_MAX_VERIFIED  # the narrow discs' crossings' (after the others
# found nothing: a quarter of target-free frames have such crossings, where every
# verification adds to the frame's time)


_RULED_OUT_SIZES = (0.67, 1.5)  # a crossing's disc this many times the radius of a region
# ruled out about it is that region's shape: not looked at again (a smaller disc inside it,
# merged with dark grass, or a larger one about it, is)


def _ruled_out_at(center_px: NDArray, semi_major_px: float,
                  ruled_out: list[tuple[NDArray, float]] | None) -> bool:
    """Whether a disc of `semi_major_px` about `center_px` is the shape of a region ruled
    out about it ((centre, radius px) of each: within its radius, of _RULED_OUT_SIZES of
    it)."""
    return any(np.hypot(*(center_px - p)) < r_px
               and _RULED_OUT_SIZES[0] * r_px <= semi_major_px <= _RULED_OUT_SIZES[1] * r_px
               for p, r_px in ruled_out or ())


def _settled_on_ruled_out(det: Detection, ruled_out: list[tuple[NDArray, float]] | None
                          ) -> bool:
    """Whether a detection is a ruled-out region's shape again: a start is skipped by its
    own size, but the verification may settle on another (a narrow start 1.6 times a
    ruled-out square's radius high settled on the square, seed 35's target-free frames)."""
    return _ruled_out_at(det.center_px, 0.5 * det.diameter_px, ruled_out)


_OFF_SPACING = "off their spacing"  # (the lines-spacing verdicts' text)


def _is_geometry_verdict(why: str) -> bool:
    """Whether a verification's verdict is on the pattern's geometry (not a target's shape,
    or its lines off their spacing), not on how well the fit from its start scores (rim
    off its ellipse, rim or cross ncc): a property of the disc, whatever the start."""
    return why.startswith(_NOT_A_TARGET) or _OFF_SPACING in why


def _settled_on_refused(det: Detection, refused: list[RimFit]) -> bool:
    """Whether a detection is a disc an earlier start's verification fitted and refused on
    its geometry (the same disc as `_distinct` reads it: centres within a quarter of its
    minor axis, and of _RULED_OUT_SIZES of its size): such a verdict is not overturned by
    another start on it (a cross on a 16 px dark square, its lines off their spacing
    through the rim fitted from the crossing's best look, passed from a start a third
    larger). A fit that scored too low from one start may pass from another: of the 31
    targets the extra starts found on development and held-out seeds without this test, 25
    had a fit refused by an earlier start, 5 of them on its geometry, and this test loses
    3 (two with lines off their spacing, one a square beyond doubt, from the first start)."""
    return any(_same_disc(det, r) for r in refused)


def _same_disc(det: Detection, rim: RimFit) -> bool:
    """Whether a rim fit is the detection's disc: their centres within a quarter of its
    minor axis, and its diameter within _RULED_OUT_SIZES of the rim's major axis."""
    return bool(np.hypot(*(det.ellipse_center_px - rim.center_px)) <= 0.25 * det.axes_px[1]
                and _RULED_OUT_SIZES[0] * rim.major_px <= det.diameter_px
                <= _RULED_OUT_SIZES[1] * rim.major_px)


def _cross_shapes(c: CrossCandidate) -> list[tuple[float, float]]:
    """The (size, axis ratio) pairs the first look tries about crossing `c`: its own shape
    at each of _CROSS_SIZES first, then the other ratios of _CROSS_LOOK_RATIOS (the one
    nearest its own left out), then _CROSS_NEXT_OCTAVE's, so that every crossing has as
    many."""
    return [tuple(s) for s in _cross_shape_array(c.axis_ratio).tolist()]


def _cross_shape_array(axis_ratio: float) -> NDArray:
    """`_cross_shapes` of a crossing of `axis_ratio` as a read-only (shapes, 2) array, made
    once a ratio (the crossings come in three: a target-free frame's ~8 crossings a call
    built the same lists each time)."""
    return _cross_shape_table(axis_ratio, _CROSS_LOOK_RATIOS, _CROSS_SIZES, _CROSS_NEXT_OCTAVE)


@functools.lru_cache(maxsize=16)
def _cross_shape_table(axis_ratio: float, look_ratios: tuple[float, ...],
                       sizes: tuple[float, ...],
                       next_octave: tuple[tuple[float, float], ...]) -> NDArray:
    """`_cross_shape_array` of these settings (keyed by them all: a changed setting is a
    new table)."""
    near = min(look_ratios, key=lambda r: abs(r - axis_ratio))
    ratios = (axis_ratio,) + tuple(r for r in look_ratios if r != near)
    out = np.array([(k, r) for r in ratios for k in sizes] + list(next_octave))
    out.setflags(write=False)
    return out


def _cross_led(gray: NDArray[np.uint8], cfg: PatternConfig, spec: TargetSpec, d_min: float,
               d_max: float, trace: list | None = None,
               ruled_out: list[tuple[NDArray, float]] | None = None,
               pyramid: rg.Pyramid | None = None) -> list[Detection]:
    """When nothing else is found: candidates from the lines' crossing (vision.
    detect_candidates) for discs of d_min..d_max px, as regions through the region
    verification: first the _CROSS_MAX_VERIFIED crossings of the best first looks, each at
    the size that scores best in its own shape (round or narrow), then the best of the
    other first looks (any crossing, size and axis ratio of _CROSS_LOOK_RATIOS), up to
    _CROSS_MAX_LOOKS_VERIFIED verifications in all; the first that passes, if any, else the
    first crossing's lines-end look (`_lines_end_led`), if that passes. (A disc
    about as dark as its background, on a dark or textured photograph or in dark grass,
    has no dark-mask region.) `ruled_out`: (centre, radius px) of regions the region
    verification found no target of any size (a rim not elliptical, a square beyond doubt,
    wide lines): a crossing inside one, of about its size, is that shape again, and is not
    verified (crosses on dark squares the region's verdict ruled out got through here: 5
    of 16 rendered 18 px squares with a cross along their axes, low noise). `pyramid`:
    `gray`'s levels, made already by the particle analysis. Where those find nothing, the
    same over the crossings of narrow discs too thin at their octave's pyramid level for
    their lines to show (vision.detect_candidates.narrow_cross_candidates: of the 73
    misses of development seeds 41/42/51/61 at 50 m and 60 degrees, most with no crossing
    near them, 54 are found from these), after the others so that it finds all they do
    (sharing their verifications, 4 targets those found were lost), with at most
    _NARROW_MAX_VERIFIED verifications."""
    refused: list[RimFit] = []  # (the rims of the verifications that refused their disc)
    off_spacing: list[RimFit] = []  # (... of those, the rims refused on their lines' spacing)
    for crossings, max_verified in (
            (lambda: cross_candidates(gray, d_min, d_max, spec.line_count, _CROSS_PER_LEVEL,
                                      pyramid=pyramid, coarse_first=True),
             _CROSS_MAX_LOOKS_VERIFIED),
            (lambda: narrow_cross_candidates(gray, d_min, d_max, spec.line_count,
                                             _CROSS_PER_LEVEL), _NARROW_MAX_VERIFIED)):
        det = _crossings_verified(gray, cfg, spec, crossings(), d_min, d_max, max_verified,
                                  trace, ruled_out, refused, off_spacing)
        if det is not None:
            return [det]
    return []


def _crossings_verified(gray: NDArray[np.uint8], cfg: PatternConfig, spec: TargetSpec,
                        large: list[CrossCandidate], d_min: float, d_max: float,
                        max_verified: int, trace: list | None,
                        ruled_out: list[tuple[NDArray, float]] | None,
                        refused: list[RimFit], off_spacing: list[RimFit]
                        ) -> Detection | None:
    """`_cross_led`'s verification of crossings `large` (best first), at most
    `max_verified` region verifications, then the lines-end look: the first detection that
    passes, or None. `refused`: the rims verifications refused on their geometry
    (`_settled_on_refused`), added to; `off_spacing`: those of them refused on their lines'
    spacing only (which the lines-end look may overturn), added to."""
    if not large:
        return None
    # every crossing's shapes at once (as arrays: the regions only for the few verified)
    shapes = np.array([_cross_shape_array(c.axis_ratio) for c in large])  # [crossing, shape,
    # (size, ratio)]
    n_shapes = shapes.shape[1]
    # semi-axes A (vertical) and B (horizontal): E = [[0, B], [A, 0]], p = c + E q
    semi_a = (np.array([c.radius_px for c in large])[:, None] * shapes[:, :, 0]).ravel()
    semi_b = semi_a * shapes[:, :, 1].ravel()
    e_mats = np.zeros((len(semi_a), 2, 2))
    e_mats[:, 0, 1], e_mats[:, 1, 0] = semi_b, semi_a
    centers = np.repeat(np.array([c.center_px for c in large], dtype=np.float64), n_shapes,
                        axis=0)
    ncc = _first_looks(gray, centers, e_mats, spec, pf.blur(cfg))
    ncc = ncc.reshape(len(large), n_shapes)

    def region(j: int) -> rg.Region:
        return _start_region(large[j // n_shapes].center_px, float(semi_a[j]), float(semi_b[j]))
    own = len(_CROSS_SIZES)  # (each crossing's own shape: its first columns)
    best = np.argmax(ncc[:, :own], axis=1)
    min_ncc = cfg.ncc_cross_min - _FIRST_LOOK_NCC_SLACK

    def ruled_out_here(j: int) -> bool:
        # (the start's semi-major axis: E = [[0, B], [A, 0]]'s largest singular value is
        # max(A, B) exactly, where an SVD (~7 us a start) read it to within an ulp)
        return bool(ruled_out) and _ruled_out_at(large[j // n_shapes].center_px,
                                                 max(float(semi_a[j]), float(semi_b[j])),
                                                 ruled_out)

    first: list[int] = []
    for i in np.argsort(-ncc[np.arange(len(large)), best]):
        j = int(i * n_shapes + best[i])
        if ncc.flat[j] < min_ncc or len(first) >= _CROSS_MAX_VERIFIED:
            break
        if not ruled_out_here(j):
            first.append(j)
    order = np.argsort(-ncc, axis=None, kind="stable")
    rest = [j for j in order[ncc.flat[order] >= min_ncc].tolist() if j not in first]
    tries: list[int] = []  # (the starts verified, in order, unless one passes first)
    for j in first + rest:
        if len(tries) >= max_verified:
            break
        if j in first or not ruled_out_here(j):
            tries.append(j)
    # (most starts of a target-free frame fail the verification's first levels - a
    # crossing of bright lines on grass has no dark disc: 318 of 344 on dev seed 34's
    # cluttered frames at 640 x 480 read "contrast" - read for all of them at once)
    # (through the starts' ellipses as they are: `region(j)`'s ellipse frame is E and 2 A,
    # to the bit, without its eigen-decomposition)
    levels = _levels_verdicts_at(gray, centers[tries], e_mats[tries], 2.0 * semi_a[tries],
                                 spec, cfg)
    for j, refused_by_levels in zip(tries, levels, strict=True):
        # (a crossing without a dark region: the line-end test at every size, which
        # tells a chessboard's or a grid's crossings from the target's)
        rims: list[RimFit] = []
        why: list[str] = []
        det = pf.note(why, refused_by_levels) if refused_by_levels is not None else _verify(
            gray, region(j), spec, cfg, why, looked=True, end_test_min_semi_px=0.0, rims=rims)
        if trace is not None:
            trace += why
        if det is None:
            if why and _is_geometry_verdict(why[-1]):
                refused += rims
                if not why[-1].startswith(_NOT_A_TARGET):
                    off_spacing += rims
        elif d_min <= det.diameter_px <= d_max * _SIZE_SLACK \
                and not _settled_on_ruled_out(det, ruled_out) \
                and not _settled_on_refused(det, refused) \
                and _square_outline(gray, det, spec, cfg) is None:
            return det
    # (where one of the first crossing's narrow first looks, computed above, reaches the
    # template's bound before the line fit: the look costs 2-5 ms, 640-1280 px wide; at its
    # own octave's sizes, which the look's shapes are about)
    narrow = [j for j, (k, r) in enumerate(_cross_shapes(large[0]))
              if r <= _LINES_END_RATIOS[0] and k in _CROSS_SIZES]
    det = _lines_end_led(gray, large[0], spec, cfg, trace) if narrow and float(
        np.max(ncc[0, narrow])) >= cfg.ncc_cross_min - _PRE_FIT_NCC_SLACK else None
    # (a verdict on the lines' spacing is read through the rim that verification fitted
    # from its start; on a narrow disc its axis ratio may be off, and the lines of 4 of the
    # 19 targets missed at 50 m and 60 degrees on development seeds 41/42/51/61 read 16-31
    # deg off their spacing so; the lines-end look fits the whole model, its lines at the
    # pattern's spacing through its own ellipse, which answers that verdict, not a verdict
    # on the shape: a square, a rim not elliptical, wide lines)
    shape_refused = [r for r in refused if all(r is not s for s in off_spacing)]
    if det is not None and d_min <= det.diameter_px <= d_max * _SIZE_SLACK \
            and not _settled_on_ruled_out(det, ruled_out) \
            and not _settled_on_refused(det, shape_refused) \
            and _square_beyond_doubt(gray, det, spec, cfg) is None \
            and _square_outline(gray, det, spec, cfg) is None:
        return det
    return None


def _start_region(center_px: NDArray, semi_a_px: float, semi_b_px: float) -> rg.Region:
    """The region the crossing-led search verifies from: a filled ellipse about `center_px`
    of vertical semi-axis `semi_a_px` and horizontal `semi_b_px` (at most A), its second
    moments A^2/4, B^2/4. (Its `pf.ellipse_frame` is E = [[0, B], [A, 0]] and the full axes
    2A, 2B, to the bit: `_levels_verdicts_at` reads them so.)"""
    return rg.Region(center_px, np.diag([0.25 * semi_b_px * semi_b_px,
                                         0.25 * semi_a_px * semi_a_px]), (0, 0, 0, 0), 0.0)


_LEVELS_VERDICTS = {1: "outside the image", 2: "too few pixels",
                    4: "no bright lines on the disc"}  # (kn.levels_verdicts' codes: 3 below)


def _levels_verdicts(gray: NDArray[np.uint8], regions: list[rg.Region], spec: TargetSpec,
                     cfg: PatternConfig) -> list[str | None]:
    """For each region started from with `looked` (the first look passed), the verdict the
    region verification (`_verify`) gives it at its first levels (`_levels` at the start,
    before the rim fit: no window, too few pixels, the contrast, no bright lines), or None
    where they pass (or cannot be read here: a degenerate region, a singular ellipse) and
    the verification runs: `_levels_verdicts_at` of the regions' ellipses."""
    out: list[str | None] = [None] * len(regions)
    frames = [pf.ellipse_frame(r.cov) for r in regions]
    idx = [i for i, f in enumerate(frames) if f is not None]
    if not idx:
        return out
    got = _levels_verdicts_at(gray, np.array([regions[i].center for i in idx], dtype=np.float64),
                              np.array([frames[i][0] for i in idx], dtype=np.float64),
                              np.array([frames[i][1] for i in idx], dtype=np.float64), spec, cfg)
    for i, v in zip(idx, got, strict=True):
        out[i] = v
    return out


def _levels_verdicts_at(gray: NDArray[np.uint8], centers: NDArray, e_mats: NDArray,
                        major_px: NDArray, spec: TargetSpec, cfg: PatternConfig
                        ) -> list[str | None]:
    """`_levels_verdicts` of the starts at `centers` (N, 2) of ellipses `e_mats` (N, 2, 2:
    the regions' `pf.ellipse_frame` E) and full major axes `major_px` (N,): compiled, all at
    once (vision.detect_kernels.levels_verdicts: the same kernels on the same pixels),
    instead of a window, its coordinates and three kernel calls each (~0.1 ms of Python a
    start)."""
    if not len(centers):
        return []
    blur = pf.blur(cfg)
    code, value = kn.levels_verdicts(
        gray, np.ascontiguousarray(centers[:, 0]), np.ascontiguousarray(centers[:, 1]),
        np.ascontiguousarray(e_mats, dtype=np.float64), 0.5 * _REACH_Q * major_px + _REACH_PAD_PX,
        3, _LEVEL_RING_Q[0], _LEVEL_RING_Q[1], pf.CORE_Q, _LEVEL_CORE_PS, _LEVEL_RING_PS,
        _MIN_LEVEL_PX, float(cfg.min_contrast_dn), bool(spec.has_lines),
        pf.MIN_LINE_CONTRAST, pf.TEMPLATE_TURN_Q[0], pf.TEMPLATE_TURN_Q[1],
        int(spec.line_count), 0.5 * spec.line_width_m / spec.radius_m,
        float(spec.line_reach), pf.RAMP_PER_SIGMA * blur.sigma_px, _OFF_LINES,
        _OFF_LINES_DISC_QUANTILE)
    # (the verdicts' text as `_verify` and `_levels` write it)
    return [f"contrast {v:.1f} DN" if k == 3 else _LEVELS_VERDICTS.get(k)
            for k, v in zip(code.tolist(), value.tolist(), strict=True)]


# The crossing-led search's last look, at its first crossing: the whole target model in
# linear light (the small path's, vision.detect_small) over narrow shapes. A 50 m target at
# 60 degrees (19 x 6-9 px) in dark grass has blotches about it as dark as its disc: its
# rim cannot be traced (the region verification reads "contrast" or "no rim found", or a
# blotch-bent "rim square"), but its lines still cross at its centre and end at its rim,
# and the model with the lines ending there explains the pixels far better than the same
# model with them running on (`detect_small._lines_end_gain`, a likelihood ratio). Its
# tests are the small path's for a crossing on a disc no darker than its sides: the small
# checks, the line-end test, ncc_support and the lines-end gain. Shapes: the sizes about
# the crossing's nominal radius, the axis ratios of _CROSS_LOOK_RATIOS, the major axis
# vertical (a standing target turned about the vertical, as the crossings' own shapes);
# then about the fitted crossing, the size and the ratio again.
_LINES_END_SIZES = (0.7, 0.85, 1.0, 1.15)
# narrow discs only (minor / major, and at most the first of these after the fine fit):
# with round shapes too, 11 first crossings of target-free frames (seeds 34 and 35, 3600)
# passed all of the model's tests, 7 of them round and none under 0.76 (crosses on dark
# squares, seen straight on, and on grass), while the 50 m targets at 60 degrees it is for
# read 0.26-0.77 (development seeds 41/42/51/61)
_LINES_END_RATIOS = (0.65, 0.45, 0.3)
_LINES_END_FITTED = 2  # the best first looks fitted
_LINES_END_FINE = (0.93, 1.0, 1.07)     # sizes about the best, after the crossing's fit
_LINES_END_FINE_RATIO = (0.85, 1.0, 1.0 / 0.85)  # ... and axis ratios


# A disc plainly darker than its surround (its core's contrast, as `_levels` reads it, over
# this many times min_contrast_dn) is the region path's to find and verify, not this look's:
# an X on a dark rectangle the region path refused (53 DN, target-free seed 111) passed the
# model's tests; the 39 targets this look found on development seeds 41/42/51/61 read -15 to
# +27 DN
_LINES_END_MAX_CONTRAST = 3.0
# The lines-end look's weakest outer arm (`_weakest_outer_arm` of its fitted lines) at least
# this share of the crossing's light: its discs are 16-24 px long, their lines cross the
# whole disc, and its targets' arms read 0.60 and more (77 on development seeds
# 41/42/51/61; 0.62-0.81, 14 dark-grass 50 m / 60 degree targets of seed 1403). A star of a
# deep-field photo (a bright blob on black, which the model fits as the short line across a
# narrow disc whose light it reads below black: disc -0.8 to -4.0 of the background) has
# nothing past the blob: 27 such stars on 300 crops of skimage's Hubble deep field (seed
# 1405) read -0.08 to 0.28, one of them over the region path's bound 0.25
# (`_MIN_OUTER_ARM_SHARE`, set for 7-12 px discs whose arms blur into the rim: 100 m targets
# at 30 degrees in high noise read 0.31), as did one of bench vision's real rows (seed
# 1075, frame 64: 0.28; seed 35's, 0.24)
_LINES_END_MIN_OUTER_ARM = 0.45


def _plain_contrast_dn(gray: NDArray[np.uint8], ctr: NDArray, e_mat: NDArray) -> float:
    """The background's level (`_levels`' ring and quantile) less the core's low quantile
    (DN) about the ellipse p = ctr + E q; -inf where it cannot be read."""
    reach = 0.5 * _REACH_Q * 2.0 * float(np.linalg.svd(e_mat, compute_uv=False)[0])
    win = pf.window(gray, ctr, reach + _REACH_PAD_PX, 3)
    if win is None:
        return -math.inf
    _, rq = pf.q_coords(win.pix, ctr, e_mat)
    ring = (rq > _LEVEL_RING_Q[0]) & (rq < _LEVEL_RING_Q[1])
    core = rq < pf.CORE_Q
    if ring.sum() < _MIN_LEVEL_PX or core.sum() < _MIN_LEVEL_PX:
        return -math.inf
    return pf.quantile(win.g[ring], _BG_QUANTILE) - pf.quantile(win.g[core], _DISC_QUANTILE)


def _lines_end_outer_arm(gray: NDArray[np.uint8], ctr: NDArray, e_mat: NDArray,
                         fit: sp._SmallFit, blur: pf.Blur) -> float:
    """`_weakest_outer_arm` of the lines the small model fitted through the ellipse p =
    ctr + E q (1.0 where there is no window)."""
    reach = float(np.linalg.svd(e_mat, compute_uv=False)[0]) + _REACH_PAD_PX
    win = pf.window(gray, ctr, reach, 3)
    if win is None:
        return 1.0
    _, rq = pf.q_coords(win.pix, ctr, e_mat)
    cross = _CrossFit(ctr, "lines", fit.thetas, fit.half_widths, _EMPTY, fit.ncc)
    return _weakest_outer_arm(win, rq, cross, blur.sigma_px)


@functools.lru_cache(maxsize=4)
def _lines_end_shape_table(sizes: tuple[float, ...], ratios: tuple[float, ...]
                           ) -> tuple[NDArray, NDArray]:
    """Each (size, ratio) of `_lines_end_led`'s first looks, sizes-major, as two read-only
    (shapes, 1) columns."""
    out = (np.repeat(sizes, len(ratios))[:, None], np.tile(ratios, len(sizes))[:, None])
    for a in out:
        a.setflags(write=False)
    return out


def _lines_end_ellipses(a0: float, angle_rad: float) -> NDArray:
    """The (shapes, 2, 2) ellipses E of `_lines_end_led`'s first looks (each size of
    _LINES_END_SIZES at each ratio of _LINES_END_RATIOS, major axis at `angle_rad`, sizes in
    `a0` px): `detect_small._SmallModel.ellipse`'s of each, its products in its order (the
    same values), at once instead of 12 calls."""
    sizes, ratios = _lines_end_shape_table(_LINES_END_SIZES, _LINES_END_RATIOS)
    u = np.array([math.cos(angle_rad), math.sin(angle_rad)])
    v = np.array([-u[1], u[0]])
    e = np.empty((len(sizes), 2, 2))
    e[:, :, 0] = (u * a0)[None, :] * sizes
    e[:, :, 1] = ((v * a0)[None, :] * sizes) * ratios
    return e


def _lines_end_led(gray: NDArray[np.uint8], c: CrossCandidate, spec: TargetSpec,
                   cfg: PatternConfig, trace: list | None = None) -> Detection | None:
    """Crossing `c` verified by the whole target model alone (its disc's darkness not
    asked of its surround): a Detection, or None (`trace` collects why)."""
    blur = pf.blur(cfg)
    m = sp._small_model(gray, np.asarray(c.center_px, dtype=float), c.radius_px, cfg)
    if isinstance(m, str):
        return pf.note(trace, f"lines end: {m}")
    ctr = np.asarray(c.center_px, dtype=float)
    up = 0.5 * math.pi  # (the major axis vertical)
    # the lines' template over every shape first (stage 0's first look, all at once: the
    # model's fits cost ~0.3 ms each), then the model fitted at the best few
    shapes = [(k, r, up) for k in _LINES_END_SIZES for r in _LINES_END_RATIOS]
    looks = _first_looks(gray, np.repeat(ctr[None, :], len(shapes), axis=0),
                         _lines_end_ellipses(m.a0, up), spec, blur)
    best = m.best_of([shapes[j] for j in np.argsort(-looks)[:_LINES_END_FITTED]], ctr, spec,
                     blur, False)
    why = "no fit" if best is None else sp._sized_rejects(best, cfg)
    if why is not None:
        return pf.note(trace, f"lines end: {why}")
    s, r, _ = best.shape
    # the centre: the lines' crossing fitted to the grey levels (as the small path's)
    c_fit = sp._lines_crossing(m, ctr, best, blur, cfg, pf.MAX_CENTRE_SHIFT * m.a0 * s * r)
    if c_fit is not None:
        ctr = c_fit
    best = m.best_of([(s * k, min(_LINES_END_RATIOS[0], r * f), up) for k in _LINES_END_FINE
                      for f in _LINES_END_FINE_RATIO], ctr, spec, blur, False)
    if best is None:
        return pf.note(trace, "lines end: no fit")
    best = sp._sharper_or_softer(m, best, ctr, spec, cfg)
    why = sp._check_small(best, spec, cfg)
    if why is None:
        ext = sp._small_line_end(m, best, ctr)
        if ext is not None and ext > cfg.max_line_extension:
            why = f"lines do not end at the rim ({ext:.2f})"
    if why is None:
        why = sp._undark_rejects(m, best, ctr, spec, cfg, texture_free=True)
    if why is not None:
        return pf.note(trace, f"lines end: {why}")
    e_mat = best.e_mat
    bbox = pf.bbox_inside(ctr, e_mat, gray.shape)
    if bbox is None:
        return pf.note(trace, "lines end: not wholly inside the image")
    contrast_dn = _plain_contrast_dn(gray, ctr, e_mat)
    if contrast_dn > _LINES_END_MAX_CONTRAST * cfg.min_contrast_dn:
        return pf.note(trace, f"lines end: a plainly dark disc ({contrast_dn:.0f} DN)")
    # (the lines cross the whole disc: through a narrow ellipse the two lines run near each
    # other, and a bright blob with nothing about it fits them near the crossing; see
    # _LINES_END_MIN_OUTER_ARM)
    arm = _lines_end_outer_arm(gray, ctr, e_mat, best.fit, blur)
    if arm < _LINES_END_MIN_OUTER_ARM:
        return pf.note(trace, f"lines end: an arm short of the rim ({arm:.2f})")
    u = np.linalg.svd(e_mat)[0][:, 0]
    angle = math.degrees(math.atan2(u[1], u[0])) % 180.0
    fit = best.fit
    size = pf.disc_size(gray, ctr, e_mat, angle, ctr, fit.thetas, spec, cfg, blur,
                        rough=True)
    pf.note(trace, f"ok lines end ncc {fit.ncc:.2f} support {fit.ncc_support:.2f}")
    return Detection(center_px=ctr.copy(), diameter_px=size.major_px,
                     axes_px=(size.major_px, size.minor_px), angle_deg=angle,
                     score=float(fit.ncc), bbox=bbox, ellipse_center_px=ctr.copy(),
                     center_method="lines", diameter_sigma_px=size.sigma_px)


# Tracking's re-centring: a prediction a third of the radius off (a camera swaying a few
# px a frame, a constant-velocity guess) fails the first look of a 10-20 px disc, and the
# window search then costs a candidate search. The first look (cheap, all offsets at once)
# over a grid of offsets, then a finer one about the best, moves it onto the cross. The
# first look's peak is about a line's width wide (a tenth of the diameter): a coarser grid
# (steps of 0.4) lands beside it, on a line, and the verification started there can
# settle on a wrong centre.
_RECENTRE_COARSE_Q = tuple(np.linspace(-0.8, 0.8, 9))  # offsets, minor semi-axes
_RECENTRE_FINE_Q = (-0.1, 0.0, 0.1)


def _recentre(gray: NDArray[np.uint8], center: NDArray, e_mat: NDArray, spec: TargetSpec,
              cfg: PatternConfig) -> NDArray:
    """The predicted centre moved to where the lines' template (the first look, eq. 4.7)
    correlates best, within 0.8 + 0.1 of the minor semi-axis of it (offsets on a square
    grid, within a circle)."""
    semi_minor = float(np.min(np.hypot(e_mat[0], e_mat[1])))
    blur = pf.blur(cfg)
    best = np.asarray(center, dtype=float)
    for steps in (_RECENTRE_COARSE_Q, _RECENTRE_FINE_Q):
        o = np.array([(dx, dy) for dy in steps for dx in steps])
        o = o[np.hypot(o[:, 0], o[:, 1]) <= steps[-1] * (1.0 + 1e-9)] * semi_minor  # a disc
        centers = best[None, :] + o
        ncc = _first_looks(gray, centers, np.repeat(e_mat[None], len(o), axis=0), spec, blur)
        best = centers[int(np.argmax(ncc))]
    return best


def verify_at(gray: NDArray[np.uint8], center_px: NDArray, axes_px: tuple[float, float],
              angle_deg: float, cfg: PatternConfig, spec: TargetSpec,
              trace: list | None = None) -> Detection | None:
    """Tracking: the target verified where it is predicted to be (centre, full axes and
    major-axis angle, e.g. the previous frame's detection), without a candidate search;
    None if it is not there. The prediction may be off by a fraction of the radius: a
    disc whose first look fails there is re-centred on the best first look about it
    (`_recentre`), then the rim fit re-centres; small discs go through the small-disc
    verification first."""
    major, minor = float(max(axes_px)), float(min(axes_px))
    if not (major > 0 and minor > 0):
        return pf.note(trace, "degenerate prediction")
    c = np.asarray(center_px, dtype=float)
    t = math.radians(angle_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    # a filled ellipse of semi-axes A, B has second moments A^2/4, B^2/4 along its axes
    cov = rot @ np.diag([(0.25 * major) ** 2, (0.25 * minor) ** 2]) @ rot.T
    frame = pf.ellipse_frame(cov)
    looked = False
    if spec.has_lines and frame is not None:
        why = _first_look(gray, c, frame[0], spec, cfg, pf.blur(cfg))
        looked = why is None
        if major <= cfg.small_max_diameter_px:
            # small discs: the small model's fit (~5 ms) only where the first look (~0.2
            # ms) passes: where it fails the small model's own first look almost always
            # does too (it passed for 2 of 480 predictions 0-3 px off 80-100 m discs),
            # and the window search then answers
            if not looked:
                return pf.note(trace, why)
            det = sp.verify_small(gray, c, np.eye(2) * 0.25 * (major + minor), spec, cfg,
                                trace)
            if det is not None:
                why = _square_beyond_doubt(gray, det, spec, cfg) \
                    or _square_outline(gray, det, spec, cfg)
                return det if why is None else pf.note(trace, why)
        elif not looked:
            # off the cross: re-centred (not small discs: re-centred, their size search
            # drifts to a larger disc about the crossing; the window search, with its
            # size limits, answers them), and looked at again there by the verification
            c = _recentre(gray, c, frame[0], spec, cfg)
    half = 0.5 * major
    region = rg.Region(c, cov, (c[0] - half, c[1] - half, c[0] + half, c[1] + half), 0.0)
    det = _verify(gray, region, spec, cfg, trace, looked=looked)
    why = None if det is None else _square_outline(gray, det, spec, cfg)
    return det if why is None else pf.note(trace, why)
