"""The simulated robot: determinism, encoder closed forms, sensor statistics, config errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from config.compose import load_sim_config
from config.errors import InputError
from nav.frames import heading_difference_deg, wrap_heading_deg
from nav.odometry import EncoderOdometry, OdometryParams
from nav.samples import WheelCommand
from robot.interfaces import (
    Clock,
    CompassSource,
    DriveSink,
    EncoderSource,
    GpsSource,
    RobotBackend,
)
from robot.sim import SimulatedRobot
from robot.sim_config import SimConfig, sim_config_from_dict


def _config(**sections) -> SimConfig:
    return SimConfig().with_changes(**sections)


def _still(**sections) -> SimConfig:
    """No slip, no compass spikes: for closed-form checks."""
    base = {"terrain": {"slip": "none"}, "compass": {"spike_rate_hz": 0.0}}
    for key, value in sections.items():
        base[key] = {**base.get(key, {}), **value} if isinstance(value, dict) else value
    return _config(**base)


def test_implements_every_driver_protocol():
    sim = SimulatedRobot()
    for proto in (Clock, GpsSource, CompassSource, EncoderSource, DriveSink, RobotBackend):
        assert isinstance(sim, proto)


def _drive_script(sim: SimulatedRobot) -> None:
    sim.run_for(3.0, WheelCommand(0.6, 0.6))
    sim.run_for(2.0, WheelCommand(0.5, -0.2))
    sim.run_for(3.0, WheelCommand(0.4, 0.7))


def test_deterministic_for_a_seed_and_different_for_another():
    runs = []
    for seed in (7, 7, 8):
        sim = SimulatedRobot(_config(terrain={"slip": "high"}), seed=seed)
        _drive_script(sim)
        runs.append((sim.truth, sim.read_gps(), sim.read_compass(), sim.read_encoders()))
    assert runs[0] == runs[1]
    assert runs[0][1] != runs[2][1]  # GPS noise differs
    assert runs[0][0] != runs[2][0]  # slip differs


def test_time_is_simulated_and_sensors_fire_at_their_rates():
    sim = SimulatedRobot(_config(compass={"rate_hz": 50.0}))
    sim.run_for(10.0, WheelCommand(0.3, 0.3))
    assert sim.now_s() == pytest.approx(10.0)
    compass = sim.read_compass()
    gps = sim.read_gps()
    enc = sim.read_encoders()
    assert len(compass) == 501 and len(gps) == 21 and len(enc) == 501  # t = 0 included
    assert np.allclose(np.diff([c.t_s for c in compass]), 0.02)
    assert np.allclose(np.diff([g.t_s for g in gps]), 0.5)
    assert sim.read_compass() == []  # drained


@pytest.mark.parametrize("rate_hz", [10.0, 20.0, 50.0])
def test_compass_rate_configurable(rate_hz):
    sim = SimulatedRobot(_config(compass={"rate_hz": rate_hz}))
    sim.run_for(4.0)
    times = [c.t_s for c in sim.read_compass()]
    assert len(times) == int(round(4.0 * rate_hz)) + 1
    assert np.median(np.diff(times)) == pytest.approx(1.0 / rate_hz)


def test_compass_rate_outside_10_to_50_hz_rejected():
    with pytest.raises(InputError, match=r"compass\.rate_hz"):
        sim_config_from_dict({"compass": {"rate_hz": 5.0}})


def test_encoder_counts_match_closed_form_on_a_straight_line():
    sim = SimulatedRobot(_still())
    sim.run_for(8.0, WheelCommand(0.7, 0.7))
    sim.run_for(2.0, WheelCommand(0.0, 0.0))
    last = sim.read_encoders()[-1]
    g = sim.config.robot
    counts_per_m = g.counts_per_rev * g.gear_ratio / (math.pi * g.wheel_diameter_m)
    truth = sim.truth
    assert truth.path_length_m > 4.0
    # No slip: the wheel rolled exactly the path length; counts are floored, i.e. the
    # fractional count left over is in [0, 1) (to the float error of ~7e5 counts).
    exact = truth.path_length_m * counts_per_m
    for counts in (last.left_counts, last.right_counts):
        assert -1e-6 <= exact - counts < 1.0 + 1e-6, (counts, exact)
    assert math.hypot(truth.x_m, truth.y_m) == pytest.approx(truth.path_length_m, rel=1e-9)
    assert truth.heading_deg == pytest.approx(0.0, abs=1e-9)


def test_turn_in_place_heading_matches_wheel_counts():
    sim = SimulatedRobot(_still())
    sim.run_for(3.0, WheelCommand(0.3, -0.3))  # right wheel backwards: clockwise
    sim.run_for(1.0, WheelCommand(0.0, 0.0))
    last = sim.read_encoders()[-1]
    g = sim.config.robot
    m_per_count = math.pi * g.wheel_diameter_m / (g.counts_per_rev * g.gear_ratio)
    d_theta = (last.right_counts - last.left_counts) * m_per_count / g.track_width_m  # 3.7
    assert last.left_counts > 0 > last.right_counts
    assert sim.truth.yaw_rad - math.pi / 2 == pytest.approx(d_theta, abs=1e-4)
    assert math.hypot(sim.truth.x_m, sim.truth.y_m) < 1e-9


@pytest.mark.parametrize("signed", [True, False])
def test_counter_rolls_over_and_odometry_unwraps_it(signed):
    start = (1 << 31) - 50_000 if signed else (1 << 32) - 50_000
    sim = SimulatedRobot(_still(robot={"initial_counts_left": start,
                                       "initial_counts_right": start,
                                       "counter_signed": signed}))
    g = sim.config.robot
    odo = EncoderOdometry(OdometryParams(g.wheel_diameter_m, g.counts_per_rev, g.gear_ratio,
                                         g.track_width_m, counter_bits=g.counter_bits))
    sim.run_for(4.0, WheelCommand(0.5, 0.5))
    readings = sim.read_encoders()
    counts = [r.left_counts for r in readings]
    if signed:
        assert counts[0] > 0 and counts[-1] < 0  # wrapped through 2**31
    else:
        assert counts[0] > (1 << 31) and 0 <= counts[-1] < 1 << 20
    distance = sum(s.d_center_m for s in map(odo.update, readings) if s is not None)
    assert distance == pytest.approx(sim.truth.path_length_m, abs=2e-5)


def test_slip_makes_encoders_overcount_the_ground_distance():
    travelled = {}
    for level in ("none", "high"):
        sim = SimulatedRobot(_config(terrain={"slip": level}), seed=3)
        sim.run_for(20.0, WheelCommand(0.6, 0.6))
        enc = sim.read_encoders()[-1]
        wheel_m = 0.5 * (enc.left_counts + enc.right_counts) / sim.counts_per_m
        travelled[level] = (wheel_m, sim.truth.path_length_m)
    wheel, ground = travelled["none"]
    assert ground == pytest.approx(wheel, rel=1e-4)
    wheel, ground = travelled["high"]
    assert 0.03 < 1.0 - ground / wheel < 0.3   # grass with bumps: several % lost


def test_motor_lag_is_first_order_and_speed_is_limited():
    sim = SimulatedRobot(_still(robot={"motor_time_constant_s": 0.2}))
    sim.command(WheelCommand(2.0, 2.0))  # saturates at effort 1
    sim.step(0.2)
    v_max = sim.config.robot.max_wheel_speed_mps
    assert sim.truth.left_ground_mps == pytest.approx(v_max * (1 - math.exp(-1.0)), rel=0.02)
    sim.step(3.0)
    assert sim.truth.left_ground_mps == pytest.approx(v_max, rel=1e-4)
    assert sim.truth.left_ground_mps <= v_max


# Stationary long runs: a coarse integration step is exact when nothing moves.
_COARSE = {"integration_dt_s": 0.05, "encoders": {"rate_hz": 10.0}}


def _gps_errors(sim: SimulatedRobot) -> np.ndarray:
    fixes = sim.read_gps()
    local = np.array([sim.local_from_latlon(f.lat_deg, f.lon_deg) for f in fixes])
    return local - np.array([sim.truth.x_m, sim.truth.y_m])


def test_gps_noise_statistics_match_configured_sigmas():
    cfg = _still(**_COARSE, gps={"bias_tau_s": 5.0})
    sim = SimulatedRobot(cfg, seed=11)
    sim.run_for(3000.0, dt_s=0.5)
    err = _gps_errors(sim)
    assert len(err) == 6001
    assert abs(err.mean(axis=0)).max() < 0.06
    assert err[:, 0].std() == pytest.approx(0.438, rel=0.08)
    assert err[:, 1].std() == pytest.approx(0.385, rel=0.08)
    # The bias wanders slowly: consecutive fixes are correlated about as configured.
    rho_expected = 0.6 * math.exp(-0.5 / 5.0)
    rho = np.corrcoef(err[:-1, 0], err[1:, 0])[0, 1]
    assert rho == pytest.approx(rho_expected, abs=0.05)


def test_gps_white_noise_only_is_uncorrelated_and_reported():
    cfg = _still(**_COARSE, gps={"bias_variance_fraction": 0.0})
    sim = SimulatedRobot(cfg, seed=2)
    sim.run_for(1000.0, dt_s=0.5)
    fixes = sim.read_gps()
    assert fixes[0].sigma_e_m == 0.438 and fixes[0].sigma_n_m == 0.385
    assert fixes[0].quality == 2 and fixes[0].hdop == 0.9
    sim2 = SimulatedRobot(cfg, seed=2)
    sim2.run_for(1000.0, dt_s=0.5)
    err = _gps_errors(sim2)
    assert abs(np.corrcoef(err[:-1, 1], err[1:, 1])[0, 1]) < 0.08


def test_single_point_preset_is_1_8_m():
    cfg = _still(**_COARSE, gps={"preset": "single_point", "bias_tau_s": 5.0})
    assert cfg.gps.sigma_e_m == 1.8 and cfg.gps.quality == 1
    sim = SimulatedRobot(cfg, seed=5)
    sim.run_for(2000.0, dt_s=0.5)
    err = _gps_errors(sim)
    assert err.std(axis=0) == pytest.approx([1.8, 1.8], rel=0.1)
    # An explicit value beats the preset's.
    assert _config(gps={"preset": "single_point", "sigma_e_m": 2.5}).gps.sigma_e_m == 2.5


def test_gps_dropout_and_jump():
    cfg = _still(gps={"dropouts": [[2.0, 4.0]],
                      "jumps": [{"t_s": 5.0, "duration_s": 1.0, "d_east_m": 20.0}]})
    sim = SimulatedRobot(cfg)
    sim.run_for(8.0)
    fixes = sim.read_gps()
    times = [f.t_s for f in fixes]
    assert not any(2.0 <= t < 4.0 for t in times)
    assert sim.gps_fixes_dropped == 4
    for f in fixes:
        east, _ = sim.local_from_latlon(f.lat_deg, f.lon_deg)
        assert (east > 15.0) == (5.0 <= f.t_s < 6.0)


def test_compass_is_magnetic_with_declination_and_convergence():
    cfg = _still(initial={"heading_deg": 30.0},
                 compass={"declination_deg": 10.0, "bias_deg": 0.5, "sigma_deg": 0.3})
    sim = SimulatedRobot(cfg, seed=4)
    sim.run_for(50.0)
    readings = np.array([c.heading_deg for c in sim.read_compass()])
    expected = wrap_heading_deg(30.0 + sim.convergence_deg - 10.0 + 0.5)
    errors = np.asarray(heading_difference_deg(readings, expected))
    assert abs(sim.convergence_deg) > 0.5  # the example site is off its central meridian
    assert errors.mean() == pytest.approx(0.0, abs=0.03)
    assert errors.std() == pytest.approx(0.3, rel=0.1)


def test_compass_spikes_occur_at_their_rate():
    cfg = _still(compass={"spike_rate_hz": 1.0, "spike_sigma_deg": 40.0, "rate_hz": 20.0})
    sim = SimulatedRobot(cfg, seed=9)
    sim.run_for(400.0, dt_s=0.1)
    readings = np.array([c.heading_deg for c in sim.read_compass()])
    outliers = np.abs(np.asarray(heading_difference_deg(readings, np.median(readings)))) > 3.0
    # 1 spike/s at 20 Hz: 5 % of samples, of which ~94 % exceed 3 deg at sigma 40.
    assert outliers.mean() == pytest.approx(0.05 * 0.94, rel=0.2)


@pytest.mark.parametrize(("key", "value", "field"), [
    ("wheel_diameter_m", 0.0, "robot.wheel_diameter_m"),
    ("wheel_diameter_m", -0.3, "robot.wheel_diameter_m"),
    ("track_width_m", 0.0, "robot.track_width_m"),
    ("track_width_m", -1.0, "robot.track_width_m"),
    ("counts_per_rev", 0, "robot.counts_per_rev"),
    ("gear_ratio", float("nan"), "robot.gear_ratio"),
    ("wheel_size", 0.3, "robot.wheel_size"),
])
def test_bad_robot_config_names_the_field(key, value, field):
    with pytest.raises(InputError, match=field.replace(".", r"\.")):
        sim_config_from_dict({"robot": {key: value}}, "sim.yaml")


def test_bad_yaml_file_names_file_and_field(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text("sim:\n  gps:\n    sigma_e_m: -1\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"sim\.yaml: gps\.sigma_e_m"):
        load_sim_config(path)
    path.write_text("sim:\n  gps:\n    dropouts: [[5.0, 2.0]]\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"gps\.dropouts"):
        load_sim_config(path)


def test_shipped_config_loads():
    cfg = load_sim_config()
    assert cfg.robot.counts_per_rev == 16000 and cfg.robot.gear_ratio == 10.0
    assert cfg.gps.sigma_e_m == 0.438 and cfg.gps.rate_hz == 2.0


def test_bad_command_and_step_are_input_errors():
    sim = SimulatedRobot()
    with pytest.raises(InputError, match="finite"):
        sim.command(WheelCommand(float("nan"), 0.0))
    with pytest.raises(InputError, match="dt_s"):
        sim.step(-0.1)
    with pytest.raises(InputError, match="dt_s"):
        sim.step(float("inf"))


@settings(max_examples=25, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.0, 359.0))
def test_constant_efforts_follow_the_closed_form_arc(left, right, heading_deg):
    """Eq. 3.3 integrated exactly for constant wheel speeds (no lag, no slip)."""
    sim = SimulatedRobot(_still(robot={"motor_time_constant_s": 0.0},
                                initial={"heading_deg": heading_deg}))
    duration = 3.0
    sim.run_for(duration, WheelCommand(left, right), dt_s=0.1)
    g = sim.config.robot
    v_l, v_r = left * g.max_wheel_speed_mps, right * g.max_wheel_speed_mps
    v, w = 0.5 * (v_l + v_r), (v_r - v_l) / g.track_width_m
    yaw0 = math.radians(90.0 - heading_deg)
    if abs(w) < 1e-9:
        x, y = v * duration * math.cos(yaw0), v * duration * math.sin(yaw0)
    else:
        x = v / w * (math.sin(yaw0 + w * duration) - math.sin(yaw0))
        y = -v / w * (math.cos(yaw0 + w * duration) - math.cos(yaw0))
    truth = sim.truth
    assert truth.x_m == pytest.approx(x, abs=1e-6)
    assert truth.y_m == pytest.approx(y, abs=1e-6)
    assert abs(math.remainder(truth.yaw_rad - (yaw0 + w * duration), 2 * math.pi)) < 1e-9


def test_sensor_faster_than_the_integration_step_is_rejected():
    with pytest.raises(InputError, match=r"encoders\.rate_hz"):
        sim_config_from_dict({"integration_dt_s": 0.05, "encoders": {"rate_hz": 50.0}})
