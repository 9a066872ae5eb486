"""The shipped defaults describe one robot: the navigation config a user starts from must
match the built-in simulated robot, or a default run would navigate with the wrong wheel
geometry and declination."""

from __future__ import annotations

import pytest

from config.compose import load_nav, load_sim_config


def test_nav_defaults_match_the_simulated_robot() -> None:
    nav, sim = load_nav(), load_sim_config()
    assert nav.odometry.wheel_diameter_m == pytest.approx(sim.robot.wheel_diameter_m)
    assert nav.odometry.track_width_m == pytest.approx(sim.robot.track_width_m)
    assert nav.odometry.counts_per_rev == pytest.approx(sim.robot.counts_per_rev)
    assert nav.odometry.gear_ratio == pytest.approx(sim.robot.gear_ratio)
    assert nav.odometry.counter_bits == sim.robot.counter_bits
    assert nav.ekf.declination_deg == pytest.approx(sim.compass.declination_deg)
    assert nav.ekf.sigma_compass_deg == pytest.approx(sim.compass.sigma_deg)
