"""The HIL rig on real ptys, driven by avloc's own drivers, through every injected fault."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from nav.samples import WheelCommand
from robot.gps import NmeaCompass, NmeaGps
from robot.hil import HilRig, compass_sentence, gga, no_fix, sim_for_rig
from robot.hil_config import HilConfig
from robot.nmea import NmeaDecoder, NmeaPosition
from robot.roboclaw_config import RoboClawConfig
from robot.roboclaw_driver import RoboClawDriver
from robot.serial_link import scaled_clock
from robot.sim_config import SimConfig

REPO = Path(__file__).resolve().parents[2]
# One subcommand in a fresh interpreter, without importing every other tool (fast on a
# loaded machine): python -c RUNNER MODULE ARGS...
RUNNER = ("import argparse, importlib, sys; m = importlib.import_module(sys.argv[1]); "
          "p = argparse.ArgumentParser(); m.configure(p); "
          "sys.exit(m.run(p.parse_args(sys.argv[2:])))")
TOOL = [sys.executable, "-c", RUNNER]
RATE = 4.0


class Running:
    def __init__(self, config: HilConfig, sim_config: SimConfig | None = None) -> None:
        sim = sim_for_rig(config, sim_config or SimConfig().with_changes(
            terrain={"slip": "none"}, compass={"spike_rate_hz": 0.0}))
        self.rig = HilRig(config, sim)
        self.endpoints = self.rig.start()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.rig.run, args=(self.stop,))
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)
        assert not self.thread.is_alive()
        self.rig.close()


@pytest.fixture
def rig():
    made: list[Running] = []

    def make(**cfg) -> Running:
        r = Running(HilConfig(rate=RATE, **cfg))
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def _drain(until_s: float, *sources):
    out = [[] for _ in sources]
    while time.monotonic() < until_s:
        for i, (read, _) in enumerate(sources):
            out[i] += read()
        time.sleep(0.02)
    for i, (read, _) in enumerate(sources):
        out[i] += read()
    return out


def test_sentences_the_rig_writes_decode_to_what_the_sim_said() -> None:
    from nav.samples import GpsFix

    fix = GpsFix(t_s=1.0, lat_deg=42.6675123456, lon_deg=-83.2180987654, alt_m=2.5,
                 quality=2, num_satellites=9, hdop=0.9)
    dec = NmeaDecoder()
    (rec,) = dec.decode_line(gga(fix, 1_700_000_000.25))
    assert isinstance(rec, NmeaPosition)
    assert abs(rec.lat_deg - fix.lat_deg) < 1e-8 and abs(rec.lon_deg - fix.lon_deg) < 1e-8
    assert rec.quality == 2 and rec.num_satellites == 9
    assert dec.decode_line(no_fix(1_700_000_001.0)[0]) == []
    (h,) = dec.decode_line(compass_sentence("HDT", "HC", 350.0, 15.0))
    assert h.is_true and h.heading_deg == pytest.approx(5.0)
    # a stream gives one heading kind (robot.nmea: one heading per epoch): a new decoder
    (h,) = NmeaDecoder().decode_line(compass_sentence("HDG", "HC", 350.0, -7.5))
    assert not h.is_true and h.heading_deg == pytest.approx(350.0)


def test_encoder_counts_are_those_of_the_moment_they_are_read() -> None:
    """The rig's simulation loop can be starved of CPU (its process also renders the
    camera; the machine is shared): the RoboClaw must still answer with the counters of
    the moment it is asked, as a real counter does. It answered from the loop's last step:
    at load 13 a driving robot's encoder stream stood still for up to 100-270 ms (6-15 %
    of the steps) and then jumped, the EKF's encoder scale state went to -0.73 and its
    position at view 2 drifted 0.7-1.4 m along the drive (/tmp/m2/H-*, 20:01 board).
    Here the loop never runs at all: only requests advance the simulation."""
    config = HilConfig(rate=RATE)
    rig = HilRig(config, sim_for_rig(config, SimConfig().with_changes(
        terrain={"slip": "none"}, compass={"spike_rate_hz": 0.0})))
    try:
        rig.start()
        assert rig.motors.encoders() == (0, 0)
        full = config.motors.full_speed_duty
        rig.motors.set_duty(full, full)
        counts = []
        for _ in range(3):
            t_wall = time.monotonic()
            time.sleep(0.02)
            counts.append(rig.motors.encoders())
            # At least the real time slept has passed, times the rig's rate.
            assert rig.sim.now_s() >= RATE * (t_wall - rig_start_wall(rig))
        assert 0 < counts[0][0] < counts[1][0] < counts[2][0]
        assert 0 < counts[0][1] < counts[1][1] < counts[2][1]
    finally:
        rig.close()


def rig_start_wall(rig: HilRig) -> float:
    t0 = rig._t0_wall  # noqa: SLF001 - the rig's real-time origin, set by start()
    assert t0 is not None
    return t0


def test_a_rig_that_fell_behind_sends_each_sensors_newest_sample_only() -> None:
    # A tick that catches up 0.3 s (the rig kept from the CPU) finds 6 headings and a fix
    # or two due. Written together they would reach the client microseconds apart, which
    # no device on a serial line does: only the newest of each goes out, the rest counted.
    config = HilConfig(rate=1.0)
    sim = sim_for_rig(config, SimConfig().with_changes(compass={"spike_rate_hz": 0.0}))
    rig = HilRig(config, sim)
    try:
        rig.start()
        compass = NmeaCompass(rig.endpoints()["links"]["compass"]).start()
        gps = NmeaGps(rig.endpoints()["links"]["gps"]).start()
        try:
            with rig.sim_lock:
                sim.step(0.3)
            due = len(sim._queues["compass"]), len(sim._queues["gps"])
            newest_deg = sim._queues["compass"][-1].heading_deg
            rig._emit(time.monotonic())
            (heads, fixes) = _drain(time.monotonic() + 0.3, (compass.read_compass, 0),
                                    (gps.read_gps, 0))
        finally:
            compass.stop()
            gps.stop()
        assert due[0] >= 6 and due[1] >= 1
        assert len(heads) == 1 and len(fixes) == 1
        assert rig.stats.compass.late == due[0] - 1 and rig.stats.gps.late == due[1] - 1
        # and it is the newest (HDG carries 2 decimals)
        assert abs(heads[0].heading_deg - newest_deg) <= 0.006
    finally:
        rig.close()


def test_drivers_drive_the_simulated_robot(rig) -> None:
    r = rig(target={"range_m": 25.0, "bearing_deg": 10.0})
    ep = r.endpoints
    assert ep["rate"] == RATE and ep["gps"].startswith("/dev/pts/")
    assert math.hypot(ep["target"]["east_m"], ep["target"]["north_m"]) == pytest.approx(25.0)
    clock = scaled_clock(RATE)
    t0 = clock()
    gps = NmeaGps(ep["gps"], clock=clock).start()
    compass = NmeaCompass(ep["compass"], clock=clock).start()
    motors = RoboClawDriver(ep["motors"], RoboClawConfig(), clock=clock).start()
    try:
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            motors.command(WheelCommand(0.5, 0.5))
            time.sleep(0.05)
        fixes, heads, encs = _drain(time.monotonic() + 0.1, (gps.read_gps, 0),
                                    (compass.read_compass, 0), (motors.read_encoders, 0))
    finally:
        motors.close()
        gps.stop()
        compass.stop()
    # 1.6 s of real time at rate 4 is ~6 simulated s: GPS 2 Hz, compass 20 Hz.
    assert 8 <= len(fixes) <= 16 and 80 <= len(heads) <= 150
    assert all(t0 <= f.t_s <= clock() for f in fixes)
    assert all(b.t_s >= a.t_s for a, b in zip(heads, heads[1:], strict=False))
    # (pyserial flushes its input on open: the first epoch may have lost its GST)
    assert all(f.quality == 2 for f in fixes) and all(f.sigma_e_m for f in fixes[1:])
    # Driving north at ~0.5 m/s for ~6 s: the encoders count up, the fixes move north.
    assert encs[-1].left_counts > encs[0].left_counts + 10000
    truth = r.rig.sim.truth
    assert truth.y_m > 1.0
    assert fixes[-1].lat_deg > fixes[0].lat_deg
    declination = r.rig.sim.config.compass.declination_deg
    assert abs(((heads[-1].heading_deg + declination + 180) % 360) - 180) < 3.0
    assert r.rig.motors.duty == [0, 0]  # the driver's close() stopped the motors


def test_drivers_ride_through_every_fault_and_count_it(rig) -> None:
    noisy = {"garbage_rate": 0.2, "bad_checksum_rate": 0.15, "drop_rate": 0.1,
             "latency_s": 0.05}
    r = rig(faults={"seed": 3, "gps": noisy, "compass": noisy,
                    "gps_dropouts": [{"at_s": 2.0, "for_s": 1.5}],
                    "gps_jumps": [[4.0, 1.0, 30.0, 0.0]],
                    "compass_spike_rate_hz": 1.0,
                    "motors_lost_reply_rate": 0.05, "motors_bad_crc_rate": 0.05})
    ep = r.endpoints
    gps = NmeaGps(ep["gps"]).start()
    compass = NmeaCompass(ep["compass"]).start()
    motors = RoboClawDriver(ep["motors"], RoboClawConfig(timeout_s=0.1, retries=3)).start()
    try:
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            motors.command(WheelCommand(0.2, 0.2))
            time.sleep(0.05)
        motors.stop()
        time.sleep(0.1)
        r.stop.set()  # the rig first: then everything it wrote can be drained
        r.thread.join(5.0)
        fixes, heads = _drain(time.monotonic() + 0.3, (gps.read_gps, 0),
                              (compass.read_compass, 0))
        g, c, m = gps.stats, compass.stats, motors.stats
    finally:
        motors.close()
        gps.stop()
        compass.stop()
    st = r.rig.stats
    assert st.gps.garbage and st.gps.bad_checksum and st.gps.dropped and st.gps_no_fix_epochs
    # Every injected fault is seen and counted by reason, none more:
    for drv, rs in ((g, st.gps), (c, st.compass)):
        assert drv.rejected.get("garbage", 0) == rs.garbage
        assert drv.rejected.get("checksum", 0) == rs.bad_checksum
    assert g.rejected.get("no_fix_quality", 0) + g.rejected.get("no_fix_status", 0) >= 2
    # ... and every valid sample still arrives, with its timestamp.
    assert len(fixes) == st.gps.samples_written
    assert len(heads) == st.compass.samples_written
    assert all(b.t_s >= a.t_s for a, b in zip(fixes, fixes[1:], strict=False))
    # The jump shows up as a jump (the EKF's gate is what must reject it).
    east = [(f.lon_deg - fixes[0].lon_deg) * 111320 * math.cos(math.radians(f.lat_deg))
            for f in fixes]
    assert max(east) > 20.0
    # Motors: lost/corrupt replies were retried and counted; nothing stopped the robot.
    assert st.motors.lost_replies + st.motors.bad_crc_replies > 0
    assert m.failures.get("timeout", 0) >= 1 or m.failures.get("crc", 0) >= 1
    assert m.retries >= 1 and m.readings > 20
    assert m.fault_stops == 0, m  # 4 attempts per request: each got through


def test_a_port_that_disappears_comes_back(rig) -> None:
    r = rig(faults={"unplug": [{"port": "gps", "at_s": 2.0, "for_s": 2.0},
                               {"port": "motors", "at_s": 2.0, "for_s": 2.0}]})
    ep = r.endpoints
    gps = NmeaGps(ep["links"]["gps"], reopen_initial_s=0.02, reopen_max_s=0.1).start()
    motors = RoboClawDriver(ep["links"]["motors"], RoboClawConfig(timeout_s=0.03),
                            reopen_initial_s=0.02, reopen_max_s=0.1).start()
    try:
        end = time.monotonic() + 2.2
        while time.monotonic() < end:
            motors.command(WheelCommand(0.1, 0.1))
            time.sleep(0.05)
        r.stop.set()  # the rig first: then everything it wrote can be drained
        r.thread.join(5.0)
        (fixes,) = _drain(time.monotonic() + 0.2, (gps.read_gps, 0))
        g, m = gps.stats, motors.stats
    finally:
        motors.close()
        gps.stop()
    assert r.rig.stats.unplugs == {"gps": 1, "motors": 1}
    assert g.link.gaps == 1 and g.link.reopens == 1
    assert m.fault_stops >= 1 and m.readings > 0  # stopped while unplugged, then back
    assert motors.link.stats.reopens == 1
    # Fixes before and after the unplug (2 Hz over ~9 simulated s, 2 s of them dark).
    gaps = [b.t_s - a.t_s for a, b in zip(fixes, fixes[1:], strict=False)]
    assert len(fixes) >= 8 and max(gaps) > 0.3
    # What the rig wrote while the client had not yet reopened (back-off <= 0.1 s, and
    # pyserial flushes its input when it opens) is lost: a couple of epochs at most.
    assert len(fixes) >= r.rig.stats.gps.samples_written - 3


def test_avloc_hil_prints_its_endpoints_and_stops_on_sigterm(tmp_path) -> None:
    proc = subprocess.Popen([*TOOL, "tools.hil", "--rate", "2", "--truth-dir", str(tmp_path),
                             "--gps-garbage", "0.5"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ep = json.loads(proc.stdout.readline())
        assert set(ep) >= {"gps", "compass", "motors", "mavlink", "camera", "rate"}
        gps = NmeaGps(ep["gps"]).start()
        try:
            end = time.monotonic() + 3.0
            while not gps.stats.fixes and time.monotonic() < end:
                time.sleep(0.05)
            assert gps.stats.fixes >= 1
        finally:
            gps.stop()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    stats = json.loads(err.strip().splitlines()[-1])
    assert stats["gps"]["garbage"] > 0
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["target_enu_m"][1] == pytest.approx(20.0) and truth["path"]
    # Its ports are gone: the stable links with their folder (a /dev/pts number may be
    # reused at once by another process on the machine, so that is not checked).
    assert not Path(ep["run_dir"]).exists() and not Path(ep["links"]["gps"]).exists()


def test_a_bad_rig_setting_is_one_line_naming_the_field(tmp_path) -> None:
    import argparse

    from config.errors import InputError
    from tools import hil as hil_tool

    parser = argparse.ArgumentParser()
    hil_tool.configure(parser)
    with pytest.raises(SystemExit):  # a bad flag is refused when parsed (tools/options.py)
        parser.parse_args(["--rate", "-1"])
    rate = tmp_path / "rate.yaml"
    rate.write_text("hil:\n  rate: -1\n")
    with pytest.raises(InputError, match=r"rate\.yaml: rate: .*greater than 0"):
        hil_tool.rig_config(parser.parse_args(["--config", str(rate)]))
    bad = tmp_path / "rig.yaml"
    bad.write_text("hil:\n  faults:\n    unplug: [{port: usb, at_s: 1, for_s: 1}]\n")
    with pytest.raises(InputError, match=r"rig\.yaml: faults\.unplug\[0\]\.port"):
        hil_tool.rig_config(parser.parse_args(["--config", str(bad)]))


def test_rig_serves_mavlink_and_the_camera_when_built_in() -> None:
    from tools import hil as hil_tool

    if hil_tool._optional("robot.mavlink_vehicle") is None or hil_tool._optional(
            "robot.mjpeg") is None:
        pytest.skip("mavcam's MAVLink vehicle / MJPEG camera are not in this build")
    import cv2
    from pymavlink import mavutil

    r = Running(HilConfig(rate=1.0))
    vehicle = hil_tool.attach_mavlink(r.rig)
    server = hil_tool.attach_camera(r.rig, None, None)
    try:
        ep = r.rig.endpoints()
        assert ep["mavlink"].startswith("udpout:127.0.0.1:")
        assert ep["camera"].startswith("http://127.0.0.1:")
        conn = mavutil.mavlink_connection(ep["mavlink"])
        try:
            deadline = time.monotonic() + 10.0
            beat = None
            while beat is None and time.monotonic() < deadline:
                conn.mav.heartbeat_send(6, 8, 0, 0, 0)
                beat = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            assert beat is not None
        finally:
            conn.close()
        cap = cv2.VideoCapture(ep["camera"])
        try:
            ok, frame = cap.read()
        finally:
            cap.release()
        assert ok and frame.shape[0] > 100
    finally:
        vehicle.stop()
        server.stop()
        r.close()


def test_serial_robot_backend_over_the_rig(rig) -> None:
    from robot.interfaces import RobotBackend
    from robot.serial_backend import SerialRobot

    r = rig()
    ep = r.endpoints
    robot = SerialRobot(ep["gps"], ep["compass"], ep["motors"], clock=scaled_clock(RATE))
    assert isinstance(robot, RobotBackend)
    with robot:
        end = time.monotonic() + 1.0
        fixes, heads, encs = [], [], []
        while time.monotonic() < end:
            robot.command(WheelCommand(0.3, -0.3))  # turn on the spot
            fixes += robot.read_gps()
            heads += robot.read_compass()
            encs += robot.read_encoders()
            time.sleep(0.05)
        assert fixes and heads and encs
        assert encs[-1].left_counts > 0 > encs[-1].right_counts
    assert r.rig.motors.duty == [0, 0]
    assert abs(r.rig.sim.truth.heading_deg - 0.0) > 5.0  # it turned


def test_serial_robot_names_the_port_that_fails() -> None:
    from config.errors import InputError
    from robot.serial_backend import SerialRobot

    with pytest.raises(InputError, match="/dev/no-gps"):
        SerialRobot("/dev/no-gps", None, "loop://").start()
