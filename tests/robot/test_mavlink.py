"""The MAVLink backend against the rig's vehicle over real loopback UDP, a silent peer,
decoding totality, and the real ArduPilot telemetry log."""

from __future__ import annotations

import csv
import math
import socket
import time
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nav.geodesy import utm_to_latlon
from nav.samples import AttitudeReading, GpsFix, VehiclePosition
from robot.interfaces import Clock, CompassSource, GpsSource, TargetReporter, WaypointDrive
from robot.mavlink_backend import (
    MavlinkBackend,
    MavlinkConfig,
    MavlinkDecoder,
    MavlinkError,
    mavlink2,
    read_tlog,
    samples_from_message,
)
from robot.mavlink_vehicle import GUIDED, HOLD, MavlinkVehicle
from robot.sim import SimulatedRobot
from tools.cli import main as avloc_main

TLOG_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "mavlink"
TLOG = TLOG_DIR / "dronekit_flight_replay_flight.tlog"
FAST = MavlinkConfig(heartbeat_timeout_s=3.0, command_timeout_s=1.0)


@pytest.fixture
def vehicle():
    robot = SimulatedRobot(seed=1)
    veh = MavlinkVehicle(robot, time_scale=10.0)
    veh.start()
    try:
        yield veh
    finally:
        veh.stop()
    assert veh.error is None


def test_heartbeat_both_ways_and_streams_after_set_message_interval(vehicle) -> None:
    backend = MavlinkBackend(vehicle.connection_string, FAST)
    for proto in (Clock, GpsSource, CompassSource, WaypointDrive, TargetReporter):
        assert isinstance(backend, proto)
    # Before anyone asks, the vehicle streams nothing but its heartbeat (as autopilots).
    assert set(vehicle.intervals_s) == {mavlink2.MAVLINK_MSG_ID_HEARTBEAT}
    started_s = time.monotonic()  # the streams start inside __enter__
    with backend:
        assert backend.target_system == 1 and backend.custom_mode == 0
        assert set(backend.stream_status.values()) == {"MAV_RESULT_ACCEPTED"}
        assert vehicle.intervals_s[mavlink2.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(0.05)
        time.sleep(1.5)
        assert vehicle.received["HEARTBEAT"] >= 1  # ours reached the vehicle
        fixes, headings = backend.read_gps(), backend.read_compass()
        positions, attitudes = backend.read_positions(), backend.read_attitudes()
        wheels = backend.read_wheel_distances()
        elapsed_s = time.monotonic() - started_s
    # ~1.5 s at 20 Hz ATTITUDE and 10 Hz GLOBAL_POSITION_INT. The upper bounds follow the
    # time that really passed (a loaded machine oversleeps), the lower ones allow a vehicle
    # thread that fell behind.
    assert 10 <= len(attitudes) <= 20.0 * elapsed_s + 3
    assert 5 <= len(positions) <= 10.0 * elapsed_s + 2
    assert len(headings) == len(attitudes) and all(h.is_true for h in headings)
    assert fixes and all(isinstance(f, GpsFix) for f in fixes)
    assert len({f.t_s for f in fixes}) == len(fixes)  # repeated fixes were dropped
    assert [f.t_s for f in fixes] == sorted(f.t_s for f in fixes)
    assert wheels and wheels[-1].distances_m == (0.0, 0.0)
    robot = vehicle.robot
    origin = robot.config.origin
    # The vehicle stands at the origin facing grid north: true heading = convergence.
    last = positions[-1]
    assert math.hypot((last.lat_deg - origin.lat_deg) * 111e3,
                      (last.lon_deg - origin.lon_deg) * 82e3) < 0.05
    expected_heading = robot.convergence_deg % 360.0
    assert min(abs(attitudes[-1].heading_deg - expected_heading),
               360 - abs(attitudes[-1].heading_deg - expected_heading)) < 0.01
    # GPS_RAW_INT carries the simulator's noisy fixes with their sigma.
    assert fixes[-1].sigma_e_m == pytest.approx(math.hypot(0.438, 0.385) / math.sqrt(2), 1e-3)


def test_guided_waypoint_reached_and_target_reported(vehicle) -> None:
    robot = vehicle.robot
    e0, n0 = robot.origin_en
    lat, lon = utm_to_latlon(e0 + 3.0, n0 + 8.0, robot.zone)
    with MavlinkBackend(vehicle.connection_string, FAST) as backend:
        with pytest.raises(MavlinkError, match="disarmed"):
            backend.goto(lat, lon)
        backend.arm()
        assert vehicle.armed
        backend.goto(lat, lon)  # mode change (acked, seen in HEARTBEAT) + confirmed target
        assert vehicle.mode == GUIDED and backend.custom_mode == GUIDED
        assert vehicle.target_en == pytest.approx((3.0, 8.0), abs=0.02)
        deadline = time.monotonic() + 10.0
        while not vehicle.arrived and time.monotonic() < deadline:
            time.sleep(0.05)
        assert vehicle.arrived
        assert vehicle.distance_to_target_m() <= vehicle.controller_config.arrival_radius_m
        time.sleep(0.3)
        assert any("Reached destination" in text for _, _, text in backend.statustexts)
        # Closed loop on the truth: the backend's own position stream agrees with it.
        pos = backend.read_positions()[-1]
        truth = robot.truth
        t_lat, t_lon = utm_to_latlon(e0 + truth.x_m, n0 + truth.y_m, robot.zone)
        assert abs(pos.lat_deg - t_lat) * 111e3 < 0.5 and abs(pos.lon_deg - t_lon) * 82e3 < 0.5

        backend.report_target(lat, lon, 1.2, 0.8, 0.4)
        deadline = time.monotonic() + 3.0
        while not vehicle.target_reports and time.monotonic() < deadline:
            time.sleep(0.02)
        report = vehicle.target_reports[-1]
        assert report.lat_deg == pytest.approx(lat, abs=1e-7)
        assert report.lon_deg == pytest.approx(lon, abs=1e-7)
        assert (report.alt_m, report.h_acc_m) == pytest.approx((1.2, 0.8))
        assert report.v_acc_m == pytest.approx(0.4, rel=1e-6)
        assert report.tracking_status == mavlink2.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
        assert any(text.startswith("avloc target") for _, _, text in vehicle.statustexts)
        backend.hold()
        assert vehicle.mode == HOLD and vehicle.target_latlon is None


def test_refused_mode_is_a_clear_error(vehicle) -> None:
    with MavlinkBackend(vehicle.connection_string, FAST) as backend:
        with pytest.raises(MavlinkError, match="DO_SET_MODE 99 refused: MAV_RESULT_DENIED"):
            backend.set_mode(99)


def _silent_peer() -> socket.socket:
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    return peer


def test_peer_that_never_answers_is_an_error_naming_it_within_the_timeout() -> None:
    peer = _silent_peer()
    try:
        connection = f"udpout:127.0.0.1:{peer.getsockname()[1]}"
        backend = MavlinkBackend(connection, MavlinkConfig(heartbeat_timeout_s=1.0))
        t0 = time.monotonic()
        with pytest.raises(MavlinkError) as err:
            backend.connect()
        assert time.monotonic() - t0 < 2.5
        message = str(err.value)
        assert connection in message and "no HEARTBEAT" in message and "\n" not in message
        assert peer.recv(512)  # we did send our heartbeat to it
    finally:
        peer.close()


def test_cli_peer_that_never_answers_exits_2(capsys) -> None:
    peer = _silent_peer()
    try:
        connection = f"udpout:127.0.0.1:{peer.getsockname()[1]}"
        assert avloc_main(["mavlink", connection, "--timeout", "1"]) == 2
    finally:
        peer.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and connection in err[0] and "no HEARTBEAT" in err[0]


def test_vehicle_that_stops_acking_is_an_error_naming_the_peer(vehicle) -> None:
    with MavlinkBackend(vehicle.connection_string, MavlinkConfig(
            command_timeout_s=0.3, command_attempts=2)) as backend:
        vehicle._stop.set()  # the vehicle freezes: no more answers
        vehicle._thread.join(2.0)
        t0 = time.monotonic()
        with pytest.raises(MavlinkError, match="no COMMAND_ACK for ARM after 2 x 0.3 s"):
            backend.arm()
        assert time.monotonic() - t0 < 1.5


def _frame(msg) -> bytes:
    return msg.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=1))


def test_decoder_reads_frames_split_anywhere_with_garbage() -> None:
    m = mavlink2
    att = m.MAVLink_attitude_message(1000, 0.1, -0.2, -1.4815903902053833, 0, 0, 0)
    gps = m.MAVLink_gps_raw_int_message(5, 3, -353627085, 1491656122, 588590, 253, 65535, 0,
                                        0, 8, 0, 1500, 0, 0, 0, 0)
    nofix = m.MAVLink_gps_raw_int_message(6, 1, 0, 0, 0, 9999, 65535, 0, 0, 0)
    data = b"\x00garbage\xfe\xfd" + _frame(att) + b"\xfd\x09junk" + _frame(gps) + _frame(nofix)
    decoder = MavlinkDecoder()
    out = []
    for i in range(0, len(data), 7):
        out += decoder.feed(data[i:i + 7], 12.5)
    assert [type(s) for s in out] == [AttitudeReading, GpsFix]
    assert out[0].heading_deg == pytest.approx(math.degrees(-1.4815903902053833) + 360)
    assert (out[1].lat_deg, out[1].lon_deg) == pytest.approx((-35.3627085, 149.1656122))
    assert out[1].hdop == pytest.approx(2.53) and out[1].t_s == 12.5
    assert out[1].sigma_e_m == pytest.approx(1.5 / math.sqrt(2))
    assert decoder.rejected["GPS_RAW_INT"] == 1  # the no-fix message is not a fix at 0,0


@settings(max_examples=100)
@given(st.binary(max_size=600))
def test_decoder_is_total_on_any_bytes(data: bytes) -> None:
    decoder = MavlinkDecoder()
    samples = decoder.feed(data, 1.0)
    for s in samples:
        assert math.isfinite(s.t_s)


@settings(max_examples=50)
@given(lat=st.integers(-2**31, 2**31 - 1), lon=st.integers(-2**31, 2**31 - 1),
       hdg=st.integers(0, 65535), fix=st.integers(0, 255),
       yaw=st.floats(allow_nan=True, allow_infinity=True, width=32))
def test_message_decoding_is_total_on_any_field_values(lat, lon, hdg, fix, yaw) -> None:
    m = mavlink2
    rejected: Counter = Counter()
    for msg in (m.MAVLink_global_position_int_message(0, lat, lon, 0, 0, 0, 0, 0, hdg),
                m.MAVLink_gps_raw_int_message(0, fix, lat, lon, 0, hdg, hdg, 0, 0, 255),
                m.MAVLink_attitude_message(0, yaw, yaw, yaw, 0, 0, 0),
                m.MAVLink_vfr_hud_message(yaw, yaw, hdg % 400, 0, 0, 0)):
        sample = samples_from_message(msg, 0.0, rejected)
        if sample is not None:
            if hasattr(sample, "lat_deg"):
                assert -90 <= sample.lat_deg <= 90 and -180 <= sample.lon_deg <= 180
                assert (sample.lat_deg, sample.lon_deg) != (0.0, 0.0)
            if getattr(sample, "heading_deg", None) is not None:
                assert 0 <= sample.heading_deg < 360
    assert samples_from_message(object(), 0.0, rejected) is None
    assert rejected["malformed"] == 1


def _csv_rows(name: str) -> list[dict[str, str]]:
    with open(TLOG_DIR / "derived_csv" / f"dronekit_flight_{name}.csv", newline="") as f:
        return [r for r in csv.DictReader(f) if r["sysid"] == "1"]


@pytest.mark.skipif(not TLOG.is_file(), reason="../shared/realdata/mavlink/ is not present")
def test_real_ardupilot_tlog_gives_the_position_and_attitude_it_holds() -> None:
    rejected: Counter = Counter()
    by_kind: dict[str, list] = {}
    for kind, sample in read_tlog(TLOG, rejected=rejected):
        by_kind.setdefault(kind, []).append(sample)
    # Every message of the log (pymavlink's own decode, in derived_csv/) comes out,
    # except those without a fix; lat/lon/heading/attitude to the unit of the field.
    for kind, with_fix in (("GPS_RAW_INT", lambda r: int(r["fix_type"]) >= 2),
                           ("GLOBAL_POSITION_INT", lambda r: r["lat"] != "0")):
        rows = [r for r in _csv_rows(kind) if with_fix(r) and r["lat"] != "0"]
        got = by_kind[kind]
        assert len(got) == len(rows) > 2500
        assert rejected[kind] == len(_csv_rows(kind)) - len(rows)  # the no-fix ones
        for row, s in zip(rows, got, strict=True):
            assert abs(s.t_s - float(row["tlog_unix_time"])) < 6e-4  # the CSV has ms
            assert abs(s.lat_deg - int(row["lat"]) * 1e-7) < 1e-9
            assert abs(s.lon_deg - int(row["lon"]) * 1e-7) < 1e-9
            assert abs(s.alt_m - int(row["alt"]) / 1000.0) < 1e-9
    # The CMAC field, Canberra (the log's README): every fix is there.
    for s in by_kind["GPS_RAW_INT"] + by_kind["GLOBAL_POSITION_INT"]:
        assert -35.3630 < s.lat_deg < -35.3615 and 149.1650 < s.lon_deg < 149.1665
    assert all(isinstance(s, VehiclePosition) for s in by_kind["GLOBAL_POSITION_INT"])
    rows = _csv_rows("ATTITUDE")
    got = by_kind["ATTITUDE"]
    assert len(got) == len(rows) > 2500
    for row, s in zip(rows, got, strict=True):
        assert abs(s.heading_deg - math.degrees(float(row["yaw"])) % 360.0) < 1e-9
        assert abs(s.roll_deg - math.degrees(float(row["roll"]))) < 1e-9
        assert abs(s.pitch_deg - math.degrees(float(row["pitch"]))) < 1e-9
    # VFR_HUD's whole-degree heading agrees with ATTITUDE's yaw.
    hud = by_kind["VFR_HUD"]
    assert len(hud) == len(_csv_rows("VFR_HUD"))
    assert abs(hud[0].heading_deg - got[0].heading_deg) < 1.0


def test_vehicle_drives_on_its_own_ekf_estimate() -> None:
    from config.compose import load_nav
    from nav.geodesy import LocalEnuFrame
    from nav.sources import make_source

    robot = SimulatedRobot(seed=2)
    origin = robot.config.origin
    nav = make_source(load_nav(), LocalEnuFrame.at(origin.lat_deg, origin.lon_deg, robot.zone))
    # 2x real time: the EKF takes every encoder, compass and GPS sample (50/20/2 Hz).
    veh = MavlinkVehicle(robot, time_scale=2.0, nav_source=nav)
    veh.start()
    e0, n0 = robot.origin_en
    try:
        with MavlinkBackend(veh.connection_string, FAST) as backend:
            backend.arm()
            backend.goto(*utm_to_latlon(e0 - 2.0, n0 + 4.0, robot.zone))
            deadline = time.monotonic() + 20.0
            while not veh.arrived and time.monotonic() < deadline:
                time.sleep(0.05)
    finally:
        veh.stop()
    assert veh.error is None and veh.arrived
    # Arrived by its estimate (1 m radius); the truth is within the radius plus the
    # EKF's error with OmniSTAR-class GPS (0.44/0.39 m 1-sigma).
    assert veh.distance_to_target_m() < 1.0 + 1.5
