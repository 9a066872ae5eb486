"""`avloc nmea`: gpsd logs in, JSON lines out; live ports; bad ports exit 2 in bounded time."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from robot.pty_port import PtyPort
from tests.robot.test_nmea import GGA, sentence
from tools.cli import main

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "nmea_gpsd"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"{DATA} absent (shared data)")
from tests.robot.test_hil import RUNNER  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
# Ctrl-C reaches a foreground tool whose SIGINT is Python's default handler; a test run started
# as a background job of a non-interactive shell passes SIGINT on ignored, so the tool under
# test restores the default first (else the SIGINT test waits for nothing).
INTERRUPTIBLE_TOOL = [sys.executable, "-c",
                      "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
                      + RUNNER]


@needs_data
def test_a_gpsd_log_gives_one_json_line_per_fix(capsys) -> None:
    assert main(["nmea", str(DATA / "ublox-zed-f9p-nmea.log"), "--json"]) == 0
    out, err = capsys.readouterr()
    lines = [json.loads(line) for line in out.splitlines()]
    gpsd = [json.loads(line) for line in (DATA / "ublox-zed-f9p-nmea.log.chk").read_text()
            .splitlines() if line.startswith('{"class":"TPV"') and '"lat"' in line]
    fix_times = {g["time"] for g in gpsd}
    ours = {line["time"]: line for line in lines}
    assert fix_times <= set(ours)       # a line for every epoch gpsd reported
    for g in gpsd:
        line = ours[g["time"]]
        assert abs(line["lat_deg"] - g["lat"]) < 2e-5 and abs(line["lon_deg"] - g["lon"]) < 2e-5
    with_sigma = [line for line in lines if "sigma_lat_m" in line]
    # GST follows its GGA: the first epoch's fixes come before any sigma.
    assert len(with_sigma) >= len(lines) - 2 and with_sigma[-1]["sigma_lon_m"] > 0
    assert set(lines[-1]) >= {"time", "lat_deg", "lon_deg", "alt_m", "quality", "satellites",
                              "hdop", "heading_deg", "speed_mps"}
    summary = err.strip().splitlines()
    assert len(summary) == 1 and f"{len(lines)} fixes" in summary[0]
    assert "sentences" in summary[0] and "rejected" in summary[0]


@needs_data
def test_heading_only_lines_and_rejections_by_reason(capsys) -> None:
    assert main(["nmea", str(DATA / "hemi.log"), "--json"]) == 0
    out, err = capsys.readouterr()
    lines = [json.loads(line) for line in out.splitlines()]
    heads = [x for x in lines if "lat_deg" not in x]
    assert heads and all(x["heading_true"] and 274 < x["heading_deg"] < 275 for x in heads)
    assert "no_satellites" in err and "empty_fields" in err


def test_stdin_and_text_output(capsys, monkeypatch) -> None:
    import io

    data = sentence(GGA) + b"junk\r\n"
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data)))
    assert main(["nmea", "-"]) == 0
    out, err = capsys.readouterr()
    assert "48.11730000" in out and "garbage 1" in err


def test_a_missing_port_is_one_line_exit_2(capsys) -> None:
    t0 = time.monotonic()
    assert main(["nmea", "/dev/ttyUSB-none"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/dev/ttyUSB-none" in err[0] and "cannot open" in err[0]
    assert time.monotonic() - t0 < 2.0


def test_a_port_that_is_not_a_tty_is_one_line_exit_2(capsys) -> None:
    assert main(["nmea", "/"]) == 2  # a directory (root may open anything, not that)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("avloc nmea: error: /: cannot open")


def _serve(dev: PtyPort, payload: bytes, stop: threading.Event) -> None:
    while not stop.is_set():
        dev.write(payload)
        stop.wait(0.05)


def test_wrong_baud_garbage_is_an_error_within_the_timeout(capsys) -> None:
    noise = bytes((i * 73 + 11) % 256 for i in range(200))  # what a wrong baud rate looks like
    with PtyPort() as dev:
        stop = threading.Event()
        feeder = threading.Thread(target=_serve, args=(dev, noise, stop))
        feeder.start()
        t0 = time.monotonic()
        try:
            code = main(["nmea", dev.path, "--timeout", "0.6"])
        finally:
            stop.set()
            feeder.join()
        assert code == 2 and time.monotonic() - t0 < 2.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and dev.pty_name in err[0] and "wrong baud rate" in err[0]


def test_a_live_port_streams_until_sigint_then_summarises() -> None:
    with PtyPort() as dev:
        stop = threading.Event()
        feeder = threading.Thread(target=_serve, args=(dev, sentence(GGA), stop))
        feeder.start()
        proc = subprocess.Popen([*INTERRUPTIBLE_TOOL, "tools.nmea", dev.path, "--json"],
                                cwd=REPO,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            first = proc.stdout.readline()
            assert json.loads(first)["lat_deg"] == pytest.approx(48.1173)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=10)
        finally:
            stop.set()
            feeder.join()
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, err
    summary = err.strip().splitlines()
    assert len(summary) == 1 and " fixes" in summary[0] and "rejected" in summary[0], err
