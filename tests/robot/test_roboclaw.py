"""RoboClaw packet serial: protocol, controller side, and the driver over a real pty."""

from __future__ import annotations

import struct
import threading
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from config.errors import InputError
from nav.samples import WheelCommand
from robot import roboclaw as rc
from robot.interfaces import DriveSink, EncoderSource
from robot.pty_port import PtyPort
from robot.roboclaw_config import RoboClawConfig
from robot.roboclaw_driver import RoboClawDriver
from tests.robot.polling import wait_until


def test_crc16_is_ccitt_xmodem() -> None:
    # CRC-16/XMODEM (poly 0x1021, init 0): the catalogue's check value.
    assert rc.crc16(b"123456789") == 0x31C3
    assert rc.crc16(b"") == 0


class Motors(rc.DeviceHandler):
    def __init__(self) -> None:
        self.duty = [0, 0]
        self.counts = [100, -5]
        self.history: list[tuple[int, int]] = []

    def set_duty(self, m1, m2) -> None:
        if m1 is not None:
            self.duty[0] = m1
        if m2 is not None:
            self.duty[1] = m2
        self.history.append(tuple(self.duty))

    def encoders(self):
        return tuple(self.counts)

    def reset_encoders(self) -> None:
        self.counts = [0, 0]


def test_device_round_trips() -> None:
    motors = Motors()
    dev = rc.RoboClawDevice(motors)
    assert dev.feed(rc.duty_packet(0x80, 1000, -2000), 0.0) == b"\xff"
    assert motors.duty == [1000, -2000]
    assert dev.feed(rc.single_duty_packet(0x80, 2, 5), 0.0) == b"\xff"
    assert motors.duty == [1000, 5]
    reply = dev.feed(rc.read_request(0x80, rc.READ_ENCODERS), 0.0)
    assert rc.decode_encoders(rc.parse_read_reply(0x80, rc.READ_ENCODERS, reply)) == (100, -5)
    reply = dev.feed(rc.read_request(0x80, rc.READ_ENCODER_M2), 0.0)
    assert rc.decode_encoder(rc.parse_read_reply(0x80, rc.READ_ENCODER_M2, reply))[0] == -5
    reply = dev.feed(rc.read_request(0x80, rc.READ_VERSION), 0.0)
    assert "Roboclaw" in rc.decode_version(rc.parse_read_reply(0x80, rc.READ_VERSION, reply))
    assert dev.feed(rc.reset_packet(0x80), 0.0) == b"\xff" and motors.counts == [0, 0]


def test_device_is_silent_on_bad_crc_and_resyncs() -> None:
    motors = Motors()
    dev = rc.RoboClawDevice(motors)
    bad = bytearray(rc.duty_packet(0x80, 1, 1))
    bad[-1] ^= 0xFF
    assert dev.feed(bytes(bad), 0.0) == b"" and dev.stats.bad_crc == 1
    assert motors.history == []
    # Junk, then a partial packet abandoned for longer than the packet timeout.
    assert dev.feed(b"\x01\x02" + rc.duty_packet(0x80, 7, 7)[:3], 1.0) == b""
    assert dev.feed(rc.duty_packet(0x80, 9, 9), 1.5) == b"\xff"
    assert motors.duty == [9, 9]


def test_parse_read_reply_refuses_bad_crc_and_short() -> None:
    dev = rc.RoboClawDevice(Motors())
    reply = bytearray(dev.feed(rc.read_request(0x80, rc.READ_ENCODERS), 0.0))
    with pytest.raises(rc.ReplyError, match="short"):
        rc.parse_read_reply(0x80, rc.READ_ENCODERS, bytes(reply[:5]))
    reply[3] ^= 0x10
    with pytest.raises(rc.ReplyError, match="crc"):
        rc.parse_read_reply(0x80, rc.READ_ENCODERS, bytes(reply))
    with pytest.raises(rc.ReplyError, match="nak"):
        rc.check_ack(b"\x00")


@given(st.binary(max_size=200))
def test_device_feed_is_total(data: bytes) -> None:
    dev = rc.RoboClawDevice(Motors())
    out = dev.feed(data, 0.0)
    assert isinstance(out, bytes)


@given(st.sampled_from(sorted(rc.READ_COMMANDS)), st.binary(max_size=60))
def test_reply_parsing_is_total(command: int, data: bytes) -> None:
    try:
        rc.parse_read_reply(0x80, command, data)
    except rc.ReplyError as err:
        assert err.reason in ("short", "crc")


# ---- the driver over a pty ---------------------------------------------------------------
class Served:
    """A RoboClawDevice answering on a pty from its own thread (the rig does the same)."""

    def __init__(self, reply_filter=None) -> None:
        self.motors = Motors()
        self.device = rc.RoboClawDevice(self.motors, reply_filter=reply_filter)
        self.port = PtyPort()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            data = self.port.read()
            if data:
                reply = self.device.feed(data, time.monotonic())
                if reply:
                    self.port.write(reply)
            else:
                time.sleep(0.001)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.port.close()


@pytest.fixture
def served():
    servers = []

    def make(reply_filter=None) -> Served:
        s = Served(reply_filter)
        servers.append(s)
        return s

    yield make
    for s in servers:
        s.close()


def test_driver_protocols() -> None:
    drv = RoboClawDriver.__new__(RoboClawDriver)
    assert isinstance(drv, DriveSink) and isinstance(drv, EncoderSource)


def test_driver_maps_wheels_signs_and_full_speed(served) -> None:
    s = served()
    cfg = RoboClawConfig(left_motor="M2", left_motor_sign=-1, left_encoder_sign=-1,
                         full_speed_duty=20000)
    with RoboClawDriver(s.port.path, cfg) as drv:
        assert "Roboclaw" in drv.version
        drv.command(WheelCommand(0.5, 1.0))
        assert wait_until(lambda: s.motors.duty == [20000, -10000])  # M1 right, M2 left reversed
        assert wait_until(lambda: len(drv.read_encoders()) > 0)
        before = time.monotonic()
        reading = []
        assert wait_until(lambda: bool(reading.extend(drv.read_encoders())) or bool(reading))
        assert reading[-1].left_counts == 5 and reading[-1].right_counts == 100
        assert reading[-1].t_s >= before - 0.1
    assert s.motors.duty == [0, 0]  # close() stops the motors


def test_reset_and_immediate_read(served) -> None:
    s = served()
    with RoboClawDriver(s.port.path) as drv:
        assert drv.read_encoders_now().left_counts == 100
        assert drv.reset_encoders()
        reading = drv.read_encoders_now()
        assert (reading.left_counts, reading.right_counts) == (0, 0)


def test_watchdog_stops_a_robot_nobody_commands(served) -> None:
    s = served()
    with RoboClawDriver(s.port.path, RoboClawConfig(watchdog_s=0.2)) as drv:
        drv.command(WheelCommand(0.3, 0.3))
        assert wait_until(lambda: s.motors.duty[0] != 0)
        t0 = time.monotonic()
        assert wait_until(lambda: s.motors.duty == [0, 0], 2.0)
        assert 0.15 < time.monotonic() - t0 < 1.0
        assert drv.stats.watchdog_stops == 1


def test_lost_and_corrupt_replies_are_retried_and_counted(served) -> None:
    n = {"k": 0}

    def flaky(command: int, reply: bytes) -> bytes:
        n["k"] += 1
        if n["k"] % 4 == 0:
            return b""                      # lost
        if n["k"] % 4 == 2 and command == rc.READ_ENCODERS:
            return reply[:-1] + bytes([reply[-1] ^ 0x55])  # bad CRC
        return reply

    s = served(flaky)
    with RoboClawDriver(s.port.path, RoboClawConfig(timeout_s=0.03)) as drv:
        drv.command(WheelCommand(0.1, 0.1))
        assert wait_until(lambda: drv.stats.readings >= 20, 5.0)
        stats = drv.stats
        assert stats.failures.get("timeout", 0) > 0 and stats.failures.get("crc", 0) > 0
        assert stats.retries >= stats.failures["timeout"] + stats.failures["crc"] - 2
        assert stats.fault_stops == 0  # every request got through within its retries
        readings = drv.read_encoders()
        assert all(r.left_counts == 100 for r in readings)


def test_two_consecutive_failures_stop_the_motors_and_report(served) -> None:
    state = {"mute": False}
    s = served(lambda command, reply: b"" if state["mute"] and command == rc.READ_ENCODERS
               else reply)
    with RoboClawDriver(s.port.path, RoboClawConfig(timeout_s=0.02, retries=1)) as drv:
        drv.command(WheelCommand(0.4, 0.4))
        assert wait_until(lambda: s.motors.duty[0] > 0)
        state["mute"] = True
        assert wait_until(lambda: drv.stats.fault_stops >= 1, 3.0)
        assert wait_until(lambda: s.motors.duty == [0, 0])
        assert "motors stopped" in drv.stats.last_fault and s.port.path in drv.stats.last_fault


def test_nothing_answering_is_a_clear_error_naming_the_port() -> None:
    with PtyPort() as silent:
        t0 = time.monotonic()
        with pytest.raises(InputError, match=f"{silent.path}: no valid RoboClaw reply"):
            RoboClawDriver(silent.path, RoboClawConfig(timeout_s=0.05)).start()
        assert time.monotonic() - t0 < 2.0


def test_a_controller_that_answers_late_at_start_is_found(served) -> None:
    # The first replies held back 0.4 s (a host short of CPU as the rig starts: driver
    # threads went 0.3-0.57 s without a byte at load 6-20), longer than one request's
    # three attempts: start() keeps asking for probe_s (1 s) before it gives up.
    held_until = time.monotonic() + 0.4

    def late(command: int, reply: bytes) -> bytes:
        return reply if time.monotonic() >= held_until else b""

    s = served(late)
    drv = RoboClawDriver(s.port.path, RoboClawConfig(timeout_s=0.05)).start()
    try:
        assert drv.version and drv.stats.failures.get("timeout", 0) >= 3
    finally:
        drv.close()


def test_duty_packet_layout() -> None:
    packet = rc.duty_packet(0x80, -1, 32767)
    assert packet[:6] == bytes((0x80, 34)) + struct.pack(">hh", -1, 32767)
    assert struct.unpack(">H", packet[6:])[0] == rc.crc16(packet[:6])


class _StampedMotors(Motors):
    """Motors that note when each encoder read was served (the counters' moment)."""

    def __init__(self) -> None:
        super().__init__()
        self.served_at: list[float] = []

    def encoders(self):
        self.served_at.append(time.monotonic())
        return super().encoders()


def test_a_reading_is_stamped_when_the_counters_were_read_not_when_the_reply_was_seen(
        served) -> None:
    # A reply that takes 80 ms to come back (a slow link, or a worker kept from the CPU
    # after it came) must not move the stamp: the counts are those of the request's moment.
    delay_s = 0.08

    def slow(command: int, reply: bytes) -> bytes:
        if command == rc.READ_ENCODERS:
            time.sleep(delay_s)
        return reply

    s = served(slow)
    s.motors = s.device.handler = _StampedMotors()
    with RoboClawDriver(s.port.path, RoboClawConfig(timeout_s=0.5, poll_hz=5.0)) as drv:
        readings = [drv.read_encoders_now() for _ in range(3)]
        got = time.monotonic()
    served_at = list(s.motors.served_at)
    assert all(r is not None for r in readings)
    for reading in readings:
        nearest = min(served_at, key=lambda t: abs(t - reading.t_s))
        assert abs(reading.t_s - nearest) < 0.25 * delay_s
    assert readings[-1].t_s < got - 0.5 * delay_s
