"""The mission daemon on the simulated robot, in simulated time: whole missions closed and
open loop, and every fail-safe (the motors must be stopped, the reason given)."""

from __future__ import annotations

import math

import pytest

from robot.mission import EXIT_INCOMPLETE, DiscardSink, MemorySink, Mission, MissionInterrupted
from robot.mission_report import build_result
from robot.mission_sim import FaultyBackend, build_sim
from tools.run import load_settings


def _run(overrides=(), silent=None, camera=None, pacer_hook=None, sink=None):
    settings = load_settings(overrides=list(overrides))
    rig = build_sim(settings)
    backend = FaultyBackend(rig.robot, silent)
    pacer = rig.pacer
    if pacer_hook is not None:
        inner = pacer

        class HookPacer:
            def wait(self, dt_s: float) -> None:
                pacer_hook(rig.robot.now_s())
                inner.wait(dt_s)

        pacer = HookPacer()
    sink = sink if sink is not None else MemorySink()
    mission = Mission(settings, backend, camera or rig.camera, pacer, sink=sink,
                      truth=rig.truth_pose_utm, truth_target=rig.target_utm)
    outcome = mission.run()
    result = build_result(outcome, __import__("pathlib").Path("unused"), rig.target_utm)
    return outcome, result, backend, sink


def _moving_after(drive_log, t_s):
    """Commands with a non-zero effort sent after t_s."""
    return [c for c in drive_log if c[0] > t_s + 1e-9 and (c[1] != 0.0 or c[2] != 0.0)]


@pytest.fixture(scope="module")
def closed_loop():
    return _run(["sim.seed=3"])


def test_closed_loop_mission_locates_the_target_inside_its_ellipse(closed_loop) -> None:
    outcome, result, backend, sink = closed_loop
    assert outcome.status == "ok", outcome.reason
    assert outcome.exit_code == 0
    assert result["views"] >= 2
    assert result["ellipse_95"]["semi_major_m"] <= 2.5
    assert result["inside_ellipse_95"], (result["error_m"], result["ellipse_95"])
    assert result["error_m"] < 2.0
    # the motors are stopped at the end, and every transition has its reason
    assert backend.drive_log[-1][1:] == (0.0, 0.0)
    states = [t.state for t in outcome.transitions]
    assert states[:3] == ["wait_ready", "settle", "plan"]
    assert "drive" in states and states[-1] == "done"
    assert all(t.reason for t in outcome.transitions)
    # the plan reports a predicted ellipse next to the achieved one
    plan = result["plans"][0]
    assert plan["achieved_semi_major_m"] is not None
    assert 0.5 < plan["predicted_semi_major_m"] / plan["achieved_semi_major_m"] < 2.0


def test_closed_loop_mission_logs_every_input_in_order(closed_loop) -> None:
    outcome, result, backend, sink = closed_loop
    topics = [topic for topic, _, _ in sink.events]
    assert topics[0] == "/mission/config"
    for topic in ("/sensors/gps", "/sensors/compass", "/sensors/encoders", "/camera/image",
                  "/control/command", "/nav/pose", "/vision/detection", "/vision/locate",
                  "/mission/state"):
        assert topic in topics, topic
    # samples of each sensor go out in time order
    for topic in ("/sensors/gps", "/sensors/compass", "/sensors/encoders"):
        times = [t for name, t, _ in sink.events if name == topic]
        assert times == sorted(times)
    assert topics.count("/camera/image") == outcome.core.captures
    # the detector's compile (vision.detect.warm_up) is logged before any motor command
    # and the first frame, with its seconds
    warm = topics.index("/mission/warm_up")
    assert warm < topics.index("/control/command") and warm < topics.index("/camera/image")
    assert sink.events[warm][2]["seconds"] >= 0.0


def test_a_mission_that_keeps_no_log_decides_the_same(closed_loop) -> None:
    # DiscardSink (bench accuracy's missions) skips the per-tick records; the daemon never
    # reads its sink, so every command, transition, view and the result are the same.
    outcome, result, backend, sink = closed_loop
    quiet, quiet_result, quiet_backend, _ = _run(["sim.seed=3"], sink=DiscardSink())
    assert quiet_backend.drive_log == backend.drive_log
    assert [(t.t_s, t.state, t.reason) for t in quiet.transitions] == \
        [(t.t_s, t.state, t.reason) for t in outcome.transitions]
    assert quiet.core.views == outcome.core.views
    assert quiet.path == outcome.path and quiet.truth_path == outcome.truth_path
    assert quiet_result == result
    # and the logged run did write its per-tick records
    assert sum(topic == "/nav/pose" for topic, _, _ in sink.events) > 100


def test_open_loop_mission_locates_the_target_inside_its_ellipse() -> None:
    outcome, result, backend, _ = _run(["sim.seed=4", "mission.mode=open_loop"])
    assert outcome.status == "ok", outcome.reason
    assert any(t.state == "manoeuvre" for t in outcome.transitions)
    assert not any(t.state == "drive" for t in outcome.transitions)
    assert result["inside_ellipse_95"], (result["error_m"], result["ellipse_95"])


def test_target_to_the_side_is_found_by_turning() -> None:
    outcome, result, _, _ = _run(["sim.seed=5", "mission.simulation.target_east_m=-15",
                                  "mission.simulation.target_north_m=12",
                                  "mission.tolerance_m=10"])
    assert outcome.status == "ok", outcome.reason
    reasons = " ".join(t.reason for t in outcome.transitions)
    assert "searching" in reasons
    assert result["inside_ellipse_95"]


def test_target_never_found_ends_with_its_reason() -> None:
    # behind the robot, and the search may only turn 60 degrees
    outcome, result, backend, _ = _run(["mission.simulation.target_east_m=0",
                                        "mission.simulation.target_north_m=-20",
                                        "mission.search.max_turn_deg=60"])
    assert outcome.status == "failed"
    assert outcome.exit_code == EXIT_INCOMPLETE
    assert "target not found" in outcome.reason and "60 deg" in outcome.reason
    assert outcome.core.captures == 3
    assert "easting" not in result and result["views"] == 0
    assert backend.drive_log[-1][1:] == (0.0, 0.0)


@pytest.mark.parametrize("sensor,timeout_key", [("compass", "compass_timeout_s"),
                                                ("encoders", "encoders_timeout_s"),
                                                ("gps", "gps_timeout_s")])
def test_a_silent_sensor_stops_the_motors_within_its_timeout(sensor, timeout_key) -> None:
    silent_from = 6.0  # while driving to view 2
    outcome, _, backend, _ = _run(["sim.seed=1"], silent={sensor: silent_from})
    assert outcome.status == "failed"
    assert f"sensor lost: {sensor} silent" in outcome.reason
    timeout = getattr(load_settings().mission.failsafe, timeout_key)
    assert _moving_after(backend.drive_log, silent_from)  # it was driving when it went silent
    # no effort later than the timeout plus 0.5 s, and the last command is a stop
    assert not _moving_after(backend.drive_log, silent_from + timeout + 0.5)
    assert backend.drive_log[-1][1:] == (0.0, 0.0)
    assert outcome.t_end_s <= silent_from + timeout + 0.5


def test_a_stale_pose_stops_the_motors() -> None:
    # GPS + compass navigation has no pose without fixes: it goes stale before the GPS
    # timeout (1 s < 2.5 s)
    outcome, _, backend, _ = _run(["sim.seed=1", "nav.source=gps_compass",
                                   "sim.gps.dropouts=[[6.0, 60.0]]"])
    assert outcome.status == "failed"
    assert outcome.reason.startswith("stale pose"), outcome.reason
    assert not _moving_after(backend.drive_log, 6.0 + 1.0 + 0.5 + 0.5)


def test_leaving_the_geofence_stops_the_motors() -> None:
    outcome, _, backend, _ = _run(["mission.baseline.mode=waypoints",
                                   "mission.baseline.waypoints=[[0.0, -30.0]]",
                                   "mission.failsafe.geofence_radius_m=8"])
    assert outcome.status == "failed"
    assert outcome.reason.startswith("left the geofence"), outcome.reason
    t_fail = outcome.t_end_s
    assert not _moving_after(backend.drive_log, t_fail)
    truth = outcome.truth_path[-1]
    start = outcome.truth_path[0]
    assert 7.0 < math.hypot(truth[1] - start[1], truth[2] - start[2]) < 10.0


def test_a_signal_stops_the_motors_and_reports_interrupted() -> None:
    def hook(t_s: float) -> None:
        if t_s >= 5.0:
            raise MissionInterrupted(15)

    outcome, result, backend, sink = _run(["sim.seed=2"], pacer_hook=hook)
    assert outcome.status == "interrupted" and outcome.exit_code == 143
    assert backend.drive_log[-1][1:] == (0.0, 0.0)
    assert result["status"] == "interrupted"
    assert [p for topic, _, p in sink.events if topic == "/control/command"][-1]["left"] == 0.0


def test_an_unexpected_error_stops_the_motors_first() -> None:
    class BrokenCamera:
        def capture(self, timeout_s: float = 5.0):
            raise RuntimeError("camera fell off")

    outcome, result, backend, _ = _run(camera=BrokenCamera())
    assert outcome.status == "error" and outcome.exit_code == 1
    assert "camera fell off" in outcome.reason
    assert backend.drive_log[-1][1:] == (0.0, 0.0)


class _BacklogBackend(FaultyBackend):
    """Live drivers' view of a slow start: each sensor's first read also returns what its
    reader queued before the mission's clock started (while the detector compiled)."""

    def __init__(self, backend, backlog: dict[str, list]) -> None:
        super().__init__(backend)
        self.backlog = backlog

    def _with_backlog(self, sensor: str, fresh: list) -> list:
        return [*self.backlog.pop(sensor, []), *fresh]

    def read_gps(self):
        return self._with_backlog("gps", super().read_gps())

    def read_compass(self):
        return self._with_backlog("compass", super().read_compass())

    def read_encoders(self):
        return self._with_backlog("encoders", super().read_encoders())


def test_samples_queued_before_the_start_are_not_the_missions(closed_loop) -> None:
    # A minute of samples stamped before the clock starts, from somewhere else (20 m
    # north, facing south, the wheels turned): the mission must decide exactly as without
    # them, and count them in the log.
    from nav.geodesy import utm_to_latlon
    from nav.samples import CompassReading, EncoderReading, GpsFix

    settings = load_settings(overrides=["sim.seed=3"])
    rig = build_sim(settings)
    lat, lon = utm_to_latlon(rig.robot.origin_en[0], rig.robot.origin_en[1] + 20.0,
                             rig.robot.zone)
    backlog = {
        "gps": [GpsFix(-60.0 + 0.5 * k, lat, lon, 0.0, 2, 9, 0.9) for k in range(120)],
        "compass": [CompassReading(-60.0 + 0.05 * k, 180.0) for k in range(1200)],
        "encoders": [EncoderReading(-60.0 + 0.02 * k, 40 * k, -40 * k) for k in range(3000)],
    }
    backend = _BacklogBackend(rig.robot, backlog)
    sink = MemorySink()
    mission = Mission(settings, backend, rig.camera, rig.pacer, sink=sink,
                      truth=rig.truth_pose_utm, truth_target=rig.target_utm)
    outcome = mission.run()
    clean, _, clean_backend, clean_sink = closed_loop
    assert outcome.status == clean.status == "ok", outcome.reason
    assert backend.drive_log == clean_backend.drive_log
    assert outcome.core.views == clean.core.views
    assert mission.samples_before_start == 4320
    dropped = [p for topic, _, p in sink.events if topic == "/mission/before_start"]
    assert [(d["samples"], d["oldest_s"]) for d in dropped] == [(4320, -60.0)]
    # no sample before the start reaches the log (replay feeds what the daemon fed)
    assert min(t for topic, t, _ in sink.events if topic.startswith("/sensors/")) >= 0.0
    assert [(topic, t) for topic, t, _ in sink.events if topic != "/mission/before_start"] \
        == [(topic, t) for topic, t, _ in clean_sink.events]
