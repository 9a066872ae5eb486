"""Encoder odometry (eqs. 3.4-3.10) against closed forms; roll-over, resets, bad input."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from config.compose import load_nav
from config.errors import InputError
from nav.frames import wrap_angle_rad
from nav.nav_config import OdometryConfig, nav_config_from
from nav.odometry import (
    EncoderOdometry,
    OdometryParams,
    dead_reckoning_covariance,
    integrate_dead_reckoning,
    integrate_pose,
    integrate_pose_estimate,
    step_from_wheels,
)
from nav.samples import EncoderReading, PoseEstimate

PARAMS = OdometryParams(wheel_diameter_m=0.3, counts_per_rev=16000, gear_ratio=10.0,
                        track_width_m=0.55, counter_bits=32)
C_M = math.pi * 0.3 / (10.0 * 16000)


def _drive(params: OdometryParams, per_step: list[tuple[int, int]], dt: float = 0.02,
           start: tuple[int, int] = (0, 0)):
    """Feed cumulative counts built from per-step increments; return the steps."""
    odo = EncoderOdometry(params)
    left, right = start
    bits = params.counter_bits
    wrap = (lambda c: c % (1 << bits)) if bits else (lambda c: c)
    assert odo.update(EncoderReading(0.0, wrap(left), wrap(right))) is None
    steps = []
    for k, (dl, dr) in enumerate(per_step, start=1):
        left += dl
        right += dr
        step = odo.update(EncoderReading(k * dt, wrap(left), wrap(right)))
        assert step is not None
        steps.append(step)
    return odo, steps


def _integrate(steps, x=0.0, y=0.0, yaw=0.0):
    for step in steps:
        x, y, yaw = integrate_pose(x, y, yaw, step)
    return x, y, yaw


def test_metres_per_count_is_eq_3_4() -> None:
    assert PARAMS.metres_per_count == pytest.approx(C_M, rel=1e-15)


@settings(max_examples=50, deadline=None)
@given(st.integers(-3000, 3000), st.integers(1, 200), st.floats(-math.pi, math.pi))
def test_straight_line(counts: int, n_steps: int, yaw0: float) -> None:
    odo, steps = _drive(PARAMS, [(counts, counts)] * n_steps)
    x, y, yaw = _integrate(steps, 1.0, -2.0, yaw0)
    dist = C_M * counts * n_steps
    assert x == pytest.approx(1.0 + dist * math.cos(yaw0), abs=1e-9)
    assert y == pytest.approx(-2.0 + dist * math.sin(yaw0), abs=1e-9)
    assert abs(math.remainder(yaw - yaw0, 2 * math.pi)) < 1e-12
    assert all(s.d_theta_rad == 0.0 for s in steps)
    assert odo.stats["accepted"] == n_steps


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 3000), st.integers(1, 300))
def test_turn_in_place(counts: int, n_steps: int) -> None:
    _, steps = _drive(PARAMS, [(-counts, counts)] * n_steps)
    x, y, yaw = _integrate(steps)
    turned = 2.0 * C_M * counts * n_steps / PARAMS.track_width_m  # eq. 3.7, left turn
    assert abs(x) < 1e-12 and abs(y) < 1e-12
    assert abs(math.remainder(yaw - turned, 2 * math.pi)) < 1e-9
    assert steps[0].d_center_m == 0.0
    # Slip makes a turn in place uncertain in heading even though it travels nowhere.
    assert steps[0].covariance[1, 1] > 0.0


@settings(max_examples=50, deadline=None)
@given(st.integers(100, 3000), st.integers(100, 3000), st.integers(1, 200),
       st.floats(-math.pi, math.pi))
def test_arc_matches_the_circle(left: int, right: int, n_steps: int, yaw0: float) -> None:
    _, steps = _drive(PARAMS, [(left, right)] * n_steps)
    x, y, yaw = _integrate(steps, 0.0, 0.0, yaw0)
    d_l, d_r = C_M * left * n_steps, C_M * right * n_steps
    theta = (d_r - d_l) / PARAMS.track_width_m
    s = 0.5 * (d_l + d_r)
    if abs(theta) < 1e-9:
        xe, ye = s * math.cos(yaw0), s * math.sin(yaw0)
    else:
        radius = s / theta  # signed: positive turning left, centre to the left
        xe = radius * (math.sin(yaw0 + theta) - math.sin(yaw0))
        ye = -radius * (math.cos(yaw0 + theta) - math.cos(yaw0))
    assert x == pytest.approx(xe, abs=1e-7)
    assert y == pytest.approx(ye, abs=1e-7)
    assert abs(math.remainder(yaw - (yaw0 + theta), 2 * math.pi)) < 1e-9


def test_thesis_end_heading_form_converges_to_the_arc() -> None:
    # Eqs. 3.9-3.10 with theta_i and small steps approach the exact arc integration.
    _, steps = _drive(PARAMS, [(1000, 1400)] * 2000)
    x, y, yaw = 0.0, 0.0, 0.0
    for step in steps:
        yaw += step.d_theta_rad  # eq. 3.8
        x += step.d_center_m * math.cos(yaw)  # eq. 3.9
        y += step.d_center_m * math.sin(yaw)  # eq. 3.10
    xa, ya, _ = _integrate(steps)
    assert math.hypot(x - xa, y - ya) < 5e-3 * math.hypot(xa, ya) + 1e-3


@pytest.mark.parametrize("bits", [16, 32])
@pytest.mark.parametrize("direction", [1, -1])
def test_counter_roll_over(bits: int, direction: int) -> None:
    params = replace(PARAMS, counter_bits=bits)
    start = (1 << bits) - 25 if direction > 0 else 25
    odo, steps = _drive(params, [(10 * direction, 10 * direction)] * 6, start=(start, start))
    assert [round(s.d_center_m / C_M) for s in steps] == [10 * direction] * 6
    assert odo.stats["reset"] == 0


def test_signed_counter_roll_over() -> None:
    # A signed 16-bit counter goes from 32767 to -32768: still +1.
    odo = EncoderOdometry(replace(PARAMS, counter_bits=16))
    odo.update(EncoderReading(0.0, 32760, 32760))
    step = odo.update(EncoderReading(0.02, -32766, -32766))
    assert step is not None and round(step.d_center_m / C_M) == 10


def test_counter_reset_is_detected_and_baseline_retaken() -> None:
    odo = EncoderOdometry(PARAMS)
    odo.update(EncoderReading(0.0, 5_000_000, 5_000_000))
    assert odo.update(EncoderReading(0.02, 5_000_100, 5_000_100)) is not None
    assert odo.update(EncoderReading(0.04, 3, 3)) is None  # controller rebooted
    assert odo.stats["reset"] == 1 and odo.last_reason == "reset"
    step = odo.update(EncoderReading(0.06, 103, 103))
    assert step is not None and round(step.d_center_m / C_M) == 100


def test_duplicates_out_of_order_and_invalid_are_counted_not_used() -> None:
    odo = EncoderOdometry(PARAMS)
    odo.update(EncoderReading(1.0, 0, 0))
    assert odo.update(EncoderReading(1.0, 50, 50)) is None
    assert odo.update(EncoderReading(0.5, 50, 50)) is None
    assert odo.update(EncoderReading(math.nan, 50, 50)) is None
    assert odo.update(EncoderReading(math.inf, 50, 50)) is None
    assert odo.update(EncoderReading(1.1, 50.5, 50)) is None  # not a count
    step = odo.update(EncoderReading(1.2, 100, 100))
    assert step is not None
    assert step.dt_s == pytest.approx(0.2)  # from the last accepted reading
    assert round(step.d_center_m / C_M) == 100
    stats = odo.stats
    assert (stats["duplicate"], stats["out_of_order"], stats["invalid"]) == (1, 1, 3)
    assert stats["accepted"] == 1


def _wheel_var(params: OdometryParams, d_m: float, dt_s: float) -> float:
    """A wheel's travel variance over a step (the module docstring's terms)."""
    return (params.sigma_wheel_per_sqrt_m ** 2 * abs(d_m)
            + 2.0 * params.sigma_slip ** 2 * params.slip_tau_s * d_m * d_m / dt_s)


def _scrub_sigma(params: OdometryParams, d_theta_rad: float, dt_s: float) -> float:
    return params.sigma_scrub * math.sqrt(2.0 * params.slip_tau_s / dt_s) * abs(d_theta_rad)


def test_noise_model_terms_are_psd_and_do_not_depend_on_the_step_rate() -> None:
    short = step_from_wheels(PARAMS, 0.1, 0.12, 1.0, 0.1)
    long = step_from_wheels(PARAMS, 1.0, 1.2, 1.0, 0.1)
    for step in (short, long):
        assert np.all(np.linalg.eigvalsh(step.covariance) >= -1e-18)
    assert long.covariance[1, 1] > short.covariance[1, 1]
    var_l, var_r = _wheel_var(PARAMS, 1.0, 0.1), _wheel_var(PARAMS, 1.2, 0.1)
    assert long.covariance[0, 0] == pytest.approx(0.25 * (var_l + var_r))
    # Slip is a fraction of the travel: a wheel creeping at 15 mm/s (a robot coming to
    # rest) is far less uncertain per metre than the random walk in distance (0.06 per
    # sqrt(m)) that this model replaced, which is what it is at the daemon's 0.6 m/s.
    creep = step_from_wheels(PARAMS, 0.0003, 0.0003, 1.0, 0.02)
    drive = step_from_wheels(PARAMS, 0.012, 0.012, 1.0, 0.02)
    walk = PARAMS.sigma_wheel_per_sqrt_m ** 2 + 0.06 ** 2
    assert 2 * creep.covariance[0, 0] < 0.1 * walk * 0.0003
    assert 2 * drive.covariance[0, 0] == pytest.approx(walk * 0.012, rel=0.02)
    # The same travel at the same speed in 1 step or 10: the same summed covariance.
    one = step_from_wheels(PARAMS, 0.05, 0.08, 1.0, 0.2)
    ten = step_from_wheels(PARAMS, 0.005, 0.008, 1.0, 0.02)
    np.testing.assert_allclose(10 * ten.covariance, one.covariance, rtol=1e-12)


def test_noise_model_needs_a_positive_step_time() -> None:
    with pytest.raises(InputError, match="dt_s"):
        step_from_wheels(PARAMS, 0.01, 0.01, 1.0, 0.0)


def test_dead_reckoning_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(7)
    # Noise small enough for first-order propagation to hold (heading sigma ~10 deg).
    params = replace(PARAMS, sigma_wheel_per_sqrt_m=0.01, sigma_slip=0.02, sigma_scrub=0.06)
    n_steps, n_runs = 200, 4000
    d_l, d_r = 0.02, 0.024  # a gentle left arc
    nominal = step_from_wheels(params, d_l, d_r, 0.0, 0.02)
    pose = PoseEstimate(0.0, 0.0, 0.0, 0.3, np.zeros((3, 3)))
    for k in range(n_steps):
        pose = integrate_pose_estimate(pose, replace(nominal, t_s=0.02 * (k + 1)))
    # Vectorised truth: sample wheel and turn errors per step, integrate along the arc.
    x = np.zeros(n_runs)
    y = np.zeros(n_runs)
    yaw = np.full(n_runs, 0.3)
    for _ in range(n_steps):
        el = d_l + rng.normal(0, math.sqrt(_wheel_var(params, d_l, 0.02)), n_runs)
        er = d_r + rng.normal(0, math.sqrt(_wheel_var(params, d_r, 0.02)), n_runs)
        du = 0.5 * (el + er)
        dth = (er - el) / params.track_width_m + rng.normal(
            0, _scrub_sigma(params, nominal.d_theta_rad, 0.02), n_runs)
        half = 0.5 * dth
        chord = du * np.sinc(half / math.pi)
        x += chord * np.cos(yaw + half)
        y += chord * np.sin(yaw + half)
        yaw += dth
    sample = np.cov(np.vstack([x, y, yaw]))
    np.testing.assert_allclose(np.diag(sample), np.diag(pose.covariance), rtol=0.1)
    # First order: the mean is off by the second-order heading-noise bias, a fraction of sigma.
    sigma = np.sqrt(np.diag(pose.covariance))
    assert abs(np.mean(x) - pose.x_m) < 0.25 * sigma[0]
    assert abs(np.mean(y) - pose.y_m) < 0.25 * sigma[1]


def _turn_drive_turn_back(params: OdometryParams) -> list:
    """True steps of the thesis's open-loop move: turn 90 deg left in place, drive 8 m,
    turn back (per 20 ms step)."""
    turn = step_from_wheels(params, -0.004, 0.004, 0.0, 0.02)
    n_turn = round(0.5 * math.pi / turn.d_theta_rad)
    drive = step_from_wheels(params, 0.02, 0.02, 0.0, 0.02)
    back = step_from_wheels(params, 0.004, -0.004, 0.0, 0.02)
    return [turn] * n_turn + [drive] * 400 + [back] * n_turn


@pytest.mark.parametrize("sigma_scale", [0.05, 0.2])
def test_dead_reckoning_with_scale_errors_matches_monte_carlo(sigma_scale: float) -> None:
    """Each run draws its own constant scale errors k_u, k_theta (the true travel and turn
    are (1 - k) x what the encoders read: mean slip, scrub) and white wheel noise; the
    covariance of integrate_dead_reckoning, which never sees k, must hold the truth as a
    chi-square (NEES) and match the spread; without the scale states it cannot."""
    rng = np.random.default_rng(11)
    params = replace(PARAMS, sigma_wheel_per_sqrt_m=0.01, sigma_slip=0.01, sigma_scrub=0.03)
    true_steps = _turn_drive_turn_back(params)
    n_runs = 3000
    k_u = rng.normal(0.0, sigma_scale, n_runs)
    k_t = rng.normal(0.0, sigma_scale, n_runs)
    # The reported pose and covariance along the measured steps (the same in every run:
    # the truth differs by k).
    pose = PoseEstimate(0.0, 0.0, 0.0, 0.0, np.zeros((3, 3)))
    cov = dead_reckoning_covariance(pose.covariance, sigma_scale)
    plain = pose
    for k, step in enumerate(true_steps):
        step = replace(step, t_s=0.02 * (k + 1))
        pose, cov = integrate_dead_reckoning(pose, cov, step)
        plain = integrate_pose_estimate(plain, step)
    # Vectorised truth: the true motion is (1 - k) x the measured one, plus white noise.
    x, y, yaw = np.zeros(n_runs), np.zeros(n_runs), np.zeros(n_runs)
    for step in true_steps:
        var = step.covariance
        noise = rng.multivariate_normal(np.zeros(2), var, n_runs)
        du = step.d_center_m * (1.0 - k_u) + noise[:, 0]
        dth = step.d_theta_rad * (1.0 - k_t) + noise[:, 1]
        half = 0.5 * dth
        chord = du * np.sinc(half / math.pi)
        x += chord * np.cos(yaw + half)
        y += chord * np.sin(yaw + half)
        yaw += dth
    err = np.vstack([pose.x_m - x, pose.y_m - y, pose.yaw_rad - yaw]).T

    def nees(c: np.ndarray) -> float:
        return float(np.mean(np.einsum("ij,jk,ik->i", err[:, :2], np.linalg.inv(c[:2, :2]),
                                       err[:, :2])))

    # 2 dof: mean 2; the first order is good to a few per cent at these angles
    assert 1.8 < nees(pose.covariance) < 2.25
    np.testing.assert_allclose(np.cov(err[:, :2].T).diagonal(), pose.covariance.diagonal()[:2],
                               rtol=0.15)
    assert nees(plain.covariance) > 4.0  # the random walk alone is overconfident


@pytest.mark.parametrize("field", ["wheel_diameter_m", "track_width_m", "counts_per_rev",
                                   "gear_ratio"])
@pytest.mark.parametrize("value", [0.0, -0.3, math.nan])
def test_bad_params_raise_input_error_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(InputError, match=f"odometry.{field}"):
        replace(PARAMS, **{field: value})


@pytest.mark.parametrize("field", ["wheel_diameter_m", "track_width_m"])
@pytest.mark.parametrize("value", [0, -1.5])
def test_bad_config_raises_input_error_naming_file_and_field(tmp_path, field, value) -> None:
    path = tmp_path / "nav.yaml"
    path.write_text(f"nav:\n  odometry:\n    {field}: {value}\n", encoding="utf-8")
    with pytest.raises(InputError, match=rf"nav.yaml: odometry\.{field}: .*greater than 0"):
        load_nav(path)


@pytest.mark.parametrize("data, where", [
    ({"odometry": {"wheel_diameterr_m": 0.3}}, "odometry.wheel_diameterr_m"),
    ({"source": "magic"}, "source"),
    ({"ekf": {"gate": {"probability": 1.5}}}, "ekf.gate.probability"),
    ({"ekf": {"sigma_compass_deg": float("nan")}}, "ekf.sigma_compass_deg"),
    ({"ekf": {"gps": {"uere_by_quality_m": {1: -1.0}}}}, "ekf.gps.uere_by_quality_m"),
])
def test_bad_config_values(data, where) -> None:
    with pytest.raises(InputError, match=rf"nav.yaml: {where}"):
        nav_config_from(data, "nav.yaml")


def test_shipped_config_loads_and_matches_the_defaults() -> None:
    config = load_nav()
    # The shipped file is the code's defaults plus the simulator site's declination.
    assert config == nav_config_from({"ekf": {"declination_deg": -7.5}})
    assert config.odometry.params() == OdometryConfig().params()
    assert config.odometry.params().metres_per_count == pytest.approx(C_M)


def test_wrap_of_integrated_yaw() -> None:
    _, steps = _drive(PARAMS, [(-3000, 3000)] * 100)
    _, _, yaw = _integrate(steps)
    assert -math.pi < yaw <= math.pi
    assert yaw == pytest.approx(wrap_angle_rad(sum(s.d_theta_rad for s in steps)))
