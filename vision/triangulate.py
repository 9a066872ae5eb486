"""Motion stereo: the target from two or more views of one (or several) cameras.

Three forms, from the thesis's simplest to the general one:

- `parallel_stereo`: parallel image planes, eqs. 5.5-5.7, in metres on the sensor;
- `two_view_depths`: two views related by X2 = R X1 + T (DESIGN.md's relative pose), the
  depths of both views by least squares, eqs. 5.10-5.14 (seed 003 eqs. 3.2-3.4 is the
  same system, with its closed form);
- `triangulate_views`: N >= 2 views in the world frame; linear least squares on the
  viewing rays (the midpoint method: the point nearest all rays), then Gauss-Newton on
  the reprojection error in pixels through the full camera model (Brown distortion).

For many problems at once (Monte Carlo, sigma points): `triangulate_batch` is
`triangulate_views` vectorised over M problems of one camera model (midpoint, then the same
Gauss-Newton, same minimum), returning NaN instead of raising for degenerate draws;
`triangulate_points_batch` is the linear (midpoint) step alone on given rays: it does not
refine.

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
# Condition numbers above this are recomputed by LAPACK rather than in closed form.
_PRECISE_CONDITION = 1e4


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
# N views. The per-view arithmetic is written on Python floats: with the 2-10 views of a
# problem that is several times faster than numpy on tiny arrays, and the uncertainty
# code calls this hundreds of times per problem.
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _View:
    """One view's constants as floats: centre, world->camera rotation (row-major), model."""

    center: tuple[float, float, float]
    r_cw: tuple[float, ...]      # 9 entries of R_wc^T, row-major
    fx: float
    fy: float
    cx: float
    cy: float
    k: tuple[float, float, float, float, float]   # k1, k2, p1, p2, k3
    distorted: bool


def _make_views(cameras: Sequence[CameraModel], poses: Sequence[CameraPose]) -> list[_View]:
    views = []
    for cam, pose in zip(cameras, poses, strict=True):
        c = np.asarray(pose.center_enu_m, dtype=float)
        r = np.asarray(pose.r_world_camera, dtype=float)
        if c.shape != (3,) or r.shape != (3, 3):
            raise InputError("triangulate: a pose needs a (3,) centre and a 3x3 rotation")
        center = tuple(c.tolist())
        r_cw = tuple(r.T.ravel().tolist())
        if not math.isfinite(sum(center) + sum(r_cw)):     # NaN and inf propagate
            raise InputError("triangulate: camera poses must be finite")
        k = tuple(float(v) for v in cam.distortion)
        views.append(_View(center, r_cw, float(cam.fx), float(cam.fy), float(cam.cx),
                           float(cam.cy), k, any(v != 0.0 for v in k)))
    return views


def _project_view(v: _View, px: float, py: float, pz: float, jacobian: bool = True
                  ) -> tuple[float, float, float, tuple[float, ...] | None]:
    """(u, v, depth, J) of world point (px, py, pz) in view v; J = d(u, v)/d(point) as 6
    floats (row u then row v). OpenCV's Brown model (k1, k2, p1, p2, k3)."""
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = v.r_cw
    dx, dy, dz = px - v.center[0], py - v.center[1], pz - v.center[2]
    xc = r0 * dx + r1 * dy + r2 * dz
    yc = r3 * dx + r4 * dy + r5 * dz
    zc = r6 * dx + r7 * dy + r8 * dz
    if zc <= 0.0:
        return math.nan, math.nan, zc, None
    iz = 1.0 / zc
    x, y = xc * iz, yc * iz
    if v.distorted:
        k1, k2, p1, p2, k3 = v.k
        r2_ = x * x + y * y
        radial = 1.0 + r2_ * (k1 + r2_ * (k2 + r2_ * k3))
        xy = x * y
        xd = x * radial + 2.0 * p1 * xy + p2 * (r2_ + 2.0 * x * x)
        yd = y * radial + p1 * (r2_ + 2.0 * y * y) + 2.0 * p2 * xy
    else:
        xd, yd = x, y
    u = v.fx * xd + v.cx
    w = v.fy * yd + v.cy
    if not jacobian:
        return u, w, zc, None
    if v.distorted:
        d_radial = k1 + r2_ * (2.0 * k2 + 3.0 * k3 * r2_)     # d radial / d r^2
        a = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x   # d xd / d x
        b = 2.0 * xy * d_radial + 2.0 * p1 * x + 2.0 * p2 * y             # d xd/dy = d yd/dx
        d = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x   # d yd / d y
    else:
        a, b, d = 1.0, 0.0, 1.0
    # d(x, y)/d(camera point) = [[1/z, 0, -x/z], [0, 1/z, -y/z]], then the distortion,
    # the focal lengths and d(camera point)/d(world point) = R_cw.
    fu, fw = v.fx * iz, v.fy * iz
    j00, j01, j02 = fu * a, fu * b, -fu * (a * x + b * y)
    j10, j11, j12 = fw * b, fw * d, -fw * (b * x + d * y)
    return u, w, zc, (j00 * r0 + j01 * r3 + j02 * r6, j00 * r1 + j01 * r4 + j02 * r7,
                      j00 * r2 + j01 * r5 + j02 * r8, j10 * r0 + j11 * r3 + j12 * r6,
                      j10 * r1 + j11 * r4 + j12 * r7, j10 * r2 + j11 * r5 + j12 * r8)


def _world_rays(cameras: Sequence[CameraModel], views: list[_View], uv: NDArray
                ) -> list[tuple[float, float, float]]:
    """Unit viewing rays in the world frame through the observed pixels."""
    first = cameras[0]
    if first.has_distortion and all(cam is first for cam in cameras):
        normalized = first.normalized_from_pixels(uv).tolist()   # one OpenCV call for all
    else:
        normalized = []
        for cam, v, (pu, pv) in zip(cameras, views, uv.tolist(), strict=True):
            if v.distorted:
                normalized.append(cam.normalized_from_pixels((pu, pv))[0].tolist())
            else:
                normalized.append(((pu - v.cx) / v.fx, (pv - v.cy) / v.fy))
    rays = []
    for v, (x, y) in zip(views, normalized, strict=True):
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = v.r_cw
        # R_wc @ (x, y, 1) with R_wc = R_cw^T
        dx, dy, dz = r0 * x + r3 * y + r6, r1 * x + r4 * y + r7, r2 * x + r5 * y + r8
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        rays.append((dx / norm, dy / norm, dz / norm))
    return rays


def _max_angle_rad(directions: Sequence[tuple[float, float, float]]) -> float:
    """Largest angle between any two unit directions (atan2 form: accurate near zero)."""
    best = math.inf
    pair = (directions[0], directions[1])
    for i in range(len(directions)):
        ai = directions[i]
        for j in range(i + 1, len(directions)):
            bj = directions[j]
            dot = ai[0] * bj[0] + ai[1] * bj[1] + ai[2] * bj[2]
            if dot < best:
                best, pair = dot, (ai, bj)
    a, b = pair
    cross = math.sqrt((a[1] * b[2] - a[2] * b[1]) ** 2 + (a[2] * b[0] - a[0] * b[2]) ** 2
                      + (a[0] * b[1] - a[1] * b[0]) ** 2)
    return math.atan2(cross, best)


def _condition_sym3(h00: float, h01: float, h02: float, h11: float, h12: float,
                    h22: float) -> float:
    """Condition number (largest / smallest eigenvalue) of a symmetric 3x3 matrix; inf
    unless positive definite.

    The eigenvalues come in closed form (the trigonometric method), fast on floats. When
    the two smallest nearly coincide its smallest eigenvalue is only good to ~1e-8 of the
    largest, so above _PRECISE_CONDITION the answer is recomputed by LAPACK (eigvalsh)."""
    q = (h00 + h11 + h22) / 3.0
    p1 = h01 * h01 + h02 * h02 + h12 * h12
    p2 = (h00 - q) ** 2 + (h11 - q) ** 2 + (h22 - q) ** 2 + 2.0 * p1
    if not (math.isfinite(p2) and q > 0.0):
        return math.inf
    if p2 <= 1e-30 * q * q:
        return 1.0                      # a multiple of the identity
    p = math.sqrt(p2 / 6.0)
    b00, b11, b22 = (h00 - q) / p, (h11 - q) / p, (h22 - q) / p
    b01, b02, b12 = h01 / p, h02 / p, h12 / p
    det_b = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
             + b02 * (b01 * b12 - b11 * b02))
    phi = math.acos(min(1.0, max(-1.0, 0.5 * det_b))) / 3.0
    largest = q + 2.0 * p * math.cos(phi)
    smallest = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    if smallest > 0.0 and largest / smallest < _PRECISE_CONDITION:
        return largest / smallest
    eig = np.linalg.eigvalsh(np.array([[h00, h01, h02], [h01, h11, h12], [h02, h12, h22]]))
    return float(eig[-1] / eig[0]) if eig[0] > 0.0 else math.inf


def _solve_sym3(h00: float, h01: float, h02: float, h11: float, h12: float, h22: float,
                g0: float, g1: float, g2: float) -> tuple[float, float, float] | None:
    """Solve a symmetric positive-definite 3x3 system by Cholesky; None if not SPD."""
    if not h00 > 0.0:
        return None
    l00 = math.sqrt(h00)
    l10, l20 = h01 / l00, h02 / l00
    s11 = h11 - l10 * l10
    if not s11 > 0.0:
        return None
    l11 = math.sqrt(s11)
    l21 = (h12 - l20 * l10) / l11
    s22 = h22 - l20 * l20 - l21 * l21
    if not s22 > 0.0:
        return None
    l22 = math.sqrt(s22)
    y0 = g0 / l00
    y1 = (g1 - l10 * y0) / l11
    y2 = (g2 - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    return x0, x1, x2


def _reprojection(views: list[_View], uv: list[list[float]], point: tuple[float, float, float],
                  jacobian: bool):
    """Residuals (observed - reprojected), cost, depths, and, with `jacobian`, the normal
    equations H = sum J^T J (6 unique entries) and g = sum J^T r (3)."""
    px, py, pz = point
    res, depths = [], []
    cost = 0.0
    h00 = h01 = h02 = h11 = h12 = h22 = g0 = g1 = g2 = 0.0
    for v, (ou, ov) in zip(views, uv, strict=True):
        u, w, z, j = _project_view(v, px, py, pz, jacobian)
        depths.append(z)
        ru, rv = ou - u, ov - w
        res.append((ru, rv))
        cost += ru * ru + rv * rv
        if j is not None:
            a0, a1, a2, b0, b1, b2 = j
            h00 += a0 * a0 + b0 * b0
            h01 += a0 * a1 + b0 * b1
            h02 += a0 * a2 + b0 * b2
            h11 += a1 * a1 + b1 * b1
            h12 += a1 * a2 + b1 * b2
            h22 += a2 * a2 + b2 * b2
            g0 += a0 * ru + b0 * rv
            g1 += a1 * ru + b1 * rv
            g2 += a2 * ru + b2 * rv
    return res, cost, depths, (h00, h01, h02, h11, h12, h22), (g0, g1, g2)


def _check_in_front(depths: Sequence[float], what: str) -> None:
    for i, z in enumerate(depths):
        if not math.isfinite(z):
            raise DegenerateGeometryError(f"triangulation: the {what} is not finite")
        if z <= 0.0:
            raise DegenerateGeometryError(
                f"triangulation: the {what} lies behind camera {i} (depth {z:.3g} m); "
                "the rays do not meet in front of the cameras")


def _depths(views: list[_View], point: tuple[float, float, float]) -> list[float]:
    px, py, pz = point
    return [v.r_cw[6] * (px - v.center[0]) + v.r_cw[7] * (py - v.center[1])
            + v.r_cw[8] * (pz - v.center[2]) for v in views]


def triangulate_views(cameras: Sequence[CameraModel], poses: Sequence[CameraPose],
                      pixels: ArrayLike, *, min_angle_deg: float = 1.0,
                      refine: bool = True, max_condition: float = 1e8) -> Triangulation:
    """Triangulate one target seen at `pixels[i]` by `cameras[i]` at `poses[i]`.

    Linear least squares on the undistorted viewing rays (midpoint method: the point that
    minimises the sum of squared distances to the rays), then, if `refine`, Gauss-Newton
    (with step halving) on the reprojection error in pixels through each camera's full
    model with distortion. Raises InputError for malformed input and
    DegenerateGeometryError when the geometry cannot give an answer: fewer than 2 views,
    rays nearer parallel than `min_angle_deg`, a condition number of the normal equations
    (of the rays, and of the reprojection) above `max_condition`, the point at or behind a
    camera, or a non-finite result.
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
    views = _make_views(cameras, poses)

    directions = _world_rays(cameras, views, uv)
    if not all(math.isfinite(c) for d in directions for c in d):
        raise DegenerateGeometryError("triangulation: a pixel does not back-project to a ray "
                                      "(undistortion failed)")
    ray_angle_deg = math.degrees(_max_angle_rad(directions))
    if ray_angle_deg < min_angle_deg:
        raise DegenerateGeometryError(
            f"triangulation: viewing rays are near parallel ({ray_angle_deg:.3g} deg between "
            f"them, minimum {min_angle_deg:g} deg); move further between views")

    # Midpoint: A X = b with A = sum (I - d d^T), b = sum (I - d d^T) c.
    a00 = a11 = a22 = float(n)
    a01 = a02 = a12 = b0 = b1 = b2 = 0.0
    for (d0, d1, d2), v in zip(directions, views, strict=True):
        c0, c1, c2 = v.center
        a00 -= d0 * d0
        a01 -= d0 * d1
        a02 -= d0 * d2
        a11 -= d1 * d1
        a12 -= d1 * d2
        a22 -= d2 * d2
        dc = d0 * c0 + d1 * c1 + d2 * c2
        b0 += c0 - d0 * dc
        b1 += c1 - d1 * dc
        b2 += c2 - d2 * dc
    cond = _condition_sym3(a00, a01, a02, a11, a12, a22)
    point = None if cond > max_condition else _solve_sym3(a00, a01, a02, a11, a12, a22,
                                                          b0, b1, b2)
    if point is None:
        raise DegenerateGeometryError(
            f"triangulation: ill-conditioned ray system (condition {cond:.3g} > "
            f"{max_condition:.3g})")
    _check_in_front(_depths(views, point), "linear solution")

    obs = uv.tolist()
    res, cost, depths, h, g = _reprojection(views, obs, point, refine)
    if refine:
        cond = _condition_sym3(*h)
        if cond > max_condition:
            raise DegenerateGeometryError(
                f"triangulation: ill-conditioned reprojection normal equations "
                f"(condition {cond:.3g} > {max_condition:.3g})")
        # Stop when a step is below _GN_REL_STEP_TOL of the distance to the cameras.
        tol_m = _GN_REL_STEP_TOL * max(math.dist(point, v.center) for v in views)
        for _iteration in range(_GN_MAX_ITER):
            step = _solve_sym3(*h, *g)
            if step is None:
                raise DegenerateGeometryError(
                    "triangulation: singular reprojection normal equations")
            if math.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2) <= tol_m:
                point = (point[0] + step[0], point[1] + step[1], point[2] + step[2])
                res, cost, depths, h, g = _reprojection(views, obs, point, False)
                break
            # Step halving keeps the point in front of the cameras and the cost falling.
            for _halving in range(12):
                trial = (point[0] + step[0], point[1] + step[1], point[2] + step[2])
                out = _reprojection(views, obs, trial, True)
                if min(out[2]) > 0.0 and out[1] <= cost * (1.0 + 1e-12):
                    break
                step = (0.5 * step[0], 0.5 * step[1], 0.5 * step[2])
            else:
                break        # no descent along the Gauss-Newton direction: at the minimum
            point = trial
            res, cost, depths, h, g = out
    if not (all(math.isfinite(c) for c in point) and math.isfinite(cost)):
        raise DegenerateGeometryError("triangulation: the solution is not finite")
    _check_in_front(depths, "solution")

    ranges, units = [], []
    for v in views:
        dx, dy, dz = point[0] - v.center[0], point[1] - v.center[1], point[2] - v.center[2]
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        ranges.append(r)
        units.append((dx / r, dy / r, dz / r))
    angle_deg = math.degrees(_max_angle_rad(units))
    if angle_deg < min_angle_deg:
        raise DegenerateGeometryError(
            f"triangulation: viewing rays at the target are near parallel ({angle_deg:.3g} deg,"
            f" minimum {min_angle_deg:g} deg); move further between views")
    return Triangulation(point_enu_m=np.array(point), ranges_m=np.array(ranges),
                         depths_m=np.array(depths),
                         triangulation_angle_deg=angle_deg,
                         reprojection_rms_px=math.sqrt(cost / n), residuals_px=np.array(res))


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


def _project_batch(camera: CameraModel, focal_scale: NDArray, r_cw: NDArray, centers: NDArray,
                   points: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Pixels (M, N, 2), Jacobians (M, N, 2, 3) w.r.t. the points and depths (M, N) of
    points (M, 3) in M x N views of one camera model whose fx, fy are scaled per problem."""
    pc = np.einsum("mnij,mnj->mni", r_cw, points[:, None, :] - centers)
    z = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        iz = 1.0 / z
    x, y = pc[..., 0] * iz, pc[..., 1] * iz
    if camera.has_distortion:
        k1, k2, p1, p2, k3 = camera.distortion
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        a = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x
        b = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
        d = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x
    else:
        xd, yd, a, b, d = x, y, 1.0, 0.0, 1.0
    fx = camera.fx * focal_scale[:, None]
    fy = camera.fy * focal_scale[:, None]
    uv = np.stack((fx * xd + camera.cx, fy * yd + camera.cy), axis=-1)
    fu, fw = fx * iz, fy * iz
    j = np.empty(z.shape + (2, 3))
    j[..., 0, 0] = fu * a
    j[..., 0, 1] = fu * b
    j[..., 0, 2] = -fu * (a * x + b * y)
    j[..., 1, 0] = fw * b
    j[..., 1, 1] = fw * d
    j[..., 1, 2] = -fw * (b * x + d * y)
    return uv, j @ r_cw, z


def triangulate_batch(camera: CameraModel, centers: ArrayLike, r_world_camera: ArrayLike,
                      pixels: ArrayLike, *, focal_scale: ArrayLike | None = None,
                      refine: bool = True, max_iterations: int = _GN_MAX_ITER
                      ) -> NDArray[np.float64]:
    """`triangulate_views` for M problems at once (Monte Carlo, sigma points), vectorised.

    centers (M, N, 3) and r_world_camera (M, N, 3, 3): each view's pose (camera -> world);
    pixels (M, N, 2): the observations; focal_scale (M,): fx and fy of `camera` multiplied
    per problem (focal-length noise; default 1). Returns the points (M, 3): the midpoint
    solution, then (if `refine`) Gauss-Newton with step halving on the reprojection error
    through the full camera model, i.e. the same minimum as `triangulate_views`. No
    geometry checks are made or errors raised (meant for perturbed inputs): a problem whose
    rays are parallel, that ends behind a camera or that is not finite comes back NaN.
    The initial rays of a distorted camera with focal_scale != 1 are approximate (the
    nominal camera's undistortion, scaled); the refinement removes that.
    """
    c = np.asarray(centers, dtype=float)
    r_wc = np.asarray(r_world_camera, dtype=float)
    uv = np.asarray(pixels, dtype=float)
    if c.ndim != 3 or c.shape[-1] != 3 or r_wc.shape != c.shape + (3,) \
            or uv.shape != c.shape[:2] + (2,):
        raise InputError("triangulate_batch: need centers (M, N, 3), r_world_camera "
                         f"(M, N, 3, 3), pixels (M, N, 2) (got {c.shape}, {r_wc.shape}, "
                         f"{uv.shape})")
    m, n = c.shape[:2]
    if n < 2:
        raise DegenerateGeometryError("triangulation needs at least 2 views of the target")
    scale = np.ones(m) if focal_scale is None else np.asarray(focal_scale, dtype=float)
    if scale.shape != (m,):
        raise InputError(f"triangulate_batch: focal_scale must be ({m},) (got {scale.shape})")
    xy = camera.normalized_from_pixels(uv.reshape(-1, 2)).reshape(m, n, 2) / scale[:, None, None]
    rays_c = np.concatenate((xy, np.ones((m, n, 1))), axis=-1)
    points = triangulate_points_batch(c, np.einsum("mnij,mnj->mni", r_wc, rays_c))
    r_cw = np.swapaxes(r_wc, -1, -2)
    if refine:
        with np.errstate(invalid="ignore", over="ignore"):
            points = _refine_batch(camera, scale, r_cw, c, uv, points, max_iterations)
    depths = np.einsum("mnj,mnj->mn", r_cw[..., 2, :], points[:, None, :] - c)
    with np.errstate(invalid="ignore"):
        bad = ~np.all(depths > 0.0, axis=1) | ~np.all(np.isfinite(points), axis=1)
    points[bad] = np.nan
    return points


def _refine_batch(camera: CameraModel, scale: NDArray, r_cw: NDArray, centers: NDArray,
                  uv: NDArray, points: NDArray, max_iterations: int) -> NDArray:
    """Vectorised Gauss-Newton of `triangulate_batch`, with the single problem's rules:
    step halving keeps the cost falling and the point in front; stop on a step below
    _GN_REL_STEP_TOL of the distance to the cameras, or when no descent is found. Each
    iteration works on the problems still moving only."""
    points = points.copy()
    idx = np.flatnonzero(np.all(np.isfinite(points), axis=1))
    proj, jac, z = _project_batch(camera, scale[idx], r_cw[idx], centers[idx], points[idx])
    idx_ok = np.all(z > 0.0, axis=1)       # a linear solution behind a camera is refused
    idx, proj, jac = idx[idx_ok], proj[idx_ok], jac[idx_ok]
    res = uv[idx] - proj
    cost = np.sum(res * res, axis=(1, 2))
    tol = _GN_REL_STEP_TOL * np.max(np.linalg.norm(points[idx, None, :] - centers[idx],
                                                   axis=-1), axis=1)
    for _ in range(max_iterations):
        if idx.size == 0:
            break
        h = np.einsum("mnki,mnkj->mij", jac, jac)
        g = np.einsum("mnki,mnk->mi", jac, res)
        ok = np.all(np.isfinite(h), axis=(1, 2)) & (np.linalg.det(h) > 0.0)
        h[~ok] = np.eye(3)
        step = np.linalg.solve(h, g[..., None])[..., 0]
        small = np.linalg.norm(step, axis=1) <= tol
        finish = ok & small
        points[idx[finish]] += step[finish]
        keep = ok & ~small
        idx, step, cost, tol = idx[keep], step[keep], cost[keep], tol[keep]
        jac, res = jac[keep], res[keep]
        # Step halving on the problems whose full step does not descend.
        pending = np.arange(idx.size)
        accepted = np.zeros(idx.size, dtype=bool)
        for _halving in range(12):
            if pending.size == 0:
                break
            sel = idx[pending]
            trial = points[sel] + step[pending]
            p_t, j_t, z_t = _project_batch(camera, scale[sel], r_cw[sel], centers[sel], trial)
            r_t = uv[sel] - p_t
            c_t = np.sum(r_t * r_t, axis=(1, 2))
            good = np.all(z_t > 0.0, axis=1) & (c_t <= cost[pending] * (1.0 + 1e-12))
            took = pending[good]
            points[idx[took]] = trial[good]
            jac[took], res[took], cost[took] = j_t[good], r_t[good], c_t[good]
            accepted[took] = True
            pending = pending[~good]
            step[pending] *= 0.5
        # No descent along the Gauss-Newton direction: at the minimum, stop.
        idx, cost, tol, jac, res = (idx[accepted], cost[accepted], tol[accepted],
                                    jac[accepted], res[accepted])
    # Problems still moving after max_iterations keep their last (descending) point.
    return points
