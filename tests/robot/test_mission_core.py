"""The pose a view is taken from (MissionCore.settled_pose): formed over the settle window
and checked against the compass, so one bad sample cannot throw a view's heading off.

The scene is the one that put a rig run 8.55 m off (outside its 3.08 m ellipse): the robot
stands still, the daemon's loop stalls for half a second, then the compass readings of the
stall arrive at once, stamped alike, a spike first; the EKF takes the spike (its predicted
heading variance grew over the gap), overshoots, and gates out every good reading after it.
Since the EKF's turn-rate reset (nav.ekf, gate.rate_reset_*) the filter itself recovers
from that scene within one encoder step; the settled pose's defence is tested with the
reset switched off, as the filter was then.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav.frames import heading_difference_deg
from nav.samples import CompassReading, EncoderReading, GpsFix
from robot.mission_core import MissionCore
from tools.run import load_settings
from vision.locate import parse_problem

LAT, LON = 42.6675, -83.218


class StandingRobot:
    """Samples of a robot standing at the frame origin, facing grid north."""

    def __init__(self, settings, seed: int = 0) -> None:
        self.core = MissionCore(settings)
        self.rng = np.random.default_rng(seed)
        self.declination_deg = settings.nav.ekf.declination_deg

    def magnetic_deg(self) -> float:
        conv = self.core.frame.convergence_deg if self.core.frame is not None else 0.0
        return (-self.declination_deg + conv) % 360.0  # reads grid north

    def run(self, t0_s: float, t1_s: float) -> None:
        """50 Hz encoders and ticks, 20 Hz compass, 2 Hz GPS over [t0, t1) (10 ms steps)."""
        core, rng = self.core, self.rng
        for k in range(round(t0_s * 100), round(t1_s * 100)):
            t = k / 100
            if k % 2 == 0:
                core.add_sample(EncoderReading(t, 0, 0))
            if k % 5 == 0:
                core.add_sample(CompassReading(t, self.magnetic_deg() + rng.normal(0, 0.25)))
            if k % 50 == 0:
                core.add_sample(GpsFix(t, LAT + rng.normal(0, 3e-6), LON + rng.normal(0, 4e-6),
                                       quality=2, num_satellites=9, hdop=0.9,
                                       sigma_e_m=0.44, sigma_n_m=0.39))
            if k % 2 == 0:
                core.tick(t)


@pytest.fixture(scope="module")
def settings():
    return load_settings()


@pytest.fixture(scope="module")
def standing(settings):
    robot = StandingRobot(settings, seed=1)
    robot.run(0.0, 5.0)
    return robot


def _stall_and_spike(settings) -> StandingRobot:
    robot = StandingRobot(settings)
    robot.run(0.0, 5.0)
    # the loop stalls 0.5 s; the stall's compass readings come stamped alike, a spike first
    mag = robot.magnetic_deg()
    for offset in (13.0, 0.1, -0.2, 0.3):
        robot.core.add_sample(CompassReading(5.5, mag + offset))
    robot.core.add_sample(EncoderReading(5.5, 0, 0))
    robot.run(5.51, 6.0)
    return robot


def test_the_ekf_is_no_longer_thrown_off_by_a_spike_after_a_stall(settings) -> None:
    # The spike's overshoot is a turn rate far outside its covariance; the encoders (the
    # robot stands still) reset it and the heading (nav.ekf, gate.rate_reset_*).
    robot = _stall_and_spike(settings)
    nav = robot.core.tick(6.0)
    assert abs(float(heading_difference_deg(nav.heading_deg, 0.0))) < 1.0
    assert robot.core.settled_pose(6.0).consistent


def test_a_spike_after_a_stall_throws_the_ekf_off_but_not_the_settled_pose() -> None:
    # Without the EKF's rate reset the filter takes the spike and is thrown off: the
    # settled pose must still hold (its defence does not rest on the filter's).
    settings = load_settings(overrides=["nav.ekf.gate.rate_reset_window_steps=0"])
    robot = _stall_and_spike(settings)
    nav = robot.core.tick(6.0)
    # the premise: the filter's own heading is far off and it claims a few degrees
    nav_error = abs(float(heading_difference_deg(nav.heading_deg, 0.0)))
    assert nav_error > 5.0
    settled = robot.core.settled_pose(6.0)
    assert settled.heading_source == "compass"
    assert not settled.consistent
    assert abs(settled.nav_minus_compass_deg) > 5.0
    error = abs(float(heading_difference_deg(settled.pose.heading_deg, 0.0)))
    sigma_deg = math.degrees(math.sqrt(settled.pose.covariance[2, 2]))
    assert error < 0.5
    # the compass's own sigma (not divided by the readings: its bias does not average out)
    assert settled.pose.covariance[2, 2] >= math.radians(settings.nav.ekf.sigma_compass_deg) ** 2
    assert error < 3.0 * sigma_deg
    assert np.all(np.linalg.eigvalsh(settled.pose.covariance) > 0.0)


def test_a_clean_window_gives_the_mean_navigation_pose_and_no_smaller_covariance(
        settings, standing) -> None:
    core = standing.core
    settled = core.settled_pose(4.98)
    assert settled.heading_source == "nav" and settled.consistent
    window = [p for t, p in core._poses if t >= 4.98 - settings.mission.settle.window_s]
    assert settled.poses == len(window) and settled.rejected == 0
    assert settled.poses >= 0.8 * settings.mission.settle.window_s * 50
    assert settled.pose.x_m == pytest.approx(np.mean([p.x_m for p in window]), abs=1e-12)
    assert settled.pose.y_m == pytest.approx(np.mean([p.y_m for p in window]), abs=1e-12)
    mean_cov = np.mean([p.covariance for p in window], axis=0)
    # averaging strongly correlated poses must not shrink the covariance
    assert np.all(np.linalg.eigvalsh(settled.pose.covariance - mean_cov) >= -1e-15)
    assert abs(float(heading_difference_deg(settled.pose.heading_deg, 0.0))) < 1.0


def test_outlying_poses_in_the_window_are_left_out(standing) -> None:
    from dataclasses import replace

    core = standing.core
    clean = list(core._poses)
    # three ticks of the window thrown 20 deg off (as a filter glitch would)
    poses = list(clean)
    for i in (-5, -8, -11):
        t, p = poses[i]
        poses[i] = (t, replace(p, yaw_rad=p.yaw_rad - math.radians(20.0)))
    core._poses.clear()
    core._poses.extend(poses)
    try:
        settled = core.settled_pose(4.98)
    finally:
        core._poses.clear()
        core._poses.extend(clean)
    assert settled.rejected == 3
    assert abs(float(heading_difference_deg(settled.pose.heading_deg, 0.0))) < 1.0


def _view_at(core, index: int, t_s: float):
    """A View of the settled pose at t_s (no detection needed for the pose's covariance)."""
    from robot.mission_core import View

    settled = core.settled_pose(t_s)
    p = settled.pose
    view = View(index=index, t_s=t_s, x_m=p.x_m, y_m=p.y_m,
                easting=core.frame.origin_e_m + p.x_m, northing=core.frame.origin_n_m + p.y_m,
                heading_deg=p.heading_deg, pixel=(320.0, 240.0), diameter_px=40.0,
                sigma_position_m=0.4, sigma_heading_deg=0.2, range_prior_m=20.0,
                range_prior_sigma_m=2.0, bearing_deg=0.0)
    return view, core._link(settled), settled


def test_views_carry_the_filters_joint_pose_covariance(settings) -> None:
    # Two views 3 s apart from a standing robot: the GPS bias both see makes their
    # positions strongly correlated; the filter's clones give it. Each view's own block is
    # its clone's covariance plus the outer product of the settled mean's offset from the
    # clone (the mean squared error of the settled mean under the filter's posterior).
    robot = StandingRobot(settings, seed=3)
    robot.run(0.0, 5.0)
    core = robot.core
    v1, l1, _ = _view_at(core, 0, 4.98)
    core.views.append(v1)
    core.view_links.append(l1)
    robot.run(5.0, 8.0)
    v2, l2, _ = _view_at(core, 1, 7.98)
    core.views.append(v2)
    core.view_links.append(l2)
    joint = core.pose_covariance()
    assert joint.shape == (6, 6)
    assert np.all(np.linalg.eigvalsh(joint) >= -1e-12)
    to_deg = np.diag([1.0, 1.0, -180.0 / math.pi])
    clones = core.nav.filter.clone_covariance([l1.clone.clone_id, l2.clone.clone_id])
    for k, link in enumerate((l1, l2)):
        c, sp = link.clone.pose, link.settled
        d = np.array([sp.x_m - c.x_m, sp.y_m - c.y_m, sp.yaw_rad - c.yaw_rad])
        assert np.linalg.norm(d[:2]) < 0.1  # the robot stood still: a small offset
        own = to_deg @ (clones[3 * k:3 * k + 3, 3 * k:3 * k + 3] + np.outer(d, d)) @ to_deg
        np.testing.assert_allclose(joint[3 * k:3 * k + 3, 3 * k:3 * k + 3], own, rtol=1e-9,
                                   atol=1e-12)
    np.testing.assert_allclose(joint[:3, 3:], to_deg @ clones[:3, 3:] @ to_deg, rtol=1e-9,
                               atol=1e-12)
    corr_e = joint[0, 3] / math.sqrt(joint[0, 0] * joint[3, 3])
    corr_n = joint[1, 4] / math.sqrt(joint[1, 1] * joint[4, 4])
    assert corr_e > 0.5 and corr_n > 0.5
    problem = core.problem()
    assert np.array_equal(np.asarray(problem["pose_covariance"]), joint)
    # the sensors' fixed sigmas instead: no joint covariance; the views share the GPS bias
    # by their capture times (the EKF's bias model)
    core.settings = load_settings(overrides=["mission.view_sigma=sensors",
                                             "nav.ekf.gps.bias_tau_s=45.0"])
    try:
        plain = core.problem()
        assert core.pose_covariance() is None and "pose_covariance" not in plain
        assert [v["time_s"] for v in plain["views"]] == [v1.t_s, v2.t_s]
        assert plain["sigma"]["position_bias_tau_s"] == 45.0
        assert plain["sigma"]["position_bias_fraction"] == \
            core.settings.nav.ekf.gps.bias_variance_fraction
        parse_problem(plain, "test")  # a valid locate problem
        # dead reckoning's errors are no GPS bias: its views carry no times
        from nav.sources import make_source
        nav, core.nav = core.nav, make_source(
            load_settings(overrides=["nav.source=encoders"]).nav, core.frame)
        try:
            assert all("time_s" not in v for v in core.problem()["views"])
        finally:
            core.nav = nav
    finally:
        core.settings = settings


def test_a_compass_heading_view_is_decoupled_from_the_filter() -> None:
    from nav.ekf import PoseClone
    from nav.samples import PoseEstimate
    from robot.mission_core import ViewLink, joint_view_covariance

    rng = np.random.default_rng(5)
    a = rng.normal(size=(6, 6))
    clone_joint = a @ a.T * 1e-2
    clones = [PoseClone(k, PoseEstimate(0.0, 0.0, 0.0, 0.0, clone_joint[3 * k:3 * k + 3,
                                                                        3 * k:3 * k + 3]))
              for k in (0, 1)]
    compass_var = math.radians(0.5) ** 2
    links = [ViewLink(clones[0], PoseEstimate(0.0, 0.1, -0.2, 0.0, np.eye(3)), False),
             ViewLink(clones[1], PoseEstimate(0.0, 0.0, 0.0, 0.3,
                                              np.diag([1.0, 1.0, compass_var])), True)]
    joint = joint_view_covariance(clone_joint, links)
    to_deg = -180.0 / math.pi
    # view 1: the clone's block plus its offset's outer product; its cross terms with view
    # 2's position are the filter's, with view 2's (compass) heading none
    np.testing.assert_allclose(joint[:2, :2], clone_joint[:2, :2] + np.outer([0.1, -0.2],
                                                                              [0.1, -0.2]))
    np.testing.assert_allclose(joint[:2, 3:5], clone_joint[:2, 3:5])
    assert np.all(joint[5, :5] == 0.0)
    assert joint[5, 5] == pytest.approx(compass_var * to_deg ** 2)
    assert np.all(np.linalg.eigvalsh(joint) >= -1e-15)
