"""`avloc nmea FILE|PORT [--json]`: decode an NMEA log or a live port, one line per fix.

Each fix prints `time` (ISO 8601 UTC; the time of day alone until a date is seen),
`lat_deg`, `lon_deg`, `alt_m`, `quality`, `satellites`, `hdop`, `sigma_lat_m`/
`sigma_lon_m` (when GST is present), `heading_deg` (course over ground) and `speed_mps`;
a heading sentence (HDG/HDM/HDT/THS) prints `heading_deg` and `heading_true` without a
position. At the end, or on Ctrl-C, one summary line goes to stderr: sentences read,
fixes, headings and rejections by reason.

FILE is a file path or `-` (standard input); anything else is a port for pyserial's
`serial_for_url` (/dev/ttyUSB0, /dev/pts/3, socket://host:port, ...). A port that cannot
be opened, or sends nothing valid within --timeout seconds (a wrong baud rate gives
garbage), is a one-line error naming it, exit 2.
"""

from __future__ import annotations

import argparse
import queue
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from config.errors import InputError
from robot.nmea import NmeaDecoder, NmeaHeading, NmeaPosition, NmeaRecord
from robot.nmea_config import NmeaConfig
from robot.serial_link import SerialLink
from tools import jsonout
from tools.options import MAX_BAUD, count, positive

CHUNK_BYTES = 65536


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", metavar="FILE|PORT",
                        help="an NMEA log file, '-' for stdin, or a serial port / pyserial URL")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument("--baud", type=count(min=1, max=MAX_BAUD), default=4800,
                        help="port speed (default 4800)")
    parser.add_argument("--timeout", type=positive(max=1e6), default=5.0, metavar="S",
                        help="a port must deliver valid NMEA within S seconds (default 5)")
    parser.add_argument("--duration", type=positive(max=1e6), default=None, metavar="S",
                        help="stop reading a port after S seconds (default: until Ctrl-C)")
    parser.add_argument("--max-body", type=count(min=10, max=4096), default=82, metavar="N",
                        help="longest sentence body accepted (default 82, NMEA 0183; RTK "
                             "receivers printing 8 decimals of minutes need ~90)")
    parser.add_argument("--allow-no-checksum", action="store_true",
                        help="accept sentences without a '*hh' checksum")


def record_json(record: NmeaRecord) -> dict[str, Any]:
    if isinstance(record, NmeaHeading):
        return {"sentence": record.sentence, "heading_deg": round(record.heading_deg, 6),
                "heading_true": record.is_true}
    out: dict[str, Any] = {"sentence": record.sentence, "time": record.iso_time(),
                           "lat_deg": round(record.lat_deg, 10),
                           "lon_deg": round(record.lon_deg, 10), "alt_m": record.alt_m,
                           "quality": record.quality, "satellites": record.num_satellites,
                           "hdop": record.hdop}
    if record.sigma_lat_m is not None:
        out["sigma_lat_m"] = record.sigma_lat_m
        out["sigma_lon_m"] = record.sigma_lon_m
    out["heading_deg"] = record.course_deg
    out["speed_mps"] = None if record.speed_mps is None else round(record.speed_mps, 4)
    return out


def record_text(record: NmeaRecord) -> str:
    if isinstance(record, NmeaHeading):
        kind = "true" if record.is_true else "magnetic"
        return f"{record.sentence}  heading {record.heading_deg:.2f} deg {kind}"
    parts = [record.iso_time() or "-", f"{record.lat_deg:.8f}", f"{record.lon_deg:.8f}",
             f"q{record.quality}", f"{record.sentence}"]
    if record.alt_m is not None:
        parts.append(f"alt {record.alt_m:g} m")
    if record.num_satellites is not None:
        parts.append(f"sats {record.num_satellites}")
    if record.hdop is not None:
        parts.append(f"hdop {record.hdop:g}")
    if record.sigma_lat_m is not None:
        parts.append(f"sigma N {record.sigma_lat_m:g} E {record.sigma_lon_m:g} m")
    if record.speed_mps is not None:
        parts.append(f"{record.speed_mps:.2f} m/s")
    if record.course_deg is not None:
        parts.append(f"course {record.course_deg:.1f}")
    return "  ".join(parts)


def summary_line(decoder: NmeaDecoder, fixes: int, headings: int, gaps: int = 0) -> str:
    rejected = ", ".join(f"{k} {v}" for k, v in decoder.rejected.most_common()) or "none"
    extra = f"; link gaps {gaps}" if gaps else ""
    return (f"avloc nmea: {decoder.sentences} sentences, {fixes} fixes, {headings} headings, "
            f"{sum(decoder.ignored.values())} of other types; rejected: {rejected}{extra}")


class _Printer:
    def __init__(self, out: TextIO, as_json: bool) -> None:
        self.out, self.as_json = out, as_json
        self.fixes = self.headings = 0

    def emit(self, records: list[NmeaRecord]) -> None:
        for record in records:
            if isinstance(record, NmeaPosition):
                self.fixes += 1
            else:
                self.headings += 1
            line = (jsonout.dumps(record_json(record), indent=None) if self.as_json
                    else record_text(record))
            self.out.write(line + "\n")
        if records:
            self.out.flush()


def _decode_stream(stream: Any, decoder: NmeaDecoder, printer: _Printer) -> None:
    while True:
        chunk = stream.read(CHUNK_BYTES)
        if not chunk:
            break
        printer.emit(decoder.feed(chunk))
    printer.emit(decoder.flush())


def _decode_port(url: str, args: argparse.Namespace, decoder: NmeaDecoder,
                 printer: _Printer) -> int:
    chunks: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
    link = SerialLink(url, lambda data, _t: chunks.put(data), baudrate=args.baud,
                      on_gap=lambda: chunks.put(None))
    link.start()
    start = time.monotonic()
    valid = False
    try:
        while True:
            now = time.monotonic()
            if args.duration is not None and now - start >= args.duration:
                break
            if not valid and now - start >= args.timeout:
                n = link.stats.bytes_read
                what = (f"{n} bytes, none a valid NMEA sentence (wrong baud rate?)" if n
                        else "no data")
                raise InputError(f"{url}: {what} within {args.timeout:g} s")
            try:
                data = chunks.get(timeout=0.1)
            except queue.Empty:
                continue
            if data is None:
                decoder.break_stream()
                continue
            printer.emit(decoder.feed(data))
            valid = valid or bool(sum(decoder.accepted.values()) + sum(decoder.ignored.values()))
    except KeyboardInterrupt:
        pass
    finally:
        link.stop()
    return link.stats.gaps


def run(args: argparse.Namespace) -> int:
    if args.timeout <= 0:
        raise InputError(f"--timeout: must be > 0 (got {args.timeout})")
    config = NmeaConfig(max_body_chars=args.max_body,
                        require_checksum=not args.allow_no_checksum)
    decoder = NmeaDecoder(config)
    printer = _Printer(sys.stdout, args.json)
    gaps = 0
    source = args.source
    try:
        if source == "-":
            _decode_stream(sys.stdin.buffer, decoder, printer)
        elif Path(source).is_file():
            try:
                with open(source, "rb") as f:
                    _decode_stream(f, decoder, printer)
            except OSError as err:
                raise InputError(f"{source}: cannot read: {err.strerror or err}") from None
        else:
            gaps = _decode_port(source, args, decoder, printer)
    except KeyboardInterrupt:
        pass
    # Not in a `finally`: an error is one line, without a summary after it.
    print(summary_line(decoder, printer.fixes, printer.headings, gaps), file=sys.stderr)
    return 0
