"""Fuzz the NMEA 0183 decoder (robot/nmea.py): random bytes, valid sentences of every type
the decoder reads with fields mutated (hostile numbers, huge fields, non-ASCII), bad
checksums, truncated sentences, a stream split anywhere.

The contract: `NmeaDecoder.feed` / `decode_line` / `flush` never raise; every framed
sentence is accounted for (accepted, ignored or rejected by one of REASONS); no record is
out of range (latitude/longitude finite and within +-90/+-180, headings and courses finite
in [0, 360), sigmas and DOPs finite and >= 0); splitting the stream does not change what
comes out.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from robot.nmea import REASONS, NmeaDecoder, NmeaHeading, NmeaPosition
from robot.nmea_config import NmeaConfig
from tests.fuzz.conftest import fuzz_settings

# A numpy RuntimeWarning means a NaN or inf went somewhere: a failure here.
pytestmark = pytest.mark.filterwarnings("error")

# One valid sentence of each type the decoder reads (and one it ignores).
BODIES = [
    "GPGGA,123519.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
    "GNGGA,000001.00,0000.000,S,00000.001,W,4,12,0.5,-10.0,M,0.0,M,1.0,0001",
    "GPRMC,123519.00,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W,A",
    "GPRMC,235959.99,A,8959.999,N,17959.999,W,0.0,359.9,311299,,,D,V",
    "GPGLL,4916.45,N,12311.12,W,225444,A,A",
    "GNGNS,014035.00,4332.69262,S,17235.48549,E,RR,13,0.9,25.63,11.24,,,S",
    "GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1",
    "GPVTG,054.7,T,034.4,M,005.5,N,010.2,K,A",
    "GPGST,123519.00,0.5,1.2,0.8,45.0,0.61,0.42,1.5",
    "GPZDA,201530.00,04,07,2002,00,00",
    "HCHDG,101.1,2.0,W,3.0,E",
    "HCHDM,238.5,M",
    "HEHDT,274.07,T",
    "GNTHS,244.28,A",
    "GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00",
]

HOSTILE_FIELDS = st.sampled_from([
    "", "-", "+", ".", "nan", "NaN", "inf", "-inf", "1e999", "-1e308", "1e308", "0x10",
    "+5", "-0", "-1", "0", "00", "60.0", "59.99999999", "9999.999", "99999.999",
    "18000.000", "9000.000", "9000.001", "18000.001", "-4807.038", "4807.038.1", "1_0",
    "9" * 200, "0." + "9" * 200, "1" * 30, "E", "W", "N", "S", "A", "V", "T", "M", "X",
    "2400000", "235960", "246060", "999999", "000000.-1", "1e5", "361", "720", "720.1",
    "-360", "-360.1", "65535", "4294967296", "010180", "320299", "290200", "00,00",
    "\u00e9", "\u00ff\u00fe", "\x00", "\x7f", " 1", "1 ", "*", "$", "!", ",",
])
FIELD = st.one_of(
    HOSTILE_FIELDS,
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=12),
    st.text(max_size=6))


def checksum(body: bytes) -> bytes:
    xor = 0
    for b in body:
        xor ^= b
    return f"{xor:02X}".encode()


def frame(body: bytes, good_checksum: bool = True, end: bytes = b"\r\n") -> bytes:
    cs = checksum(body)
    if not good_checksum:
        cs = f"{int(cs, 16) ^ 0x5A:02X}".encode()
    return b"$" + body + b"*" + cs + end


@st.composite
def mutated_sentence(draw: st.DrawFn) -> bytes:
    """A sentence of a handled type with fields replaced / dropped / added, framed with a
    valid checksum (so it reaches the field parsers) unless told otherwise."""
    fields = draw(st.sampled_from(BODIES)).split(",")
    for _ in range(draw(st.integers(0, 4))):
        i = draw(st.integers(0, len(fields) - 1))
        action = draw(st.sampled_from(["replace", "replace", "replace", "drop", "add"]))
        if action == "replace" and i > 0:
            fields[i] = draw(FIELD)
        elif action == "drop" and len(fields) > 1:
            del fields[i]
        else:
            fields.insert(i + 1, draw(FIELD))
    body = ",".join(fields).encode("utf-8", "surrogatepass")
    kind = draw(st.sampled_from(["good"] * 6 + ["bad_cs", "no_cs", "lower", "cut", "huge"]))
    if kind == "bad_cs":
        return frame(body, good_checksum=False)
    if kind == "no_cs":
        return b"$" + body + b"\r\n"
    if kind == "lower":
        return frame(body).lower()
    if kind == "cut":
        whole = frame(body)
        return whole[:draw(st.integers(0, len(whole) - 1))]
    if kind == "huge":
        return frame(body + b"," + b"1" * draw(st.integers(60, 5000)))
    return frame(body)


STREAM_PIECES = st.one_of(
    mutated_sentence(), mutated_sentence(),
    st.binary(max_size=40),
    st.sampled_from([b"\r", b"\n", b"\r\n", b"$", b"!", b"$$", b"*", b"\x00" * 8,
                     b"$GPGGA", b"!AIVDM,1,1,,A,13aG?P0P00PD;88MD5MTDww@2<0L,0*2D\r\n",
                     b"$PGRME,15.0,M,45.0,M,25.0,M*1C\r\n", b"\xff" * 100, b"x" * 300]),
)


def check_records(records: list, decoder: NmeaDecoder) -> None:
    for rec in records:
        if isinstance(rec, NmeaPosition):
            assert math.isfinite(rec.lat_deg) and -90.0 <= rec.lat_deg <= 90.0, rec
            assert math.isfinite(rec.lon_deg) and -180.0 <= rec.lon_deg <= 180.0, rec
            assert isinstance(rec.quality, int) and rec.quality >= 1, rec
            for name in ("alt_m", "speed_mps", "utc_s", "utc_time_s"):
                value = getattr(rec, name)
                assert value is None or math.isfinite(value), (name, rec)
            for name in ("hdop", "sigma_lat_m", "sigma_lon_m"):
                value = getattr(rec, name)
                assert value is None or (math.isfinite(value) and value >= 0.0), (name, rec)
            assert rec.num_satellites is None or rec.num_satellites >= 0, rec
            assert rec.course_deg is None or 0.0 <= rec.course_deg < 360.0, rec
            assert rec.utc_time_s is None or 0.0 <= rec.utc_time_s < 86401.0, rec
            fix = rec.to_fix(1.0)
            assert fix.lat_deg == rec.lat_deg
            rec.iso_time()
        else:
            assert isinstance(rec, NmeaHeading), rec
            assert math.isfinite(rec.heading_deg) and 0.0 <= rec.heading_deg < 360.0, rec
    assert set(decoder.rejected) <= set(REASONS), decoder.rejected
    accounted = (sum(decoder.rejected.values()) + sum(decoder.accepted.values())
                 + sum(decoder.ignored.values()))
    assert accounted == decoder.sentences, (decoder.sentences, decoder.rejected,
                                            decoder.accepted, decoder.ignored)
    assert len(records) <= sum(decoder.accepted.values())


CONFIGS = st.builds(NmeaConfig, max_body_chars=st.sampled_from([82, 10, 200]),
                    require_checksum=st.booleans(), hdg_apply_variation=st.booleans(),
                    one_fix_per_epoch=st.booleans())


@fuzz_settings(25, 0.20)
@given(st.binary(max_size=600), CONFIGS)
def test_random_bytes(data: bytes, config: NmeaConfig) -> None:
    dec = NmeaDecoder(config)
    out = dec.feed(data) + dec.flush()
    check_records(out, dec)


@fuzz_settings(25, 0.08)
@given(st.lists(STREAM_PIECES, max_size=20), CONFIGS, st.data())
def test_mutated_stream_split_anywhere(pieces: list[bytes], config: NmeaConfig,
                                       data: st.DataObject) -> None:
    stream = b"".join(pieces)
    whole = NmeaDecoder(config)
    out_whole = whole.feed(stream) + whole.flush()
    check_records(out_whole, whole)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    split = NmeaDecoder(config)
    out_split: list = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        out_split += split.feed(stream[a:b])
    out_split += split.flush()
    check_records(out_split, split)
    assert out_split == out_whole


@fuzz_settings(20, 0.08)
@given(st.lists(st.one_of(mutated_sentence(), st.binary(max_size=30),
                          st.text(max_size=30)), min_size=1, max_size=6), CONFIGS)
def test_decode_line(lines: list, config: NmeaConfig) -> None:
    """decode_line on bytes or text (str is encoded as Latin-1 with replacement)."""
    dec = NmeaDecoder(config)
    out: list = []
    for line in lines:
        out += dec.decode_line(line)
        if isinstance(line, bytes):
            dec.break_stream()
    check_records(out, dec)


def test_every_handled_template_decodes() -> None:
    """The templates are valid (else the mutations test nothing): each decodes or is an
    aux/ignored sentence, none is rejected."""
    dec = NmeaDecoder(NmeaConfig(one_fix_per_epoch=False, one_heading_per_epoch=False))
    out = dec.feed(b"".join(frame(b.encode()) for b in BODIES))
    check_records(out, dec)
    assert not dec.rejected, dec.rejected
    assert len(out) == 10  # 6 positions, 4 headings
