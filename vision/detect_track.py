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
from vision.detect_kernels import (
    FIT_AT_EDGE,
    FIT_FEW_PIXELS,
    FIT_SINGULAR,
    track_line_fit,
    track_pre_centre,
    track_read_rim,
)
from vision.detect_types import Detection, PatternConfig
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
COARSE_ITERATIONS = 1      # ... that many steps on them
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


_S = np.array(INSIDE_Q + OUTSIDE_Q + RIM_Q)  # the samples along each ray, radii
_S.setflags(write=False)
_N_IN, _N_OUT = len(INSIDE_Q), len(OUTSIDE_Q)
_RIM_Q0, _RIM_DQ = RIM_Q[0], RIM_Q[1] - RIM_Q[0]  # (equally spaced)



def read_rim(gray: NDArray[np.uint8], center: NDArray, frame: _Frame,
             line_dirs_q: list[float], clear_q: float, gamma: float) -> _Rim | None:
    """The rim about the ellipse p = center + E q, from RIM_RAYS rays clear of the lines
    (inside, outside and across the rim) and of each arm and its sides (one kernel,
    detect_kernels.track_read_rim): each ray's rim where the grey crosses half-way, in
    light (the camera's gamma undone), between the ray's inside and outside (as
    detect_pattern._fit_rim reads it); the rays within RIM_TOL_PX or RIM_TOL_Q of their
    median radius are on it (the predicted ellipse's shape is the last frame's: a change
    of shape or clutter on the rim moves rays off it), their mean is the radius and their
    4th harmonic the squareness. `clear_q`: a ray's inside samples at least this far
    (units of the radius) from the lines' axes. None if fewer than 8 rays read a rim."""
    ok, radius_q, sigma_q, inliers, square, disc_dn, bg_dn, arm_excess = track_read_rim(
        gray, float(center[0]), float(center[1]), np.array(frame.e),
        np.array(line_dirs_q, dtype=np.float64), math.asin(min(1.0, clear_q / INSIDE_Q[0])),
        gamma, RIM_RAYS, _S, _N_IN, _N_OUT, _RIM_Q0, _RIM_DQ, ARM_MIN_Q, ARM_SIDE_RAD,
        RIM_TOL_PX, RIM_TOL_Q, MIN_RAY_CONTRAST)
    if not ok:
        return None
    return _Rim(radius_q, sigma_q, inliers, square, disc_dn, bg_dn, arm_excess)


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


ARM_ALONG_Q = (-0.65, -0.45, 0.45, 0.65)  # the pre-centring's profiles across each line,
# at these positions along it (minor semi-axes: clear of the other lines and of the rim
# for a prediction up to ~0.3 of the radius off) ...
ARM_ACROSS_Q = tuple(np.linspace(-0.4, 0.4, 11))  # ... each sampled over this span
_ALONG = np.array(ARM_ALONG_Q)
_ACROSS = np.array(ARM_ACROSS_Q)
for _a in (_ALONG, _ACROSS):
    _a.setflags(write=False)


def _pre_centre(gray: NDArray[np.uint8], c0: NDArray, thetas: list[float], semi_minor: float
                ) -> tuple[NDArray, list[float]] | None:
    """A start for the line fit when the prediction is off by more than its reach (a
    line's width): each line's offset and turn from the bright centroids of profiles
    across it, the lines' crossing (detect_kernels.track_pre_centre). None if the lines
    do not cross."""
    ok, x, y, new_thetas = track_pre_centre(gray, float(c0[0]), float(c0[1]),
                                            np.array(thetas, dtype=np.float64), semi_minor,
                                            _ALONG, _ACROSS)
    return (np.array([x, y]), new_thetas.tolist()) if ok else None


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
    if not (math.isfinite(c0x) and math.isfinite(c0y) and math.isfinite(axes[0])):
        return doubt("prediction not finite")  # (the kernels index pixels by it)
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
    if start is None or not math.hypot(start[0][0] - c0x, start[0][1] - c0y) \
            <= MAX_CENTRE_SHIFT * semi_minor:  # (not <=: a NaN fails too)
        return doubt("pre-centring failed")
    c_start, th_start = start
    hw_q = 0.5 * spec.line_width_m / spec.radius_m
    hws = [frame.half_width_px(frame.q_angle(t), hw_q) for t in thetas]
    ex_core, ey_core = frame.extent_px(CORE_Q)
    status, fx, fy, th_arr, beta, ncc = track_line_fit(
        gray, e0x, e0y, np.array(frame.inv), ex_core, ey_core, CORE_Q, MAX_CORE_PX,
        float(c_start[0]), float(c_start[1]), np.array(th_start, dtype=np.float64),
        np.array(hws), LINE_BAND_SIGMAS * sigma_px + LINE_BAND_PAD_PX, sigma_px,
        MIN_LINE_FIT_PX, COARSE_FIT_PX, COARSE_ITERATIONS, FIT_ITERATIONS, FIT_TOL_PX)
    if status:
        return doubt({FIT_AT_EDGE: "no core", FIT_FEW_PIXELS: "too few pixels near the lines",
                      FIT_SINGULAR: "line fit singular"}[status])
    th_fit = th_arr.tolist()
    if not beta > 0 or not math.hypot(fx - c0x, fy - c0y) <= MAX_CENTRE_SHIFT * semi_minor:
        return doubt("line fit off")
    # eq. 4.7 over the core (the kernel's: the model is nil off the lines' bands, < 1e-6
    # past 3 blur sigmas, so the core's sums and the near pixels' model give it)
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
        prev, center_px=np.array([fx, fy]), diameter_px=float(diameter), axes_px=new_axes,
        score=float(ncc), bbox=(ecx - bx, ecy - by, ecx + bx, ecy + by),
        ellipse_center_px=ell, center_method="lines",
        diameter_sigma_px=float(diameter * rel), line_angles_rad=tuple(th_fit),
        frames_since_full=prev.frames_since_full + 1)

