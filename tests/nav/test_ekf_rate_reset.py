"""The heading-rate reset from the encoders, and the compass reset's timer and rates.

A turn rate set far outside its covariance (a glitch, a timing fault under load) excused
itself: the odometry noise model, evaluated at the travel the prior predicts, grows with
the wrong rate, so the encoders could not pull it back, the compass was gated out and a
stray accept restarted the compass reset's timer. These tests render that fault into a
synthetic drive (nav_scenario.drive), check that good drives never trigger the new reset,
and check the covariance it sets against Monte Carlo.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable

import numpy as np
import pytest

from config.errors import InputError
from nav.ekf import TH, THD, THDD, NavFilter, _EncoderResetWindow, _WindowStep
from nav.frames import yaw_rad_to_heading_deg
from nav.nav_config import EkfConfig, nav_config_from
from nav.odometry import step_from_wheels
from nav.samples import CompassReading, PoseEstimate
from tests.nav.nav_scenario import PARAMS, Sample, Scenario, drive
from tests.nav.test_ekf import (
    MATCHED,
    _band,
    _honest_start,
    _model_matched_drive,
    _nees_config,
    _run,
)

DEFAULT = nav_config_from({}).ekf
FAULT_T_S = 10.0


def _start() -> PoseEstimate:
    return PoseEstimate(0.0, 0.0, 0.0, 0.3, np.diag([0.3 ** 2, 0.3 ** 2, math.radians(2.0) ** 2]))


def _inject_rate(f: NavFilter, rate_rad_s: float) -> None:
    """The fault: theta' set to a wrong value with a tiny variance, as a glitch would."""
    f._x[THD] = rate_rad_s
    f._p[THD, :] = 0.0
    f._p[:, THD] = 0.0
    f._p[THD, THD] = 1e-8


def _runaway(config: EkfConfig, seed: int, rate_deg_s: float, duration_s: float = 14.0,
             measured: bool = False):
    """The lead's runaway drive (/tmp/lead8/runaway.py): heading errors (deg) by time, and
    the filter at the end; no fault when rate_deg_s is NaN. `measured`: the steps'
    covariances at the measured wheels (drive)."""
    scenario = drive(seed=seed, duration_s=duration_s, compass_every=5,
                     measured_covariance=measured)
    f = NavFilter(config, _start())
    errors: dict[float, float] = {}
    for s in scenario.samples:
        if abs(s.t_s - FAULT_T_S) < 1e-9 and not math.isnan(rate_deg_s):
            _inject_rate(f, math.radians(rate_deg_s))
        f.update_odometry(s.step)
        if s.compass is not None:
            f.update_compass(s.compass)
        if s.gps is not None:
            f.update_gps(s.gps[0], s.gps[1], s.t_s, s.gps[2], s.gps[3])
        errors[s.t_s] = math.degrees(abs(math.remainder(f.state[TH] - s.truth[2],
                                                        2 * math.pi)))
    return errors, f


@functools.cache
def _clean(seed: int, measured: bool = False) -> dict[float, float]:
    return _runaway(DEFAULT, seed, math.nan, measured=measured)[0]


# Before the reset: at 1e5 deg/s the rate never came back (still ~1e5 deg/s at 20 s,
# 137-146 of 300 compass readings gated out); at 300 deg/s the heading was 30-55 deg off
# for 1-4 s. Now, 0.2 s after the fault, the heading is that of the same drive without it,
# with the steps' covariances from the model or from the measured wheels.
@pytest.mark.parametrize("measured", [False, True])
@pytest.mark.parametrize("rate_deg_s", [300.0, 1e5])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_turn_rate_runaway_is_reset_from_the_encoders(seed: int, rate_deg_s: float,
                                                        measured: bool) -> None:
    errors, f = _runaway(DEFAULT, seed, rate_deg_s, measured=measured)
    clean = _clean(seed, measured)
    excess = [errors[t] - clean[t] for t in errors if t >= FAULT_T_S + 0.2]
    assert max(excess) < 0.5, max(excess)
    assert f.stats["odometry"]["resets"] >= 1
    assert f.stats["compass"]["rejected"] <= 3
    assert abs(math.degrees(f.state[THD])) < 60.0  # the drive turns at most ~9 deg/s


# A 200 deg/s fault: under the chi-square sums alone (main 8a53f37) 6 of these 8 drives
# reset, the other two (seed 0) reached 29 deg off; its innovations are of one sign, 2-4 sigma a
# step, and the signed sums of the window (_EncoderResetWindow) reset all 8.
@pytest.mark.parametrize("measured", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_moderate_turn_rate_runaway_is_reset(seed: int, measured: bool) -> None:
    _, f = _runaway(DEFAULT, seed, 200.0, measured=measured)
    assert f.stats["odometry"]["resets"] >= 1
    assert abs(math.degrees(f.state[THD])) < 60.0


def _window_step(turn_z: float, path_z: float = 0.0) -> _WindowStep:
    """A reset window's step with only its tests' normalised innovations set."""
    return _WindowStep(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, (0.0,) * 7, True, 0.02, turn_z, path_z)


def test_a_bias_within_the_chi_square_limit_is_caught_by_its_signed_sum() -> None:
    # 2.4 sigma a step for 8 steps: the squared distances sum to 46 against 61.9 (the
    # chi-square(8) quantile at a fifth of the tail), but the signed sum of the 8 reads
    # 6.8 sigma against 6.36; the same sizes with alternating signs sum to nothing.
    window = _EncoderResetWindow(8, 2, DEFAULT.gate.rate_reset_probability)
    for k in range(8):
        (distance, limit), _ = window.push(_window_step(2.4))
        assert (distance > limit) == (k == 7), (k, distance, limit)
    window.clear()
    for k in range(16):
        (distance, limit), _ = window.push(_window_step(2.4 if k % 2 else -2.4))
        assert distance < limit
    (distance, limit), _ = window.push(_window_step(6.5))  # one step beyond 6.36 sigma
    assert distance > limit


def test_the_window_tests_share_the_reset_probability() -> None:
    # White N(0, 1) innovations at a loose probability: the turn's five tests (chi-square
    # over 8 steps, signed sums over 1, 2, 4, 8) and the path's three (chi-square over 2,
    # signed over 1, 2), each at its share of the tail, fire together on at most the tail's
    # share of the steps, and not far fewer (seeds 5, 6: 0.70-0.76 %).
    probability = 0.99
    window = _EncoderResetWindow(8, 2, probability)
    n_steps = 40_000
    fired = np.zeros(2)
    for turn_z, path_z in np.random.default_rng(5).standard_normal((n_steps, 2)).tolist():
        (turn, turn_limit), (path, path_limit) = window.push(_window_step(turn_z, path_z))
        fired += (turn > turn_limit, path > path_limit)
    rate = fired / n_steps
    assert np.all((rate > 0.5 * (1.0 - probability)) & (rate <= 1.0 - probability)), rate


def _reset_count(config: EkfConfig, seeds: Iterable[int], duration_s: float,
                 first_s: float = math.inf, **drive_kw) -> int:
    """Odometry resets over the drives of `seeds`, each run for its first `first_s`."""
    resets = 0
    for seed in seeds:
        f = NavFilter(config, _start())
        scenario = drive(seed=seed, duration_s=duration_s, **drive_kw)
        _run(f, Scenario([s for s in scenario.samples if s.t_s <= first_s]))
        resets += f.stats["odometry"]["resets"]
    return resets


# Good drives: the shipped (abrupt-robot) process noise over gentle, fast-turning,
# jerky and scale-biased drives, and the test config matched to the gentle drive; each with
# the step covariances at the true travel (the model's) and at the wheels as measured, as
# EncoderOdometry computes them in the daemon: a short reading then claims a small noise.
# With the turn's test at the step's own covariance the fast-turning drive, whose 50 Hz
# turns read 40-100 % noisy, reset 439 times in 25 such drives (/tmp/ekf10/good.py); at
# the larger of the reading and the window's own mean travel, 0 on seeds 300-324 but 3 in
# 25 on seeds 400-424 (test_a_run_of_short_readings_does_not_reset_the_turn).
DRIVE_KINDS = [
    (DEFAULT, {}),
    (DEFAULT, {"compass_every": 5}),
    (DEFAULT, {"turn_rad_s": 1.0, "heading_jerk_rad_s3": 2.0, "path_jerk_m_s3": 1.0}),
    (DEFAULT, {"odometry_scale": (0.03, -0.04), "gps_bias_fraction": 0.6}),
    (MATCHED, {}),
]
GOOD_DRIVES = [(config, {**kw, "measured_covariance": measured})
               for measured in (False, True) for config, kw in DRIVE_KINDS]


@pytest.mark.parametrize(("seeds", "duration_s"),
                         [(range(200, 202), 15.0),
                          pytest.param(range(300, 325), 30.0, marks=pytest.mark.slow),
                          pytest.param(range(400, 425), 30.0, marks=pytest.mark.slow),
                          pytest.param(range(700, 725), 30.0, marks=pytest.mark.slow)])
def test_good_drives_never_trigger_the_rate_reset(seeds: range, duration_s: float) -> None:
    for config, kw in GOOD_DRIVES:
        assert _reset_count(config, seeds, duration_s, **kw) == 0, kw


# The fast-turning drive of seeds 400 and 415 (development seeds): a wheel read 10-30 % of
# its travel for 6-8 steps in a row in the first 1.4 s, within its 55 % noise a step. Tested
# at the larger of the reading and the window's own mean travel, those readings shrank the
# mean with them, just where the turn's innovations were large: 8-step sums 59.5 and 67.3
# against 58.3 (the same innovations at the true travel's noise: 20.1 and 22.8), a reset
# each (/tmp/ekf12/look.py). The mean over the steps before the window is not made of the
# readings under test.
@pytest.mark.parametrize("measured", [False, True])
def test_a_run_of_short_readings_does_not_reset_the_turn(measured: bool) -> None:
    config, kw = DRIVE_KINDS[2]
    assert _reset_count(config, (400, 415), 30.0, first_s=1.5, **kw,
                        measured_covariance=measured) == 0


def test_the_turn_test_takes_the_travel_before_its_window() -> None:
    # A steady pivot turn, then a window of short readings (a tenth of the travel): the
    # test's noise stays at least the noise at the steady travel, the travel before the
    # window, however short the window's own readings and their mean. A reset's covariance
    # still takes the window's mean.
    f = NavFilter(DEFAULT, _start())
    wheel_m, dt_s = 0.02, 0.02
    window = DEFAULT.gate.rate_reset_window_steps
    steady = [step_from_wheels(PARAMS, -wheel_m, wheel_m, k * dt_s, dt_s)
              for k in range(2 * window)]
    for step in steady:
        f._encoder_noise(step)
    steady_turn = steady[0].covariance[1, 1]
    for k in range(2 * window, 3 * window):
        short = step_from_wheels(PARAMS, -0.1 * wheel_m, 0.1 * wheel_m, k * dt_s, dt_s)
        _, test_turn, _, reset_turn = f._encoder_noise(short)
        assert test_turn >= steady_turn
    assert reset_turn < 0.05 * steady_turn


def fault_reset_errors(n_runs: int, inflation: float, inject: Callable[[NavFilter], None],
                       read: Callable[[NavFilter, Sample, Sample], tuple[list[float], np.ndarray]],
                       measured_covariance: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per run, the error right after a reset and the filter's covariance of it, on drives
    drawn from the filter's own model (test_ekf's NEES drives; the steps' covariances at
    the measured wheels if `measured_covariance`): `inject` sets the fault at 3 s, before
    that step's odometry; `read(f, sample, previous)` gives the error against the truth and
    its covariance block. With `reset_inflation` = `inflation`."""
    base = _nees_config(0.0)
    config = base.__class__(**{**base.__dict__, "gate": base.gate.__class__(
        **{**base.gate.__dict__, "reset_inflation": inflation})})
    errors, covs = [], []
    for run in range(n_runs):
        scenario = _model_matched_drive(np.random.default_rng(700 + run), 7000 + run, 4.0, 0.0,
                                        measured_covariance)
        f = NavFilter(config, _honest_start())
        previous = scenario.samples[0]
        for s in scenario.samples:
            fault = abs(s.t_s - 3.0) < 1e-9
            if fault:
                inject(f)
            f.update_odometry(s.step)
            if fault:
                assert f.last_decision is not None and f.last_decision.reason == "reset"
                error, cov = read(f, s, previous)
                errors.append(error)
                covs.append(cov)
                break
            if s.compass is not None:
                f.update_compass(s.compass)
            if s.gps is not None:
                f.update_gps(s.gps[0], s.gps[1], s.t_s, s.gps[2], s.gps[3])
            previous = s
    return np.array(errors), np.array(covs)


def _rate_error(f: NavFilter, s: Sample, previous: Sample) -> tuple[list[float], np.ndarray]:
    """(theta, theta') error and its 2x2 covariance. The true rate: the truth's mean over
    the step (its change over half a step is ~1e-4 of the reset's sigma)."""
    rate = math.remainder(s.truth[2] - previous.truth[2], 2 * math.pi) / s.step.dt_s
    return ([math.remainder(f.state[TH] - s.truth[2], 2 * math.pi), f.state[THD] - rate],
            f.covariance[np.ix_([TH, THD], [TH, THD])])


def _reset_errors(n_runs: int, inflation: float, measured_covariance: bool = False
                  ) -> tuple[np.ndarray, np.ndarray]:
    return fault_reset_errors(n_runs, inflation, lambda f: _inject_rate(f, math.radians(1e4)),
                              _rate_error, measured_covariance)


@pytest.mark.parametrize(("n_runs", "confidence"),
                         [(40, 0.999), pytest.param(300, 0.99, marks=pytest.mark.slow)])
def test_the_reset_covariance_against_monte_carlo(n_runs: int, confidence: float) -> None:
    # Without its deliberate inflation the reset's covariance is the heading before the
    # window, plus the encoders' turns; the rate from the last turn, correlated with the
    # heading through it; the turns' noise at the wheels' mean travel (NavFilter.
    # _encoder_noise), so the mean NEES of independent runs must be in the chi-square band
    # (300 runs: 1.83 in 1.72-2.31; at the step's own covariance it read 2.05 with the
    # model's and 1.55 with the measured wheels', /tmp/ekf11/mc.py); with reset_inflation
    # the measured part is that many times wider.
    errors, covs = _reset_errors(n_runs, 1.0)
    nees = [e @ np.linalg.solve(c, e) for e, c in zip(errors, covs, strict=True)]
    low, high = _band(n_runs, 2, confidence)
    assert low <= np.mean(nees) <= high, (np.mean(nees), low, high)
    inflated_errors, inflated = _reset_errors(n_runs, 4.0)
    np.testing.assert_array_equal(errors, inflated_errors)  # the same estimate either way
    ratio = inflated[:, 1, 1] / covs[:, 1, 1]
    assert np.all((ratio > 15.9) & (ratio <= 16.0))
    assert np.all(inflated[:, 0, 0] > covs[:, 0, 0])


# A heading that only the compass moves: rates known to be nil, hardly any heading jerk.
QUIET = {"initial_sigma_turn_rate_deg_s": 0.01, "initial_sigma_turn_accel_deg_s2": 0.01,
         "process": {"sigma_heading_jerk_rad_s3": 1e-4}}


def _quiet(odometry: bool) -> EkfConfig:
    return nav_config_from({"ekf": {**QUIET, "odometry_in_update": odometry}}).ekf


def _compass_at(f: NavFilter, t_s: float, yaw_rad: float) -> str:
    reading = CompassReading(t_s, float(yaw_rad_to_heading_deg(yaw_rad)), is_true=True)
    return f.update_compass(reading).reason


def test_an_isolated_accept_does_not_restart_the_compass_reset_timer() -> None:
    # A heading 40 deg off the compass with a 0.5 deg sigma: every reading is gated out,
    # except one a second that agrees with the filter (a stray accept, as a heading
    # spinning past the truth gives). The reset must still come compass_reset_after_s after
    # the first rejection; before, each stray accept restarted the timer and it never came.
    config = _quiet(odometry=False)
    f = NavFilter(config, PoseEstimate(0.0, 0.0, 0.0, 0.0, np.diag([1.0, 1.0, 1e-4])))
    truth = math.radians(40.0)
    reasons = {}
    for k in range(1, 60):
        t = 0.1 * k
        stray = k % 10 == 5
        reasons[round(t, 1)] = _compass_at(f, t, f.state[TH] if stray else truth)
        if reasons[round(t, 1)] == "reset":
            break
    assert [r for t, r in reasons.items() if t % 1.0 == 0.5] == ["accepted"] * 3
    assert reasons[round(0.1 + config.gate.compass_reset_after_s, 1)] == "reset"
    assert abs(math.remainder(f.state[TH] - truth, 2 * math.pi)) < math.radians(1.0)


def test_accepts_in_a_row_end_a_run_of_rejections() -> None:
    # Two rejections, then the filter agrees with the compass again: reset_clear_accepts
    # accepts in a row end the run, so a later rejection starts a new timer.
    config = _quiet(odometry=False)
    clear = config.gate.reset_clear_accepts
    f = NavFilter(config, PoseEstimate(0.0, 0.0, 0.0, 0.0, np.diag([1.0, 1.0, 1e-4])))
    t = 0.0
    for _ in range(2):
        t += 0.1
        assert _compass_at(f, t, math.radians(30.0)) == "gate"
    for k in range(clear):
        t += 0.1
        assert _compass_at(f, t, f.state[TH]) == "accepted"
        assert (f._reject_since["compass"] is None) == (k == clear - 1)
    t += config.gate.compass_reset_after_s - 0.05
    assert _compass_at(f, t, math.radians(30.0)) == "gate"  # a new run, not a reset


@pytest.mark.parametrize("encoders", [True, False])
def test_a_compass_reset_re_seeds_the_turn_rates(encoders: bool) -> None:
    # A heading 40 deg off with a 1 deg sigma: the compass reset restores it, and the rates
    # start again with it: from the encoders' turn when they are used (the drive turns at
    # most 0.15 rad/s), else from zero with the inflated initial variance; theta'' from
    # zero with its initial variance. Before, a reset left the rates as they were.
    config = _quiet(odometry=encoders)
    scenario = drive(seed=15, duration_s=10.0)
    f = NavFilter(config, PoseEstimate(0.0, 0.0, 0.0, 0.3 + math.radians(40.0),
                                       np.diag([0.09, 0.09, math.radians(1.0) ** 2])))
    rate_after = None
    for s in scenario.samples:
        f.update_odometry(s.step)
        if s.compass is not None and f.update_compass(s.compass).reason == "reset":
            rate_after = (f.state[THD], f.covariance[THD, THD], f.covariance[THDD, THDD])
            break
    assert rate_after is not None
    rate, var_rate, var_accel = rate_after
    assert var_accel == pytest.approx(math.radians(config.initial_sigma_turn_accel_deg_s2) ** 2)
    inflation = config.gate.reset_inflation
    if encoders:
        assert abs(rate) < 0.15 + 4.0 * math.sqrt(var_rate)
        assert var_rate > inflation ** 2 * 1e-4  # the encoders' one-step rate, inflated
    else:
        assert rate == 0.0
        assert var_rate == pytest.approx(
            (inflation * math.radians(config.initial_sigma_turn_rate_deg_s)) ** 2)


@pytest.mark.parametrize(("field", "value"), [
    ("rate_reset_probability", 1.0), ("rate_reset_probability", 0.5),
    ("rate_reset_window_steps", -1), ("rate_reset_window_steps", 2.5),
    ("reset_clear_accepts", 0)])
def test_bad_reset_settings_are_refused(field: str, value: float) -> None:
    with pytest.raises(InputError, match=field):
        nav_config_from({"ekf": {"gate": {field: value}}})


def test_a_window_of_no_steps_switches_the_rate_reset_off() -> None:
    config = nav_config_from({"ekf": {"gate": {"rate_reset_window_steps": 0}}}).ekf
    errors, f = _runaway(config, 0, 1e5)
    assert f.stats["odometry"]["resets"] == 0
    assert max(errors[t] for t in errors if t >= FAULT_T_S + 0.2) > 30.0  # the old runaway
