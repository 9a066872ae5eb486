"""`locate`: a target's world position, with an honest covariance, from N >= 2 views.

A problem (the JSON of `avloc locate`, validated into `LocateProblem`) gives the camera,
its mount, the sensors' 1-sigma noise and, per view, the GPS antenna's UTM easting and
northing, the compass heading and the target's pixel. The target is triangulated by
vision.triangulate.triangulate_views (midpoint, then Gauss-Newton on the reprojection
error), and every input's noise -- each view's easting, northing, heading, pixel u and v,
and the focal length when `sigma.focal_px` is given -- is propagated to the full 3x3
covariance of the target in ENU and to the sigma of each range. When every view gives
its GPS fix's `time_s`, the views' position errors share a slowly wandering GPS bias
(`input_covariance`); otherwise the inputs are independent.

Uncertainty (`uncertainty.method`):

- ``linear``: first order, J Sigma J^T with J the Jacobian of the full (refined)
  triangulation, by central finite differences with steps scaled to each input's sigma
  (eqs. 6.1-6.5; `Scene.refined_jacobian`).
- ``sigma_points``: the unscented transform, through the same refined triangulation
  vectorised (vision.triangulate.triangulate_batch; `Scene.outputs_batch`).
- ``monte_carlo``: seeded sampling (`uncertainty.samples`, `uncertainty.seed`), also
  through the refined triangulation, reported as the Gaussian-equivalent covariance (about
  the reported estimate) whose 95 % ellipsoid holds 95 % of the propagated samples
  (vision.uncertainty.calibrated_covariance); the horizontal ellipse and each range sigma
  are calibrated the same way in their own dimensions.
- ``auto`` (default): linear, unless the problem is too nonlinear for it. A first-order
  covariance understates the error badly when the triangulation angle is small compared
  with the angular noise (independent compass noise of 1 deg with a 2 m baseline at 20 m:
  about 5 m predicted, far more in fact, with a long tail away from the cameras). The
  unscented covariance of the refined triangulation is compared with the linear one that
  would be reported (the sigma points' spread about the reported estimate, so a shift
  of their mean counts too); if they differ by more than `nonlinearity_threshold` in any
  direction (or a sigma point has no solution), the problem is propagated by Monte Carlo
  instead. `nonlinearity` in the result is that relative difference.

Every method propagates the estimator that is reported. The midpoint (linear)
triangulation alone is not a stand-in for it: when one view is several times further
from the target than another, the midpoint weights the far ray's metres of miss like the
near one's and its error spread differs from the refined estimate's.

Headings: the compass gives headings from true north, the triangulation needs them from
the grid north of the easting/northing. With `utm` given, headings are taken as true
(``heading_reference: "true"``, the default then) and turned into grid headings with the
meridian convergence (nav.geodesy.true_to_grid_heading_deg), which is up to ~3 deg at a
zone's edge. ``heading_reference: "grid"`` uses them as given. Without `utm` the
convergence is unknown, headings are used as given, and "true" is refused.

The numerics run in a local ENU frame whose origin is the first view's easting/northing
(Up is above the ground at the antenna); the result is given back in UTM.
Pure: no I/O.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
import pydantic
from numpy.typing import NDArray
from pydantic.dataclasses import dataclass as checked_dataclass

from config.errors import (
    STRICT_CONFIG,
    DegenerateGeometryError,
    InputError,
    Real,
    format_validation_error,
)
from nav.frames import heading_deg_to_yaw_rad, rotation_world_body, rotation_world_camera
from nav.geodesy import UtmZone, true_to_grid_heading_deg, utm_to_latlon
from vision import crlb as cr
from vision import uncertainty as unc
from vision.camera import CameraModel
from vision.pose import CameraMount, CameraPose
from vision.triangulate import triangulate_batch, triangulate_views

# Numbers in a problem must be JSON numbers: no "12.5" strings, no true/false (the whole
# problem is validated in strict JSON mode, `parse_problem`; these keep Python callers strict).
Number = Real
Sigma = Annotated[Real, pydantic.Field(ge=0.0, le=1e4)]

# Limits a real use never meets (README, "Limits"): the cost grows with views squared
# (the Jacobian) and with samples x views (Monte Carlo).
MAX_VIEWS = 100
MAX_SAMPLES_X_VIEWS = 1_000_000

# A pixel may lie this fraction of the image's larger side outside the image (a target
# on the edge, a detector's sub-pixel overshoot) before it is refused as malformed.
PIXEL_MARGIN_FRACTION = 0.1

# Default 1-sigma noise; config/sensors.yaml ships the same values (tests hold them equal).
DEFAULT_SIGMA_POSITION_M = 0.5    # thesis Table 6.3: OmniSTAR 1 m (2-sigma, eq. 6.2)
DEFAULT_SIGMA_HEADING_DEG = 0.25  # compass 0.5 deg (2-sigma, eq. 6.2)
DEFAULT_SIGMA_PIXEL = 0.5         # target centre found to about half a pixel
# GPS error over a mission is mostly a slowly wandering bias (multipath, atmosphere, the
# differential correction's own error), not white noise: the share of a fix's variance
# that is a first-order Gauss-Markov bias, and its correlation time. The navigation
# filter's defaults (nav.nav_config.GpsNoiseConfig, config/nav.yaml); used only for
# views that carry `time_s`.
DEFAULT_POSITION_BIAS_FRACTION = 0.6
DEFAULT_POSITION_BIAS_TAU_S = 60.0

INPUTS_PER_VIEW = ("easting", "northing", "heading_deg", "u", "v")


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class SigmaSpec:
    """1-sigma noise. position_m is the sigma of easting and of northing (per view;
    independent between views unless every view gives `time_s`, see
    `position_bias_fraction`); focal_px (optional) the sigma of the focal length fx and
    fy together.

    position_bias_fraction, position_bias_tau_s: the GPS error model used when the views
    carry `time_s`: that share of each fix's variance is a first-order Gauss-Markov bias
    with that correlation time, shared by fixes taken close together in time (the
    receiver's documented model; the defaults are nav's, config/nav.yaml `ekf.gps`)."""

    position_m: Sigma = DEFAULT_SIGMA_POSITION_M
    heading_deg: Sigma = DEFAULT_SIGMA_HEADING_DEG
    pixel: Sigma = DEFAULT_SIGMA_PIXEL
    focal_px: Sigma | None = None
    diameter_px: Sigma | None = None      # of each view's measured `diameter_px`
    position_bias_fraction: Annotated[Real, pydantic.Field(ge=0.0, le=1.0)] = \
        DEFAULT_POSITION_BIAS_FRACTION
    position_bias_tau_s: Annotated[Real, pydantic.Field(gt=0.0, le=1e7)] = \
        DEFAULT_POSITION_BIAS_TAU_S


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class ViewSigma:
    """A view's own noise; a field left out takes the problem's `sigma`."""

    position_m: Sigma | None = None
    heading_deg: Sigma | None = None
    pixel: Sigma | None = None
    diameter_px: Sigma | None = None


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class ViewSpec:
    """One view: antenna easting/northing (UTM m), heading (deg clockwise from north) and
    the target's pixel (u, v) from the top-left."""

    easting: Annotated[Real, pydantic.Field(ge=-1e8, le=1e8)]
    northing: Annotated[Real, pydantic.Field(ge=-1e8, le=1e8)]
    heading_deg: Annotated[Real, pydantic.Field(ge=-3600.0, le=3600.0)]
    pixel: tuple[Number, Number]
    sigma: ViewSigma | None = None
    diameter_px: Annotated[float, pydantic.Strict(), pydantic.Field(gt=0.0)] | None = None
    # When the GPS fix was taken (s, any common origin): with it on every view, the views'
    # position errors share the GPS bias (sigma.position_bias_fraction, _tau_s).
    time_s: Annotated[Real, pydantic.Field(ge=-1e10, le=1e10)] | None = None


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class UtmSpec:
    zone: Annotated[int, pydantic.Strict(), pydantic.Field(ge=1, le=60)]
    hemisphere: Literal["N", "S"] = "N"


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class UncertaintyOptions:
    method: Literal["auto", "linear", "sigma_points", "monte_carlo"] = "auto"
    samples: Annotated[int, pydantic.Strict(), pydantic.Field(ge=200, le=200_000)] = 2000
    seed: Annotated[int, pydantic.Strict(), pydantic.Field(ge=0)] = 0
    nonlinearity_threshold: Annotated[float, pydantic.Field(gt=0.0)] = 0.1
    step_scale: Annotated[float, pydantic.Field(gt=0.0, le=1.0)] = 0.01


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class LocateProblem:
    """One `avloc locate` problem (the JSON schema; see README)."""

    camera: CameraModel
    views: Annotated[list[ViewSpec], pydantic.Field(max_length=MAX_VIEWS)]
    mount: CameraMount = field(default_factory=CameraMount)
    sigma: SigmaSpec = field(default_factory=SigmaSpec)
    utm: UtmSpec | None = None
    heading_reference: Literal["true", "grid"] | None = None
    min_angle_deg: Annotated[float, pydantic.Field(ge=0.0, le=90.0)] = 1.0
    uncertainty: UncertaintyOptions = field(default_factory=UncertaintyOptions)
    # Joint covariance of all views' (easting m, northing m, heading deg), 3N x 3N, cross
    # terms allowed (replaces the position and heading sigmas); see `estimator`.
    pose_covariance: list[list[Number]] | None = None
    target_diameter_m: Annotated[float, pydantic.Strict(), pydantic.Field(gt=0.0)] | None = None
    # "reprojection": triangulate on the pixels with the poses as measured (the default
    # when neither pose_covariance nor diameters are given); "fused": one least squares
    # over pixels, apparent diameters and the pose priors (vision.crlb.fused_solve).
    estimator: Literal["auto", "reprojection", "fused"] = "auto"


_PROBLEM_ADAPTER = pydantic.TypeAdapter(LocateProblem)


def parse_problem(data: Any, source: str = "problem") -> LocateProblem:
    """Validate plain data (parsed JSON) into a LocateProblem; InputError naming the field.

    Uses one cached TypeAdapter (building one per problem would dominate a batch), in
    strict JSON mode: every number must be a JSON number, in every part of the problem.
    """
    try:
        text = json.dumps(data)
    except (TypeError, ValueError, RecursionError) as err:
        raise InputError(f"{source}: not plain JSON data ({type(err).__name__})") from None
    try:
        problem = _PROBLEM_ADAPTER.validate_json(text, strict=True)
    except pydantic.ValidationError as err:
        raise InputError(format_validation_error(err, source)) from None
    check_problem(problem, source)
    return problem


def check_problem(problem: LocateProblem, source: str = "problem") -> None:
    """The checks a schema cannot express: enough views, pixels inside the image, the
    work within its limits, a focal sigma that keeps the focal length positive."""
    n = len(problem.views)
    if n < 2:
        raise InputError(f"{source}: views: need at least 2 views to triangulate (got {n})")
    if n > MAX_VIEWS:
        raise InputError(f"{source}: views: {n} views exceed the limit MAX_VIEWS = {MAX_VIEWS}")
    samples = problem.uncertainty.samples
    if samples * n > MAX_SAMPLES_X_VIEWS and problem.uncertainty.method in ("auto",
                                                                           "monte_carlo"):
        raise InputError(f"{source}: uncertainty.samples: {samples} samples x {n} views "
                         f"exceed the limit MAX_SAMPLES_X_VIEWS = {MAX_SAMPLES_X_VIEWS}")
    focal_sigma = problem.sigma.focal_px
    if focal_sigma is not None and not focal_sigma < 0.5 * min(problem.camera.fx,
                                                               problem.camera.fy):
        raise InputError(f"{source}: sigma.focal_px: must be less than half the focal length "
                         f"({focal_sigma:g} px for fx {problem.camera.fx:g} px)")
    cam = problem.camera
    margin_px = PIXEL_MARGIN_FRACTION * max(cam.width, cam.height)
    inside = cam.contains([v.pixel for v in problem.views], margin_px=-margin_px)
    for i, ok in enumerate(inside):
        if not ok:
            u, v = problem.views[i].pixel
            raise InputError(
                f"{source}: views[{i}].pixel: ({u:g}, {v:g}) lies more than {margin_px:g} px "
                f"outside the {cam.width}x{cam.height} image")
    if problem.heading_reference == "true" and problem.utm is None:
        raise InputError(f"{source}: heading_reference: 'true' needs `utm` (the zone) to "
                         "turn true headings into grid headings; give utm or use 'grid'")
    if problem.pose_covariance is not None:
        cov = np.asarray(problem.pose_covariance, dtype=float)
        if cov.shape != (3 * n, 3 * n):
            raise InputError(f"{source}: pose_covariance: need {3 * n}x{3 * n} (easting, "
                             f"northing, heading_deg of each of {n} views; got "
                             f"{'x'.join(str(d) for d in cov.shape)})")
        if float(np.max(np.abs(cov - cov.T))) > 1e-9 * max(float(np.max(np.abs(cov))), 1e-300):
            raise InputError(f"{source}: pose_covariance: must be symmetric")
        w = np.linalg.eigvalsh(cov)
        if w[0] < -1e-9 * max(float(w[-1]), 1e-300):
            raise InputError(f"{source}: pose_covariance: must be positive semi-definite "
                             f"(smallest eigenvalue {w[0]:.3g})")
    timed = [v.time_s is not None for v in problem.views]
    if any(timed) and not all(timed):
        i = timed.index(False)
        raise InputError(f"{source}: views[{i}].time_s: give time_s on every view or on none "
                         "(the views' shared GPS bias needs all their times)")
    if all(timed) and problem.pose_covariance is not None:
        raise InputError(f"{source}: views[0].time_s: pose_covariance already gives the "
                         "views' joint covariance; give one or the other")
    for i, view in enumerate(problem.views):
        if view.diameter_px is None:
            continue
        if problem.target_diameter_m is None:
            raise InputError(f"{source}: views[{i}].diameter_px: needs target_diameter_m")
        own = view.sigma.diameter_px if view.sigma is not None else None
        if own is None and problem.sigma.diameter_px is None:
            raise InputError(f"{source}: views[{i}].diameter_px: needs a sigma "
                             "(sigma.diameter_px or the view's sigma.diameter_px)")


# --------------------------------------------------------------------------------------
# The scene as a function of the noisy inputs
# --------------------------------------------------------------------------------------

def _rot_z_batch(angle_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """rot_z (nav.frames) over an array of angles: (..., 3, 3)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    r = np.zeros(angle_rad.shape + (3, 3))
    r[..., 0, 0] = c
    r[..., 0, 1] = -s
    r[..., 1, 0] = s
    r[..., 1, 1] = c
    r[..., 2, 2] = 1.0
    return r


class Scene:
    """The views of one problem as a batch function of their inputs.

    An input row holds, per view, (easting, northing, heading_deg, u, v) with easting and
    northing local (minus the origin) and the heading from grid north, then the focal
    length's deviation in pixels when its sigma is given. Poses are rebuilt exactly as
    vision.pose.camera_pose does: with no body pitch or roll, the world-from-camera
    rotation at heading h is rot_z(yaw(h) - yaw(h0)) applied to the one at h0, and the
    mount's lever arm turns with it.
    """

    def __init__(self, camera: CameraModel, mount: CameraMount,
                 nominal: NDArray[np.float64], sigmas: NDArray[np.float64],
                 origin_en: tuple[float, float], with_focal: bool) -> None:
        self.camera = camera
        self.mount = mount
        self.nominal = nominal
        self.sigmas = sigmas
        self.origin_en = origin_en
        self.with_focal = with_focal
        self.n_views = (len(nominal) - int(with_focal)) // len(INPUTS_PER_VIEW)
        views = nominal[: self.n_views * 5].reshape(self.n_views, 5)
        self.heading0_deg = views[:, 2].copy()
        self.yaw0 = np.asarray(heading_deg_to_yaw_rad(self.heading0_deg), dtype=float)
        self.r0 = np.stack([rotation_world_camera(h, mount.yaw_deg, mount.pitch_deg,
                                                  mount.roll_deg) for h in self.heading0_deg])
        self.lever0 = np.stack([rotation_world_body(float(y)) @ mount.offset_body_m
                                for y in self.yaw0])

    @property
    def n_inputs(self) -> int:
        return len(self.nominal)

    def geometry(self, rows: NDArray[np.float64]
                 ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Camera centres (M, N, 3), world-from-camera rotations (M, N, 3, 3), pixels
        (M, N, 2) and focal scales (M,) of input rows (M, n)."""
        rows = np.atleast_2d(rows)
        m, n = len(rows), self.n_views
        v = rows[:, : n * 5].reshape(m, n, 5)
        dyaw = np.asarray(heading_deg_to_yaw_rad(v[:, :, 2]), dtype=float) - self.yaw0
        rz = _rot_z_batch(dyaw)
        r_wc = rz @ self.r0
        antenna = np.stack((v[:, :, 0], v[:, :, 1], np.zeros((m, n))), axis=-1)
        centers = antenna + np.einsum("mnij,nj->mni", rz, self.lever0)
        if self.with_focal:
            scale = 1.0 + rows[:, -1] / self.camera.fx
        else:
            scale = np.ones(m)
        return centers, r_wc, v[:, :, 3:5], scale

    def _camera_rays(self, pixels: NDArray, scale: NDArray) -> NDArray:
        """Unit rays in each camera frame (M, N, 3)."""
        m, n = pixels.shape[:2]
        cam = self.camera
        if not cam.has_distortion or np.all(scale == 1.0):
            xy = cam.normalized_from_pixels(pixels.reshape(-1, 2)).reshape(m, n, 2)
            if not cam.has_distortion:
                xy = xy / scale[:, None, None]
        else:  # distortion depends on the focal length: one camera per focal scale
            xy = np.empty((m, n, 2))
            for s in np.unique(scale):
                sel = scale == s
                scaled = cam if s == 1.0 else cam.with_focal_scale(float(s))
                xy[sel] = scaled.normalized_from_pixels(pixels[sel].reshape(-1, 2)) \
                    .reshape(-1, n, 2)
        rays = np.concatenate((xy, np.ones((m, n, 1))), axis=-1)
        return rays / np.linalg.norm(rays, axis=-1, keepdims=True)

    def outputs_batch(self, rows: NDArray[np.float64]) -> NDArray[np.float64]:
        """[E, N, U, range_1..range_N] (M, 3 + N) by the full (refined) triangulation, the
        estimator `locate` reports, vectorised (vision.triangulate.triangulate_batch:
        midpoint, then Gauss-Newton on the reprojection error, focal noise as a scale of
        fx and fy exactly as `cameras_and_poses` applies it). NaN rows where the rays meet
        behind a camera, are parallel, or the solution is not finite."""
        centers, r_wc, pixels, scale = self.geometry(rows)
        points = triangulate_batch(self.camera, centers, r_wc, pixels,
                                   focal_scale=scale if self.with_focal else None,
                                   refine=True)
        ranges = np.linalg.norm(points[:, None, :] - centers, axis=-1)
        out = np.concatenate((points, ranges), axis=1)
        out[~np.all(np.isfinite(out), axis=1)] = np.nan
        return out

    def cameras_and_poses(self, row: NDArray[np.float64]
                          ) -> tuple[list[CameraModel], list[CameraPose], NDArray]:
        centers, r_wc, pixels, scale = self.geometry(row[None, :])
        cam = self.camera if scale[0] == 1.0 else self.camera.with_focal_scale(float(scale[0]))
        poses = [CameraPose(center_enu_m=centers[0, i], r_world_camera=r_wc[0, i])
                 for i in range(self.n_views)]
        return [cam] * self.n_views, poses, pixels[0]

    def residuals_at(self, rows: NDArray[np.float64], points: NDArray[np.float64]
                     ) -> NDArray[np.float64]:
        """Observed minus projected pixels (M, P, 2N) of world points (P, 3) for input
        rows (M, n)."""
        centers, r_wc, pixels, scale = self.geometry(rows)
        rel = points[None, :, None, :] - centers[:, None, :, :]          # (M, P, N, 3)
        pc = np.einsum("mnji,mpnj->mpni", r_wc, rel)
        xy = pc[..., :2] / pc[..., 2:3]
        m, p, n = xy.shape[:3]
        projected = np.empty((m, p, n, 2))
        for s in np.unique(scale):
            sel = scale == s
            cam = self.camera if s == 1.0 else self.camera.with_focal_scale(float(s))
            projected[sel] = cam.pixels_from_normalized(xy[sel].reshape(-1, 2)) \
                .reshape(-1, p, n, 2)
        return (pixels[:, None, :, :] - projected).reshape(m, p, 2 * n)

    def _cost_gradients(self, rows: NDArray[np.float64], bases: NDArray[np.float64],
                        h_x: float) -> NDArray[np.float64]:
        """Gradient in X of half the squared reprojection error, (M, B, 3), at world
        points `bases` (B, 3) for input rows (M, n): (dr/dX)^T r, dr/dX by central
        differences with step h_x."""
        offsets = np.vstack((np.zeros(3), np.eye(3) * h_x, -np.eye(3) * h_x))   # (7, 3)
        pts = (bases[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
        res = self.residuals_at(rows, pts).reshape(len(rows), len(bases), 7, -1)
        dr_dx = (res[:, :, 1:4] - res[:, :, 4:7]) / (2.0 * h_x)             # (M, B, 3, 2N)
        return np.einsum("mbjk,mbk->mbj", dr_dx, res[:, :, 0])

    def refined_jacobian(self, point: NDArray[np.float64], steps: NDArray[np.float64]
                         ) -> NDArray[np.float64]:
        """Jacobian (3 + N, n) of [E, N, U, ranges] of the refined triangulation.

        The refined point X minimises c(X, x) = |r(X, x)|^2 / 2, r = observed - projected
        pixels, so its gradient g = dc/dX vanishes there and, by the implicit function
        theorem, dX/dx = -(dg/dX)^-1 dg/dx: a Newton step, including the residual's
        curvature (which matters when GPS noise leaves pixels of residual). Every
        derivative is a central finite difference (eq. 6.4 in central form) of the
        measurement model, with the steps of the inputs scaled to their sigmas, all in
        one vectorised batch. To first order this equals re-triangulating at each step
        (`outputs_refined`), at a small fraction of the cost.
        """
        x0 = self.nominal
        n_in = len(x0)
        active = np.flatnonzero(steps > 0.0)
        rows = np.repeat(x0[None, :], 1 + 2 * len(active), axis=0)
        for k, i in enumerate(active):
            rows[1 + 2 * k, i] += steps[i]
            rows[2 + 2 * k, i] -= steps[i]
        centers0 = self.geometry(x0[None, :])[0][0]
        h_x = 1e-4 * max(float(np.max(np.linalg.norm(point - centers0, axis=1))), 1.0)
        # dg/dX at x0: gradients at X +- h_x e_j
        bases = point + np.vstack((np.eye(3), -np.eye(3))) * h_x
        g_b = self._cost_gradients(x0[None, :], bases, h_x)[0]              # (6, 3)
        hess = (g_b[:3] - g_b[3:]).T / (2.0 * h_x)
        hess = 0.5 * (hess + hess.T)
        # dg/dx_i: gradients at X for the perturbed rows
        d_g = np.zeros((3, n_in))
        if len(active):
            g_r = self._cost_gradients(rows[1:], point[None, :], h_x)[:, 0]     # (2k, 3)
            d_g[:, active] = ((g_r[0::2] - g_r[1::2]) / (2.0 * steps[active, None])).T
        try:
            d_point = -np.linalg.solve(hess, d_g)                              # (3, n)
        except np.linalg.LinAlgError:
            raise DegenerateGeometryError("locate: the reprojection error has no unique "
                                          "minimum (singular Hessian)") from None
        jac = np.zeros((3 + self.n_views, n_in))
        jac[:3] = d_point
        d_centers = np.zeros((self.n_views, 3, n_in))
        if len(active):
            c_rows = self.geometry(rows[1:])[0]
            d_centers[:, :, active] = np.moveaxis(
                (c_rows[0::2] - c_rows[1::2]) / (2.0 * steps[active, None, None]), 0, -1)
        to_target = point - centers0
        unit = to_target / np.linalg.norm(to_target, axis=1, keepdims=True)
        for i in range(self.n_views):
            jac[3 + i] = unit[i] @ (d_point - d_centers[i])
        return jac

    def outputs_refined(self, rows: NDArray[np.float64]) -> NDArray[np.float64]:
        """The same outputs by the full (refined) triangulation, one row at a time."""
        rows = np.atleast_2d(rows)
        out = np.full((len(rows), 3 + self.n_views), np.nan)
        for k, row in enumerate(rows):
            cams, poses, pixels = self.cameras_and_poses(row)
            try:
                tri = triangulate_views(cams, poses, pixels, min_angle_deg=0.0)
            except DegenerateGeometryError:
                continue
            out[k, :3] = tri.point_enu_m
            out[k, 3:] = tri.ranges_m
        return out


def build_scene(problem: LocateProblem) -> Scene:
    """The nominal inputs and their sigmas, in the local frame and grid headings."""
    first = problem.views[0]
    origin = (float(first.easting), float(first.northing))
    zone = UtmZone(problem.utm.zone, problem.utm.hemisphere) if problem.utm else None
    reference = problem.heading_reference or ("true" if zone else "grid")
    nominal: list[float] = []
    sigmas: list[float] = []
    g = problem.sigma
    for view in problem.views:
        heading = float(view.heading_deg)
        if reference == "true" and zone is not None:
            heading = true_to_grid_heading_deg(heading, view.easting, view.northing, zone)
        nominal += [view.easting - origin[0], view.northing - origin[1], heading,
                    view.pixel[0], view.pixel[1]]
        own = view.sigma or ViewSigma()
        pos = g.position_m if own.position_m is None else own.position_m
        hdg = g.heading_deg if own.heading_deg is None else own.heading_deg
        pix = g.pixel if own.pixel is None else own.pixel
        sigmas += [pos, pos, hdg, pix, pix]
    with_focal = bool(g.focal_px)
    if with_focal:
        nominal.append(0.0)
        sigmas.append(float(g.focal_px))
    return Scene(problem.camera, problem.mount, np.array(nominal, dtype=float),
                 np.array(sigmas, dtype=float), origin, with_focal)


def input_covariance(problem: LocateProblem, scene: Scene) -> NDArray[np.float64]:
    """Covariance of the scene's inputs (n, n), in `Scene`'s order.

    Independent inputs (the diagonal of the sigmas squared) unless every view gives
    `time_s`; then the views' easting errors (and their northing errors) share a
    first-order Gauss-Markov GPS bias: of view i's position variance sigma_i^2 the share
    f = `sigma.position_bias_fraction` is a bias whose correlation between fixes taken
    dt apart is exp(-|dt| / tau), tau = `sigma.position_bias_tau_s` (the model of
    nav.ekf's bias states, discretised there as phi = exp(-dt / tau)), so
    cov(e_i, e_j) = f exp(-|t_i - t_j| / tau) sigma_i sigma_j for i != j; the rest of each
    fix's variance is white. Headings, pixels and the focal length stay independent.
    """
    cov = np.diag(scene.sigmas ** 2)
    times = [v.time_s for v in problem.views]
    if any(t is None for t in times):
        return cov
    t = np.asarray(times, dtype=float)
    n = scene.n_views
    sig_pos = scene.sigmas[: 5 * n].reshape(n, 5)[:, 0]
    g = problem.sigma
    with np.errstate(over="ignore"):        # a tau of 1e-300 s: exp(-inf) = 0, independent
        corr = g.position_bias_fraction * np.exp(-np.abs(t[:, None] - t[None, :])
                                                 / g.position_bias_tau_s)
    cross = corr * np.outer(sig_pos, sig_pos)
    np.fill_diagonal(cross, 0.0)
    idx = 5 * np.arange(n)
    for k in (0, 1):            # easting with easting, northing with northing
        cov[np.ix_(idx + k, idx + k)] += cross
    return cov


def pose_prior_covariance(problem: LocateProblem, scene: Scene) -> NDArray[np.float64]:
    """The views' joint pose covariance (3N, 3N) over (easting m, northing m,
    heading deg): `pose_covariance` when given, else the pose rows of
    `input_covariance` (the sigmas, with the shared GPS bias when the views are timed)."""
    if problem.pose_covariance is not None:
        return np.asarray(problem.pose_covariance, dtype=float)
    n = scene.n_views
    idx = (5 * np.arange(n)[:, None] + np.arange(3)[None, :]).ravel()
    return input_covariance(problem, scene)[np.ix_(idx, idx)]


# --------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LocateResult:
    easting: float
    northing: float
    up: float
    covariance_enu: NDArray[np.float64]     # (3, 3) m^2
    ellipse_95: unc.ErrorEllipse
    ranges_m: NDArray[np.float64]           # (N,) camera centre -> target
    range_sigma_m: NDArray[np.float64]      # (N,)
    triangulation_angle_deg: float
    reprojection_rms_px: float
    covariance_method: str                  # "linear" | "sigma_points" | "monte_carlo"
    nonlinearity: float | None              # relative linear-vs-sigma-point difference
    heading_reference: str                  # "true" (converted to grid) or "grid"
    point_local_enu_m: NDArray[np.float64]  # (3,) about origin_en
    origin_en: tuple[float, float]
    latitude: float | None = None
    longitude: float | None = None
    # The Cramér–Rao bound on the position (vision.crlb), at the estimate, m^2 (3, 3).
    crlb_enu: NDArray[np.float64] | None = None
    estimator: str = "reprojection"         # "reprojection" | "fused"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data (the `avloc locate` output)."""
        out: dict[str, Any] = {
            "easting": self.easting,
            "northing": self.northing,
            "up": self.up,
        }
        if self.latitude is not None:
            out["latitude"] = self.latitude
            out["longitude"] = self.longitude
        out.update({
            "covariance_enu": [[float(c) for c in row] for row in self.covariance_enu],
            "ellipse_95": {"semi_major_m": self.ellipse_95.semi_major_m,
                           "semi_minor_m": self.ellipse_95.semi_minor_m,
                           "orientation_deg": self.ellipse_95.orientation_deg},
            "ranges_m": [float(r) for r in self.ranges_m],
            "range_sigma_m": [float(s) for s in self.range_sigma_m],
            "triangulation_angle_deg": self.triangulation_angle_deg,
            "reprojection_rms_px": self.reprojection_rms_px,
            "covariance_method": self.covariance_method,
            "nonlinearity": self.nonlinearity,
            "heading_reference": self.heading_reference,
            "estimator": self.estimator,
        })
        if self.crlb_enu is not None:
            out["crlb_enu"] = [[float(c) for c in row] for row in self.crlb_enu]
        return out


def _nonlinearity(lin_cov: NDArray, ut: unc.UnscentedPropagation, value: NDArray) -> float:
    """Largest relative difference, over all directions of the target position, of the
    sigma points' root-mean-square deviation about the reported estimate `value` from the
    linear sigma; inf when a sigma point has no solution.

    The second moment is taken about the estimate (the centre of the reported region),
    so a shift b of the sigma-point mean (in linear sigmas) counts as the sigma growth
    sqrt(1 + b^2) - 1 it causes there: a 0.1-sigma bias (which costs a 95 % region
    0.06 % of coverage) is 0.5 %, not 10 %, while a 10 % spread costs ~5 %.
    """
    if not ut.valid:
        return math.inf
    p_lin = lin_cov[:3, :3]
    shift = ut.mean[:3] - value[:3]
    p_ut = ut.covariance[:3, :3] + np.outer(shift, shift)
    reg = 1e-9 * max(float(np.trace(p_lin)), 1e-30) * np.eye(3)
    # Generalised eigenvalues of (p_ut, p_lin): ratios of variances along any direction.
    w, v = np.linalg.eigh(p_lin + reg)
    whiten = v / np.sqrt(w)
    ratios = np.linalg.eigvalsh(whiten.T @ (p_ut + reg) @ whiten)
    return float(np.max(np.abs(np.sqrt(np.clip(ratios, 0.0, None)) - 1.0)))


def _sigmas_from_cov(cov: NDArray) -> NDArray:
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def locate(problem: LocateProblem) -> LocateResult:
    """Triangulate the target of `problem` and propagate its inputs' noise.

    Raises DegenerateGeometryError (exit 3) when the views cannot locate the target, or
    when the propagated noise leaves no bounded 95 % region; InputError (exit 2) for a
    problem `check_problem` refuses.
    """
    check_problem(problem)
    scene = build_scene(problem)
    if _uses_fused(problem):
        return _locate_fused(problem, scene)
    n = scene.n_views
    cams, poses, pixels = scene.cameras_and_poses(scene.nominal)
    tri = triangulate_views(cams, poses, pixels, min_angle_deg=problem.min_angle_deg)
    opts = problem.uncertainty
    cov_x = input_covariance(problem, scene)
    method = opts.method
    nonlinearity: float | None = None
    # The reported estimate's outputs [E, N, U, ranges]: the centre of every propagation.
    value = np.concatenate((np.asarray(tri.point_enu_m, dtype=float),
                            np.asarray(tri.ranges_m, dtype=float)))

    if not np.any(scene.sigmas > 0.0):
        cov_out = np.zeros((3 + n, 3 + n))
        method, nonlinearity = "linear", 0.0
    elif method in ("auto", "linear"):
        steps = opts.step_scale * scene.sigmas
        jac = scene.refined_jacobian(np.asarray(tri.point_enu_m, dtype=float), steps)
        if not np.all(np.isfinite(jac)):
            raise DegenerateGeometryError(
                "locate: the triangulation has no derivative at the measured inputs; the "
                "geometry is too close to degenerate")
        cov_out = jac @ cov_x @ jac.T
        if method == "auto":
            # Sigma points through the same refined estimator, compared with the very
            # covariance that would be reported (so both describe one estimator).
            ut = unc.unscented(scene.outputs_batch, scene.nominal, cov_x)
            nonlinearity = _nonlinearity(cov_out, ut, value)
            method = "monte_carlo" if nonlinearity > opts.nonlinearity_threshold else "linear"
    elif method == "sigma_points":
        ut = unc.unscented(scene.outputs_batch, scene.nominal, cov_x)
        if not ut.valid:
            raise DegenerateGeometryError(
                "locate: some sigma points have no triangulation (the rays meet behind a "
                "camera); use uncertainty.method 'monte_carlo'")
        cov_out = ut.covariance

    if method == "monte_carlo":
        spread = _monte_carlo_cov(scene, cov_x, opts, value)
        cov_enu, cov_en, range_sigma = spread.enu, spread.horizontal, spread.range_sigma_m
    else:
        cov_enu = cov_out[:3, :3]
        cov_en = cov_enu[:2, :2]
        range_sigma = _sigmas_from_cov(cov_out[3:3 + n, 3:3 + n])
    point = tri.point_enu_m
    easting = scene.origin_en[0] + float(point[0])
    northing = scene.origin_en[1] + float(point[1])
    lat = lon = None
    if problem.utm is not None:
        lat, lon = utm_to_latlon(easting, northing, UtmZone(problem.utm.zone,
                                                            problem.utm.hemisphere))
    reference = problem.heading_reference or ("true" if problem.utm else "grid")
    return LocateResult(
        easting=easting, northing=northing, up=float(point[2]),
        covariance_enu=0.5 * (cov_enu + cov_enu.T),
        ellipse_95=unc.error_ellipse(cov_en),
        ranges_m=np.asarray(tri.ranges_m, dtype=float), range_sigma_m=range_sigma,
        triangulation_angle_deg=float(tri.triangulation_angle_deg),
        reprojection_rms_px=float(tri.reprojection_rms_px),
        covariance_method=method,
        nonlinearity=None if nonlinearity is None or not math.isfinite(nonlinearity)
        else float(nonlinearity),
        heading_reference=reference, point_local_enu_m=np.asarray(point, dtype=float),
        origin_en=scene.origin_en, latitude=lat, longitude=lon,
        crlb_enu=_crlb_at(problem, scene, np.asarray(point, dtype=float)))


# --------------------------------------------------------------------------------------
# The Cramér–Rao bound and the fused estimator (vision.crlb)
# --------------------------------------------------------------------------------------

# A zero pixel sigma is taken as this (px): exact pixels would make the information
# infinite.
_MIN_SIGMA_PX = 1e-6


def _uses_fused(problem: LocateProblem) -> bool:
    if problem.estimator != "auto":
        return problem.estimator == "fused"
    return problem.pose_covariance is not None or any(
        v.diameter_px is not None for v in problem.views)


def _crlb_setup(problem: LocateProblem, scene: Scene
                ) -> tuple[cr.ViewModel, cr.Noise, NDArray, NDArray]:
    """The problem as vision.crlb sees it: (model, noise, image measurements (K,),
    measured nuisance parameters (3N [+1],)), in the scene's local frame."""
    n = scene.n_views
    views = scene.nominal[: 5 * n].reshape(n, 5)
    sig = scene.sigmas[: 5 * n].reshape(n, 5)
    with_d = tuple(v.diameter_px is not None for v in problem.views)
    model = cr.ViewModel(problem.camera, problem.mount, n, with_diameter=with_d,
                         target_diameter_m=problem.target_diameter_m if any(with_d) else None,
                         with_focal=scene.with_focal)
    pose_cov = pose_prior_covariance(problem, scene)
    sig_d = np.full(n, np.nan)
    for i, v in enumerate(problem.views):
        own = v.sigma.diameter_px if v.sigma is not None else None
        s_d = problem.sigma.diameter_px if own is None else own
        if v.diameter_px is not None and s_d is not None:
            sig_d[i] = max(float(s_d), _MIN_SIGMA_PX)
    noise = cr.Noise(sigma_pixel=np.maximum(sig[:, 3], _MIN_SIGMA_PX), pose_covariance=pose_cov,
                     sigma_diameter_px=sig_d,
                     sigma_focal_px=float(scene.sigmas[-1]) if scene.with_focal else None)
    image = list(views[:, 3:5].ravel()) + [float(v.diameter_px) for v in problem.views
                                          if v.diameter_px is not None]
    nuisance = views[:, :3].ravel()
    if scene.with_focal:
        nuisance = np.append(nuisance, 0.0)
    return model, noise, np.asarray(image, dtype=float), nuisance


def _crlb_at(problem: LocateProblem, scene: Scene, point: NDArray) -> NDArray | None:
    """The CRLB (3, 3) at `point` with the measured poses; None where it is unbounded."""
    model, noise, _, nuisance = _crlb_setup(problem, scene)
    bound = cr.crlb(model, noise, np.concatenate((point, nuisance))[None, :])[0]
    return bound if np.all(np.isfinite(bound)) else None


def _ranges_of(model: cr.ViewModel, theta: NDArray) -> NDArray:
    centers, _ = model.camera_geometry(np.atleast_2d(theta))
    return np.linalg.norm(np.atleast_2d(theta)[:, None, :3] - centers, axis=-1)


def _locate_fused(problem: LocateProblem, scene: Scene) -> LocateResult:
    """One nonlinear least squares over pixels, diameters and the pose priors."""
    model, noise, image, nuisance = _crlb_setup(problem, scene)
    cams, poses, pixels = scene.cameras_and_poses(scene.nominal)
    angle = math.nan
    try:
        tri = triangulate_views(cams, poses, pixels, min_angle_deg=problem.min_angle_deg)
        start = np.asarray(tri.point_enu_m, dtype=float)
        angle = float(tri.triangulation_angle_deg)
    except DegenerateGeometryError:
        sized = [i for i, v in enumerate(problem.views) if v.diameter_px is not None]
        if not sized:
            raise
        i = sized[0]
        v = problem.views[i]
        depth = 0.5 * (problem.camera.fx + problem.camera.fy) * float(
            problem.target_diameter_m) / float(v.diameter_px)
        start = cr.ray_point(model, nuisance[3 * i:3 * i + 3], v.pixel, depth)
    sol = cr.fused_solve(model, noise, image[None, :], nuisance[None, :], start[None, :])
    theta = sol.theta[0]
    cov_theta = sol.covariance[0]
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(cov_theta))):
        raise DegenerateGeometryError("locate: the fused least squares found no bounded "
                                      "solution (target behind a camera?)")
    point = theta[:3]
    # Ranges and their sigmas: first order through the ranges' Jacobian in theta.
    h = model.steps()
    rows = np.vstack((theta + np.diag(h), theta - np.diag(h)))
    r = _ranges_of(model, rows)
    p = len(theta)
    jac = ((r[:p] - r[p:]) / (2.0 * h[:, None])).T
    ranges = _ranges_of(model, theta)[0]
    range_cov = jac @ cov_theta @ jac.T
    pred = model.predict(theta[None, :])[0]
    res_px = (image - pred)[: 2 * scene.n_views]
    cov_enu = 0.5 * (cov_theta[:3, :3] + cov_theta[:3, :3].T)
    if not math.isfinite(angle):
        dirs = point - _centers_of(model, theta)
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        angle = float(np.degrees(np.arccos(np.clip(np.min(dirs @ dirs.T), -1.0, 1.0))))
    easting = scene.origin_en[0] + float(point[0])
    northing = scene.origin_en[1] + float(point[1])
    lat = lon = None
    if problem.utm is not None:
        lat, lon = utm_to_latlon(easting, northing, UtmZone(problem.utm.zone,
                                                            problem.utm.hemisphere))
    reference = problem.heading_reference or ("true" if problem.utm else "grid")
    bound = cr.crlb(model, noise, np.concatenate((point, nuisance))[None, :])[0]
    return LocateResult(
        easting=easting, northing=northing, up=float(point[2]), covariance_enu=cov_enu,
        ellipse_95=unc.error_ellipse(cov_enu[:2, :2]), ranges_m=ranges,
        range_sigma_m=_sigmas_from_cov(range_cov), triangulation_angle_deg=angle,
        reprojection_rms_px=float(np.sqrt(np.mean(res_px ** 2) * 2.0)),
        covariance_method="linear", nonlinearity=None, heading_reference=reference,
        point_local_enu_m=np.asarray(point, dtype=float), origin_en=scene.origin_en,
        latitude=lat, longitude=lon,
        crlb_enu=bound if np.all(np.isfinite(bound)) else None, estimator="fused")


def _centers_of(model: cr.ViewModel, theta: NDArray) -> NDArray:
    return model.camera_geometry(np.atleast_2d(theta))[0][0]


@dataclass(frozen=True)
class _CalibratedSpread:
    """Monte Carlo covariances of the reported outputs, each calibrated to its own 95 %
    region: the point in 3-D, its horizontal part in 2-D (the ellipse), each range in 1-D."""

    enu: NDArray[np.float64]            # (3, 3), m^2
    horizontal: NDArray[np.float64]     # (2, 2) east, north, m^2
    range_sigma_m: NDArray[np.float64]  # (N,)


def _monte_carlo_cov(scene: Scene, cov_x: NDArray, opts: UncertaintyOptions,
                     value: NDArray) -> _CalibratedSpread:
    """Calibrated Monte Carlo covariances of the refined estimator's outputs about the
    reported `value` (3 + N,): [E, N, U] and the N ranges."""
    n = scene.n_views
    rng = np.random.default_rng(opts.seed)
    mc = unc.monte_carlo(scene.outputs_batch, scene.nominal, cov_x, rng, opts.samples)
    dev = mc.samples - value
    try:
        enu, _ = unc.calibrated_covariance(dev[:, :3], 0.95)
        range_var = [unc.calibrated_covariance(dev[:, 3 + i], 0.95)[0][0, 0]
                     for i in range(n)]
        horizontal, _ = unc.calibrated_covariance(dev[:, :2], 0.95)
    except ValueError:
        raise DegenerateGeometryError(
            f"locate: {1 - mc.valid_fraction:.0%} of the propagated samples put the target "
            "behind a camera (rays diverging); no bounded 95 % region exists; move further "
            "between views or reduce the noise") from None
    return _CalibratedSpread(enu, horizontal, _sigmas_from_cov(np.diag(range_var)))


def locate_data(data: Any, source: str = "problem") -> LocateResult:
    """Validate plain data and locate it (what `avloc locate` does per problem)."""
    return locate(parse_problem(data, source))


# --------------------------------------------------------------------------------------
# Synthetic problems (tests, benchmarks, examples)
# --------------------------------------------------------------------------------------

def synthetic_problem(camera: CameraModel, target_enu_m: Sequence[float],
                      views_en_heading: Sequence[tuple[float, float, float]], *,
                      mount: CameraMount | None = None,
                      origin_en: tuple[float, float] = (500_000.0, 4_000_000.0),
                      sigma: SigmaSpec | None = None,
                      rng: np.random.Generator | None = None,
                      utm: UtmSpec | None = None) -> dict[str, Any]:
    """Plain problem data (as JSON would give it) of a target at `target_enu_m` (local
    ENU about `origin_en`) seen from views at local (east, north, grid heading_deg).

    Pixels are exact projections; with `rng`, every input gets its sigma's Gaussian noise
    (easting, northing, heading, pixel), as the sensors would add it. Headings are grid
    headings (the problem says ``heading_reference: "grid"``). Raises ValueError if the
    target is behind a camera.
    """
    mount = mount or CameraMount()
    sigma = sigma or SigmaSpec()
    from vision.pose import camera_pose

    target = np.asarray(target_enu_m, dtype=float)
    views = []
    for east, north, heading in views_en_heading:
        pose = camera_pose(east, north, heading, mount)
        uv = camera.project(pose.to_camera(target[None, :]))[0]
        e, n, h = east + origin_en[0], north + origin_en[1], heading
        if rng is not None:
            e += rng.normal(0.0, sigma.position_m)
            n += rng.normal(0.0, sigma.position_m)
            h += rng.normal(0.0, sigma.heading_deg)
            uv = uv + rng.normal(0.0, sigma.pixel, 2)
        views.append({"easting": float(e), "northing": float(n), "heading_deg": float(h),
                      "pixel": [float(uv[0]), float(uv[1])]})
    data: dict[str, Any] = {
        "camera": {"fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy,
                   "width": camera.width, "height": camera.height,
                   "distortion": list(camera.distortion)},
        "mount": {"forward_m": mount.forward_m, "left_m": mount.left_m, "up_m": mount.up_m,
                  "yaw_deg": mount.yaw_deg, "pitch_deg": mount.pitch_deg,
                  "roll_deg": mount.roll_deg},
        "sigma": {"position_m": sigma.position_m, "heading_deg": sigma.heading_deg,
                  "pixel": sigma.pixel},
        "views": views,
        "heading_reference": "grid",
    }
    if sigma.focal_px:
        data["sigma"]["focal_px"] = sigma.focal_px
    if utm is not None:
        data["utm"] = {"zone": utm.zone, "hemisphere": utm.hemisphere}
    return data
