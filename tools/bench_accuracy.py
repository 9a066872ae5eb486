"""`avloc bench accuracy`: range error against the thesis's Tables 6.1-6.2 and against the
Cramér–Rao bound, for the thesis's method and for estimators that use what it threw away.

Scenarios (thesis sec. 6.1-6.2; camera 640x480, f = 968 px, 1.5 m mast, 1 m target whose
centre stands 0.75 m up and faces the start):

- closed loop: view 1 at the origin facing the target at 8.4 / 11.7 / 14.9 / 20.07 /
  30.51 m; the robot drives a baseline b sideways (east) and turns back to the first
  heading, b chosen so that the target is just inside the field of view there
  (b = d tan(half FOV - 3 deg)); range error of the range from view 2 (as Table 6.2);
- open loop: encoders only, grass-like slip (sim terrain `high`): turn 90 deg, drive the
  thesis's baselines (1-10 m), turn back; 10.05 / 17.67 / 37.31 m (Table 6.1).

Levels:

- `geometry`: the truth's poses and pixels with sensor noise drawn from the sensor models
  (GPS: the simulator's Gauss-Markov bias (60 % of the variance, tau 60 s) plus white
  noise, so two fixes taken seconds apart are correlated; compass white; pixel white;
  apparent diameter white) straight into the estimators;
- `pipeline`: robot.sim.SimulatedRobot drives the baseline under its navigation filter
  (nav.sources, waypoint controller), vision.render renders each view from the true
  camera pose, vision.detect finds the target, and the estimators locate it from what
  the navigation sources report (this bench's own harness over the library calls the
  mission uses). A view 2 that misses the target looks again where the mission daemon
  would (robot.mission_core.reacquire_headings_deg); a trial whose view 1 misses is
  counted `not_detected`.

Methods (each on the same trials):

- `thesis_two_view`: eqs. 5.10-5.14 (two_view_depths, range from view 2) with the
  thesis's eq. 6.5 range sigma (forward differences in view 2's GPS and compass);
  coverage is that of the +-1.96 sigma range interval;
- `two_view`: `avloc locate` (reprojection estimator, `auto` uncertainty) on each view's
  GPS + compass with the sensors' sigmas and each fix's time `time_s` (at pipeline level
  the capture's simulated time), from which locate shares the GPS bias between the views
  by the receiver's GPS model as its user configures it (RECEIVER_GPS_MODEL; the same
  numbers as the simulator's, so the covariance model is `joint_pose`'s, the estimator
  not);
- `joint_pose`: `locate` with the joint pose covariance (fused estimator): at geometry
  level the GPS errors' true correlation; at pipeline level the EKF poses of both views
  (encoders, compass and GPS fused) with their joint covariance as the filter carries it
  (nav.ekf stochastic cloning: each view's pose cloned at its capture, the cross terms
  exact under the filter's model: the GPS bias the fixes share, the heading change);
- `known_size`: `joint_pose` plus each view's apparent diameter of the 1 m target;
- `n_view` (geometry level): 3 more stops along the baseline, each a view;
- `fused` (geometry level): `n_view` plus the diameters.

Per row: median and 95th percentile range error (% and m), median horizontal error, the
coverage of the reported 95 % ellipse (horizontal), mean NEES (horizontal, ideal 2), and
RMSE / CRLB (horizontal position RMSE over the square root of the trace of the bound's
horizontal block; the bound of the information that method uses, with the true noise
model).
"""

from __future__ import annotations

import argparse
import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from config.errors import AvlocError, InputError
from nav.control import (
    ControllerConfig,
    ManoeuvreConfig,
    OpenLoopManoeuvre,
    WaypointController,
    heading_error_deg,
    wheel_efforts,
)
from nav.frames import pose_covariance_yaw_to_heading
from nav.geodesy import LocalEnuFrame
from nav.nav_config import EkfConfig, GpsNoiseConfig, NavConfig, OdometryConfig
from nav.sources import make_source
from robot.mission_config import GroundGateConfig, SearchConfig
from robot.mission_core import half_fov_deg, reacquire_headings_deg
from robot.sim import SimulatedRobot
from robot.sim_config import SimConfig
from tools import options
from tools.bench_nav import TERRAIN_SCALE_SIGMA
from tools.benchio import format_table, publish
from vision import crlb as cr
from vision.camera import CameraModel
from vision.detect import detect
from vision.locate import locate_data
from vision.planning import PlanLimits, PlanNoise, ViewPose, plan_next_view
from vision.plausibility import first_plausible
from vision.pose import CameraMount, camera_pose, relative_pose
from vision.render import SceneOptions, TargetPlacement, render_scene
from vision.triangulate import two_view_depths
from vision.uncertainty import CHI2_95_2DOF, error_ellipse

CAMERA = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480,
                     pixel_pitch_m=5.6e-6)
MOUNT = CameraMount(up_m=1.5)
TARGET_UP_M = 0.75
TARGET_DIAMETER_M = 1.0
GROUND_GATE = GroundGateConfig()
SEARCH = SearchConfig()
FOV_MARGIN_DEG = 3.0
ORIGIN_EN = (500_000.0, 4_000_000.0)

# Table 6.2 (closed loop) and Table 6.1 (open loop: baseline m -> % error).
THESIS_CLOSED = {8.4: 13.69, 11.7: 9.05, 14.9: 6.71, 20.07: 9.96, 30.51: 0.95}
THESIS_OPEN = {10.05: {1.0: 35.8, 2.0: 31.3}, 17.67: {4.0: 20.8, 5.0: 7.64, 6.0: 7.97},
               37.31: {5.79: 54.9, 10.0: 42.3}}


@dataclass(frozen=True)
class Sensors:
    """A sensor preset (1-sigma)."""

    name: str
    sigma_e_m: float
    sigma_n_m: float
    sigma_heading_deg: float
    sigma_pixel: float
    sigma_diameter_px: float = 0.3
    gps_bias_fraction: float = 0.6
    gps_tau_s: float = 60.0

    @property
    def sigma_position_m(self) -> float:
        return max(self.sigma_e_m, self.sigma_n_m)


THESIS = Sensors("thesis", 0.438, 0.385, 0.25, 0.5)
PRESETS = (
    THESIS,
    Sensors("single_point_gps", 1.8, 1.8, 0.25, 0.5, gps_bias_fraction=0.8, gps_tau_s=120.0),
    Sensors("rtk_gps", 0.02, 0.02, 0.25, 0.5),
    Sensors("compass_0.5deg", 0.438, 0.385, 0.5, 0.5),
    Sensors("pixel_0.3", 0.438, 0.385, 0.25, 0.3),
    Sensors("pixel_1.0", 0.438, 0.385, 0.25, 1.0),
)


# The GPS error model the bench's user configures in `locate` for each preset's receiver
# (sigma.position_bias_fraction, sigma.position_bias_tau_s), used by `two_view` with each
# fix's time: a preset not named here leaves locate's documented default (nav's EKF model:
# 60 % of the variance a bias, tau 60 s, for an OmniSTAR-class receiver); single-point
# fixes wander more and for longer (robot/sim_config's `single_point` GPS preset). Not
# read from `Sensors` (the truth the trials are drawn from): the numbers agree because
# the simulator's presets were set from the same models, so `two_view`'s covariance
# model is `joint_pose`'s and the two rows differ in the estimator (the reprojection
# triangulation against the fused least squares).
RECEIVER_GPS_MODEL: dict[str, dict[str, float]] = {
    "single_point_gps": {"position_bias_fraction": 0.8, "position_bias_tau_s": 120.0},
}


def closed_baseline_m(distance_m: float) -> float:
    """The thesis's baseline: the target just inside the field of view at view 2."""
    half = math.atan2(CAMERA.width / 2.0, CAMERA.fx) - math.radians(FOV_MARGIN_DEG)
    return distance_m * math.tan(half)


def _target(distance_m: float) -> np.ndarray:
    return np.array([0.0, distance_m, TARGET_UP_M])


def _project(pose: Sequence[float], target: np.ndarray) -> tuple[np.ndarray, float]:
    """(pixel, diameter_px) of the target from a true pose (e, n, heading)."""
    cam = camera_pose(pose[0], pose[1], pose[2], MOUNT)
    pc = cam.to_camera(target[None])[0]
    uv = CAMERA.project(pc[None])[0]
    return uv, 0.5 * (CAMERA.fx + CAMERA.fy) * TARGET_DIAMETER_M / pc[2]


# ------------------------------------------------------------------------------------
# Estimators on one trial's measurements
# ------------------------------------------------------------------------------------

@dataclass
class Trial:
    """What one trial measured. poses (N, 3): measured (e, n, heading) local; pixels
    (N, 2); diameters (N,); pose_cov (3N, 3N); the truth for scoring; with times_s, the
    GPS model the plain methods' user configures (RECEIVER_GPS_MODEL; {} = locate's
    default)."""

    poses: np.ndarray
    pixels: np.ndarray
    diameters: np.ndarray
    pose_cov: np.ndarray
    sigma_pixel: float
    sigma_diameter_px: np.ndarray
    true_poses: np.ndarray
    target: np.ndarray
    # per-view sigmas for the plain methods (position, heading)
    plain_sigma: np.ndarray
    # when each view's GPS fix was taken (s); None: the plain methods take the views'
    # position errors as independent
    times_s: np.ndarray | None = None
    receiver_gps: dict[str, float] = field(default_factory=dict)


@dataclass
class Outcome:
    point: np.ndarray          # (3,) local ENU
    cov_en: np.ndarray | None  # (2, 2) reported horizontal covariance (None: thesis)
    range2_m: float            # reported range from the last (second) view
    range2_sigma_m: float
    cov_enu: np.ndarray | None = None  # (3, 3) reported covariance (locate methods)


def _problem(trial: Trial, views: Sequence[int], joint: bool, sized: bool) -> dict[str, Any]:
    vs = []
    for i in views:
        e, n, h = trial.poses[i]
        view: dict[str, Any] = {"easting": ORIGIN_EN[0] + float(e),
                                "northing": ORIGIN_EN[1] + float(n),
                                "heading_deg": float(h % 360.0),
                                "pixel": [float(trial.pixels[i, 0]), float(trial.pixels[i, 1])],
                                "sigma": {"position_m": float(trial.plain_sigma[i, 0]),
                                          "heading_deg": float(trial.plain_sigma[i, 1])}}
        if not joint and trial.times_s is not None:
            # The fix's time: locate then shares the GPS bias between the views by the
            # receiver model the user configured (RECEIVER_GPS_MODEL), not by the
            # simulator's Sensors fields the trial was drawn from.
            view["time_s"] = float(trial.times_s[i])
        if sized:
            view["diameter_px"] = float(trial.diameters[i])
            view["sigma"]["diameter_px"] = float(trial.sigma_diameter_px[i])
        vs.append(view)
    data: dict[str, Any] = {
        "camera": {"fx": CAMERA.fx, "fy": CAMERA.fy, "cx": CAMERA.cx, "cy": CAMERA.cy,
                   "width": CAMERA.width, "height": CAMERA.height},
        "mount": {"up_m": MOUNT.up_m},
        "sigma": {"position_m": float(trial.plain_sigma[0, 0]),
                  "heading_deg": float(trial.plain_sigma[0, 1]),
                  "pixel": float(trial.sigma_pixel)},
        "views": vs, "heading_reference": "grid"}
    if not joint and trial.times_s is not None:
        data["sigma"].update(trial.receiver_gps)
    if joint:
        idx = np.concatenate([np.arange(3 * i, 3 * i + 3) for i in views])
        cov = trial.pose_cov[np.ix_(idx, idx)]
        data["pose_covariance"] = (0.5 * (cov + cov.T)).tolist()
        data["estimator"] = "fused"
    if sized:
        data["target_diameter_m"] = TARGET_DIAMETER_M
    return data


def run_locate(trial: Trial, views: Sequence[int], joint: bool, sized: bool) -> Outcome:
    res = locate_data(_problem(trial, views, joint, sized))
    origin = np.array([ORIGIN_EN[0], ORIGIN_EN[1], 0.0])
    point = np.array([res.easting, res.northing, res.up]) - origin
    return Outcome(point, res.covariance_enu[:2, :2], float(res.ranges_m[-1]),
                   float(res.range_sigma_m[-1]), np.asarray(res.covariance_enu))


def thesis_range(poses: np.ndarray, pixels: np.ndarray) -> float:
    """Eqs. 5.10-5.14: the range from view 2 by two_view_depths on the two views."""
    p1 = camera_pose(*poses[0], MOUNT)
    p2 = camera_pose(*poses[1], MOUNT)
    r, t = relative_pose(p1, p2)
    m1 = CAMERA.normalized_from_pixels(pixels[0])[0]
    m2 = CAMERA.normalized_from_pixels(pixels[1])[0]
    _, z2 = two_view_depths(m1, m2, r, t)
    return float(z2 * math.sqrt(1.0 + m2[0] ** 2 + m2[1] ** 2))


def run_thesis(trial: Trial) -> Outcome:
    """The thesis's method and its propagation (eq. 6.5: forward differences in view 2's
    GPS east, north and compass, steps of one sigma, root sum of squares)."""
    poses, pix = trial.poses[:2], trial.pixels[:2]
    r0 = thesis_range(poses, pix)
    sig = trial.plain_sigma[1]
    var = 0.0
    for k, step in ((0, sig[0]), (1, sig[0]), (2, sig[1])):
        moved = poses.copy()
        moved[1, k] += step
        var += (thesis_range(moved, pix) - r0) ** 2
    # The point: along view 2's ray at that range.
    model = cr.ViewModel(CAMERA, MOUNT, 1)
    point = cr.ray_point(model, poses[1], pix[1], r0)
    return Outcome(point, None, r0, math.sqrt(var))


# ------------------------------------------------------------------------------------
# Scoring
# ------------------------------------------------------------------------------------

def score(outcomes: Sequence[Outcome | None], trials: Sequence[Trial], bound_en: np.ndarray,
          last_view: int = 1) -> dict[str, Any]:
    """Row metrics from per-trial outcomes (None: the method failed on that trial)."""
    pct, err_m, horiz, inside, nees = [], [], [], [], []
    for out, tr in zip(outcomes, trials, strict=True):
        if out is None:
            continue
        c2 = camera_pose(*tr.true_poses[last_view], MOUNT).center_enu_m
        true_r = float(np.linalg.norm(tr.target - c2))
        e = abs(out.range2_m - true_r)
        pct.append(100.0 * e / true_r)
        err_m.append(e)
        d = out.point[:2] - tr.target[:2]
        horiz.append(float(np.hypot(*d)))
        if out.cov_en is not None:
            m2 = float(d @ np.linalg.solve(out.cov_en, d))
            inside.append(m2 <= CHI2_95_2DOF)
            nees.append(m2)
        elif out.range2_sigma_m > 0:
            inside.append(e <= 1.959964 * out.range2_sigma_m)
    n = len(pct)
    rmse = math.sqrt(float(np.mean(np.square(horiz)))) if n else math.nan
    bound = math.sqrt(float(np.trace(bound_en))) if np.all(np.isfinite(bound_en)) else math.nan
    return {
        "trials": len(trials), "valid": n,
        "median_range_error_pct": float(np.median(pct)) if n else math.nan,
        "p95_range_error_pct": float(np.percentile(pct, 95)) if n else math.nan,
        "median_range_error_m": float(np.median(err_m)) if n else math.nan,
        "p95_range_error_m": float(np.percentile(err_m, 95)) if n else math.nan,
        "median_horizontal_error_m": float(np.median(horiz)) if n else math.nan,
        "coverage_95": float(np.mean(inside)) if inside else math.nan,
        "coverage_ci95": _wilson(float(np.mean(inside)), len(inside)) if inside else None,
        "nees_mean": float(np.mean(nees)) if nees else math.nan,
        "rmse_over_crlb": rmse / bound if n and bound > 0 else math.nan,
    }


def _safe(fn, *args) -> Outcome | None:
    try:
        return fn(*args)
    except (AvlocError, ValueError, np.linalg.LinAlgError):
        return None


def bound_en(trial: Trial, views: Sequence[int], sized: bool) -> np.ndarray:
    """The CRLB's horizontal block for the truth of `trial` with the given information."""
    n = len(views)
    model = cr.ViewModel(CAMERA, MOUNT, n, with_diameter=(sized,) * n,
                         target_diameter_m=TARGET_DIAMETER_M if sized else None)
    idx = np.concatenate([np.arange(3 * i, 3 * i + 3) for i in views])
    noise = cr.Noise(np.full(n, trial.sigma_pixel), trial.pose_cov[np.ix_(idx, idx)],
                     trial.sigma_diameter_px[list(views)] if sized else None)
    theta = cr.theta_from(trial.target, trial.true_poses[list(views)])
    return cr.crlb(model, noise, theta[None])[0][:2, :2]


# ------------------------------------------------------------------------------------
# Geometry level
# ------------------------------------------------------------------------------------

def gps_covariance(times_s: np.ndarray, s: Sensors) -> np.ndarray:
    """Joint covariance of (e, n, heading) of views at `times_s` under the sensor models:
    Gauss-Markov GPS bias shared by nearby fixes, white GPS and compass noise."""
    n = len(times_s)
    cov = np.zeros((3 * n, 3 * n))
    for i in range(n):
        for j in range(n):
            rho = math.exp(-abs(times_s[i] - times_s[j]) / s.gps_tau_s)
            for k, sig in ((0, s.sigma_e_m), (1, s.sigma_n_m)):
                c = s.gps_bias_fraction * sig * sig * rho
                if i == j:
                    c = sig * sig
                cov[3 * i + k, 3 * j + k] = c
        cov[3 * i + 2, 3 * i + 2] = s.sigma_heading_deg ** 2
    return cov


def geometry_trials(distance_m: float, s: Sensors, count: int, seed: int,
                    stops: int = 3) -> list[Trial]:
    """Closed-loop trials: views [1, 2, then `stops` stops along the baseline]."""
    rng = np.random.default_rng(seed)
    b = closed_baseline_m(distance_m)
    target = _target(distance_m)
    xs = [0.0, b] + [b * (k + 1) / (stops + 1) for k in range(stops)]
    true_poses = np.array([[x, 0.0, 0.0] for x in xs])
    speed = 0.5                                     # m/s, plus ~6 s of turns and settling
    times = np.array([0.0 if x == 0.0 else 6.0 + x / speed for x in xs])
    cov = gps_covariance(times, s)
    truth_px, truth_d = zip(*(_project(p, target) for p in true_poses), strict=True)
    truth_px, truth_d = np.array(truth_px), np.array(truth_d)
    plain = np.tile([s.sigma_position_m, s.sigma_heading_deg], (len(xs), 1))
    out = []
    for _ in range(count):
        dq = rng.multivariate_normal(np.zeros(len(cov)), cov)
        out.append(Trial(
            poses=true_poses + dq.reshape(-1, 3),
            pixels=truth_px + rng.normal(0.0, s.sigma_pixel, truth_px.shape),
            diameters=truth_d + rng.normal(0.0, s.sigma_diameter_px, len(xs)),
            pose_cov=cov, sigma_pixel=s.sigma_pixel,
            sigma_diameter_px=np.full(len(xs), s.sigma_diameter_px),
            true_poses=true_poses, target=target, plain_sigma=plain, times_s=times,
            receiver_gps=RECEIVER_GPS_MODEL.get(s.name, {})))
    return out


GEOMETRY_METHODS: dict[str, tuple[str, bool, bool, bool]] = {
    # name: (kind, joint pose covariance, diameters, extra stops)
    "thesis_two_view": ("thesis", False, False, False),
    "two_view": ("locate", False, False, False),
    "joint_pose": ("locate", True, False, False),
    "known_size": ("locate", True, True, False),
    "n_view": ("locate", True, False, True),
    "fused": ("locate", True, True, True),
}


def _run_method(name: str, trials: list[Trial], n_total: int) -> tuple[list, list[int], bool]:
    kind, joint, sized, stops = GEOMETRY_METHODS[name]
    views = [0, 1] if not stops else [0, *range(2, n_total), 1]
    if kind == "thesis":
        return [_safe(run_thesis, t) for t in trials], [0, 1], False
    return [_safe(run_locate, t, views, joint, sized) for t in trials], views, sized


def _geometry_job(job: tuple[float, Sensors, tuple[str, ...], int, int]) -> list[dict[str, Any]]:
    d, s, methods, count, seed = job
    trials = geometry_trials(d, s, count, seed)
    n_total = len(trials[0].poses)
    rows = []
    for name in methods:
        outs, views, sized = _run_method(name, trials, n_total)
        b_en = bound_en(trials[0], views, sized)
        row = {"scenario": f"closed_{d:g}m", "mode": "closed_loop",
               "level": "geometry", "method": name, "sensors": s.name,
               "distance_m": d, "baseline_m": round(closed_baseline_m(d), 3),
               "views": len(views)}
        row.update(score(outs, trials, b_en, last_view=1))
        row["thesis_range_error_pct"] = THESIS_CLOSED.get(d, math.nan)
        rows.append(row)
    return rows


def geometry_rows(distances: Sequence[float], presets: Sequence[Sensors], methods_for,
                  count: int, seed: int, workers: Any = 1) -> list[dict[str, Any]]:
    """Geometry rows, one job per (preset, distance) seeded on its own (so the rows do not
    depend on `workers`)."""
    jobs = [(d, s, tuple(methods_for(s)), count, seed + 1000 * p_i + d_i)
            for p_i, s in enumerate(presets) for d_i, d in enumerate(distances)]
    return [row for rows in _map(_geometry_job, jobs, workers) for row in rows]


def one_thread_each() -> None:
    """Hold this (worker) process's OpenBLAS and OpenCV to one thread: the benchmark's
    parallelism is its worker processes. Each library otherwise starts a thread per core
    in each worker, and with more threads than cores they wait on each other: the
    (N, 3) @ (3, 3) rotation of a close target's ~240 k supersampled rays took ~130 ms
    instead of ~1.5 ms on the loaded two cores. The same numbers (tested): the threads
    split a product's rows or an image's rows, never a sum."""
    import cv2

    cv2.setNumThreads(1)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # (a dev/bench dependency)
        return
    threadpool_limits(1)


def _map(fn, jobs: Sequence, workers: Any) -> list:
    """fn over jobs (results in job order): in `workers` processes when more than one, or
    on an executor given as `workers` (run_bench shares one pool across the stages)."""
    if hasattr(workers, "map"):
        return list(workers.map(fn, jobs))
    if workers > 1 and len(jobs) > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)),
                                 initializer=one_thread_each) as pool:
            return list(pool.map(fn, jobs))
    return [fn(j) for j in jobs]


# ------------------------------------------------------------------------------------
# Next-best view (geometry level): add views until the ellipse is small or the budget spent
# ------------------------------------------------------------------------------------

# Stop when the 95 % ellipse's semi-major axis is at most this (the mission's tolerance_m;
# the shared GPS bias puts a floor of ~1 m under it whatever the views).
NBV_TOLERANCE_M = 1.25
NBV_MAX_VIEWS = 6
NBV_PATH_BUDGET_M = 40.0    # path driven after view 2
NBV_LIMITS = PlanLimits(max_leg_m=10.0, min_leg_m=2.0, min_standoff_m=4.0,
                        fov_margin_deg=FOV_MARGIN_DEG, max_view_angle_deg=50.0,
                        grid_step_m=2.0, grid_step_deg=20.0)
_HALF_FOV_DEG = half_fov_deg(CAMERA.cx, CAMERA.width, CAMERA.fx)
_SPEED_M_S = 0.5            # the geometry level's drive: 0.5 m/s plus ~6 s of turns
_TURN_S = 6.0


def _draw_conditional(rng: np.random.Generator, cov: np.ndarray, drawn: np.ndarray
                      ) -> np.ndarray:
    """The last 3 components of N(0, cov) given the first ones (`drawn`)."""
    k = len(drawn)
    c11, c12, c22 = cov[:k, :k], cov[:k, k:], cov[k:, k:]
    gain = np.linalg.solve(c11, c12).T
    mean = gain @ drawn
    cond = c22 - gain @ c12
    return rng.multivariate_normal(mean, 0.5 * (cond + cond.T))


def next_best_view_trial(trial: Trial, times_s: Sequence[float], s: Sensors,
                         rng: np.random.Generator
                         ) -> tuple[Outcome | None, Trial, list[dict[str, float]]]:
    """From the trial's views 1 and 2 (bearings only, joint pose covariance), plan the
    next-best view (vision.planning.plan_next_view about the current estimate and its
    covariance), drive there, measure, locate again; until the 95 % ellipse's semi-major
    axis is at most NBV_TOLERANCE_M, NBV_MAX_VIEWS views are taken or
    NBV_PATH_BUDGET_M is driven. Returns the final outcome, the trial of the views used,
    and per step {views, error_m, semi_major_m, inside}."""
    true_poses = [trial.true_poses[0], trial.true_poses[1]]
    errors = [trial.poses[0] - trial.true_poses[0], trial.poses[1] - trial.true_poses[1]]
    pixels = [trial.pixels[0], trial.pixels[1]]
    times = [float(times_s[0]), float(times_s[1])]
    tol = NBV_TOLERANCE_M
    rho = s.gps_bias_fraction * math.exp(-(_TURN_S + 5.0 / _SPEED_M_S) / s.gps_tau_s)
    noise = PlanNoise(sigma_position_m=s.sigma_position_m,
                      sigma_heading_deg=s.sigma_heading_deg, sigma_pixel=s.sigma_pixel,
                      position_correlation=rho)
    path = 0.0
    steps: list[dict[str, float]] = []
    out: Outcome | None = None
    current = trial
    while True:
        n = len(true_poses)
        current = Trial(np.array(true_poses) + np.array(errors), np.array(pixels),
                        np.zeros(n), gps_covariance(np.array(times), s), s.sigma_pixel,
                        np.full(n, s.sigma_diameter_px), np.array(true_poses), trial.target,
                        np.tile([s.sigma_position_m, s.sigma_heading_deg], (n, 1)))
        got = _safe(run_locate, current, list(range(n)), True, False)
        if got is None:
            break
        out = got
        semi = error_ellipse(out.cov_en).semi_major_m
        d = out.point[:2] - trial.target[:2]
        steps.append({"views": n, "error_m": float(np.hypot(*d)), "semi_major_m": semi,
                      "inside": float(d @ np.linalg.solve(out.cov_en, d) <= CHI2_95_2DOF)})
        if semi <= tol or n >= NBV_MAX_VIEWS or path >= NBV_PATH_BUDGET_M:
            break
        views = [ViewPose(*p) for p in current.poses]
        left = NBV_PATH_BUDGET_M - path
        limits = replace(NBV_LIMITS, max_leg_m=min(NBV_LIMITS.max_leg_m, left),
                         min_leg_m=min(NBV_LIMITS.min_leg_m, left))
        try:
            plan = plan_next_view(CAMERA, MOUNT, views, out.point, noise, limits,
                                  target_covariance_enu=out.cov_enu)
        except AvlocError:
            break
        # The robot reaches the planned pose as its navigation reports it; the error of
        # that report is drawn from the sensor model given the earlier views' errors.
        meas = np.array([plan.pose.x_m, plan.pose.y_m, plan.pose.heading_deg])
        times.append(times[-1] + _TURN_S + plan.leg_m / _SPEED_M_S)
        cov = gps_covariance(np.array(times), s)
        err = _draw_conditional(rng, cov, np.concatenate(errors))
        true = meas - err
        # A planned view that misses the target looks again where the daemon would
        # (robot.mission_core.reacquire_headings_deg about the heading it meant to face).
        uv = None
        for turn_deg in (0.0, *reacquire_headings_deg(0.0, _HALF_FOV_DEG,
                                                      SEARCH.reacquire_steps)):
            looked = true + np.array([0.0, 0.0, turn_deg])
            try:
                got, _ = _project(looked, trial.target)
            except ValueError:
                continue
            if 0.0 <= got[0] < CAMERA.width and 0.0 <= got[1] < CAMERA.height:
                uv, true, meas = got, looked, meas + np.array([0.0, 0.0, turn_deg])
                break
        if uv is None:
            break
        path += plan.leg_m
        true_poses.append(true)
        errors.append(err)
        pixels.append(uv + rng.normal(0.0, s.sigma_pixel, 2))
    return out, current, steps


# Next-best-view trials per job: a row's trials run in chunks so that the two workers
# share the rows (a 30.51 m trial costs ~3x an 8.4 m one: one job a row left a worker idle).
NBV_CHUNK = 50


def _nbv_job(job: tuple[float, Sensors, int, int, int]) -> tuple[list, list, list]:
    """Trials start..stop-1 of a row (views 1-2: the geometry rows' trials of the same
    seed); each trial's later views are drawn from its own seed, so a row does not depend
    on how it is chunked."""
    d, s, seed, start, stop = job
    trials = geometry_trials(d, s, stop, seed)[start:stop]
    b = closed_baseline_m(d)
    times = [0.0, _TURN_S + b / _SPEED_M_S]
    outs, used, steps = [], [], []
    for k, t in zip(range(start, stop), trials, strict=True):
        o, tr, st = next_best_view_trial(t, times, s, np.random.default_rng([seed + 31, k]))
        outs.append(o)
        used.append(tr)
        steps.append(st)
    return outs, used, steps


def next_best_view_rows(distances: Sequence[float], s: Sensors, count: int, seed: int,
                        workers: Any = 1) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The `next_best_view` rows (same trials' views 1-2 as the other geometry rows of
    `seed`) and the views-used-against-error table."""
    chunks = [(d_i, lo, min(lo + NBV_CHUNK, count)) for d_i in range(len(distances))
              for lo in range(0, count, NBV_CHUNK)]
    done = _map(_nbv_job, [(distances[d_i], s, seed + d_i, lo, hi)
                           for d_i, lo, hi in chunks], workers)
    per_row: list[tuple[list, list, list]] = [([], [], []) for _ in distances]
    for (d_i, _, _), part in zip(chunks, done, strict=True):
        for into, got in zip(per_row[d_i], part, strict=True):
            into.extend(got)
    rows, table = [], []
    for d, (outs, used, steps) in zip(distances, per_row, strict=True):
        n_views = [len(st) + 1 for st in steps if st]
        b_en = np.mean([bound_en(t, list(range(len(t.poses))), False) for t in used], axis=0)
        row = {"scenario": f"closed_{d:g}m", "mode": "closed_loop", "level": "geometry",
               "method": "next_best_view", "sensors": s.name, "distance_m": d,
               "baseline_m": round(closed_baseline_m(d), 3),
               "views": round(float(np.mean(n_views)), 2) if n_views else math.nan}
        row.update(score(outs, used, b_en, last_view=-1))
        row["views_used_mean"] = row["views"]
        row["views_used_max"] = max(n_views) if n_views else 0
        row["tolerance_semi_major_m"] = NBV_TOLERANCE_M
        row["reached_tolerance"] = float(np.mean([
            st[-1]["semi_major_m"] <= NBV_TOLERANCE_M for st in steps if st]))
        row["thesis_range_error_pct"] = THESIS_CLOSED.get(d, math.nan)
        rows.append(row)
        for k in range(2, NBV_MAX_VIEWS + 1):
            at = [st[k - 2] for st in steps if len(st) >= k - 1]
            if not at:
                continue
            table.append({"distance_m": d, "views": k, "trials": len(at),
                          "median_error_m": float(np.median([a["error_m"] for a in at])),
                          "median_semi_major_95_m": float(np.median(
                              [a["semi_major_m"] for a in at])),
                          "coverage_95": float(np.mean([a["inside"] for a in at]))})
    return rows, table


# ------------------------------------------------------------------------------------
# Pipeline level: the simulated robot, its navigation, rendering, detection
# ------------------------------------------------------------------------------------

class _Rig:
    """One simulated trial: the robot, its navigation sources, the camera and the target."""

    def __init__(self, distance_m: float, seed: int, slip: str, sources: Sequence[str]):
        cfg = SimConfig().with_changes(terrain={"slip": slip},
                                            compass={"spike_rate_hz": 0.0})
        self.sim = SimulatedRobot(cfg, seed=seed)
        sim = self.sim
        self.frame = LocalEnuFrame(sim.zone, *sim.origin_en)
        g = sim.config.robot
        odo = OdometryConfig(wheel_diameter_m=g.wheel_diameter_m,
                                  counts_per_rev=float(g.counts_per_rev),
                                  gear_ratio=g.gear_ratio, track_width_m=g.track_width_m,
                                  counter_bits=g.counter_bits)
        gps = GpsNoiseConfig(bias_variance_fraction=sim.config.gps.bias_variance_fraction,
                                  bias_tau_s=sim.config.gps.bias_tau_s)
        ekf = EkfConfig(declination_deg=sim.config.compass.declination_deg,
                             sigma_compass_deg=sim.config.compass.sigma_deg, gps=gps,
                             sigma_odometry_scale=TERRAIN_SCALE_SIGMA[slip])
        start = sim.truth_pose()
        self.nav = {}
        for name in sources:
            nc = NavConfig(source=name, odometry=odo, ekf=ekf)
            self.nav[name] = make_source(nc, self.frame,
                                              start if name == "encoders" else None)
        self.target = _target(distance_m)
        self.placement = TargetPlacement.standing(0.0, distance_m, 180.0,
                                                       center_up_m=TARGET_UP_M)
        self.rng = np.random.default_rng(seed + 77)
        self.dt = 0.02

    def tick(self) -> None:
        sim = self.sim
        samples = [*sim.read_encoders(), *sim.read_compass(), *sim.read_gps()]
        for sample in sorted(samples, key=lambda s: s.t_s):
            for nav in self.nav.values():
                nav.add(sample)
        sim.step(self.dt)

    def wait(self, seconds: float) -> None:
        self.sim.stop()
        end = self.sim.now_s() + seconds
        while self.sim.now_s() < end:
            self.tick()

    def pose(self, name: str):
        return self.nav[name].pose(self.sim.now_s())

    def drive_to(self, nav_name: str, x: float, y: float, t_max: float = 120.0) -> None:
        ctrl = WaypointController(ControllerConfig(arrival_radius_m=0.3),
                                       [(x, y)])
        end = self.sim.now_s() + t_max
        while self.sim.now_s() < end:
            pose = self.pose(nav_name)
            out = ctrl.update(pose, self.sim.now_s())
            self.sim.command(out.command)
            if ctrl.finished:
                break
            self.tick()
        self.sim.stop()

    def turn_to(self, nav_name: str, heading_deg: float, t_max: float = 30.0) -> None:
        end = self.sim.now_s() + t_max
        while self.sim.now_s() < end:
            pose = self.pose(nav_name)
            err = heading_error_deg(heading_deg, pose.heading_deg)
            if abs(err) < 0.5:
                break
            effort = max(0.06, min(0.3, 0.01 * abs(err)))
            self.sim.command(wheel_efforts(0.0, math.copysign(effort / 0.01, err), 0.01,
                                                1.0))
            self.tick()
        self.sim.stop()

    def open_loop(self, turn_deg: float, distance_m: float) -> None:
        man = OpenLoopManoeuvre(ManoeuvreConfig(turn_deg=turn_deg,
                                                           distance_m=distance_m))
        end = self.sim.now_s() + 120.0
        while not man.done and self.sim.now_s() < end:
            out = man.update(self.pose("encoders"), self.sim.now_s())
            self.sim.command(out.command)
            self.tick()
        self.sim.stop()

    def capture(self) -> tuple[np.ndarray, float, float] | None:
        """Render the true view and detect: (pixel, diameter_px, diameter_sigma_px) or
        None (not found). The sigma is the detector's own (Detection.diameter_sigma_px)."""
        t = self.sim.truth
        pose = camera_pose(t.x_m, t.y_m, t.heading_deg, MOUNT)
        frame = render_scene(CAMERA, pose, self.placement,
                                  SceneOptions(jpeg_quality=90), self.rng)
        # the mission's choice (robot.mission_core.best_plausible): the best candidate
        # that could be the target where it is seen (mission.ground_gate's defaults)
        best = first_plausible(detect(frame.image).candidates, CAMERA, MOUNT,
                               TARGET_DIAMETER_M, tilt_margin_deg=GROUND_GATE.tilt_margin_deg,
                               size_fraction=GROUND_GATE.size_fraction)
        if best is None:
            return None
        sigma_d = float(best.diameter_sigma_px)
        if not (math.isfinite(sigma_d) and sigma_d > 0):
            sigma_d = _sigma_d_fallback(float(best.diameter_px))
        return np.asarray(best.center_px, dtype=float), float(best.diameter_px), sigma_d

    def true_pose(self) -> np.ndarray:
        t = self.sim.truth
        return np.array([t.x_m, t.y_m, t.heading_deg])


def _pose_row(p) -> np.ndarray:
    return np.array([p.x_m, p.y_m, p.heading_deg])


def _ekf_joint(filt, clone_ids: Sequence[int]) -> np.ndarray:
    """Joint (3N, 3N) covariance over (e, n, heading deg) of the EKF's clones of the views'
    poses (nav.ekf stochastic cloning: the cross terms are the filter's own, the GPS bias
    the fixes share and the heading change the encoders measured included)."""
    cov = pose_covariance_yaw_to_heading(filt.clone_covariance(list(clone_ids)))
    return 0.5 * (cov + cov.T)


def _sigma_d_fallback(diameter_px: float) -> float:
    """Diameter sigma when a detection carries none (Hough: NaN): 0.3 px plus 1 % of the
    diameter (an allowance for the detector's scale bias)."""
    return math.hypot(0.3, 0.01 * diameter_px)


def pipeline_closed(distance_m: float, seed: int) -> dict[str, Trial] | None:
    """One closed-loop trial. Returns per information set the Trial it gives."""
    rig = _Rig(distance_m, seed, "low", ("gps_compass", "ekf"))
    rig.wait(10.0)                 # first fixes, the filter settles
    v1 = rig.capture()
    t1 = rig.true_pose()
    g1 = _pose_row(rig.pose("gps_compass"))
    e1 = rig.pose("ekf")
    ekf = rig.nav["ekf"].filter
    c1 = ekf.clone_pose()
    time1_s = rig.sim.now_s()
    b = closed_baseline_m(distance_m)
    rig.drive_to("ekf", b, 0.0)
    rig.turn_to("ekf", 0.0)
    rig.wait(1.0)
    v2 = rig.capture()
    # As the mission daemon does when a later view misses the target (robot.mission
    # Mission._capture): turn to look either side of the heading it meant to face and
    # look again. The thesis's baseline leaves the disc's edge at the image's edge, so
    # view 2 is cut off exactly when the robot overshot east (its navigation's east error
    # most negative); scoring only the trials that saw it would drop that tail.
    looks = reacquire_headings_deg(0.0, _HALF_FOV_DEG, SEARCH.reacquire_steps)
    for heading_deg in ([] if v1 is None else looks):
        if v2 is not None:
            break
        rig.turn_to("ekf", heading_deg)
        rig.wait(1.0)
        v2 = rig.capture()
    time2_s = rig.sim.now_s()
    t2 = rig.true_pose()
    g2 = _pose_row(rig.pose("gps_compass"))
    e2 = rig.pose("ekf")
    c2 = ekf.clone_pose()
    if v1 is None or v2 is None:
        return None
    pixels = np.array([v1[0], v2[0]])
    diam = np.array([v1[1], v2[1]])
    s = THESIS
    plain = np.tile([s.sigma_position_m, s.sigma_heading_deg], (2, 1))
    sd = np.array([v1[2], v2[2]])
    true_poses = np.array([t1, t2])
    # two_view: each view's GPS fix time, from which locate shares the receiver's GPS bias
    # between the views (as the geometry rows and the daemon's plain-sigma views do).
    times_s = np.array([time1_s, time2_s])
    gps_trial = Trial(np.array([g1, g2]), pixels, diam, gps_covariance(times_s, s),
                      s.sigma_pixel, sd, true_poses, rig.target, plain, times_s=times_s,
                      receiver_gps=RECEIVER_GPS_MODEL.get(s.name, {}))
    joint = _ekf_joint(ekf, (c1.clone_id, c2.clone_id))
    ekf_trial = Trial(np.array([_pose_row(e1), _pose_row(e2)]), pixels, diam, joint, s.sigma_pixel,
                      sd, true_poses, rig.target,
                      np.sqrt(np.diag(joint)).reshape(2, 3)[:, 1:])
    ekf_trial.plain_sigma = np.array([[math.sqrt(max(joint[0, 0], joint[1, 1])),
                                       math.sqrt(joint[2, 2])],
                                      [math.sqrt(max(joint[3, 3], joint[4, 4])),
                                       math.sqrt(joint[5, 5])]])
    return {"gps": gps_trial, "ekf": ekf_trial}


# Open loop: the search headings (deg, from the start heading) when view 2 misses the
# target (the turn-back after slip leaves the heading ~15-30 deg off, 1-sigma).
OPEN_SEARCH_OFFSETS_DEG = (-20.0, 20.0, -40.0, 40.0)


def pipeline_open(distance_m: float, baseline_m: float, seed: int) -> Trial | None:
    """One open-loop trial on encoders (known start pose), grass-like slip; view 2
    searches in heading steps when the target is not in view."""
    rig = _Rig(distance_m, seed, "high", ("encoders",))
    rig.wait(1.0)
    v1 = rig.capture()
    t1 = rig.true_pose()
    p1 = rig.pose("encoders")
    rig.open_loop(90.0, baseline_m)
    rig.wait(0.5)
    v2 = rig.capture()
    # As the mission daemon does when the target is not in view: turn in place in steps
    # (first towards the side the target lies on: the robot drove east of it) and look.
    searched = 0
    for offset_deg in OPEN_SEARCH_OFFSETS_DEG:
        if v2 is not None or v1 is None:
            break
        searched += 1
        rig.turn_to("encoders", offset_deg)
        rig.wait(0.5)
        v2 = rig.capture()
    t2 = rig.true_pose()
    p2 = rig.pose("encoders")
    if v1 is None or v2 is None:
        return None
    cov = np.zeros((6, 6))
    cov[:3, :3] = pose_covariance_yaw_to_heading(p1.covariance) + np.diag([1e-6, 1e-6, 1e-6])
    cov[3:, 3:] = pose_covariance_yaw_to_heading(p2.covariance)
    diam = np.array([v1[1], v2[1]])
    plain = np.array([[1e-3, 1e-3], [math.sqrt(max(cov[3, 3], cov[4, 4])),
                                     math.sqrt(cov[5, 5])]])
    return Trial(np.array([_pose_row(p1), _pose_row(p2)]), np.array([v1[0], v2[0]]), diam,
                 cov, THESIS.sigma_pixel, np.array([v1[2], v2[2]]),
                 np.array([t1, t2]), _target(distance_m), plain)


def _closed_job(args: tuple[float, int]) -> dict[str, Trial] | None:
    return pipeline_closed(*args)


def _open_job(args: tuple[float, float, int]) -> Trial | None:
    return pipeline_open(*args)


def trial_seed(base: int, row: int, k: int, rows: int) -> int:
    """The seed of trial `k` of row `row` (of `rows`): base + 100 row + k for the first 100
    trials of a row (the seeds these rows always had), then blocks of 100 trials a row
    after all rows' earlier blocks, so no two trials of any row share a seed."""
    return base + 100 * row + k % 100 + 100 * rows * (k // 100)


def pipeline_rows(distances: Sequence[float], open_cases: Sequence[tuple[float, float]],
                  count_closed: int, count_open: int, seed: int,
                  workers: Any = 2) -> list[dict[str, Any]]:
    """Pipeline rows; the simulated missions run in `workers` processes (each trial is
    seeded on its own, so the result does not depend on the number of workers)."""
    if count_closed > 1000 or count_open > 100:
        # closed seeds stay below the open ones (seed + 5000), the open below the daemon's
        raise InputError(f"pipeline trials: at most 1000 closed-loop a distance and 100 "
                         f"open-loop a case (got {count_closed}, {count_open})")
    closed_jobs = [(d, trial_seed(seed, d_i, k, len(distances)))
                   for d_i, d in enumerate(distances) for k in range(count_closed)]
    open_jobs = [(d, b, trial_seed(seed + 5000, c_i, k, len(open_cases)))
                 for c_i, (d, b) in enumerate(open_cases) for k in range(count_open)]
    closed_all = _map(_closed_job, closed_jobs, workers)
    open_all = _map(_open_job, open_jobs, workers)
    rows = []
    for d_i, d in enumerate(distances):
        sets = closed_all[d_i * count_closed:(d_i + 1) * count_closed]
        lost = sum(s is None for s in sets)
        got = [s for s in sets if s is not None]
        if not got:
            continue
        gps = [s["gps"] for s in got]
        ekf = [s["ekf"] for s in got]
        for name, trials, fn in (
                ("thesis_two_view", gps, lambda t: run_thesis(t)),
                ("two_view", gps, lambda t: run_locate(t, [0, 1], False, False)),
                ("joint_pose", ekf, lambda t: run_locate(t, [0, 1], True, False)),
                ("known_size", ekf, lambda t: run_locate(t, [0, 1], True, True))):
            outs = [_safe(fn, t) for t in trials]
            sized = name == "known_size"
            b_en = np.mean([bound_en(t, [0, 1], sized) for t in trials], axis=0)
            row = {"scenario": f"closed_{d:g}m", "mode": "closed_loop", "level": "pipeline",
                   "method": name, "sensors": "thesis", "distance_m": d,
                   "baseline_m": round(closed_baseline_m(d), 3), "views": 2}
            row.update(score(outs, trials, b_en))
            row["trials"] = count_closed
            row["not_detected"] = lost
            row["thesis_range_error_pct"] = THESIS_CLOSED.get(d, math.nan)
            rows.append(row)
    for c_i, (d, b) in enumerate(open_cases):
        trials_o = open_all[c_i * count_open:(c_i + 1) * count_open]
        lost = sum(t is None for t in trials_o)
        got_o = [t for t in trials_o if t is not None]
        if not got_o:
            continue
        for name, fn in (("thesis_two_view", run_thesis),
                         ("two_view", lambda t: run_locate(t, [0, 1], False, False)),
                         ("joint_pose", lambda t: run_locate(t, [0, 1], True, False)),
                         ("known_size", lambda t: run_locate(t, [0, 1], True, True))):
            outs = [_safe(fn, t) for t in got_o]
            sized = name == "known_size"
            b_en = np.mean([bound_en(t, [0, 1], sized) for t in got_o], axis=0)
            row = {"scenario": f"open_{d:g}m_b{b:g}m", "mode": "open_loop", "level": "pipeline",
                   "method": name, "sensors": "encoders_slip_high", "distance_m": d,
                   "baseline_m": b, "views": 2}
            row.update(score(outs, got_o, b_en))
            row["trials"] = count_open
            row["not_detected"] = lost
            row["thesis_range_error_pct"] = THESIS_OPEN[d][b]
            rows.append(row)
    return rows


# ------------------------------------------------------------------------------------
# Pipeline level on the mission daemon's path (robot.mission.Mission, `avloc run --sim`)
# ------------------------------------------------------------------------------------

@functools.cache
def _default_settings():
    """The shipped mission settings (`avloc run`'s defaults), parsed once a process: the
    YAML files are the same for every mission (their parse was ~10 % of a mission)."""
    from tools.run import load_settings

    return load_settings()


def _mission_job(job: tuple[float, int]) -> dict[str, Any]:
    """One `avloc run --sim` mission (closed loop, default sensors = the thesis's: OmniSTAR
    GPS, 0.25 deg compass) with the target `d` m north of the start, facing it; the
    daemon's own search, planner, settling, detector, estimator and stopping rule."""
    from pathlib import Path

    from robot.mission import DiscardSink, Mission
    from robot.mission_report import build_result
    from robot.mission_sim import build_sim
    from tools.run import with_overrides

    d, seed = job
    settings = with_overrides(_default_settings(), [
        f"sim.seed={seed}", "mission.mode=closed_loop", "mission.simulation.target_east_m=0.0",
        f"mission.simulation.target_north_m={d}", f"mission.simulation.target_center_up_m="
        f"{TARGET_UP_M}", "mission.report.plot=false", "mission.report.annotate=false"])
    rig = build_sim(settings)
    start = rig.truth_pose_utm()
    outcome = Mission(settings, rig.robot, rig.camera, rig.pacer, sink=DiscardSink(),
                      truth=rig.truth_pose_utm, truth_target=rig.target_utm).run()
    res = build_result(outcome, Path("-"), rig.target_utm)
    out: dict[str, Any] = {"status": outcome.status, "views": res.get("views", 0),
                           "path_m": res.get("path_m", math.nan), "start": start[:2],
                           "truth": rig.target_utm}
    if "easting" in res:
        out.update({"point": (res["easting"], res["northing"], res["up"]),
                    "covariance_enu": np.asarray(res["covariance_enu"]).tolist(),
                    "crlb_enu": (np.asarray(res["crlb_enu"]).tolist()
                                 if res.get("crlb_enu") is not None else None),
                    "inside": bool(res.get("inside_ellipse_95"))})
    return out


def mission_rows(distances: Sequence[float], count: int, seed: int,
                 workers: Any = 2) -> list[dict[str, Any]]:
    """`mission_daemon` rows: range error of the located target seen from the start (the
    true start position; the mission's views and baselines are its own), coverage of the
    ellipse it reports, NEES, RMSE over the CRLB it reports."""
    jobs = [(d, trial_seed(seed + 9000, d_i, k, len(distances)))
            for d_i, d in enumerate(distances) for k in range(count)]
    results = _map(_mission_job, jobs, workers)
    rows = []
    for d_i, d in enumerate(distances):
        got = results[d_i * count:(d_i + 1) * count]
        ok = [r for r in got if "point" in r]
        pct, err_m, horiz, inside, nees, bounds, views, paths = [], [], [], [], [], [], [], []
        for r in ok:
            start = np.asarray(r["start"], dtype=float)
            truth = np.asarray(r["truth"][:2], dtype=float)
            point = np.asarray(r["point"][:2], dtype=float)
            true_r = float(np.linalg.norm(truth - start))
            e = abs(float(np.linalg.norm(point - start)) - true_r)
            pct.append(100.0 * e / true_r)
            err_m.append(e)
            dd = point - truth
            horiz.append(float(np.hypot(*dd)))
            cov = np.asarray(r["covariance_enu"])[:2, :2]
            nees.append(float(dd @ np.linalg.solve(cov, dd)))
            inside.append(r["inside"])
            if r["crlb_enu"] is not None:
                bounds.append(float(np.trace(np.asarray(r["crlb_enu"])[:2, :2])))
            views.append(r["views"])
            paths.append(r["path_m"])
        n = len(ok)
        rmse = math.sqrt(float(np.mean(np.square(horiz)))) if n else math.nan
        row = {"scenario": f"closed_{d:g}m", "mode": "closed_loop", "level": "pipeline",
               "method": "mission_daemon", "sensors": "thesis", "distance_m": d,
               "baseline_m": round(float(np.median(paths)), 2) if n else math.nan,
               "views": round(float(np.mean(views)), 2) if n else math.nan,
               "trials": count, "valid": n,
               "median_range_error_pct": float(np.median(pct)) if n else math.nan,
               "p95_range_error_pct": float(np.percentile(pct, 95)) if n else math.nan,
               "median_range_error_m": float(np.median(err_m)) if n else math.nan,
               "p95_range_error_m": float(np.percentile(err_m, 95)) if n else math.nan,
               "median_horizontal_error_m": float(np.median(horiz)) if n else math.nan,
               "coverage_95": float(np.mean(inside)) if n else math.nan,
               "coverage_ci95": _wilson(float(np.mean(inside)), n) if n else None,
               "nees_mean": float(np.mean(nees)) if n else math.nan,
               "rmse_over_crlb": rmse / math.sqrt(float(np.mean(bounds))) if bounds
               else math.nan,
               "not_located": count - n,
               "statuses": sorted({r["status"] for r in got}),
               "thesis_range_error_pct": THESIS_CLOSED.get(d, math.nan)}
        rows.append(row)
    return rows


# ------------------------------------------------------------------------------------
# The benchmark
# ------------------------------------------------------------------------------------

# coverage_ci95: the Wilson 95 % interval of the coverage over the trials it was scored on.
COLUMNS = ("level", "mode", "scenario", "sensors", "method", "views", "baseline_m", "trials",
           "valid", "median_range_error_pct", "p95_range_error_pct", "median_range_error_m",
           "p95_range_error_m", "median_horizontal_error_m", "coverage_95", "coverage_ci95",
           "nees_mean", "rmse_over_crlb", "thesis_range_error_pct")


def run_bench(quick: bool = False, seed: int = 0, pipeline_trials: int | None = None,
              mission_trials: int | None = None, nbv_trials: int | None = None
              ) -> dict[str, Any]:
    """The whole benchmark. `pipeline_trials` / `mission_trials` / `nbv_trials`:
    closed-loop missions a distance for the pipeline rows / the `mission_daemon` rows /
    trials a distance for the `next_best_view` rows instead of the budgeted defaults (a
    longer run, to resolve each row's coverage)."""
    t0 = time.perf_counter()
    distances = tuple(THESIS_CLOSED)
    if quick:
        geo_count, pipe_closed, pipe_open, nbv_count, mission_count = 30, 2, 2, 8, 1
        preset_count = geo_count
        geo_distances, pipe_distances = (8.4, 20.07), (20.07,)
        nbv_distances: tuple[float, ...] = (20.07,)
        open_cases: list[tuple[float, float]] = [(17.67, 5.0)]
        presets: tuple[Sensors, ...] = (THESIS,)
    else:
        # Sized to the 5-minute budget on two cores. Geometry rows: 400 trials, a Wilson
        # 95 % interval of about +-2.2 points at 95 % (150 could not tell 93 % from 97 %:
        # the presets' rows at 150 read 90.0-92.7 % at 1 px and 0.5 deg where 1050 trials
        # on the same seeds read 93.8-95.0 %), for the thesis's sensors and the other
        # presets alike (CPU ~44 ms a trial for the six methods, ~26 ms for the presets'
        # three). Pipeline rows: 54 closed-loop missions a distance (36 before each
        # worker ran on one thread), 270 pooled; a row's Wilson interval at 95 % is still
        # ~+-6 points, so per-row coverage takes a longer run (--pipeline-trials 300:
        # ~+-2.5). The daemon's missions: 24 a distance, 120 pooled (--mission-trials).
        # Next-best view: 100 trials a distance (~87 ms CPU each; a row's interval
        # ~+-4.3 points: --nbv-trials 400 to judge a row, ~+-2.2). Sized on the idle
        # default run of 2026-12-20 (4 min 1 s: geometry 88 s with 40 next-best-view
        # trials a distance, pipeline 103 s, missions 45 s for 20 a distance) plus ~17 s
        # for the 300 more next-best-view trials; missions 0.80x CPU since (add9489:
        # 24 a distance ~41 s), a closed-loop pipeline trial ~0.93x (same numbers).
        geo_count, pipe_closed, pipe_open, nbv_count, mission_count = 400, 54, 6, 100, 24
        preset_count = 400
        geo_distances, pipe_distances = distances, distances
        nbv_distances = distances
        open_cases = [(d, b) for d, cases in THESIS_OPEN.items() for b in cases]
        presets = PRESETS

    if pipeline_trials is not None:
        pipe_closed = pipeline_trials
    if mission_trials is not None:
        mission_count = mission_trials
    if nbv_trials is not None:
        nbv_count = nbv_trials

    def methods_for(s: Sensors) -> Sequence[str]:
        if s is THESIS:
            return tuple(GEOMETRY_METHODS)
        return ("two_view", "joint_pose", "fused")

    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=2, initializer=one_thread_each) as pool:
        times: dict[str, float] = {}
        mark = time.perf_counter()
        rows = geometry_rows(geo_distances, (THESIS,), methods_for, geo_count, seed, workers=pool)
        if len(presets) > 1:
            rows += geometry_rows((20.07,), presets[1:], methods_for, preset_count, seed + 50,
                                  workers=pool)
        # Next-best view from the same trials' views 1-2 as the thesis-sensor rows (same seeds).
        nbv_seed = seed + geo_distances.index(nbv_distances[0]) if quick else seed
        nbv, nbv_table = next_best_view_rows(nbv_distances, THESIS, nbv_count, nbv_seed,
                                             workers=pool)
        rows += nbv
        times["geometry_s"] = time.perf_counter() - mark
        t_geo = times["geometry_s"]
        mark = time.perf_counter()
        rows += pipeline_rows(pipe_distances, open_cases, pipe_closed, pipe_open, seed,
                              workers=pool)
        times["pipeline_s"] = time.perf_counter() - mark
        mark = time.perf_counter()
        rows += mission_rows(pipe_distances, mission_count, seed, workers=pool)
        times["mission_s"] = time.perf_counter() - mark
    return {"bench": "accuracy", "quick": quick, "seed": seed, "rows": rows,
            "summary": summarise(rows), "next_best_view": nbv_table,
            "wall_time_s": time.perf_counter() - t0, "geometry_time_s": t_geo,
            "stage_times_s": times,
            "setup": {"camera_fx_px": CAMERA.fx, "image": [CAMERA.width, CAMERA.height],
                      "mast_m": MOUNT.up_m, "target_up_m": TARGET_UP_M,
                      "fov_margin_deg": FOV_MARGIN_DEG,
                      "closed_baselines_m": {str(d): closed_baseline_m(d) for d in distances}}}


def _wilson(p: float, n: int, z: float = 1.959964) -> list[float]:
    """The Wilson 95 % interval of a proportion p observed over n trials."""
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [round(centre - half, 4), round(centre + half, 4)]


def summarise(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The issue's targets as measured (one line per method and level)."""
    out = []
    keys = sorted({(r["level"], r["method"]) for r in rows if r["mode"] == "closed_loop"
                   and r["sensors"] == "thesis"})
    for level, method in keys:
        sel = [r for r in rows if r["level"] == level and r["method"] == method
               and r["mode"] == "closed_loop" and r["sensors"] == "thesis"]
        mean_median = float(np.mean([r["median_range_error_pct"] for r in sel]))
        covs = [r["coverage_95"] for r in sel]
        valid = [r["valid"] for r in sel]
        ratios = [r["rmse_over_crlb"] for r in sel]
        open_sel = [r for r in rows if r["level"] == level and r["method"] == method
                    and r["mode"] == "open_loop"]
        out.append({
            "level": level, "method": method, "closed_distances": len(sel),
            "mean_median_range_error_pct": mean_median,
            "improvement_over_thesis_8.1pct": 8.07 / mean_median if mean_median else math.nan,
            "coverage_min": float(np.min(covs)), "coverage_max": float(np.max(covs)),
            "coverage_pooled": float(np.average(covs, weights=valid)) if sum(valid) else
            math.nan, "trials_pooled": int(sum(valid)),
            "coverage_pooled_ci95": _wilson(float(np.average(covs, weights=valid)),
                                            int(sum(valid))) if sum(valid) else None,
            "rows_coverage_in_93_97": int(sum(0.93 <= c <= 0.97 for c in covs)),
            "rmse_over_crlb_max": float(np.max(ratios)),
            "open_loop_worst_ratio_to_table_6_1": float(np.min(
                [r["thesis_range_error_pct"] / r["median_range_error_pct"] for r in open_sel]))
            if open_sel else math.nan,
        })
    return out


def plot(rows: Sequence[dict[str, Any]], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, level in zip(axes, ("geometry", "pipeline"), strict=True):
        methods = sorted({r["method"] for r in rows if r["level"] == level})
        for method in methods:
            sel = sorted((r for r in rows if r["level"] == level and r["method"] == method
                          and r["mode"] == "closed_loop" and r["sensors"] == "thesis"),
                         key=lambda r: r["distance_m"])
            if sel:
                ax.plot([r["distance_m"] for r in sel],
                        [r["median_range_error_pct"] for r in sel], "o-", label=method)
            osel = sorted((r for r in rows if r["level"] == level and r["method"] == method
                           and r["mode"] == "open_loop"), key=lambda r: r["distance_m"])
            if osel:
                ax.plot([r["distance_m"] for r in osel],
                        [r["median_range_error_pct"] for r in osel], "x", alpha=0.6,
                        label=f"{method} (open loop)")
        ax.plot(list(THESIS_CLOSED), list(THESIS_CLOSED.values()), "ks--", ms=8,
                label="thesis Table 6.2")
        od = [(d, e) for d, cases in THESIS_OPEN.items() for e in cases.values()]
        ax.plot([d for d, _ in od], [e for _, e in od], "k^", ms=8, label="thesis Table 6.1")
        ax.set_yscale("log")
        ax.set_xlabel("target distance (m)")
        ax.set_ylabel("median range error (%)")
        ax.set_title(f"{level} level")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render(payload: dict[str, Any]) -> str:
    rows = payload["rows"]
    text = format_table(rows, COLUMNS, title="Range error vs the thesis (Tables 6.1-6.2) and "
                                             "the Cramér–Rao bound")
    text += "\n" + format_table(payload["summary"], title="Targets (closed loop: thesis "
                                                          "sensors; open loop vs Table 6.1)")
    text += ("\nThesis Table 6.3/6.4 (propagated range 1-sigma, GPS 0.5 m, compass 0.25 deg; "
             "doubled): 1.7-2.5 m / 3.4-5.0 m; compare the `two_view` rows' "
             "p95_range_error_m / 1.96.\n")
    if payload.get("next_best_view"):
        text += "\n" + format_table(payload["next_best_view"], title=(
            f"Next-best view (geometry, thesis sensors, bearings only): after k views, until "
            f"the 95 % semi-major axis <= {NBV_TOLERANCE_M} m, {NBV_MAX_VIEWS} views or "
            f"{NBV_PATH_BUDGET_M:g} m of path"))
    stages = payload.get("stage_times_s", {})
    text += (f"\nTrials per row: the `trials` column (geometry rows drawn from the sensor "
             f"models, pipeline rows full simulated missions, `mission_daemon` rows whole "
             f"`avloc run --sim` missions; `valid` = trials the method solved). Wall time "
             f"{payload['wall_time_s']:.1f} s (geometry {payload['geometry_time_s']:.1f} s"
             + "".join(f", {k[:-2]} {v:.1f} s" for k, v in stages.items()
                       if k != "geometry_s") + ").\n")
    return text


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the JSON rows instead")
    parser.add_argument("--quick", action="store_true", help="a small run (under 30 s)")
    parser.add_argument("--out", metavar="DIR", default=None, type=options.out_dir,
                        help="where to write accuracy.md/.json/.png (default bench_results/)")
    parser.add_argument("--seed", type=options.seed, default=0)
    parser.add_argument("--pipeline-trials", metavar="N", type=options.count(min=1, max=1000),
                        default=None, help="closed-loop missions a distance for the pipeline "
                        "rows (default: what fits the 5-minute budget)")
    parser.add_argument("--mission-trials", metavar="N", type=options.count(min=1, max=1000),
                        default=None, help="`avloc run --sim` missions a distance for the "
                        "mission_daemon rows (default: what fits the budget)")
    parser.add_argument("--nbv-trials", metavar="N", type=options.count(min=1, max=5000),
                        default=None, help="trials a distance for the next_best_view rows "
                        "(default: what fits the budget)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tools import jsonout
    from tools.benchio import DEFAULT_DIR, write_report

    if args.seed < 0:
        raise InputError(f"--seed: must be >= 0 (got {args.seed})")
    out_dir = Path(args.out) if args.out is not None else DEFAULT_DIR
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out: {out_dir} is not a directory")
    out_dir.mkdir(parents=True, exist_ok=True)
    payload = run_bench(quick=args.quick, seed=args.seed, pipeline_trials=args.pipeline_trials,
                        mission_trials=args.mission_trials, nbv_trials=args.nbv_trials)
    plot(payload["rows"], out_dir / "accuracy.png")
    text = render(payload)
    if args.json:
        # The issue asks for a list of rows on stdout; the files keep the whole payload.
        write_report("accuracy", text, payload, out_dir)
        print(jsonout.dumps(payload["rows"], indent=1))  # strict: a NaN NEES is null
        return 0
    publish("accuracy", text, payload, out_dir, False)
    return 0
