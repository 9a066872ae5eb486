"""The EKF's heading covariance of a robot standing still, checked against Monte Carlo.

A standing robot's encoders read no counts: its heading does not change, so the filter
must average its compass readings (1-sigma / sqrt(N)) and say so. Before the standstill
case of NavFilter._odometry_noise the encoder noise was evaluated at the prior's E|d|,
the heading random-walked ~0.1 deg a step, and the filter reported 0.55 deg after 10 s
at rest with 0.3 deg actual (bench accuracy, pipeline level).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from nav.ekf import NavFilter
from nav.nav_config import EkfConfig
from nav.odometry import step_from_wheels
from nav.samples import CompassReading, PoseEstimate
from tests.nav.nav_scenario import PARAMS

SIGMA_COMPASS_DEG = 0.25


def _rest_runs(n_runs: int, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Heading error (rad) and reported sigma (rad) after `duration_s` at rest: encoders
    at 50 Hz (no counts), a white compass at 20 Hz; the start heading drawn from the
    filter's prior."""
    cfg = EkfConfig(sigma_compass_deg=SIGMA_COMPASS_DEG)
    errors, sigmas = [], []
    for run in range(n_runs):
        rng = np.random.default_rng(700 + run)
        yaw = 0.3
        f = NavFilter(cfg, PoseEstimate(0.0, 0.0, 0.0, yaw + rng.normal(0.0, 1.0),
                                        np.diag([1.0, 1.0, 1.0])))
        for i in range(1, int(round(duration_s * 100)) + 1):   # a 100 Hz time grid
            t = i * 0.01
            if i % 2 == 0:
                f.update_odometry(step_from_wheels(PARAMS, 0.0, 0.0, t, 0.02))
            if i % 5 == 0:
                heading = math.degrees(math.pi / 2 - yaw) + SIGMA_COMPASS_DEG * rng.normal()
                f.update_compass(CompassReading(t, heading % 360.0, is_true=True))
        p = f.pose()
        errors.append(math.remainder(p.yaw_rad - yaw, 2 * math.pi))
        sigmas.append(math.sqrt(p.covariance[2, 2]))
    return np.array(errors), np.array(sigmas)


@pytest.mark.parametrize(("n_runs", "confidence"),
                         [(30, 0.999), pytest.param(150, 0.95, marks=pytest.mark.slow)])
def test_heading_at_rest_averages_the_compass_and_says_so(n_runs: int,
                                                          confidence: float) -> None:
    duration_s = 3.0
    errors, sigmas = _rest_runs(n_runs, duration_s)
    nees = np.mean((errors / sigmas) ** 2)
    tail = 0.5 * (1.0 - confidence)
    low, high = chi2.ppf([tail, 1.0 - tail], n_runs) / n_runs
    assert low <= nees <= high, (nees, low, high)
    # The reported sigma is that of the mean of the readings (60 of them).
    ideal = math.radians(SIGMA_COMPASS_DEG) / math.sqrt(duration_s * 20)
    assert np.median(sigmas) == pytest.approx(ideal, rel=0.15)
