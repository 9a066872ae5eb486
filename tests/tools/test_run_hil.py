"""`avloc run --hil`: the whole mission through the hardware-in-the-loop rig (avloc's real
serial drivers on ptys, the camera over MJPEG), with faults injected on the wire."""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import pytest

from tools import cli

# Minutes of wall time at rate 1 (and at a load of ~20 on two cores the drivers' encoder
# stream has gaps beyond the 0.5 s fail-safe): run on demand with AVLOC_HIL_TESTS=1.
pytestmark = [
    pytest.mark.skipif(importlib.util.find_spec("robot.camera") is None
                       or importlib.util.find_spec("robot.mjpeg") is None,
                       reason="the rig's camera (robot/camera.py, robot/mjpeg.py) is not in "
                              "this build"),
    pytest.mark.skipif(os.environ.get("AVLOC_HIL_TESTS") != "1",
                       reason="a mission through the rig takes minutes: AVLOC_HIL_TESTS=1"),
]


def test_mission_through_the_rig_with_faults_completes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "hil"
    code = cli.main([
        "run", "--hil", "1", "--json", "--out", str(out), "--target-east", "3",
        "--target-north", "12", "--set", "mission.tolerance_m=30",
        "--set", "mission.report.plot=false", "--set", "mission.failsafe.encoders_timeout_s=1.0",
        "--hil-option=--gps-garbage=0.05", "--hil-option=--compass-bad-checksum=0.05",
        "--hil-option=--gps-drop=0.05", "--hil-option=--unplug=compass:3:0.3",
        "--hil-option=--motors-lost-reply=0.02"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    result = json.loads(captured.out)
    assert result["status"] == "ok", result["reason"]
    assert result["views"] >= 2
    assert "truth" in result and result["error_m"] < 5.0
    assert result["inside_ellipse_95"]
    assert result["last_command"] == [0.0, 0.0]
    assert (out / "log.mcap").exists()
