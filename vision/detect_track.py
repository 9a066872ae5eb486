"""Tracking's cheap check: the target verified where the last frame found it, in ~1 ms.

A tracked frame (vision.detect.track) whose target was verified in the previous frame
does not need the whole verification again (vision.detect_pattern.verify_at: rim rays,
two ellipse fits, the line template, the rim model's correlation, the line-end test and
the diameter fit, ~10 ms): the previous frame already told what the target looks like
(its ellipse, its size, its lines). Here the predicted place is checked with what stays
cheap:

1. the crossing: the same least-squares line fit as the full verification's
   (detect_fit.fit_lines: blurred bars, centre and angles free, alpha + beta x
   model, on the core's pixels near the lines), by Gauss-Newton from a start that one
   remap of profiles across the last frame's lines gives (the prediction may be a third
   of the radius off, beyond the fit's reach of a line's width); its correlation over the
   core (eq. 4.7) and the lines' spacing seen through the ellipse are checked as the full
   verification checks them;
2. the disc: one remap of sparse samples on rays from the ellipse's centre, away from
   the lines: inside dark, outside bright by the contrast the full verification asks
   for, and on each ray the rim, where the grey level crosses half-way in light between
   the two (as detect_pattern._fit_rim reads it); the rim's radius as a function of the
   ray's angle, a 2nd-harmonic ellipse, holds most rays (an ellipse, not clutter) and
   has no 4th harmonic (no square's corners);
3. the lines' ends: just past the rim along each arm as bright as beside it (a cross on
   a dark square goes on);
4. the size: the rim's mean radius against the same measure in the last frame a full
   verification answered (the anchor), times the anchor's fitted diameter
   (vision.disc_diameter): the ratio of two rim-ray radii read the same way, whose
   common bias cancels. Its sigma: the anchor's, and the two radii's standard errors
   (the rays' scatter about the harmonic fit) scaled by RADIUS_SIGMA_SCALE (measured).

Any check in doubt returns None and the caller runs the full verification; so does a
prediction further than MAX_PREDICTION_JUMP diameters from the last detection, a disc too
small (the small-disc path's sizes: their own verification) and every FULL_EVERY-th
frame (which re-anchors the size).
Pure: no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from vision.detect_fit import (
    CORE_Q,
    LINE_BAND_PAD_PX,
    LINE_BAND_SIGMAS,
    MAX_CENTRE_SHIFT,
    MIN_LINE_CONTRAST,
    MIN_LINE_FIT_PX,
    SQUARE_TEST_MIN_PX,
    blur,
)
from vision.detect_types import Detection, PatternConfig
from vision.disc_diameter import median
from vision.target import TargetSpec

FULL_EVERY = 10            # a full verification at least every this many frames
MIN_DIAMETER_PX = 16.0     # smaller discs: the full (small-disc) verification
MAX_PREDICTION_JUMP = 1.0  # a prediction further than this many diameters from the last
# detection (a jump, e.g. from the robot's pose): the full verification
MAX_SCALE_CHANGE = 0.1     # the rim's radius this far (relative) from the prediction: full
RIM_RAYS = 64              # rays from the ellipse's centre, equally spaced in its frame
RAY_CLEAR_SIGMAS = 2.5     # rays clear of the lines: their inside samples off a line's
# half-width and this many blur sigmas
INSIDE_Q = (0.55, 0.65)    # samples on each ray inside the disc (clear of the lines'
# blur near the rim, and of the crossing's)
OUTSIDE_Q = (1.35, 1.5)    # ... and outside it (clear of the rim's blur)
RIM_Q = tuple(np.linspace(0.78, 1.22, 12))  # ... across the rim, where it is read
RIM_TOL_PX, RIM_TOL_Q = 1.0, 0.06  # a ray's rim within the larger of these (px, radii)
# of the rays' median is on it (detect_pattern._rim_ellipse's tolerance)
MIN_RAY_CONTRAST = 0.5     # a ray's outside minus inside at least this of the median's
ARM_MIN_Q = 1.2            # the arms' samples past the rim: the ray's from this radius
ARM_SIDE_RAD = 0.35        # ... and beside each arm, this far (angle in the ellipse's frame)
# The rim radius's standard error (the rays' scatter about their mean over sqrt(rays))
# understates the scatter of the ratio of two frames' radii (neighbouring rays share the
# background's texture, the levels' noise, the lines' blur): its 1-sigma times
# RADIUS_SIGMA_SCALE is the measured one: on bench vision's tracking sequences (dev seeds
# 11 and 12 at 640 x 480, 11 at 1280 x 960; 575 tracked frames, 19-100 px discs) the 95th
# percentile of |ratio error| / formal sigma over 1.96 (1.2-2.3 by size and resolution,
# no trend); checked on other seeds (tests/vision/test_detect_track.py).
RADIUS_SIGMA_SCALE = 1.75
MAX_CORE_PX = 8000         # the core's pixels for the line fit at most (a regular
# subsample beyond, for discs over ~125 px; a 1280 x 960 frame's 100 px disc has 5900;
# a subsample of every other pixel moved a 48 px disc's crossing by 0.04 px, aliased
# with the pixel grid)
COARSE_FIT_PX = 700        # more than twice this many pixels near the lines: the fit's
# first step on about this many
FIT_ITERATIONS = 4         # Gauss-Newton steps at most
FIT_TOL_PX = 0.3           # ... until the centre moves by less than this (Gauss-Newton's
# error after a step of s px is ~0.2 s^2 px here: after 0.1 px, ~0.002 px)


@dataclass(frozen=True)
class TrackedDetection(Detection):
    """A Detection with what the next frame's cheap check needs: the anchor (the last
    frame a full verification answered): its fitted diameter and sigma, its rim-ray
    radius (px, the same measure as the tracked frames') and standard error; the frames
    since; the lines' image angles."""

    anchor_diameter_px: float = math.nan
    anchor_sigma_px: float = math.nan
    anchor_rim_px: float = math.nan
    anchor_rim_sigma_px: float = math.nan
    frames_since_full: int = 0
    line_angles_rad: tuple[float, ...] = ()


@dataclass(frozen=True)
class _Rim:
    """The rim read on rays: its mean radius (units of the ellipse's) and 1-sigma, the
    fraction of the rays on it, its squareness (4th harmonic / radius), the disc's and
    the background's levels (DN), and how much brighter the lines' arms are just past
    the rim than beside them (DN)."""

    radius_q: float
    radius_sigma_q: float
    inliers: float
    squareness: float
    disc_dn: float
    background_dn: float
    arm_excess_dn: float

    @property
    def contrast_dn(self) -> float:
        return self.background_dn - self.disc_dn


@dataclass(frozen=True)
class _Frame:
    """An ellipse's frame, p = c + E q, as floats (the 2 x 2 algebra here is a few
    scalars; numpy's small-matrix calls cost ~10 us each)."""

    e: tuple[float, float, float, float]    # E, row by row
    inv: tuple[float, float, float, float]  # E^-1, row by row

    @staticmethod
    def of(axes_px: tuple[float, float], angle_deg: float) -> _Frame:
        """The ellipse of full axes (major, minor) and major-axis angle."""
        t = math.radians(angle_deg)
        co, sn = math.cos(t), math.sin(t)
        a, b = 0.5 * axes_px[0], 0.5 * axes_px[1]
        return _Frame((co * a, -sn * b, sn * a, co * b),
                      (co / a, sn / a, -sn / b, co / b))

    def q_angle(self, theta: float) -> float:
        """The image direction `theta` (rad) in the frame q."""
        ia, ib, ic, id_ = self.inv
        co, sn = math.cos(theta), math.sin(theta)
        return math.atan2(ic * co + id_ * sn, ia * co + ib * sn)

    def image_angle(self, beta: float) -> float:
        """The frame's direction `beta` (rad) in the image."""
        a, b, c, d = self.e
        co, sn = math.cos(beta), math.sin(beta)
        return math.atan2(c * co + d * sn, a * co + b * sn)

    def half_width_px(self, beta: float, half_width_q: float) -> float:
        """The image half-width of a bar along the frame's direction `beta` of half-width
        `half_width_q` (detect_fit.line_template's: over |E^-T n|, n its normal)."""
        ia, ib, ic, id_ = self.inv
        nx, ny = -math.sin(beta), math.cos(beta)
        return half_width_q / math.hypot(ia * nx + ic * ny, ib * nx + id_ * ny)

    def extent_px(self, q: float) -> tuple[float, float]:
        """Half the bounding box of the ellipse scaled by q, along x and y."""
        a, b, c, d = self.e
        return q * math.hypot(a, b), q * math.hypot(c, d)


_RAY_T = np.linspace(0.0, 2.0 * math.pi, RIM_RAYS, endpoint=False)
_S = np.array(INSIDE_Q + OUTSIDE_Q + RIM_Q)  # the samples along each ray, radii
_N_IN, _N_OUT = len(INSIDE_Q), len(OUTSIDE_Q)
_RIM_Q = np.array(RIM_Q)
_ARM_COLS = _S >= ARM_MIN_Q
_N_ARM = int(_ARM_COLS.sum())
_W_IO = np.zeros((_N_IN + _N_OUT, 2))  # a ray's inside and outside samples -> their means
_W_IO[:_N_IN, 0], _W_IO[_N_IN:, 1] = 1.0 / _N_IN, 1.0 / _N_OUT
_RIM_Q0, _RIM_DQ = RIM_Q[0], RIM_Q[1] - RIM_Q[0]  # (equally spaced)
_RAY_STEP = 2.0 * math.pi / RIM_RAYS
_RAY_TAB = np.array((np.cos(_RAY_T), np.sin(_RAY_T), np.cos(4.0 * _RAY_T),
                     np.sin(4.0 * _RAY_T)))  # each ray's direction and 4th harmonic
for _a in (_RAY_T, _S, _RIM_Q, _ARM_COLS, _RAY_TAB, _W_IO):
    _a.setflags(write=False)


def _clear_rays(line_dirs_q: list[float], half_rad: float) -> list[int]:
    """The rays (indices of _RAY_T) further than `half_rad` from every line direction
    (either way along it): each line's index range, modulo half a turn (a few Python
    steps, not a (rays x lines) array's)."""
    half_turn = RIM_RAYS // 2
    keep = [True] * RIM_RAYS
    h = half_rad / _RAY_STEP
    for b in line_dirs_q:
        c = (b / _RAY_STEP) % half_turn
        for k in range(math.ceil(c - h), math.floor(c + h) + 1):
            keep[k % half_turn] = keep[k % half_turn + half_turn] = False
    return [k for k in range(RIM_RAYS) if keep[k]]


def _solve(a: NDArray, b: NDArray) -> NDArray | None:
    """a x = b for a small system (LU with partial pivoting: cv2.solve, ~3 us, where
    np.linalg.solve's overhead is ~10 us); None if singular."""
    ok, x = cv2.solve(a, b.reshape(-1, 1), flags=cv2.DECOMP_LU)
    return x.ravel() if ok else None


def read_rim(gray: NDArray[np.uint8], center: NDArray, frame: _Frame,
             line_dirs_q: list[float], clear_q: float, gamma: float) -> _Rim | None:
    """The rim about the ellipse p = center + E q, from one remap of RIM_RAYS rays clear
    of the lines (inside, outside and across the rim) and of each arm and its sides:
    each ray's rim where the grey crosses half-way, in light (the camera's gamma undone),
    between the ray's inside and outside (as detect_pattern._fit_rim reads it); the rays
    within RIM_TOL_PX or RIM_TOL_Q of their median radius are on it (the predicted
    ellipse's shape is the last frame's: a change of shape or clutter on the rim moves
    rays off it), their mean is the radius and their 4th harmonic the squareness.
    `clear_q`: a ray's inside samples at least this far (units of the radius) from the
    lines' axes. None if fewer than 8 rays read a rim."""
    kept = _clear_rays(line_dirs_q, math.asin(min(1.0, clear_q / INSIDE_Q[0])))
    n_rays = len(kept)
    if n_rays < 8:
        return None
    arms = [b + k * math.pi + side for b in line_dirs_q for k in (0, 1)
            for side in (0.0, ARM_SIDE_RAD, -ARM_SIDE_RAD)]
    tab = _RAY_TAB[:, kept]  # the rays' cos, sin and 4th harmonic's
    cs = tab[:2] if not arms else np.concatenate(
        (tab[:2], [[math.cos(t) for t in arms], [math.sin(t) for t in arms]]), axis=1)
    a, b, c, d = frame.e
    dxy = np.array(((a, b), (c, d))) @ cs
    # px per unit q along each ray (dxy), then each sample's (x, y)
    pts = (center.reshape(2, 1, 1) + dxy[:, :, None] * _S).astype(np.float32)
    prof = cv2.remap(gray, pts[0], pts[1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    arm_excess = 0.0
    if arms:
        arm = prof[n_rays:, _ARM_COLS].sum(axis=1)
        arm_excess = median(arm[0::3] - 0.5 * (arm[1::3] + arm[2::3])) / _N_ARM
    prof = prof[:n_rays]
    io = prof[:, :_N_IN + _N_OUT] @ _W_IO  # each ray's inside and outside means (DN)
    inside, outside = io[:, 0], io[:, 1]
    disc_dn = median(inside)
    bg_dn = median(outside)
    if not bg_dn > disc_dn:
        return None
    rim = prof[:, _N_IN + _N_OUT:]
    # half-way in light between the two (the camera's gamma undone), in DN
    mid = 255.0 * (0.5 * ((io * (1.0 / 255.0)) ** gamma).sum(axis=1)) ** (1.0 / gamma)
    bright = rim > mid[:, None]
    j = np.argmax(bright, axis=1)
    rows = np.arange(n_rays)
    hi = rim[rows, j]
    ok = (outside - inside > MIN_RAY_CONTRAST * (bg_dn - disc_dn)) & (j > 0) \
        & (hi > mid)
    if ok.sum() < 8:
        return None
    jm = j - 1  # (where ok: the sample before the first bright one, darker than mid)
    lo = rim[rows, jm]
    den = hi - lo
    den[~ok] = 1.0
    r = _RIM_Q0 + _RIM_DQ * (jm + (mid - lo) / den)
    # the rays' radii about the predicted ellipse (its centre moved with the crossing,
    # its shape the last frame's): their median, then the rays within RIM_TOL_PX of it
    tol_q = np.maximum(RIM_TOL_Q, RIM_TOL_PX / np.hypot(dxy[0, :n_rays], dxy[1, :n_rays]))
    r_ok = r[ok]
    r_med = float(np.partition(r_ok, len(r_ok) // 2)[len(r_ok) // 2])
    keep = ok & (np.abs(r - r_med) < tol_q)
    n = int(keep.sum())
    if n < 8:
        return None
    r_in = r[keep]
    r0 = float(r_in.sum()) / n
    res = r_in - r0
    c4, s4 = tab[2:, keep] @ res
    square = 2.0 * math.hypot(float(c4), float(s4)) / n
    sigma = math.sqrt(float(res @ res) / max(n - 1, 1) / n)
    return _Rim(r0, sigma, n / n_rays, square / r0, disc_dn, bg_dn, arm_excess)


def _clear_q(spec: TargetSpec, blur_sigma_px: float, semi_minor_px: float) -> float:
    """How far (units of the radius) the rim's rays keep from the lines' axes: a line's
    half-width and RAY_CLEAR_SIGMAS of the blur."""
    return 0.5 * spec.line_width_m / spec.radius_m \
        + RAY_CLEAR_SIGMAS * blur_sigma_px / semi_minor_px


def _line_thetas(gray: NDArray[np.uint8], center: NDArray, frame: _Frame, n_lines: int
                 ) -> list[float]:
    """The lines' image angles about `center`, from the 2n-th angular harmonic of a few
    rings of samples in the frame (detect_fit.line_template's turn, sampled)."""
    harm = 2 * n_lines
    t = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
    r = np.array([0.35, 0.5, 0.65, 0.8])
    qx, qy = np.outer(r, np.cos(t)), np.outer(r, np.sin(t))
    a, b, c, d = frame.e
    px = (center[0] + a * qx + b * qy).astype(np.float32)
    py = (center[1] + c * qx + d * qy).astype(np.float32)
    g = cv2.remap(gray, px, py, cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_REPLICATE).astype(np.float64).sum(axis=0)
    beta0 = math.atan2(float(g @ np.sin(harm * t)), float(g @ np.cos(harm * t))) / harm
    return [frame.image_angle(beta0 + k * math.pi / n_lines) for k in range(n_lines)]


def anchor(gray: NDArray[np.uint8], det: Detection, spec: TargetSpec, cfg: PatternConfig
           ) -> TrackedDetection:
    """A fully verified detection as the anchor of the frames tracked after it (its rim
    read on rays as they will read theirs); without a rim reading it anchors nothing
    (the next frame is verified in full)."""
    frame = _Frame.of(det.axes_px, det.angle_deg)
    fields = {f.name: getattr(det, f.name) for f in dataclasses.fields(Detection)}
    thetas = _line_thetas(gray, det.center_px, frame, spec.line_count) \
        if spec.has_lines else []
    rim = read_rim(gray, det.ellipse_center_px, frame, [frame.q_angle(t) for t in thetas],
                   _clear_q(spec, blur(cfg).sigma_px, 0.5 * det.axes_px[1]),
                   cfg.camera_gamma)
    if rim is None:
        return TrackedDetection(**fields)
    a_px = 0.5 * det.axes_px[0]
    return TrackedDetection(**fields, anchor_diameter_px=det.diameter_px,
                            anchor_sigma_px=det.diameter_sigma_px,
                            anchor_rim_px=rim.radius_q * a_px,
                            anchor_rim_sigma_px=rim.radius_sigma_q * a_px,
                            frames_since_full=0, line_angles_rad=tuple(thetas))


def _core_pixels(gray: NDArray[np.uint8], ell: NDArray, frame: _Frame, max_px: int
                 ) -> tuple[NDArray, NDArray] | None:
    """The pixels inside the core (q < CORE_Q) of the ellipse p = ell + E q: their (x, y)
    (2, N) and grey levels; at most about `max_px` of them (a regular subsample); None at
    the image's edge."""
    ex, ey = frame.extent_px(CORE_Q)
    x0, x1 = int(ell[0] - ex - 1.0), int(ell[0] + ex + 1.0) + 2
    y0, y1 = int(ell[1] - ey - 1.0), int(ell[1] + ey + 1.0) + 2
    h, w = gray.shape
    if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
        return None
    ia, ib, ic, id_ = frame.inv
    xs = np.arange(x0 - ell[0], x1 - ell[0])
    ys = np.arange(y0 - ell[1], y1 - ell[1])[:, None]
    q0 = ia * xs + ib * ys
    q1 = ic * xs + id_ * ys
    idx = np.flatnonzero(q0 * q0 + q1 * q1 < CORE_Q * CORE_Q)
    if len(idx) > max_px:
        idx = idx[:: -(-len(idx) // max_px)]
    pts = np.array(np.divmod(idx, x1 - x0), dtype=np.float64)[::-1]  # (col, row)
    pts += np.array([[x0], [y0]], dtype=np.float64)
    return pts, gray[y0:y1, x0:x1].ravel()[idx].astype(np.float64)


def _fit_crossing(pts: NDArray, g: NDArray, c0: NDArray, thetas0: list[float],
                  half_widths: list[float], sigma_px: float, iterations: int
                  ) -> tuple[NDArray, list[float], float, NDArray] | None:
    """The least-squares crossing of detect_fit.fit_lines (its model: blurred bars
    through c at thetas, g ~ alpha + beta lines, alpha and beta projected out; its
    Jacobian) on the pixels `pts` (2, N), by Gauss-Newton from a close start, all lines
    at once, in units of sqrt(2) blur sigmas: (centre, angles, beta, the model at the
    last step's start), or None if singular. Stops when the centre moves by less than
    FIT_TOL_PX."""
    k = 1.0 / (math.sqrt(2.0) * sigma_px)
    c_slope = k / math.sqrt(math.pi)
    n = len(thetas0)
    n_px = len(g)
    g_c = g - g.sum() / n_px
    x = [float(c0[0]), float(c0[1]), *thetas0]
    hwk = (np.array(half_widths) * k)[:, None]
    pts_k = pts * k
    beta, miss = 0.0, np.ones(n_px)
    for _ in range(iterations):
        sn = [math.sin(t) for t in x[2:]]
        cs = [math.cos(t) for t in x[2:]]
        # each line's signed distance (rows 0..n-1) and position along it (n..2n-1)
        rot = np.array([[-s, c] for s, c in zip(sn, cs, strict=True)]
                       + [[c, s] for s, c in zip(sn, cs, strict=True)])
        proj = rot @ pts_k - (rot @ np.array([x[0] * k, x[1] * k]))[:, None]
        dk = proj[:n]
        z = np.concatenate((hwk - dk, hwk + dk))  # each bar's two edges
        e = erf(z)
        keep = 1.0 - 0.5 * (e[:n] + e[n:])  # 1 - each bar
        miss = keep[0] * keep[1] if n == 2 else np.prod(keep, axis=0)
        m_c = miss.sum() / n_px - miss  # the model (1 - miss), centred
        den = float(m_c @ m_c)
        if not den > 0:
            return None
        beta = float(m_c @ g_c) / den
        # the Jacobian in float32 (cv2.exp, ~10x np.exp's speed): it sets the step, not
        # the fixed point (J^T r = 0 with the float64 model's residual r)
        ez = cv2.exp((-(z * z)).astype(np.float32))
        slope = ez[n:] - ez[:n]
        if n == 2:
            dm = slope * keep[::-1]
        else:
            dm = np.stack([slope[i] * np.prod(np.delete(keep, i, axis=0), axis=0)
                           for i in range(n)])
        # d model / d (cx, cy, thetas), over c_slope: d dist / d cx = sin, / d cy = -cos,
        # d dist / d theta = -along
        jac = np.concatenate((np.array([sn, [-c for c in cs]]) @ dm,
                              dm * (proj[n:] * (-sigma_px * math.sqrt(2.0)))))
        jac -= (jac.sum(axis=1) / n_px)[:, None]
        step = _solve(jac @ jac.T, jac @ (g_c - beta * m_c))
        if step is None:
            return None
        step = step.tolist()
        x = [xi + di / (beta * c_slope) for xi, di in zip(x, step, strict=True)]
        if abs(step[0]) < FIT_TOL_PX * beta * c_slope \
                and abs(step[1]) < FIT_TOL_PX * beta * c_slope:
            break  # (the model and beta of the last pass, FIT_TOL_PX off, serve the checks)
    return np.array(x[:2]), x[2:], beta, 1.0 - miss


ARM_ALONG_Q = (-0.65, -0.45, 0.45, 0.65)  # the pre-centring's profiles across each line,
# at these positions along it (minor semi-axes: clear of the other lines and of the rim
# for a prediction up to ~0.3 of the radius off) ...
ARM_ACROSS_Q = tuple(np.linspace(-0.4, 0.4, 11))  # ... each sampled over this span
_ALONG = np.array(ARM_ALONG_Q)
_ACROSS = np.array(ARM_ACROSS_Q)
_PRE_GRID = np.array([[a for a in ARM_ALONG_Q for _ in ARM_ACROSS_Q],
                      [b for _ in ARM_ALONG_Q for b in ARM_ACROSS_Q]])  # (along, across)


def _pre_centre(gray: NDArray[np.uint8], c0: NDArray, thetas: list[float], semi_minor: float
                ) -> tuple[NDArray, list[float]] | None:
    """A start for the line fit when the prediction is off by more than its reach (a
    line's width): each line's offset and turn from the bright centroids of profiles
    across it (one remap), the lines' crossing. None if the lines do not cross."""
    n = len(thetas)
    cs = [math.cos(t) for t in thetas]
    sn = [math.sin(t) for t in thetas]
    # each line's profiles: c0 + semi_minor (along u + across n), u = (cos, sin), by one
    # product with the (along, across) grid: rows 0..n-1 the x offsets, n..2n-1 the y
    rot = np.array([[c, -s] for c, s in zip(cs, sn, strict=True)]
                   + [[s, c] for c, s in zip(cs, sn, strict=True)])
    xy = (rot @ _PRE_GRID * semi_minor
          + np.array([c0[0]] * n + [c0[1]] * n)[:, None]).astype(np.float32)
    shape = (n * len(_ALONG), len(_ACROSS))
    prof = cv2.remap(gray, xy[:n].reshape(shape), xy[n:].reshape(shape), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    level = 0.5 * (prof.max(axis=1) + prof.sum(axis=1) / prof.shape[1])
    w = np.maximum(prof - level[:, None], 0.0)
    w_sum = w.sum(axis=1)
    if not w_sum.min() > 0:
        return None
    off = ((w @ _ACROSS) / w_sum * semi_minor).reshape(n, len(_ALONG)).tolist()
    # each line: offset o(a) = p + s a over the profiles' positions a, least squares
    a_pos = [semi_minor * a for a in ARM_ALONG_Q]
    a_var = sum(a * a for a in a_pos)
    rows, rhs, new_thetas = [], [], []
    for th, o in zip(thetas, off, strict=True):
        p = sum(o) / len(o)
        th_new = th + math.atan(sum(a * oi for a, oi in zip(a_pos, o, strict=True)) / a_var)
        # the line through c0 + p n (n = (-sin th, cos th)) at th_new: n' . x = n' . point
        nx, ny = -math.sin(th_new), math.cos(th_new)
        pt = (c0[0] - p * math.sin(th), c0[1] + p * math.cos(th))
        rows.append([nx, ny])
        rhs.append(nx * pt[0] + ny * pt[1])
        new_thetas.append(th_new)
    # the crossing: least squares over the lines (exact for two)
    s_xx = sum(r[0] * r[0] for r in rows)
    s_xy = sum(r[0] * r[1] for r in rows)
    s_yy = sum(r[1] * r[1] for r in rows)
    b_x = sum(r[0] * b for r, b in zip(rows, rhs, strict=True))
    b_y = sum(r[1] * b for r, b in zip(rows, rhs, strict=True))
    det = s_xx * s_yy - s_xy * s_xy
    if abs(det) < 1e-12:
        return None
    return np.array([(s_yy * b_x - s_xy * b_y) / det, (s_xx * b_y - s_xy * b_x) / det]), \
        new_thetas


def track_cheap(gray: NDArray[np.uint8], prev: TrackedDetection, center_px: NDArray,
                scale: float, cfg: PatternConfig, spec: TargetSpec,
                trace: list[str] | None = None) -> TrackedDetection | None:
    """The target checked cheaply at the predicted crossing `center_px`, its ellipse the
    previous detection's times `scale`; None when any check is in doubt (the caller then
    verifies in full)."""

    def doubt(why: str) -> None:
        if trace is not None:
            trace.append(why)

    n_lines = spec.line_count
    if not spec.has_lines or not math.isfinite(prev.anchor_rim_px) \
            or len(prev.line_angles_rad) != n_lines:
        return doubt("no anchor")
    if prev.frames_since_full + 1 >= FULL_EVERY:
        return doubt("due a full verification")
    axes = (prev.axes_px[0] * scale, prev.axes_px[1] * scale)
    if axes[0] < MIN_DIAMETER_PX:
        return doubt("small disc")
    # (2-vectors as floats: numpy's calls on them cost more than their arithmetic)
    c0x, c0y = float(center_px[0]), float(center_px[1])
    c0 = np.array([c0x, c0y])
    semi_minor = 0.5 * axes[1]
    pcx, pcy = float(prev.center_px[0]), float(prev.center_px[1])
    if math.hypot(c0x - pcx, c0y - pcy) > MAX_PREDICTION_JUMP * axes[0]:
        return doubt("prediction far from the last detection")
    frame = _Frame.of(axes, prev.angle_deg)
    # the rim's centre keeps its offset from the crossing (an oblique view's)
    e0x = c0x + scale * (float(prev.ellipse_center_px[0]) - pcx)
    e0y = c0y + scale * (float(prev.ellipse_center_px[1]) - pcy)
    h, w = gray.shape
    ex, ey = frame.extent_px(OUTSIDE_Q[-1])
    if e0x - ex < 1 or e0y - ey < 1 or e0x + ex > w - 2 or e0y + ey > h - 2:
        return doubt("near the image's edge")
    sigma_px = blur(cfg).sigma_px
    # 1. the crossing: the full verification's line fit on the core's pixels near the
    # lines, from the last frame's angles
    thetas = list(prev.line_angles_rad)
    start = _pre_centre(gray, c0, thetas, semi_minor)
    if start is None or math.hypot(start[0][0] - c0x, start[0][1] - c0y) \
            > MAX_CENTRE_SHIFT * semi_minor:
        return doubt("pre-centring failed")
    c_start, th_start = start
    hw_q = 0.5 * spec.line_width_m / spec.radius_m
    hws = [frame.half_width_px(frame.q_angle(t), hw_q) for t in thetas]
    core = _core_pixels(gray, (e0x, e0y), frame, MAX_CORE_PX)
    if core is None:
        return doubt("no core")
    pts, g = core
    pad = LINE_BAND_SIGMAS * sigma_px + LINE_BAND_PAD_PX
    rot = np.array([[-math.sin(t), math.cos(t)] for t in th_start])
    dist = rot @ pts - (rot @ c_start)[:, None]
    band = np.maximum(1.0, np.array(hws) + pad)[:, None]
    near = np.any(np.abs(dist) <= band, axis=0)
    if near.sum() < MIN_LINE_FIT_PX:
        return doubt("too few pixels near the lines")
    pts, g_near = pts[:, near], g[near]
    if len(g_near) > 2 * COARSE_FIT_PX:
        # a first step on a regular subsample (cheap, its answer biased by ~0.04 px by
        # aliasing with the pixel grid), the last on all of them, whose answer it is
        coarse = _fit_crossing(pts[:, ::len(g_near) // COARSE_FIT_PX],
                               g_near[::len(g_near) // COARSE_FIT_PX], c_start, th_start, hws,
                               sigma_px, 1)
        if coarse is not None:
            c_start, th_start = coarse[0], coarse[1]
    fit = _fit_crossing(pts, g_near, c_start, th_start, hws, sigma_px, FIT_ITERATIONS)
    if fit is None:
        return doubt("line fit singular")
    c_fit, th_fit, beta, m_near = fit
    fx, fy = float(c_fit[0]), float(c_fit[1])
    if not beta > 0 or math.hypot(fx - c0x, fy - c0y) > MAX_CENTRE_SHIFT * semi_minor:
        return doubt("line fit off")
    # eq. 4.7 over the core: the model is nil off the lines' bands (< 1e-6 past 3 blur
    # sigmas), so the core's sums and the near pixels' model give it
    n_core = len(g)
    g_sum, m_sum = float(g.sum()), float(m_near.sum())
    cov = float(g_near @ m_near) - g_sum * m_sum / n_core
    var_g = float(g @ g) - g_sum * g_sum / n_core
    var_m = float(m_near @ m_near) - m_sum * m_sum / n_core
    ncc = cov / math.sqrt(var_g * var_m) if var_g > 0 and var_m > 0 else 0.0
    if ncc < cfg.ncc_cross_min:
        return doubt(f"cross ncc {ncc:.2f}")
    # the lines equally spaced seen through the ellipse (detect_fit.
    # line_spacing_error_deg's test)
    dirs = [frame.q_angle(t) for t in th_fit]
    ang = sorted(d % math.pi for d in dirs)
    gaps = [b - a for a, b in zip(ang, ang[1:] + [ang[0] + math.pi], strict=True)]
    if n_lines > 1 and math.degrees(max(abs(gp - math.pi / n_lines) for gp in gaps)) \
            > cfg.max_line_angle_error_deg:
        return doubt("line spacing")
    # 2. the disc and its rim, about the rim's centre moved with the crossing
    ell = np.array([e0x + fx - c0x, e0y + fy - c0y])
    rim = read_rim(gray, ell, frame, dirs, _clear_q(spec, sigma_px, semi_minor),
                   cfg.camera_gamma)
    if rim is None:
        return doubt("no rim")
    if rim.contrast_dn < cfg.min_contrast_dn:
        return doubt(f"contrast {rim.contrast_dn:.1f}")
    if beta < MIN_LINE_CONTRAST * rim.contrast_dn:
        return doubt("lines not bright")
    if rim.inliers < cfg.min_rim_inliers:
        return doubt(f"rim inliers {rim.inliers:.2f}")
    if math.sqrt(axes[0] * axes[1]) >= SQUARE_TEST_MIN_PX \
            and rim.squareness > cfg.max_rim_squareness:
        return doubt(f"rim square {rim.squareness:.3f}")
    if abs(rim.radius_q - 1.0) > MAX_SCALE_CHANGE:
        return doubt(f"rim radius {rim.radius_q:.3f} of the prediction")
    # 3. the lines end at the rim (detect_pattern._check_cross's line-end test, sampled)
    end = rim.arm_excess_dn
    scale_dn = beta - rim.contrast_dn if end > 0 else rim.contrast_dn  # lines - background
    end_frac = end / scale_dn if scale_dn > 5.0 else 0.0
    if end_frac > cfg.max_line_extension or end_frac < -2.0 * cfg.max_line_extension:
        return doubt(f"lines do not end at the rim ({end_frac:.2f})")
    # 4. the size against the anchor's
    rim_px = rim.radius_q * 0.5 * axes[0]
    diameter = prev.anchor_diameter_px * rim_px / prev.anchor_rim_px
    ratio_rel = math.hypot(rim.radius_sigma_q / rim.radius_q,
                           prev.anchor_rim_sigma_px / prev.anchor_rim_px)
    rel = math.hypot(prev.anchor_sigma_px / prev.anchor_diameter_px,
                     RADIUS_SIGMA_SCALE * ratio_rel)
    k_axes = diameter / prev.axes_px[0]
    new_axes = (prev.axes_px[0] * k_axes, prev.axes_px[1] * k_axes)
    bx, by = frame.extent_px(diameter / axes[0])  # (the frame scaled to the new axes)
    ecx, ecy = float(ell[0]), float(ell[1])
    return dataclasses.replace(
        prev, center_px=c_fit, diameter_px=float(diameter), axes_px=new_axes,
        score=float(ncc), bbox=(ecx - bx, ecy - by, ecx + bx, ecy + by),
        ellipse_center_px=ell, center_method="lines",
        diameter_sigma_px=float(diameter * rel), line_angles_rad=tuple(th_fit),
        frames_since_full=prev.frames_since_full + 1)

