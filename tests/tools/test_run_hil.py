"""`avloc run --hil`: the whole mission through the hardware-in-the-loop rig (avloc's real
serial drivers on ptys, the camera over MJPEG), with faults injected on the wire, and
SIGTERM in the middle of a drive.

Both are `slow` (a rig and a daemon process each: 20-60 s of wall time here). Both run
the rig at time scale 1: at a higher rate every scheduling stall of a loaded machine
counts that many times longer in simulated seconds. The fault mission's fail-safe
timeouts are generous but real (seconds, not minutes): on the shared 2-core machine at a
load of 6-10 the encoder stream through the ptys has measured gaps up to 0.48 s (at ~20,
0.57 s) with the robot healthy, the CPU starvation of the driver threads, not the rig.
"""

from __future__ import annotations

import importlib.util
import json
import signal
from pathlib import Path

import pytest

from tests.tools.run_process import start_run, stop, wait_for_progress
from tools import cli

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("robot.camera") is None or importlib.util.find_spec("robot.mjpeg")
    is None, reason="the rig's camera (robot/camera.py, robot/mjpeg.py) is not in this build")

# Generous-but-real fail-safes for a loaded machine (the defaults are for hardware).
LOADED_MACHINE = ["--set", "mission.failsafe.encoders_timeout_s=2.0",
                  "--set", "mission.failsafe.compass_timeout_s=2.5",
                  "--set", "mission.failsafe.gps_timeout_s=4.0",
                  "--set", "mission.failsafe.pose_timeout_s=2.0"]


def test_the_drivers_open_the_rigs_stable_links(monkeypatch, tmp_path: Path) -> None:
    # Not the rig's /dev/pts/N: after an injected unplug that number is free for any
    # process, and a driver reopening it reads a stranger (three concurrent faulted
    # missions swapped compass and GPS streams that way).
    import argparse

    import robot.mission_hw
    import robot.serial_backend
    from tools import run

    links = {name: str(tmp_path / name) for name in ("gps", "compass", "motors")}
    ends = {"gps": "/dev/pts/90", "compass": "/dev/pts/91", "motors": "/dev/pts/92",
            "camera": "mjpeg://127.0.0.1:1/", "links": links,
            "utm": {"origin_easting_m": 0.0, "origin_northing_m": 0.0},
            "target": {"east_m": 3.0, "north_m": 12.0, "up_m": 0.5}}
    monkeypatch.setattr(run, "_start_rig", lambda args, settings, run_dir: (None, ends))
    monkeypatch.setattr(run, "_stop_rig", lambda proc: None)

    class FakeSource:
        def close(self) -> None:
            pass

    monkeypatch.setattr(robot.mission_hw, "open_camera_source", lambda spec: FakeSource())
    opened: list[tuple] = []

    class Refused(Exception):
        pass

    class RecordingRobot:
        def __init__(self, gps, compass, motors, **kwargs) -> None:
            opened.append((gps, compass, motors))
            raise Refused

    monkeypatch.setattr(robot.serial_backend, "SerialRobot", RecordingRobot)
    args = argparse.Namespace(sim=False, hil=1.0, gps=None, compass=None, motors=None,
                              mavlink=None, camera=None)
    with pytest.raises(Refused):
        run.open_backend(args, run.load_settings(), tmp_path)
    assert opened == [(links["gps"], links["compass"], links["motors"])]


@pytest.mark.slow
def test_mission_through_the_rig_with_faults_completes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "hil"
    code = cli.main([
        "run", "--hil", "1", "--seed", "1", "--json", "--out", str(out),
        "--target-east", "3", "--target-north", "12", "--set", "mission.tolerance_m=30",
        "--set", "mission.report.plot=false", *LOADED_MACHINE,
        "--hil-option=--gps-garbage=0.05", "--hil-option=--compass-garbage=0.05",
        "--hil-option=--compass-bad-checksum=0.05", "--hil-option=--gps-drop=0.05",
        "--hil-option=--gps-dropout=6:1", "--hil-option=--unplug=compass:3:0.5",
        "--hil-option=--unplug=gps:9:1", "--hil-option=--motors-lost-reply=0.02",
        "--hil-option=--motors-bad-crc=0.02"])
    captured = capsys.readouterr()
    # (the mission's status line is on stdout: a failure says why the mission ended)
    assert code == 0, captured.err + captured.out[-3000:]
    result = json.loads(captured.out)
    assert result["status"] == "ok", result["reason"]
    assert result["views"] >= 2
    # One run's error against its 95 % ellipse is a 1-in-20 event, not a test: the
    # coverage is measured over seeds (see the README's `avloc run --hil` figures).
    assert "truth" in result and result["error_m"] < 5.0
    assert result["last_command"] == [0.0, 0.0]
    # the faults reached the wire (the rig's own count), and the drivers survived them
    rig = result["rig"]
    assert rig["gps"]["garbage"] > 0 and rig["compass"]["garbage"] > 0
    assert rig["compass"]["bad_checksum"] > 0 and rig["gps"]["dropped"] > 0
    assert rig["gps_no_fix_epochs"] > 0
    assert rig["unplugs"].get("compass", 0) >= 1 and rig["unplugs"].get("gps", 0) >= 1
    assert rig["motors"]["lost_replies"] + rig["motors"]["bad_crc_replies"] > 0
    assert rig["motors"]["last_duty"] == [0, 0]
    assert (out / "log.mcap").exists()


@pytest.mark.slow
def test_sigterm_through_the_rig_leaves_zero_duty_and_a_readable_log(tmp_path: Path) -> None:
    from robot.runlog import read_run

    out = tmp_path / "run"
    proc = start_run(["--hil", "1", "--set", "mission.report.plot=false", *LOADED_MACHINE], out)
    try:
        # Well into the drive: its second distance-to-go line comes ~2 s after the first, so
        # the wheels are turning. Start-up alone took a minute at load 20.
        seen = wait_for_progress(proc, " m to go", timeout_s=240.0, count=2)
        assert seen.count(" m to go") >= 2, seen
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=90)
    finally:
        stop(proc)
    assert proc.returncode == 143, stderr
    result = json.loads((out / "result.json").read_text())
    assert result["status"] == "interrupted" and "signal 15" in result["reason"]
    assert result["last_command"] == [0.0, 0.0]
    motors = result["rig"]["motors"]
    # the rig saw the wheels driven, then zero duty last
    assert motors["nonzero_duty_commands"] > 0
    assert motors["last_duty"] == [0, 0]
    # the log is closed and reads to the end, undamaged: driven, then stopped last
    run = read_run(out)
    assert run.damage is None and run.closed_cleanly
    commands = [(r.t_s, r.value.command) for r in run.records if r.kind == "command"]
    driven = [t for t, c in commands if c.left or c.right]
    assert driven
    assert (commands[-1][1].left, commands[-1][1].right) == (0.0, 0.0)
    # the encoder stream is in it through the drive (a count would measure the poll rate
    # of a loaded machine: 27 readings in the 4 s before the signal at load 26)
    encoders = [r.t_s for r in run.records if r.kind == "encoders"]
    assert encoders and encoders[0] < driven[0] < encoders[-1]
    states = [r.value.state for r in run.records if r.kind == "state"]
    assert "drive" in states and states[-1] == "interrupted"
