"""The measurement model of a locate problem, its Cramér–Rao bound, and the fused estimator.

Unknowns theta = [target E, N, U (3), then per view (easting, northing, heading_deg) (3N),
then the focal-length deviation in pixels when its sigma is given (1)], in a local ENU
frame (grid headings). Measurements:

- each view's target pixel (u, v), 1-sigma `sigma_pixel` per axis;
- each view's pose (easting, northing, heading_deg) with a joint covariance over all views
  (cross terms allowed: a GPS bias shared by fixes seconds apart, a heading change the
  encoders measure far better than two compass readings);
- optionally each view's apparent diameter d = f D / depth (eqs. 5.2-5.3 as
  vision.ranging uses them) of a target of known size D, 1-sigma `sigma_diameter_px`;
- optionally the focal length (a prior of sigma_focal_px about the calibrated value).

Pose and focal measurements are direct measurements of nuisance parameters, so the
Fisher information of the whole vector is J = A^T W A + Sigma_prior^-1 (A the Jacobian of
the image measurements, W their inverse variances), and the bound on the target with the
nuisance parameters marginalised is the target block of J^-1 (`crlb`). The same model,
minimised by Gauss-Newton over all of theta (`fused_solve`), is the efficient estimator:
one nonlinear least squares over centre reprojections, apparent-diameter ranges and pose
priors, whose covariance is that same block at the estimate.

Everything is vectorised over M problems of one camera and mount (rows of theta); the
Jacobians are central finite differences of the model. Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from config.errors import DegenerateGeometryError, InputError
from nav.frames import R_BODY_CAMERA, rotation_body_mount, wrap_deg_180
from vision.camera import CameraModel
from vision.pose import CameraMount

# Central-difference steps of the model's Jacobian, per kind of unknown.
_STEP_POINT_M = 1e-4
_STEP_POSITION_M = 1e-4
_STEP_HEADING_DEG = 1e-4
_STEP_FOCAL_PX = 1e-3
_GN_MAX_ITER = 20
_GN_TOL = 1e-10


@dataclass(frozen=True)
class ViewModel:
    """The image model of N views of one target with one camera on one mount.

    with_diameter: (N,) bools, views whose apparent diameter is measured (needs
    target_diameter_m). with_focal: the focal length is an unknown (with a prior).
    """

    camera: CameraModel
    mount: CameraMount
    n_views: int
    with_diameter: tuple[bool, ...] = ()
    target_diameter_m: float | None = None
    with_focal: bool = False

    def __post_init__(self) -> None:
        if self.n_views < 1:
            raise InputError("view model: need at least one view")
        wd = tuple(bool(b) for b in self.with_diameter) or (False,) * self.n_views
        if len(wd) != self.n_views:
            raise InputError(f"view model: with_diameter needs {self.n_views} entries")
        if any(wd) and not (self.target_diameter_m and self.target_diameter_m > 0):
            raise InputError("view model: diameters need a positive target_diameter_m")
        object.__setattr__(self, "with_diameter", wd)

    @property
    def n_params(self) -> int:
        return 3 + 3 * self.n_views + int(self.with_focal)

    @property
    def n_image(self) -> int:
        """Image measurements per problem: 2 per view, plus each measured diameter."""
        return 2 * self.n_views + sum(self.with_diameter)

    def camera_geometry(self, theta: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """Camera centres (M, N, 3) and camera->world rotations (M, N, 3, 3) of rows theta
        (M, P): the mount's lever arm and attitude turned with each heading (no body pitch
        or roll, as vision.pose.camera_pose)."""
        m, n = theta.shape[0], self.n_views
        poses = theta[:, 3:3 + 3 * n].reshape(m, n, 3)
        yaw = np.radians(90.0 - poses[..., 2])
        c, s = np.cos(yaw), np.sin(yaw)
        rz = np.zeros((m, n, 3, 3))
        rz[..., 0, 0], rz[..., 0, 1], rz[..., 1, 0], rz[..., 1, 1] = c, -s, s, c
        rz[..., 2, 2] = 1.0
        mount = self.mount
        fixed = rotation_body_mount(mount.yaw_deg, mount.pitch_deg, mount.roll_deg) \
            @ R_BODY_CAMERA
        r_wc = rz @ fixed
        antenna = np.concatenate((poses[..., :2], np.zeros((m, n, 1))), axis=-1)
        centers = antenna + np.einsum("mnij,j->mni", rz, mount.offset_body_m)
        return centers, r_wc

    def predict(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Predicted image measurements (M, n_image): [u1, v1, ..., uN, vN, then the
        measured views' diameters]. NaN where the target is behind a camera."""
        th = np.atleast_2d(np.asarray(theta, dtype=float))
        centers, r_wc = self.camera_geometry(th)
        rel = th[:, None, :3] - centers
        pc = np.einsum("mnji,mnj->mni", r_wc, rel)                   # camera frame
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = pc[..., 0] / z, pc[..., 1] / z
        cam = self.camera
        if cam.has_distortion:
            k1, k2, p1, p2, k3 = cam.distortion
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        else:
            xd, yd = x, y
        scale = 1.0 + th[:, -1:] / cam.fx if self.with_focal else np.ones((len(th), 1))
        u = cam.fx * scale * xd + cam.cx
        v = cam.fy * scale * yd + cam.cy
        out = [np.stack((u, v), axis=-1).reshape(len(th), -1)]
        if any(self.with_diameter):
            sel = np.asarray(self.with_diameter)
            f = 0.5 * (cam.fx + cam.fy) * scale
            with np.errstate(divide="ignore", invalid="ignore"):
                out.append(f * float(self.target_diameter_m) / z[:, sel])
        pred = np.concatenate(out, axis=1)
        pred[~np.all(z > 0.0, axis=1)] = np.nan
        return pred

    def steps(self) -> NDArray[np.float64]:
        s = [_STEP_POINT_M] * 3 + [_STEP_POSITION_M, _STEP_POSITION_M,
                                   _STEP_HEADING_DEG] * self.n_views
        if self.with_focal:
            s.append(_STEP_FOCAL_PX)
        return np.asarray(s)

    def jacobian(self, theta: ArrayLike) -> tuple[NDArray, NDArray]:
        """(predict(theta) (M, K), d predict / d theta (M, K, P)) by central differences,
        all 2P + 1 evaluations per row in one batch."""
        th = np.atleast_2d(np.asarray(theta, dtype=float))
        m, p = th.shape
        h = self.steps()
        offsets = np.vstack((np.zeros(p), np.diag(h), -np.diag(h)))    # (2P + 1, P)
        rows = (th[:, None, :] + offsets[None, :, :]).reshape(-1, p)
        pred = self.predict(rows).reshape(m, 2 * p + 1, -1)
        jac = (pred[:, 1:p + 1] - pred[:, p + 1:]) / (2.0 * h[None, :, None])
        return pred[:, 0], np.swapaxes(jac, 1, 2)


@dataclass(frozen=True)
class Noise:
    """The measurements' noise: image sigmas per view and the priors' covariance.

    sigma_pixel: (N,) px per axis; sigma_diameter_px: (N,) (used for the views the model
    measures); pose_covariance: (3N, 3N) over (easting m, northing m, heading deg) of all
    views; sigma_focal_px: the focal prior (with ViewModel.with_focal).
    """

    sigma_pixel: NDArray[np.float64]
    pose_covariance: NDArray[np.float64]
    sigma_diameter_px: NDArray[np.float64] | None = None
    sigma_focal_px: float | None = None

    def image_sigmas(self, model: ViewModel) -> NDArray[np.float64]:
        s = list(np.repeat(np.asarray(self.sigma_pixel, dtype=float), 2))
        if any(model.with_diameter):
            if self.sigma_diameter_px is None:
                raise InputError("noise: diameters are measured but have no sigma")
            sd = np.asarray(self.sigma_diameter_px, dtype=float)
            s += list(sd[np.asarray(model.with_diameter)])
        return np.asarray(s)

    def prior_information(self, model: ViewModel) -> NDArray[np.float64]:
        """Information (P, P) of the direct measurements of the nuisance parameters."""
        p = model.n_params
        info = np.zeros((p, p))
        n3 = 3 * model.n_views
        cov = np.asarray(self.pose_covariance, dtype=float)
        if cov.shape != (n3, n3):
            raise InputError(f"pose_covariance: need {n3}x{n3} (got {cov.shape})")
        info[3:3 + n3, 3:3 + n3] = _pinv_psd(cov)
        if model.with_focal:
            if not self.sigma_focal_px:
                raise InputError("noise: the focal length is unknown but has no sigma")
            info[-1, -1] = 1.0 / float(self.sigma_focal_px) ** 2
        return info


def _pinv_psd(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of a covariance, computed on its correlation form; an exactly known
    component (zero variance) gets a very large information instead of infinity."""
    c = 0.5 * (cov + cov.T)
    d = np.sqrt(np.clip(np.diag(c), 0.0, None))
    scale = np.where(d > 0.0, d, 1.0)
    cn = c / np.outer(scale, scale) + np.diag(np.where(d > 0.0, 0.0, 1e-12))
    w, v = np.linalg.eigh(cn)
    w = np.clip(w, 1e-12 * max(float(w.max()), 1e-12), None)
    return (v / w) @ v.T / np.outer(scale, scale)


def independent_pose_covariance(sigma_position_m: ArrayLike, sigma_heading_deg: ArrayLike,
                                n_views: int, position_correlation: float = 0.0,
                                heading_correlation: float = 0.0) -> NDArray[np.float64]:
    """A (3N, 3N) pose covariance: per-view sigmas, and the same correlation coefficient
    between any two views' easting errors (and northing errors), and headings' errors.
    A correlation near 1 means a well-known baseline (relative pose) with a poorly known
    absolute position."""
    sp = np.broadcast_to(np.asarray(sigma_position_m, dtype=float), (n_views,))
    sh = np.broadcast_to(np.asarray(sigma_heading_deg, dtype=float), (n_views,))
    cov = np.zeros((3 * n_views, 3 * n_views))
    for i in range(n_views):
        for j in range(n_views):
            rp = 1.0 if i == j else position_correlation
            rh = 1.0 if i == j else heading_correlation
            cov[3 * i, 3 * j] = cov[3 * i + 1, 3 * j + 1] = rp * sp[i] * sp[j]
            cov[3 * i + 2, 3 * j + 2] = rh * sh[i] * sh[j]
    return cov


def fisher_information(model: ViewModel, noise: Noise, theta: ArrayLike
                       ) -> NDArray[np.float64]:
    """Fisher information (M, P, P) of theta rows (M, P)."""
    _, jac = model.jacobian(theta)
    w = 1.0 / noise.image_sigmas(model) ** 2
    info = np.einsum("mki,k,mkj->mij", jac, w, jac)
    return info + noise.prior_information(model)[None]


def crlb(model: ViewModel, noise: Noise, theta: ArrayLike) -> NDArray[np.float64]:
    """The Cramér–Rao bound (M, 3, 3) on the target's ENU position (m^2) at theta rows,
    nuisance parameters (poses, focal) marginalised: the target block of J^-1. NaN where
    the target is behind a camera or the information is singular."""
    info = fisher_information(model, noise, theta)
    out = np.full((info.shape[0], 3, 3), np.nan)
    ok = np.all(np.isfinite(info), axis=(1, 2))
    if np.any(ok):
        try:
            inv = np.linalg.inv(info[ok])
        except np.linalg.LinAlgError:
            inv = np.stack([np.linalg.pinv(i) for i in info[ok]])
        out[ok] = inv[:, :3, :3]
    return 0.5 * (out + np.swapaxes(out, 1, 2))


def theta_from(point_enu_m: ArrayLike, poses: ArrayLike, focal_dev_px: float | None = None
               ) -> NDArray[np.float64]:
    """One theta row from a point (3,) and poses (N, 3) [(e, n, heading_deg)]."""
    parts = [np.asarray(point_enu_m, dtype=float).reshape(3),
             np.asarray(poses, dtype=float).reshape(-1)]
    if focal_dev_px is not None:
        parts.append(np.array([float(focal_dev_px)]))
    return np.concatenate(parts)


@dataclass(frozen=True)
class FusedSolution:
    theta: NDArray[np.float64]        # (M, P) estimates (NaN rows: no solution)
    covariance: NDArray[np.float64]   # (M, P, P) inverse Fisher information at theta
    cost: NDArray[np.float64]         # (M,) final chi-square (sum of whitened residuals^2)
    iterations: int

    @property
    def point(self) -> NDArray[np.float64]:
        return self.theta[:, :3]

    @property
    def point_covariance(self) -> NDArray[np.float64]:
        return self.covariance[:, :3, :3]


def _whitener(noise: Noise, model: ViewModel) -> NDArray[np.float64]:
    """L^-1 with L L^T the prior covariance of the nuisance measurements (Q, Q)."""
    n3 = 3 * model.n_views
    cov = np.asarray(noise.pose_covariance, dtype=float)
    if model.with_focal:
        full = np.zeros((n3 + 1, n3 + 1))
        full[:n3, :n3] = cov
        full[-1, -1] = float(noise.sigma_focal_px) ** 2
        cov = full
    info = _pinv_psd(cov)
    w, v = np.linalg.eigh(0.5 * (info + info.T))
    return (v * np.sqrt(np.clip(w, 0.0, None))).T      # W^T W = information


def fused_solve(model: ViewModel, noise: Noise, image: ArrayLike, nuisance: ArrayLike,
                point0: ArrayLike, max_iterations: int = _GN_MAX_ITER) -> FusedSolution:
    """The joint least-squares estimate of theta for M problems at once.

    image (M, n_image): measured pixels (and diameters); nuisance (M, 3N [+1]): the
    measured poses (and 0 for the focal deviation); point0 (M, 3): a starting target
    position (a triangulation or a range prior). Gauss-Newton with step halving over
    the whitened residuals [(z - h(theta)) / sigma; W (q_measured - q)], headings'
    residuals wrapped. The covariance is the inverse of the Fisher information at the
    estimate (J^T J of the whitened residuals).
    """
    z = np.atleast_2d(np.asarray(image, dtype=float))
    q = np.atleast_2d(np.asarray(nuisance, dtype=float))
    p0 = np.atleast_2d(np.asarray(point0, dtype=float))
    m = len(z)
    sig = noise.image_sigmas(model)
    whiten = _whitener(noise, model)
    n = model.n_views
    heading_idx = np.arange(n) * 3 + 2
    theta = np.concatenate((p0, q), axis=1)

    def residuals(th: NDArray, pred: NDArray, zm: NDArray, qm: NDArray) -> NDArray:
        dq = qm - th[:, 3:]
        dq[:, heading_idx] = wrap_deg_180(dq[:, heading_idx])
        return np.concatenate(((zm - pred) / sig, dq @ whiten.T), axis=1)

    active = np.arange(m)
    pred, jac = model.jacobian(theta)
    res = residuals(theta, pred, z, q)
    cost = np.sum(res * res, axis=1)
    p = model.n_params
    jw = np.concatenate((-jac / sig[None, :, None],
                         -np.broadcast_to(np.hstack((np.zeros((whiten.shape[0], 3)), whiten)),
                                          (m, whiten.shape[0], p))), axis=1)
    iterations = 0
    for _ in range(max_iterations):
        if active.size == 0:
            break
        iterations += 1
        ja, ra = jw[active], res[active]
        h = np.einsum("mki,mkj->mij", ja, ja)
        g = np.einsum("mki,mk->mi", ja, ra)
        ok = np.all(np.isfinite(h), axis=(1, 2)) & np.all(np.isfinite(g), axis=1)
        h[~ok] = np.eye(p)
        g[~ok] = 0.0
        try:
            step = -np.linalg.solve(h, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = -np.stack([np.linalg.lstsq(hh, gg, rcond=None)[0]
                              for hh, gg in zip(h, g, strict=True)])
        done = np.zeros(active.size, dtype=bool)
        t = np.ones(active.size)
        pending = np.arange(active.size)
        for _ in range(10):
            if pending.size == 0:
                break
            sel = active[pending]
            trial = theta[sel] + t[pending, None] * step[pending]
            p_t, j_t = model.jacobian(trial)
            r_t = residuals(trial, p_t, z[sel], q[sel])
            c_t = np.sum(r_t * r_t, axis=1)
            good = np.isfinite(c_t) & (c_t <= cost[sel] * (1.0 + 1e-12) + 1e-300)
            acc = pending[good]
            sa = active[acc]
            moved = np.max(np.abs(t[acc, None] * step[acc]), axis=1)
            theta[sa] = trial[good]
            res[sa], cost[sa] = r_t[good], c_t[good]
            jw[sa, :model.n_image] = -j_t[good] / sig[None, :, None]
            done[acc] = moved < _GN_TOL * np.maximum(
                1.0, np.max(np.abs(trial[good, :3]), axis=1))
            pending = pending[~good]
            t[pending] *= 0.5
        # No descent found: at the minimum.
        done[pending] = True
        active = active[~done]
    info = np.einsum("mki,mkj->mij", jw, jw)
    cov = np.full((m, p, p), np.nan)
    okm = np.all(np.isfinite(info), axis=(1, 2)) & np.all(np.isfinite(theta), axis=1)
    if np.any(okm):
        cov[okm] = np.linalg.pinv(info[okm], hermitian=True)
    theta[~okm] = np.nan
    return FusedSolution(theta=theta, covariance=cov, cost=cost, iterations=iterations)


def ray_point(model: ViewModel, pose: ArrayLike, pixel: ArrayLike, range_m: float
              ) -> NDArray[np.float64]:
    """The world point at `range_m` from view `pose` (e, n, heading_deg) along `pixel`'s ray
    (a range prior turned into a point)."""
    th = np.concatenate((np.zeros(3), np.asarray(pose, dtype=float).reshape(3)))
    single = ViewModel(model.camera, model.mount, 1)
    centers, r_wc = single.camera_geometry(th[None, :])
    ray_c = model.camera.rays_from_pixels(np.asarray(pixel, dtype=float).reshape(1, 2))[0]
    return centers[0, 0] + float(range_m) * (r_wc[0, 0] @ ray_c)


def check_finite_positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise InputError(f"{name}: must be a finite positive number (got {value!r})")
    return v


def require_bounded(cov: NDArray[np.float64], what: str) -> None:
    if not np.all(np.isfinite(cov)):
        raise DegenerateGeometryError(f"{what}: the target is behind a camera or the "
                                      "geometry gives no bounded covariance")
