"""Pattern matching for the disc-with-crossing-lines target (thesis ch. 4, Fig. 4.5).

1. Threshold (eq. 4.4): a pixel is "dark" if at or below T. T is fixed, or Otsu's, or
   (default) a fraction of the local mean brightness, which follows the sky/grass split
   and exposure changes.
2. Particle analysis: connected dark regions with their area and bounding box (the
   region count of eq. 4.5 is what connected-component labelling returns), aspect ratio
   w/h (eq. 4.6) and fill, filtered to plausible discs. The bright lines cut the dark
   disc into sectors, so the dark mask is first closed with a square a little wider
   than the lines at each scale of interest (on a reduced image for the large scales).
3. For each surviving region: the ellipse from its (grey-level refined) moments; the
   template (the target seen through that ellipse, i.e. scaled and warped to the region,
   which handles oblique views) with the lines' orientation taken from the 2n-th
   angular harmonic of the brightness; then the normalised cross-correlation (eq. 4.7)
   of the image with the template, over the rim (the disc's outline) and over the disc
   (the lines), each above its threshold. A plain black disc fails the second.
4. The centre is the crossing of the lines, fitted by least squares to the grey levels
   inside the disc (the line positions and angles of a blurred-bar model); the diameter
   is the major axis of the refined ellipse.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from vision.detect import Detection, PatternConfig
from vision.target import TargetSpec

_CLOSING_SIZES = (1, 3, 5, 9, 15, 25, 41, 69, 115)


def dark_mask(gray: NDArray[np.uint8], cfg: PatternConfig,
              full_width_px: int | None = None) -> NDArray[np.uint8]:
    """Eq. 4.4: 1 where the pixel is dark (at or below the threshold), else 0."""
    if cfg.threshold == "fixed":
        return (gray <= cfg.fixed_threshold_dn).astype(np.uint8)
    if cfg.threshold == "otsu":
        _, mask = cv2.threshold(gray, 0, 1, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
        return mask
    width = full_width_px or gray.shape[1]
    win = max(15, int(cfg.local_window_frac * width) | 1)
    mean = cv2.blur(gray, (win, win), borderType=cv2.BORDER_REFLECT)
    return (gray.astype(np.float32) < np.float32(cfg.local_ratio) * mean).astype(np.uint8)


def _scales(f_line: float, d_min: float, d_max: float) -> list[tuple[int, float, float]]:
    """(closing size, min diameter, max diameter) per scale: size k closes lines of width
    f*D when f*D + 2 <= k, and is not used for discs whose lines need less than half k."""
    if f_line <= 0:
        return [(1, d_min, d_max), (3, d_min, d_max)]
    out = []
    for k in _CLOSING_SIZES:
        hi = (k - 2.0) / f_line if k > 1 else 0.0
        lo = ((k - 1) / 2.0 - 2.0) / f_line
        lo, hi = max(lo, d_min), min(hi, d_max)
        if hi >= lo and hi > 0:
            out.append((k, lo, hi))
    return out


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


def _regions(mask: NDArray[np.uint8], cfg: PatternConfig, f_line: float,
             d_min: float, d_max: float) -> list[_Region]:
    out: list[_Region] = []
    h, w = mask.shape
    for k, lo, hi in _scales(f_line, d_min, d_max):
        # large closings run on a reduced mask: same regions, a fraction of the cost
        level = 0
        while k / (2 ** (level + 1)) >= 3 and lo / (2 ** (level + 1)) >= 8:
            level += 1
        s = 2 ** level
        m = mask
        if s > 1:
            m = cv2.resize(mask * np.uint8(255), (w // s, h // s), interpolation=cv2.INTER_AREA)
            m = (m >= 128).astype(np.uint8)
        ks = max(1, int(round(k / s)) | 1)
        if ks > 1:
            m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((ks, ks), np.uint8))
        n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        if n <= 1:
            continue
        st = stats[1:].astype(np.float64)
        bw, bh, area = st[:, 2], st[:, 3], st[:, 4]
        size = np.maximum(bw, bh) * s
        ar = bw / bh  # eq. 4.6
        fill = area / (bw * bh)
        keep = ((size >= lo) & (size <= hi) & (ar >= cfg.aspect_ratio_min)
                & (ar <= cfg.aspect_ratio_max) & (fill >= cfg.bbox_fill_min)
                & (fill <= cfg.bbox_fill_max) & (bw >= 3 / s) & (bh >= 3 / s))
        for i in np.nonzero(keep)[0]:
            x, y, bwi, bhi = (int(v) for v in stats[i + 1, :4])
            sub = (labels[y:y + bhi, x:x + bwi] == i + 1).astype(np.uint8)
            mo = cv2.moments(sub, binaryImage=True)
            m00 = mo["m00"]
            if m00 <= 0:
                continue
            cov = np.array([[mo["mu20"], mo["mu11"]], [mo["mu11"], mo["mu02"]]]) / m00
            lam = np.linalg.eigvalsh(cov)
            if lam[0] <= 0:
                continue
            a, b = 2.0 * math.sqrt(lam[1]), 2.0 * math.sqrt(lam[0])
            if b / a < cfg.min_axis_ratio * 0.8:
                continue
            ell_fill = m00 / (math.pi * a * b)
            if not 0.75 <= ell_fill <= 1.12:
                continue
            # pixel (x, y) of the reduced mask covers full-res pixels s*x .. s*x + s - 1
            cx = (x + mo["m10"] / m00 + 0.5) * s - 0.5
            cy = (y + mo["m01"] / m00 + 0.5) * s - 0.5
            out.append(_Region(np.array([cx, cy]), cov * s * s,
                               (x * s, y * s, (x + bwi) * s, (y + bhi) * s),
                               abs(ell_fill - 1.0)))
    return out


def _dedupe(regions: list[_Region]) -> list[_Region]:
    regions = sorted(regions, key=lambda r: r.shape_cost)
    kept: list[_Region] = []
    for r in regions:
        rad = 2.0 * math.sqrt(max(np.linalg.eigvalsh(r.cov)[0], 1e-9))
        if all(np.hypot(*(r.center - q.center)) > 0.3 * rad
               or abs(math.log(np.trace(r.cov) / np.trace(q.cov))) > 0.5 for q in kept):
            kept.append(r)
    return kept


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


def _lines_model(pts: NDArray, c: NDArray, thetas: NDArray, half_widths: NDArray,
                 sigma: float) -> NDArray:
    miss = np.ones(len(pts))
    d = pts - c
    for th, hw in zip(thetas, half_widths, strict=True):
        dist = -math.sin(th) * d[:, 0] + math.cos(th) * d[:, 1]
        miss *= 1.0 - _bar_profile(dist, hw, sigma)
    return 1.0 - miss


def _fit_lines(pts: NDArray, g: NDArray, c0: NDArray, thetas0: NDArray, half_widths: NDArray,
               sigma: float, iterations: int) -> tuple[NDArray, NDArray, float]:
    """Least-squares fit of the crossing point and line angles to the grey levels:
    g ~ alpha + beta * lines(c, thetas). Returns (centre, angles, beta)."""
    x = np.concatenate((c0, thetas0))
    basis_one = np.ones(len(pts))

    def residual(p: NDArray) -> tuple[NDArray, float]:
        m = _lines_model(pts, p[:2], p[2:], half_widths, sigma)
        a_mat = np.column_stack((basis_one, m))
        coef, *_ = np.linalg.lstsq(a_mat, g, rcond=None)
        return g - a_mat @ coef, float(coef[1])

    r, beta = residual(x)
    cost = float(r @ r)
    lam = 1e-3
    steps = np.array([0.05, 0.05] + [0.005] * len(thetas0))
    for _ in range(iterations):
        jac = np.empty((len(r), len(x)))
        for j in range(len(x)):
            xp = x.copy()
            xp[j] += steps[j]
            jac[:, j] = (residual(xp)[0] - r) / steps[j]
        jtj = jac.T @ jac
        grad = jac.T @ r
        improved = False
        for _ in range(4):
            try:
                delta = -np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), grad)
            except np.linalg.LinAlgError:
                break
            xn = x + delta
            rn, bn = residual(xn)
            cn = float(rn @ rn)
            if cn < cost:
                x, r, cost, beta = xn, rn, cn, bn
                lam = max(lam / 3.0, 1e-6)
                improved = True
                break
            lam *= 10.0
        if not improved or np.all(np.abs(delta[:2]) < 1e-3):
            break
    return x[:2], x[2:], beta


def _verify(grayf: NDArray[np.float32], region: _Region, spec: TargetSpec,
            cfg: PatternConfig) -> Detection | None:
    h, w = grayf.shape
    frame = _ellipse_frame(region.cov)
    if frame is None:
        return None
    e_mat = frame[0]
    c0 = region.center
    a_semi = 0.5 * frame[1]
    reach = 1.65 * a_semi + 2.0
    x0, x1 = max(0, int(c0[0] - reach)), min(w, int(c0[0] + reach) + 2)
    y0, y1 = max(0, int(c0[1] - reach)), min(h, int(c0[1] + reach) + 2)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return None
    gy, gx = np.mgrid[y0:y1, x0:x1]
    pix = np.column_stack((gx.ravel(), gy.ravel())).astype(np.float64)
    g = grayf[y0:y1, x0:x1].ravel().astype(np.float64)

    def q_coords(center: NDArray, e: NDArray) -> tuple[NDArray, NDArray]:
        q = (pix - center) @ np.linalg.inv(e).T
        return q, np.hypot(q[:, 0], q[:, 1])

    q, rq = q_coords(c0, e_mat)
    ring = (rq > 1.25) & (rq < 1.6)
    core = rq < 0.85
    if ring.sum() < 8 or core.sum() < 8:
        return None
    bg_level = float(np.median(g[ring]))
    disc_level = float(np.percentile(g[core], 25))
    contrast = bg_level - disc_level
    if contrast < cfg.min_contrast_dn:
        return None
    line_level = float(np.percentile(g[core], 97))

    # grey-level moments: the disc's coverage of each pixel, lines counted as disc
    cover = np.clip((bg_level - g) / contrast, 0.0, 1.0)
    bright = g > bg_level
    wgt = np.where(rq < 0.75, 1.0, np.where(bright & (rq < 1.0), 1.0, cover))
    wgt[rq >= 1.35] = 0.0
    m00 = float(wgt.sum())
    if m00 <= 4:
        return None
    ctr = (wgt @ pix) / m00
    dp = pix - ctr
    cov = (dp * wgt[:, None]).T @ dp / m00
    frame2 = _ellipse_frame(cov)
    if frame2 is None:
        return None
    e_mat, major, minor, angle = frame2
    if minor / major < cfg.min_axis_ratio:
        return None
    q, rq = q_coords(ctr, e_mat)
    a_semi, b_semi = 0.5 * major, 0.5 * minor
    ramp = math.sqrt(1.0 + (2.5 * cfg.template_blur_px) ** 2)

    # the lines' template through the ellipse: orientation from the 2n-th angular harmonic
    lines = np.zeros(len(g))
    core = rq < 0.85
    half_widths = np.zeros(0)
    thetas = np.zeros(0)
    if spec.has_lines:
        n_lines = spec.line_count
        harm = 2 * n_lines
        sel = core & (rq > 0.2)
        zw = g[sel] - g[sel].mean()
        z = complex(np.sum(zw * np.cos(harm * np.arctan2(q[sel, 1], q[sel, 0]))),
                    np.sum(zw * np.sin(harm * np.arctan2(q[sel, 1], q[sel, 0]))))
        beta0 = math.atan2(z.imag, z.real) / harm
        hw_q = 0.5 * spec.line_width_m / spec.radius_m
        e_inv_t = np.linalg.inv(e_mat).T
        thetas, half_widths = [], []
        for k in range(n_lines):
            b = beta0 + k * math.pi / n_lines
            d_img = e_mat @ np.array([math.cos(b), math.sin(b)])
            thetas.append(math.atan2(d_img[1], d_img[0]))
            gvec = e_inv_t @ np.array([-math.sin(b), math.cos(b)])
            half_widths.append(hw_q / float(np.linalg.norm(gvec)))
        thetas, half_widths = np.array(thetas), np.array(half_widths)
        sigma = ramp / 2.5
        lines = _lines_model(pix, ctr, thetas, half_widths, sigma)
        lines[rq > spec.line_reach] = 0.0
        ncc_cross = _ncc(g[core], lines[core])
        if ncc_cross < cfg.ncc_cross_min - 0.25:
            return None

    # the rim: the image against the disc's antialiased outline, away from the lines
    dist_px = (1.0 - rq) * np.hypot(*(pix - ctr).T) / np.maximum(rq, 1e-9)
    disc_cov = np.clip(dist_px / ramp + 0.5, 0.0, 1.0)
    band = (rq > 0.6) & (rq < 1.4) & (lines < 0.05)
    ncc_rim = _ncc(g[band], -disc_cov[band])
    if ncc_rim < cfg.ncc_rim_min:
        return None

    center, method = ctr, "ellipse"
    score = ncc_rim
    if spec.has_lines:
        fit_sel = core
        c_fit, th_fit, beta = _fit_lines(pix[fit_sel], g[fit_sel], ctr, thetas, half_widths,
                                         sigma, cfg.refine_iterations)
        if beta > 0 and np.hypot(*(c_fit - ctr)) < 0.35 * b_semi:
            center, method = c_fit, "lines"
            lines = _lines_model(pix, c_fit, th_fit, half_widths, sigma)
            lines[rq > spec.line_reach] = 0.0
        ncc_cross = _ncc(g[core], lines[core])
        if ncc_cross < cfg.ncc_cross_min or line_level - disc_level < 0.3 * contrast:
            return None
        score = min(ncc_cross, ncc_rim)
    # bounding box of the ellipse
    ext = np.sqrt(np.sum(e_mat ** 2, axis=1))
    bbox = (float(ctr[0] - ext[0]), float(ctr[1] - ext[1]),
            float(ctr[0] + ext[0]), float(ctr[1] + ext[1]))
    return Detection(center_px=np.asarray(center, dtype=float), diameter_px=float(major),
                     axes_px=(float(major), float(minor)), angle_deg=float(angle),
                     score=float(score), bbox=bbox, ellipse_center_px=np.asarray(ctr),
                     center_method=method)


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
    mask = dark_mask(gray, cfg, full_width_px)
    f_line = spec.line_width_fraction if spec.has_lines else 0.0
    regions = _dedupe(_regions(mask, cfg, f_line, d_min, d_max))[: cfg.max_candidates]
    grayf = gray.astype(np.float32)
    found: list[Detection] = []
    for r in regions:
        det = _verify(grayf, r, spec, cfg)
        if det is None:
            continue
        if expected_diameter_px is not None and not d_min <= det.diameter_px <= d_max * 1.1:
            continue
        found.append(det)
    found.sort(key=lambda d: -d.score)
    kept: list[Detection] = []
    for d in found:  # the same disc found at two scales: keep the better
        if all(np.hypot(*(d.center_px - k.center_px)) > 0.25 * k.axes_px[1] for k in kept):
            kept.append(d)
    return kept
