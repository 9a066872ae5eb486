"""NMEA GPS and compass drivers: a SerialLink feeding a NmeaDecoder (robot/nmea.py).

`NmeaReceiver` implements robot.interfaces.GpsSource and CompassSource: a GNSS receiver
(GGA/RMC/GST...), a compass (HDG/HDM/HDT/THS) or a dual-antenna receiver that gives both.
Every sample is stamped on the host monotonic clock when the bytes that completed its
sentence arrived: a chunk read at t holding several sentences stamps each at t less the
wire time of the bytes after it (10 bits a byte at the port's baud rate), so no two samples
share a stamp (the EKF refuses a second sample at the same time as a duplicate).
`read_gps()`/`read_compass()` return what came since the last call and never block.
`NmeaGps` and `NmeaCompass` are the same driver under the name of its role.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from nav.samples import CompassReading, GpsFix
from robot.nmea import NmeaDecoder, NmeaHeading, NmeaPosition
from robot.nmea_config import NmeaConfig
from robot.serial_link import Clock, LinkStats, SerialLink

DEFAULT_QUEUE_LIMIT = 10_000  # samples held for a caller that stopped reading
BITS_PER_BYTE = 10  # 8N1 framing: start bit, 8 data bits, stop bit
_MIN_STAMP_STEP_S = 1e-6  # sentences of one chunk stamped at least this far apart


@dataclass(frozen=True)
class NmeaStats:
    link: LinkStats
    sentences: int
    fixes: int
    headings: int
    rejected: dict[str, int]
    ignored: int
    overflowed: int  # samples dropped because nobody read them


class NmeaReceiver:
    """GpsSource + CompassSource over one NMEA serial port (any pyserial URL)."""

    def __init__(self, url: str, *, baudrate: int = 4800, config: NmeaConfig | None = None,
                 clock: Clock = time.monotonic, queue_limit: int = DEFAULT_QUEUE_LIMIT,
                 **link_options: float) -> None:
        self._decoder = NmeaDecoder(config)
        self._lock = threading.Lock()
        self._fixes: list[GpsFix] = []
        self._headings: list[CompassReading] = []
        self._n_fixes = 0
        self._n_headings = 0
        self._overflowed = 0
        self._queue_limit = queue_limit
        self._byte_s = BITS_PER_BYTE / baudrate
        self._clock = clock
        self._last_stamp_s = -float("inf")  # no stamp before this (start() sets it)
        self.link = SerialLink(url, self._on_data, baudrate=baudrate, on_gap=self._on_gap,
                               clock=clock, name=f"nmea {url}", **link_options)

    def start(self) -> NmeaReceiver:
        with self._lock:  # no byte can have come before the port was opened
            self._last_stamp_s = max(self._last_stamp_s, self._clock())
        self.link.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> bool:
        return self.link.stop(timeout_s)

    def __enter__(self) -> NmeaReceiver:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---- the reader thread's side ---------------------------------------------------------
    def _on_data(self, data: bytes, t_s: float) -> None:
        with self._lock:
            for piece, piece_t_s in self._sentence_times(data, t_s):
                for record in self._decoder.feed(piece):
                    if isinstance(record, NmeaPosition):
                        self._push(self._fixes, record.to_fix(piece_t_s))
                        self._n_fixes += 1
                    elif isinstance(record, NmeaHeading):
                        self._push(self._headings, record.to_reading(piece_t_s))
                        self._n_headings += 1

    def _sentence_times(self, data: bytes, t_s: float) -> list[tuple[bytes, float]]:
        """The chunk cut after each line feed, each piece with the time its last byte came:
        t_s less the wire time of the bytes behind it, but after every earlier stamp (the
        previous chunk's bytes all came before this one's) and after the start, so stamps
        strictly increase."""
        pieces: list[tuple[bytes, float]] = []
        start, n = 0, len(data)
        while start < n:
            end = data.find(b"\n", start)
            end = n if end < 0 else end + 1
            wire_t_s = t_s - (n - end) * self._byte_s
            self._last_stamp_s = max(wire_t_s, self._last_stamp_s + _MIN_STAMP_STEP_S)
            pieces.append((data[start:end], self._last_stamp_s))
            start = end
        return pieces

    def _push(self, queue: list, sample: object) -> None:
        if len(queue) >= self._queue_limit:
            del queue[0]
            self._overflowed += 1
        queue.append(sample)

    def _on_gap(self) -> None:
        with self._lock:
            self._decoder.break_stream()

    # ---- GpsSource / CompassSource --------------------------------------------------------
    def read_gps(self) -> list[GpsFix]:
        with self._lock:
            out, self._fixes = self._fixes, []
        return out

    def read_compass(self) -> list[CompassReading]:
        with self._lock:
            out, self._headings = self._headings, []
        return out

    @property
    def stats(self) -> NmeaStats:
        with self._lock:
            d = self._decoder
            return NmeaStats(self.link.stats, d.sentences, self._n_fixes, self._n_headings,
                             dict(d.rejected), sum(d.ignored.values()), self._overflowed)


class NmeaGps(NmeaReceiver):
    """A GNSS receiver on an NMEA port (robot.interfaces.GpsSource)."""


class NmeaCompass(NmeaReceiver):
    """A compass on an NMEA port (robot.interfaces.CompassSource); 4800 baud is the norm."""
