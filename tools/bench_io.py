"""`avloc bench io`: robot I/O speed on real data and real pseudo-terminals.

- nmea_parse: NMEA sentences decoded per second by robot.nmea.NmeaDecoder (framing,
  checksum, pynmea2, vetting), on gpsd's 25 real receiver logs (../shared/realdata,
  when present) and on the rig's own GPS stream (GST+GGA+RMC); the median of `repeats`
  passes over the same bytes.
- roboclaw_round_trip: the RoboClaw driver reading both encoders (command 78) through a
  real pty from the HIL rig's controller side (robot/hil.py, its simulation running):
  request written -> reply checked, median / 95th percentile / worst in milliseconds.
- capture_age, sim_camera_render, mavlink_command_round_trip: tools/bench_io_camera.py.
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time
from pathlib import Path
from typing import Any

from nav.samples import GpsFix
from robot.hil import HilRig, gga, gst, rmc, sim_for_rig
from robot.hil_config import HilConfig
from robot.nmea import NmeaDecoder
from robot.nmea_config import NmeaConfig
from robot.roboclaw_config import RoboClawConfig
from robot.roboclaw_driver import RoboClawDriver
from robot.sim_config import SimConfig
from tools import options
from tools.bench_io_camera import (
    CAPTURE_COLUMNS,
    MAVLINK_COLUMNS,
    RENDER_COLUMNS,
    camera_rows,
)
from tools.benchio import format_table, publish

GPSD_LOGS = Path(__file__).resolve().parents[1] / ".." / "shared" / "realdata" / "nmea_gpsd"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="fewer repeats and round trips")
    parser.add_argument("--json", action="store_true", help="print the JSON payload")
    parser.add_argument("--out", metavar="DIR", default=None, type=options.out_dir,
                        help="report directory")


def _gpsd_bytes() -> bytes | None:
    if not GPSD_LOGS.is_dir():
        return None
    parts = []
    for log in sorted(GPSD_LOGS.glob("*.log")):
        lines = log.read_bytes().split(b"\n")
        parts.append(b"\n".join(x for x in lines if not x.startswith(b"#")) + b"\n")
    return b"".join(parts)


def _rig_bytes(epochs: int = 2000) -> bytes:
    out = []
    for k in range(epochs):
        fix = GpsFix(t_s=k * 0.5, lat_deg=42.6675 + k * 1e-7, lon_deg=-83.218 + k * 1e-7,
                     quality=2, num_satellites=9, hdop=0.9, sigma_e_m=0.44, sigma_n_m=0.39)
        utc = 1_700_000_000.0 + k * 0.5
        out += [gst(fix, utc), gga(fix, utc), rmc(fix, utc, 0.5, 10.0)]
    return b"".join(out)


def bench_parse(name: str, data: bytes, repeats: int) -> dict[str, Any]:
    rates = []
    sentences = fixes = 0
    config = NmeaConfig(max_body_chars=96)
    for _ in range(repeats):
        dec = NmeaDecoder(config)
        t0 = time.perf_counter()
        recs = dec.feed(data)
        recs += dec.flush()
        dt = time.perf_counter() - t0
        sentences, fixes = dec.sentences, len(recs)
        rates.append(sentences / dt)
    return {"bench": "nmea_parse", "input": name, "sentences": sentences, "records": fixes,
            "bytes": len(data), "median_sentences_per_s": statistics.median(rates),
            "min_sentences_per_s": min(rates), "repeats": repeats}


def bench_roboclaw(n: int) -> dict[str, Any]:
    config = HilConfig(rate=1.0)
    rig = HilRig(config, sim_for_rig(config, SimConfig()))
    endpoints = rig.start()
    stop = threading.Event()
    thread = threading.Thread(target=rig.run, args=(stop,), daemon=True)
    thread.start()
    # The worker polls slowly so that the timed reads have the wire to themselves.
    driver = RoboClawDriver(endpoints["motors"], RoboClawConfig(poll_hz=0.5, timeout_s=0.5))
    times_ms: list[float] = []
    failed = 0
    try:
        driver.start()
        for _ in range(n):
            t0 = time.perf_counter()
            reading = driver.read_encoders_now()
            dt = (time.perf_counter() - t0) * 1000.0
            if reading is None:
                failed += 1
            else:
                times_ms.append(dt)
    finally:
        driver.close()
        stop.set()
        thread.join(5.0)
        rig.close()
    times_ms.sort()
    p95 = times_ms[min(len(times_ms) - 1, int(0.95 * len(times_ms)))] if times_ms else float("nan")
    return {"bench": "roboclaw_round_trip", "input": "command 78 via rig pty",
            "requests": n, "failed": failed,
            "median_ms": statistics.median(times_ms) if times_ms else float("nan"),
            "p95_ms": p95, "max_ms": max(times_ms) if times_ms else float("nan"),
            "baud_nominal": RoboClawConfig().baudrate}


def run(args: argparse.Namespace) -> int:
    repeats = 3 if args.quick else 7
    parse_rows = []
    real = _gpsd_bytes()
    if real is not None:
        parse_rows.append(bench_parse("gpsd logs (25 receivers)", real, repeats))
    parse_rows.append(bench_parse("rig stream (GST+GGA+RMC)", _rig_bytes(), repeats))
    rt = bench_roboclaw(100 if args.quick else 500)
    text = format_table(parse_rows, ["input", "sentences", "records", "median_sentences_per_s",
                                     "min_sentences_per_s", "repeats"],
                        title="NMEA decode (robot.nmea.NmeaDecoder)")
    text += "\n" + format_table([rt], ["input", "requests", "failed", "median_ms", "p95_ms",
                                       "max_ms"], title="RoboClaw round trip on a pty")
    if real is None:
        text += f"\n(gpsd logs absent at {GPSD_LOGS}: real-data row skipped)\n"
    cam = camera_rows(args.quick)
    text += "\n" + format_table(cam["capture_age"], CAPTURE_COLUMNS,
                                title="Camera capture age against a 30 fps MJPEG stream "
                                      "(age = request - publish of the frame returned)")
    text += "\n" + format_table([cam["sim_camera_render"]], RENDER_COLUMNS,
                                title="Simulated camera: render cost and MJPEG rate reached")
    text += "\n" + format_table([cam["mavlink_command_round_trip"]], MAVLINK_COLUMNS,
                                title="MAVLink COMMAND_LONG -> COMMAND_ACK (rig vehicle, UDP)")
    payload = {"nmea_parse": parse_rows, "roboclaw_round_trip": rt, **cam}
    publish("io", text, payload, args.out, args.json)
    return 0
