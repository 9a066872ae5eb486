"""Choosing the next viewpoint: the one that minimises the predicted covariance.

Pure (numpy only). A view from position p_i measures the bearing to the target; to first
order a bearing error d_theta moves the target across the line of sight by r_i d_theta,
and the view's own position error moves it by the same amount as the position. So each
view informs the target's position along n_i, the unit normal of its line of sight, with
variance r_i^2 sigma_bearing^2 + sigma_position^2, and the predicted covariance of the
triangulated point is the inverse of the summed information

    P = ( sum_i n_i n_i^T / (r_i^2 sigma_b^2 + sigma_p^2) )^-1,

the 2-D form of eqs. 6.1-6.5 for bearing-only triangulation. The range prior (from the
target's apparent size, eq. 5.3) gives the predicted target point; its spread along view
1's ray decides how far off the prediction can be, which the field-of-view margin must
absorb at the new viewpoint.

Candidates lie on a polar grid about the current position (`grid_step_m`,
`grid_step_deg`) within the leg budget, the geofence and the remaining path budget; a
candidate is kept when the whole 2-sigma range interval of the target, seen from it,
stays inside the half field of view minus the margin, when it stands off the target by
`min_standoff_m`, and when the angle at the target between it and view 1 stays within
`max_view_angle_deg` (a flat target gets too oblique beyond). The cheapest of the best
(within 2 % of the smallest predicted semi-major axis) wins: fewer metres driven.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nav.frames import bearing_deg, heading_difference_deg

CHI2_2DOF_95 = 5.991464547107979  # chi-square 95 % quantile, 2 degrees of freedom


@dataclass(frozen=True)
class ViewGeometry:
    """A view already taken (or planned): where from, in local ENU metres."""

    x_m: float
    y_m: float


@dataclass(frozen=True)
class PlanConstraints:
    half_fov_deg: float
    fov_margin_deg: float
    max_leg_m: float
    min_leg_m: float
    min_standoff_m: float
    max_view_angle_deg: float
    geofence_center_en: tuple[float, float]
    geofence_radius_m: float
    geofence_margin_m: float = 2.0
    path_left_m: float = math.inf
    grid_step_m: float = 1.0
    grid_step_deg: float = 10.0


@dataclass(frozen=True)
class ViewPlan:
    x_m: float
    y_m: float
    face_heading_deg: float       # towards the predicted target
    leg_m: float
    predicted_cov_en: NDArray[np.float64]
    predicted_semi_major_m: float  # of the 95 % ellipse
    candidates: int                # how many satisfied every constraint


def semi_major_95_m(cov_en: NDArray[np.float64]) -> float:
    w = np.linalg.eigvalsh(0.5 * (cov_en + cov_en.T))
    return float(math.sqrt(CHI2_2DOF_95 * max(float(w[-1]), 0.0)))


def bearing_information(views_en: NDArray[np.float64], target_en: NDArray[np.float64],
                        sigma_bearing_rad: float, sigma_position_m: float
                        ) -> NDArray[np.float64]:
    """Summed 2x2 information of bearing views (K, 2) on the target: (..., 2, 2) when
    `views_en` has leading batch dimensions (..., K, 2)."""
    d = target_en - views_en
    r2 = np.sum(d * d, axis=-1)
    r = np.sqrt(r2)
    n = np.stack((-d[..., 1], d[..., 0]), axis=-1) / r[..., None]
    var = r2 * sigma_bearing_rad ** 2 + sigma_position_m ** 2
    return np.einsum("...ki,...kj,...k->...ij", n, n, 1.0 / var)


def predicted_covariance(views: Sequence[ViewGeometry], target_en: Sequence[float],
                         sigma_bearing_rad: float, sigma_position_m: float
                         ) -> NDArray[np.float64]:
    """The predicted 2x2 covariance of the target from `views` (inf when singular)."""
    pts = np.array([[v.x_m, v.y_m] for v in views], dtype=float)
    info = bearing_information(pts, np.asarray(target_en, dtype=float), sigma_bearing_rad,
                               sigma_position_m)
    if abs(np.linalg.det(info)) < 1e-18:
        return np.full((2, 2), math.inf)
    return np.linalg.inv(info)


def plan_next_view(views: Sequence[ViewGeometry], current_en: Sequence[float],
                   target_en: Sequence[float], target_range_sigma_m: float,
                   sigma_bearing_rad: float, sigma_position_m: float,
                   constraints: PlanConstraints) -> ViewPlan | None:
    """The viewpoint to drive to next, or None when no candidate meets the constraints.

    `target_range_sigma_m`: 1-sigma of the predicted target along view 1's line of sight
    (the range prior's, or the current estimate's largest).
    """
    c = constraints
    cur = np.asarray(current_en, dtype=float)
    tgt = np.asarray(target_en, dtype=float)
    taken = np.array([[v.x_m, v.y_m] for v in views], dtype=float)
    first = taken[0]
    radii = np.arange(c.min_leg_m, c.max_leg_m + 1e-9, c.grid_step_m)
    angles = np.radians(np.arange(0.0, 360.0, c.grid_step_deg))
    rr, aa = np.meshgrid(radii, angles, indexing="ij")
    cand = cur + np.stack((rr.ravel() * np.sin(aa.ravel()), rr.ravel() * np.cos(aa.ravel())),
                          axis=-1)  # heading-style angles: clockwise from north
    leg = np.hypot(*(cand - cur).T)
    center = np.asarray(c.geofence_center_en, dtype=float)
    ok = np.hypot(*(cand - center).T) <= c.geofence_radius_m - c.geofence_margin_m
    ok &= leg <= c.path_left_m
    to_t = tgt - cand
    range_t = np.hypot(*to_t.T)
    ok &= range_t >= max(c.min_standoff_m, 1e-6)
    # Angle at the target between view 1 and the candidate.
    a1 = first - tgt
    a2 = cand - tgt
    cosang = (a2 @ a1) / (np.hypot(*a2.T) * max(float(np.hypot(*a1)), 1e-9))
    ok &= np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0))) <= c.max_view_angle_deg
    # The 2-sigma range interval along view 1's ray must stay inside the field of view
    # (minus the margin) of a camera at the candidate facing the predicted target.
    ray = tgt - first
    ray_len = float(np.hypot(*ray))
    unit = ray / max(ray_len, 1e-9)
    near = first + unit * max(ray_len - 2.0 * target_range_sigma_m, 0.5)
    far = first + unit * (ray_len + 2.0 * target_range_sigma_m)
    face = np.asarray(bearing_deg(to_t[:, 0], to_t[:, 1]), dtype=float)
    limit = c.half_fov_deg - c.fov_margin_deg
    for end in (near, far):
        d = end - cand
        off = np.asarray(heading_difference_deg(bearing_deg(d[:, 0], d[:, 1]), face))
        ok &= np.abs(off) <= limit
    if not np.any(ok):
        return None
    idx = np.flatnonzero(ok)
    stacked = np.concatenate((np.broadcast_to(taken, (len(idx),) + taken.shape),
                              cand[idx][:, None, :]), axis=1)
    info = bearing_information(stacked, tgt, sigma_bearing_rad, sigma_position_m)
    det = np.linalg.det(info)
    good = det > 1e-18
    if not np.any(good):
        return None
    idx, info = idx[good], info[good]
    covs = np.linalg.inv(info)
    semi = np.sqrt(CHI2_2DOF_95 * np.linalg.eigvalsh(covs)[:, -1].clip(0.0))
    best = float(semi.min())
    near_best = np.flatnonzero(semi <= best * 1.02)
    pick = near_best[int(np.argmin(leg[idx][near_best]))]
    i = int(idx[pick])
    return ViewPlan(x_m=float(cand[i, 0]), y_m=float(cand[i, 1]),
                    face_heading_deg=float(face[i]), leg_m=float(leg[i]),
                    predicted_cov_en=covs[pick], predicted_semi_major_m=float(semi[pick]),
                    candidates=int(len(idx)))
