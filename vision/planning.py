"""Where to take the next view from: baseline planning and next-best view.

Given the views taken so far and what is known of the target (view 1's pixel and a range
prior from known-size ranging, or a triangulated estimate), every candidate viewpoint on
a polar grid about the robot's position (legs from `min_leg_m` to `max_leg_m`) is scored
by the predicted covariance of the target with that view added: the Cramér–Rao bound of
vision.crlb at the predicted target (pixels, poses with their joint covariance, apparent
diameters when their sigma is given). The best candidate is refined by a local pattern
search. A candidate is kept only if

- it lies inside the geofence (centre + radius) and at least `min_standoff_m` from the
  predicted target;
- the angle at the target between it and every earlier view is at most
  `max_view_angle_deg` (a flat target seen too obliquely is no longer detected), and at
  least `min_view_angle_deg` (default 0; a caller that will not trust the ranging the
  bound credits to vertical pixels along a near-collinear baseline sets it);
- the camera, turned to face the predicted target (the heading centres the uncertain
  target's bearings), sees the whole uncertain target (range prior +-2 sigma, or the 95 %
  ellipse's extremes) inside the field of view less `fov_margin_deg` on each side.

Frames: local ENU metres, headings in degrees clockwise from (grid) north; the returned
heading is the robot's (the mount's yaw is taken off). Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from config.errors import DegenerateGeometryError, InputError
from nav.frames import bearing_deg, heading_difference_deg, wrap_heading_deg
from vision import crlb as cr
from vision.camera import CameraModel
from vision.pose import CameraMount
from vision.uncertainty import CHI2_95_2DOF, ErrorEllipse, error_ellipse


@dataclass(frozen=True)
class ViewPose:
    """A robot pose: local ENU position (m) and heading (deg clockwise from grid north)."""

    x_m: float
    y_m: float
    heading_deg: float


@dataclass(frozen=True)
class PlanNoise:
    """1-sigma noise the plan assumes. position/heading_correlation: the correlation of
    two views' position (heading) errors (GPS bias shared between fixes seconds apart; a
    heading change measured by the filter). sigma_diameter_px: when given, each view's
    apparent diameter is fused (known-size ranging of a target of target_diameter_m)."""

    sigma_position_m: float = 0.5
    sigma_heading_deg: float = 0.25
    sigma_pixel: float = 0.5
    sigma_diameter_px: float | None = None
    target_diameter_m: float = 1.0
    position_correlation: float = 0.0
    heading_correlation: float = 0.0


@dataclass(frozen=True)
class PlanLimits:
    """Where the robot may go. Field names follow robot/mission_config.BaselineConfig."""

    max_leg_m: float = 15.0
    min_leg_m: float = 2.0
    min_standoff_m: float = 5.0
    fov_margin_deg: float = 4.0
    max_view_angle_deg: float = 50.0
    min_view_angle_deg: float = 0.0
    geofence_center_en: tuple[float, float] = (0.0, 0.0)
    geofence_radius_m: float = math.inf
    grid_step_m: float = 1.0
    grid_step_deg: float = 10.0
    objective: Literal["semi_major", "trace"] = "semi_major"


@dataclass(frozen=True)
class ViewPlan:
    """The chosen viewpoint and the target covariance predicted with it."""

    pose: ViewPose                       # where to go and which way to face
    leg_m: float                         # straight-line distance from the start pose
    covariance_enu: NDArray[np.float64]  # (3, 3) predicted (CRLB) with the new view, m^2
    ellipse_95: ErrorEllipse             # its horizontal 95 % ellipse
    semi_major_95_m: float               # = ellipse_95.semi_major_m
    current_semi_major_95_m: float       # the same without the new view (inf if unbounded)
    target_enu_m: NDArray[np.float64]    # (3,) predicted target used for the plan
    candidates: int                      # candidates scored (feasible ones)


def _noise_for(noise: PlanNoise, n_views: int) -> cr.Noise:
    cov = cr.independent_pose_covariance(noise.sigma_position_m, noise.sigma_heading_deg,
                                         n_views, noise.position_correlation,
                                         noise.heading_correlation)
    sd = None if noise.sigma_diameter_px is None else np.full(n_views,
                                                              noise.sigma_diameter_px)
    return cr.Noise(sigma_pixel=np.full(n_views, noise.sigma_pixel), pose_covariance=cov,
                    sigma_diameter_px=sd)


def _model(camera: CameraModel, mount: CameraMount, n_views: int,
           noise: PlanNoise) -> cr.ViewModel:
    with_d = noise.sigma_diameter_px is not None
    return cr.ViewModel(camera, mount, n_views, with_diameter=(with_d,) * n_views,
                        target_diameter_m=noise.target_diameter_m if with_d else None)


def predicted_covariance(camera: CameraModel, mount: CameraMount, views: Sequence[ViewPose],
                         target_enu_m: ArrayLike, noise: PlanNoise) -> NDArray[np.float64]:
    """The Cramér–Rao bound (3, 3) of the target seen from `views` (NaN if unbounded)."""
    n = len(views)
    model = _model(camera, mount, n, noise)
    theta = cr.theta_from(target_enu_m, [(v.x_m, v.y_m, v.heading_deg) for v in views])
    return cr.crlb(model, _noise_for(noise, n), theta[None, :])[0]


def _semi_major(cov: NDArray) -> NDArray:
    """Semi-major axis of the horizontal 95 % ellipse of covariances (M, 3, 3)."""
    en = cov[:, :2, :2]
    tr = en[:, 0, 0] + en[:, 1, 1]
    det = en[:, 0, 0] * en[:, 1, 1] - en[:, 0, 1] ** 2
    lam = 0.5 * tr + np.sqrt(np.clip(0.25 * tr * tr - det, 0.0, None))
    out = np.sqrt(CHI2_95_2DOF * np.clip(lam, 0.0, None))
    out[~np.all(np.isfinite(en), axis=(1, 2)) | (lam < 0)] = np.inf
    return out


def _objective(cov: NDArray, kind: str) -> NDArray:
    if kind == "trace":
        out = np.trace(cov[:, :2, :2], axis1=1, axis2=2)
        out[~np.isfinite(out)] = np.inf
        return out
    return _semi_major(cov)


def _check_limits(limits: PlanLimits) -> None:
    for name in ("max_leg_m", "grid_step_m", "grid_step_deg", "geofence_radius_m"):
        v = getattr(limits, name)
        if not (v > 0.0):
            raise InputError(f"plan limits: {name} must be positive (got {v})")
    if not (0.0 <= limits.min_leg_m <= limits.max_leg_m):
        raise InputError(f"plan limits: need 0 <= min_leg_m <= max_leg_m (got "
                         f"{limits.min_leg_m}, {limits.max_leg_m})")


def _candidate_poses(start: ViewPose, radii: NDArray, angles_deg: NDArray) -> NDArray:
    r, a = np.meshgrid(radii, angles_deg, indexing="ij")
    a_rad = np.radians(a.ravel())
    return np.column_stack((start.x_m + r.ravel() * np.sin(a_rad),
                            start.y_m + r.ravel() * np.cos(a_rad)))


class _Scorer:
    """Scores candidate positions (K, 2) for one planning problem."""

    def __init__(self, camera: CameraModel, mount: CameraMount, views: Sequence[ViewPose],
                 target: NDArray, extremes: NDArray, noise: PlanNoise, limits: PlanLimits,
                 start: ViewPose) -> None:
        self.camera, self.mount, self.views = camera, mount, list(views)
        self.target, self.extremes = target, extremes
        self.noise, self.limits, self.start = noise, limits, start
        n = len(self.views) + 1
        self.model = _model(camera, mount, n, noise)
        self.cr_noise = _noise_for(noise, n)
        self.half_fov_x = math.atan2(camera.width / 2.0, camera.fx)
        self.half_fov_y = math.atan2(camera.height / 2.0, camera.fy)

    def headings(self, xy: NDArray) -> tuple[NDArray, NDArray]:
        """Robot headings facing the uncertain target from xy (K, 2), and whether the
        uncertain target's bearings fit in the field of view with the margin."""
        b = np.stack([bearing_deg(p[0] - xy[:, 0], p[1] - xy[:, 1]) for p in self.extremes],
                     axis=1)                                             # (K, E)
        b0 = bearing_deg(self.target[0] - xy[:, 0], self.target[1] - xy[:, 1])
        rel = heading_difference_deg(b, b0[:, None])
        centre = b0 + 0.5 * (rel.max(axis=1) + rel.min(axis=1))
        span = rel.max(axis=1) - rel.min(axis=1)
        usable = 2.0 * (math.degrees(self.half_fov_x) - self.limits.fov_margin_deg)
        heading = wrap_heading_deg(centre - self.mount.yaw_deg)
        return np.asarray(heading, dtype=float), span <= usable

    def score(self, xy: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """(objective (K,), covariance (K, 3, 3), headings (K,)); inf where infeasible."""
        lim = self.limits
        k = len(xy)
        heading, fits = self.headings(xy)
        d_target = np.hypot(xy[:, 0] - self.target[0], xy[:, 1] - self.target[1])
        leg = np.hypot(xy[:, 0] - self.start.x_m, xy[:, 1] - self.start.y_m)
        fence = np.hypot(xy[:, 0] - lim.geofence_center_en[0],
                         xy[:, 1] - lim.geofence_center_en[1])
        ok = fits & (d_target >= lim.min_standoff_m) & (fence <= lim.geofence_radius_m) \
            & (leg <= lim.max_leg_m + 1e-9) & (leg >= lim.min_leg_m - 1e-9)
        to_new = np.column_stack((xy - self.target[:2], np.zeros(k) - self.target[2]))
        to_new /= np.linalg.norm(to_new, axis=1, keepdims=True)
        for v in self.views:
            old = np.array([v.x_m - self.target[0], v.y_m - self.target[1], -self.target[2]])
            old /= np.linalg.norm(old)
            angle = np.degrees(np.arccos(np.clip(to_new @ old, -1.0, 1.0)))
            ok &= (angle <= lim.max_view_angle_deg) & (angle >= lim.min_view_angle_deg)
        obj = np.full(k, np.inf)
        cov = np.full((k, 3, 3), np.nan)
        if np.any(ok):
            old = np.array([(v.x_m, v.y_m, v.heading_deg) for v in self.views])
            rows = np.zeros((int(ok.sum()), self.model.n_params))
            rows[:, :3] = self.target
            rows[:, 3:3 + 3 * len(old)] = old.ravel()
            rows[:, 3 + 3 * len(old):3 + 3 * len(old) + 3] = np.column_stack(
                (xy[ok], heading[ok]))
            # The camera must see the uncertain target: check with the exact projection.
            seen = self._in_view(rows)
            c = cr.crlb(self.model, self.cr_noise, rows)
            o = _objective(c, lim.objective)
            o[~seen] = np.inf
            obj[ok], cov[ok] = o, c
        return obj, cov, heading

    def _in_view(self, rows: NDArray) -> NDArray:
        n = self.model.n_views
        single = cr.ViewModel(self.camera, self.mount, 1)
        pose = rows[:, 3 + 3 * (n - 1):3 + 3 * n]
        ok = np.ones(len(rows), dtype=bool)
        tan_x = math.tan(self.half_fov_x - math.radians(self.limits.fov_margin_deg))
        tan_y = math.tan(self.half_fov_y)
        for p in self.extremes:
            th = np.column_stack((np.tile(p, (len(rows), 1)), pose))
            centers, r_wc = single.camera_geometry(th)
            pc = np.einsum("mji,mj->mi", r_wc[:, 0], p - centers[:, 0])
            with np.errstate(divide="ignore", invalid="ignore"):
                ok &= (pc[:, 2] > 0.0) & (np.abs(pc[:, 0] / pc[:, 2]) <= tan_x + 1e-9) \
                    & (np.abs(pc[:, 1] / pc[:, 2]) <= tan_y)
        return ok


def _search(scorer: _Scorer, start: ViewPose, limits: PlanLimits) -> tuple[int, NDArray]:
    """Grid search, then pattern search about the best: (feasible count, best xy)."""
    lo = max(limits.min_leg_m, 1e-3)
    radii = np.arange(lo, limits.max_leg_m + 1e-9, limits.grid_step_m)
    if radii.size == 0 or radii[-1] < limits.max_leg_m - 1e-9:
        radii = np.append(radii, limits.max_leg_m)
    angles = np.arange(0.0, 360.0, limits.grid_step_deg)
    xy = _candidate_poses(start, radii, angles)
    obj, _, _ = scorer.score(xy)
    feasible = int(np.sum(np.isfinite(obj)))
    if feasible == 0:
        raise DegenerateGeometryError(
            "plan: no viewpoint within the leg limits, the geofence, the standoff and the "
            "field of view sees the target; widen the limits")
    best = xy[int(np.argmin(obj))]
    best_obj = float(np.min(obj))
    step = 0.5 * limits.grid_step_m
    for _ in range(6):
        offsets = np.array([(dx, dy) for dx in (-step, 0.0, step) for dy in (-step, 0.0, step)
                            if dx or dy])
        cand = best + offsets
        o, _, _ = scorer.score(cand)
        i = int(np.argmin(o))
        if o[i] < best_obj:
            best, best_obj = cand[i], float(o[i])
        else:
            step *= 0.5
    return feasible, best


def _finish(scorer: _Scorer, views: Sequence[ViewPose], start: ViewPose, feasible: int,
            best: NDArray, camera: CameraModel, mount: CameraMount,
            noise: PlanNoise) -> ViewPlan:
    obj, cov, heading = scorer.score(best[None, :])
    if not np.isfinite(obj[0]):
        raise DegenerateGeometryError("plan: the refined viewpoint is infeasible")
    c = cov[0]
    current = math.inf
    if len(views) >= 1:
        try:
            cur = predicted_covariance(camera, mount, views, scorer.target, noise)
            current = float(_semi_major(cur[None])[0])
        except (np.linalg.LinAlgError, ValueError):
            current = math.inf
        if len(views) == 1 and noise.sigma_diameter_px is None:
            current = math.inf          # one bearing alone bounds nothing in range
    ell = error_ellipse(c[:2, :2])
    pose = ViewPose(float(best[0]), float(best[1]), float(heading[0]))
    return ViewPlan(pose=pose, leg_m=float(math.hypot(best[0] - start.x_m,
                                                       best[1] - start.y_m)),
                    covariance_enu=c, ellipse_95=ell, semi_major_95_m=ell.semi_major_m,
                    current_semi_major_95_m=current,
                    target_enu_m=np.asarray(scorer.target, dtype=float), candidates=feasible)


def plan_baseline(camera: CameraModel, mount: CameraMount, view1: ViewPose,
                  pixel: ArrayLike, range_m: float, range_sigma_m: float,
                  noise: PlanNoise = PlanNoise(), limits: PlanLimits = PlanLimits()
                  ) -> ViewPlan:
    """The second viewpoint minimising the predicted covariance, from view 1's pose, the
    target's pixel in view 1 and a range prior (range_m +- range_sigma_m, e.g. from
    vision.ranging.range_from_known_size). Raises DegenerateGeometryError when no
    viewpoint is feasible, InputError for bad limits."""
    _check_limits(limits)
    cr.check_finite_positive("range_m", range_m)
    if not (math.isfinite(range_sigma_m) and range_sigma_m >= 0.0):
        raise InputError(f"range_sigma_m: must be finite and >= 0 (got {range_sigma_m})")
    base = cr.ViewModel(camera, mount, 1)
    pose1 = (view1.x_m, view1.y_m, view1.heading_deg)
    target = cr.ray_point(base, pose1, pixel, range_m)
    near = max(range_m - 2.0 * range_sigma_m, 0.25 * range_m)
    extremes = np.stack([cr.ray_point(base, pose1, pixel, r)
                         for r in (near, range_m, range_m + 2.0 * range_sigma_m)])
    scorer = _Scorer(camera, mount, [view1], target, extremes, noise, limits, view1)
    feasible, best = _search(scorer, view1, limits)
    return _finish(scorer, [view1], view1, feasible, best, camera, mount, noise)


def plan_next_view(camera: CameraModel, mount: CameraMount, views: Sequence[ViewPose],
                   target_enu_m: ArrayLike, noise: PlanNoise = PlanNoise(),
                   limits: PlanLimits = PlanLimits(), *,
                   target_covariance_enu: ArrayLike | None = None,
                   start: ViewPose | None = None) -> ViewPlan:
    """Next-best view: the (k+1)-th viewpoint minimising the predicted covariance with the
    k views so far, about the current estimate `target_enu_m` (with its covariance, if
    given, for the field-of-view check: the 95 % ellipse's extremes must be seen). Legs are
    measured from `start` (default: the last view)."""
    _check_limits(limits)
    if not views:
        raise InputError("plan_next_view: need at least one view so far")
    target = np.asarray(target_enu_m, dtype=float).reshape(3)
    extremes = [target]
    if target_covariance_enu is not None:
        c = np.asarray(target_covariance_enu, dtype=float)[:2, :2]
        w, v = np.linalg.eigh(0.5 * (c + c.T))
        for k in range(2):
            d = math.sqrt(CHI2_95_2DOF * max(float(w[k]), 0.0)) * v[:, k]
            extremes += [target + np.array([d[0], d[1], 0.0]),
                         target - np.array([d[0], d[1], 0.0])]
    begin = start or views[-1]
    scorer = _Scorer(camera, mount, views, target, np.stack(extremes), noise, limits, begin)
    feasible, best = _search(scorer, begin, limits)
    return _finish(scorer, views, begin, feasible, best, camera, mount, noise)
