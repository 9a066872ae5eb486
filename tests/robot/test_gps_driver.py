"""NMEA GPS/compass driver over real pseudo-terminals and loop://: samples, faults, stop."""

from __future__ import annotations

import threading
import time

import pytest

from config.errors import InputError
from robot.gps import NmeaCompass, NmeaGps, NmeaReceiver
from robot.interfaces import CompassSource, GpsSource
from robot.pty_port import PtyPort
from robot.serial_link import SerialLink
from tests.robot.polling import wait_until
from tests.robot.test_nmea import GGA, sentence


def gga_at(k: int) -> bytes:
    hh, mm, ss = 12, 30 + k // 60, k % 60
    return sentence(GGA.replace("123519.00", f"{hh:02d}{mm:02d}{ss:02d}.00")
                    .replace("4807.038", f"4807.{k:03d}"))


def test_protocols_are_implemented() -> None:
    assert isinstance(NmeaReceiver.__new__(NmeaReceiver), GpsSource)
    assert isinstance(NmeaCompass.__new__(NmeaCompass), CompassSource)


def test_fixes_over_a_pty_are_stamped_at_receipt(tmp_path) -> None:
    with PtyPort(tmp_path / "gps") as dev, NmeaGps(dev.path, baudrate=4800) as gps:
        got = []
        for k in range(5):
            before = time.monotonic()
            dev.write(gga_at(k))
            assert wait_until(lambda n=k: len(got) > n or bool(got.extend(gps.read_gps())))
            assert before <= got[-1].t_s <= time.monotonic()
        assert [round((f.lat_deg - 48) * 60, 3) for f in got] == [7.0 + k / 1000 for k in
                                                                  range(5)]
        assert gps.read_gps() == []  # nothing new: empty, never blocking
        stats = gps.stats
        assert stats.fixes == 5 and stats.rejected == {}


def test_read_never_blocks_while_the_reader_is_busy(tmp_path) -> None:
    with PtyPort() as dev, NmeaGps(dev.path) as gps:
        t0 = time.monotonic()
        for _ in range(200):
            gps.read_gps()
            gps.read_compass()
        assert time.monotonic() - t0 < 0.5


def test_unplug_is_a_gap_and_the_link_comes_back(tmp_path) -> None:
    dev = PtyPort(tmp_path / "gps")
    gps = NmeaGps(dev.path, reopen_initial_s=0.02, reopen_max_s=0.1).start()
    try:
        dev.write(gga_at(0))
        assert wait_until(lambda: gps.stats.fixes == 1)
        dev.write(gga_at(1)[:20])          # half a sentence, then the cable goes
        time.sleep(0.1)
        dev.unplug()
        assert wait_until(lambda: gps.stats.link.gaps == 1)
        time.sleep(0.2)
        dev.replug()
        assert wait_until(lambda: gps.stats.link.reopens == 1)
        time.sleep(0.05)
        dev.write(gga_at(1)[20:] + gga_at(2))   # the rest of the old one must not join
        assert wait_until(lambda: gps.stats.fixes == 2)
        fixes = gps.read_gps()
        assert [round((f.lat_deg - 48) * 60, 3) for f in fixes] == [7.0, 7.002]
        stats = gps.stats
        assert stats.rejected.get("gap") == 1
        assert stats.link.open_failures >= 1
    finally:
        assert gps.stop(timeout_s=2.0)
        dev.close()


def test_garbage_and_bad_checksums_are_counted_valid_ones_still_come(tmp_path) -> None:
    with PtyPort() as dev, NmeaReceiver(dev.path) as rx:
        bad = bytearray(gga_at(1))
        bad[10] ^= 0x01  # a digit of the time: the checksum no longer matches
        dev.write(b"\x00\xff\xfe garbage\r\n" + bytes(bad) + gga_at(2)
                  + sentence("HCHDG,90.0,,,,") + gga_at(3) + sentence("GPHDT,91.5,T"))
        assert wait_until(lambda: rx.stats.fixes == 2 and rx.stats.headings == 2)
        rej = rx.stats.rejected
        assert rej.get("checksum") == 1 and rej.get("garbage", 0) + rej.get("binary", 0) >= 1
        heads = rx.read_compass()
        assert [(h.heading_deg, h.is_true) for h in heads] == [(90.0, False), (91.5, True)]


def test_loop_url_works_unchanged() -> None:
    got: list[bytes] = []
    link = SerialLink("loop://", lambda data, t: got.append(data)).start()
    try:
        link.write(gga_at(3))
        assert wait_until(lambda: b"".join(got) == gga_at(3))
    finally:
        assert link.stop()


def test_a_missing_port_is_a_clear_error_naming_it() -> None:
    with pytest.raises(InputError, match="/dev/does-not-exist: cannot open"):
        NmeaGps("/dev/does-not-exist").start()


def test_stop_joins_the_thread() -> None:
    with PtyPort() as dev:
        gps = NmeaGps(dev.path).start()
        assert gps.stop(timeout_s=1.0)
        assert not [t for t in threading.enumerate() if t.name == f"nmea {dev.path}"]


def test_a_failing_consumer_does_not_end_the_link() -> None:
    calls: list[bytes] = []

    def consumer(data: bytes, t: float) -> None:
        calls.append(data)
        if len(calls) == 1:
            raise RuntimeError("consumer bug")

    link = SerialLink("loop://", consumer).start()
    try:
        link.write(b"a")
        assert wait_until(lambda: len(calls) == 1)
        link.write(b"b")
        assert wait_until(lambda: len(calls) == 2)
        assert link.callback_errors == 1 and "consumer bug" in link.stats.last_error
    finally:
        assert link.stop()


def test_sentences_of_one_chunk_get_their_wire_times(tmp_path) -> None:
    """Three compass sentences written at once (a starved reader reads them as one chunk)
    are stamped apart and in order, none after its receipt."""
    from tests.robot.test_nmea import sentence as nmea

    burst = b"".join(nmea(f"HCHDT,{h:.1f},T") for h in (10.0, 11.0, 12.0))
    with PtyPort(tmp_path / "compass") as dev:
        before = time.monotonic()
        compass = NmeaCompass(dev.path, baudrate=4800).start()
        try:
            dev.write(burst)
            got: list = []
            assert wait_until(lambda: len(got) >= 3
                              or bool(got.extend(compass.read_compass())))
            after = time.monotonic()
        finally:
            compass.stop()
    stamps = [r.t_s for r in got]
    assert [r.heading_deg for r in got] == [10.0, 11.0, 12.0]
    assert stamps == sorted(stamps) and len(set(stamps)) == 3
    assert before <= stamps[0] and stamps[-1] <= after  # never before the port opened


def test_stamps_of_split_and_joined_chunks_strictly_increase() -> None:
    receiver = NmeaReceiver.__new__(NmeaReceiver)
    receiver._byte_s = 10 / 4800
    receiver._last_stamp_s = 99.0  # the port opened at 99 s
    stream = b"$A*00\r\n$B*00\r\n$C"
    first = receiver._sentence_times(stream, 100.0)
    assert [p for p, _ in first] == [b"$A*00\r\n", b"$B*00\r\n", b"$C"]
    t = [s for _, s in first]
    assert t[2] == 100.0 and t[1] == pytest.approx(100.0 - 2 * 10 / 4800)
    assert t[0] == pytest.approx(t[1] - 7 * 10 / 4800)
    # the next chunk came 1 ms later: its wire time would put it before the last stamp
    second = receiver._sentence_times(b"*00\r\n" + b"$D*00\r\n" * 20, 100.001)
    stamps = t + [s for _, s in second]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    # a burst in the first chunk after opening is not dated before the opening
    opened = NmeaReceiver.__new__(NmeaReceiver)
    opened._byte_s, opened._last_stamp_s = 10 / 4800, 50.0
    assert all(s > 50.0 for _, s in opened._sentence_times(b"$D*00\r\n" * 40, 50.01))


def test_an_unplugged_ports_link_is_gone_before_its_pty_number_is_freed(tmp_path,
                                                                        monkeypatch) -> None:
    # Once a pty is closed, its /dev/pts number is the next one any process is given
    # (another rig, a terminal): a client still reading the number, or a link that still
    # names it, reaches that stranger. So unplug and close remove the link first.
    import os

    import robot.pty_port

    port = PtyPort(tmp_path / "compass")
    link = tmp_path / "compass"
    seen: list[bool] = []
    real_close = os.close

    def close(fd: int) -> None:
        seen.append(link.exists() or link.is_symlink())
        real_close(fd)

    monkeypatch.setattr(robot.pty_port.os, "close", close)
    freed = port.pty_name
    port.unplug()
    assert seen and not any(seen)  # no fd closed while the link still named the pty
    monkeypatch.setattr(robot.pty_port.os, "close", real_close)
    stranger, stranger_slave = os.openpty()
    try:
        # (usually the kernel hands the freed number straight to the next pty)
        if os.ttyname(stranger_slave) == freed:
            port.replug()
            assert os.path.realpath(link) == port.pty_name != freed
        seen.clear()
        monkeypatch.setattr(robot.pty_port.os, "close", close)
        port.close()
        assert not any(seen) and not link.exists()
    finally:
        monkeypatch.setattr(robot.pty_port.os, "close", real_close)
        os.close(stranger)
        os.close(stranger_slave)
