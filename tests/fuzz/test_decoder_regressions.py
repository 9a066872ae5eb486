"""Every input that ever broke a decoder's fuzz contract (tests/fuzz/test_fuzz_nmea.py,
test_fuzz_roboclaw.py, test_fuzz_mavlink.py, test_fuzz_runlog.py), run again with the
same checks. Add each new find here, with what it broke."""

from __future__ import annotations

import pytest

from robot.nmea import NmeaDecoder
from robot.nmea_config import NmeaConfig
from tests.fuzz.test_fuzz_nmea import check_records

# (what broke, the stream, the split points): NMEA finds.
NMEA_FINDS = [
    # A valid GGA behind 100 bytes of noise with no line end between them was dropped
    # with the noise when the stream was split inside the GGA (the "no line end for too
    # long" discard threw away the whole buffer).
    ("sentence behind a noise burst",
     b"$GPGGA,,123519.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*45\r\n"
     + b"\xff" * 100
     + b"$GPGGA,123519.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*69\r\n",
     [170]),
    # GGA fix quality -1 was a fix with quality -1.
    ("negative fix quality",
     b"$GPGGA,123519.00,4807.038,N,01131.000,E,-1,08,0.9,545.4,M,46.9,M,,*44\r\n", []),
]


@pytest.mark.parametrize("what,stream,cuts", NMEA_FINDS, ids=[w for w, _, _ in NMEA_FINDS])
def test_nmea_find(what: str, stream: bytes, cuts: list[int]) -> None:
    config = NmeaConfig(require_checksum=False, one_fix_per_epoch=False)
    whole = NmeaDecoder(config)
    out_whole = whole.feed(stream) + whole.flush()
    check_records(out_whole, whole)
    split = NmeaDecoder(config)
    out_split: list = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        out_split += split.feed(stream[a:b])
    out_split += split.flush()
    check_records(out_split, split)
    assert out_split == out_whole


def test_mavlink_wheel_distance_count_beyond_its_distances() -> None:
    """A WHEEL_DISTANCE whose count exceeds the distances it carries (a message object
    from another parser) gave a reading with no distances (fuzz find)."""
    from collections import Counter
    from types import SimpleNamespace

    from robot.mavlink_backend import samples_from_message

    msg = SimpleNamespace(time_usec=0, count=True, distance="",
                          get_type=lambda: "WHEEL_DISTANCE")
    rejected: Counter = Counter()
    assert samples_from_message(msg, 1.0, rejected) is None
    assert rejected == {"WHEEL_DISTANCE": 1}
    msg = SimpleNamespace(time_usec=0, count=3, distance=[1.0, 2.0],
                          get_type=lambda: "WHEEL_DISTANCE")
    assert samples_from_message(msg, 1.0) is None


def test_mavlink_global_position_with_a_non_finite_heading() -> None:
    """GLOBAL_POSITION_INT from an object whose hdg is inf (not a pymavlink integer) gave a
    NaN heading and a RuntimeWarning (fuzz find, make fuzz)."""
    from types import SimpleNamespace

    from robot.mavlink_backend import samples_from_message

    for bad in (float("inf"), float("nan")):
        msg = SimpleNamespace(time_boot_ms=0, lat=450000000, lon=70000000, alt=0,
                              relative_alt=0, vx=0, vy=0, vz=bad, hdg=bad,
                              get_type=lambda: "GLOBAL_POSITION_INT")
        assert samples_from_message(msg, 1.0) is None


def test_mutating_a_config_keeps_its_integer_keys() -> None:
    """make fuzz find in the harness itself: the mutation strategy copied documents by a
    JSON round trip, turning YAML's integer keys (nav.yaml's per-quality tables) into
    strings, and then failed (KeyError) on a path it had just listed."""
    from tests.fuzz.strategies import paths, replaced

    doc = {"ekf": {"uere": {1: 5.0, 4: 0.02}}}
    for path in paths(doc):
        replaced(doc, path, None)
    assert replaced(doc, ("ekf", "uere", 4), 1.0) == {"ekf": {"uere": {1: 5.0, 4: 1.0}}}
