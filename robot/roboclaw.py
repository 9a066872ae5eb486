"""RoboClaw packet serial: the protocol both sides speak (pure: bytes in, bytes out).

The documented protocol of Basicmicro's RoboClaw motor controllers, only the commands
old firmware has too: 32/33 signed duty M1/M2, 34 both duties, 16/17 encoder M1/M2 with
status, 78 both encoders, 20 reset encoders, 21 firmware version.

- A write is `address, command, data..., crc16` (big-endian fields); the controller
  answers 0xFF when the CRC matched, and nothing when it did not.
- A read is `address, command`; the reply is `data..., crc16` where the CRC covers the
  address and command sent plus the data returned.
- CRC16-CCITT: polynomial 0x1021, initial value 0, no reflection, no final XOR.

`RoboClawDevice` is the controller's side (for the rig and tests): it frames what a host
sends, checks CRCs, hands duties and encoder resets to a handler, and builds replies.
The host driver is robot/roboclaw_driver.py.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

DEFAULT_ADDRESS = 0x80
ACK = 0xFF
DUTY_MAX = 32767

DRIVE_M1_DUTY = 32
DRIVE_M2_DUTY = 33
DRIVE_DUTY_BOTH = 34
READ_ENCODER_M1 = 16
READ_ENCODER_M2 = 17
READ_ENCODERS = 78
RESET_ENCODERS = 20
READ_VERSION = 21

# Data bytes a host sends after address+command (writes also send a 2-byte CRC).
WRITE_DATA_BYTES = {DRIVE_M1_DUTY: 2, DRIVE_M2_DUTY: 2, DRIVE_DUTY_BOTH: 4, RESET_ENCODERS: 0}
READ_COMMANDS = frozenset({READ_ENCODER_M1, READ_ENCODER_M2, READ_ENCODERS, READ_VERSION})
# Reply data bytes before the CRC (the version string ends in "\n\0", up to 48 bytes).
READ_REPLY_BYTES = {READ_ENCODER_M1: 5, READ_ENCODER_M2: 5, READ_ENCODERS: 8}
VERSION_MAX_BYTES = 48

# Encoder status byte (commands 16/17).
STATUS_UNDERFLOW = 0x01
STATUS_BACKWARD = 0x02
STATUS_OVERFLOW = 0x04


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC16-CCITT (poly 0x1021, init 0) of `data`, continuing from `crc`."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


def with_crc(data: bytes) -> bytes:
    return data + struct.pack(">H", crc16(data))


class ReplyError(Exception):
    """A reply that cannot be trusted: `reason` is 'short', 'crc' or 'nak'."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}{': ' + detail if detail else ''}")
        self.reason = reason


def clamp_duty(duty: int) -> int:
    return max(-DUTY_MAX, min(DUTY_MAX, int(duty)))


# ---- host side: requests and their replies ---------------------------------------------
def duty_packet(address: int, m1_duty: int, m2_duty: int) -> bytes:
    """Command 34: both motors' signed duty (-32767..32767)."""
    return with_crc(struct.pack(">BBhh", address, DRIVE_DUTY_BOTH, clamp_duty(m1_duty),
                                clamp_duty(m2_duty)))


def single_duty_packet(address: int, motor: int, duty: int) -> bytes:
    """Command 32 (motor 1) or 33 (motor 2)."""
    command = DRIVE_M1_DUTY if motor == 1 else DRIVE_M2_DUTY
    return with_crc(struct.pack(">BBh", address, command, clamp_duty(duty)))


def reset_packet(address: int) -> bytes:
    return with_crc(bytes((address, RESET_ENCODERS)))


def read_request(address: int, command: int) -> bytes:
    if command not in READ_COMMANDS:
        raise ValueError(f"not a read command: {command}")
    return bytes((address, command))


def check_ack(reply: bytes) -> None:
    if len(reply) < 1:
        raise ReplyError("short", "no acknowledgement")
    if reply[0] != ACK:
        raise ReplyError("nak", f"0x{reply[0]:02x} instead of 0xff")


def reply_length(command: int, received: bytes) -> int | None:
    """Bytes the reply to `command` has in all (CRC included), or None while unknown
    (the version string: until its terminating NUL has arrived)."""
    if command in READ_REPLY_BYTES:
        return READ_REPLY_BYTES[command] + 2
    if command == READ_VERSION:
        end = received.find(b"\x00")
        if end >= 0:
            return end + 1 + 2
        return VERSION_MAX_BYTES + 2 if len(received) >= VERSION_MAX_BYTES + 2 else None
    return 1


def parse_read_reply(address: int, command: int, reply: bytes) -> bytes:
    """The data of a read reply after checking its length and CRC (ReplyError if not)."""
    if command not in READ_COMMANDS:
        raise ValueError(f"not a read command: {command}")
    need = reply_length(command, reply)
    if need is None or len(reply) < need:
        raise ReplyError("short", f"{len(reply)} bytes")
    data, crc = reply[:need - 2], reply[need - 2:need]
    if struct.unpack(">H", crc)[0] != crc16(bytes((address, command)) + data):
        raise ReplyError("crc")
    return data


def _int32(raw: int) -> int:
    return raw - (1 << 32) if raw >= 1 << 31 else raw


def decode_encoder(data: bytes) -> tuple[int, int]:
    """Commands 16/17: (count as a signed 32-bit register, status byte)."""
    if len(data) < 5:
        raise ReplyError("short", f"{len(data)} bytes")
    raw, status = struct.unpack(">IB", data[:5])
    return _int32(raw), status


def decode_encoders(data: bytes) -> tuple[int, int]:
    """Command 78: (M1 count, M2 count), signed 32-bit registers."""
    if len(data) < 8:
        raise ReplyError("short", f"{len(data)} bytes")
    m1, m2 = struct.unpack(">II", data[:8])
    return _int32(m1), _int32(m2)


def decode_version(data: bytes) -> str:
    return data.split(b"\x00", 1)[0].decode("ascii", "replace").strip()


# ---- controller side --------------------------------------------------------------------
class DeviceHandler:
    """What a RoboClawDevice drives: override in the rig (the simulated motors)."""

    version = "USB Roboclaw 2x7a v4.1.34 (avloc rig)"

    def set_duty(self, m1_duty: int | None, m2_duty: int | None) -> None:
        """A duty for either motor (None: unchanged), -32767..32767."""

    def encoders(self) -> tuple[int, int]:
        return 0, 0

    def reset_encoders(self) -> None:
        """Both counters to zero."""


@dataclass
class DeviceStats:
    packets: int = 0
    bad_crc: int = 0
    unknown: int = 0
    other_address: int = 0


class RoboClawDevice:
    """The controller's end: `feed(data, t_s)` -> the reply bytes to send back.

    A partial packet older than `packet_timeout_s` is dropped (RoboClaw discards a packet
    whose bytes stop coming), so a host that gave up mid-packet cannot desynchronise it.
    `reply_filter(command, reply) -> reply` lets the rig inject faults (lose or corrupt).
    """

    def __init__(self, handler: DeviceHandler, address: int = DEFAULT_ADDRESS,
                 packet_timeout_s: float = 0.01,
                 reply_filter: Callable[[int, bytes], bytes] | None = None) -> None:
        self.handler = handler
        self.address = address
        self.packet_timeout_s = packet_timeout_s
        self.reply_filter = reply_filter
        self.stats = DeviceStats()
        self.commands: Counter[int] = Counter()
        self._buf = bytearray()
        self._last_t: float | None = None

    def feed(self, data: bytes, t_s: float) -> bytes:
        if self._last_t is not None and t_s - self._last_t > self.packet_timeout_s:
            self._buf.clear()
        self._last_t = t_s
        self._buf += data
        out = bytearray()
        while len(self._buf) >= 2:
            reply, used = self._packet()
            if used == 0:
                break  # incomplete: wait for more bytes
            del self._buf[:used]
            if reply:
                out += reply
        return bytes(out)

    def _packet(self) -> tuple[bytes, int]:
        buf = self._buf
        address, command = buf[0], buf[1]
        if address != self.address:
            self.stats.other_address += 1
            return b"", 1  # not for us (or noise): resynchronise byte by byte
        if command in READ_COMMANDS:
            self.stats.packets += 1
            self.commands[command] += 1
            return self._filtered(command, self._read_reply(command)), 2
        if command not in WRITE_DATA_BYTES:
            self.stats.unknown += 1
            return b"", 1
        size = 2 + WRITE_DATA_BYTES[command] + 2
        if len(buf) < size:
            return b"", 0
        packet = bytes(buf[:size])
        if struct.unpack(">H", packet[-2:])[0] != crc16(packet[:-2]):
            self.stats.bad_crc += 1
            return b"", size  # RoboClaw stays silent on a bad CRC
        self.stats.packets += 1
        self.commands[command] += 1
        body = packet[2:-2]
        # A signed 16-bit field can hold -32768, one past the documented range: saturate.
        if command == DRIVE_DUTY_BOTH:
            m1, m2 = struct.unpack(">hh", body)
            self.handler.set_duty(clamp_duty(m1), clamp_duty(m2))
        elif command == DRIVE_M1_DUTY:
            self.handler.set_duty(clamp_duty(struct.unpack(">h", body)[0]), None)
        elif command == DRIVE_M2_DUTY:
            self.handler.set_duty(None, clamp_duty(struct.unpack(">h", body)[0]))
        elif command == RESET_ENCODERS:
            self.handler.reset_encoders()
        return self._filtered(command, bytes((ACK,))), size

    def _read_reply(self, command: int) -> bytes:
        head = bytes((self.address, command))
        if command == READ_VERSION:
            text = self.handler.version.encode("ascii")[:VERSION_MAX_BYTES - 2]
            data = text + b"\n\x00"
        elif command == READ_ENCODERS:
            m1, m2 = self.handler.encoders()
            data = struct.pack(">II", m1 & 0xFFFFFFFF, m2 & 0xFFFFFFFF)
        else:
            m1, m2 = self.handler.encoders()
            count = m1 if command == READ_ENCODER_M1 else m2
            data = struct.pack(">IB", count & 0xFFFFFFFF, 0x80)
        return data + struct.pack(">H", crc16(head + data))

    def _filtered(self, command: int, reply: bytes) -> bytes:
        return self.reply_filter(command, reply) if self.reply_filter is not None else reply
