"""The EKF on real car odometry (smartLoc, Berlin; ../shared/realdata) with GPS fixes
simulated from the data set's ground truth (its GNSS is raw pseudoranges, not fixes).

What is real: the odometry (speed and yaw rate at 5 Hz with irregular 0.2 / 0.3 s steps, a
283 s urban drive of 1.5 km) and the trajectory. What is simulated: white fixes, 1.5 m
1-sigma at 1 Hz, seeded, with a 30 s dropout. No compass: the heading must come from the
fixes and the yaw rate alone, from a completely unknown start.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyproj
import pytest

from nav.ekf import NavFilter
from nav.geodesy import LocalEnuFrame
from nav.nav_config import nav_config_from
from nav.odometry import OdometryStep, integrate_pose

DATA = (Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata"
        / "odometry_gnss_smartLoc")
SIGMA_FIX_M = 1.5
DROPOUT_S = (100.0, 130.0)
# The data set states 0.05 m/s and 0.002 rad/s for its odometry; against its own ground
# truth the errors over 1-10 s windows are about 4x that (plus a ~1 % speed scale error,
# which the filter's scale states learn), so the variances are inflated 16x.
ODOMETRY_VARIANCE_INFLATION = 16.0


@pytest.fixture(scope="module")
def drive():
    inp, gt = DATA / "Berlin_Potsdamer_Platz_Input.txt", DATA / "Berlin_Potsdamer_Platz_GT.txt"
    if not (inp.exists() and gt.exists()):
        pytest.skip(f"real data set not present at {DATA}")
    with inp.open(encoding="utf-8") as fh:
        odo = np.array([[float(v) for v in line.split()[1:]] for line in fh
                        if line.startswith("odom3")])
    with gt.open(encoding="utf-8") as fh:
        truth = np.array([[float(v) for v in line.split()[1:5]] for line in fh
                          if line.startswith("point3")])
    assert np.allclose(odo[:, 0], truth[:, 0])
    lon, lat, _ = pyproj.Transformer.from_crs(4978, 4326, always_xy=True).transform(
        truth[:, 1], truth[:, 2], truth[:, 3])
    frame = LocalEnuFrame.at(float(lat[0]), float(lon[0]))
    xy = np.array([frame.to_local(a, b) for a, b in zip(lat, lon, strict=True)])
    return odo, xy


def _steps(odo: np.ndarray, inflation: float):
    for k in range(1, len(odo)):
        dt = odo[k, 0] - odo[k - 1, 0]
        speed = 0.5 * (odo[k - 1, 1] + odo[k, 1])
        yaw_rate = 0.5 * (odo[k - 1, 6] + odo[k, 6])  # z axis: counter-clockwise = yaw
        cov = inflation * np.diag([odo[k, 8] * dt * dt, odo[k, 12] * dt * dt])
        yield k, OdometryStep(odo[k, 0], dt, math.nan, math.nan, speed * dt, yaw_rate * dt,
                              covariance=cov)


def _truth_yaw(xy: np.ndarray, k: int) -> float:
    a, b = max(k - 2, 0), min(k + 2, len(xy) - 1)
    return math.atan2(xy[b, 1] - xy[a, 1], xy[b, 0] - xy[a, 0])


def test_dead_reckoning_of_the_real_drive_drifts(drive) -> None:
    odo, xy = drive
    x, y, yaw = 0.0, 0.0, _truth_yaw(xy, 0)
    errors = []
    for k, step in _steps(odo, 1.0):
        x, y, yaw = integrate_pose(x, y, yaw, step)
        errors.append(math.hypot(x - xy[k, 0], y - xy[k, 1]))
    path_m = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    assert 1400.0 < path_m < 1700.0
    assert errors[150] < 3.0  # 30 s: a few metres
    assert 0.01 * path_m < errors[-1] < 0.15 * path_m  # the end: percent-level drift


# The car's speed at the filter's start is as unknown as its heading: the first step already
# reads 6 m/s (odom3 rows 0-1, 0.3 s), and the shipped 0.5 m/s (a robot standing at its
# start) puts that 12 sigma off the prior, which the encoders' speed reset rightly calls a
# state far outside its covariance (squared distance 124 against 37.3 at t = 0.3 s). Urban
# traffic's 50 km/h is 14 m/s.
INITIAL_SIGMA_SPEED_M_S = 15.0


def _run_ekf(odo: np.ndarray, xy: np.ndarray, seed: int, scale_sigma: float = 0.03):
    rng = np.random.default_rng(seed)
    config = nav_config_from({"ekf": {"gps": {"bias_variance_fraction": 0.0},
                                      "sigma_odometry_scale": scale_sigma,
                                      "initial_sigma_speed_m_s": INITIAL_SIGMA_SPEED_M_S}}).ekf
    f = NavFilter(config)  # no initial pose: position from the first fix, heading unknown
    rows = []
    for k, step in _steps(odo, ODOMETRY_VARIANCE_INFLATION):
        f.update_odometry(step)
        t = step.t_s
        if k % 5 == 0 and not DROPOUT_S[0] < t < DROPOUT_S[1]:
            f.update_gps(xy[k, 0] + rng.normal(0.0, SIGMA_FIX_M),
                         xy[k, 1] + rng.normal(0.0, SIGMA_FIX_M), t, SIGMA_FIX_M, SIGMA_FIX_M)
        p = f.pose()
        e = np.array([p.x_m - xy[k, 0], p.y_m - xy[k, 1]])
        moving = odo[k, 1] > 2.0
        yaw_err = math.remainder(p.yaw_rad - _truth_yaw(xy, k), 2 * math.pi) if moving \
            else math.nan
        rows.append((t, float(np.linalg.norm(e)),
                     math.sqrt(p.covariance[0, 0] + p.covariance[1, 1]), yaw_err,
                     float(e @ np.linalg.solve(p.covariance[:2, :2], e))))
    r = np.array(rows)
    t = r[:, 0]
    settled = (t > 30.0) & ~((t > DROPOUT_S[0]) & (t < DROPOUT_S[1] + 5.0))
    return f, r, settled


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ekf_on_real_odometry_with_simulated_fixes(drive, seed: int) -> None:
    odo, xy = drive
    f, r, settled = _run_ekf(odo, xy, seed)
    t = r[:, 0]
    in_gap = (t > DROPOUT_S[0]) & (t < DROPOUT_S[1])
    # Better than the raw fixes (2D rms 1.5 * sqrt(2) = 2.1 m) once settled.
    assert math.sqrt(np.mean(r[settled, 1] ** 2)) < 0.6 * SIGMA_FIX_M * math.sqrt(2.0)
    # The heading is found from motion alone within 20 s and stays within a few degrees.
    heading = r[(t > 20.0) & ~in_gap, 3]
    assert math.degrees(math.sqrt(np.nanmean(heading ** 2))) < 3.0
    # Coasting 30 s on odometry: the covariance grows and the error stays bounded.
    gap = r[in_gap]
    assert gap[-1, 2] > 2.0 * gap[0, 2]
    assert gap[-1, 1] < 4.0
    assert gap[-1, 1] < 3.0 * gap[-1, 2]
    # Not overconfident: the time-averaged NEES of a run stays near 2 (it is ~11 without
    # the encoder scale states, see below). Samples within a run are correlated, so this
    # is a sanity bound, not a chi-square band.
    assert np.mean(r[settled, 4]) < 4.0
    stats = f.stats["gps"]
    assert stats["resets"] == 0 and stats["rejected"] <= 3
    # Real odometry never trips the encoders' turn-rate or path-speed reset (a reset on good
    # data would cost the heading's and the position's precision).
    assert f.stats["odometry"]["resets"] == 0


def test_real_odometry_scale_error_needs_the_scale_states(drive) -> None:
    odo, xy = drive
    _, with_scale, settled = _run_ekf(odo, xy, seed=0)
    _, without, _ = _run_ekf(odo, xy, seed=0, scale_sigma=0.0)
    assert np.mean(without[settled, 4]) > 2.0 * np.mean(with_scale[settled, 4])
    assert np.sqrt(np.mean(without[settled, 1] ** 2)) > np.sqrt(
        np.mean(with_scale[settled, 1] ** 2))
