"""RoboClaw motor driver: robot.interfaces.DriveSink + EncoderSource over packet serial.

One worker thread owns the conversation with the controller: every 1/poll_hz it sends
the wheel duties (command 34) and reads both encoders (78). Every request has a
timeout; a bad CRC, a wrong acknowledgement or a missing reply is retried up to
`retries` times and counted by reason. `fail_stop_after` consecutive failed requests
(default 2) stop the motors (zero duty, best effort) and are reported (`stats.fault_stops`,
`stats.last_fault`); the wheels stay stopped until the next `command()`. A watchdog sends
zero duty when no `command()` came for `watchdog_s` (default 0.5 s): a daemon that hangs
cannot leave the robot driving.

`start()` asks the controller its version until it answers, for up to `probe_s` (1 s): a
controller answers in ms, but a loaded host can keep the first reply from the driver for
longer than one request's attempts, and the daemon must not call that a wrong port.

Encoder readings are stamped on the host monotonic clock at the moment the controller
read its counters: when the request was written plus the request's time on the wire. The
moment the reply is picked up is no stamp at all: a worker thread kept from the CPU (the
GIL, a loaded machine) picks it up tens of ms late, and the next reading, on time, then
looks like a few-ms step covering a whole period of travel -- the EKF took such steps as
bursts of speed and ran ahead of the GPS through the rig.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

from config.errors import InputError
from nav.samples import EncoderReading, WheelCommand
from robot import roboclaw as rc
from robot.roboclaw_config import RoboClawConfig
from robot.serial_link import Clock, SerialLink


@dataclass
class RoboClawStats:
    requests: int = 0
    retries: int = 0
    failures: dict[str, int] = field(default_factory=dict)  # by reason, every attempt
    failed_requests: int = 0      # requests that failed after all retries
    fault_stops: int = 0          # motors stopped after consecutive failures
    watchdog_stops: int = 0       # motors stopped for want of a command
    last_fault: str | None = None
    readings: int = 0


class RoboClawDriver:
    """DriveSink + EncoderSource for a RoboClaw on any pyserial URL."""

    def __init__(self, url: str, config: RoboClawConfig | None = None, *,
                 clock: Clock = time.monotonic, **link_options: float) -> None:
        self.url = url
        self.config = config if config is not None else RoboClawConfig()
        self._clock = clock
        self._written_t = math.nan  # when the last request was written (the worker's)
        self._rx = bytearray()
        self._rx_cond = threading.Condition()
        self.link = SerialLink(url, self._on_data, baudrate=self.config.baudrate,
                               on_gap=self._on_gap, clock=clock, name=f"roboclaw {url}",
                               **link_options)
        self._lock = threading.Lock()
        self._effort = (0.0, 0.0)
        self._last_command_t: float | None = None
        self._watchdog_tripped = False
        self._consecutive: dict[int, int] = {}  # failed requests in a row, by command
        self._readings: list[EncoderReading] = []
        self.stats = RoboClawStats()
        self.version = ""
        self._io_lock = threading.Lock()  # one conversation at a time on the wire
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None

    # ---- lifecycle ------------------------------------------------------------------------
    def start(self) -> RoboClawDriver:
        """Open the port and ask the controller its version (InputError naming the port
        when nothing valid answers: wrong port, baud rate or address)."""
        self.link.start()
        request = rc.read_request(self.config.address, rc.READ_VERSION)
        deadline = time.monotonic() + self.config.probe_s
        try:
            data = self._transaction(request, rc.READ_VERSION)
            while data is None and time.monotonic() < deadline:  # (config: probe_s, why)
                data = self._transaction(request, rc.READ_VERSION)
        except Exception:
            self.link.stop()
            raise
        if data is None:
            reasons = ", ".join(f"{k} {v}" for k, v in self.stats.failures.items())
            self.link.stop()
            raise InputError(f"{self.url}: no valid RoboClaw reply at address "
                             f"0x{self.config.address:02x} ({reasons}): wrong port, baud "
                             f"rate ({self.config.baudrate}) or address?")
        self.version = rc.decode_version(data)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"roboclaw {self.url}",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self, timeout_s: float = 2.0) -> bool:
        """Stop the motors, end the worker and close the port."""
        with self._lock:
            self._effort = (0.0, 0.0)
        self._stop.set()
        self._wake.set()
        joined = True
        if self._thread is not None:
            self._thread.join(timeout_s)
            joined = not self._thread.is_alive()
            self._thread = None
        if joined and self.link.stats.is_open:
            self._send_duty(0.0, 0.0, attempts=1)  # the last word is always "stop"
        self.link.stop()
        return joined

    def __enter__(self) -> RoboClawDriver:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- DriveSink / EncoderSource --------------------------------------------------------
    def command(self, cmd: WheelCommand) -> None:
        left, right = float(cmd.left), float(cmd.right)
        if not (math.isfinite(left) and math.isfinite(right)):
            raise InputError(f"wheel command: efforts must be finite (got {left}, {right})")
        with self._lock:
            self._effort = (min(1.0, max(-1.0, left)), min(1.0, max(-1.0, right)))
            self._last_command_t = self._clock()
            self._watchdog_tripped = False
        self._wake.set()

    def stop(self) -> None:
        with self._lock:
            self._effort = (0.0, 0.0)
            self._last_command_t = self._clock()
        self._wake.set()

    def read_encoders(self) -> list[EncoderReading]:
        with self._lock:
            out, self._readings = self._readings, []
        return out

    def reset_encoders(self) -> bool:
        """Command 20: both counters to zero (True when the controller acknowledged)."""
        with self._io_lock:
            return self._transaction(rc.reset_packet(self.config.address),
                                     rc.RESET_ENCODERS) is not None

    def read_encoders_now(self) -> EncoderReading | None:
        """One encoder read right now, between the worker's cycles (None if it failed):
        for tools that measure the round trip."""
        with self._io_lock:
            return self._read_encoders()

    # ---- the wire -------------------------------------------------------------------------
    def _on_data(self, data: bytes, t_s: float) -> None:
        with self._rx_cond:
            self._rx += data
            self._rx_cond.notify_all()

    def _on_gap(self) -> None:
        with self._rx_cond:
            self._rx.clear()

    def _fail(self, reason: str) -> None:
        self.stats.failures[reason] = self.stats.failures.get(reason, 0) + 1

    def _attempt(self, request: bytes, command: int) -> bytes | None:
        with self._rx_cond:
            self._rx.clear()  # a late reply to an earlier request must not be read as this one
        self._written_t = self._clock()
        if not self.link.write(request):
            self._fail("port_down")
            time.sleep(min(self.config.timeout_s, 0.02))
            return None
        deadline = time.monotonic() + self.config.timeout_s
        with self._rx_cond:
            while True:
                need = rc.reply_length(command, bytes(self._rx))
                if need is not None and len(self._rx) >= need:
                    reply = bytes(self._rx[:need])
                    break
                left = deadline - time.monotonic()
                if left <= 0.0:
                    self._fail("timeout" if not self._rx else "short")
                    return None
                self._rx_cond.wait(left)
        try:
            if command in rc.READ_COMMANDS:
                return rc.parse_read_reply(self.config.address, command, reply)
            rc.check_ack(reply)
            return b""
        except rc.ReplyError as err:
            self._fail(err.reason)
            return None

    def _transaction(self, request: bytes, command: int, attempts: int | None = None
                     ) -> bytes | None:
        self.stats.requests += 1
        n = 1 + self.config.retries if attempts is None else attempts
        for k in range(n):
            if k:
                self.stats.retries += 1
                # Let a late reply to the failed attempt land before the input is cleared:
                # read as the next request's reply it would desynchronise the conversation.
                time.sleep(min(self.config.timeout_s, 0.02))
            data = self._attempt(request, command)
            if data is not None:
                self._consecutive[command] = 0
                return data
        self.stats.failed_requests += 1
        self._consecutive[command] = self._consecutive.get(command, 0) + 1
        return None

    def _duties(self, left: float, right: float) -> tuple[int, int]:
        c = self.config
        d_left = round(left * c.full_speed_duty * c.left_motor_sign)
        d_right = round(right * c.full_speed_duty * c.right_motor_sign)
        return (d_left, d_right) if c.left_motor == "M1" else (d_right, d_left)

    def _send_duty(self, left: float, right: float, attempts: int | None = None) -> bool:
        m1, m2 = self._duties(left, right)
        packet = rc.duty_packet(self.config.address, m1, m2)
        return self._transaction(packet, rc.DRIVE_DUTY_BOTH, attempts) is not None

    def _read_encoders(self) -> EncoderReading | None:
        request = rc.read_request(self.config.address, rc.READ_ENCODERS)
        data = self._transaction(request, rc.READ_ENCODERS)
        if data is None:
            return None
        # The counters are read when the request has arrived (10 bits a byte on the wire).
        t_s = self._written_t + 10.0 * len(request) / self.config.baudrate
        m1, m2 = rc.decode_encoders(data)
        c = self.config
        left, right = (m1, m2) if c.left_motor == "M1" else (m2, m1)
        return EncoderReading(t_s, left * c.left_encoder_sign, right * c.right_encoder_sign)

    def _check_failures(self) -> None:
        """Consecutive failures of one kind of request (duty writes, or encoder reads even
        while the writes get through: no odometry) stop the motors."""
        worst = max(self._consecutive.values(), default=0)
        if worst < self.config.fail_stop_after:
            return
        reasons = ", ".join(f"{k} {v}" for k, v in self.stats.failures.items())
        with self._lock:
            self._effort = (0.0, 0.0)
        self.stats.fault_stops += 1
        self.stats.last_fault = (f"{self.url}: {worst} consecutive failed requests "
                                 f"({reasons}): motors stopped")
        self._consecutive.clear()
        self._send_duty(0.0, 0.0, attempts=1)

    def _run(self) -> None:
        period = 1.0 / self.config.poll_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            now = self._clock()
            with self._lock:
                left, right = self._effort
                last = self._last_command_t
                if last is not None and now - last > self.config.watchdog_s and (
                        left or right):
                    self._effort = (0.0, 0.0)
                    left = right = 0.0
                    if not self._watchdog_tripped:
                        self._watchdog_tripped = True
                        self.stats.watchdog_stops += 1
            with self._io_lock:
                if not self._send_duty(left, right):
                    self._check_failures()
                reading = self._read_encoders()
                if reading is None:
                    self._check_failures()
            if reading is not None:
                with self._lock:
                    self._readings.append(reading)
                    if len(self._readings) > 10_000:
                        del self._readings[0]
                self.stats.readings += 1
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:
                next_t = time.monotonic()  # fell behind (retries): do not burst to catch up
                delay = 0.0
            if delay > 0.0:
                self._wake.wait(delay)
                self._wake.clear()
