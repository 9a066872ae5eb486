"""A rover run by an autopilot (ArduPilot Rover, PX4) as an avloc robot, over MAVLink.

`MavlinkBackend(connection)` opens a pymavlink connection string (a serial port,
`udpin:HOST:PORT`, `udpout:HOST:PORT`, `tcp:HOST:PORT`), sends its own HEARTBEAT at 1 Hz,
waits for the vehicle's, and asks for the streams it needs with
MAV_CMD_SET_MESSAGE_INTERVAL (autopilots often send only heartbeats until asked), each
COMMAND_ACK checked. A reader thread turns GLOBAL_POSITION_INT, GPS_RAW_INT, ATTITUDE,
VFR_HUD and WHEEL_DISTANCE into the timestamped samples of nav/samples.py; `read_*`
hand them over without blocking (robot.interfaces: Clock, GpsSource, CompassSource).
Driving is by waypoint (robot.interfaces.WaypointDrive): the mode change to GUIDED
(MAV_CMD_DO_SET_MODE, acknowledged, then seen in the HEARTBEAT), then
SET_POSITION_TARGET_GLOBAL_INT, confirmed by the vehicle's POSITION_TARGET_GLOBAL_INT
echo. The located target goes back as CAMERA_TRACKING_GEO_STATUS and a STATUSTEXT
(robot.interfaces.TargetReporter).

Every wait has a timeout and fails with a one-line MavlinkError (exit 2) naming the peer.
Decoding (`samples_from_message`, `MavlinkDecoder.feed`) is total: bad or out-of-range
fields drop that message and are counted, never raise.

MAVLink 2 is needed (CAMERA_TRACKING_GEO_STATUS has id 276): pymavlink picks its wire
protocol from the MAVLINK20 environment variable, set here before it is imported (its
MAVLink 2 parser also reads MAVLink 1 frames, e.g. old tlogs).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Literal

import pydantic
from pydantic import Field
from pydantic.dataclasses import dataclass as checked_dataclass

from config.errors import STRICT_CONFIG, InputError
from nav.frames import wrap_heading_deg
from nav.samples import (
    AttitudeReading,
    CompassReading,
    GpsFix,
    GroundSpeedReading,
    VehiclePosition,
    WheelDistanceReading,
)

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402 (after MAVLINK20: see the docstring)
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

DIALECT = "ardupilotmega"
MavSample = (GpsFix | VehiclePosition | AttitudeReading | GroundSpeedReading
             | WheelDistanceReading)

# ArduPilot Rover's custom modes (mavutil.mode_mapping_rover); PX4 users set their own.
ROVER_MODES = {"MANUAL": 0, "ACRO": 1, "STEERING": 3, "HOLD": 4, "LOITER": 5, "AUTO": 10,
               "RTL": 11, "SMART_RTL": 12, "GUIDED": 15}
STREAMS_NEEDED = {"GLOBAL_POSITION_INT": 10.0, "GPS_RAW_INT": 5.0, "ATTITUDE": 20.0,
                  "VFR_HUD": 5.0, "WHEEL_DISTANCE": 10.0, "POSITION_TARGET_GLOBAL_INT": 2.0}
# Streams the backend cannot do without (the others are read when sent).
_ESSENTIAL = {"gps_raw": "GPS_RAW_INT", "global_position": "GLOBAL_POSITION_INT",
              "attitude": "ATTITUDE", "vfr_hud": "VFR_HUD"}
_UINT16_UNKNOWN = 65535
QUEUE_LENGTH = 2000  # samples kept per unread stream (100 s of ATTITUDE at 20 Hz)


class MavlinkError(InputError):
    """The vehicle did not answer, refused a command or the link was lost (exit 2)."""


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class MavlinkConfig:
    """How avloc talks to the autopilot (robot-side schema: a `mavlink:` YAML section)."""

    baud: int = Field(57600, gt=0)                  # serial links only
    source_system: int = Field(255, ge=1, le=255)   # avloc's own system/component id
    source_component: int = Field(191, ge=0, le=255)  # MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int | None = Field(None, ge=1, le=255)  # None: the first vehicle heard
    heartbeat_timeout_s: float = Field(5.0, gt=0)   # first HEARTBEAT after connecting
    link_timeout_s: float = Field(3.0, gt=0)        # no HEARTBEAT for this long: link lost
    command_timeout_s: float = Field(1.5, gt=0)     # per COMMAND_ACK
    command_attempts: int = Field(3, ge=1, le=10)   # a lost command is sent again
    stream_rates_hz: dict[str, float] = Field(default_factory=lambda: dict(STREAMS_NEEDED))
    position_source: Literal["gps_raw", "global_position"] = "gps_raw"
    heading_source: Literal["attitude", "vfr_hud"] = "attitude"
    guided_mode: int = Field(ROVER_MODES["GUIDED"], ge=0)
    hold_mode: int = Field(ROVER_MODES["HOLD"], ge=0)
    confirm_target_timeout_s: float = Field(2.0, ge=0)  # 0: don't wait for the echo

    @pydantic.field_validator("stream_rates_hz")
    @classmethod
    def _known_streams(cls, value: dict[str, float]) -> dict[str, float]:
        for name, rate in value.items():
            if getattr(mavlink2, f"MAVLINK_MSG_ID_{name}", None) is None:
                raise ValueError(f"unknown MAVLink message {name!r}")
            if not (math.isfinite(rate) and rate > 0):
                raise ValueError(f"{name}: rate must be > 0 Hz (got {rate})")
        return value


# ---- decoding (total: never raises) ----------------------------------------------------

def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def _latlon(lat_e7: int, lon_e7: int) -> tuple[float, float] | None:
    """WGS84 degrees from degE7; None for 0,0 (autopilots send it before a fix) or
    impossible values."""
    if lat_e7 == 0 and lon_e7 == 0:
        return None
    lat, lon = lat_e7 * 1e-7, lon_e7 * 1e-7
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return None
    return lat, lon


# MAVLink GPS_FIX_TYPE -> NMEA GGA quality (GpsFix.quality); 0/1 (no GPS, no fix) are
# not fixes at all.
_FIX_QUALITY = {2: 1, 3: 1, 4: 2, 5: 5, 6: 4, 7: 7, 8: 1}


def _gps_raw(msg: Any, t_s: float) -> GpsFix | None:
    quality = _FIX_QUALITY.get(int(msg.fix_type))
    pos = _latlon(int(msg.lat), int(msg.lon))
    if quality is None or pos is None:
        return None
    hdop = msg.eph / 100.0 if 0 < msg.eph < _UINT16_UNKNOWN else None
    sats = int(msg.satellites_visible) if msg.satellites_visible != 255 else 0
    # MAVLink 2's h_acc (mm): the receiver's horizontal accuracy, taken as the 1-sigma
    # of the horizontal error, so sqrt(1/2) of it per axis.
    h_acc_mm = getattr(msg, "h_acc", 0) or 0
    sigma = h_acc_mm / 1000.0 / math.sqrt(2.0) if 0 < h_acc_mm < 2**32 - 1 else None
    return GpsFix(t_s=t_s, lat_deg=pos[0], lon_deg=pos[1], alt_m=msg.alt / 1000.0,
                  quality=quality, num_satellites=sats, hdop=hdop, sigma_e_m=sigma,
                  sigma_n_m=sigma)


def _global_position(msg: Any, t_s: float) -> VehiclePosition | None:
    pos = _latlon(int(msg.lat), int(msg.lon))
    if pos is None:
        return None
    if not _finite(msg.hdg, msg.alt, msg.relative_alt, msg.vx, msg.vy, msg.vz):
        return None  # (pymavlink gives integers; another parser's object may not)
    hdg = None if msg.hdg == _UINT16_UNKNOWN else float(wrap_heading_deg(msg.hdg / 100.0))
    return VehiclePosition(t_s=t_s, lat_deg=pos[0], lon_deg=pos[1], alt_m=msg.alt / 1000.0,
                           relative_alt_m=msg.relative_alt / 1000.0,
                           velocity_north_mps=msg.vx / 100.0, velocity_east_mps=msg.vy / 100.0,
                           velocity_down_mps=msg.vz / 100.0, heading_deg=hdg)


def _attitude(msg: Any, t_s: float) -> AttitudeReading | None:
    roll, pitch, yaw = float(msg.roll), float(msg.pitch), float(msg.yaw)
    if not _finite(roll, pitch, yaw) or max(abs(roll), abs(pitch), abs(yaw)) > 2 * math.pi:
        return None
    # ATTITUDE is in NED: yaw clockwise from (true) north, which is our heading.
    return AttitudeReading(t_s=t_s, roll_deg=math.degrees(roll), pitch_deg=math.degrees(pitch),
                           heading_deg=float(wrap_heading_deg(math.degrees(yaw))))


def _vfr_hud(msg: Any, t_s: float) -> GroundSpeedReading | None:
    speed, heading, throttle = float(msg.groundspeed), float(msg.heading), float(msg.throttle)
    if not _finite(speed, heading, throttle) or speed < 0 or not 0 <= heading <= 360:
        return None
    return GroundSpeedReading(t_s=t_s, ground_speed_mps=speed,
                              heading_deg=float(wrap_heading_deg(heading)), throttle_pct=throttle)


def _wheel_distance(msg: Any, t_s: float) -> WheelDistanceReading | None:
    count = int(msg.count)
    if not 1 <= count <= 16:
        return None
    distances = tuple(float(d) for d in msg.distance[:count])
    if len(distances) != count or not _finite(*distances):
        return None
    return WheelDistanceReading(t_s=t_s, distances_m=distances)


_DECODERS: dict[str, Callable[[Any, float], MavSample | None]] = {
    "GPS_RAW_INT": _gps_raw, "GLOBAL_POSITION_INT": _global_position,
    "ATTITUDE": _attitude, "VFR_HUD": _vfr_hud, "WHEEL_DISTANCE": _wheel_distance,
}


def samples_from_message(msg: Any, t_s: float, rejected: Counter | None = None
                         ) -> MavSample | None:
    """The sample a decoded MAVLink message carries (None for other messages, and for
    one whose fields are missing, impossible or mean "no fix"; counted in `rejected`)."""
    try:
        kind = msg.get_type()
        decoder = _DECODERS.get(kind)
        if decoder is None:
            return None
        sample = decoder(msg, float(t_s))
    except Exception:  # noqa: BLE001 - decoding is total: any malformed message is dropped
        kind, sample = "malformed", None
    if sample is None and rejected is not None:
        rejected[kind] += 1
    return sample


def _as_fix(sample: Any) -> GpsFix:
    if isinstance(sample, GpsFix):
        return sample
    return GpsFix(t_s=sample.t_s, lat_deg=sample.lat_deg, lon_deg=sample.lon_deg,
                  alt_m=sample.alt_m)


def _payload_limit(msg_id: int) -> int | None:
    """The largest payload a message of this id can have (None: not in the dialect)."""
    cls = mavlink2.mavlink_map.get(msg_id)
    return None if cls is None else cls.unpacker.size


class MavlinkDecoder:
    """Bytes in, samples out: for a byte stream (tests, fuzzing, serial captures).

    Its own framing, then pymavlink's decoder (CRC and CRC_EXTRA checked): a frame is
    delimited from its header, and a start byte whose header is impossible (an id the
    dialect lacks, a length longer than the message) or whose CRC fails is dropped by
    itself, so the frames behind a stray 0xFE/0xFD are not lost with it (pymavlink's
    own parser discards up to 263 bytes there). Feed any bytes, split anywhere.
    """

    def __init__(self, system_id: int | None = None) -> None:
        self._mav = _fresh_parser()
        self._buf = bytearray()
        self.system_id = system_id
        self.messages = 0
        self.bad_frames = 0
        self.garbage_bytes = 0
        self.rejected: Counter[str] = Counter()

    def _frame_length(self) -> int | None:
        """Length of the frame at the start of the buffer; 0 if it cannot be one;
        None if more bytes are needed to tell."""
        buf = self._buf
        if buf[0] == 0xFE:
            if len(buf) < 6:
                return None
            length, msg_id, extra = buf[1], buf[5], 8
        else:
            if len(buf) < 10:
                return None
            if buf[2] & ~0x01:  # an incompatibility flag nobody defines
                return 0
            length, msg_id = buf[1], buf[7] | buf[8] << 8 | buf[9] << 16
            extra = 12 + (13 if buf[2] & 0x01 else 0)
        limit = _payload_limit(msg_id)
        if limit is None or length > limit:
            return 0
        return length + extra

    def feed(self, data: bytes, t_s: float) -> list[MavSample]:
        out: list[MavSample] = []
        try:
            self._buf += bytes(data)
        except TypeError:
            return out
        buf = self._buf
        while buf:
            start = next((i for i, b in enumerate(buf) if b in (0xFE, 0xFD)), len(buf))
            if start:
                self.garbage_bytes += start
                del buf[:start]
                continue
            total = self._frame_length()
            if total is None or (total and len(buf) < total):
                break  # wait for the rest
            if total == 0:
                self.garbage_bytes += 1
                del buf[:1]
                continue
            try:
                msg = self._mav.decode(bytearray(buf[:total]))
            except Exception:  # noqa: BLE001 - bad CRC or payload: drop the start byte
                self.bad_frames += 1
                del buf[:1]
                continue
            del buf[:total]
            self.messages += 1
            if self.system_id is not None and msg.get_srcSystem() != self.system_id:
                continue
            sample = samples_from_message(msg, t_s, self.rejected)
            if sample is not None:
                out.append(sample)
        return out


def _fresh_parser() -> Any:
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    return mav


_TLOG_WANTED = {getattr(mavlink2, f"MAVLINK_MSG_ID_{name}") for name in _DECODERS}
_MAX_TLOG_STEP_S = 86400.0  # a timestamp further from the last good one is garbage


def read_tlog(path: str | Path, system_id: int | None = 1,
              rejected: Counter | None = None) -> Iterator[tuple[str, MavSample]]:
    """(message type, sample) of every decodable message of a telemetry log (MAVProxy /
    Mission Planner .tlog: an 8-byte big-endian microsecond UNIX time before each frame),
    stamped with the log's time in UNIX seconds.

    Frames are delimited from their headers and only those the backend reads are
    decoded (pymavlink's parser, CRC checked, then `samples_from_message` as on the live
    link): decoding all ~70000 frames of a 2.7 MB log costs ~8 s of CPU, this ~1 s.
    Garbage between records is skipped byte by byte until a plausible record resumes.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise InputError(f"{path}: cannot read telemetry log: {err.strerror or err}") from None
    mav = _fresh_parser()
    i, n = 0, len(data)
    last_t_s: float | None = None
    while i + 8 + 8 <= n:
        t_s = int.from_bytes(data[i:i + 8], "big") * 1e-6
        j = i + 8
        magic = data[j]
        if magic == 0xFE:    # MAVLink 1: magic len seq sys comp id payload crc(2)
            total, msg_id, sys_id = data[j + 1] + 8, data[j + 5], data[j + 3]
        elif magic == 0xFD:  # MAVLink 2: magic len incompat compat seq sys comp id(3) ...
            signed = 13 if data[j + 2] & 0x01 else 0
            total = data[j + 1] + 12 + signed
            msg_id = data[j + 7] | data[j + 8] << 8 | data[j + 9] << 16
            sys_id = data[j + 5]
        else:
            i += 1
            continue
        plausible = last_t_s is None or abs(t_s - last_t_s) < _MAX_TLOG_STEP_S
        if not plausible or j + total > n:
            i += 1
            continue
        last_t_s = t_s
        i = j + total
        if msg_id not in _TLOG_WANTED or (system_id is not None and sys_id != system_id):
            continue
        try:
            msg = mav.decode(bytearray(data[j:j + total]))
        except Exception:  # noqa: BLE001 - a corrupt frame (bad CRC, bad length) is skipped
            if rejected is not None:
                rejected["bad_frame"] += 1
            continue
        sample = samples_from_message(msg, t_s, rejected)
        if sample is not None:
            yield msg.get_type(), sample


# ---- the live link ----------------------------------------------------------------------

class MavlinkBackend:
    """An autopilot-driven rover: Clock, GpsSource, CompassSource, WaypointDrive and
    TargetReporter of robot.interfaces, plus the other telemetry (`read_positions`,
    `read_attitudes`, `read_ground_speeds`, `read_wheel_distances`).

    `connect()` (or the context manager) opens the link, waits for the vehicle and asks
    for the streams. Sample times are this process's monotonic clock at arrival.
    """

    def __init__(self, connection: str, config: MavlinkConfig | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.connection = connection
        self.config = config or MavlinkConfig()
        self._clock = clock
        self._conn: Any = None
        self._send_lock = threading.Lock()
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        # One bounded queue per consumer: a stream nobody reads cannot grow without end.
        self._queues: dict[str, deque[Any]] = {k: deque(maxlen=QUEUE_LENGTH)
                                               for k in (*_DECODERS, "gps", "compass")}
        self._acks: dict[int, tuple[int, float]] = {}
        self._last_heartbeat: Any = None
        self._last_heartbeat_s = -math.inf
        self._target_echo: tuple[float, float, float] | None = None
        self.target_system: int | None = self.config.target_system
        self.target_component = 1
        self.rejected: Counter[str] = Counter()
        self.messages_received = 0
        self.bad_frames = 0
        self.statustexts: list[tuple[float, int, str]] = []
        self.stream_status: dict[str, str] = {}
        self._reader_error: str | None = None
        self._guided_target: tuple[float, float] | None = None
        self._last_gps_usec = 0

    # ---- lifecycle ----------------------------------------------------------------------
    def _fail(self, message: str) -> MavlinkError:
        return MavlinkError(f"mavlink {self.connection}: {message}")

    def connect(self) -> MavlinkBackend:
        cfg = self.config
        try:
            self._conn = mavutil.mavlink_connection(
                self.connection, baud=cfg.baud, source_system=cfg.source_system,
                source_component=cfg.source_component, dialect=DIALECT, autoreconnect=False,
                robust_parsing=True, retries=0)  # tcp: pymavlink's retries print and sleep
        except Exception as err:  # noqa: BLE001 - pymavlink raises many kinds here
            detail = getattr(err, "strerror", None) or str(err) or type(err).__name__
            raise self._fail(f"cannot open: {detail}") from None
        self._stop.clear()
        self._threads = [threading.Thread(target=self._read_loop, daemon=True,
                                          name=f"mavlink-reader {self.connection}"),
                         threading.Thread(target=self._heartbeat_loop, daemon=True,
                                          name=f"mavlink-heartbeat {self.connection}")]
        for t in self._threads:
            t.start()
        try:
            self._wait_heartbeat(cfg.heartbeat_timeout_s)
            self._request_streams()
        except Exception:
            self.close()
            raise
        return self

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        for t in self._threads:
            t.join(2.0)
        self._threads = []
        if self._conn is not None:
            try:
                self._conn.close()
            except Exception:  # noqa: BLE001, S110 - closing a dead link must not raise
                pass
            self._conn = None

    def __enter__(self) -> MavlinkBackend:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- threads ------------------------------------------------------------------------
    def _send(self, name: str, *args: Any) -> None:
        conn = self._conn
        if conn is None:
            raise self._fail("not connected")
        try:
            with self._send_lock:
                getattr(conn.mav, f"{name}_send")(*args)
        except OSError as err:
            raise self._fail(f"send {name}: {err.strerror or err}") from None

    def _heartbeat_loop(self) -> None:
        m = mavlink2
        while not self._stop.is_set():
            try:
                self._send("heartbeat", m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID,
                           0, 0, m.MAV_STATE_ACTIVE)
            except MavlinkError:
                pass  # the reader notices a dead link; keep trying
            self._stop.wait(1.0)

    def _read_loop(self) -> None:
        conn = self._conn
        while not self._stop.is_set():
            try:
                msg = conn.recv_match(blocking=True, timeout=0.1)
            except Exception as err:  # noqa: BLE001 - a transport error ends the link
                with self._cond:
                    self._reader_error = f"link failed: {err}"
                    self._cond.notify_all()
                return
            if msg is not None:
                self._handle(msg, self._clock())

    def _handle(self, msg: Any, t_s: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.bad_frames += 1
            return
        self.messages_received += 1
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if msg.type in (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER):
                return  # another ground station or companion computer, not the vehicle
            with self._cond:
                if self.target_system is None:
                    self.target_system = src
                if src == self.target_system:
                    self.target_component = msg.get_srcComponent()
                    self._last_heartbeat = msg
                    self._last_heartbeat_s = t_s
                    self._cond.notify_all()
            return
        if self.target_system is not None and src != self.target_system:
            return
        if kind == "GPS_RAW_INT" and msg.time_usec:
            # Autopilots send the latest fix at the stream rate, repeats included: a
            # repeated fix is no new measurement (fusing it twice would be overconfident).
            if msg.time_usec == self._last_gps_usec:
                self.rejected["GPS_RAW_INT repeated"] += 1
                return
            self._last_gps_usec = msg.time_usec
        if kind == "COMMAND_ACK":
            with self._cond:
                self._acks[int(msg.command)] = (int(msg.result), t_s)
                self._cond.notify_all()
        elif kind == "POSITION_TARGET_GLOBAL_INT":
            with self._cond:
                self._target_echo = (msg.lat_int * 1e-7, msg.lon_int * 1e-7, t_s)
                self._cond.notify_all()
        elif kind == "STATUSTEXT":
            with self._cond:
                self.statustexts.append((t_s, int(msg.severity), str(msg.text)))
        else:
            sample = samples_from_message(msg, t_s, self.rejected)
            if sample is None:
                return
            cfg = self.config
            with self._cond:
                self._queues[kind].append(sample)
                if kind == _ESSENTIAL[cfg.position_source]:
                    self._queues["gps"].append(_as_fix(sample))
                if kind == _ESSENTIAL[cfg.heading_source]:
                    self._queues["compass"].append(
                        CompassReading(sample.t_s, sample.heading_deg, is_true=True))

    # ---- waits --------------------------------------------------------------------------
    def _wait(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        with self._cond:
            return self._cond.wait_for(
                lambda: predicate() or self._reader_error is not None or self._stop.is_set(),
                timeout=timeout_s) and predicate()

    def _wait_heartbeat(self, timeout_s: float) -> None:
        if not self._wait(lambda: self._last_heartbeat is not None, timeout_s):
            why = f" ({self._reader_error})" if self._reader_error else ""
            raise self._fail(f"no HEARTBEAT from a vehicle within {timeout_s:g} s{why}")

    def check_link(self) -> None:
        """Raise MavlinkError if the vehicle's heartbeat stopped (link_timeout_s)."""
        age = self._clock() - self._last_heartbeat_s
        if self._reader_error:
            raise self._fail(self._reader_error)
        if age > self.config.link_timeout_s:
            raise self._fail(f"link lost: no HEARTBEAT for {age:.1f} s")

    @property
    def link_ok(self) -> bool:
        return (self._reader_error is None
                and self._clock() - self._last_heartbeat_s <= self.config.link_timeout_s)

    def command_long(self, command: int, *params: float, name: str = "") -> int:
        """Send COMMAND_LONG and return its COMMAND_ACK result (MAV_RESULT); lost
        commands are sent again (confirmation field counts up), then MavlinkError."""
        label = name or mavlink2.enums["MAV_CMD"][command].name
        p = list(params) + [0.0] * (7 - len(params))
        cfg = self.config
        for attempt in range(cfg.command_attempts):
            with self._cond:
                self._acks.pop(command, None)
            self._send("command_long", self.target_system or 1, self.target_component,
                       command, attempt, *p)
            if self._wait(lambda: command in self._acks, cfg.command_timeout_s):
                with self._cond:
                    return self._acks[command][0]
            if self._reader_error:
                break
        raise self._fail(f"no COMMAND_ACK for {label} after {cfg.command_attempts} x "
                         f"{cfg.command_timeout_s:g} s")

    def _command_ok(self, command: int, *params: float, name: str = "") -> None:
        result = self.command_long(command, *params, name=name)
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            label = name or mavlink2.enums["MAV_CMD"][command].name
            verdict = mavlink2.enums["MAV_RESULT"].get(result)
            raise self._fail(f"{label} refused: {verdict.name if verdict else result}")

    def _request_streams(self) -> None:
        essential = {_ESSENTIAL[self.config.position_source],
                     _ESSENTIAL[self.config.heading_source]}
        for name, rate_hz in self.config.stream_rates_hz.items():
            msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")
            result = self.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id,
                                       1e6 / rate_hz, name=f"SET_MESSAGE_INTERVAL {name}")
            verdict = mavlink2.enums["MAV_RESULT"].get(result)
            self.stream_status[name] = verdict.name if verdict else str(result)
            if result != mavlink2.MAV_RESULT_ACCEPTED and name in essential:
                raise self._fail(f"SET_MESSAGE_INTERVAL {name} refused: "
                                 f"{self.stream_status[name]}")

    # ---- Clock / sources ----------------------------------------------------------------
    def now_s(self) -> float:
        return self._clock()

    def _take(self, kind: str) -> list[Any]:
        with self._cond:
            out = list(self._queues[kind])
            self._queues[kind].clear()
        return out

    def read_gps(self) -> list[GpsFix]:
        """Fixes since the last call: GPS_RAW_INT, or (position_source: global_position)
        the autopilot's fused position as fixes of quality 1 without sigma."""
        return self._take("gps")

    def read_compass(self) -> list[CompassReading]:
        """True headings since the last call (the autopilot applies the declination)."""
        return self._take("compass")

    def read_positions(self) -> list[VehiclePosition]:
        return self._take("GLOBAL_POSITION_INT")

    def read_attitudes(self) -> list[AttitudeReading]:
        return self._take("ATTITUDE")

    def read_ground_speeds(self) -> list[GroundSpeedReading]:
        return self._take("VFR_HUD")

    def read_wheel_distances(self) -> list[WheelDistanceReading]:
        return self._take("WHEEL_DISTANCE")

    @property
    def guided_target(self) -> tuple[float, float] | None:
        """The (lat, lon) last sent with goto(), until hold()."""
        return self._guided_target

    # ---- vehicle state ------------------------------------------------------------------
    @property
    def custom_mode(self) -> int | None:
        hb = self._last_heartbeat
        return None if hb is None else int(hb.custom_mode)

    @property
    def armed(self) -> bool:
        hb = self._last_heartbeat
        return bool(hb is not None and hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    def set_mode(self, custom_mode: int) -> None:
        """MAV_CMD_DO_SET_MODE, acknowledged, then seen in the vehicle's HEARTBEAT."""
        self.check_link()
        name = f"DO_SET_MODE {custom_mode}"
        self._command_ok(mavlink2.MAV_CMD_DO_SET_MODE,
                         mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, name=name)
        if not self._wait(lambda: self.custom_mode == custom_mode,
                          self.config.link_timeout_s):
            raise self._fail(f"{name} acknowledged but the HEARTBEAT still says mode "
                             f"{self.custom_mode}")

    def arm(self, armed: bool = True) -> None:
        self.check_link()
        self._command_ok(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0,
                         name="ARM" if armed else "DISARM")
        if not self._wait(lambda: self.armed == armed, self.config.link_timeout_s):
            raise self._fail(f"{'ARM' if armed else 'DISARM'} acknowledged but the HEARTBEAT "
                             "does not show it")

    # ---- WaypointDrive ------------------------------------------------------------------
    def goto(self, lat_deg: float, lon_deg: float) -> None:
        if not (_finite(lat_deg, lon_deg) and -90 <= lat_deg <= 90 and -180 <= lon_deg <= 180):
            raise InputError(f"mavlink goto: impossible position ({lat_deg}, {lon_deg})")
        try:
            self.check_link()
            if not self.armed:
                raise self._fail("vehicle is disarmed: arm it first (MavlinkBackend.arm)")
            if self.custom_mode != self.config.guided_mode:
                self.set_mode(self.config.guided_mode)
            self._send_target(lat_deg, lon_deg)
        except MavlinkError:
            self._try_hold()
            raise

    def _send_target(self, lat_deg: float, lon_deg: float) -> None:
        m = mavlink2
        lat_e7, lon_e7 = round(lat_deg * 1e7), round(lon_deg * 1e7)
        # Position only: ignore velocity, acceleration, yaw and yaw rate.
        type_mask = (m.POSITION_TARGET_TYPEMASK_VX_IGNORE | m.POSITION_TARGET_TYPEMASK_VY_IGNORE
                     | m.POSITION_TARGET_TYPEMASK_VZ_IGNORE | m.POSITION_TARGET_TYPEMASK_AX_IGNORE
                     | m.POSITION_TARGET_TYPEMASK_AY_IGNORE | m.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                     | m.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                     | m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
        timeout = self.config.confirm_target_timeout_s
        attempts = self.config.command_attempts if timeout > 0 else 1
        for _ in range(attempts):
            with self._cond:
                self._target_echo = None
            self._send("set_position_target_global_int", 0, self.target_system or 1,
                       self.target_component, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, type_mask,
                       lat_e7, lon_e7, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)
            self._guided_target = (lat_deg, lon_deg)
            if timeout == 0:
                return

            def echoed() -> bool:
                e = self._target_echo
                return e is not None and abs(e[0] - lat_deg) < 2e-7 and abs(e[1] - lon_deg) < 2e-7

            if self._wait(echoed, timeout):
                return
        raise self._fail(f"vehicle did not confirm the GUIDED target ({lat_deg:.7f}, "
                         f"{lon_deg:.7f}) with POSITION_TARGET_GLOBAL_INT within "
                         f"{attempts} x {timeout:g} s")

    def hold(self) -> None:
        self._guided_target = None
        self.set_mode(self.config.hold_mode)

    stop = hold  # DriveSink's word for it

    def _try_hold(self) -> None:
        try:
            if self._conn is not None and self.link_ok:
                self.hold()
        except MavlinkError:
            pass  # already failing; the original error is the one to report

    # ---- TargetReporter -----------------------------------------------------------------
    def report_target(self, lat_deg: float, lon_deg: float, alt_m: float,
                      h_acc_m: float, v_acc_m: float, text: str | None = None) -> None:
        if not (_finite(lat_deg, lon_deg, alt_m, h_acc_m, v_acc_m) and -90 <= lat_deg <= 90
                and -180 <= lon_deg <= 180 and h_acc_m >= 0 and v_acc_m >= 0):
            raise InputError(f"mavlink report_target: invalid values ({lat_deg}, {lon_deg}, "
                             f"{alt_m}, {h_acc_m}, {v_acc_m})")
        m = mavlink2
        nan = float("nan")
        self._send("camera_tracking_geo_status", m.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE,
                   round(lat_deg * 1e7), round(lon_deg * 1e7), float(alt_m), float(h_acc_m),
                   float(v_acc_m), nan, nan, nan, nan, nan, nan, nan)
        message = text or f"avloc target {lat_deg:.6f} {lon_deg:.6f} +-{h_acc_m:.1f}m"
        self._send("statustext", m.MAV_SEVERITY_INFO, message[:50].encode("ascii", "replace"))
