"""Replay reproduces a mission from its event stream, and --set changes it."""

from __future__ import annotations

import pytest

from robot.mission import MemorySink, Mission
from robot.mission_sim import build_sim
from robot.replay import replay_events
from tools.run import load_settings


@pytest.fixture(scope="module")
def logged_run():
    settings = load_settings(overrides=["sim.seed=11"])
    rig = build_sim(settings)
    sink = MemorySink()
    outcome = Mission(settings, rig.robot, rig.camera, rig.pacer, sink=sink,
                      truth=rig.truth_pose_utm, truth_target=rig.target_utm).run()
    assert outcome.status == "ok", outcome.reason
    return outcome, sink.events


def test_replay_reproduces_the_logged_result(logged_run) -> None:
    outcome, events = logged_run
    replay = replay_events(events, "mem")
    assert replay.matches, replay.differences
    assert replay.max_difference <= 1e-9
    assert replay.result["easting"] == outcome.core.latest.data["easting"]
    assert replay.result["error_m"] < 2.0
    assert replay.locates == len(outcome.core.results)


def test_replay_with_other_settings_differs(logged_run) -> None:
    _, events = logged_run
    replay = replay_events(events, "mem", [("nav.source", "gps_compass")])
    assert replay.result is not None
    assert not replay.matches
    assert "easting" in replay.differences or "northing" in replay.differences


def test_replay_of_a_cut_stream_still_gives_what_it_can(logged_run) -> None:
    _, events = logged_run
    locate_at = [i for i, e in enumerate(events) if e[0] == "/vision/locate"]
    replay = replay_events(events[: locate_at[0] + 1], "cut")
    assert replay.result is not None
    replay = replay_events(events[: len(events) // 4], "cut")
    assert replay.result is None and replay.logged is None
