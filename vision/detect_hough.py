"""Canny edges + circular Hough transform (thesis eqs. 4.1-4.3), through cv2.HoughCircles.

Every edge pixel votes for the centres (Sx, Sy) = (x_p + r cos t, y_p + r sin t) of the
circles of radius r through it (4.1, 4.2) in the accumulator H(Sx, Sy, r) (4.3); local
maxima above a vote threshold are circles. OpenCV's HOUGH_GRADIENT runs Canny itself and
only votes along each edge pixel's gradient, which is the same transform made cheaper.
The score of a circle is its edge support: the fraction of its rim lying on Canny edges.

Bounded work per frame: the transform's cost grows with the edge pixels times the radii
searched, and on texture or noise far more in its centre verification (candidates x edge
pixels). The centre threshold is raised to CHANCE_SIGMAS above the votes a cell gets by
chance, and when edges x radii exceed MAX_VOTES the search runs on the frame reduced by an
integer factor (the circles found are scaled back): a frame of uniform noise or dense
grass takes about as long as a clean one.
Implausible circles are rejected: a circle must be the boundary between two different
intensities -- the median grey just inside its rim must differ from
the median just outside by MIN_CONTRAST_DN and by MIN_CONTRAST_SIGMAS times the rings'
own noise (robust sigma), and at least MIN_PLAUSIBLE_SUPPORT of its rim must lie on
edges; noise and texture make "circles" that are not.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from vision.detect_types import Detection, HoughConfig

MAX_VOTES = 3_000_000        # edge pixels x radii searched (a 640x480 scene: ~1e6)
CHANCE_SIGMAS = 6.0          # centre votes above the chance level, in its Poisson sigmas
MAX_REDUCTION = 8
MIN_CONTRAST_DN = 10.0
MIN_CONTRAST_SIGMAS = 3.0
MIN_PLAUSIBLE_SUPPORT = 0.4   # rim share on edges: texture's chance circles reach ~0.3


def _rim_contrast(gray: NDArray[np.uint8], cx: float, cy: float, r: float) -> tuple[float, float]:
    """(|median inside - median outside| of the rings just inside and outside the rim,
    their pooled robust sigma), in grey levels."""
    h, w = gray.shape
    t = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
    rings = []
    for scales in ((0.6, 0.7, 0.8), (1.2, 1.3, 1.45)):
        rad = np.array(scales)[:, None] * r
        u = np.rint(cx + rad * np.cos(t)).astype(int).ravel()
        v = np.rint(cy + rad * np.sin(t)).astype(int).ravel()
        keep = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        rings.append(gray[v[keep], u[keep]].astype(float))
    inside, outside = rings
    if inside.size < 16 or outside.size < 16:
        return 0.0, math.inf
    med_in, med_out = float(np.median(inside)), float(np.median(outside))
    mad = np.median(np.abs(np.concatenate((inside - med_in, outside - med_out))))
    return abs(med_in - med_out), 1.4826 * float(mad)


def detect_hough(gray: NDArray[np.uint8], cfg: HoughConfig,
                 expected_diameter_px: float | None = None) -> list[Detection]:
    h, w = gray.shape
    img = cv2.medianBlur(gray, cfg.median_blur_px) if cfg.median_blur_px else gray
    r_keep = (0.0, math.inf)
    if expected_diameter_px is not None and expected_diameter_px > 0:
        # OpenCV's radius estimate misses circles when the range is narrow: search twice as
        # wide, then keep the radii within the tolerance
        r = expected_diameter_px / 2.0
        r_keep = (r * (1 - cfg.radius_tolerance), r * (1 + cfg.radius_tolerance))
        r_min = max(1, int(math.floor(r * (1 - 2 * cfg.radius_tolerance))))
        r_max = max(r_min + 1, int(math.ceil(r * (1 + 2 * cfg.radius_tolerance))))
    else:
        r_min = cfg.min_radius_px
        r_max = cfg.max_radius_px or max(r_min + 1, min(h, w) // 2)
    min_dist = cfg.min_dist_px or max(2.0, float(r_min))
    if cfg.method == "gradient_alt":
        method, param2 = cv2.HOUGH_GRADIENT_ALT, min(0.99, cfg.accumulator_threshold / 100.0)
    else:
        method, param2 = cv2.HOUGH_GRADIENT, cfg.accumulator_threshold
    canny = cv2.Canny(img, cfg.canny_high / 2.0, cfg.canny_high)
    # The work bound: the smallest integer reduction whose edges x radii fit MAX_VOTES
    # (texture keeps its edges when reduced, so each scale's edges are counted).
    k, small, small_edges = 1, img, canny
    while (np.count_nonzero(small_edges) * max(1, (r_max - r_min) // k) > MAX_VOTES
           and k < MAX_REDUCTION and min(h, w) // (k + 1) >= 16):
        k += 1
        small = cv2.resize(img, (w // k, h // k), interpolation=cv2.INTER_AREA)
        small_edges = cv2.Canny(small, cfg.canny_high / 2.0, cfg.canny_high)
    if method == cv2.HOUGH_GRADIENT:
        # Each edge pixel votes along its gradient over the radii searched: on texture the
        # mean votes per accumulator cell reach the threshold, every cell becomes a centre
        # candidate and the verification (candidates x edge pixels) explodes. Ask for
        # CHANCE_SIGMAS Poisson sigmas above that chance level (a clean frame: no change).
        sh, sw = small.shape
        chance = (2.0 * np.count_nonzero(small_edges) * max(1, (r_max - r_min) // k)
                  / (sw * sh / cfg.dp**2))
        param2 = max(param2, chance + CHANCE_SIGMAS * math.sqrt(chance))
    if k == 1:
        circles = cv2.HoughCircles(img, method, cfg.dp, min_dist, param1=cfg.canny_high,
                                   param2=param2, minRadius=r_min, maxRadius=r_max)
    else:  # a busy frame: search the reduced copy, scale the circles back
        circles = cv2.HoughCircles(small, method, cfg.dp, max(1.0, min_dist / k),
                                   param1=cfg.canny_high, param2=param2,
                                   minRadius=max(1, r_min // k), maxRadius=max(2, r_max // k))
        if circles is not None:
            circles = circles.reshape(-1, circles.shape[-1])[:, :3] * k
    if circles is None:
        return []
    edges = cv2.dilate(canny, np.ones((3, 3), np.uint8))
    out: list[Detection] = []
    t = np.linspace(0.0, 2.0 * math.pi, 72, endpoint=False)
    for cx, cy, r in circles.reshape(-1, circles.shape[-1])[:, :3]:
        u = np.clip(np.rint(cx + r * np.cos(t)).astype(int), 0, w - 1)
        v = np.clip(np.rint(cy + r * np.sin(t)).astype(int), 0, h - 1)
        if not r_keep[0] <= r <= r_keep[1]:
            continue
        support = float((edges[v, u] > 0).mean())
        if support < max(cfg.min_edge_support, MIN_PLAUSIBLE_SUPPORT):
            continue
        contrast, sigma = _rim_contrast(img, float(cx), float(cy), float(r))
        if contrast < max(MIN_CONTRAST_DN, MIN_CONTRAST_SIGMAS * sigma):
            continue
        c = np.array([float(cx), float(cy)])
        out.append(Detection(center_px=c, diameter_px=2.0 * float(r),
                             axes_px=(2.0 * float(r), 2.0 * float(r)), angle_deg=0.0,
                             score=support,
                             bbox=(float(cx - r), float(cy - r), float(cx + r), float(cy + r)),
                             ellipse_center_px=c.copy(), center_method="circle"))
        if len(out) >= cfg.max_candidates:
            break
    return out
