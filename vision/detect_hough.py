"""Canny edges + circular Hough transform (thesis eqs. 4.1-4.3), through cv2.HoughCircles.

Every edge pixel votes for the centres (Sx, Sy) = (x_p + r cos t, y_p + r sin t) of the
circles of radius r through it (4.1, 4.2) in the accumulator H(Sx, Sy, r) (4.3); local
maxima above a vote threshold are circles. OpenCV's HOUGH_GRADIENT runs Canny itself and
only votes along each edge pixel's gradient, which is the same transform made cheaper.
The score of a circle is its edge support: the fraction of its rim lying on Canny edges.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from vision.detect_types import Detection, HoughConfig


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
    circles = cv2.HoughCircles(img, method, cfg.dp, min_dist, param1=cfg.canny_high,
                               param2=param2, minRadius=r_min, maxRadius=r_max)
    if circles is None:
        return []
    edges = cv2.dilate(cv2.Canny(img, cfg.canny_high / 2.0, cfg.canny_high),
                       np.ones((3, 3), np.uint8))
    out: list[Detection] = []
    t = np.linspace(0.0, 2.0 * math.pi, 72, endpoint=False)
    for cx, cy, r in circles.reshape(-1, circles.shape[-1])[:, :3]:
        u = np.clip(np.rint(cx + r * np.cos(t)).astype(int), 0, w - 1)
        v = np.clip(np.rint(cy + r * np.sin(t)).astype(int), 0, h - 1)
        if not r_keep[0] <= r <= r_keep[1]:
            continue
        support = float((edges[v, u] > 0).mean())
        if support < cfg.min_edge_support:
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
