"""Motion stereo: the target from two or more views of one (or several) cameras.

Three forms, from the thesis's simplest to the general one:

- `parallel_stereo`: parallel image planes, eqs. 5.5-5.7, in metres on the sensor;
- `two_view_depths`: two views related by X2 = R X1 + T (DESIGN.md's relative pose), the
  depths of both views by least squares, eqs. 5.10-5.14 (seed 003 eqs. 3.2-3.4 is the
  same system, with its closed form);
- `triangulate_views`: N >= 2 views in the world frame; linear least squares on the
  viewing rays (the midpoint method: the point nearest all rays), then Gauss-Newton on
  the reprojection error in pixels through the full camera model (Brown distortion).

`triangulate_points_batch` is the linear step alone, vectorised over many problems (for
Monte Carlo): it does not refine.

Frames: world = local ENU of the poses (vision.pose), camera = OpenCV (x right, y down,
z along the optical axis). A pose maps camera to world: X_w = R_wc X_c + C.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from config.errors import DegenerateGeometryError, InputError
from vision.camera import CameraModel
from vision.pose import CameraPose

# Gauss-Newton stops when a step moves the point less than this fraction of its distance
# from the cameras (1e-12 of 100 m is 0.1 nm), or after _GN_MAX_ITER iterations.
_GN_REL_STEP_TOL = 1e-12
_GN_MAX_ITER = 30


@dataclass(frozen=True)
class Triangulation:
    """A triangulated target and the quality figures of its geometry."""

    point_enu_m: NDArray      # (3,) target in the local world frame of the poses
    ranges_m: NDArray         # (N,) distance camera centre -> target, per view
    depths_m: NDArray         # (N,) depth along each optical axis
    triangulation_angle_deg: float  # largest angle between any two viewing rays at the target
    reprojection_rms_px: float      # sqrt(mean over views of |residual|^2)
    residuals_px: NDArray     # (N, 2) observed - reprojected pixels


# --------------------------------------------------------------------------------------
# The thesis's forms
# --------------------------------------------------------------------------------------

def parallel_stereo(x_left_m: float, x_right_m: float, y_left_m: float, baseline_m: float,
                    focal_m: float) -> tuple[float, float, float]:
    """Target (X, Y, Z) in the left camera's frame for parallel image planes.

    Eqs. 5.5-5.7: Z = b f / (x'_l - x'_r), X = x'_l Z / f, Y = y'_l Z / f, with x', y' the
    target's image position on the sensor in metres from the optical axis (x' right, y'
    in the same sense as Y) and the right camera displaced by +b along the left camera's
    x axis. Raises DegenerateGeometryError when the disparity is not positive (rays
    parallel or crossing behind the cameras).
    """
    values = (x_left_m, x_right_m, y_left_m, baseline_m, focal_m)
    if not all(math.isfinite(float(v)) for v in values):
        raise InputError(f"parallel_stereo: inputs must be finite (got {values})")
    if focal_m <= 0.0 or baseline_m <= 0.0:
        raise InputError(f"parallel_stereo: focal_m and baseline_m must be positive "
                         f"(got focal_m={focal_m}, baseline_m={baseline_m})")
    disparity_m = float(x_left_m) - float(x_right_m)
    if disparity_m <= 0.0:
        raise DegenerateGeometryError(
            f"parallel stereo: disparity x'_l - x'_r = {disparity_m:.3g} m is not positive; "
            "the rays are parallel or meet behind the cameras")
    z = baseline_m * focal_m / disparity_m       # (5.5)
    x = x_left_m * z / focal_m                   # (5.6)
    y = y_left_m * z / focal_m                   # (5.7)
    return float(x), float(y), float(z)


def _as_ray3(ray: ArrayLike, name: str) -> NDArray[np.float64]:
    r = np.asarray(ray, dtype=float).reshape(-1)
    if r.shape == (2,):
        r = np.array([r[0], r[1], 1.0])
    if r.shape != (3,) or not np.all(np.isfinite(r)):
        raise InputError(f"two_view_depths: {name} must be 2 or 3 finite numbers (got {ray!r})")
    return r


def two_view_depths(ray1_norm: ArrayLike, ray2_norm: ArrayLike, R: ArrayLike,
                    T: ArrayLike) -> tuple[float, float]:
    """Depths (z1, z2) of a point seen along ray1 in view 1 and ray2 in view 2.

    The views are related by X2 = R X1 + T (DESIGN.md). With X1 = z1 m1 and X2 = z2 m2,
    m = (x'/f, y'/f, 1) the normalised image point (eqs. 5.13-5.14; a 2-vector is taken as
    (x'/f, y'/f)), the three rows of

        z1 (R m1) - z2 m2 = -T                      (eqs. 5.10-5.12, seed 003 eq. 3.2)

    are solved for (z1, z2) by least squares (seed 003 eq. 3.3). The thesis's printed
    5.10-5.12 all have x'_r/f z_r on the right; the correct right-hand sides are
    x'_r/f z_r, y'_r/f z_r and z_r, one per row of R, which is what is solved here. The
    2x2 normal equations have the closed form of seed 003 eq. 3.4 (derived again here for
    this sign convention): with a = R m1, b = m2, D = |a|^2 |b|^2 - (a.b)^2,

        z1 = ((a.b)(b.T) - |b|^2 (a.T)) / D,   z2 = (|a|^2 (b.T) - (a.b)(a.T)) / D.

    If the rays are given with another scale (e.g. unit vectors), the results are the
    scale factors along them (ranges for unit rays) instead of depths.
    """
    m1 = _as_ray3(ray1_norm, "ray1_norm")
    m2 = _as_ray3(ray2_norm, "ray2_norm")
    r = np.asarray(R, dtype=float)
    t = np.asarray(T, dtype=float).reshape(-1)
    if r.shape != (3, 3) or t.shape != (3,) or not (np.all(np.isfinite(r))
                                                   and np.all(np.isfinite(t))):
        raise InputError("two_view_depths: R must be a finite 3x3 matrix and T 3 finite numbers")
    a = r @ m1
    b = m2
    aa, bb, ab = float(a @ a), float(b @ b), float(a @ b)
    at, bt = float(a @ t), float(b @ t)
    det = aa * bb - ab * ab
    if det <= 1e-24 * aa * bb:
        raise DegenerateGeometryError("two-view depths: the two rays are parallel")
    z1 = (ab * bt - bb * at) / det
    z2 = (aa * bt - ab * at) / det
    return z1, z2


def two_view_depths_lstsq(ray1_norm: ArrayLike, ray2_norm: ArrayLike, R: ArrayLike,
                          T: ArrayLike) -> tuple[float, float]:
    """The same as `two_view_depths` through a generic least-squares solve of the 3x2
    system (what the thesis's MATLAB `A\\B` does); kept to check the closed form."""
    m1 = _as_ray3(ray1_norm, "ray1_norm")
    m2 = _as_ray3(ray2_norm, "ray2_norm")
    a = np.column_stack((np.asarray(R, dtype=float) @ m1, -m2))
    sol, *_ = np.linalg.lstsq(a, -np.asarray(T, dtype=float).reshape(3), rcond=None)
    return float(sol[0]), float(sol[1])


# --------------------------------------------------------------------------------------
# Projection with its Jacobian, vectorised over views
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Views:
    """The per-view constants of a triangulation, stacked as arrays."""

    centers: NDArray   # (N, 3) camera centres, world
    r_cw: NDArray      # (N, 3, 3) world -> camera rotations (R_wc transposed)
    f: NDArray         # (N, 2) fx, fy
    c: NDArray         # (N, 2) cx, cy
    k: NDArray         # (N, 5) k1, k2, p1, p2, k3
    distorted: bool


def _stack_views(cameras: Sequence[CameraModel], poses: Sequence[CameraPose]) -> _Views:
    centers = np.empty((len(poses), 3))
    r_cw = np.empty((len(poses), 3, 3))
    for i, pose in enumerate(poses):
        centers[i] = pose.center_enu_m
        r_cw[i] = np.asarray(pose.r_world_camera).T
    f = np.array([(cam.fx, cam.fy) for cam in cameras], dtype=float)
    c = np.array([(cam.cx, cam.cy) for cam in cameras], dtype=float)
    k = np.array([cam.distortion for cam in cameras], dtype=float)
    if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(r_cw))):
        raise InputError("triangulate: camera poses must be finite")
    return _Views(centers, r_cw, f, c, k, bool(np.any(k != 0.0)))


def _project(views: _Views, point: NDArray, jacobian: bool = True
             ) -> tuple[NDArray, NDArray | None, NDArray]:
    """Pixels (N, 2) of a world point in every view, their Jacobian (N, 2, 3) with respect
    to the point, and the depths (N,). OpenCV's Brown model (k1, k2, p1, p2, k3)."""
    pc = np.einsum("nij,nj->ni", views.r_cw, point - views.centers)
    z = pc[:, 2]
    x = pc[:, 0] / z
    y = pc[:, 1] / z
    if views.distorted:
        k1, k2, p1, p2, k3 = views.k.T
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    else:
        xd, yd = x, y
    uv = np.column_stack((xd, yd)) * views.f + views.c
    if not jacobian:
        return uv, None, z
    # d(xd, yd)/d(x, y)
    if views.distorted:
        d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
        a = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x
        b = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
        d = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x
    else:
        a = d = np.ones_like(x)
        b = np.zeros_like(x)
    inv_z = 1.0 / z
    # d(x, y)/d(pc) = [[1/z, 0, -x/z], [0, 1/z, -y/z]]; chain through the distortion and
    # the focal lengths, then d(pc)/d(point) = r_cw.
    fx, fy = views.f[:, 0], views.f[:, 1]
    j = np.empty((len(z), 2, 3))
    j[:, 0, 0] = fx * a * inv_z
    j[:, 0, 1] = fx * b * inv_z
    j[:, 0, 2] = -fx * (a * x + b * y) * inv_z
    j[:, 1, 0] = fy * b * inv_z
    j[:, 1, 1] = fy * d * inv_z
    j[:, 1, 2] = -fy * (b * x + d * y) * inv_z
    return uv, j @ views.r_cw, z


# --------------------------------------------------------------------------------------
# N views
# --------------------------------------------------------------------------------------

def _world_rays(cameras: Sequence[CameraModel], views: _Views, uv: NDArray) -> NDArray:
    """Unit viewing rays (N, 3) in the world frame through the observed pixels."""
    n = len(cameras)
    first = cameras[0]
    if all(cam is first for cam in cameras):
        rays_c = first.rays_from_pixels(uv)          # one OpenCV call for all views
    else:
        rays_c = np.empty((n, 3))
        for i, cam in enumerate(cameras):
            rays_c[i] = cam.rays_from_pixels(uv[i])[0]
    # R_wc @ ray == ray @ R_cw (row vectors)
    return np.einsum("nji,nj->ni", views.r_cw, rays_c)


def _max_ray_angle_rad(directions: NDArray) -> float:
    """Largest angle between any two of the (unit) directions, accurate near zero."""
    cos = directions @ directions.T
    i, j = np.unravel_index(np.argmin(cos), cos.shape)
    a, b = directions[i], directions[j]
    cross = math.sqrt((a[1] * b[2] - a[2] * b[1]) ** 2 + (a[2] * b[0] - a[0] * b[2]) ** 2
                      + (a[0] * b[1] - a[1] * b[0]) ** 2)
    return math.atan2(cross, float(cos[i, j]))


def _condition(matrix: NDArray) -> float:
    eig = np.linalg.eigvalsh(matrix)
    if not np.all(np.isfinite(eig)) or eig[0] <= 0.0:
        return math.inf
    return float(eig[-1] / eig[0])


def triangulate_views(cameras: Sequence[CameraModel], poses: Sequence[CameraPose],
                      pixels: ArrayLike, *, min_angle_deg: float = 1.0,
                      refine: bool = True, max_condition: float = 1e8) -> Triangulation:
    """Triangulate one target seen at `pixels[i]` by `cameras[i]` at `poses[i]`.

    Linear least squares on the undistorted viewing rays (midpoint method), then, if
    `refine`, Gauss-Newton (with step halving) on the reprojection error in pixels through
    each camera's full model with distortion. Raises InputError for malformed input and
    DegenerateGeometryError when the geometry cannot give an answer: fewer than 2 views,
    rays nearer parallel than `min_angle_deg`, a condition number of the normal equations
    above `max_condition`, the point at or behind a camera, or a non-finite result.
    """
    n = len(cameras)
    if n != len(poses):
        raise InputError(f"triangulate: {n} cameras but {len(poses)} poses; need one per view")
    try:
        uv = np.asarray(pixels, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"triangulate: pixels must be numbers (got {pixels!r})") from exc
    if uv.shape != (n, 2):
        raise InputError(f"triangulate: pixels must have shape ({n}, 2), one (u, v) per view "
                         f"(got shape {uv.shape})")
    if not np.all(np.isfinite(uv)):
        raise InputError("triangulate: pixels must be finite (got NaN or inf)")
    if n < 2:
        raise DegenerateGeometryError(
            f"triangulation needs at least 2 views of the target (got {n})")
    if not (math.isfinite(min_angle_deg) and min_angle_deg >= 0.0):
        raise InputError(f"triangulate: min_angle_deg must be >= 0 (got {min_angle_deg})")
    views = _stack_views(cameras, poses)

    directions = _world_rays(cameras, views, uv)
    if not np.all(np.isfinite(directions)):
        raise DegenerateGeometryError("triangulation: a pixel does not back-project to a ray "
                                      "(undistortion failed)")
    ray_angle_deg = math.degrees(_max_ray_angle_rad(directions))
    if ray_angle_deg < min_angle_deg:
        raise DegenerateGeometryError(
            f"triangulation: viewing rays are near parallel ({ray_angle_deg:.3g} deg between "
            f"them, minimum {min_angle_deg:g} deg); move further between views")
    a = n * np.eye(3) - directions.T @ directions
    cond = _condition(a)
    if cond > max_condition:
        raise DegenerateGeometryError(
            f"triangulation: ill-conditioned ray system (condition {cond:.3g} > "
            f"{max_condition:.3g})")
    b = views.centers.sum(axis=0) - directions.T @ np.einsum("ni,ni->n", directions,
                                                             views.centers)
    point = np.linalg.solve(a, b)
    _check_in_front(views, point, "linear solution")

    uv_hat, jac, depths = _project(views, point, jacobian=refine)
    res = uv - uv_hat
    cost = float(np.sum(res * res))
    if refine:
        # Stop when a step is below _GN_REL_STEP_TOL of the distance to the cameras.
        tol_m = _GN_REL_STEP_TOL * float(np.max(np.linalg.norm(point - views.centers, axis=1)))
        for iteration in range(_GN_MAX_ITER):
            h = np.einsum("nki,nkj->ij", jac, jac)
            g = np.einsum("nki,nk->i", jac, res)
            if iteration == 0:
                cond = _condition(h)
                if cond > max_condition:
                    raise DegenerateGeometryError(
                        f"triangulation: ill-conditioned reprojection normal equations "
                        f"(condition {cond:.3g} > {max_condition:.3g})")
            step = np.linalg.solve(h, g)
            if float(np.linalg.norm(step)) <= tol_m:
                point = point + step
                uv_hat, jac, depths = _project(views, point, jacobian=False)
                res = uv - uv_hat
                cost = float(np.sum(res * res))
                break
            # Step halving keeps the point in front of the cameras and the cost falling.
            for _halving in range(12):
                trial = point + step
                uv_t, jac_t, depths_t = _project(views, trial)
                res_t = uv - uv_t
                cost_t = float(np.sum(res_t * res_t))
                if np.all(depths_t > 0.0) and cost_t <= cost * (1.0 + 1e-12):
                    break
                step = 0.5 * step
            else:
                break        # no descent along the Gauss-Newton direction: at the minimum
            point, uv_hat, jac, depths, res, cost = trial, uv_t, jac_t, depths_t, res_t, cost_t
    if not (np.all(np.isfinite(point)) and math.isfinite(cost)):
        raise DegenerateGeometryError("triangulation: the solution is not finite")
    _check_in_front(views, point, "solution")

    to_target = point - views.centers
    ranges = np.linalg.norm(to_target, axis=1)
    angle_deg = math.degrees(_max_ray_angle_rad(to_target / ranges[:, None]))
    if angle_deg < min_angle_deg:
        raise DegenerateGeometryError(
            f"triangulation: viewing rays at the target are near parallel ({angle_deg:.3g} deg,"
            f" minimum {min_angle_deg:g} deg); move further between views")
    return Triangulation(point_enu_m=point, ranges_m=ranges, depths_m=depths,
                         triangulation_angle_deg=angle_deg,
                         reprojection_rms_px=math.sqrt(cost / n), residuals_px=res)


def _check_in_front(views: _Views, point: NDArray, what: str) -> None:
    depths = np.einsum("nj,nj->n", views.r_cw[:, 2, :], point - views.centers)
    if not np.all(np.isfinite(depths)):
        raise DegenerateGeometryError(f"triangulation: the {what} is not finite")
    behind = np.flatnonzero(depths <= 0.0)
    if behind.size:
        i = int(behind[0])
        raise DegenerateGeometryError(
            f"triangulation: the {what} lies behind camera {i} (depth {depths[i]:.3g} m); "
            "the rays do not meet in front of the cameras")


def triangulate_points_batch(centers: ArrayLike, directions: ArrayLike) -> NDArray[np.float64]:
    """Midpoint (linear least-squares) triangulation of M problems of N rays each.

    centers, directions: (M, N, 3) ray origins and directions (any length) in one frame.
    Returns (M, 3). This is the linear step of `triangulate_views` only: it does NOT refine
    the reprojection error and does NOT check the geometry (angle, depth); a problem whose
    rays are (numerically) parallel comes back as NaN. Meant for Monte Carlo over
    perturbed inputs, where the linear solution is within noise of the refined one.
    """
    c = np.asarray(centers, dtype=float)
    d = np.asarray(directions, dtype=float)
    if c.ndim != 3 or c.shape[-1] != 3 or d.shape != c.shape:
        raise InputError(f"triangulate_points_batch: centers and directions must both be "
                         f"(M, N, 3) (got {c.shape} and {d.shape})")
    if c.shape[1] < 2:
        raise DegenerateGeometryError("triangulation needs at least 2 views of the target")
    d = d / np.linalg.norm(d, axis=2, keepdims=True)
    n = c.shape[1]
    a = n * np.eye(3) - np.einsum("mni,mnj->mij", d, d)
    b = c.sum(axis=1) - np.einsum("mni,mn->mi", d, np.einsum("mni,mni->mn", d, c))
    det = np.linalg.det(a)
    bad = ~(np.abs(det) > 1e-14 * n ** 3)          # also catches NaN
    a[bad] = np.eye(3)
    out = np.linalg.solve(a, b[..., None])[..., 0]
    out[bad] = np.nan
    return out
