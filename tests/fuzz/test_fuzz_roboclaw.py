"""Fuzz RoboClaw packet serial (robot/roboclaw.py) from both ends.

- The controller's end (`RoboClawDevice.feed`, what the rig runs): random bytes, CRC-valid
  writes with random payloads, read requests, truncated packets, other addresses, split
  anywhere with random pauses. It never raises and never drives a motor with a duty
  outside +-DUTY_MAX.
- The host's end (`parse_read_reply`, `check_ack`, `decode_*`, what the driver reads):
  random replies and CRC-valid replies with random data either decode or raise
  ReplyError, nothing else; decoded encoder counts are signed 32-bit.
- The driver's commands (`RoboClawDriver.command` -> `duty_packet`): any efforts, NaN and
  inf included, either are refused (InputError) or reach the controller as a duty within
  +-full_speed_duty.
"""

from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from config.errors import InputError
from nav.samples import WheelCommand
from robot import roboclaw as rc
from robot.roboclaw_config import RoboClawConfig
from robot.roboclaw_driver import RoboClawDriver
from tests.fuzz.conftest import fuzz_settings

# A numpy RuntimeWarning means a NaN or inf went somewhere: a failure here.
pytestmark = pytest.mark.filterwarnings("error")

ADDRESS = rc.DEFAULT_ADDRESS
ALL_COMMANDS = sorted(set(rc.WRITE_DATA_BYTES) | rc.READ_COMMANDS)


class Recorder(rc.DeviceHandler):
    def __init__(self, counts: tuple[int, int] = (0, 0)) -> None:
        self.duties: list[tuple[int | None, int | None]] = []
        self.resets = 0
        self.counts = counts

    def set_duty(self, m1_duty: int | None, m2_duty: int | None) -> None:
        self.duties.append((m1_duty, m2_duty))

    def encoders(self) -> tuple[int, int]:
        return self.counts

    def reset_encoders(self) -> None:
        self.resets += 1


def in_limits(duty: int | None, limit: int = rc.DUTY_MAX) -> bool:
    return duty is None or (isinstance(duty, int) and -limit <= duty <= limit)


@st.composite
def host_packet(draw: st.DrawFn) -> bytes:
    """One thing a host (or noise) might send."""
    kind = draw(st.sampled_from(["write", "write", "read", "cut", "bad_crc", "noise",
                                 "other_address"]))
    address = ADDRESS if kind != "other_address" else draw(st.integers(0, 255))
    if kind == "noise":
        return draw(st.binary(min_size=1, max_size=16))
    if kind == "read":
        return bytes((address, draw(st.sampled_from(sorted(rc.READ_COMMANDS)))))
    command = draw(st.sampled_from(ALL_COMMANDS + [draw(st.integers(0, 255))]))
    size = rc.WRITE_DATA_BYTES.get(command, draw(st.integers(0, 8)))
    payload = draw(st.binary(min_size=size, max_size=size))
    packet = rc.with_crc(bytes((address, command)) + payload)
    if kind == "bad_crc":
        packet = packet[:-1] + bytes(((packet[-1] + 1) & 0xFF,))
    if kind == "cut":
        packet = packet[:draw(st.integers(0, len(packet) - 1))]
    return packet


@fuzz_settings(20, 0.08)
@given(st.lists(st.tuples(st.one_of(host_packet(), st.binary(max_size=24)),
                          st.sampled_from([0.0, 0.001, 0.005, 0.02, 1.0])), max_size=24),
       st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1)))
def test_device_on_any_stream(chunks: list[tuple[bytes, float]],
                              counts: tuple[int, int]) -> None:
    handler = Recorder(counts)
    device = rc.RoboClawDevice(handler)
    t = 0.0
    for data, pause in chunks:
        t += pause
        reply = device.feed(data, t)
        assert isinstance(reply, bytes)
    assert all(in_limits(m1) and in_limits(m2) for m1, m2 in handler.duties), handler.duties
    assert len(device._buf) <= 2 + 4 + 2 + sum(len(d) for d, _ in chunks[-1:])
    stats = device.stats
    assert stats.packets == sum(device.commands.values())


@fuzz_settings(15, 0.05)
@given(st.integers(-(2**40), 2**40), st.integers(-(2**40), 2**40), st.data())
def test_duty_packets_decode_to_clamped_duties(m1: int, m2: int, data: st.DataObject) -> None:
    handler = Recorder()
    device = rc.RoboClawDevice(handler)
    motor = data.draw(st.sampled_from([0, 1, 2]))
    packet = (rc.duty_packet(ADDRESS, m1, m2) if motor == 0
              else rc.single_duty_packet(ADDRESS, motor, m1))
    assert device.feed(packet, 0.0) == bytes((rc.ACK,))
    want = ((rc.clamp_duty(m1), rc.clamp_duty(m2)) if motor == 0
            else (rc.clamp_duty(m1), None) if motor == 1 else (None, rc.clamp_duty(m1)))
    assert handler.duties == [want]


def test_duty_minus_32768_is_not_passed_on() -> None:
    """A CRC-valid duty packet can carry -32768, one past the documented -32767 (found while
    writing this target: the device handed it to the motors as is)."""
    handler = Recorder()
    device = rc.RoboClawDevice(handler)
    for command, body in ((rc.DRIVE_DUTY_BOTH, struct.pack(">hh", -32768, -32768)),
                          (rc.DRIVE_M1_DUTY, struct.pack(">h", -32768)),
                          (rc.DRIVE_M2_DUTY, struct.pack(">h", -32768))):
        device.feed(rc.with_crc(bytes((ADDRESS, command)) + body), 0.0)
    assert all(in_limits(m1) and in_limits(m2) for m1, m2 in handler.duties), handler.duties
    assert handler.duties[0] == (-rc.DUTY_MAX, -rc.DUTY_MAX)


@st.composite
def replies(draw: st.DrawFn, command: int) -> bytes:
    kind = draw(st.sampled_from(["random", "crc_valid", "crc_valid", "cut", "version"]))
    if kind == "random":
        return draw(st.binary(max_size=60))
    if kind == "version":
        text = draw(st.binary(max_size=70))
        return rc.with_crc(bytes((ADDRESS, command)) + text)[2:]
    size = rc.READ_REPLY_BYTES.get(command, draw(st.integers(0, 50)))
    data = draw(st.binary(min_size=size, max_size=size))
    reply = rc.with_crc(bytes((ADDRESS, command)) + data)[2:]
    if kind == "cut":
        reply = reply[:draw(st.integers(0, len(reply)))]
    return reply + draw(st.binary(max_size=4))


@fuzz_settings(25, 0.10)
@given(st.sampled_from(sorted(rc.READ_COMMANDS)).flatmap(
    lambda c: st.tuples(st.just(c), replies(c))))
def test_host_reads_any_reply(case: tuple[int, bytes]) -> None:
    command, reply = case
    need = rc.reply_length(command, reply)
    assert need is None or need >= 3
    try:
        data = rc.parse_read_reply(ADDRESS, command, reply)
    except rc.ReplyError as err:
        assert err.reason in ("short", "crc")
        return
    if command in (rc.READ_ENCODER_M1, rc.READ_ENCODER_M2):
        count, status = rc.decode_encoder(data)
        assert -(2**31) <= count < 2**31 and 0 <= status <= 255
    elif command == rc.READ_ENCODERS:
        m1, m2 = rc.decode_encoders(data)
        assert -(2**31) <= m1 < 2**31 and -(2**31) <= m2 < 2**31
    else:
        assert isinstance(rc.decode_version(data), str)
        assert len(data) <= rc.VERSION_MAX_BYTES


@fuzz_settings(15, 0.03)
@given(st.binary(max_size=8))
def test_host_checks_any_ack(reply: bytes) -> None:
    try:
        rc.check_ack(reply)
    except rc.ReplyError as err:
        assert err.reason in ("short", "nak")
    else:
        assert reply[:1] == bytes((rc.ACK,))


@pytest.mark.parametrize("command", [0, rc.DRIVE_DUTY_BOTH, rc.RESET_ENCODERS, 255])
def test_parse_read_reply_refuses_a_write_command(command: int) -> None:
    """A command that has no read reply is a caller's mistake: ValueError, not the
    struct.error it was (found while writing this target)."""
    with pytest.raises(ValueError, match="not a read command"):
        rc.parse_read_reply(ADDRESS, command, b"\xff\x00\x00")


EFFORTS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([1.0, -1.0, 1.0000001, -1.0000001, 1e308, -1e308]))


@fuzz_settings(20, 0.05)
@given(EFFORTS, EFFORTS, st.integers(1, rc.DUTY_MAX), st.sampled_from(["M1", "M2"]),
       st.sampled_from([-1, 1]), st.sampled_from([-1, 1]))
def test_driver_never_commands_a_duty_outside_limits(left: float, right: float, full: int,
                                                     left_motor: str, ls: int, rs: int
                                                     ) -> None:
    config = RoboClawConfig(full_speed_duty=full, left_motor=left_motor,
                            left_motor_sign=ls, right_motor_sign=rs)
    driver = RoboClawDriver("loop://", config)  # never started: no port is opened
    try:
        driver.command(WheelCommand(left, right))
    except InputError as err:
        assert "finite" in str(err)
        return
    effort = driver._effort
    handler = Recorder()
    device = rc.RoboClawDevice(handler, address=config.address)
    m1, m2 = driver._duties(*effort)
    assert device.feed(rc.duty_packet(config.address, m1, m2), 0.0) == bytes((rc.ACK,))
    assert len(handler.duties) == 1
    assert all(in_limits(d, full) for d in handler.duties[0]), (left, right, handler.duties)
