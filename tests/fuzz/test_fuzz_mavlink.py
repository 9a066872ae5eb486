"""Fuzz MAVLink decoding (robot/mavlink_backend.py): `MavlinkDecoder.feed` on random bytes
and on streams of CRC-valid frames (MAVLink 1 and 2) of the messages the backend reads,
every field drawn from its whole wire range (NaN, inf, extremes of each integer type),
mixed with garbage and split anywhere; `samples_from_message` on such messages and on
messages whose attributes are not even numbers.

The contract: never raises; every sample is finite and in range (latitude/longitude
within +-90/+-180, headings in [0, 360), speed and DOP >= 0); a message it drops is
counted; garbage without start bytes between frames loses no frame; where the stream is
split does not change what comes out.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nav.samples import (
    AttitudeReading,
    GpsFix,
    GroundSpeedReading,
    VehiclePosition,
    WheelDistanceReading,
)
from robot.mavlink_backend import _DECODERS, MavlinkDecoder, mavlink2, samples_from_message
from tests.fuzz.conftest import fuzz_settings

# A numpy RuntimeWarning means a NaN or inf went somewhere: a failure here.
pytestmark = pytest.mark.filterwarnings("error")

READ = sorted(_DECODERS)  # the messages the backend turns into samples
OTHERS = ["HEARTBEAT", "SYS_STATUS", "COMMAND_ACK", "STATUSTEXT", "RAW_IMU"]


def _class(name: str):
    return mavlink2.mavlink_map[getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")]


_FLOAT_SPECIALS = [struct.pack("<f", v) for v in (math.nan, math.inf, -math.inf, 1e38, -0.0,
                                                     6.3, -6.3, 7.0)]
_DOUBLE_SPECIALS = [struct.pack("<d", v) for v in (math.nan, math.inf, -math.inf, 1e308)]


def _layout(cls) -> list[tuple[str, str, int]]:
    """(name, type, array length) in wire order (pymavlink's ordered_fieldnames)."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    return [(name, types[name], length)
            for name, length in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True)]


_SIZES = {"char": 1, "int8_t": 1, "uint8_t": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4,
          "uint32_t": 4, "float": 4, "int64_t": 8, "uint64_t": 8, "double": 8}


@st.composite
def message(draw: st.DrawFn, names: list[str] = READ):
    """A pymavlink message of one of `names` unpacked from a random payload: every field
    anywhere in its wire range (NaN, inf and the extremes of each integer type included;
    some float fields set to such values on purpose)."""
    cls = _class(draw(st.sampled_from(names)))
    payload = bytearray(draw(st.binary(min_size=cls.unpacker.size,
                                       max_size=cls.unpacker.size)))
    offsets, at = [], 0
    for _, kind, length in _layout(cls):
        for _ in range(max(1, length) if kind != "char" else 1):
            offsets.append((at, kind))
            at += _SIZES[kind] * (length if kind == "char" and length else 1)
    for k in draw(st.lists(st.integers(0, len(offsets) - 1), max_size=4)):
        at, kind = offsets[k]
        if kind in ("float", "double"):
            special = draw(st.sampled_from(_FLOAT_SPECIALS if kind == "float"
                                           else _DOUBLE_SPECIALS))
        else:
            special = draw(st.sampled_from([b"\x00", b"\xff", b"\x7f", b"\x80"])) * _SIZES[kind]
        payload[at:at + len(special)] = special
    values = list(cls.unpacker.unpack(bytes(payload)))
    fields = {}
    for name, kind, length in _layout(cls):
        if length and kind != "char":
            fields[name], values = values[:length], values[length:]
        else:
            fields[name], values = values[0], values[1:]
    return cls(*(fields[name] for name in cls.fieldnames))


@st.composite
def frame(draw: st.DrawFn, names: list[str] = READ) -> bytes:
    msg = draw(message(names))
    mav = mavlink2.MAVLink(None, srcSystem=draw(st.sampled_from([1, 1, 2, 255])),
                           srcComponent=1)
    v1 = msg.id < 256 and draw(st.booleans())  # MAVLink 1 has one-byte ids
    return msg.pack(mav, force_mavlink1=v1)


GARBAGE_NO_MAGIC = st.binary(max_size=30).map(lambda b: b.replace(b"\xfe", b"").replace(
    b"\xfd", b""))
STREAM_PIECE = st.one_of(frame(), frame(), frame(READ + OTHERS), st.binary(max_size=40),
                         frame().map(lambda b: b[:len(b) // 2]),
                         frame().map(lambda b: b[:-1] + bytes(((b[-1] + 1) & 0xFF,))))


def check_sample(sample: object) -> None:
    if isinstance(sample, GpsFix | VehiclePosition):
        assert math.isfinite(sample.lat_deg) and -90 <= sample.lat_deg <= 90, sample
        assert math.isfinite(sample.lon_deg) and -180 <= sample.lon_deg <= 180, sample
        assert math.isfinite(sample.alt_m), sample
    if isinstance(sample, GpsFix):
        assert sample.quality >= 1 and sample.num_satellites >= 0, sample
        for value in (sample.hdop, sample.sigma_e_m, sample.sigma_n_m):
            assert value is None or (math.isfinite(value) and value >= 0), sample
    elif isinstance(sample, VehiclePosition):
        assert all(math.isfinite(v) for v in (
            sample.relative_alt_m, sample.velocity_north_mps, sample.velocity_east_mps,
            sample.velocity_down_mps)), sample
        assert sample.heading_deg is None or 0 <= sample.heading_deg < 360, sample
    elif isinstance(sample, AttitudeReading):
        assert math.isfinite(sample.roll_deg) and math.isfinite(sample.pitch_deg), sample
        assert 0 <= sample.heading_deg < 360, sample
    elif isinstance(sample, GroundSpeedReading):
        assert math.isfinite(sample.ground_speed_mps) and sample.ground_speed_mps >= 0
        assert 0 <= sample.heading_deg < 360 and math.isfinite(sample.throttle_pct), sample
    else:
        assert isinstance(sample, WheelDistanceReading), sample
        assert 1 <= len(sample.distances_m) <= 16, sample
        assert all(math.isfinite(d) for d in sample.distances_m), sample


def feed_split(stream: bytes, cuts: list[int]) -> tuple[list, MavlinkDecoder]:
    dec = MavlinkDecoder()
    out: list = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        out += dec.feed(stream[a:b], 1.0)
    return out, dec


@fuzz_settings(20, 0.08)
@given(st.binary(max_size=600))
def test_random_bytes(data: bytes) -> None:
    out, dec = feed_split(data, [])
    for sample in out:
        check_sample(sample)
    assert dec.garbage_bytes + dec.bad_frames <= len(data) + 1


@fuzz_settings(10, 0.01)
@given(st.lists(STREAM_PIECE, max_size=8), st.data())
def test_frames_and_garbage_split_anywhere(pieces: list[bytes], data: st.DataObject) -> None:
    stream = b"".join(pieces)
    whole, dec = feed_split(stream, [])
    for sample in whole:
        check_sample(sample)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    split, _ = feed_split(stream, cuts)
    assert split == whole
    assert sum(dec.rejected.values()) <= dec.messages


@fuzz_settings(8, 0.005)
@given(st.lists(st.tuples(frame(), GARBAGE_NO_MAGIC), min_size=1, max_size=6))
def test_garbage_between_frames_loses_no_frame(pairs: list[tuple[bytes, bytes]]) -> None:
    clean, clean_dec = feed_split(b"".join(f for f, _ in pairs), [])
    dirty, dirty_dec = feed_split(b"".join(g + f for f, g in pairs), [])
    assert clean_dec.messages == len(pairs) == dirty_dec.messages
    assert dirty == clean
    assert clean_dec.rejected == dirty_dec.rejected


@fuzz_settings(15, 0.02)
@given(message(READ + OTHERS), st.floats(allow_nan=True, allow_infinity=True))
def test_samples_from_message(msg, t_s: float) -> None:
    rejected: Counter = Counter()
    sample = samples_from_message(msg, t_s, rejected)
    if sample is not None:
        check_sample(sample)
        assert not rejected
    elif msg.get_type() in _DECODERS:
        assert sum(rejected.values()) == 1


NOT_NUMBERS = st.sampled_from([None, "1", "", b"\x00", [], [1.0], {}, object(), True,
                               10**30, -(10**30), math.nan, math.inf, 1e300])


@fuzz_settings(10, 0.01)
@given(st.sampled_from(READ), st.data())
def test_samples_from_message_with_non_numbers(kind: str, data: st.DataObject) -> None:
    """A message object (e.g. from another parser) whose fields are any Python values."""
    cls = _class(kind)
    good = data.draw(message([kind]))
    fields = {name: (data.draw(NOT_NUMBERS) if data.draw(st.booleans())
                     else getattr(good, name)) for name in cls.fieldnames}
    msg = SimpleNamespace(**fields, get_type=lambda: kind)
    rejected: Counter = Counter()
    sample = samples_from_message(msg, 1.0, rejected)
    if sample is None:
        assert sum(rejected.values()) == 1
    else:
        check_sample(sample)
