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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from vision.detect_candidates import cross_candidates
from vision.detect_types import Detection, PatternConfig
from vision.disc_diameter import fit_diameter
from vision.target import TargetSpec

_LEVEL_D_LO, _LEVEL_D_HI = 8.0, 28.0  # disc diameters searched at each pyramid level, px
# regions up to this size (px at the level) are kept too: a narrow oblique disc at the low
# end of the next level's range (30 m at 60 degrees: 32 x 16 px) is blurred into its
# lines there, so its dark mask falls apart; one level down it is still whole
_LEVEL_ACCEPT_HI = 36.0
_SQUARE_TEST_MIN_PX = 14.0  # discs of this mean diameter get the rim's squareness test


def background(gray: NDArray[np.uint8], cfg: PatternConfig,
               full_width_px: int | None = None, max_disc_px: float | None = None,
               small: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
    """The local background brightness over a window wider than the largest disc,
    computed on an image reduced to ~160 px wide (`small`, if already made) and returned
    at that size. `max_disc_px`: the largest disc looked for, whose window (3 diameters,
    at most `local_window_frac` of the width) can then be smaller: a window much wider
    than the disc lets the sky's level (and bright things') spill past the horizon onto
    the ground, where a disc just under the horizon then merges with the grass."""
    h, w = gray.shape
    width = full_width_px or w
    s = max(1, int(round(width / 160.0)))
    if small is None:
        small = cv2.resize(gray, (max(1, w // s), max(1, h // s)),
                           interpolation=cv2.INTER_AREA)
    win_px = cfg.local_window_frac * width
    if max_disc_px is not None:
        win_px = min(win_px, 3.0 * max_disc_px)
    win = max(3, int(win_px / s) | 1)
    win = min(win, (min(small.shape) - 1) | 1) if min(small.shape) > 3 else 1
    if win < 3:
        return small
    # the median ignores dark discs and bright blobs but rounds off the sky/ground edge;
    # a grey closing keeps that edge (and fills dark things in) but bright blobs bleed
    # into it: the lower of the two has neither fault
    median = cv2.medianBlur(small, win)
    closed = cv2.morphologyEx(small, cv2.MORPH_CLOSE, np.ones((win, win), np.uint8),
                              borderType=cv2.BORDER_REPLICATE)
    # then a 3x3 minimum so that, once enlarged, the sky's level does not spill past the
    # horizon onto the ground's first rows
    return cv2.erode(np.minimum(median, closed), np.ones((3, 3), np.uint8),
                     borderType=cv2.BORDER_REPLICATE)


def dark_mask(gray: NDArray[np.uint8], cfg: PatternConfig,
              bg: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
    """Eq. 4.4: 1 where the pixel is dark (at or below the threshold), else 0.

    `bg` is the local background (any size; resized to the image) for threshold=local."""
    if cfg.threshold == "fixed":
        return (gray <= cfg.fixed_threshold_dn).astype(np.uint8)
    if cfg.threshold == "otsu":
        _, mask = cv2.threshold(gray, 0, 1, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
        return mask
    if bg is None:
        bg = background(gray, cfg)
    return _below(gray, _threshold_image(bg, gray.shape, cfg))


def _below(img: NDArray[np.uint8], thr: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """1 where img < thr, else 0 (OpenCV's 0/255 mask made 0/1 in place: numpy's `// 255`
    over a frame costs ten times the comparison)."""
    mask = cv2.compare(img, thr, cv2.CMP_LT)
    np.bitwise_and(mask, 1, out=mask)
    return mask


def _threshold_image(bg: NDArray[np.uint8], shape: tuple[int, int],
                     cfg: PatternConfig) -> NDArray[np.uint8]:
    """T of eq. 4.4 per pixel for threshold=local: a fraction of the local background."""
    return _resized(_threshold_small(bg, cfg), shape)


def _threshold_small(bg: NDArray[np.uint8], cfg: PatternConfig) -> NDArray[np.uint8]:
    """T of eq. 4.4 at the background's own (reduced) size."""
    thr = np.clip(np.ceil(np.float32(cfg.local_ratio) * bg.astype(np.float32)), 0, 255)
    return thr.astype(np.uint8)


def _resized(img: NDArray[np.uint8], shape: tuple[int, int]) -> NDArray[np.uint8]:
    """`img` at size `shape` (bilinear), or itself if it has that size."""
    h, w = shape
    return img if img.shape == (h, w) else cv2.resize(img, (w, h),
                                                       interpolation=cv2.INTER_LINEAR)


def _quantile(x: NDArray, p: float) -> float:
    """The p-quantile of a sample (nearest rank; faster than np.percentile)."""
    k = min(len(x) - 1, max(0, int(round(p * (len(x) - 1)))))
    return float(np.partition(x, k)[k])


def _ncc(x: NDArray, y: NDArray) -> float:
    """Eq. 4.7: normalised cross-correlation of two equal-length samples."""
    if len(x) < 4:
        return 0.0
    xd = x - x.mean()
    yd = y - y.mean()
    den = math.sqrt(float(xd @ xd) * float(yd @ yd))
    return float(xd @ yd) / den if den > 0 else 0.0


class _Region:
    """A candidate region: centre, second-moment covariance and bbox in image pixels."""

    __slots__ = ("center", "cov", "bbox", "shape_cost")

    def __init__(self, center, cov, bbox, shape_cost):
        self.center, self.cov, self.bbox, self.shape_cost = center, cov, bbox, shape_cost


def _level_mask(img: NDArray[np.uint8], thr: NDArray[np.uint8] | None, cfg: PatternConfig,
                f_line: float, hi: float, erase: str,
                eroded: dict[int, NDArray[np.uint8]] | None = None
                ) -> tuple[NDArray[np.uint8], int]:
    """The dark mask of one pyramid level with the lines erased (`thr`: the threshold
    image for threshold=local, else None); and the filter size. `eroded`: a cache of the
    level's erosions by filter size, shared by its two filters (an opening is the
    erosion dilated)."""
    k = int(math.ceil(f_line * hi)) + 1 if f_line > 0 else 1
    k |= 1
    if cfg.presmooth_px > 0:  # sensor noise would otherwise speckle the mask
        img = cv2.GaussianBlur(img, (0, 0), cfg.presmooth_px)
    if k > 1:
        kernel = np.ones((k, k), np.uint8)
        ero = eroded.get(k) if eroded is not None else None
        if ero is None:
            ero = cv2.erode(img, kernel)
            if eroded is not None:
                eroded[k] = ero
        img = ero if erase == "erode" else cv2.dilate(ero, kernel)
    if thr is not None:
        mask = _below(img, thr)
    else:
        mask = dark_mask(img, cfg)
    if f_line > 0:
        # blur widens the lines beyond the filter: close what is left of them
        kc = cfg.small_closing_px if erase == "erode" else 3
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((kc, kc), np.uint8))
    return mask, k


def _eig2(cov: NDArray) -> tuple[float, float]:
    """The eigenvalues (smaller, larger) of a symmetric 2 x 2 matrix, closed form."""
    half_tr = 0.5 * (cov[0, 0] + cov[1, 1])
    root = math.hypot(0.5 * (cov[0, 0] - cov[1, 1]), cov[0, 1])
    return half_tr - root, half_tr + root


def _level_regions(img: NDArray[np.uint8], thr: NDArray[np.uint8] | None, scale: int,
                   cfg: PatternConfig, f_line: float, lo: float, hi: float,
                   erase: str = "open", accept_hi: float | None = None,
                   eroded: dict[int, NDArray[np.uint8]] | None = None) -> list[_Region]:
    """Particle analysis at one pyramid level (`scale` full-res px per px), for discs of
    `lo`..`hi` px at this level (regions up to `accept_hi`, if given, are kept too). A
    grey-level erosion (minimum filter) a little wider than the lines first erases them,
    so the disc is one dark region rather than sectors (a small disc's lines are blurred
    over most of it: only the minimum keeps it dark).
    The region grows by half the filter; the verification refines it from the grey levels."""
    mask, k = _level_mask(img, thr, cfg, f_line, hi, erase, eroded)
    hi = max(hi, accept_hi or hi)
    out = _mask_regions(mask, scale, cfg, f_line, lo, hi, (k - 1) if erase == "erode" else 0,
                        0)
    if cfg.split_px > 0 and erase == "open" and scale >= 2:  # (small discs: their own path)
        # a disc touching something dark (grass under the horizon, a dark square next to
        # it) is one region with it; a binary erosion cuts the thin join (the region is
        # then grown back by the erosion)
        e = cfg.split_px
        eroded = cv2.erode(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                                           (2 * e + 1, 2 * e + 1)))
        out += _mask_regions(eroded, scale, cfg, f_line, lo, hi,
                             (k - 1) if erase == "erode" else 0, e)
    return out


def _components(mask: NDArray[np.uint8], filled: bool
                ) -> tuple[NDArray, Callable[[int], NDArray[np.uint8]]]:
    """The 8-connected regions of a mask: their bounding boxes and pixel counts (K, 5:
    x, y, w, h, area) and a function giving region i's pixels (its box, 0/1), with its
    holes filled if `filled`. Filled regions come from the outer contours, which on a
    level's sparse mask is several times faster than labelling every pixel; their areas
    are counted only when asked for (`_Lazy.area`)."""
    if not filled:
        n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
            mask, 8, cv2.CV_32S, cv2.CCL_BBDT)

        def pixels(i: int) -> NDArray[np.uint8]:
            x, y, w, h = (int(v) for v in stats[i + 1, :4])
            return (labels[y:y + h, x:x + w] == i + 1).astype(np.uint8)
        return stats[1:].astype(np.float64), pixels
    # two-level hierarchy: every region's outer contour (a region inside another's hole
    # too) at the top level, holes below
    found, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    top = np.nonzero(hierarchy[0][:, 3] < 0)[0] if hierarchy is not None else []
    contours = [found[i] for i in top]
    rects = _bounding_rects(contours)
    cache: dict[int, NDArray[np.uint8]] = {}

    def pixels(i: int) -> NDArray[np.uint8]:
        if i not in cache:
            x, y, w, h = (int(v) for v in rects[i])
            canvas = np.zeros((h, w), np.uint8)
            cv2.drawContours(canvas, contours, i, 1, cv2.FILLED, offset=(-x, -y))
            cache[i] = canvas
        return cache[i]

    def area(i: int) -> float:
        """Region i's own pixels: the mask's inside its outline, less the regions (with
        their holes) that lie in its holes."""
        x, y, w, h = (int(v) for v in rects[i])
        own = cv2.bitwise_and(pixels(i), mask[y:y + h, x:x + w])
        r = rects
        inner = np.nonzero((r[:, 0] >= x) & (r[:, 1] >= y) & (r[:, 0] + r[:, 2] <= x + w)
                           & (r[:, 1] + r[:, 3] <= y + h))[0]
        for j in inner:
            xj, yj = int(r[j, 0]), int(r[j, 1])
            px, py = contours[j][0, 0]
            if j != i and pixels(i)[py - y, px - x]:
                sub = own[yj - y:yj - y + int(r[j, 3]), xj - x:xj - x + int(r[j, 2])]
                sub &= 1 - pixels(int(j))
        return float(cv2.countNonZero(own))
    return np.column_stack((rects, np.zeros(len(rects)))), _Lazy(pixels, area)


def _bounding_rects(contours: list[NDArray]) -> NDArray:
    """cv2.boundingRect of each contour (K, 4: x, y, w, h), all at once."""
    if not contours:
        return np.zeros((0, 4))
    pts = np.concatenate(contours).reshape(-1, 2)
    starts = np.cumsum([0] + [len(c) for c in contours[:-1]])
    lo = np.minimum.reduceat(pts, starts, axis=0)
    hi = np.maximum.reduceat(pts, starts, axis=0)
    return np.column_stack((lo, hi - lo + 1)).astype(np.float64)


class _Lazy:
    """A region's pixels by index (callable), with `area(i)` its pixel count."""

    def __init__(self, pixels: Callable[[int], NDArray[np.uint8]],
                 area: Callable[[int], float]) -> None:
        self.pixels, self.area = pixels, area

    def __call__(self, i: int) -> NDArray[np.uint8]:
        return self.pixels(i)


def _mask_regions(mask: NDArray[np.uint8], scale: int, cfg: PatternConfig, f_line: float,
                  lo: float, hi: float, grown_px: int, eroded_px: int) -> list[_Region]:
    """Connected regions of a level's dark mask that may be discs of `lo`..`hi` px; the
    mask's regions are `grown_px` wider (a minimum filter) or `eroded_px` a side smaller
    (a binary erosion) than the dark pixels. With lines (`f_line` > 0) the regions' holes
    are filled: the lines' crossing can survive the filter as a bright hole."""
    st, pixels = _components(mask, f_line > 0)
    out: list[_Region] = []
    if len(st) == 0:
        return out
    bw, bh = st[:, 2], st[:, 3]
    size = np.maximum(bw, bh) - grown_px + 2 * eroded_px
    ar = bw / bh  # eq. 4.6
    keep = ((size >= lo) & (size <= hi) & (ar >= cfg.aspect_ratio_min)
            & (ar <= cfg.aspect_ratio_max) & (bw >= 3) & (bh >= 3))
    if isinstance(pixels, _Lazy):  # (the pixel counts only where needed)
        for i in np.nonzero(keep)[0]:
            st[i, 4] = pixels.area(int(i))
    fill = st[:, 4] / (bw * bh)
    keep &= (fill >= cfg.bbox_fill_min) & (fill <= cfg.bbox_fill_max)
    s = float(scale)
    for i in np.nonzero(keep)[0]:
        x, y, bwi, bhi = (int(v) for v in st[i, :4])
        sub = pixels(int(i))
        mo = cv2.moments(sub, binaryImage=True)
        m00 = mo["m00"]
        if m00 <= 0:
            continue
        cov = np.array([[mo["mu20"], mo["mu11"]], [mo["mu11"], mo["mu02"]]]) / m00
        lam0, lam1 = _eig2(cov)
        if lam0 <= 0:
            continue
        a, b = 2.0 * math.sqrt(lam1), 2.0 * math.sqrt(lam0)
        ell_fill = m00 / (math.pi * a * b)
        if not 0.75 <= ell_fill <= 1.12:
            continue
        if eroded_px:  # grow each semi-axis back by the erosion: a = 2 sqrt(lambda)
            f0, f1 = ((math.sqrt(v) + 0.5 * eroded_px) ** 2 for v in (lam0, lam1))
            # the same eigenvectors, eigenvalues f: f(C) = alpha I + beta C for a 2 x 2 C
            beta = (f1 - f0) / (lam1 - lam0) if lam1 - lam0 > 1e-12 * lam1 else 0.0
            cov = (f0 - beta * lam0) * np.eye(2) + beta * cov
            a, b = 2.0 * math.sqrt(f1), 2.0 * math.sqrt(f0)
        if b / a < cfg.min_axis_ratio * 0.8:
            continue
        # pixel (x, y) of a reduced image covers full-res pixels s*x .. s*x + s - 1
        cx = (x + mo["m10"] / m00 + 0.5) * s - 0.5
        cy = (y + mo["m01"] / m00 + 0.5) * s - 0.5
        out.append(_Region(np.array([cx, cy]), cov * s * s,
                           (x * s, y * s, (x + bwi) * s, (y + bhi) * s), abs(ell_fill - 1.0)))
    return out


def _regions(gray: NDArray[np.uint8], cfg: PatternConfig, f_line: float, d_min: float,
             d_max: float, full_width_px: int | None = None) -> list[_Region]:
    """Candidate regions over an image pyramid: level L (2**L px per px) looks for discs
    of _LEVEL_D_LO.._LEVEL_D_HI px there, so every level costs the same per pixel."""
    local = cfg.threshold == "local"
    h, w = gray.shape
    s_bg = max(1, int(round((full_width_px or w) / 160.0)))
    small = cv2.resize(gray, (max(1, w // s_bg), max(1, h // s_bg)),
                       interpolation=cv2.INTER_AREA) if local else None
    bg_cache: dict[int, NDArray[np.uint8]] = {}
    out: list[_Region] = []
    img = gray
    scale = 1
    while True:
        lo = (d_min if scale == 1 else _LEVEL_D_LO * scale) / scale
        hi = _LEVEL_D_HI
        if lo * scale > d_max or min(img.shape) < 8:
            break
        if hi * scale >= d_min:
            # small discs (full resolution): their blurred lines need the minimum filter;
            # larger ones keep their shape better with an opening
            lo_l, hi_l = max(lo, d_min / scale), min(hi, d_max / scale)
            # the background over a window fitted to this level's largest disc
            thr = None
            if local:
                win_key = min(cfg.local_window_frac * (full_width_px or w), 3.0 * hi_l * scale)
                win_key = int(win_key / s_bg) | 1
                if win_key not in bg_cache:  # the same window for all the larger levels
                    bg_cache[win_key] = _threshold_small(
                        background(gray, cfg, full_width_px, hi_l * scale, small), cfg)
                thr = _resized(bg_cache[win_key], img.shape)
            if hi_l >= lo_l:
                eroded: dict[int, NDArray[np.uint8]] = {}
                for erase in (("erode", "open") if scale == 1 and f_line > 0 else ("open",)):
                    out += _level_regions(img, thr, scale, cfg, f_line, lo_l, hi_l, erase,
                                          min(_LEVEL_ACCEPT_HI, d_max / scale), eroded)
        img = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
        scale *= 2
    return out


def _dedupe(regions: list[_Region]) -> list[_Region]:
    """The regions without repeats (the same place and size), best shape first."""
    regions = sorted(regions, key=lambda r: r.shape_cost)
    if not regions:
        return []
    covs = np.array([r.cov for r in regions])
    tr = covs[:, 0, 0] + covs[:, 1, 1]
    det = covs[:, 0, 0] * covs[:, 1, 1] - covs[:, 0, 1] ** 2
    lam_min = 0.5 * tr - np.sqrt(np.maximum(0.25 * tr * tr - det, 0.0))
    rad = 2.0 * np.sqrt(np.maximum(lam_min, 1e-9))
    log_tr = np.log(np.maximum(tr, 1e-12))
    ctr = np.array([r.center for r in regions])
    # same[i, k]: region k repeats region i (all pairs at once; the greedy pass below then
    # only looks the kept ones up)
    diff = ctr[None, :, :] - ctr[:, None, :]
    same = (np.hypot(diff[..., 0], diff[..., 1]) <= 0.3 * rad[:, None]) \
        & (np.abs(log_tr[:, None] - log_tr[None, :]) <= 0.5)
    kept = np.zeros(len(regions), dtype=bool)
    for i in range(len(regions)):
        kept[i] = not same[i, kept].any()
    return [r for r, k in zip(regions, kept, strict=True) if k]


def _ellipse_frame(cov: NDArray) -> tuple[NDArray, float, float, float] | None:
    """E mapping the unit circle (q) onto the ellipse of a filled region's covariance
    (p = E q), with the full axes and the major axis angle."""
    lam, vec = np.linalg.eigh(cov)
    if lam[0] <= 0:
        return None
    a, b = 2.0 * math.sqrt(lam[1]), 2.0 * math.sqrt(lam[0])
    e = np.column_stack((vec[:, 1] * a, vec[:, 0] * b))
    angle = math.degrees(math.atan2(vec[1, 1], vec[0, 1])) % 180.0
    return e, 2.0 * a, 2.0 * b, angle


def _bar_profile(dist: NDArray, half_width: float, sigma: float) -> NDArray:
    """A bar of half-width `half_width` blurred by a Gaussian of `sigma` (both px)."""
    k = 1.0 / (math.sqrt(2.0) * sigma)
    return 0.5 * (erf((half_width - dist) * k) + erf((half_width + dist) * k))


def _bar_slope(dist: NDArray, half_width: float, sigma: float) -> NDArray:
    """d _bar_profile / d dist (per px)."""
    k = 1.0 / (math.sqrt(2.0) * sigma)
    c = k / math.sqrt(math.pi)
    return c * (np.exp(-((half_width + dist) * k) ** 2) - np.exp(-((half_width - dist) * k) ** 2))


def _lines_model(pts: NDArray, c: NDArray, thetas: NDArray, half_widths: NDArray,
                 sigma: float) -> NDArray:
    """The lines' brightness (0..1) at `pts`: blurred bars through `c` at `thetas`."""
    miss = np.ones(len(pts))
    d = pts - c
    for th, hw in zip(thetas, half_widths, strict=True):
        dist = -math.sin(th) * d[:, 0] + math.cos(th) * d[:, 1]
        miss *= 1.0 - _bar_profile(dist, hw, sigma)
    return 1.0 - miss


def _lines_model_jac(pts: NDArray, c: NDArray, thetas: NDArray, half_widths: NDArray,
                     sigma: float) -> tuple[NDArray, NDArray]:
    """`_lines_model` and its analytic Jacobian (N, 2 + n_lines) in (cx, cy, thetas):
    m = 1 - prod_k (1 - b_k), dm/db_k = prod_(j != k) (1 - b_j)."""
    d = pts - c
    n = len(thetas)
    miss_k, slopes, axial = [], [], []
    k = 1.0 / (math.sqrt(2.0) * sigma)
    c_slope = k / math.sqrt(math.pi)
    for th, hw in zip(thetas, half_widths, strict=True):
        s, co = math.sin(th), math.cos(th)
        dist = -s * d[:, 0] + co * d[:, 1]
        # _bar_profile and _bar_slope from the same two arguments (computed once)
        lo, hi = (hw - dist) * k, (hw + dist) * k
        miss_k.append(1.0 - 0.5 * (erf(lo) + erf(hi)))
        slopes.append(c_slope * (np.exp(-hi ** 2) - np.exp(-lo ** 2)))
        axial.append(co * d[:, 0] + s * d[:, 1])  # -d dist / d theta
    miss = miss_k[0].copy()
    for mk in miss_k[1:]:
        miss *= mk
    jac = np.zeros((len(pts), 2 + n))
    for i, th in enumerate(thetas):
        others = np.ones(len(pts))
        for j in range(n):
            if j != i:
                others *= miss_k[j]
        dm_ddist = others * slopes[i]
        jac[:, 0] += dm_ddist * math.sin(th)   # d dist / d cx = sin(theta)
        jac[:, 1] -= dm_ddist * math.cos(th)   # d dist / d cy = -cos(theta)
        jac[:, 2 + i] = -dm_ddist * axial[i]
    return 1.0 - miss, jac


def _fit_lines(pts: NDArray, g: NDArray, c0: NDArray, thetas0: NDArray, half_widths: NDArray,
               sigma: float, iterations: int) -> tuple[NDArray, NDArray, float]:
    """Least-squares fit of the crossing point and line angles to the grey levels:
    g ~ alpha + beta * lines(c, thetas), Levenberg-Marquardt with alpha and beta
    projected out in closed form and the model's analytic Jacobian (Kaufman's variable
    projection: J = -beta dm/dp, whose gradient J^T r is the exact one, as m_c^T r = 0),
    each trial point's model and Jacobian from one evaluation. Returns (centre, angles,
    beta)."""
    x = np.concatenate((c0, thetas0))
    g_c = g - float(g.mean())

    def evaluate(p: NDArray) -> tuple[NDArray, float, NDArray]:
        # the grey levels' best affine map of the model (alpha + beta * model), closed
        # form: (residual, beta, d model / d p centred)
        m, dm = _lines_model_jac(pts, p[:2], p[2:], half_widths, sigma)
        m_c = m - m.mean()
        den = float(m_c @ m_c)
        beta = float(m_c @ g_c) / den if den > 0 else 0.0
        return g_c - beta * m_c, beta, dm - dm.mean(axis=0)

    r, beta, dm_c = evaluate(x)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(iterations):
        jac = -beta * dm_c
        jtj = jac.T @ jac
        grad = jac.T @ r
        improved = False
        for _ in range(4):
            try:
                delta = -np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), grad)
            except np.linalg.LinAlgError:
                break
            xn = x + delta
            rn, bn, dmn = evaluate(xn)
            cn = float(rn @ rn)
            if cn < cost:
                x, r, cost, beta, dm_c = xn, rn, cn, bn, dmn
                lam = max(lam / 3.0, 1e-6)
                improved = True
                break
            lam *= 10.0
        if not improved or (np.all(np.abs(delta[:2]) < 1e-3) and np.all(np.abs(delta[2:]) < 1e-4)):
            break
    return x[:2], x[2:], beta


def _line_template(pix: NDArray, ctr: NDArray, e_mat: NDArray, q: NDArray, rq: NDArray,
                   g: NDArray, spec: TargetSpec, sigma: float, fast: bool = False
                   ) -> tuple[NDArray, NDArray, NDArray]:
    """The lines seen through the ellipse p = ctr + E q: their image angles and half-widths
    and the model image. The pattern's turn comes from the 2n-th angular harmonic of the
    brightness (n lines, equally spaced, look the same every 180/n degrees). `fast`: a
    linear ramp for the blurred edge instead of erf (for a first look)."""
    n_lines = spec.line_count
    harm = 2 * n_lines
    sel = (rq < 0.85) & (rq > 0.2)
    zw = g[sel] - g[sel].mean()
    ang = harm * np.arctan2(q[sel, 1], q[sel, 0])
    beta0 = math.atan2(float(zw @ np.sin(ang)), float(zw @ np.cos(ang))) / harm
    hw_q = 0.5 * spec.line_width_m / spec.radius_m
    e_inv_t = np.linalg.inv(e_mat).T
    thetas, half_widths = [], []
    for k in range(n_lines):
        b = beta0 + k * math.pi / n_lines
        d_img = e_mat @ np.array([math.cos(b), math.sin(b)])
        thetas.append(math.atan2(d_img[1], d_img[0]))
        gvec = e_inv_t @ np.array([-math.sin(b), math.cos(b)])
        half_widths.append(hw_q / float(np.linalg.norm(gvec)))
    thetas_a, hw_a = np.array(thetas), np.array(half_widths)
    return thetas_a, hw_a, _lines_within(pix, rq, spec.line_reach, ctr, thetas_a, hw_a,
                                         sigma, fast)


def _lines_within(pix: NDArray, rq: NDArray, reach_q: float, ctr: NDArray, thetas: NDArray,
                  half_widths: NDArray, sigma: float, fast: bool = False) -> NDArray:
    """The lines' model at `pix`, evaluated only within `reach_q` of the ellipse (where the
    lines end; 0 beyond). `fast`: a linear ramp for the blurred edge instead of erf."""
    inside = rq <= reach_q
    lines = np.zeros(len(pix))
    if fast:
        d = pix[inside] - ctr
        part = np.zeros(len(d))
        for th, hw in zip(thetas, half_widths, strict=True):
            dist = np.abs(-math.sin(th) * d[:, 0] + math.cos(th) * d[:, 1])
            part = np.maximum(part, np.clip((hw - dist) / (_RAMP_PER_SIGMA * sigma) + 0.5,
                                            0.0, 1.0))
        lines[inside] = part
    else:
        lines[inside] = _lines_model(pix[inside], ctr, thetas, half_widths, sigma)
    return lines


# ------------------------------------------------------------- shared verification parts
# Radii below are in units of the disc's ellipse: q, the unit circle seen through E
# (p = centre + E q), so 1 is the rim whatever the obliquity.
_RAMP_PER_SIGMA = 2.5   # a Gaussian-blurred edge's ramp (~10-90 %) is ~2.5 sigma wide
_N_SECTORS = 8          # background sectors about the disc (sky above, ground below differ)
_CORE_Q = 0.85          # the disc's inside, clear of the rim's blur
_LEVEL_RING_Q = (1.25, 1.6)   # the ring outside the disc that gives the background level
_SECTOR_RING_Q = (1.2, 1.6)   # the ring whose sectors give the rim model's background
_RIM_BAND_Q = (0.6, 1.4)      # the band about the rim correlated against the outline
_REACH_Q = 1.65         # the verification window's half-width, radii (+ _REACH_PAD_PX)
_REACH_PAD_PX = 2.0
_BG_QUANTILE = 0.3      # the ring's level: its darker side (ground, not sky)
_DISC_QUANTILE = 0.25   # the disc's level
_LINE_QUANTILE = 0.97   # the lines' level
_MIN_LINE_CONTRAST = 0.3  # lines minus disc, at least this fraction of the disc's contrast
_MIN_LEVEL_PX = 8       # pixels needed in the ring and in the core to take their levels
_FIRST_LOOK_NCC_SLACK = 0.4  # the first look may score this far below ncc_cross_min
_PRE_FIT_NCC_SLACK = 0.25    # ... and the template before the line fit this far
_LINE_BAND_SIGMAS, _LINE_BAND_PAD_PX = 3.0, 2.0  # the line fit's pixels: the lines' bands
# widened by this many blur sigmas + px
_MIN_LINE_FIT_PX = 12   # fewer pixels near the lines: fit on the whole core
_MAX_CENTRE_SHIFT = 0.35  # the fitted crossing within this fraction of the minor semi-axis
_OFF_LINES = 0.05       # a pixel is off the lines below this much of the lines' model
_SMALL_RIM_SEMI_PX = 12.0  # semi-axes under this: the rim model over three sizes (the
# moments are a pixel or so off) and ncc_rim_min, else ncc_rim_min_large
_RIM_MODEL_SIZES = (0.92, 1.0, 1.08)
_EXTENSION_MIN_SEMI_PX = 6.0  # the line-end test from this minor semi-axis (too few pixels
# past a smaller disc's rim)
_EXTENSION_MIN_SCALE_DN = 5.0  # a contrast under this makes the line-end test void


def _note(trace: list[str] | None, why: str) -> None:
    """Record why a candidate failed (or how it passed) when tracing; returns None so a
    check can `return _note(trace, why)`."""
    if trace is not None:
        trace.append(why)


@dataclass(frozen=True)
class _Blur:
    """The template's blur: the ramp width of an edge and the Gaussian sigma, px."""

    ramp_px: float
    sigma_px: float


def _blur(cfg: PatternConfig) -> _Blur:
    """The template's edge blur from `template_blur_px` (a 1 px pixel footprint added)."""
    ramp = math.sqrt(1.0 + (_RAMP_PER_SIGMA * cfg.template_blur_px) ** 2)
    return _Blur(ramp, ramp / _RAMP_PER_SIGMA)


@dataclass(frozen=True)
class _Window:
    """The pixels of a square window of an image: coordinates (N, 2) and grey levels."""

    x0: int
    y0: int
    x1: int
    y1: int
    pix: NDArray
    g: NDArray


def _window(gray: NDArray[np.uint8], center: NDArray, reach_px: float, min_side_px: int
            ) -> _Window | None:
    """The window of half-width `reach_px` about `center`, cut by the image; None if
    narrower than `min_side_px`."""
    h, w = gray.shape
    x0, x1 = max(0, int(center[0] - reach_px)), min(w, int(center[0] + reach_px) + 2)
    y0, y1 = max(0, int(center[1] - reach_px)), min(h, int(center[1] + reach_px) + 2)
    if x1 - x0 < min_side_px or y1 - y0 < min_side_px:
        return None
    # (x, y) of each pixel, row by row: filled by broadcasting (np.mgrid and a column
    # stack cost ~25x as much)
    pix = np.empty((y1 - y0, x1 - x0, 2))
    pix[:, :, 0] = np.arange(x0, x1)
    pix[:, :, 1] = np.arange(y0, y1)[:, None]
    return _Window(x0, y0, x1, y1, pix.reshape(-1, 2),
                   gray[y0:y1, x0:x1].ravel().astype(np.float64))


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
    sectors, from one sort by sector and value (the same medians: the middle value, or
    the mean of the two)."""
    levels = np.full(_N_SECTORS, default)
    ordered = ring_values[np.lexsort((ring_values, ring_sector))]
    counts = np.bincount(ring_sector, minlength=_N_SECTORS)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    for k in range(_N_SECTORS):
        n = int(counts[k])
        if n >= min_count:
            lo, hi = ordered[starts[k] + (n - 1) // 2], ordered[starts[k] + n // 2]
            levels[k] = lo if n % 2 else float(np.mean([lo, hi]))
    return levels


def _line_spacing_error_deg(e_mat: NDArray, thetas: NDArray, line_count: int) -> float:
    """How far (deg, worst gap) the lines' angles, seen through the ellipse (undoing the
    foreshortening), are from equally spaced as on the target."""
    e_inv = np.linalg.inv(e_mat)
    ang = np.sort([math.atan2(*(e_inv @ [math.cos(t), math.sin(t)])[::-1]) % math.pi
                   for t in thetas])
    gaps = np.diff(np.concatenate((ang, [ang[0] + math.pi])))
    return math.degrees(float(np.max(np.abs(gaps - math.pi / line_count))))


def _bbox_inside(ctr: NDArray, e_mat: NDArray, shape: tuple[int, int]
                 ) -> tuple[float, float, float, float] | None:
    """The ellipse's bounding box, or None if it is not wholly inside the image (cut by
    the edge its outline and size cannot be checked, and an edge row can mimic one)."""
    h, w = shape
    ext = np.sqrt(np.sum(e_mat ** 2, axis=1))  # half extent of the ellipse along x, y
    bbox = (float(ctr[0] - ext[0]), float(ctr[1] - ext[1]),
            float(ctr[0] + ext[0]), float(ctr[1] + ext[1]))
    if bbox[0] < -0.5 or bbox[1] < -0.5 or bbox[2] > w - 0.5 or bbox[3] > h - 0.5:
        return None
    return bbox


def _q_coords(pix: NDArray, center: NDArray, e_mat: NDArray) -> tuple[NDArray, NDArray]:
    """The pixels in the ellipse's frame (q) and their radius |q|."""
    (a, b), (c, d) = e_mat
    det = a * d - b * c
    dx, dy = pix[:, 0] - center[0], pix[:, 1] - center[1]
    q0 = (d * dx - b * dy) / det  # (the 2 x 2 inverse, column by column: faster than a
    q1 = (a * dy - c * dx) / det  # matrix product of an (N, 2) array here)
    return np.column_stack((q0, q1)), np.sqrt(q0 * q0 + q1 * q1)


# ------------------------------------------------------------ stage: rim fit (large discs)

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


@dataclass(frozen=True)
class _Levels:
    """Grey levels (DN) about a candidate: background ring, disc, lines."""

    background_dn: float
    disc_dn: float
    lines_dn: float

    @property
    def contrast_dn(self) -> float:
        return self.background_dn - self.disc_dn


def _rim_ellipse(patch: NDArray[np.float32], x0: int, y0: int, ctr: NDArray, e_mat: NDArray,
                 level: float, n_rays: int = 72) -> RimFit | None:
    """The rim as an ellipse through the points where rays from `ctr` (spread through the
    current ellipse `e_mat`) first cross `level` going out of the dark disc; rays that
    start bright (on a line) or never cross are dropped, and points far from the fitted
    ellipse are rejected twice (grass or clutter touching the disc)."""
    t = np.linspace(0.0, 2.0 * math.pi, n_rays, endpoint=False)
    dirs = (e_mat @ np.vstack((np.cos(t), np.sin(t)))).T  # px per unit of q along each ray
    s = np.arange(0.55, 1.6, 0.03)  # along each ray, in units of the current radius
    px = ctr[0] + dirs[:, 0:1] * s[None, :] - x0
    py = ctr[1] + dirs[:, 1:2] * s[None, :] - y0
    prof = cv2.remap(patch, px.astype(np.float32), py.astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    dark = prof < level
    bright = ~dark
    j = np.argmax(bright, axis=1)  # the first sample past the rim on each ray
    # keep rays that start dark (not on a line nor off the disc) and do cross the level
    ok = dark[:, :4].all(axis=1) & bright[np.arange(n_rays), j]
    if ok.sum() < 8:
        return None
    rows = np.nonzero(ok)[0]
    j = j[rows]
    a, b = prof[rows, j - 1].astype(np.float64), prof[rows, j].astype(np.float64)
    f = np.where(b != a, (level - a) / np.where(b != a, b - a, 1.0), 0.5)
    sj = s[j - 1] + f * (s[j] - s[j - 1])
    p = ctr + dirs[rows] * sj[:, None]
    keep = np.ones(len(p), dtype=bool)
    for _ in range(3):
        if keep.sum() < 6:
            return None
        (ecx, ecy), (w_ax, h_ax), ang = cv2.fitEllipse(p[keep].astype(np.float32))
        if not (w_ax > 0 and h_ax > 0):
            return None
        c = np.array([ecx, ecy])
        th = math.radians(ang)
        rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        e_new = rot @ np.diag([w_ax / 2.0, h_ax / 2.0])
        q = (p - c) @ np.linalg.inv(e_new).T
        resid = np.hypot(q[:, 0], q[:, 1]) - 1.0
        tol = max(0.06, 1.0 / (0.5 * min(w_ax, h_ax)))  # ~1 px
        new_keep = np.abs(resid) < tol
        if new_keep.sum() == keep.sum() and np.all(new_keep == keep):
            break
        keep = new_keep
    # a square's outline swells on its diagonals (corners ~41 % further than the sides):
    # the 4th angular harmonic of the rim's radius about the fitted ellipse, all rim points
    # but gross outliers (a disc's is noise; the inlier count alone misses a blurred small
    # square, whose corners are under a pixel off a circle)
    near = np.abs(resid) < 0.35
    if near.sum() >= 8:
        phi = np.arctan2(q[near, 1], q[near, 0])
        r_n = resid[near] - resid[near].mean()
        squareness = 2.0 * abs(complex(np.mean(r_n * np.exp(-4j * phi))))
    else:
        squareness = 0.0
    c, e_new, major, minor, angle = _ellipse_frame_axes(c, w_ax, h_ax, ang)
    return RimFit(c, e_new, major, minor, angle, float(keep.mean()), float(squareness))


def _ellipse_frame_axes(c: NDArray, w_ax: float, h_ax: float, ang_deg: float
                        ) -> tuple[NDArray, NDArray, float, float, float]:
    """(centre, E, major, minor, major-axis angle) from cv2.fitEllipse's output."""
    th = math.radians(ang_deg)
    u = np.array([math.cos(th), math.sin(th)])
    v = np.array([-math.sin(th), math.cos(th)])
    if w_ax >= h_ax:
        e = np.column_stack((u * w_ax / 2.0, v * h_ax / 2.0))
        return c, e, float(w_ax), float(h_ax), ang_deg % 180.0
    e = np.column_stack((v * h_ax / 2.0, u * w_ax / 2.0))
    return c, e, float(h_ax), float(w_ax), (ang_deg + 90.0) % 180.0


def _lines_band(pix: NDArray, c: NDArray, thetas: NDArray, half_widths: NDArray) -> NDArray:
    """1 on the (unbounded) lines' axes bands, else 0."""
    out = np.zeros(len(pix))
    d = pix - c
    for th, hw in zip(thetas, half_widths, strict=True):
        dist = np.abs(-math.sin(th) * d[:, 0] + math.cos(th) * d[:, 1])
        out = np.maximum(out, (dist <= max(1.0, hw)).astype(float))
    return out


def _line_extension(pix: NDArray, g: NDArray, ctr: NDArray, center: NDArray, rq: NDArray,
                    thetas: NDArray, half_widths: NDArray) -> float | None:
    """Median over the lines' arms of (mean grey on the arm's continuation just past the
    rim) - (mean grey beside it at the same distance), DN; None if too few pixels."""
    outside = rq > 1.0  # (the band lies past the rim: the rest need not be looked at)
    px, py, g, rq = pix[outside, 0], pix[outside, 1], g[outside], rq[outside]
    r_all = np.hypot(px - ctr[0], py - ctr[1]) / rq
    out_px = (rq - 1.0) * r_all
    band = (out_px >= 2.0) & (out_px <= np.maximum(4.0, 0.35 * r_all))
    dx, dy = px[band] - center[0], py[band] - center[1]
    gb = g[band]
    diffs = []
    for th, hw in zip(thetas, half_widths, strict=True):
        along = math.cos(th) * dx + math.sin(th) * dy
        across = np.abs(-math.sin(th) * dx + math.cos(th) * dy)
        on = across <= max(1.0, hw)
        side = (across > max(1.0, hw) + 1.5) & (across <= max(1.0, hw) + 1.5 + max(3.0, 2 * hw))
        for sign in (1.0, -1.0):
            arm = (sign * along) > 0
            on_arm, side_arm = on & arm, side & arm
            if np.count_nonzero(on_arm) >= 2 and np.count_nonzero(side_arm) >= 4:
                diffs.append(float(gb[on_arm].mean() - gb[side_arm].mean()))
    return float(np.median(diffs)) if len(diffs) >= 2 else None


# --------------------------------------------------- verification of a region, by stages

# The first look samples each candidate's disc on a polar grid in the ellipse's frame
# (rings of equal area, so the samples weigh the disc as its pixels do) with one remap
# for all candidates at once: far cheaper than the verification's pixel windows.
_FIRST_LOOK_RINGS = 6     # rings over the core (q < _CORE_Q), of equal area
_FIRST_LOOK_ANGLES = 32   # samples per ring
_FIRST_LOOK_HARM_MIN_Q = 0.2  # the pattern's turn from the rings beyond this radius


def _first_look_grid() -> tuple[NDArray, NDArray]:
    """The first look's sample points q (S, 2) in the unit disc's frame and their angle."""
    r = _CORE_Q * np.sqrt((np.arange(_FIRST_LOOK_RINGS) + 0.5) / _FIRST_LOOK_RINGS)
    t = np.linspace(0.0, 2.0 * math.pi, _FIRST_LOOK_ANGLES, endpoint=False)
    rr, tt = np.meshgrid(r, t, indexing="ij")
    return np.column_stack(((rr * np.cos(tt)).ravel(), (rr * np.sin(tt)).ravel())), tt.ravel()


_FIRST_LOOK_Q, _FIRST_LOOK_T = _first_look_grid()  # (constants: made once)
_FIRST_LOOK_R = np.hypot(_FIRST_LOOK_Q[:, 0], _FIRST_LOOK_Q[:, 1])
_FIRST_LOOK_HARM_SEL = _FIRST_LOOK_R > _FIRST_LOOK_HARM_MIN_Q
for _a in (_FIRST_LOOK_Q, _FIRST_LOOK_T, _FIRST_LOOK_R, _FIRST_LOOK_HARM_SEL):
    _a.setflags(write=False)


def _first_looks(gray: NDArray[np.uint8], centers: NDArray, e_mats: NDArray,
                 spec: TargetSpec, blur: _Blur) -> NDArray:
    """Stage 0 (cheap, all candidates at once): eq. 4.7 of each candidate's disc (centres
    (K, 2), ellipses E (K, 2, 2), p = c + E q) against the lines' template turned by the
    2n-th angular harmonic, with a linear ramp for the lines' edges. (K,) correlations."""
    q, t = _FIRST_LOOK_Q, _FIRST_LOOK_T
    # image offsets of the samples, x and y (K, S) each (two products, not an einsum)
    dx = e_mats[:, 0, 0:1] * q[None, :, 0] + e_mats[:, 0, 1:2] * q[None, :, 1]
    dy = e_mats[:, 1, 0:1] * q[None, :, 0] + e_mats[:, 1, 1:2] * q[None, :, 1]
    g = cv2.remap(gray, (centers[:, 0:1] + dx).astype(np.float32),
                  (centers[:, 1:2] + dy).astype(np.float32),
                  cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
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
        ramp = np.clip((hw[:, None] - dist) / (_RAMP_PER_SIGMA * blur.sigma_px) + 0.5, 0.0, 1.0)
        lines = np.maximum(lines, ramp)
    if spec.line_reach < _CORE_Q:
        lines[:, _FIRST_LOOK_R > spec.line_reach] = 0.0
    gd = g - g.mean(axis=1, keepdims=True)
    ld = lines - lines.mean(axis=1, keepdims=True)
    den = np.sqrt(np.sum(gd * gd, axis=1) * np.sum(ld * ld, axis=1))
    return np.where(den > 0, np.sum(gd * ld, axis=1) / np.where(den > 0, den, 1.0), 0.0)


def _first_look(gray: NDArray[np.uint8], c0: NDArray, e_mat: NDArray, spec: TargetSpec,
                cfg: PatternConfig, blur: _Blur) -> str | None:
    """Stage 0 for one candidate: the reason to reject it, or None (most regions have no
    lines)."""
    ncc0 = float(_first_looks(gray, c0[None, :], e_mat[None, :, :], spec, blur)[0])
    if ncc0 < cfg.ncc_cross_min - _FIRST_LOOK_NCC_SLACK:
        return f"cross ncc {ncc0:.2f} (first look)"
    return None


def _levels(g: NDArray, rq: NDArray, spec: TargetSpec, cfg: PatternConfig
            ) -> _Levels | str:
    """The background, disc and line levels about the current ellipse, or why not."""
    ring = (rq > _LEVEL_RING_Q[0]) & (rq < _LEVEL_RING_Q[1])
    core = rq < _CORE_Q
    if ring.sum() < _MIN_LEVEL_PX or core.sum() < _MIN_LEVEL_PX:
        return "too few pixels"
    lv = _Levels(_quantile(g[ring], _BG_QUANTILE), _quantile(g[core], _DISC_QUANTILE),
                 _quantile(g[core], _LINE_QUANTILE))
    if lv.contrast_dn < cfg.min_contrast_dn:
        return f"contrast {lv.contrast_dn:.1f} DN"
    if spec.has_lines and lv.lines_dn - lv.disc_dn < _MIN_LINE_CONTRAST * lv.contrast_dn:
        return "no bright lines on the disc"
    return lv


def _fit_rim(gray: NDArray[np.uint8], win: _Window, c0: NDArray, e_mat: NDArray,
             spec: TargetSpec, cfg: PatternConfig) -> tuple[RimFit, _Levels] | str:
    """Stage 1: the disc's own outline, twice (levels and outline from the region, then
    from the outline): where rays cross the level half-way between disc and background in
    light, not in grey levels (a camera's gamma would otherwise pull the crossing of a
    blurred edge towards the dark side by ~0.3 sigma of the blur); the levels last used."""
    patch = gray[win.y0:win.y1, win.x0:win.x1].astype(np.float32)
    _, rq = _q_coords(win.pix, c0, e_mat)
    ctr, rim = c0, None
    for i in range(2):
        lv = _levels(win.g, rq, spec, cfg)
        if isinstance(lv, str):
            return lv
        gam = cfg.camera_gamma
        mid = 255.0 * (0.5 * ((lv.disc_dn / 255.0) ** gam
                              + (lv.background_dn / 255.0) ** gam)) ** (1.0 / gam)
        rim = _rim_ellipse(patch, win.x0, win.y0, ctr, e_mat, mid)
        if rim is None:
            return "no rim found"
        ctr, e_mat = rim.center_px, rim.e_mat
        if i == 0:  # (the second pass's rim is re-read by the next stage)
            _, rq = _q_coords(win.pix, ctr, e_mat)
    return rim, lv


def _check_rim(rim: RimFit, cfg: PatternConfig, trace: list[str] | None) -> str | None:
    """Stage 2: the outline's size, ellipticity, squareness and obliquity."""
    if rim.major_px < cfg.min_diameter_px:
        return f"too small ({rim.major_px:.1f} px)"
    if rim.inlier_fraction < cfg.min_rim_inliers:
        return f"{_NOT_ELLIPTICAL} ({rim.inlier_fraction:.2f} of its points on the ellipse)"
    _note(trace, f"squareness {rim.squareness:.3f} axes {rim.major_px:.1f} {rim.minor_px:.1f}")
    # a square's corners (below a mean diameter of ~14 px, e.g. a 19 px disc seen at 60
    # degrees, the rim's noise is as large: no test there)
    if math.sqrt(rim.major_px * rim.minor_px) >= _SQUARE_TEST_MIN_PX \
            and rim.squareness > cfg.max_rim_squareness:
        return f"{_SQUARE_RIM} ({rim.squareness:.3f} 4th harmonic of its radius)"
    if rim.minor_px / rim.major_px < cfg.min_axis_ratio:
        return f"axis ratio {rim.minor_px / rim.major_px:.2f}"
    return None


@dataclass(frozen=True)
class _CrossFit:
    """The lines: the centre they give ("lines": their crossing, else the rim's centre,
    "ellipse"), their image angles and half-widths, and their model over the window."""

    center_px: NDArray
    method: str
    thetas: NDArray
    half_widths: NDArray
    lines: NDArray
    ncc_template: float  # eq. 4.7 of the template before the fit


def _fit_cross(win: _Window, q: NDArray, rq: NDArray, rim: RimFit, spec: TargetSpec,
               cfg: PatternConfig, blur: _Blur) -> _CrossFit | str:
    """Stage 3: the lines' template through the rim's ellipse, then the crossing fitted to
    the grey levels near the lines (`_fit_lines`); a plain disc (no lines in the spec)
    keeps the rim's centre."""
    ctr, e_mat = rim.center_px, rim.e_mat
    if not spec.has_lines:
        return _CrossFit(ctr, "ellipse", np.zeros(0), np.zeros(0), np.zeros(len(win.g)), 1.0)
    core = rq < _CORE_Q
    thetas, half_widths, lines = _line_template(win.pix, ctr, e_mat, q, rq, win.g, spec,
                                                blur.sigma_px)
    ncc_t = _ncc(win.g[core], lines[core])
    if ncc_t < cfg.ncc_cross_min - _PRE_FIT_NCC_SLACK:
        return f"cross ncc {ncc_t:.2f} (before the fit)"
    # fit on the pixels near the lines (the rest only set the disc's level)
    pad = _LINE_BAND_SIGMAS * blur.sigma_px + _LINE_BAND_PAD_PX
    near = core & (_lines_band(win.pix, ctr, thetas, half_widths + pad) > 0)
    if near.sum() < _MIN_LINE_FIT_PX:
        near = core
    c_fit, th_fit, beta = _fit_lines(win.pix[near], win.g[near], ctr, thetas, half_widths,
                                     blur.sigma_px, cfg.refine_iterations)
    if beta > 0 and np.hypot(*(c_fit - ctr)) < _MAX_CENTRE_SHIFT * 0.5 * rim.minor_px:
        lines = _lines_within(win.pix, rq, spec.line_reach, c_fit, th_fit, half_widths,
                              blur.sigma_px)
        return _CrossFit(c_fit, "lines", th_fit, half_widths, lines, ncc_t)
    return _CrossFit(ctr, "ellipse", thetas, half_widths, lines, ncc_t)


def _rim_ncc(win: _Window, q: NDArray, rq: NDArray, rim: RimFit, lv: _Levels,
             lines: NDArray, blur: _Blur) -> float:
    """Stage 4a: eq. 4.7 of the image against the disc's antialiased outline, away from
    the lines, the distance to the outline to first order (1 - rq) / |grad rq|, each of
    _N_SECTORS sectors with its own background level from the ring outside; the best of
    three sizes for small discs, whose moments are a pixel or so off."""
    g = win.g
    band = (rq > _RIM_BAND_Q[0]) & (rq < _RIM_BAND_Q[1]) & (lines < _OFF_LINES)
    q_band = q[band]
    grad = q_band @ np.linalg.inv(rim.e_mat) / np.maximum(rq[band], 1e-9)[:, None]
    px_per_q = 1.0 / np.maximum(np.hypot(grad[:, 0], grad[:, 1]), 1e-9)
    ring = (rq > _SECTOR_RING_Q[0]) & (rq < _SECTOR_RING_Q[1]) & (lines < _OFF_LINES)
    # (the sectors of the band's and the ring's pixels only)
    sec_bg = _sector_medians(g[ring], _sector_of(q[ring]), lv.background_dn, 3)
    bg_band = sec_bg[_sector_of(q_band)]
    small = 0.5 * rim.major_px < _SMALL_RIM_SEMI_PX
    best = -1.0
    for size in _RIM_MODEL_SIZES if small else (1.0,):
        disc_cov = np.clip((size - rq[band]) * px_per_q / blur.ramp_px + 0.5, 0.0, 1.0)
        model = lv.disc_dn + (bg_band - lv.disc_dn) * (1.0 - disc_cov)
        best = max(best, _ncc(g[band], model))
    return best


_WIDE_LINES_FACTOR = 2.0  # the width test's alternative: lines this many times the target's
# The verification's verdicts that a place holds no target of any size, whatever the path
# (a rim fitted and found not elliptical, a cross wider than the target's): the small-disc
# path does not look there again (it has neither test, and took such crosses on dark
# squares). Not a square rim: at 14-18 px in high noise a target's rim reads as square
# now and then (0.07 at 16 px), and the small path is what finds it then.
_NOT_ELLIPTICAL = "rim not elliptical"
_SQUARE_RIM = "rim square"
_WIDE_LINES = "lines wider than the target's"
_NOT_A_TARGET = (_NOT_ELLIPTICAL, _WIDE_LINES)


def _wide_lines_gain(win: _Window, rq: NDArray, cross: _CrossFit, spec: TargetSpec,
                     cfg: PatternConfig, ncc_cross: float) -> float:
    """How much better (eq. 4.7 over the disc's core) the fitted lines match at
    _WIDE_LINES_FACTOR times the target's width (line_width_m / diameter) than at it: a
    bright cross drawn wider than the target's on a dark square fits the wide model
    better; the target's own lines, blurred or not, do not (<= ~0.02)."""
    core = rq < _CORE_Q
    wide = _lines_within(win.pix[core], rq[core], spec.line_reach, cross.center_px,
                         cross.thetas, _WIDE_LINES_FACTOR * cross.half_widths,
                         _blur(cfg).sigma_px)
    return _ncc(win.g[core], wide) - ncc_cross


def _check_cross(win: _Window, rq: NDArray, rim: RimFit, lv: _Levels, cross: _CrossFit,
                 spec: TargetSpec, cfg: PatternConfig, trace: list[str] | None,
                 end_test_min_semi_px: float = _EXTENSION_MIN_SEMI_PX
                 ) -> tuple[float, str | None]:
    """Stage 4b: the fitted lines' correlation (eq. 4.7), their spacing seen through the
    ellipse, and that they end at the rim: just outside it, along them, is the same
    background as beside them, neither line-bright (crossing lines) nor disc-dark (the
    corners of a dark square), arm by arm, the median arm. (ncc, reason or None)."""
    core = rq < _CORE_Q
    ncc_cross = _ncc(win.g[core], cross.lines[core])
    if ncc_cross < cfg.ncc_cross_min:
        return ncc_cross, f"cross ncc {ncc_cross:.2f}"
    narrow_px = 2.0 * float(np.min(cross.half_widths))
    if narrow_px < cfg.min_line_width_px:
        return ncc_cross, f"a line {narrow_px:.2f} px wide (unresolved)"
    if spec.line_count > 1:
        worst = _line_spacing_error_deg(rim.e_mat, cross.thetas, spec.line_count)
        _note(trace, f"spacing worst {worst:.1f}")
        if worst > cfg.max_line_angle_error_deg:
            return ncc_cross, f"lines {worst:.0f} deg off their spacing"
    wide = _wide_lines_gain(win, rq, cross, spec, cfg, ncc_cross)
    _note(trace, f"wide lines gain {wide:+.2f}")
    if wide > cfg.max_wide_lines_gain:
        return ncc_cross, f"{_WIDE_LINES} ({wide:+.2f} ncc at twice the width)"
    if 0.5 * rim.minor_px >= end_test_min_semi_px:
        ext = _line_extension(win.pix, win.g, rim.center_px, cross.center_px, rq,
                              cross.thetas, cross.half_widths)
        if ext is not None:
            scale = lv.lines_dn - lv.background_dn if ext > 0 else lv.contrast_dn
            ext = ext / scale if scale > _EXTENSION_MIN_SCALE_DN else 0.0
            _note(trace, f"ext {ext:.2f}")
            if ext > cfg.max_line_extension or ext < -2.0 * cfg.max_line_extension:
                return ncc_cross, f"lines do not end at the rim ({ext:.2f})"
    return ncc_cross, None


def _verify(gray: NDArray[np.uint8], region: _Region, spec: TargetSpec,
            cfg: PatternConfig, trace: list | None = None, looked: bool = False,
            end_test_min_semi_px: float = _EXTENSION_MIN_SEMI_PX) -> Detection | None:
    """A region as a Detection, or None if a stage rejects it (`trace` collects why):
    first look (unless `looked`: passed already) -> rim fit -> rim checks -> cross fit ->
    rim and cross checks -> score. `end_test_min_semi_px`: the line-end test from this
    minor semi-axis."""
    frame = _ellipse_frame(region.cov)
    if frame is None:
        return _note(trace, "degenerate region")
    e_mat, c0, blur = frame[0], region.center, _blur(cfg)
    if spec.has_lines and not looked:
        why = _first_look(gray, c0, e_mat, spec, cfg, blur)
        if why is not None:
            return _note(trace, why)
    win = _window(gray, c0, 0.5 * _REACH_Q * frame[1] + _REACH_PAD_PX, 3)
    if win is None:
        return _note(trace, "outside the image")
    fitted = _fit_rim(gray, win, c0, e_mat, spec, cfg)
    if isinstance(fitted, str):
        return _note(trace, fitted)
    rim, lv = fitted
    why = _check_rim(rim, cfg, trace)
    if why is not None:
        return _note(trace, why)
    bbox = _bbox_inside(rim.center_px, rim.e_mat, gray.shape)
    if bbox is None:
        return _note(trace, "not wholly inside the image")
    q, rq = _q_coords(win.pix, rim.center_px, rim.e_mat)
    cross = _fit_cross(win, q, rq, rim, spec, cfg, blur)
    if isinstance(cross, str):
        return _note(trace, cross)
    ncc_rim = _rim_ncc(win, q, rq, rim, lv, cross.lines, blur)
    rim_min = cfg.ncc_rim_min if 0.5 * rim.major_px < _SMALL_RIM_SEMI_PX \
        else cfg.ncc_rim_min_large
    if ncc_rim < rim_min:
        return _note(trace, f"rim ncc {ncc_rim:.2f} (cross {cross.ncc_template:.2f})")
    score = ncc_rim
    if spec.has_lines:
        ncc_cross, why = _check_cross(win, rq, rim, lv, cross, spec, cfg, trace,
                                      end_test_min_semi_px)
        if why is not None:
            return _note(trace, f"{why} (rim {ncc_rim:.2f})")
        score = min(ncc_cross, ncc_rim)
    _note(trace, f"ok rim {ncc_rim:.2f} score {score:.2f} a {0.5 * rim.major_px:.1f}")
    size = _size(gray, rim.center_px, rim.e_mat, rim.angle_deg, cross.center_px,
                 cross.thetas, spec, cfg, blur)
    return Detection(center_px=np.asarray(cross.center_px, dtype=float),
                     diameter_px=size.major_px, axes_px=(size.major_px, size.minor_px),
                     angle_deg=float(rim.angle_deg), score=float(score), bbox=bbox,
                     ellipse_center_px=np.asarray(rim.center_px),
                     center_method=cross.method, diameter_sigma_px=size.sigma_px)


def _inside(p: NDArray, det: Detection, frac: float) -> bool:
    """Whether point p lies within `frac` of the detection's ellipse."""
    d = p - det.ellipse_center_px
    t = math.radians(det.angle_deg)
    u = d[0] * math.cos(t) + d[1] * math.sin(t)
    v = -d[0] * math.sin(t) + d[1] * math.cos(t)
    a, b = 0.5 * det.axes_px[0], 0.5 * det.axes_px[1]
    return (u / a) ** 2 + (v / b) ** 2 < frac * frac


def _looked(gray: NDArray[np.uint8], regions: list[_Region], spec: TargetSpec,
            cfg: PatternConfig) -> list[_Region]:
    """The regions that pass the first look (stage 0), all looked at at once; all of them
    for a target without lines."""
    if not spec.has_lines or not regions:
        return regions
    # the ellipse frames of all regions at once (a batched eigh: the same as one by one)
    lam, vec = np.linalg.eigh(np.array([r.cov for r in regions]))
    ok = lam[:, 0] > 0
    if not ok.any():
        return []
    lam, vec = lam[ok], vec[ok]
    e_mats = np.stack((vec[:, :, 1] * (2.0 * np.sqrt(lam[:, 1:2])),
                       vec[:, :, 0] * (2.0 * np.sqrt(lam[:, 0:1]))), axis=2)
    kept = [r for r, k in zip(regions, ok, strict=True) if k]
    ncc = _first_looks(gray, np.array([r.center for r in kept]), e_mats, spec, _blur(cfg))
    keep = ncc >= cfg.ncc_cross_min - _FIRST_LOOK_NCC_SLACK
    return [r for r, k in zip(kept, keep, strict=True) if k]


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
    regions = _dedupe(_regions(gray, cfg, f_line, d_min, d_max, full_width_px))
    regions = _looked(gray, regions[: cfg.max_candidates], spec, cfg)
    found: list[Detection] = []
    not_target: list[tuple[NDArray, float]] = []  # (centre, radius px) ruled out
    for r in regions:
        if any(_inside(r.center, d, 0.5) for d in found):
            continue  # the same disc, already verified from another level or filter
        why: list[str] = []
        det = _verify(gray, r, spec, cfg, why, looked=spec.has_lines)
        if det is None:
            frame = _ellipse_frame(r.cov)
            if why and why[-1].startswith(_NOT_A_TARGET) and frame is not None:
                not_target.append((r.center, 0.5 * frame[1]))
            continue
        if expected_diameter_px is not None and not d_min <= det.diameter_px <= d_max * 1.1:
            continue
        found.append(det)
    d_hi_small = min(d_max, cfg.small_max_diameter_px)
    # the small-disc path only when the particle analysis found nothing: it is the
    # costlier one per candidate
    if spec.has_lines and cfg.small_candidates > 0 and d_hi_small >= d_min and not found:
        d_px = expected_diameter_px or math.sqrt(max(d_min, 8.0) * d_hi_small)
        d_px = min(max(d_px, d_min), d_hi_small)
        for c in _small_path_candidates(gray, cfg, d_px, d_min, spec.line_count):
            if any(_inside(c, d, 1.0) for d in found) \
                    or any(np.hypot(*(c - p)) < r_px for p, r_px in not_target):
                continue
            det = _verify_small(gray, c, np.eye(2) * 0.5 * d_px, spec, cfg)
            if det is None or not d_min <= det.diameter_px <= d_max * 1.1:
                continue
            found.append(det)
    d_hi_cross = min(d_max, cfg.cross_max_diameter_px)
    if spec.has_lines and not found and d_hi_cross > max(d_min, cfg.small_max_diameter_px):
        found += _cross_led(gray, cfg, spec, max(d_min, cfg.small_max_diameter_px), d_hi_cross)
    found.sort(key=lambda d: -d.score)
    kept: list[Detection] = []
    for d in found:  # the same disc found at two scales: keep the better
        if all(np.hypot(*(d.center_px - k.center_px)) > 0.25 * k.axes_px[1] for k in kept):
            kept.append(d)
    return kept


# The small-disc path's candidates: where the lines cross (vision.detect_candidates), first.
_CROSS_SIZES = (0.75, 1.0, 1.33)  # disc sizes tried about a crossing's nominal one (the
# pyramid level's octave)
_CROSS_PER_LEVEL = 4        # larger discs' crossings per pyramid level and shape
_CROSS_MAX_VERIFIED = 2     # ... verified, the best first looks (the target, when found
# this way, is nearly always the first)
_CROSS_SAME_PX = 2.0        # two crossings this near are the same place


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
    inner = cv2.blur(cv2.erode(patch, np.ones((k_e, k_e), np.uint8)), (k_in, k_in))
    inner = inner.astype(np.float64)
    c = half
    sides = (inner[c, c + off], inner[c, c - off], inner[c + off, c], inner[c - off, c])
    return float(min(sides) - inner[c, c])


def _small_path_candidates(gray: NDArray[np.uint8], cfg: PatternConfig, d_px: float,
                           d_min: float, n_lines: int) -> list[NDArray]:
    """The small-disc path's candidates, best first: where the lines cross (vision.
    detect_candidates, at full resolution, share of the rings' variance over
    small_min_share) on a disc darker than its four sides by over small_min_contrast_dn
    (without it a circuit board's crossing traces got through), each place once; at most
    `small_candidates`. (They replace the local-contrast peaks: on the bench's cells they
    found every target those did, and those cost ~3 ms a target-free frame.)"""
    cands = cross_candidates(gray, d_min, cfg.small_max_diameter_px, n_lines,
                             cfg.small_candidates, min_share=cfg.small_min_share)
    out: list[NDArray] = []
    for c in cands:
        if _dark_against_sides(gray, c.center_px, d_px) > cfg.small_min_contrast_dn \
                and all(np.hypot(*(c.center_px - p)) > _CROSS_SAME_PX for p in out):
            out.append(c.center_px)
    return out[: cfg.small_candidates]


def _cross_led(gray: NDArray[np.uint8], cfg: PatternConfig, spec: TargetSpec, d_min: float,
               d_max: float, trace: list | None = None) -> list[Detection]:
    """When nothing else is found: candidates from the lines' crossing (vision.
    detect_candidates) for discs of d_min..d_max px, as regions (round or narrow, the size
    that scores best in a first look) through the region verification, best first; the
    first that passes, if any. (A disc about as dark as its background, on a dark or
    textured photograph or in dark grass, has no dark-mask region.)"""
    large = cross_candidates(gray, d_min, d_max, spec.line_count, _CROSS_PER_LEVEL)
    if not large:
        return []
    regions, e_mats = [], []
    for c in large:
        for k in _CROSS_SIZES:
            # semi-axes A (vertical) and B (horizontal): E = [[0, B], [A, 0]], p = c + E q;
            # a filled ellipse's second moments A^2/4, B^2/4
            a, b = c.radius_px * k, c.radius_px * k * c.axis_ratio
            e_mats.append(np.array([[0.0, b], [a, 0.0]]))
            cov = np.diag([0.25 * b * b, 0.25 * a * a])
            regions.append(_Region(c.center_px, cov, (0, 0, 0, 0), 0.0))
    ncc = _first_looks(gray, np.array([r.center for r in regions]), np.array(e_mats), spec,
                       _blur(cfg))
    ncc = ncc.reshape(len(large), len(_CROSS_SIZES))
    best = np.argmax(ncc, axis=1)
    order = np.argsort(-ncc[np.arange(len(large)), best])
    verified = 0
    for i in order:
        if ncc[i, best[i]] < cfg.ncc_cross_min - _FIRST_LOOK_NCC_SLACK \
                or verified >= _CROSS_MAX_VERIFIED:
            break
        verified += 1
        # (a crossing without a dark region: the line-end test at every size, which
        # tells a chessboard's or a grid's crossings from the target's)
        det = _verify(gray, regions[i * len(_CROSS_SIZES) + best[i]], spec, cfg, trace,
                      looked=True, end_test_min_semi_px=0.0)
        if det is not None and d_min <= det.diameter_px <= d_max * 1.1:
            return [det]
    return []


# The rim-ray ellipse's diameter error model (1 sigma), now only for a detection whose
# rim model cannot be fitted (vision.disc_diameter gives the others their diameter and
# sigma); fitted to 520 detections on the bench's rendered scenes (20-100 m, 0-60
# degrees, both noise levels; two seeds, one to fit, one to check):
# a floor, a relative part, and a part that grows with the noise-to-contrast ratio about
# the disc and as the disc gets smaller. Small noisy discs read large (their rim's
# half-way level is read from a core that their blurred lines lift), by up to ~20 % at
# 100 m in the bench's high noise: the sigma holds that error, so that known-size ranging
# stays honest rather than precise there.
_SIGMA_FLOOR_PX = 0.1
_SIGMA_REL = 0.0041          # relative part at no noise
_SIGMA_NOISE = 0.296         # per unit noise / contrast, relative, at a 20 px disc ...
_SIGMA_SIZE_PX, _SIGMA_SIZE_POWER = 20.0, 1.15  # ... times (20 px / D) ** 1.15
_NOISE_RING_Q = (1.25, 1.7)  # the ring about the disc where the noise is measured


def noise_to_contrast(gray: NDArray[np.uint8], center_px: NDArray, axes_px: tuple[float, float],
                      angle_deg: float) -> float:
    """The pixel noise about a detection over the disc's contrast (both DN): the noise
    from the median absolute difference of horizontal neighbours on a ring outside the
    rim (sigma = MAD / 0.6745 / sqrt 2), the contrast from the ring's median and the
    disc's darker quartile."""
    c = np.asarray(center_px, dtype=float)
    t = math.radians(angle_deg)
    u = np.array([math.cos(t), math.sin(t)])
    v = np.array([-u[1], u[0]])
    e_mat = np.column_stack((u * 0.5 * axes_px[0], v * 0.5 * axes_px[1]))
    win = _window(gray, c, _NOISE_RING_Q[1] * 0.5 * axes_px[0] + 2.0, 3)
    if win is None:
        return math.nan
    _, rq = _q_coords(win.pix, c, e_mat)
    width = win.x1 - win.x0
    rq_img = rq.reshape(-1, width)
    g_img = win.g.reshape(-1, width)
    pair = (rq_img[:, 1:] > _NOISE_RING_Q[0]) & (rq_img[:, 1:] < _NOISE_RING_Q[1]) \
        & (rq_img[:, :-1] > _NOISE_RING_Q[0]) & (rq_img[:, :-1] < _NOISE_RING_Q[1])
    ring = (rq > _NOISE_RING_Q[0]) & (rq < _NOISE_RING_Q[1])
    core = rq < 0.7
    if pair.sum() < 8 or core.sum() < 4:
        return math.nan
    diffs = np.abs(np.diff(g_img, axis=1)[pair])
    noise = float(np.median(diffs)) / 0.6745 / math.sqrt(2.0)
    contrast = float(np.median(win.g[ring])) - _quantile(win.g[core], 0.25)
    return noise / max(contrast, 1.0)


def diameter_sigma_px(diameter_px: float, noise_ratio: float) -> float:
    """1-sigma of a detection's diameter_px (px), from its size and the noise-to-contrast
    ratio about it (NaN, unmeasurable, is taken as a poor 0.5)."""
    nr = noise_ratio if math.isfinite(noise_ratio) else 0.5
    rel = math.hypot(_SIGMA_REL, _SIGMA_NOISE * nr
                     * (_SIGMA_SIZE_PX / max(diameter_px, 1.0)) ** _SIGMA_SIZE_POWER)
    return math.hypot(_SIGMA_FLOOR_PX, rel * diameter_px)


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
    blur = _blur(cfg)
    best = np.asarray(center, dtype=float)
    for steps in (_RECENTRE_COARSE_Q, _RECENTRE_FINE_Q):
        o = np.array([(dx, dy) for dy in steps for dx in steps])
        o = o[np.hypot(o[:, 0], o[:, 1]) <= steps[-1] * (1.0 + 1e-9)] * semi_minor  # a disc
        centers = best[None, :] + o
        ncc = _first_looks(gray, centers, np.repeat(e_mat[None], len(o), axis=0), spec, blur)
        best = centers[int(np.argmax(ncc))]
    return best


@dataclass(frozen=True)
class _Size:
    """A detection's apparent size: full axes and the major axis's 1-sigma, px."""

    major_px: float
    minor_px: float
    sigma_px: float


def _size(gray: NDArray[np.uint8], center: NDArray, e_mat: NDArray, angle_deg: float,
          lines_center: NDArray, thetas: NDArray, spec: TargetSpec, cfg: PatternConfig,
          blur: _Blur, rough: bool = False) -> _Size:
    """The apparent size: the target's model fitted to the rim (vision.disc_diameter;
    `rough`: the first ellipse E may be far off) with the fit's own 1-sigma (its
    covariance scaled to the scatter measured on rendered scenes), else (no fit: too few
    pixels, a fit off its limits) the first ellipse's axes with the rim-ray model's
    sigma below."""
    # (lines that stop short of the rim are left out of the model: the band about the
    # rim then sees little of them)
    thetas = thetas if spec.line_reach >= 1.0 else np.zeros(0)
    fit = fit_diameter(gray, center, e_mat, lines_center, thetas,
                       0.5 * spec.line_width_m / spec.radius_m, cfg.camera_gamma,
                       blur.sigma_px, rough)
    if fit is not None:
        return _Size(fit.major_px, fit.minor_px, fit.major_sigma_px)
    sv = np.linalg.svd(e_mat, compute_uv=False)
    axes = (2.0 * float(sv[0]), 2.0 * float(sv[1]))
    nr = noise_to_contrast(gray, center, axes, angle_deg)
    return _Size(axes[0], axes[1], diameter_sigma_px(axes[0], nr))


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
        return _note(trace, "degenerate prediction")
    c = np.asarray(center_px, dtype=float)
    t = math.radians(angle_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    # a filled ellipse of semi-axes A, B has second moments A^2/4, B^2/4 along its axes
    cov = rot @ np.diag([(0.25 * major) ** 2, (0.25 * minor) ** 2]) @ rot.T
    frame = _ellipse_frame(cov)
    looked = False
    if spec.has_lines and frame is not None:
        why = _first_look(gray, c, frame[0], spec, cfg, _blur(cfg))
        looked = why is None
        if major <= cfg.small_max_diameter_px:
            # small discs: the small model's fit (~5 ms) only where the first look (~0.2
            # ms) passes: where it fails the small model's own first look almost always
            # does too (it passed for 2 of 480 predictions 0-3 px off 80-100 m discs),
            # and the window search then answers
            if not looked:
                return _note(trace, why)
            det = _verify_small(gray, c, np.eye(2) * 0.25 * (major + minor), spec, cfg,
                                trace)
            if det is not None:
                return det
        elif not looked:
            # off the cross: re-centred (not small discs: re-centred, their size search
            # drifts to a larger disc about the crossing; the window search, with its
            # size limits, answers them), and looked at again there by the verification
            c = _recentre(gray, c, frame[0], spec, cfg)
    half = 0.5 * major
    region = _Region(c, cov, (c[0] - half, c[1] - half, c[0] + half, c[1] + half), 0.0)
    return _verify(gray, region, spec, cfg, trace, looked=looked)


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
               e_mat: NDArray, spec: TargetSpec, blur: _Blur, fast: bool = False,
               support: NDArray | None = None) -> _SmallFit | None:
    """The target model fitted in linear light through the ellipse p = ctr + E q, or
    None. `bg`: each pixel's background light (from around the disc). `fast`: a linear
    ramp for the lines. `support`: the pixels it is fitted to (default: those within
    _SMALL_FIT_Q of the ellipse); its correlation is also taken within _SMALL_FIT_Q."""
    q, rq = _q_coords(pix, ctr, e_mat)
    own = rq < _SMALL_FIT_Q
    use = own if support is None else support
    if own.sum() < _SMALL_MIN_FIT_PX or use.sum() < _SMALL_MIN_FIT_PX:
        return None
    thetas, hws, lines = _line_template(pix, ctr, e_mat, q, rq, g, spec, blur.sigma_px, fast)
    grad = q @ np.linalg.inv(e_mat) / np.maximum(rq, 1e-9)[:, None]
    px_per_q = 1.0 / np.maximum(np.hypot(grad[:, 0], grad[:, 1]), 1e-9)
    # the rim blurred by a Gaussian (a linear ramp of the same slope ends ~1 px out, where
    # the blur still leaves 5-20 % of the disc's darkness: "dark outside the rim" on a
    # clear target in the bench's high noise)
    disc = 0.5 * (1.0 + erf((1.0 - rq) * px_per_q / (math.sqrt(2.0) * blur.sigma_px)))
    # lin ~ (1 - disc) bg + disc (a + b lines): a and b by least squares
    y = (lin - (1.0 - disc) * bg)[use]
    a1, a2 = disc[use], (disc * lines)[use]
    m = np.array([[a1 @ a1, a1 @ a2], [a1 @ a2, a2 @ a2]])
    if abs(np.linalg.det(m)) < 1e-12:
        return None
    a, b = np.linalg.solve(m, np.array([a1 @ y, a2 @ y]))
    model = (1.0 - disc) * bg + disc * (a + b * lines)
    ncc = _ncc(lin[own], model[own])
    ncc_support = ncc if support is None else _ncc(lin[use], model[use])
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


def _row_background(pix: NDArray, lin: NDArray, ring: NDArray, center: NDArray) -> NDArray:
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


class _SmallModel:
    """A small candidate's pixels (a circle about it), in grey and linear light, with each
    pixel's background light from the ring outside the disc, row by row."""

    def __init__(self, win: _Window, center: NDArray, a0: float, reach: float,
                 cfg: PatternConfig) -> None:
        inside = np.hypot(win.pix[:, 0] - center[0], win.pix[:, 1] - center[1]) < reach
        self.pix, self.g = win.pix[inside], win.g[inside]  # (the corners are never used)
        self.lin = (self.g / 255.0) ** cfg.camera_gamma
        self.a0 = a0
        d = self.pix - center
        r_px = np.hypot(d[:, 0], d[:, 1])
        self.ring = (r_px > _SMALL_RING_Q * a0) & (r_px < _SMALL_RING_Q * a0 + _SMALL_RING_PX)
        # every shape is fitted on the same pixels, so that their correlations compare
        self.support = r_px < _SMALL_SUPPORT_Q * a0
        if self.ring.sum() >= _SMALL_MIN_RING_PX:
            # (from a ring clear of the largest disc tried and of a dark square's corners)
            row_ring = (r_px > _SMALL_ROW_RING_Q * a0) \
                & (r_px < _SMALL_ROW_RING_Q * a0 + _SMALL_RING_PX)
            self.bg = _row_background(self.pix, self.lin, row_ring, center)

    def ellipse(self, shape: tuple[float, float, float]) -> NDArray:
        """E of a (size, axis ratio, major-axis angle rad) shape, sizes in radii."""
        scale, ratio, ang = shape
        u = np.array([math.cos(ang), math.sin(ang)])
        v = np.array([-u[1], u[0]])
        return np.column_stack((u * self.a0 * scale, v * self.a0 * scale * ratio))

    def best_of(self, shapes, ctr: NDArray, spec: TargetSpec, blur: _Blur, fast: bool,
                best: _SmallBest | None = None) -> _SmallBest | None:
        """The best-correlating of `shapes` (and `best`, if given) about `ctr`."""
        for shape in shapes:
            e = self.ellipse(shape)
            fit = _small_fit(self.lin, self.pix, self.g, self.bg, ctr, e, spec, blur, fast,
                             self.support)
            if fit is not None and (best is None or fit.ncc_support > best.fit.ncc_support):
                best = _SmallBest(fit, e, shape)
        return best


def _small_search(m: _SmallModel, center: NDArray, spec: TargetSpec, cfg: PatternConfig,
                  blur: _Blur, trace: list[str] | None) -> tuple[_SmallBest, NDArray] | str:
    """The small model's size, then shape (obliquity), then size again about the fitted
    crossing, with cheap tests between (they reject most candidates before the costly
    shape search and centre fit): (best fit, centre) or the reason to reject."""
    ctr = np.asarray(center, dtype=float)
    best = m.best_of([(s, 1.0, 0.0) for s in _SMALL_FIRST_SIZES], ctr, spec, blur, True)
    if best is None:
        return "no fit"
    _note(trace, f"first look {best.fit.ncc:.3f}")
    if best.fit.ncc < cfg.small_ncc_min - _SMALL_FIRST_NCC_SLACK:
        return f"small ncc {best.fit.ncc:.2f} (first look)"
    best = m.best_of([(s, 1.0, 0.0) for s in _SMALL_SIZES], ctr, spec, blur, False)
    if best is None:
        return "no fit"
    if best.fit.ncc < cfg.small_ncc_min - _SMALL_SIZED_SLACK:
        return f"small ncc {best.fit.ncc:.2f} (sized)"
    if best.fit.disc_ratio > cfg.small_max_disc_ratio + _SMALL_SIZED_SLACK \
            or best.fit.line_ratio < cfg.small_min_line_ratio - _SMALL_SIZED_SLACK:
        return (f"disc {best.fit.disc_ratio:.2f} lines {best.fit.line_ratio:.2f} of the "
                "background (sized)")
    s = best.shape[0]
    best = m.best_of([(s, rr, aa) for rr in _SMALL_RATIOS
                      for aa in np.radians(_SMALL_ANGLES_DEG)], ctr, spec, blur, False, best)
    s, r, an = best.shape
    shapes = [(s * f, r, an) for f in _SMALL_FINE_SIZES]
    # the centre: the lines' crossing fitted to the grey levels
    q, rq = _q_coords(m.pix, ctr, best.e_mat)
    pad = _LINE_BAND_SIGMAS * blur.sigma_px + _LINE_BAND_PAD_PX
    near = (rq < _CORE_Q) & (_lines_band(m.pix, ctr, best.fit.thetas,
                                         best.fit.half_widths + pad) > 0)
    if near.sum() >= _MIN_LINE_FIT_PX:
        c_fit, _, beta = _fit_lines(m.pix[near], m.g[near], ctr, best.fit.thetas,
                                    best.fit.half_widths, blur.sigma_px,
                                    cfg.refine_iterations)
        if beta > 0 and np.hypot(*(c_fit - ctr)) < _MAX_CENTRE_SHIFT * m.a0 * r:
            ctr = c_fit
            shapes.append((s, r, an))
            best = m.best_of(shapes, ctr, spec, blur, False)
            return (best, ctr) if best is not None else "no fit"
    return m.best_of(shapes, ctr, spec, blur, False, best), ctr


def _check_small(best: _SmallBest, spec: TargetSpec, cfg: PatternConfig) -> str | None:
    """The small fit's tests: its correlation, a dark disc, bright lines, nothing dark
    just outside the rim, equally spaced lines, the size."""
    fit = best.fit
    if fit.ncc < cfg.small_ncc_min:
        return f"small ncc {fit.ncc:.2f}"
    if fit.disc_ratio > cfg.small_max_disc_ratio:
        return f"disc not dark ({fit.disc_ratio:.2f} of the background)"
    if fit.line_ratio < max(cfg.small_min_line_ratio,
                            2.0 * max(fit.disc_ratio, _SMALL_MIN_DISC_RATIO)):
        return f"lines not bright ({fit.line_ratio:.2f})"
    if fit.corner < -cfg.small_max_corner:
        return f"dark outside the rim ({fit.corner:.2f})"
    if spec.line_count > 1:
        worst = _line_spacing_error_deg(best.e_mat, fit.thetas, spec.line_count)
        if worst > cfg.max_line_angle_error_deg:
            return f"lines {worst:.0f} deg off their spacing"
    major = 2.0 * float(np.linalg.svd(best.e_mat, compute_uv=False)[0])
    if major < cfg.min_diameter_px:
        return f"too small ({major:.1f} px)"
    return None


def _small_line_end(m: _SmallModel, best: _SmallBest, ctr: NDArray) -> float | None:
    """How much the lines go on past a small disc's rim (`_line_extension` in linear
    light, over the lines' light less the background's), or None if unmeasurable: the
    target's lines end at the rim, a grid's, a chessboard's or crossing lines' do not."""
    fit = best.fit
    scale = fit.background_light * (fit.line_ratio - 1.0)
    if scale <= 0:
        return None
    _, rq = _q_coords(m.pix, ctr, best.e_mat)
    ext = _line_extension(m.pix, m.lin, ctr, ctr, rq, fit.thetas, fit.half_widths)
    return None if ext is None else ext / scale


def _verify_small(gray: NDArray[np.uint8], center: NDArray, e_mat0: NDArray,
                  spec: TargetSpec, cfg: PatternConfig, trace: list | None = None
                  ) -> Detection | None:
    """A small candidate (centre, ellipse E) as a Detection, or None: its pixels ->
    the model's size and shape search -> checks -> the detection."""
    a0 = float(np.max(np.linalg.svd(e_mat0, compute_uv=False)))
    reach = _SMALL_REACH_Q * a0 + _SMALL_REACH_PAD_PX
    win = _window(gray, center, reach, 5)
    if win is None:
        return _note(trace, "outside the image")
    m = _SmallModel(win, np.asarray(center, dtype=float), a0, reach, cfg)
    if m.ring.sum() < _SMALL_MIN_RING_PX:
        return _note(trace, "too few pixels")
    found = _small_search(m, center, spec, cfg, _blur(cfg), trace)
    if isinstance(found, str):
        return _note(trace, found)
    best, ctr = found
    why = _check_small(best, spec, cfg)
    if why is not None:
        return _note(trace, why)
    ext = _small_line_end(m, best, ctr)
    if ext is not None and ext > cfg.max_line_extension:
        return _note(trace, f"lines do not end at the rim ({ext:.2f})")
    e_mat = best.e_mat
    u = np.linalg.svd(e_mat)[0][:, 0]
    angle = math.degrees(math.atan2(u[1], u[0])) % 180.0
    bbox = _bbox_inside(ctr, e_mat, gray.shape)
    if bbox is None:
        return _note(trace, "not wholly inside the image")
    fit = best.fit
    _note(trace, f"ok small ncc {fit.ncc:.2f} disc {fit.disc_ratio:.2f} lines "
                 f"{fit.line_ratio:.2f} corner {fit.corner:.2f}")
    size = _size(gray, ctr, e_mat, angle, ctr, fit.thetas, spec, cfg, _blur(cfg), rough=True)
    return Detection(center_px=np.asarray(ctr, dtype=float), diameter_px=size.major_px,
                     axes_px=(size.major_px, size.minor_px), angle_deg=angle,
                     score=float(fit.ncc), bbox=bbox,
                     ellipse_center_px=np.asarray(ctr, dtype=float), center_method="lines",
                     diameter_sigma_px=size.sigma_px)
