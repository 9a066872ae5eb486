"""`avloc mavlink CONNECTION`: check an autopilot link: telemetry as JSON lines.

CONNECTION is a pymavlink connection string: a serial port (`/dev/ttyACM0`, with
`--baud`), `udpin:0.0.0.0:14550`, `udpout:HOST:PORT` or `tcp:HOST:PORT`; or a telemetry
log (`*.tlog`), decoded offline. Waits for the vehicle's HEARTBEAT, asks for the streams
(MAV_CMD_SET_MESSAGE_INTERVAL), then prints one JSON object per sample for `--seconds`:
`type` (gps, position, attitude, ground_speed, wheel_distance) and the fields of the
nav.samples dataclass. The summary on stderr: messages, samples by type, rejections.
A peer that never answers is one line on stderr naming it, exit 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections import Counter
from typing import Any

from config.errors import InputError, validate
from config.loader import read_yaml
from nav.samples import (
    AttitudeReading,
    GpsFix,
    GroundSpeedReading,
    VehiclePosition,
    WheelDistanceReading,
)
from robot.mavlink_backend import MavlinkBackend, MavlinkConfig, read_tlog
from tools import jsonout
from tools.options import MAX_BAUD, count, positive, real

_NAMES = {GpsFix: "gps", VehiclePosition: "position", AttitudeReading: "attitude",
          GroundSpeedReading: "ground_speed", WheelDistanceReading: "wheel_distance"}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("connection", help="serial port, udpin:/udpout:/tcp: address or .tlog")
    parser.add_argument("--seconds", type=real(min=0.0, max=1e6), default=5.0,
                        help="how long to print telemetry (default 5; live links only)")
    parser.add_argument("--timeout", type=positive(max=3600.0), default=None, metavar="S",
                        help="wait this long for the first HEARTBEAT (default: config, 5 s)")
    parser.add_argument("--baud", type=count(min=1, max=MAX_BAUD), default=None,
                        help="serial baud rate")
    parser.add_argument("--config", metavar="YAML", default=None,
                        help="a file with a `mavlink:` section (robot.mavlink_backend)")
    parser.add_argument("--quiet", action="store_true", help="only the summary")


def _line(sample: Any) -> str:
    row = {"type": _NAMES[type(sample)], **dataclasses.asdict(sample)}
    return jsonout.dumps(row, indent=None)  # strict: a NaN field is null


def _load_config(args: argparse.Namespace) -> MavlinkConfig:
    data: dict[str, Any] = {}
    source = "<command line>"
    if args.config:
        raw = read_yaml(args.config)
        if not isinstance(raw, dict) or "mavlink" not in raw:
            raise InputError(f"{args.config}: missing top-level section 'mavlink'")
        data = dict(raw["mavlink"] or {})
        source = str(args.config)
    if args.timeout is not None:
        data["heartbeat_timeout_s"] = args.timeout
    if args.baud is not None:
        data["baud"] = args.baud
    return validate(MavlinkConfig, data, source)


def run(args: argparse.Namespace) -> int:
    if not args.seconds >= 0:
        raise InputError("mavlink: --seconds must be >= 0")
    counts: Counter[str] = Counter()
    rejected: Counter[str] = Counter()
    if args.connection.lower().endswith(".tlog"):
        for _kind, sample in read_tlog(args.connection, rejected=rejected):
            counts[_NAMES[type(sample)]] += 1
            if not args.quiet:
                print(_line(sample))
        print(f"avloc mavlink: {args.connection}: samples {dict(counts)}, rejected "
              f"{dict(rejected)}", file=sys.stderr)
        return 0
    config = _load_config(args)
    with MavlinkBackend(args.connection, config) as backend:
        end = time.monotonic() + args.seconds
        while True:
            samples = [*backend.read_gps(), *backend.read_positions(),
                       *backend.read_attitudes(), *backend.read_ground_speeds(),
                       *backend.read_wheel_distances()]
            for sample in sorted(samples, key=lambda s: s.t_s):
                counts[_NAMES[type(sample)]] += 1
                if not args.quiet:
                    print(_line(sample), flush=True)
            if time.monotonic() >= end:
                break
            time.sleep(0.05)
            backend.check_link()
        print(f"avloc mavlink: {args.connection}: vehicle {backend.target_system}, mode "
              f"{backend.custom_mode}, armed {backend.armed}; messages "
              f"{backend.messages_received}, bad frames {backend.bad_frames}; samples "
              f"{dict(counts)}; rejected {dict(backend.rejected)}; streams "
              f"{backend.stream_status}", file=sys.stderr)
    return 0
