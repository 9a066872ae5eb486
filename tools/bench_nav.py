"""`avloc bench nav`: navigation accuracy, EKF consistency and EKF cost on the simulated robot.

Every number comes from closed-loop runs of the real code: robot.sim.SimulatedRobot makes
the encoder counts, GPS fixes and compass readings; nav.sources (encoders, gps_compass,
ekf) turns them into poses; nav.control.WaypointController drives on those poses at
50 Hz. Metrics per route x source x slip level (all against the simulator's truth):

- finished: the controller reached every waypoint (by its own estimate) in time;
- arrival_error_m: truth-to-waypoint distance at each arrival (mean; `_max` the worst);
- cross_track_rms_m: truth distance from the planned leg (previous waypoint -> next);
- final_error_m: navigation estimate vs truth at the end of the run;
- heading_overshoot_deg: after the turn at a waypoint, the largest swing of the heading
  past the desired heading as the controller sees it (its estimate; the thesis's figs. 3.9
  and 3.14), median-filtered over 5 ticks so a single compass spike does not count, while
  more than two arrival radii from the waypoint; true_heading_overshoot_deg: the same for
  the true heading against the true bearing (it includes the navigation error);
- time_to_finish_s.

EKF consistency: average NEES of position (2 dof) and heading (1 dof) over Monte Carlo
runs, sampled at every GPS epoch, with the 95 % chi-square band of an N-run average.
Cost: median microseconds of NavFilter.predict_to (one 20 ms step) and of each update,
and the resulting fraction of one core at 50 Hz.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.stats import chi2

from nav.control import (
    ControllerConfig,
    ManoeuvreConfig,
    Mode,
    OpenLoopManoeuvre,
    WaypointController,
    heading_error_deg,
    heading_to_waypoint_deg,
)
from nav.ekf import NavFilter
from nav.frames import wrap_angle_rad
from nav.geodesy import LocalEnuFrame
from nav.nav_config import EkfConfig, GpsNoiseConfig, NavConfig, OdometryConfig
from nav.odometry import EncoderOdometry
from nav.samples import WheelCommand
from nav.sources import make_source
from robot.sim import SimulatedRobot
from robot.sim_config import SimConfig
from tools import options
from tools.benchio import DEFAULT_DIR, format_table, publish

CONTROL_DT_S = 0.02  # 50 Hz, the thesis's filter rate
SOURCES = ("encoders", "gps_compass", "ekf")
SLIPS = ("none", "low", "high")

# The thesis's square: 6 m legs, 1 m arrival radius (sec. 3.5, fig. 3.8), from (0, 0)
# facing north; the last leg back to the start is where its robot turned the long way.
SQUARE = ((0.0, 6.0), (6.0, 6.0), (6.0, 0.0), (0.0, 0.0))
# A long GPS route: a hexagon of ~350 m with legs of 58-60 m (sec. 3.6, fig. 3.13).
LONG = ((0.0, 60.0), (50.0, 90.0), (100.0, 60.0), (100.0, 0.0), (50.0, -30.0), (0.0, 0.0))
ROUTES = {"square_6m": SQUARE, "long_350m": LONG}


def _route_length_m(route: Sequence[tuple[float, float]]) -> float:
    points = [(0.0, 0.0), *route]
    return sum(math.dist(a, b) for a, b in zip(points, points[1:], strict=False))


def nav_config_for(sim: SimulatedRobot, source: str) -> NavConfig:
    """The navigation config a user would write for this robot: its nominal geometry and
    the site's declination (the simulated truth has slip the config does not know)."""
    g = sim.config.robot
    odometry = OdometryConfig(wheel_diameter_m=g.wheel_diameter_m,
                              counts_per_rev=float(g.counts_per_rev), gear_ratio=g.gear_ratio,
                              track_width_m=g.track_width_m, counter_bits=g.counter_bits)
    # A user who knows the receiver is white (the "ideal" rows) says so: bias share 0.
    gps = GpsNoiseConfig(bias_variance_fraction=sim.config.gps.bias_variance_fraction,
                         bias_tau_s=sim.config.gps.bias_tau_s)
    ekf = EkfConfig(declination_deg=sim.config.compass.declination_deg,
                    sigma_compass_deg=sim.config.compass.sigma_deg, gps=gps)
    return NavConfig(source=source, odometry=odometry, ekf=ekf)


@dataclass
class RunTrace:
    """What one closed-loop run recorded (truth, estimate, controller) at 50 Hz."""

    t_s: list[float] = field(default_factory=list)
    truth: list[tuple[float, float, float]] = field(default_factory=list)
    estimate: list[tuple[float, float, float]] = field(default_factory=list)
    covariance: list[np.ndarray] = field(default_factory=list)
    leg: list[int] = field(default_factory=list)
    heading_error_deg: list[float] = field(default_factory=list)  # controller's view
    distance_m: list[float] = field(default_factory=list)  # estimate to the waypoint
    true_heading_error_deg: list[float] = field(default_factory=list)
    true_distance_m: list[float] = field(default_factory=list)
    gps_epoch: list[bool] = field(default_factory=list)
    arrivals: list[tuple[int, float, float]] = field(default_factory=list)  # i, t, truth dist
    finished: bool = False
    stats: dict = field(default_factory=dict)


def run_route(route: Sequence[tuple[float, float]], source: str, slip: str, seed: int,
              sim_config: SimConfig | None = None,
              controller: ControllerConfig | None = None,
              t_max_s: float | None = None) -> RunTrace:
    """Drive `route` closed loop on navigation `source` in the simulator; record a trace."""
    base = sim_config or SimConfig()
    sim = SimulatedRobot(base.with_changes(terrain={"slip": slip}), seed=seed)
    frame = LocalEnuFrame(sim.zone, *sim.origin_en)
    start = sim.truth_pose()
    # Dead reckoning needs the start pose (the thesis's "known starting position"); the
    # GPS-based sources find it themselves.
    initial = start if source == "encoders" else None
    nav = make_source(nav_config_for(sim, source), frame, initial)
    ctrl = WaypointController(controller or ControllerConfig(), route,
                              start_en=(start.x_m, start.y_m))
    t_max = t_max_s if t_max_s is not None else 60.0 + _route_length_m(route) / 0.25
    trace = RunTrace()
    while sim.now_s() < t_max:
        samples = [*sim.read_encoders(), *sim.read_compass(), *sim.read_gps()]
        gps_now = False
        for sample in sorted(samples, key=lambda s: s.t_s):
            nav.add(sample)
            gps_now = gps_now or hasattr(sample, "lat_deg")
        now = sim.now_s()
        pose = nav.pose(now)
        if pose is None:
            sim.stop()
        else:
            out = ctrl.update(pose, now)
            sim.command(out.command)
            if out.arrival is not None:
                wx, wy = route[out.arrival.index]
                truth = sim.truth
                trace.arrivals.append((out.arrival.index, now,
                                       math.hypot(truth.x_m - wx, truth.y_m - wy)))
            truth = sim.truth
            trace.t_s.append(now)
            trace.truth.append((truth.x_m, truth.y_m, truth.yaw_rad))
            trace.estimate.append((pose.x_m, pose.y_m, pose.yaw_rad))
            trace.covariance.append(np.asarray(pose.covariance))
            trace.leg.append(out.waypoint_index)
            trace.heading_error_deg.append(out.heading_error_deg)
            trace.distance_m.append(out.distance_m)
            if out.waypoint_index < len(route):
                wx, wy = route[out.waypoint_index]
                trace.true_heading_error_deg.append(heading_error_deg(
                    heading_to_waypoint_deg(truth.x_m, truth.y_m, wx, wy), truth.heading_deg))
                trace.true_distance_m.append(math.hypot(wx - truth.x_m, wy - truth.y_m))
            else:
                trace.true_heading_error_deg.append(math.nan)
                trace.true_distance_m.append(math.nan)
            trace.gps_epoch.append(gps_now)
            if out.mode is Mode.FINISHED:
                trace.finished = True
                break
        sim.step(CONTROL_DT_S)
    trace.stats = nav.stats
    return trace


def _cross_track_m(px: float, py: float, a: tuple[float, float], b: tuple[float, float]) -> float:
    """Distance from p to the segment a-b."""
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    length2 = dx * dx + dy * dy
    s = 0.0 if length2 == 0.0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / length2))
    return math.hypot(px - (ax + s * dx), py - (ay + s * dy))


def _overshoot_deg(errors_deg: Sequence[float], distances_m: Sequence[float],
                   legs: Sequence[int], n_legs: int, radius_m: float,
                   median_of: int = 1) -> float:
    """Largest heading swing past the desired heading after the turn onto each leg."""
    worst = 0.0
    for leg in range(n_legs):
        errors = [e for e, i, d in zip(errors_deg, legs, distances_m, strict=True)
                  if i == leg and math.isfinite(e) and d > 2.0 * radius_m]
        if median_of > 1 and len(errors) >= median_of:
            half = median_of // 2
            errors = [float(np.median(errors[max(0, k - half):k + half + 1]))
                      for k in range(len(errors))]
        if len(errors) < 2 or abs(errors[0]) < 10.0:
            continue  # no turn to overshoot
        sign = math.copysign(1.0, errors[0])
        crossed = False
        for e in errors:
            crossed = crossed or sign * e <= 0.0
            if crossed:
                worst = max(worst, -sign * e)
    return worst


def summarise(route_name: str, route: Sequence[tuple[float, float]], source: str, slip: str,
              trace: RunTrace, radius_m: float) -> dict:
    """One table row from a trace."""
    start = (trace.truth[0][0], trace.truth[0][1]) if trace.truth else (0.0, 0.0)
    legs = [start, *route]
    xt = [_cross_track_m(tx, ty, legs[min(i, len(route) - 1)], legs[min(i, len(route) - 1) + 1])
          for (tx, ty, _), i in zip(trace.truth, trace.leg, strict=True)]
    final_est, final_truth = trace.estimate[-1], trace.truth[-1]
    nav_err = [math.hypot(e[0] - t[0], e[1] - t[1])
               for e, t in zip(trace.estimate, trace.truth, strict=True)]
    arrival = [d for _, _, d in trace.arrivals]
    gps_stats = trace.stats.get("gps", {})
    compass_stats = trace.stats.get("compass", {})
    return {
        "route": route_name,
        "source": source,
        "slip": slip,
        "finished": trace.finished,
        "waypoints_reached": len(trace.arrivals),
        "arrival_error_m": float(np.mean(arrival)) if arrival else math.nan,
        "arrival_error_max_m": float(np.max(arrival)) if arrival else math.nan,
        "cross_track_rms_m": float(math.sqrt(np.mean(np.square(xt)))),
        "final_error_m": math.hypot(final_est[0] - final_truth[0],
                                    final_est[1] - final_truth[1]),
        "final_heading_error_deg": abs(math.degrees(float(
            wrap_angle_rad(final_est[2] - final_truth[2])))),
        "nav_error_rms_m": float(math.sqrt(np.mean(np.square(nav_err)))),
        "heading_overshoot_deg": _overshoot_deg(trace.heading_error_deg, trace.distance_m,
                                                trace.leg, len(route), radius_m, median_of=5),
        "true_heading_overshoot_deg": _overshoot_deg(
            trace.true_heading_error_deg, trace.true_distance_m, trace.leg, len(route),
            radius_m),
        "time_to_finish_s": trace.t_s[-1] if trace.finished else math.nan,
        "gps_rejected": int(gps_stats.get("gate", 0)),
        "compass_rejected": int(compass_stats.get("gate", 0)),
    }


def nees_band95(runs: int, dof: int) -> list[float]:
    """The 95 % band of a mean NEES over `runs` independent runs of `dof` each."""
    return [float(chi2.ppf(0.025, runs * dof) / runs), float(chi2.ppf(0.975, runs * dof) / runs)]


def nees(traces: Sequence[RunTrace], warmup_s: float = 2.0) -> dict:
    """Average NEES of position and heading over runs, at the GPS epochs after warm-up."""
    per_epoch_pos: list[list[float]] = []
    per_epoch_head: list[list[float]] = []
    for trace in traces:
        pos, head = [], []
        for t, truth, est, cov, gps in zip(trace.t_s, trace.truth, trace.estimate,
                                           trace.covariance, trace.gps_epoch, strict=True):
            if not gps or t < warmup_s:
                continue
            e = np.array([est[0] - truth[0], est[1] - truth[1]])
            pos.append(float(e @ np.linalg.solve(cov[:2, :2], e)))
            de = float(wrap_angle_rad(est[2] - truth[2]))
            head.append(de * de / float(cov[2, 2]))
        per_epoch_pos.append(pos)
        per_epoch_head.append(head)
    n_epochs = min(len(p) for p in per_epoch_pos)
    n_runs = len(traces)
    pos = np.array([p[:n_epochs] for p in per_epoch_pos]).mean(axis=0)
    head = np.array([h[:n_epochs] for h in per_epoch_head]).mean(axis=0)

    pos_band, head_band = nees_band95(n_runs, 2), nees_band95(n_runs, 1)
    return {
        "nees_runs": n_runs,
        "nees_epochs": int(n_epochs),
        "nees_position_mean": float(pos.mean()),
        "nees_position_band95": pos_band,
        "nees_position_in_band_fraction": float(np.mean((pos >= pos_band[0])
                                                        & (pos <= pos_band[1]))),
        "nees_heading_mean": float(head.mean()),
        "nees_heading_band95": head_band,
        "nees_heading_in_band_fraction": float(np.mean((head >= head_band[0])
                                                       & (head <= head_band[1]))),
    }


def ekf_cost(n_steps: int, seed: int = 0) -> dict:
    """Median microseconds of each EKF operation on a recorded drive, and the CPU share."""
    sim = SimulatedRobot(SimConfig().with_changes(compass={"rate_hz": 50.0}), seed=seed)
    cfg = nav_config_for(sim, "ekf")
    frame = LocalEnuFrame(sim.zone, *sim.origin_en)
    odo = EncoderOdometry(cfg.odometry.params())
    filt = NavFilter(cfg.ekf, None, frame.convergence_deg)
    ctrl = WaypointController(ControllerConfig(), SQUARE * 100)
    times: dict[str, list[float]] = {"predict": [], "compass": [], "odometry": [], "gps": []}
    clock = time.perf_counter_ns
    gps_local = []
    for _ in range(n_steps):
        sim.step(CONTROL_DT_S)
        now = sim.now_s()
        t0 = clock()
        filt.predict_to(now)  # one 20 ms step; the samples below are then pure updates
        times["predict"].append(clock() - t0)
        gps_local.clear()
        for fix in sim.read_gps():
            gps_local.append((fix.t_s, *frame.to_local(fix.lat_deg, fix.lon_deg),
                              fix.sigma_e_m, fix.sigma_n_m))
        for reading in sim.read_encoders():
            step = odo.update(reading)
            if step is not None:
                t0 = clock()
                filt.update_odometry(step)
                times["odometry"].append(clock() - t0)
        for reading in sim.read_compass():
            t0 = clock()
            filt.update_compass(reading)
            times["compass"].append(clock() - t0)
        for t, e, n, se, sn in gps_local:
            t0 = clock()
            filt.update_gps(e, n, t, se, sn)
            times["gps"].append(clock() - t0)
        out = ctrl.update(filt.pose(), now)
        sim.command(out.command)
    med = {k: statistics.median(v) / 1e3 for k, v in times.items() if v}
    updates = times["compass"] + times["odometry"] + times["gps"]
    rate_enc = sim.config.encoders.rate_hz
    per_second_us = {
        # 50 Hz predict + 50 Hz odometry + compass at 20 Hz (default) or 50 Hz + GPS at 2 Hz
        "compass_20hz": 50 * med["predict"] + rate_enc * med["odometry"]
        + 20 * med["compass"] + 2 * med["gps"],
        "compass_50hz": 50 * med["predict"] + rate_enc * med["odometry"]
        + 50 * med["compass"] + 2 * med["gps"],
    }
    return {
        "ekf_predict_us": med["predict"],
        "ekf_update_us": statistics.median(updates) / 1e3,
        "ekf_update_compass_us": med["compass"],
        "ekf_update_odometry_us": med["odometry"],
        "ekf_update_gps_us": med.get("gps", math.nan),
        "ekf_timed_calls": {k: len(v) for k, v in times.items()},
        "ekf_cpu_fraction_50hz": per_second_us["compass_20hz"] / 1e6,
        "ekf_cpu_fraction_50hz_compass_50hz": per_second_us["compass_50hz"] / 1e6,
    }


def sim_cost(sim_seconds: float, seed: int = 0) -> dict:
    """How much faster than real time the simulator runs (50 Hz steps, all sensors)."""
    sim = SimulatedRobot(SimConfig().with_changes(terrain={"slip": "high"}), seed=seed)
    sim.command(WheelCommand(0.6, 0.4))
    per_step = []
    clock = time.perf_counter_ns
    while sim.now_s() < sim_seconds:
        t0 = clock()
        sim.step(CONTROL_DT_S)
        sim.read_encoders()
        sim.read_compass()
        sim.read_gps()
        per_step.append(clock() - t0)
    step_us = statistics.median(per_step) / 1e3
    return {"sim_step_us": step_us,
            "sim_realtime_factor": CONTROL_DT_S * 1e6 / step_us}


COLUMNS = ("route", "source", "slip", "finished", "waypoints_reached", "arrival_error_m",
           "arrival_error_max_m", "cross_track_rms_m", "final_error_m", "nav_error_rms_m",
           "heading_overshoot_deg", "true_heading_overshoot_deg", "time_to_finish_s",
           "gps_rejected", "compass_rejected")


def run_bench(quick: bool = False, seed: int = 1, nees_runs: int | None = None) -> dict:
    """The whole benchmark as one JSON-able payload."""
    t_start = time.perf_counter()
    radius = ControllerConfig().arrival_radius_m
    routes = {"square_6m": SQUARE} if quick else ROUTES
    slips = ("low",) if quick else SLIPS
    rows = []
    for route_name, route in routes.items():
        for slip in slips:
            for source in SOURCES:
                trace = run_route(route, source, slip, seed)
                rows.append(summarise(route_name, route, source, slip, trace, radius))
    manoeuvres = [run_manoeuvre(slip, distance, seed)
                  for slip in slips for distance in ((5.0,) if quick else (2.0, 5.0, 10.0))]
    n_mc = nees_runs if nees_runs is not None else (3 if quick else 25)
    # Monte Carlo for NEES: the EKF on the square (a full circuit each), low slip.
    mc = [run_route(SQUARE, "ekf", "low", seed=1000 + k) for k in range(n_mc)]
    # The same with ideal sensors (white GPS, no compass spikes, no slip): what is left of
    # the inconsistency then is the filter's own, not a mismatch with the sensor models.
    ideal_cfg = SimConfig().with_changes(gps={"bias_variance_fraction": 0.0},
                                         compass={"spike_rate_hz": 0.0})
    mc_ideal = [run_route(SQUARE, "ekf", "none", seed=2000 + k, sim_config=ideal_cfg)
                for k in range(max(2, n_mc // 2))]
    # Dead reckoning's honesty: the terrain's stated scale prior, and without one (0: the
    # encoders' scale taken as exact, the random-walk noise model alone).
    dr_runs = 3 if quick else 30
    dead_reckoning = [dead_reckoning_consistency(slip, distance, dr_runs, 3000, sigma)
                      for slip in (("low",) if quick else ("low", "high"))
                      for sigma in (TERRAIN_SCALE_SIGMA[slip], 0.0)
                      for distance in ((5.0,) if quick else (2.0, 5.0, 10.0))]
    payload: dict = {"rows": rows, "manoeuvre_rows": manoeuvres,
                     "dead_reckoning_rows": dead_reckoning}
    payload.update(ekf_cost(300 if quick else 3000, seed))
    payload.update(sim_cost(10.0 if quick else 120.0, seed))
    payload.update(nees(mc))
    payload["nees_setup"] = ("EKF closed loop on the 6 m square, slip low, seeds 1000..; "
                             "NEES at each GPS epoch after 2 s, averaged over runs")
    payload["nees_ideal_sensors"] = nees(mc_ideal)
    payload["config"] = {"quick": quick, "seed": seed, "control_hz": 1.0 / CONTROL_DT_S,
                         "routes": {k: [list(p) for p in v] for k, v in routes.items()},
                         "arrival_radius_m": radius}
    payload["wall_time_s"] = time.perf_counter() - t_start
    return payload


def run_manoeuvre(slip: str, distance_m: float, seed: int, turn_deg: float = 60.0,
                  sigma_scale: float | None = None) -> dict:
    """The thesis's open-loop move (sec. 6.1) on encoder dead reckoning: what the encoders
    say the baseline between the two views was, against the truth (cf. its Table 6.1), and
    the NEES of the dead-reckoned end pose. `sigma_scale`: the prior on the encoders'
    scale errors (ekf.sigma_odometry_scale; default: the config's)."""
    sim = SimulatedRobot(SimConfig().with_changes(terrain={"slip": slip}), seed=seed)
    start = sim.truth_pose()
    config = nav_config_for(sim, "encoders")
    if sigma_scale is not None:
        config = replace(config, ekf=replace(config.ekf, sigma_odometry_scale=sigma_scale))
    nav = make_source(config, LocalEnuFrame(sim.zone, *sim.origin_en), start)
    man = OpenLoopManoeuvre(ManoeuvreConfig(turn_deg=turn_deg, distance_m=distance_m))
    while not man.done and sim.now_s() < 120.0:
        for reading in sim.read_encoders():
            nav.add(reading)
        out = man.update(nav.pose(sim.now_s()), sim.now_s())
        sim.command(out.command)
        sim.step(CONTROL_DT_S)
    truth = sim.truth
    end = nav.pose(sim.now_s())
    error = np.array([end.x_m - truth.x_m, end.y_m - truth.y_m])
    cov = np.asarray(end.covariance)
    heading_error = float(wrap_angle_rad(end.yaw_rad - truth.yaw_rad))
    true_baseline = math.hypot(truth.x_m - start.x_m, truth.y_m - start.y_m)
    result = man.result
    encoder_baseline = result.baseline_m if result is not None else math.nan
    return {
        "slip": slip,
        "turn_deg": turn_deg,
        "distance_m": distance_m,
        "done": man.done,
        "encoder_baseline_m": encoder_baseline,
        "true_baseline_m": true_baseline,
        "baseline_error_pct": 100.0 * abs(encoder_baseline - true_baseline) / true_baseline,
        "encoder_heading_change_deg": result.heading_change_deg if result else math.nan,
        "true_heading_change_deg": heading_error_deg(truth.heading_deg, start.heading_deg),
        "second_view_position_error_m": math.hypot(result.end.x_m - truth.x_m,
                                                   result.end.y_m - truth.y_m)
        if result else math.nan,
        "nees_position": float(error @ np.linalg.solve(cov[:2, :2], error)),
        "nees_heading": heading_error ** 2 / float(cov[2, 2]),
    }


# The prior on the encoders' systematic scale errors (ekf.sigma_odometry_scale: mean slip,
# skid-steer scrub) that a user states for the terrain: mown grass (the default) and rough
# grass with holes and bumps, where the encoders over-read the travel by ~20 % (a
# calibration drive on the simulator's "high" terrain: 2.2 m over 10 m; the thesis's sec.
# 3.7 saw up to ~14 % on its grass).
TERRAIN_SCALE_SIGMA = {"none": EkfConfig().sigma_odometry_scale,
                       "low": EkfConfig().sigma_odometry_scale, "high": 0.2}


def dead_reckoning_consistency(slip: str, distance_m: float, runs: int, seed: int,
                               sigma_scale: float) -> dict:
    """NEES of the dead-reckoned pose at the end of the open-loop move (turn 90 deg, drive,
    turn back) over `runs` seeded runs, with the 95 % band of its mean."""
    rows = [run_manoeuvre(slip, distance_m, seed + k, turn_deg=90.0, sigma_scale=sigma_scale)
            for k in range(runs)]
    pos = np.array([r["nees_position"] for r in rows])
    head = np.array([r["nees_heading"] for r in rows])
    return {
        "slip": slip, "sigma_odometry_scale": sigma_scale, "distance_m": distance_m,
        "runs": runs,
        "nees_position_mean": float(pos.mean()),
        "position_band95": nees_band95(runs, 2),
        "position_inside_95": float(np.mean(pos <= chi2.ppf(0.95, 2))),
        "nees_heading_mean": float(head.mean()),
        "heading_inside_95": float(np.mean(head <= chi2.ppf(0.95, 1))),
    }


def render(payload: dict) -> str:
    text = format_table(payload["rows"], COLUMNS,
                        title="Closed-loop waypoint navigation on the simulated robot")
    text += "\n" + format_table(payload["manoeuvre_rows"],
                                title="Open-loop manoeuvre on encoders (thesis 6.1, Table 6.1)")
    cost = [{k: payload[k] for k in ("ekf_predict_us", "ekf_update_us", "ekf_update_compass_us",
                                     "ekf_update_odometry_us", "ekf_update_gps_us",
                                     "ekf_cpu_fraction_50hz",
                                     "ekf_cpu_fraction_50hz_compass_50hz")}]
    text += "\n" + format_table(cost, title="EKF cost (median microseconds; CPU share at 50 Hz)")
    text += "\n" + format_table([{k: payload[k] for k in ("sim_step_us", "sim_realtime_factor")}],
                                title="Simulator cost (median of 20 ms steps, sensors drained)")
    consistency = [{
        "sensors": name, "runs": n["nees_runs"], "epochs": n["nees_epochs"],
        "nees_position_mean": n["nees_position_mean"],
        "position_band95": "[{:.3g}, {:.3g}]".format(*n["nees_position_band95"]),
        "position_in_band": n["nees_position_in_band_fraction"],
        "nees_heading_mean": n["nees_heading_mean"],
        "heading_band95": "[{:.3g}, {:.3g}]".format(*n["nees_heading_band95"]),
        "heading_in_band": n["nees_heading_in_band_fraction"],
    } for name, n in (("default (slip low, GPS bias)", payload),
                      ("ideal (white GPS, no spikes/slip)", payload["nees_ideal_sensors"]))]
    text += "\n" + format_table(consistency, title="EKF consistency (NEES; ideal: 2 and 1)")
    dr = [{**r, "position_band95": "[{:.3g}, {:.3g}]".format(*r["position_band95"])}
          for r in payload["dead_reckoning_rows"]]
    text += "\n" + format_table(dr, title="Dead-reckoning consistency at the end of the "
                                "open-loop move (turn 90 deg, drive, turn back; NEES ideal 2 "
                                "and 1, inside-95 ideal 0.95)")
    text += f"\n{payload['nees_setup']}. Wall time {payload['wall_time_s']:.1f} s.\n"
    return text


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the JSON payload only")
    parser.add_argument("--quick", action="store_true",
                        help="a tiny run (square route, low slip, 3 Monte Carlo runs)")
    parser.add_argument("--out", metavar="DIR", type=options.out_dir,
                        default=str(DEFAULT_DIR),
                        help="directory for nav.md / nav.json (default bench_results/)")
    parser.add_argument("--seed", type=options.seed, default=1,
                        help="simulator seed of the table runs")
    parser.add_argument("--nees-runs", type=options.count(min=1, max=10_000),
                        default=None, metavar="N",
                        help="Monte Carlo runs for NEES (default 25, quick 3)")


def run(args: argparse.Namespace) -> int:
    payload = run_bench(quick=args.quick, seed=args.seed, nees_runs=args.nees_runs)
    text = render(payload)
    publish("nav", text, payload, args.out, args.json)
    return 0
