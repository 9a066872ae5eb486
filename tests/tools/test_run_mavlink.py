"""`avloc run --mavlink URL --camera URL`: the mission with an autopilot-driven rover over
real loopback UDP (robot.mavlink_vehicle.MavlinkVehicle: ArduPilot Rover's GUIDED mode over
the simulated robot) and the simulated camera over HTTP MJPEG. The daemon drives by GUIDED
position targets, holds at each viewpoint, and the located target reaches the vehicle as
CAMERA_TRACKING_GEO_STATUS and a STATUSTEXT (what a GCS shows)."""

from __future__ import annotations

import importlib.util
import json
import math
import threading
from pathlib import Path

import pytest

from config.compose import load_camera, load_mount, load_sim_config, load_target
from tools import cli

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("robot.camera") is None or importlib.util.find_spec("robot.mjpeg")
    is None, reason="the simulated camera (robot/camera.py, robot/mjpeg.py) is not in this build")

RATE = 2.0  # simulated seconds per real second (the daemon's --clock-rate)
TARGET_EN = (3.0, 12.0)


@pytest.fixture
def vehicle_and_camera():
    from robot.camera import SimulatedCamera
    from robot.mavlink_vehicle import MavlinkVehicle
    from robot.mjpeg import MjpegServer
    from robot.sim import SimulatedRobot
    from vision.render import TargetPlacement

    sim = SimulatedRobot(load_sim_config().with_changes(seed=2))
    lock = threading.RLock()
    vehicle = MavlinkVehicle(sim, lock=lock, time_scale=RATE)
    conn = vehicle.start()
    e, n = TARGET_EN
    target = TargetPlacement.standing(e, n, math.degrees(math.atan2(-e, -n)),
                                      center_up_m=0.75, spec=load_target())
    camera = SimulatedCamera.from_robot(sim, load_camera(), load_mount(), target, lock=lock)
    server = MjpegServer(camera.render_image, rate_hz=8.0)
    url = server.start()
    try:
        yield sim, vehicle, conn, url
    finally:
        server.stop()
        vehicle.stop()


@pytest.mark.slow
def test_mission_over_mavlink_locates_and_reports_the_target(vehicle_and_camera, tmp_path: Path,
                                                              capsys) -> None:
    from robot.mavlink_vehicle import HOLD

    sim, vehicle, conn, url = vehicle_and_camera
    out = tmp_path / "mav"
    code = cli.main(["run", "--mavlink", conn, "--camera", url, "--clock-rate", repr(RATE),
                     "--json", "--out", str(out), "--set", "mission.report.plot=false",
                     "--set", "mission.tolerance_m=5",
                     "--set", "mission.failsafe.gps_timeout_s=5",
                     "--set", "mission.failsafe.compass_timeout_s=3",
                     "--set", "mission.failsafe.pose_timeout_s=5"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    result = json.loads(captured.out)
    assert result["status"] == "ok", result["reason"]
    assert result["views"] >= 2
    # where the target really is (the simulator's frame), against what was located
    true_e = sim.origin_en[0] + TARGET_EN[0]
    true_n = sim.origin_en[1] + TARGET_EN[1]
    error_m = math.hypot(result["easting"] - true_e, result["northing"] - true_n)
    assert error_m < 3.0, (error_m, result["ellipse_95"])
    # it drove by GUIDED targets and ended in HOLD, stopped
    assert vehicle.mode == HOLD
    assert math.hypot(*(sim.truth.x_m, sim.truth.y_m)) > 2.0  # it did move
    # the GCS side saw the located target
    report = result["target_report"]
    assert report["sent"]
    assert vehicle.target_reports, "no CAMERA_TRACKING_GEO_STATUS reached the vehicle"
    seen = vehicle.target_reports[-1]
    assert seen.lat_deg == pytest.approx(result["latitude"], abs=2e-7)
    assert seen.lon_deg == pytest.approx(result["longitude"], abs=2e-7)
    assert seen.h_acc_m == pytest.approx(result["ellipse_95"]["semi_major_m"], rel=1e-5)
    assert any(text.startswith("avloc target") for _, _, text in vehicle.statustexts)


def test_mavlink_refuses_open_loop_and_a_missing_camera(capsys) -> None:
    assert cli.main(["run", "--mavlink", "udpout:127.0.0.1:9", "--mode", "open_loop",
                     "--camera", "x"]) == 2
    assert "open loop" in capsys.readouterr().err
    assert cli.main(["run", "--mavlink", "udpout:127.0.0.1:9"]) == 2
    assert "--camera" in capsys.readouterr().err
