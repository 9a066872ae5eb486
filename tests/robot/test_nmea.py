"""NMEA decoder unit tests: framing split anywhere, vetting rules, counted rejections."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from robot.nmea import HEADING_FALLBACK, REASONS, NmeaDecoder, NmeaHeading, NmeaPosition
from robot.nmea_config import NmeaConfig


def sentence(body: str, lower: bool = False) -> bytes:
    xor = 0
    for ch in body.encode("ascii"):
        xor ^= ch
    cs = f"{xor:02x}" if lower else f"{xor:02X}"
    return f"${body}*{cs}\r\n".encode("ascii")


GGA = "GPGGA,123519.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
RMC = "GPRMC,123519.00,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W,A"
GST = "GPGST,123519.00,0.5,1.2,0.8,45.0,0.61,0.42,1.5"
STREAM = (sentence(GST) + sentence(GGA) + sentence(RMC) + sentence("HCHDG,101.1,2.0,W,3.0,E")
          + sentence("GPHDT,274.07,T") + sentence("GNTHS,244.28,A") + sentence("APHDM,218.6,M")
          + sentence(GGA.replace("123519", "123520").replace("4807.038", "4807.040")))


def _decode(data: bytes, **cfg: object) -> tuple[list, NmeaDecoder]:
    dec = NmeaDecoder(NmeaConfig(**cfg))
    return dec.feed(data) + dec.flush(), dec


def test_a_stream_decodes_into_fixes_and_headings() -> None:
    # every heading sentence decoded (by default an epoch's headings give one reading)
    out, dec = _decode(STREAM, one_heading_per_epoch=False)
    fixes = [r for r in out if isinstance(r, NmeaPosition)]
    heads = [r for r in out if isinstance(r, NmeaHeading)]
    assert len(fixes) == 2  # the RMC repeats the first GGA's epoch
    first = fixes[0]
    assert first.lat_deg == pytest.approx(48 + 7.038 / 60, abs=1e-12)
    assert first.lon_deg == pytest.approx(11 + 31.0 / 60, abs=1e-12)
    assert (first.quality, first.num_satellites, first.hdop, first.alt_m) == (1, 8, 0.9, 545.4)
    assert (first.sigma_lat_m, first.sigma_lon_m) == (0.61, 0.42)
    fix = first.to_fix(12.5)
    assert (fix.t_s, fix.sigma_e_m, fix.sigma_n_m) == (12.5, 0.42, 0.61)
    # Date from the RMC: the second fix has an absolute UTC time.
    assert fixes[1].iso_time() == "1994-03-23T12:35:20.000Z"
    assert fixes[1].speed_mps == pytest.approx(22.4 * 1852 / 3600)
    assert [(h.sentence, h.is_true) for h in heads] == [
        ("HDG", False), ("HDT", True), ("THS", True), ("HDM", False)]
    assert heads[0].heading_deg == pytest.approx(99.1)  # 101.1 - 2.0 W deviation
    assert heads[0].to_reading(3.0).is_true is False
    assert not dec.rejected


def test_hdg_with_variation_gives_true_heading_when_configured() -> None:
    out, _ = _decode(sentence("HCHDG,359.0,,,3.0,E"), hdg_apply_variation=True)
    assert out[0].is_true and out[0].heading_deg == pytest.approx(2.0)


@given(st.lists(st.integers(0, len(STREAM)), max_size=12))
def test_split_anywhere_gives_the_same_records(cuts: list[int]) -> None:
    whole, _ = _decode(STREAM)
    dec = NmeaDecoder()
    out: list = []
    bounds = [0, *sorted(cuts), len(STREAM)]
    for a, b in zip(bounds, bounds[1:], strict=False):
        out += dec.feed(STREAM[a:b])
    assert out + dec.flush() == whole


def test_lower_case_checksum_accepted_missing_refused_by_default() -> None:
    out, _ = _decode(sentence(GGA, lower=True))
    assert len(out) == 1
    bare = f"${GGA}\r\n".encode()
    out, dec = _decode(bare)
    assert out == [] and dec.rejected["no_checksum"] == 1
    out, _ = _decode(bare, require_checksum=False)
    assert len(out) == 1


@pytest.mark.parametrize(("body", "reason"), [
    (GGA.replace(",1,08,", ",0,08,"), "no_fix_quality"),
    (GGA.replace(",1,08,", ",1,00,"), "no_satellites"),
    (RMC.replace(",A,4807", ",V,4807"), "no_fix_status"),
    (RMC.replace(",W,A", ",W,N"), "no_fix_mode"),
    ("GPGLL,4807.038,N,01131.000,E,123519,V,N", "no_fix_status"),
    ("GPGGA,123519,,,,,1,08,0.9,,M,,M,,", "empty_fields"),
    ("GPRMC,,V,,,,,,,,,,N", "no_fix_status"),
    ("GPGGA,123519,4807.038,N,18131.000,E,1,08,0.9,1,M,1,M,,", "bad_coordinates"),
    ("GPGGA,123519,4867.038,N,01131.000,E,1,08,0.9,1,M,1,M,,", "bad_coordinates"),
    ("GPGGA,123519,4807.038,X,01131.000,E,1,08,0.9,1,M,1,M,,", "bad_coordinates"),
    (GGA.replace("GPGGA", "WIGGA"), "talker"),
    ("GNGNS,120213.000,5957.0062,N,01100.6429,E,NNN,11,1.3,168.9,39.5,,,", "no_fix_mode"),
    ("GNGNS,120213.000,5957.0062,N,01100.6429,E,NDD,11,1.3,168.9,39.5,,,V", "no_fix_status"),
    ("GPHDT,,T", "empty_fields"),
    ("GNTHS,244.28,V", "no_fix_status"),
    ("GPGGA,12x519,4807.038,N,01131.000,E,1,08,0.9,1,M,1,M,,", "malformed"),
])
def test_no_fix_cases_are_refused_by_reason(body: str, reason: str) -> None:
    out, dec = _decode(sentence(body))
    assert out == []
    assert dict(dec.rejected) == {reason: 1}


def test_gga_repeating_its_time_is_stale() -> None:
    moved = GGA.replace("4807.038", "4807.050")
    out, dec = _decode(sentence(GGA) + sentence(moved))
    assert len(out) == 1 and dec.rejected["stale_gga"] == 1


@pytest.mark.parametrize(("data", "reason"), [
    (b"hello world\r\n", "garbage"),
    (b"$GPGGA,1\x00\x01\xff,2*00\r\n", "binary"),
    (sentence("GPGSV," + "1" * 100), "too_long"),
    (sentence(GGA)[:30] + sentence(RMC), "truncated"),
    (sentence(GGA).replace(b"*", b"*0"), "malformed"),
    (sentence(GGA)[:-4] + b"00\r\n", "checksum"),
])
def test_garbage_is_counted_by_reason(data: bytes, reason: str) -> None:
    _, dec = _decode(data)
    assert dec.rejected[reason] == 1


def test_a_line_that_never_ends_is_dropped_once() -> None:
    dec = NmeaDecoder()
    assert dec.feed(b"$GPGSV") == []
    for _ in range(50):
        assert dec.feed(b"x" * 40) == []
    assert dec.feed(b"tail\r\n" + sentence(GGA)) != []
    assert dec.rejected["too_long"] == 1
    assert len(dec._buf) == 0


def test_sentences_cut_by_the_next_start_are_counted_not_buffered() -> None:
    """Fifty sentence starts and no line end: each is a truncated sentence (as when the
    line is read in one piece), the buffer stays bounded, and what follows decodes."""
    dec = NmeaDecoder()
    for _ in range(50):
        assert dec.feed(b"$GPGSV" + b"x" * 40) == []
        assert len(dec._buf) <= dec.config.max_body_chars + 16
    assert dec.feed(b"tail\r\n" + sentence(GGA)) != []
    assert dec.rejected["truncated"] == 49 and dec.rejected["no_checksum"] == 1


def test_a_sentence_behind_a_noise_burst_is_not_lost() -> None:
    """Noise with no line end, longer than any sentence, then a sentence: found however
    the stream is split (fuzz find: the split case dropped it with the noise)."""
    stream = b"\xff" * 100 + sentence(GGA)
    for cut in range(len(stream) + 1):
        dec = NmeaDecoder()
        out = dec.feed(stream[:cut]) + dec.feed(stream[cut:])
        assert len(out) == 1 and out[0].sentence == "GGA", cut
        assert dec.rejected == {"binary": 1} or dec.rejected == {"garbage": 1}, cut


def test_a_gap_drops_the_partial_sentence() -> None:
    dec = NmeaDecoder()
    whole = sentence(GGA)
    dec.feed(whole[:25])
    dec.break_stream()
    out = dec.feed(whole[25:] + sentence(RMC))
    assert [r.sentence for r in out] == ["RMC"]  # never the two halves joined
    assert dec.rejected["gap"] == 1


@given(st.binary(max_size=400))
def test_decoder_is_total(data: bytes) -> None:
    dec = NmeaDecoder()
    dec.feed(data)
    dec.flush()
    assert set(dec.rejected) <= set(REASONS)
    assert sum(dec.rejected.values()) + sum(dec.ignored.values()) + sum(
        dec.accepted.values()) == dec.sentences


def _epochs(n: int, *headings: str) -> bytes:
    """n one-second epochs, each a GGA then the given heading sentences ({} = a heading)."""
    out = b""
    for k in range(n):
        out += sentence(GGA.replace("123519", f"1235{19 + k:02d}"))
        for h in headings:
            out += sentence(h.format(f"{100.0 + k:.2f}"))
    return out


@pytest.mark.parametrize("order", [("GNTHS,{},A", "GNHDT,{},T"), ("GNHDT,{},T", "GNTHS,{},A")])
def test_one_heading_an_epoch_from_two_sentences(order: tuple[str, str]) -> None:
    out, dec = _decode(_epochs(5, *order))
    heads = [r for r in out if isinstance(r, NmeaHeading)]
    # one reading an epoch, the epoch's own value, from THS (the better kind) once it is seen
    assert [h.heading_deg for h in heads] == pytest.approx([100.0, 101.0, 102.0, 103.0, 104.0])
    assert [h.sentence for h in heads[1:]] == ["THS"] * 4
    assert dec.same_heading == 5 and dec.accepted["THS"] == dec.accepted["HDT"] == 5
    every, _ = _decode(_epochs(5, *order), one_heading_per_epoch=False)
    assert sum(isinstance(r, NmeaHeading) for r in every) == 10


def test_headings_fall_back_when_the_chosen_sentence_stops() -> None:
    # THS valid for 2 epochs, then flagged not valid (V) for 5 while HDT goes on, then valid
    data = (_epochs(2, "GNTHS,{},A", "GNHDT,{},T") + _epochs(5, "GNTHS,{},V", "GNHDT,{},T")
            + _epochs(2, "GNTHS,{},A", "GNHDT,{},T"))
    out, dec = _decode(data)
    heads = [r.sentence for r in out if isinstance(r, NmeaHeading)]
    # 2 THS; the third HDT in a row without a valid THS takes over (epoch 2's counts:
    # one epoch has no heading), so HDT for epochs 4-7; then THS again from epoch 8
    assert heads == ["THS", "THS"] + ["HDT"] * HEADING_FALLBACK + ["HDT", "THS", "THS"]
    assert dec.rejected["no_fix_status"] == 5


def test_a_compass_without_times_gives_one_reading_a_pair() -> None:
    data = b"".join(sentence(f"HCHDG,{90.0 + k:.1f},,,") + sentence(f"HCHDT,{91.0 + k:.1f},T")
                    for k in range(6))
    out, dec = _decode(data)
    heads = [r for r in out if isinstance(r, NmeaHeading)]
    # the first HDG, then one HDT a pair (no epoch times: the first pair gives both)
    assert [h.sentence for h in heads] == ["HDG"] + ["HDT"] * 6
    assert dec.same_heading == 5
