"""Cross-led candidates for the pattern detector: where the target's lines cross, found
from the pattern's own signature rather than from a dark mask.

The dark-mask candidates (particle analysis, eq. 4.4-4.6) need the disc to be darker than
a fraction of its local background, and whole: on a dark or textured photograph, or in
grass about as dark as the disc, or at 80-100 m where the blurred lines cover most of a
10 px disc, there is no such region. The crossing of n equally spaced lines is itself a
strong, rare signature: on any ring about it the brightness alternates 2n times, so the
2n-th angular harmonic of the ring holds much of the ring's variance, whatever the lines'
turn, the disc's darkness or the background.

Each level of an image pyramid covers one octave of disc sizes. The points looked at are
the maxima of the image smoothed at about the lines' width (the crossing is brighter than
the lines beside it) that stand out of the mean over the disc; about each, rings at
0.35-0.75 of the nominal radius are sampled (through an ellipse for oblique views: a
standing target turned about the vertical is narrower across than high) and their 2n-th
harmonic's amplitude (DN) times its share of the rings' variance ranks the candidates.
They go on to the detector's own verification, which decides.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from vision import detect_kernels as kn
from vision.detect_regions import Pyramid

# Disc diameters (px at a level) each pyramid level's filter is tuned to: one octave.
CROSS_LEVEL_D_LO_PX = 8.0
# Ellipse shapes looked for (minor / major axis; the minor axis horizontal, as a standing
# target turned about the vertical is seen by a level camera): round (to ~40 degrees of
# obliquity) and narrow (~55-70 degrees).
CROSS_AXIS_RATIOS = (1.0, 0.45)
CROSS_MIN_SHARE = 0.2       # the harmonic's share of the ring's variance, at least
# the harmonic's amplitude, at least (DN): a target that the verification can accept (disc
# under 0.6 of the background's light, lines over 1.1 of it) on a mid-grey background has
# lines ~30 DN over the disc, whose 4th harmonic on the rings is ~14 DN before blur; noise
# and plain grass peak at 4-6 DN, the bench's 100 m targets in high noise at 16-30 DN
CROSS_MIN_AMPLITUDE_DN = 10.0


@dataclass(frozen=True)
class CrossCandidate:
    """A place where the pattern's lines may cross: centre (full-resolution px), the
    nominal disc radius and axis ratio of the filter that found it, the 2n-th harmonic's
    amplitude (DN) and its share of the ring's variance, and their product (the rank)."""

    center_px: NDArray
    radius_px: float
    axis_ratio: float
    amplitude_dn: float
    share: float
    score: float


# Points looked at: maxima of the image smoothed at about the lines' width (the crossing is
# brighter than the lines either side of it) that stand out of a wider mean (the dark disc).
CROSS_SMOOTH_PER_RADIUS = 0.15   # the smoothing's sigma / the nominal radius
CROSS_BOX_HALF_PER_RADIUS = 1.0  # the mean about the point: a box of half-side this x the radius
CROSS_MIN_LIFT_DN = 10.0         # the smoothed centre above the wider mean, at least (DN)
CROSS_RING_RADII = (0.35, 0.55, 0.75)  # rings sampled about each point, radii
CROSS_RING_ANGLES = 16
# the points: maxima over this square (px at the level): within the disc (nominal radius
# ~5.7 px at every level), the crossing, lit by both lines, is the brightest
CROSS_PEAK_PX = 5
CROSS_PRE_SHARE_FRACTION = 0.5  # the middle ring alone: at least this much of the share


def _points(img: NDArray[np.uint8], radius_px: float, ratios: tuple[float, ...]
            ) -> list[NDArray[np.float64]]:
    """For each axis ratio, the (N, 2) points (px of `img`) where lines may cross on a
    disc of `radius_px`: maxima of the smoothed image that stand `CROSS_MIN_LIFT_DN` above
    the mean over the disc's ellipse (a box of its size: cheap). The lift test first, over
    the image; the maximum test only on the ~1 % of pixels that pass it (compiled:
    vision.detect_kernels.local_peaks), not a dilation and two more passes over the whole
    image (`_points_numpy`, the same points in the same order)."""
    # (each filter into the same two images: a fresh 1.2 MB image a step costs its page
    # faults, ~0.17 of this function's time at 1280 x 960)
    sm = np.empty_like(img)
    lift = np.empty_like(img)
    out = []
    for ratio in ratios:
        sigma, k_x, k_y = _smoothing(radius_px, ratio)
        if ratio < 1.0:  # (why: `_points_numpy`)
            cv2.GaussianBlur(img, (0, 0), sigmaX=sigma, sigmaY=sigma / ratio, dst=sm)
        else:
            cv2.GaussianBlur(img, (0, 0), sigma, dst=sm)
        cv2.blur(img, (k_x, k_y), dst=lift)
        cv2.subtract(sm, lift, dst=lift)
        nz = cv2.findNonZero(cv2.compare(lift, CROSS_MIN_LIFT_DN, cv2.CMP_GT, dst=lift))
        out.append(np.zeros((0, 2)) if nz is None
                   else kn.local_peaks(sm, nz.reshape(-1, 2), CROSS_PEAK_PX // 2))
    return out


def _points_numpy(img: NDArray[np.uint8], radius_px: float, ratios: tuple[float, ...]
            ) -> list[NDArray[np.float64]]:
    """`_points` with OpenCV's whole-image filters: the maxima (a dilation) and the lift
    test each over the whole image."""
    sigma = max(0.6, CROSS_SMOOTH_PER_RADIUS * radius_px)
    sm = cv2.GaussianBlur(img, (0, 0), sigma)
    k = CROSS_PEAK_PX
    peak = cv2.compare(sm, cv2.dilate(sm, np.ones((k, k), np.uint8)), cv2.CMP_GE)
    out = []
    for ratio in ratios:
        if ratio < 1.0:
            # a narrow disc's lines run near the vertical (the view squeezes their
            # across-part by the ratio), so along them the crossing's lift is flat and
            # noise puts the maximum a pixel or two up or down the lines, where the
            # rings' harmonic is lost (share 0.01 against 0.24 at the crossing on a 50 m
            # disc at 60 degrees); smoothed as the disc is stretched (sigma / ratio
            # vertically) the maximum is the crossing
            sm = cv2.GaussianBlur(img, (0, 0), sigmaX=sigma, sigmaY=sigma / ratio)
            peak = cv2.compare(sm, cv2.dilate(sm, np.ones((k, k), np.uint8)), cv2.CMP_GE)
        k_y = max(3, int(round(2.0 * CROSS_BOX_HALF_PER_RADIUS * radius_px)) | 1)
        k_x = max(3, int(round(ratio * k_y)) | 1)
        lift = cv2.subtract(sm, cv2.blur(img, (k_x, k_y)))
        nz = cv2.findNonZero(cv2.bitwise_and(peak, cv2.compare(lift, CROSS_MIN_LIFT_DN,
                                                               cv2.CMP_GT)))
        out.append(np.zeros((0, 2)) if nz is None else nz.reshape(-1, 2).astype(np.float64))
    return out


# The small path's coarse-to-fine search (full-resolution level, round shape only): the whole
# image is looked at on the 2x-reduced level, a quarter of the pixels, and the full-resolution
# tests of `_points` run only in small windows about the coarse places that pass. (At
# 1280 x 960 the full-resolution pass was ~4.8 of the 5.2 ms by which target-free frames were
# slower than frames with a target.) The coarse tests are the same two as the fine ones
# (lift over the box mean, then the crossing's angular harmonic), each with thresholds well
# under what the full-resolution search's candidates read there: the largest coarse lift
# within a coarse pixel of a candidate read 10 and more (a 100 m disc in high noise, dev seed
# 115 at 640 x 480; 14 and more on dev seed 34's target-free frames at 1280 x 960), the outer
# ring's harmonic 5.2 DN and share 0.093 and more (dev seed 115's 269 candidates). Not
# provably weaker (a mean over 2 x 2 pixels can hide a one-pixel peak): what it keeps is
# measured, not assumed.
COARSE_MIN_LIFT_DN = 6.0       # the coarse smoothed point above its box mean, over (DN)
COARSE_RING_RADII = (0.75,)    # at the coarse level only the outer ring resolves the lines
COARSE_MIN_AMPLITUDE_DN = 3.5  # its harmonic's amplitude, at least (DN)
COARSE_MIN_SHARE = 0.06        # and its share of the ring's variance, at least
# the full-resolution pixels each coarse pass stands for: its own 2 x 2 and one either side
# (the full-resolution maximum need not fall in the coarse pixel that passes)
_FINE_BLOCK_PX = 4
# above the full-resolution level, the round shape coarse to fine on levels of this many
# pixels at least (and the narrow pass, `NARROW_COARSE_*`): at 1280 x 960 the level of
# 16-32 px discs is 640 x 480, the size of the small path's full-resolution level at 640 x
# 480, and the crossing-led search's whole-level filters (that level's, the narrow pass's
# on 1280 x 480) were ~4 ms of a target-free frame; the level's disc is the small path's
# (8-16 px), so are the coarse tests. (At 640 x 480 no level but the small path's is this
# large: nothing changes there.)
COARSE_FIRST_MIN_LEVEL_PX = 640 * 480
_FINE_GRID = 64  # windows a row of the mosaic they are filtered in (one OpenCV call each)
_REMAP_MAX_ROWS = 32000


def _points_coarse_first(img: NDArray[np.uint8], coarse: NDArray[np.uint8],
                         radius_px: float, harmonic: int, ratio: float = 1.0,
                         min_lift_dn: float = COARSE_MIN_LIFT_DN,
                         min_share: float = COARSE_MIN_SHARE) -> NDArray[np.float64]:
    """`_points(img, radius_px, (ratio,))`'s points near where the 2x-reduced level `coarse`
    passes the coarse tests (`COARSE_*`, through the same ellipse; the lift over
    `min_lift_dn`, the share `min_share` at least): the (N, 2) points in
    raster order, each as `_points` finds it (the fine tests are `_points`' own, on windows
    cut from the image with OpenCV's border, so a point inside a window is found to the
    bit)."""
    sigma, k_x, k_y = _smoothing(radius_px, ratio)
    sigma1 = max(0.6, 0.5 * sigma)
    sm1 = cv2.GaussianBlur(coarse, (0, 0), sigmaX=sigma1, sigmaY=sigma1 / ratio) \
        if ratio < 1.0 else cv2.GaussianBlur(coarse, (0, 0), sigma1)
    lift1 = cv2.subtract(sm1, cv2.blur(coarse, (max(3, (k_x // 2) | 1),
                                                max(3, (k_y // 2) | 1))))
    nz = cv2.findNonZero(cv2.compare(lift1, min_lift_dn, cv2.CMP_GT, dst=lift1))
    if nz is None:
        return np.zeros((0, 2))
    q = nz.reshape(-1, 2).astype(np.float64)
    keep = np.empty(len(q), bool)
    for lo in range(0, len(q), _REMAP_MAX_ROWS):  # (cv2.remap's maps: under 32767 rows)
        amp, share = _ring_harmonic(coarse, q[lo:lo + _REMAP_MAX_ROWS], 0.5 * radius_px,
                                    ratio, harmonic, COARSE_RING_RADII)
        keep[lo:lo + _REMAP_MAX_ROWS] = (amp >= COARSE_MIN_AMPLITUDE_DN) \
            & (share >= min_share)
    q = q[keep].astype(np.int64)
    if not len(q):
        return np.zeros((0, 2))
    return _fine_points(img, q, radius_px, ratio)


def _smoothing(radius_px: float, ratio: float) -> tuple[float, int, int]:
    """`_points`' smoothing sigma (px, across; sigma / ratio along the major axis) and its
    box's sides (x, y px) for a disc of `radius_px` and axis `ratio`."""
    sigma = max(0.6, CROSS_SMOOTH_PER_RADIUS * radius_px)
    k_y = max(3, int(round(2.0 * CROSS_BOX_HALF_PER_RADIUS * radius_px)) | 1)
    return sigma, max(3, int(round(ratio * k_y)) | 1), k_y


def _fine_geometry(radius_px: float, ratio: float = 1.0
                   ) -> tuple[float, int, int, int, int]:
    """The fine tests' smoothing sigma and box (x, y px), and the windows' margin and side
    (px) about each coarse pass's block: the box's half side; the Gaussian's 3 sigma (along
    the major axis) rounded plus the maximum test's half square is no more."""
    sigma, k_x, k_y = _smoothing(radius_px, ratio)
    margin = max(k_y // 2, int(math.ceil(3.0 * sigma / min(1.0, ratio))) + CROSS_PEAK_PX // 2)
    return sigma, k_x, k_y, margin, _FINE_BLOCK_PX + 2 * margin


def _fine_smoothed(mosaic: NDArray[np.uint8], sigma: float, ratio: float, k_x: int,
                   k_y: int) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """`_points`' two filters of `mosaic`: the smoothed image and its lift over the box
    mean."""
    sm = cv2.GaussianBlur(mosaic, (0, 0), sigmaX=sigma, sigmaY=sigma / ratio) \
        if ratio < 1.0 else cv2.GaussianBlur(mosaic, (0, 0), sigma)
    return sm, cv2.subtract(sm, cv2.blur(mosaic, (k_x, k_y)))


def _fine_points(img: NDArray[np.uint8], q: NDArray[np.int64], radius_px: float,
                 ratio: float = 1.0) -> NDArray[np.float64]:
    """`_points`' tests (a disc of `radius_px` and axis `ratio`) on the full-resolution
    blocks of the coarse pixels `q` (N, 2: x, y at the 2x-reduced level) that passed: the
    (M, 2) points in raster order. The windows are cut (OpenCV's border where they cross
    the image's edge) and tiled into one mosaic, filtered by one OpenCV call each, and the
    blocks' lift and maximum tests read off it, compiled (vision.detect_kernels.window_mosaic,
    mosaic_peaks): `_fine_points_numpy`'s points, without its bordered copy of the whole
    frame (~0.2 ms at 1280 x 960) and its index arrays."""
    sigma, k_x, k_y, margin, w = _fine_geometry(radius_px, ratio)
    x0 = np.ascontiguousarray(2 * q[:, 0] - 1)  # the blocks' first pixels
    y0 = np.ascontiguousarray(2 * q[:, 1] - 1)
    cols = min(len(q), _FINE_GRID)
    mosaic = kn.window_mosaic(np.ascontiguousarray(img), x0, y0, margin, w, cols)
    sm, lift = _fine_smoothed(mosaic, sigma, ratio, k_x, k_y)
    h_img, w_img = img.shape
    return kn.mosaic_peaks(lift, sm, x0, y0, margin, w, cols, _FINE_BLOCK_PX, h_img, w_img,
                           CROSS_MIN_LIFT_DN, CROSS_PEAK_PX // 2)


def _fine_points_numpy(img: NDArray[np.uint8], q: NDArray[np.int64], radius_px: float,
                       ratio: float = 1.0) -> NDArray[np.float64]:
    """`_fine_points` with numpy's gathers over a bordered copy of the frame."""
    sigma, k_x, k_y, margin, w = _fine_geometry(radius_px, ratio)
    pad = margin + 1
    # (OpenCV's default border, reflected without the edge pixel: a window over the edge
    # is filtered as the whole image is, and the maximum test's reflected neighbours are
    # pixels it looks at anyway)
    padded = cv2.copyMakeBorder(img, pad, pad + 1, pad, pad + 1, cv2.BORDER_REFLECT_101)
    x0, y0 = 2 * q[:, 0] - 1, 2 * q[:, 1] - 1  # the blocks' first pixels
    n = len(q)
    cols = min(n, _FINE_GRID)
    rows = -(-n // cols)
    wins = np.zeros((rows * cols, w, w), np.uint8)
    wins[:n] = np.lib.stride_tricks.sliding_window_view(padded, (w, w))[
        y0 - margin + pad, x0 - margin + pad]
    mosaic = np.ascontiguousarray(wins.reshape(rows, cols, w, w).transpose(0, 2, 1, 3)
                                  ).reshape(rows * w, cols * w)
    sm, lift = _fine_smoothed(mosaic, sigma, ratio, k_x, k_y)
    b = np.arange(_FINE_BLOCK_PX)
    ix = x0[:, None, None] + b[None, None, :]  # [window, row, col] image coordinates
    iy = y0[:, None, None] + b[None, :, None]
    my = (np.arange(n) // cols)[:, None, None] * w + margin + b[None, :, None]
    mx = (np.arange(n) % cols)[:, None, None] * w + margin + b[None, None, :]
    ix, iy = np.broadcast_to(ix, (n,) + (_FINE_BLOCK_PX,) * 2), \
        np.broadcast_to(iy, (n,) + (_FINE_BLOCK_PX,) * 2)
    mx, my = np.broadcast_to(mx, ix.shape), np.broadcast_to(my, ix.shape)
    h_img, w_img = img.shape
    ok = (ix >= 0) & (ix < w_img) & (iy >= 0) & (iy < h_img) & (lift[my, mx] > CROSS_MIN_LIFT_DN)
    if not ok.any():
        return np.zeros((0, 2))
    pk = kn.local_peaks(sm, np.column_stack((mx[ok], my[ok])), CROSS_PEAK_PX // 2)
    if not len(pk):
        return np.zeros((0, 2))
    pm = pk.astype(np.int64)
    i = (pm[:, 1] // w) * cols + pm[:, 0] // w
    px = pm[:, 0] - (i % cols) * w - margin + x0[i]
    py = pm[:, 1] - (i // cols) * w - margin + y0[i]
    lin = np.unique(py * w_img + px)  # (blocks overlap: each point once, in raster order)
    return np.column_stack((lin % w_img, lin // w_img)).astype(np.float64)


@functools.lru_cache(maxsize=32)
def _ring_tables(radii: tuple[float, ...], harmonic: int
                 ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The rings' sample offsets in units of the radius (cos, sin: x and y) and the
    harmonic's cos and sin at each sample (float32)."""
    t = np.linspace(0.0, 2.0 * math.pi, CROSS_RING_ANGLES, endpoint=False)
    rho = np.repeat(np.asarray(radii), CROSS_RING_ANGLES)
    tt = np.tile(t, len(radii))
    return (rho * np.cos(tt), rho * np.sin(tt), np.cos(harmonic * tt).astype(np.float32),
            np.sin(harmonic * tt).astype(np.float32))


def _ring_harmonic(img: NDArray[np.uint8], pts: NDArray, radius_px: float, ratio: float,
                   harmonic: int, radii: tuple[float, ...]) -> tuple[NDArray, NDArray]:
    """The `harmonic`-th angular harmonic on rings of `radii` (fractions of `radius_px`)
    about each point, through the ellipse of `ratio` (minor axis horizontal): its amplitude
    (DN) and its share of the rings' variance (each ring about its own mean). The maps and
    the harmonic compiled (vision.detect_kernels.ring_maps, ring_harmonic), the sampling
    OpenCV's: `_ring_harmonic_numpy`'s values to the bit."""
    if not len(pts):  # (cv2.remap refuses empty maps)
        return np.zeros(0, np.float32), np.zeros(0, np.float32)
    ox, oy, cos_k, sin_k = _ring_tables(radii, harmonic)
    mx, my = kn.ring_maps(np.ascontiguousarray(pts, dtype=np.float64),
                          float(ratio * radius_px), float(radius_px), ox, oy)
    ring = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return kn.ring_harmonic(ring, cos_k, sin_k, CROSS_RING_ANGLES)


def _ring_harmonic_numpy(img: NDArray[np.uint8], pts: NDArray, radius_px: float,
                         ratio: float, harmonic: int, radii: tuple[float, ...]
                         ) -> tuple[NDArray, NDArray]:
    """`_ring_harmonic` in numpy."""
    ox, oy, cos_k, sin_k = _ring_tables(radii, harmonic)
    mx = (pts[:, 0:1] + (ratio * radius_px) * ox[None, :]).astype(np.float32)
    my = (pts[:, 1:2] + radius_px * oy[None, :]).astype(np.float32)
    ring = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    ring = ring.astype(np.float32).reshape(len(pts), len(radii), CROSS_RING_ANGLES)
    # (np.mean's value, its sum over the count, without its call's overhead)
    ring -= ring.sum(axis=2, keepdims=True) / CROSS_RING_ANGLES
    ring = ring.reshape(len(pts), -1)
    n = ring.shape[1]
    # (elementwise, not a matrix product: BLAS may start threads for it)
    re = np.sum(ring * cos_k, axis=1)
    im = np.sum(ring * sin_k, axis=1)
    power = np.sum(ring * ring, axis=1) + np.float32(1e-6)
    f2 = re * re + im * im
    return 2.0 * np.sqrt(f2) / n, 2.0 * f2 / (n * power)


def _refined(img: NDArray[np.uint8], pts: NDArray, radius_px: float, ratio: float,
             harmonic: int) -> NDArray:
    """The points moved to the peak of the harmonic's amplitude times share, a parabola
    through it and its 3 x 3 neighbours in x and in y (within half a pixel): the small-disc
    verification starts from the centre it is given, and a pixel off costs it the target."""
    if not len(pts):
        return pts
    grid = (pts[:, None, :] + _REFINE_OFFSETS[None, :, :]).reshape(-1, 2)
    amp, share = _ring_harmonic(img, grid, radius_px, ratio, harmonic, CROSS_RING_RADII)
    # (compiled: vision.detect_kernels.refined_points, `_refined_numpy`'s vertices, the
    # same float32 steps, instead of ~15 numpy calls on a few points)
    return kn.refined_points(np.ascontiguousarray(pts, dtype=np.float64), amp, share)


_REFINE_OFFSETS = np.array([(dx, dy) for dy in (-1.0, 0.0, 1.0) for dx in (-1.0, 0.0, 1.0)])
_REFINE_OFFSETS.setflags(write=False)  # (the 3 x 3 neighbours, rows of dy: made once)


def _refined_numpy(img: NDArray[np.uint8], pts: NDArray, radius_px: float, ratio: float,
                   harmonic: int) -> NDArray:
    """`_refined` in numpy (the reference of its kernel's test)."""
    if not len(pts):
        return pts
    grid = (pts[:, None, :] + _REFINE_OFFSETS[None, :, :]).reshape(-1, 2)
    amp, share = _ring_harmonic(img, grid, radius_px, ratio, harmonic, CROSS_RING_RADII)
    s = (amp * share).reshape(len(pts), 3, 3)  # [point, dy, dx]

    def vertex(a: NDArray, b: NDArray, c: NDArray) -> NDArray:
        den = a - 2.0 * b + c
        return np.where(den < 0, np.clip(0.5 * (a - c) / np.where(den < 0, den, -1.0),
                                         -0.5, 0.5), 0.0)
    dx = vertex(s[:, 1, 0], s[:, 1, 1], s[:, 1, 2])
    dy = vertex(s[:, 0, 1], s[:, 1, 1], s[:, 2, 1])
    return pts + np.column_stack((dx, dy))


def _strongest(img: NDArray[np.uint8], pts: NDArray, radius_px: float, ratio: float,
               harmonic: int, min_share: float, max_count: int
               ) -> list[tuple[NDArray, float, float, float]]:
    """Of the points (px of `img`) where lines may cross on a disc of `radius_px` and
    `ratio`, the `max_count` of the strongest harmonic (amplitude x share) with an amplitude
    of CROSS_MIN_AMPLITUDE_DN and a share of `min_share` at least, best first, each as
    (refined point, amplitude DN, share, their product)."""
    if not len(pts):
        return []
    # the middle ring first (cheap; most points fail it), then all of them
    amp, share = _ring_harmonic(img, pts, radius_px, ratio, harmonic, CROSS_RING_RADII[1:2])
    pts = pts[(amp >= CROSS_MIN_AMPLITUDE_DN) & (share >= CROSS_PRE_SHARE_FRACTION * min_share)]
    if not len(pts):
        return []
    amp, share = _ring_harmonic(img, pts, radius_px, ratio, harmonic, CROSS_RING_RADII)
    score = amp * share
    ok = np.nonzero((amp >= CROSS_MIN_AMPLITUDE_DN) & (share >= min_share))[0]
    top = ok[np.argsort(-score[ok])][:max_count]
    return [(p, float(amp[i]), float(share[i]), float(score[i])) for i, p in
            zip(top, _refined(img, pts[top], radius_px, ratio, harmonic), strict=True)]


def cross_candidates(gray: NDArray[np.uint8], d_min_px: float, d_max_px: float,
                     line_count: int, max_count: int,
                     ratios: tuple[float, ...] = CROSS_AXIS_RATIOS,
                     min_share: float = CROSS_MIN_SHARE,
                     pyramid: Pyramid | None = None,
                     coarse_first: bool = False,
                     coarse_min_lift_dn: float = COARSE_MIN_LIFT_DN) -> list[CrossCandidate]:
    """The strongest places where `line_count` lines may cross on a disc of `d_min_px`..
    `d_max_px` px, best first, at most `max_count` per pyramid level and shape; the
    harmonic's share of the rings' variance at least `min_share`. `pyramid`: `gray`'s,
    if made already (vision.detect_regions.find_regions': the same levels).
    `coarse_first`: the round shape's points by `_points_coarse_first` on the
    full-resolution level and on levels of COARSE_FIRST_MIN_LEVEL_PX or more (not to the
    bit `_points`' points: the measured few it misses), its coarse lift over
    `coarse_min_lift_dn`."""
    harmonic = 2 * max(1, line_count)
    out: list[CrossCandidate] = []
    pyramid = pyramid or Pyramid(gray)
    level = 0
    img = gray
    scale = 1
    while min(img.shape) >= 16:
        d_lo = CROSS_LEVEL_D_LO_PX * scale
        if d_lo >= d_max_px:
            break
        if 2.0 * d_lo > d_min_px:
            # the octave's nominal disc, limited to the sizes asked for
            d_nom = math.sqrt(max(d_lo, d_min_px) * min(2.0 * d_lo, d_max_px))
            r_level = 0.5 * d_nom / scale
            # (at full resolution, discs of 8-16 px: narrow ones are beyond the detector's
            # scope, and their lines under a pixel wide)
            shapes = ratios if scale > 1 else ratios[:1]
            if coarse_first and shapes[0] == 1.0 \
                    and (scale == 1 or img.size >= COARSE_FIRST_MIN_LEVEL_PX):
                found = [_points_coarse_first(img, pyramid.level(level + 1), r_level,
                                              harmonic, min_lift_dn=coarse_min_lift_dn)] \
                    + _points(img, r_level, shapes[1:])
            else:
                found = _points(img, r_level, shapes)
            for ratio, pts in zip(shapes, found, strict=True):
                for p, amp, share, score in _strongest(img, pts, r_level, ratio, harmonic,
                                                       min_share, max_count):
                    c = (p + 0.5) * scale - 0.5
                    out.append(CrossCandidate(c, 0.5 * d_nom, ratio, amp, share, score))
        if 2.0 * d_lo >= d_max_px:
            break  # (the next level's octave is past the sizes asked for: no resize)
        level += 1
        img = pyramid.level(level)
        scale *= 2
    out.sort(key=lambda c: -c.score)
    return out


# Narrow discs of 16-24 px (a 50 m target at 55-70 degrees, 19 x 6-9 px at 640 x 480): at
# the pyramid level of their octave they are ~3 px across, and their lines, within a pixel
# of the vertical axis of each other on the rings, are averaged away (at the truth, on the
# misses of development seeds 41/42/51/61: 4th harmonic 8-15 DN with a share of 0.15-0.3,
# under the candidates' bounds; through the same rings at full resolution 17-40 DN, 0.3-0.8).
# Their lines run near the vertical, so the rows (not the columns) can be halved: the disc
# is then ~10 x 6 px, and the crossing filter runs on it as on a pyramid level.
CROSS_NARROW_D_PX = (16.0, 24.0)  # the disc sizes (diameter, px) looked for this way
CROSS_NARROW_RATIO = 0.65  # the filter's axis ratio on the halved rows (0.33 in the image)
# On halved rows of COARSE_FIRST_MIN_LEVEL_PX or more (1280 x 960), coarse to fine as the
# round shape, on the halved rows' 2x reduction, where the disc is 4-6 x 3-4 px: the coarse
# tests' lift and share lower than the round shape's: the whole-level search's top-4
# candidates at 1280 x 960 (dev seed 1206's 288 targets at 50-100 m / 60 degrees, seed
# 1202's 180 frames, 120 of them target-free: 557 candidates, 258 at a target) read on the
# coarse pixels about them; with these bounds 7 fail, none at a target (with the round
# shape's 6 DN / 0.06, 35 and 4)
NARROW_COARSE_MIN_LIFT_DN = 4.0
NARROW_COARSE_MIN_SHARE = 0.04


def narrow_cross_candidates(gray: NDArray[np.uint8], d_min_px: float, d_max_px: float,
                            line_count: int, max_count: int,
                            min_share: float = CROSS_MIN_SHARE) -> list[CrossCandidate]:
    """`cross_candidates` for narrow discs of CROSS_NARROW_D_PX (within `d_min_px`..
    `d_max_px`), the image's rows halved (each pair's mean) and its columns kept: at most
    `max_count`, best first."""
    d_lo, d_hi = max(d_min_px, CROSS_NARROW_D_PX[0]), min(d_max_px, CROSS_NARROW_D_PX[1])
    h = gray.shape[0] // 2 * 2
    if d_hi <= d_lo or h < 32:
        return []
    d_nom = math.sqrt(d_lo * d_hi)
    r_rows = 0.25 * d_nom  # (the radius in the halved rows: the major axis is vertical)
    # (each pair of rows' mean, cv2.addWeighted(even, 0.5, odd, 0.5, 0)'s, compiled:
    # vision.detect_kernels.halved_rows)
    rows = kn.halved_rows(gray)
    if rows.size >= COARSE_FIRST_MIN_LEVEL_PX:
        coarse = cv2.resize(rows, (rows.shape[1] // 2, rows.shape[0] // 2),
                            interpolation=cv2.INTER_AREA)
        pts = _points_coarse_first(rows, coarse, r_rows, 2 * max(1, line_count),
                                   CROSS_NARROW_RATIO, NARROW_COARSE_MIN_LIFT_DN,
                                   NARROW_COARSE_MIN_SHARE)
    else:
        pts = _points(rows, r_rows, (CROSS_NARROW_RATIO,))[0]
    harmonic = 2 * max(1, line_count)
    out = []
    for p, amp, share, score in _strongest(rows, pts, r_rows, CROSS_NARROW_RATIO, harmonic,
                                           min_share, max_count):
        c = np.array([p[0], 2.0 * p[1] + 0.5])  # (row k's centre is at 2k + 0.5)
        out.append(CrossCandidate(c, 0.5 * d_nom, 0.5 * CROSS_NARROW_RATIO, amp, share,
                                  score))
    return out
