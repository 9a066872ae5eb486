"""A serial link opened by URL and read by its own thread, reopened when it disappears.

`SerialLink` opens its port with pyserial's `serial_for_url`, so `/dev/ttyUSB0`, a
pseudo-terminal, `socket://host:port`, `rfc2217://` and `loop://` all work unchanged.
Its reader thread hands every chunk of bytes to `on_data(data, t_s)` with `t_s` taken
on the host monotonic clock at receipt, and never blocks the caller. When the port fails
(a USB adapter unplugged, a pty master closed) the link calls `on_gap()` (so a framer
drops its partial line: nothing from before a gap is joined to what follows), counts
the gap, and reopens the port with exponential back-off until it comes back or `stop()`.

The framing and decoding live elsewhere (robot/nmea.py, robot/roboclaw.py) and are
pure; this module is only the port and the thread.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from config.errors import InputError

Clock = Callable[[], float]


@dataclass(frozen=True)
class LinkStats:
    """What happened on a link so far."""

    url: str
    is_open: bool
    bytes_read: int
    gaps: int          # times the port failed after having been open
    reopens: int       # successful reopens after a gap
    open_failures: int  # failed (re)open attempts
    last_error: str | None


def open_port(url: str, baudrate: int, timeout_s: float) -> serial.SerialBase:
    """Open `url` or raise InputError naming it (a missing or forbidden port, a bad URL)."""
    try:
        return serial.serial_for_url(url, baudrate=baudrate, timeout=timeout_s,
                                     write_timeout=max(timeout_s, 0.5))
    except (serial.SerialException, OSError, ValueError) as err:
        raise InputError(f"{url}: cannot open: {_reason(err)}") from None


def _reason(err: BaseException) -> str:
    inner = err.args[1] if len(err.args) >= 2 and isinstance(err.args[1], str) else None
    text = getattr(err, "strerror", None) or inner or str(err)
    return str(text).strip() or type(err).__name__


class SerialLink:
    """One port, one reader thread. `start()` opens the port (an InputError if it cannot);
    later failures are gaps the thread rides through."""

    def __init__(self, url: str, on_data: Callable[[bytes, float], None], *,
                 baudrate: int = 115200, on_gap: Callable[[], None] | None = None,
                 read_timeout_s: float = 0.02, reopen_initial_s: float = 0.05,
                 reopen_max_s: float = 1.0, clock: Clock = time.monotonic,
                 name: str | None = None) -> None:
        self.url = url
        self.baudrate = baudrate
        self._on_data = on_data
        self._on_gap = on_gap
        self._read_timeout_s = read_timeout_s
        self._reopen_initial_s = reopen_initial_s
        self._reopen_max_s = reopen_max_s
        self._clock = clock
        self._name = name or f"serial-link {url}"
        self._port: serial.SerialBase | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._write_lock = threading.Lock()
        self._bytes = 0
        self._gaps = 0
        self._reopens = 0
        self._open_failures = 0
        self.callback_errors = 0
        self._last_error: str | None = None

    # ---- lifecycle ------------------------------------------------------------------------
    def start(self) -> SerialLink:
        if self._thread is not None:
            return self
        self._port = open_port(self.url, self.baudrate, self._read_timeout_s)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> bool:
        """Stop the reader and close the port; True when the thread ended within timeout."""
        self._stop.set()
        joined = True
        if self._thread is not None:
            self._thread.join(timeout_s)
            joined = not self._thread.is_alive()
            self._thread = None
        self._close()
        return joined

    def __enter__(self) -> SerialLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def stats(self) -> LinkStats:
        return LinkStats(self.url, self._port is not None and self._port.is_open, self._bytes,
                         self._gaps, self._reopens, self._open_failures, self._last_error)

    # ---- writing (from the caller's thread) -----------------------------------------------
    def write(self, data: bytes) -> bool:
        """Send `data`; False (and a gap for the reader to handle) when the port is down."""
        with self._write_lock:
            port = self._port
            if port is None:
                return False
            try:
                port.write(data)
                return True
            except (serial.SerialException, OSError) as err:
                self._last_error = _reason(err)
                return False

    def reset_input(self) -> None:
        port = self._port
        if port is not None:
            try:
                port.reset_input_buffer()
            except (serial.SerialException, OSError):
                pass

    # ---- the reader thread ----------------------------------------------------------------
    def _close(self) -> None:
        with self._write_lock:
            port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass

    def _run(self) -> None:
        backoff = self._reopen_initial_s
        while not self._stop.is_set():
            port = self._port
            if port is None:
                try:
                    opened = open_port(self.url, self.baudrate, self._read_timeout_s)
                except InputError as err:
                    self._open_failures += 1
                    self._last_error = str(err)
                    self._stop.wait(backoff)
                    backoff = min(self._reopen_max_s, backoff * 2.0)
                    continue
                with self._write_lock:
                    self._port = opened
                self._reopens += 1
                backoff = self._reopen_initial_s
                continue
            try:
                waiting = port.in_waiting
                data = port.read(waiting if waiting > 0 else 1)
            except (serial.SerialException, OSError, TypeError, AttributeError) as err:
                # TypeError/AttributeError: pyserial reading a port closed under it.
                if self._stop.is_set():
                    break
                self._last_error = _reason(err)
                self._gaps += 1
                self._close()
                if self._on_gap is not None:
                    self._on_gap()
                continue
            if data:
                self._bytes += len(data)
                try:
                    self._on_data(bytes(data), self._clock())
                except Exception as err:  # noqa: BLE001 - a consumer's bug must not end the link
                    self.callback_errors += 1
                    self._last_error = f"on_data: {type(err).__name__}: {err}"


def scaled_clock(rate: float) -> Clock:
    """rate x the host monotonic clock: the clock of a client of a rig that runs its
    simulation at `rate` times real time (robot/hil.py), so intervals are simulated s."""
    if not (rate > 0.0 and rate == rate):
        raise InputError(f"clock rate must be > 0 (got {rate})")
    if rate == 1.0:
        return time.monotonic
    return lambda: rate * time.monotonic()
