"""The path-speed reset from the encoders (the twin of test_ekf_rate_reset's turn-rate reset).

A path speed set far outside its covariance (a glitch, a timing fault) excused itself as the
turn rate did: the odometry noise model, evaluated at the travel the prior predicts, grows
with the wrong speed, so the encoders could not pull it back and the position ran off until
GPS resets brought it back (/tmp/ekf_speedrun.py 1e4: 9885 m/s at t = 20 s, ~4900 m off, 10
GPS resets). These tests render that fault into a synthetic drive, check that good drives
never trigger the reset, and check the covariance it sets against Monte Carlo.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
import pytest

from config.errors import InputError
from nav.ekf import DUD, NavFilter, X, Y, gate_distance, odometry_model
from nav.nav_config import EkfConfig, nav_config_from
from nav.odometry import step_from_wheels
from tests.nav.nav_scenario import Sample, Scenario, drive
from tests.nav.test_ekf import (
    MATCHED,
    _band,
    _run,
)
from tests.nav.test_ekf_rate_reset import DEFAULT, FAULT_T_S, _start, fault_reset_errors
from tests.nav.test_ekf_rate_reset import _reset_errors as _rate_reset_errors


def _inject_speed(f: NavFilter, speed_m_s: float) -> None:
    """The fault: du' set to a wrong value with a tiny variance, as a glitch would."""
    f._x[DUD] = speed_m_s
    f._p[DUD, :] = 0.0
    f._p[:, DUD] = 0.0
    f._p[DUD, DUD] = 1e-8


def _runaway(config: EkfConfig, seed: int, speed_m_s: float, duration_s: float = 14.0,
             measured: bool = False):
    """Position errors (m) by time and the filter at the end; no fault when NaN.
    `measured`: the steps' covariances at the measured wheels (drive)."""
    scenario = drive(seed=seed, duration_s=duration_s, compass_every=5,
                     measured_covariance=measured)
    f = NavFilter(config, _start())
    errors: dict[float, float] = {}
    for s in scenario.samples:
        if abs(s.t_s - FAULT_T_S) < 1e-9 and not math.isnan(speed_m_s):
            _inject_speed(f, speed_m_s)
        f.update_odometry(s.step)
        if s.compass is not None:
            f.update_compass(s.compass)
        if s.gps is not None:
            f.update_gps(s.gps[0], s.gps[1], s.t_s, s.gps[2], s.gps[3])
        errors[s.t_s] = math.hypot(f.state[X] - s.truth[0], f.state[Y] - s.truth[1])
    return errors, f


@functools.cache
def _clean(seed: int, measured: bool = False) -> dict[float, float]:
    return _runaway(DEFAULT, seed, math.nan, measured=measured)[0]


# Before the reset: at 1e4 m/s the speed was still 9885 m/s at t = 20 s and the position
# ~4900 m off; at 100 m/s it came back, but the position was 12-52 m off for seconds. Now,
# right after the fault, the position is that of the same drive without it, with the
# steps' covariances from the model or from the measured wheels.
@pytest.mark.parametrize("measured", [False, True])
@pytest.mark.parametrize("speed_m_s", [100.0, 1e4])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_path_speed_runaway_is_reset_from_the_encoders(seed: int, speed_m_s: float,
                                                         measured: bool) -> None:
    errors, f = _runaway(DEFAULT, seed, speed_m_s, measured=measured)
    clean = _clean(seed, measured)
    excess = [errors[t] - clean[t] for t in errors if t >= FAULT_T_S]
    assert max(excess) < 0.2, max(excess)
    assert f.stats["odometry"]["resets"] >= 1
    assert f.stats["gps"].get("resets", 0) == 0
    assert abs(f.state[DUD]) < 2.0  # the drive runs at about 0.5 m/s


# A 2 m/s fault (the drive runs at ~0.6 m/s): 2-8 sigma a step, never one beyond the
# one-step limit (6.11) on 4 of these 8 drives (seeds 0, 1), which the one-step test (main
# 8a53f37) let through; over the 2-step window its signed sum resets all 8.
@pytest.mark.parametrize("measured", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_moderate_path_speed_runaway_is_reset(seed: int, measured: bool) -> None:
    errors, f = _runaway(DEFAULT, seed, 2.0, measured=measured)
    assert f.stats["odometry"]["resets"] >= 1
    assert abs(f.state[DUD]) < 1.5


def _speed_error(f: NavFilter, s: Sample, previous: Sample) -> tuple[list[float], np.ndarray]:
    """(x, y, du') error and its 3x3 covariance. The true speed: the truth's mean over the
    step, signed (a drive drawn from the model may roll backwards): its chord along the
    mid-step heading."""
    mid = previous.truth[2] + 0.5 * math.remainder(s.truth[2] - previous.truth[2], 2 * math.pi)
    speed = ((s.truth[0] - previous.truth[0]) * math.cos(mid)
             + (s.truth[1] - previous.truth[1]) * math.sin(mid)) / s.step.dt_s
    index = [X, Y, DUD]
    return ([f.state[X] - s.truth[0], f.state[Y] - s.truth[1], f.state[DUD] - speed],
            f.covariance[np.ix_(index, index)])


def _reset_errors(n_runs: int, inflation: float, measured_covariance: bool = False
                  ) -> tuple[np.ndarray, np.ndarray]:
    return fault_reset_errors(n_runs, inflation, lambda f: _inject_speed(f, 1e3), _speed_error,
                              measured_covariance)


@pytest.mark.parametrize(("n_runs", "confidence"),
                         [(40, 0.999), pytest.param(300, 0.99, marks=pytest.mark.slow)])
def test_the_speed_reset_covariance_against_monte_carlo(n_runs: int, confidence: float) -> None:
    # Without its inflation the reset's covariance is the position at the window's start,
    # plus the encoders' paths along their chords, the start heading's error swung through
    # them; the speed from the last path, correlated with the position through it; the
    # paths' noise at the wheels' mean travel (NavFilter._encoder_noise). So the mean NEES
    # must be in the chi-square band (300 runs: 2.91 in 2.65-3.38; at the step's own
    # covariance it read 2.90 with the model's, 4.47 with the measured wheels',
    # /tmp/ekf11/mc_speed.py).
    errors, covs = _reset_errors(n_runs, 1.0)
    nees = [e @ np.linalg.solve(c, e) for e, c in zip(errors, covs, strict=True)]
    low, high = _band(n_runs, 3, confidence)
    assert low <= np.mean(nees) <= high, (np.mean(nees), low, high)
    inflated_errors, inflated = _reset_errors(n_runs, 4.0)
    np.testing.assert_array_equal(errors, inflated_errors)  # the same estimate either way
    # reset_inflation^2 on the measured part only (not on du'' over half a step, which
    # dominates when the robot hardly moves).
    ratio = inflated[:, 2, 2] / covs[:, 2, 2]
    assert np.all((ratio > 1.0) & (ratio <= 16.0))
    assert np.median(ratio) > 15.0
    assert np.all(np.linalg.det(inflated[:, :2, :2]) >= np.linalg.det(covs[:, :2, :2]))


@pytest.mark.parametrize("reset_errors", [_reset_errors, _rate_reset_errors])
def test_a_reset_does_not_take_the_step_covariance_at_its_word(
        reset_errors: Callable[..., tuple[np.ndarray, np.ndarray]]) -> None:
    # The Monte Carlo drives again with the steps' covariances at the measured wheels (as
    # EncoderOdometry computes them): both resets' estimates and covariances are the same as
    # with the model's, so their Monte Carlo tests hold for them too. At the step's own
    # covariance a short last reading claimed a small noise: the speed reset's NEES read
    # 4.47 against the band's 3.38 there.
    errors, covs = reset_errors(8, 1.0)
    measured_errors, measured_covs = reset_errors(8, 1.0, measured_covariance=True)
    np.testing.assert_allclose(measured_errors, errors, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(measured_covs, covs, rtol=1e-9, atol=1e-15)


# The good drives of test_ekf_rate_reset (test_good_drives_never_trigger_the_rate_reset)
# count every odometry reset, the speed's included: none fires there either.


def test_a_window_of_no_steps_switches_the_speed_reset_off() -> None:
    # The fault before this reset: the speed excuses itself and the position runs off
    # (GPS resets bring it back now and then).
    config = nav_config_from({"ekf": {"gate": {"path_reset_window_steps": 0}}}).ekf
    errors, f = _runaway(config, 0, 1e4)
    assert f.stats["odometry"]["resets"] == 0
    assert max(errors[t] for t in errors if t >= FAULT_T_S + 0.5) > 100.0
    assert abs(f.state[DUD]) > 1e3


@pytest.mark.parametrize("value", [-1, 2.5])
def test_bad_speed_reset_settings_are_refused(value: float) -> None:
    with pytest.raises(InputError, match="path_reset_window_steps"):
        nav_config_from({"ekf": {"gate": {"path_reset_window_steps": value}}})


def test_a_short_reading_does_not_claim_a_small_noise() -> None:
    # Under the noise model a 50 Hz step reads its travel only to ~40 %, so a step that
    # came out short is no evidence of a small noise: tested with the noise at its own
    # reading (the covariance EncoderOdometry computes from the measured wheels), a good
    # drive's short step was far beyond the 1-step limit; at the wheels' mean over the last
    # steps it is not.
    config = MATCHED
    scenario = drive(seed=5, duration_s=6.0, measured_covariance=True)
    f = NavFilter(config, _start())
    _run(f, Scenario(scenario.samples[:-1]))
    last = scenario.samples[-1].step
    short = step_from_wheels(last.params, 0.05 * last.d_left_m, 0.05 * last.d_right_m,
                             last.t_s, last.dt_s)
    f.predict_to(short.t_s)  # the prior of the step, as update_odometry predicts it
    hx, h = odometry_model(f.state, short.dt_s, aligned=True)
    prior_var = float(h[0] @ f.covariance @ h[0])
    own_noise_d2 = (short.d_center_m - hx[0]) ** 2 / (prior_var + short.covariance[0, 0])
    limit_d2 = gate_distance(config.gate.rate_reset_probability, 1) ** 2
    assert own_noise_d2 > limit_d2
    f.update_odometry(short)
    assert f.stats["odometry"]["resets"] == 0
    assert f._window.steps[-1].path_z ** 2 < 0.25 * limit_d2
