"""Waypoint controller (eqs. 3.11-3.16) and the open-loop manoeuvre, alone and in the sim."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from config.compose import load_controller_config, load_manoeuvre_config
from config.errors import InputError, validate
from nav.control import (
    STOP,
    ControllerConfig,
    ManoeuvreConfig,
    Mode,
    OpenLoopManoeuvre,
    Phase,
    WaypointController,
    heading_error_deg,
    heading_to_waypoint_deg,
    wheel_efforts,
)
from nav.frames import heading_deg_to_yaw_rad, heading_difference_deg
from nav.odometry import EncoderOdometry, OdometryParams, integrate_pose
from nav.samples import PoseEstimate
from robot.sim import SimulatedRobot
from robot.sim_config import SimConfig

SQUARE = [(0.0, 6.0), (6.0, 6.0), (6.0, 0.0), (0.0, 0.0)]


def _pose(x: float, y: float, heading_deg: float, t_s: float = 0.0) -> PoseEstimate:
    return PoseEstimate(t_s, x, y, float(heading_deg_to_yaw_rad(heading_deg)))


def _toward(heading_deg: float, distance_m: float = 10.0) -> tuple[float, float]:
    rad = math.radians(heading_deg)
    return distance_m * math.sin(rad), distance_m * math.cos(rad)


# ---- pure pieces -----------------------------------------------------------------------------

def test_heading_to_waypoint_is_clockwise_from_north():
    assert heading_to_waypoint_deg(0, 0, 0, 5) == pytest.approx(0.0)
    assert heading_to_waypoint_deg(0, 0, 5, 0) == pytest.approx(90.0)
    assert heading_to_waypoint_deg(1, 1, 1, -4) == pytest.approx(180.0)
    assert heading_to_waypoint_deg(0, 0, -5, 0) == pytest.approx(270.0)


def test_170_to_bearing_minus_170_turns_the_short_way_clockwise():
    assert heading_error_deg(-170.0, 170.0) == pytest.approx(20.0)
    ctrl = WaypointController(ControllerConfig(), [_toward(190.0)])
    out = ctrl.update(_pose(0.0, 0.0, 170.0), 0.0)
    assert out.mode is Mode.DRIVE
    assert out.desired_heading_deg == pytest.approx(190.0)
    assert out.heading_error_deg == pytest.approx(20.0)
    assert out.command.left > out.command.right  # right turn: left wheel faster


def test_short_way_turn_in_the_simulator():
    """Closed loop: the heading goes 170 -> 190 through 180, never down through 0."""
    sim = SimulatedRobot(SimConfig().with_changes(initial={"heading_deg": 170.0},
                                                  terrain={"slip": "none"}))
    ctrl = WaypointController(ControllerConfig(), [_toward(190.0, 20.0)])
    turned = []
    for _ in range(250):
        out = ctrl.update(sim.truth_pose(), sim.now_s())
        sim.command(out.command)
        sim.step(0.02)
        turned.append(heading_difference_deg(sim.truth.heading_deg, 170.0))
    assert min(turned) > -1.0          # never turned left (the long way)
    assert max(turned) > 19.0          # reached the new heading
    assert max(turned) < 25.0          # without a big overshoot


@settings(max_examples=200, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-180.0, 180.0), st.floats(0.001, 0.1),
       st.floats(0.05, 1.0))
def test_wheel_efforts_saturate_and_turn_toward_the_error(drive, error, gain, max_diff):
    cmd = wheel_efforts(drive, error, gain, max_diff)
    assert -1.0 <= cmd.left <= 1.0 and -1.0 <= cmd.right <= 1.0
    expected_diff = min(max_diff, gain * abs(error))
    # The differential survives saturation; the drive gives way.
    assert (cmd.left - cmd.right) / 2.0 == pytest.approx(math.copysign(expected_diff, error),
                                                         abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 360.0), st.floats(-179.0, 179.0))
def test_controller_turns_the_short_way_from_any_heading(heading, offset):
    """Whatever the headings, the commanded turn has the sign of the wrapped error."""
    ctrl = WaypointController(ControllerConfig(), [_toward(heading + offset, 30.0)])
    out = ctrl.update(_pose(0.0, 0.0, heading), 0.0)
    assert -180.0 < out.heading_error_deg <= 180.0
    assert out.heading_error_deg == pytest.approx(offset, abs=1e-6)
    if abs(offset) > 0.5:
        assert (out.command.left > out.command.right) == (offset > 0)


def test_equations_3_14_to_3_16_below_saturation():
    cfg = ControllerConfig(gain_per_deg=0.01, drive_effort=0.5, slow_radius_m=0.0)
    ctrl = WaypointController(cfg, [_toward(10.0, 50.0)])
    out = ctrl.update(_pose(0.0, 0.0, 0.0), 0.0)
    drive = 0.5 * (1.0 - 10.0 / cfg.turn_in_place_deg)
    assert out.command.left == pytest.approx(drive + 0.1)   # drive - differential, diff = -0.1
    assert out.command.right == pytest.approx(drive - 0.1)


def test_large_error_turns_in_place_with_hysteresis():
    cfg = ControllerConfig(turn_in_place_deg=60.0, resume_drive_deg=20.0)
    ctrl = WaypointController(cfg, [(0.0, -10.0)])  # behind the robot
    out = ctrl.update(_pose(0.0, 0.0, 0.0), 0.0)
    assert out.mode is Mode.TURN_IN_PLACE
    assert out.command.left == pytest.approx(-out.command.right)
    # Still turning in place at 40 deg (above resume_drive_deg) ...
    assert ctrl.update(_pose(0.0, 0.0, 140.0), 0.0).mode is Mode.TURN_IN_PLACE
    # ... driving again below it, and not turning in place at 40 deg afterwards.
    assert ctrl.update(_pose(0.0, 0.0, 170.0), 0.0).mode is Mode.DRIVE
    assert ctrl.update(_pose(0.0, 0.0, 140.0), 0.0).mode is Mode.DRIVE


def test_slows_down_near_the_waypoint():
    cfg = ControllerConfig(slow_radius_m=3.0, arrival_radius_m=0.5)
    far = WaypointController(cfg, [(0.0, 10.0)]).update(_pose(0.0, 0.0, 0.0), 0.0)
    near = WaypointController(cfg, [(0.0, 10.0)]).update(_pose(0.0, 8.5, 0.0), 0.0)
    assert far.command.left == pytest.approx(cfg.drive_effort)
    assert near.command.left == pytest.approx(cfg.drive_effort * 1.5 / 3.0)
    nearer = WaypointController(cfg, [(0.0, 10.0)]).update(_pose(0.0, 9.4, 0.0), 0.0)
    assert nearer.command.left == pytest.approx(cfg.min_drive_effort)


def test_arrival_inside_radius_and_sequencing():
    ctrl = WaypointController(ControllerConfig(arrival_radius_m=1.0), [(0.0, 5.0), (5.0, 5.0)])
    out = ctrl.update(_pose(0.0, 0.0, 0.0, 0.0), 0.0)
    assert out.waypoint_index == 0 and out.arrival is None
    out = ctrl.update(_pose(0.0, 4.2, 0.0, 1.0), 1.0)
    assert out.arrival is not None and out.arrival.reason == "radius"
    assert out.arrival.index == 0 and out.waypoint_index == 1
    assert out.desired_heading_deg == pytest.approx(heading_to_waypoint_deg(0, 4.2, 5, 5))
    out = ctrl.update(_pose(4.5, 5.0, 90.0, 2.0), 2.0)
    assert out.mode is Mode.FINISHED and out.command == STOP and ctrl.finished
    assert [a.index for a in ctrl.arrivals] == [0, 1]
    assert ctrl.update(_pose(0.0, 0.0, 0.0, 3.0), 3.0).command == STOP


def test_several_waypoints_inside_the_radius_at_once():
    ctrl = WaypointController(ControllerConfig(), [(0.0, 0.3), (0.3, 0.3), (0.0, 8.0)])
    out = ctrl.update(_pose(0.0, 0.0, 0.0), 0.0)
    assert out.waypoint_index == 2 and [a.index for a in ctrl.arrivals] == [0, 1]


def _drive_past(ctrl: WaypointController, x_m: float) -> list:
    outs = []
    for i, y in enumerate([7.0, 8.0, 9.0, 9.9, 10.1, 11.0]):
        outs.append(ctrl.update(_pose(x_m, y, 0.0, float(i)), float(i)))
    return outs


def test_crossing_the_finish_line_counts_as_arrival():
    cfg = ControllerConfig(arrival_radius_m=1.0)
    ctrl = WaypointController(cfg, [(0.0, 10.0), (0.0, 20.0)], start_en=(0.0, 0.0))
    outs = _drive_past(ctrl, x_m=2.0)  # misses the 1 m radius by 1 m
    arrived = [o.arrival for o in outs if o.arrival is not None]
    assert len(arrived) == 1 and arrived[0].reason == "finish_line"
    assert arrived[0].index == 0 and arrived[0].distance_m > 1.0
    assert outs[4].arrival is arrived[0]  # exactly when y went past 10
    assert outs[-1].waypoint_index == 1


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 360.0), st.floats(3.0, 50.0), st.floats(-4.9, 4.9),
       st.floats(0.05, 0.5))
def test_finish_line_fires_once_whatever_the_leg(bearing, length, lateral, step_m):
    """Driving parallel to any leg, offset sideways, arrival happens exactly once, at the
    first pose past the line through the waypoint."""
    ux, uy = math.sin(math.radians(bearing)), math.cos(math.radians(bearing))
    wp = (length * ux, length * uy)
    cfg = ControllerConfig(arrival_radius_m=0.01, max_pose_age_s=1e9)
    ctrl = WaypointController(cfg, [wp], start_en=(0.0, 0.0))
    offset = (lateral * uy, -lateral * ux)  # perpendicular to the leg
    arrivals = []
    for k in range(int((length + 2.0) / step_m)):
        along = k * step_m
        x, y = along * ux + offset[0], along * uy + offset[1]
        out = ctrl.update(_pose(x, y, bearing, float(k)), float(k))
        if out.arrival is not None:
            arrivals.append((along, out.arrival))
    assert len(arrivals) == 1
    along, arrival = arrivals[0]
    if abs(lateral) > cfg.arrival_radius_m:
        assert arrival.reason == "finish_line"
        assert length - 1e-6 <= along < length + step_m + 1e-6


def test_without_finish_line_or_too_far_aside_the_robot_turns_back():
    for cfg, x_m in ((ControllerConfig(finish_line=False), 2.0),
                     (ControllerConfig(finish_line_half_width_m=3.0), 4.0)):
        ctrl = WaypointController(cfg, [(0.0, 10.0)], start_en=(0.0, 0.0))
        outs = _drive_past(ctrl, x_m=x_m)
        assert all(o.arrival is None for o in outs)
        assert outs[-1].waypoint_index == 0
        assert abs(outs[-1].heading_error_deg) > 90.0  # it would go back to the waypoint


def test_stale_pose_stops_and_fresh_pose_resumes():
    cfg = ControllerConfig(max_pose_age_s=0.5)
    ctrl = WaypointController(cfg, [(0.0, 10.0)])
    assert ctrl.update(_pose(0.0, 0.0, 0.0, t_s=10.0), 10.2).mode is Mode.DRIVE
    out = ctrl.update(_pose(0.0, 0.0, 0.0, t_s=10.0), 10.8)
    assert out.mode is Mode.STALE and out.command == STOP and ctrl.stale_count == 1
    assert ctrl.update(_pose(0.0, 0.1, 0.0, t_s=10.8), 10.8).mode is Mode.DRIVE


@pytest.mark.parametrize("bad", [
    PoseEstimate(0.0, math.nan, 0.0, 0.0),
    PoseEstimate(0.0, 0.0, math.inf, 0.0),
    PoseEstimate(0.0, 0.0, 0.0, math.nan),
    PoseEstimate(math.nan, 0.0, 0.0, 0.0),
])
def test_non_finite_pose_stops(bad):
    ctrl = WaypointController(ControllerConfig(), [(0.0, 10.0)])
    out = ctrl.update(bad, 0.0)
    assert out.mode is Mode.INVALID and out.command == STOP and ctrl.invalid_count == 1
    assert ctrl.update(_pose(0.0, 0.0, 0.0), math.nan).mode is Mode.INVALID
    assert not ctrl.arrivals


@pytest.mark.parametrize("route", [[], [(0.0, math.nan)], [(1.0, 2.0, 3.0)]])
def test_bad_route_is_an_input_error(route):
    with pytest.raises(InputError, match="route.waypoints"):
        WaypointController(ControllerConfig(), route)


@pytest.mark.parametrize(("data", "field"), [
    ({"gain_per_deg": 0.0}, "gain_per_deg"),
    ({"arrival_radius_m": -1.0}, "arrival_radius_m"),
    ({"max_pose_age_s": math.nan}, "max_pose_age_s"),
    ({"drive_effort": 1.5}, "drive_effort"),
    ({"gain": 0.1}, "gain"),
    ({"resume_drive_deg": 90.0, "turn_in_place_deg": 45.0}, "resume_drive_deg"),
])
def test_bad_controller_config_names_the_field(data, field):
    with pytest.raises(InputError, match=field):
        validate(ControllerConfig, data, "control.yaml")


def test_shipped_control_config_loads_and_bad_file_names_field(tmp_path):
    assert load_controller_config().arrival_radius_m == 1.0
    assert load_manoeuvre_config().distance_m > 0
    path = tmp_path / "control.yaml"
    path.write_text("control:\n  gain_per_deg: -0.1\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"control\.yaml: gain_per_deg"):
        load_controller_config(path)


# ---- closed loop in the simulator -----------------------------------------------------------

def _fly_route(sim: SimulatedRobot, ctrl: WaypointController, pose_fn, t_max_s: float):
    truth_at_arrival = []
    while not ctrl.finished and sim.now_s() < t_max_s:
        out = ctrl.update(pose_fn(), sim.now_s())
        if out.arrival is not None:
            truth_at_arrival.append((out.arrival, sim.truth))
        sim.command(out.command)
        sim.step(0.02)
    return truth_at_arrival


@pytest.mark.parametrize("slip", ["none", "high"])
def test_square_route_on_the_truth(slip):
    sim = SimulatedRobot(SimConfig().with_changes(terrain={"slip": slip}), seed=1)
    ctrl = WaypointController(ControllerConfig(), SQUARE)
    arrivals = _fly_route(sim, ctrl, sim.truth_pose, 120.0)
    assert ctrl.finished and [a.index for a, _ in arrivals] == [0, 1, 2, 3]
    for arrival, truth in arrivals:
        wx, wy = SQUARE[arrival.index]
        assert math.hypot(truth.x_m - wx, truth.y_m - wy) <= 1.0 + 1e-9


def test_square_route_on_gps_and_compass():
    """Closed loop on the raw sensors: latest GPS fix + the latest compass heading,
    turned from magnetic to grid (declination, convergence), as a gps_compass source does."""
    sim = SimulatedRobot(SimConfig(), seed=2)
    ctrl = WaypointController(ControllerConfig(), SQUARE)
    state = {"xy": None, "yaw": None, "t": -1.0}
    decl = sim.config.compass.declination_deg

    def pose() -> PoseEstimate:
        for fix in sim.read_gps():
            state["xy"], state["t"] = sim.local_from_latlon(fix.lat_deg, fix.lon_deg), fix.t_s
        for reading in sim.read_compass():
            grid_deg = reading.heading_deg + decl - sim.convergence_deg
            state["yaw"] = float(heading_deg_to_yaw_rad(grid_deg))
        return PoseEstimate(state["t"], *state["xy"], state["yaw"])

    arrivals = _fly_route(sim, ctrl, pose, 150.0)
    assert ctrl.finished and [a.index for a, _ in arrivals] == [0, 1, 2, 3]
    for arrival, truth in arrivals:
        wx, wy = SQUARE[arrival.index]
        # 1 m radius on the estimate, plus GPS error (sigma ~0.4 m per axis)
        assert math.hypot(truth.x_m - wx, truth.y_m - wy) < 2.5


# ---- open-loop manoeuvre --------------------------------------------------------------------

def _odometry_for(sim: SimulatedRobot) -> EncoderOdometry:
    g = sim.config.robot
    return EncoderOdometry(OdometryParams(g.wheel_diameter_m, g.counts_per_rev, g.gear_ratio,
                                          g.track_width_m, counter_bits=g.counter_bits))


def _run_manoeuvre(sim: SimulatedRobot, cfg: ManoeuvreConfig):
    """Drive the manoeuvre on encoder dead reckoning; return (manoeuvre, phases, truth0)."""
    odo = _odometry_for(sim)
    start = sim.truth
    x, y, yaw = start.x_m, start.y_m, start.yaw_rad
    t = 0.0
    man = OpenLoopManoeuvre(cfg)
    phases = []
    while not man.done and sim.now_s() < 120.0:
        for reading in sim.read_encoders():
            step = odo.update(reading)
            if step is not None:
                x, y, yaw = integrate_pose(x, y, yaw, step)
            t = reading.t_s
        out = man.update(PoseEstimate(t, x, y, yaw), sim.now_s())
        if not phases or phases[-1] != out.phase:
            phases.append(out.phase)
        sim.command(out.command)
        sim.step(0.02)
    return man, phases, start


def test_open_loop_manoeuvre_phases_and_result_without_slip():
    sim = SimulatedRobot(SimConfig().with_changes(terrain={"slip": "none"}), seed=0)
    man, phases, start = _run_manoeuvre(sim, ManoeuvreConfig(turn_deg=90.0, distance_m=4.0))
    assert phases == [Phase.TURN, Phase.DRIVE, Phase.TURN_BACK, Phase.SETTLE, Phase.DONE]
    result = man.result
    assert result is not None
    assert result.baseline_m == pytest.approx(4.0, abs=0.05)
    assert result.heading_change_deg == pytest.approx(0.0, abs=1.5)
    # No slip: odometry is the truth; the robot went ~4 m east and faces north again.
    truth = sim.truth
    assert truth.x_m - start.x_m == pytest.approx(4.0, abs=0.1)
    assert abs(truth.y_m - start.y_m) < 0.15
    assert abs(heading_difference_deg(truth.heading_deg, start.heading_deg)) < 1.5


def test_open_loop_manoeuvre_under_slip_overestimates_the_baseline():
    """The thesis's Table 6.1 finding: on grass the encoders think the robot went further."""
    sim = SimulatedRobot(SimConfig().with_changes(terrain={"slip": "high"}), seed=4)
    man, _, start = _run_manoeuvre(sim, ManoeuvreConfig(turn_deg=-60.0, distance_m=5.0))
    assert man.result is not None and man.result.baseline_m == pytest.approx(5.0, abs=0.05)
    true_baseline = math.hypot(sim.truth.x_m - start.x_m, sim.truth.y_m - start.y_m)
    assert true_baseline < 4.9


def test_manoeuvre_holds_on_stale_pose_and_turn_back_override():
    cfg = ManoeuvreConfig(turn_deg=30.0, distance_m=1.0, turn_back_deg=10.0)
    man = OpenLoopManoeuvre(cfg)
    out = man.update(_pose(0.0, 0.0, 0.0, t_s=0.0), 0.0)
    assert out.phase is Phase.TURN and out.command.left > out.command.right  # clockwise
    held = man.update(_pose(0.0, 0.0, 5.0, t_s=0.0), 2.0)
    assert held.held and held.command == STOP and held.phase is Phase.TURN
    assert man.update(_pose(0.0, 0.0, 30.0, 2.0), 2.0).phase is Phase.DRIVE
    out = man.update(_pose(0.5, 0.0 + 1.0, 30.0, 3.0), 3.0)
    assert out.phase is Phase.TURN_BACK
    # turn_back_deg = 10: the final heading is 40, so at 30 it turns further clockwise.
    assert out.command.left > out.command.right
    assert man.update(_pose(0.5, 1.0, 40.0, 4.0), 4.0).phase is Phase.SETTLE
    done = man.update(_pose(0.5, 1.0, 40.0, 5.0), 5.0)
    assert done.phase is Phase.DONE and done.result is not None
    assert done.result.heading_change_deg == pytest.approx(40.0)
    assert done.result.baseline_m == pytest.approx(math.hypot(0.5, 1.0))


def test_bad_manoeuvre_config_names_the_field():
    with pytest.raises(InputError, match="distance_m"):
        validate(ManoeuvreConfig, {"turn_deg": 90.0, "distance_m": 0.0}, "control.yaml")
    with pytest.raises(InputError, match="turn_deg"):
        validate(ManoeuvreConfig, {"turn_deg": 270.0, "distance_m": 2.0}, "control.yaml")
