"""The run log: every input and output of a run in `log.mcap`, and the reader replay uses.

Writing goes through foxglove-sdk: one `foxglove.Context` per log fans each message out to
its sinks, the MCAP file (foxglove's Rust writer, zstd chunks with CRCs) and, with
`live=`, a local Foxglove WebSocket server, so a run is watched live with exactly the
channels the file holds. The SDK's writer was chosen over the `mcap` package's because it
also gives the WebSocket fan-out and its `flush()` ends the open chunk: a chunk closed every
`flush_interval_s` (0.5 s) and fsync'ed means a SIGKILL or power loss loses at most that
much. The caller never waits on the disk: each `log_*` stamps the message and puts it on a
bounded queue (a full queue drops the message and counts it, it never blocks the control
loop); one writer thread encodes and writes.

Channels. Foxglove's well-known schemas for what Foxglove shows (a map of `/gps` and
`/target`, `/camera/image` with `/detections` drawn on it, the pose in `/pose` and `/tf`,
state changes in `/state`), and avloc's own JSON channels (`/avloc/...`) holding the exact
samples replay needs: the nav/samples.py dataclasses as JSON, whose floats are Python's
shortest repr and so read back bit for bit (non-finite values as the NaN/Infinity tokens
Python's json writes). The format version is in the `avloc` metadata record.

Time. `log_time` of a message is the writer's `clock` at the call (the backend's
`Clock.now_s`, simulated time in the simulator) mapped to UTC nanoseconds, and strictly
increasing, so log-time order is call order: the order replay must feed the samples. The
samples keep their own `t_s` exactly in the JSON.

Reading (`read_run`, `iter_run`) parses the file record by record with the `mcap`
package's record types, validates every chunk's CRC and every field's type, and is total:
whatever the bytes, it yields what is intact and then reports the first damage as a
`RunLogError` naming the file and byte offset (never another exception).
"""

from __future__ import annotations

import io
import json
import math
import numbers
import os
import queue
import struct
import threading
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Final

import cv2
import foxglove
import lz4.frame
import numpy as np
import zstandard
from foxglove import channels as fc
from foxglove import messages as fm
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.data_stream import ReadDataStream
from mcap.records import Attachment, Channel, Chunk, Metadata, Schema

from config.errors import AvlocError, InputError
from nav.samples import CompassReading, EncoderReading, GpsFix, PoseEstimate, WheelCommand
from vision.detect import Detection, DetectionResult

FORMAT_VERSION: Final = 1
LOG_NAME: Final = "log.mcap"
LAYOUT_NAME: Final = "foxglove-layout.json"  # import it in Foxglove beside the log
METADATA_NAME: Final = "avloc"
CLOSE_METADATA_NAME: Final = "avloc.close"
PROFILE: Final = "avloc"

# Topics (one home for the names: replay, tests and Foxglove layouts use these).
TOPIC_GPS = "/avloc/gps"
TOPIC_COMPASS = "/avloc/compass"
TOPIC_ENCODERS = "/avloc/encoders"
TOPIC_COMMAND = "/avloc/command"
TOPIC_WAYPOINTS = "/avloc/waypoints"
TOPIC_CAPTURE = "/avloc/capture"
TOPIC_POSE = "/avloc/pose"
TOPIC_DETECTION = "/avloc/detection"
TOPIC_LOCATE = "/avloc/locate"
TOPIC_STATE = "/avloc/state"
TOPIC_EVENT = "/avloc/event"
TOPIC_TICK = "/avloc/tick"
FG_GPS = "/gps"
FG_IMAGE = "/camera/image"
FG_DETECTIONS = "/detections"
FG_POSE = "/pose"
FG_TF = "/tf"
FG_TARGET = "/target"
FG_STATE = "/state"

WORLD_FRAME = "enu"
_VIEW_POSE_PERIOD_S = 0.1
BODY_FRAME = "base_link"
CAMERA_FRAME = "camera"


class RunLogError(InputError):
    """A run log that cannot be read (further): names the file and the byte offset.

    `truncated` is True when the file simply ends early (a crash or SIGKILL while writing);
    everything before `offset_bytes` was read. exit code 2 (malformed input).
    """

    def __init__(self, path: str | Path, offset_bytes: int, reason: str,
                 truncated: bool = False) -> None:
        self.path = str(path)
        self.offset_bytes = int(offset_bytes)
        self.reason = reason
        self.truncated = truncated
        super().__init__(f"{self.path}: byte {self.offset_bytes}: {reason}")


class RunLogWriteError(AvlocError):
    """The log could not be written (disk full, folder gone, ...)."""

    exit_code = 1


# --------------------------------------------------------------------------------------
# Records the reader yields (besides the nav/samples.py samples themselves)


@dataclass(frozen=True)
class Command:
    """A wheel command as sent, at `t_s` on the run's clock."""

    t_s: float
    command: WheelCommand


@dataclass(frozen=True)
class Waypoints:
    """A route handed to the waypoint controller (local ENU metres)."""

    t_s: float
    waypoints: tuple[tuple[float, float], ...]
    reason: str = ""


@dataclass(frozen=True)
class Capture:
    """A camera frame as logged: the encoded bytes (PNG, or the JPEG the camera sent)."""

    t_s: float
    index: int
    format: str
    data: bytes = field(repr=False)

    def image(self) -> np.ndarray:
        """The decoded frame (as it was handed to `log_capture` for a PNG)."""
        img = cv2.imdecode(np.frombuffer(self.data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InputError(f"capture {self.index}: the {self.format} image does not decode")
        return img


@dataclass(frozen=True)
class PoseLogged:
    """A fused (or dead-reckoned) pose with its covariance, and where it came from."""

    pose: PoseEstimate
    source: str = ""

    @property
    def t_s(self) -> float:
        return self.pose.t_s


@dataclass(frozen=True)
class DetectionLogged:
    """What the detector reported on capture `capture_index` (candidates best first)."""

    t_s: float
    capture_index: int
    result: DetectionResult


@dataclass(frozen=True)
class LocateLogged:
    """A locate result, as `LocateResult.to_dict()` (the `avloc locate` output)."""

    t_s: float
    result: dict[str, Any]


@dataclass(frozen=True)
class StateChange:
    t_s: float
    state: str
    reason: str = ""


@dataclass(frozen=True)
class Event:
    """Anything else a run records (mission settings, the simulator's truth, the report)."""

    t_s: float
    name: str
    data: Any


@dataclass(frozen=True)
class Tick:
    """A control-loop tick: the time the loop asked navigation for a pose (a replay input)."""

    t_s: float


@dataclass(frozen=True)
class LogRecord:
    """One message in log-time order: `kind` names the type of `value`."""

    # gps compass encoders tick command waypoints capture pose detection locate state event
    kind: str
    log_time_ns: int
    value: Any

    @property
    def t_s(self) -> float:
        return float(self.value.t_s)


@dataclass
class RunContents:
    """A whole log read back: metadata, records in log-time order, and any damage found."""

    path: Path
    metadata: dict[str, str]
    records: list[LogRecord]
    attachments: dict[str, bytes]
    damage: RunLogError | None = None
    closed_cleanly: bool = False

    def of_kind(self, kind: str) -> list[Any]:
        return [r.value for r in self.records if r.kind == kind]


@dataclass(frozen=True)
class RunLogStats:
    messages: int            # log_* calls written
    dropped: int             # log_* calls dropped because the queue was full
    failed: int              # messages that could not be encoded (see `failure`)
    bytes_written: int       # size of log.mcap after close (0 without a file)
    max_queue_depth: int     # most messages waiting at once
    flushes: int             # chunks closed and fsync'ed
    max_unflushed_age_s: float  # oldest a message got before its chunk was on disk
    failure: str = ""        # the last encoding failure


# --------------------------------------------------------------------------------------
# JSON encoding of samples (exact floats)


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    return value


def _json_default(value: Any) -> Any:
    plain = _plain(value)
    if plain is value:
        raise TypeError(f"{type(value).__name__} is not JSON serialisable")
    return plain


def _json_bytes(obj: Any) -> bytes:
    """Compact JSON; Python's float repr is the shortest string reading back the same double.

    A dataclass sample goes through its __dict__ (fast); numpy values through _plain.
    """
    if is_dataclass(obj) and not isinstance(obj, type):
        obj = obj.__dict__
    return _ENCODER.encode(obj).encode("utf-8")


# one encoder for all messages: json.dumps with options builds a new one per call
_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=True, default=_json_default)


_NUMBER = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}


def _nullable(schema: dict) -> dict:
    return {"type": [schema["type"], "null"]}


_MATRIX3 = {"type": "array", "items": {"type": "array", "items": _NUMBER}}
_SCHEMAS: dict[str, tuple[str, dict]] = {
    TOPIC_GPS: ("avloc.GpsFix", {"t_s": _NUMBER, "lat_deg": _NUMBER, "lon_deg": _NUMBER,
                                 "alt_m": _NUMBER, "quality": _INT, "num_satellites": _INT,
                                 "hdop": _nullable(_NUMBER), "sigma_e_m": _nullable(_NUMBER),
                                 "sigma_n_m": _nullable(_NUMBER),
                                 "utc_s": _nullable(_NUMBER)}),
    TOPIC_COMPASS: ("avloc.CompassReading", {"t_s": _NUMBER, "heading_deg": _NUMBER,
                                             "is_true": _BOOL}),
    TOPIC_ENCODERS: ("avloc.EncoderReading", {"t_s": _NUMBER, "left_counts": _INT,
                                              "right_counts": _INT}),
    TOPIC_COMMAND: ("avloc.WheelCommand", {"t_s": _NUMBER, "left": _NUMBER, "right": _NUMBER}),
    TOPIC_WAYPOINTS: ("avloc.Waypoints", {"t_s": _NUMBER, "reason": _STR, "waypoints": {
        "type": "array", "items": {"type": "array", "items": _NUMBER}}}),
    TOPIC_CAPTURE: ("avloc.Capture", {"t_s": _NUMBER, "index": _INT, "format": _STR,
                                      "bytes": _INT}),
    TOPIC_POSE: ("avloc.PoseEstimate", {"t_s": _NUMBER, "x_m": _NUMBER, "y_m": _NUMBER,
                                        "yaw_rad": _NUMBER, "covariance": _MATRIX3,
                                        "source": _STR}),
    TOPIC_DETECTION: ("avloc.Detection", {"t_s": _NUMBER, "capture_index": _INT,
                                          "detector": _STR,
                                          "candidates": {"type": "array",
                                                         "items": {"type": "object"}}}),
    TOPIC_LOCATE: ("avloc.LocateResult", {"t_s": _NUMBER, "result": {"type": "object"}}),
    TOPIC_STATE: ("avloc.StateChange", {"t_s": _NUMBER, "state": _STR, "reason": _STR}),
    TOPIC_EVENT: ("avloc.Event", {"t_s": _NUMBER, "name": _STR, "data": {}}),
    TOPIC_TICK: ("avloc.Tick", {"t_s": _NUMBER}),
}


def _schema_bytes(title: str, props: dict) -> bytes:
    return json.dumps({"title": title, "type": "object", "properties": props}).encode()


# --------------------------------------------------------------------------------------
# Writer


@dataclass
class _Item:
    kind: str
    log_time_ns: int
    payload: Any
    nbytes: int = 0
    queued_s: float = 0.0  # time.monotonic() when queued


_STOP = object()


class RunLog:
    """Writes a run folder's `log.mcap` (and/or serves it live). Thread-safe; never blocks.

    Use `RunLog.open(...)` and `close()` (or `with`). Every `log_*` returns at once.
    """

    def __init__(self, path: Path | None, metadata: Mapping[str, Any] | None,
                 clock: Callable[[], float], live: bool | int, utc_start_ns: int | None,
                 queue_size: int, max_pending_image_bytes: int, flush_interval_s: float,
                 png_compression: int, chunk_size: int, fsync: bool,
                 block_timeout_s: float | None) -> None:
        self.path = path
        self._clock = clock
        self._clock_start_s = float(clock())
        self._utc_start_ns = int(time.time_ns() if utc_start_ns is None else utc_start_ns)
        self._last_log_time_ns = -1
        self._lock = threading.Lock()
        self._space = threading.Condition(self._lock)  # signalled as the writer drains
        self._wake = threading.Event()  # wakes the writer early: close, or a blocked caller
        self._poll_s = min(0.02, flush_interval_s / 4)
        self._block_timeout_s = block_timeout_s
        # SimpleQueue (C, lock-free put) bounded by our own count: cheaper than Queue.put
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._queue_size = queue_size
        self._pending = 0
        self._max_pending_image_bytes = max_pending_image_bytes
        self._pending_image_bytes = 0
        self._flush_interval_s = flush_interval_s
        self._png_params = [1, int(png_compression)]  # cv2.IMWRITE_PNG_COMPRESSION == 16
        self._fsync = fsync
        self._capture_count = 0
        self._messages = 0
        self._dropped = 0
        self._failed = 0
        self._failure = ""
        self._max_depth = 0
        self._flushes = 0
        self._max_unflushed_age_s = 0.0
        self._error: BaseException | None = None
        self._closed = False
        self._capture_stamp_ns: dict[int, int] = {}
        self._last_view_pose_t_s = -math.inf

        self._ctx = foxglove.Context()
        self._writer = None
        self._sync_fd: int | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            options = MCAPWriteOptions(compression=MCAPCompression.Zstd, profile=PROFILE,
                                       chunk_size=chunk_size, compression_threads=0)
            try:
                self._writer = foxglove.open_mcap(path, context=self._ctx,
                                                  writer_options=options)
            except Exception as err:  # the SDK raises its own FoxgloveError
                raise RunLogWriteError(f"{path}: cannot create the run log: {err}") from err
            meta = {"format_version": str(FORMAT_VERSION),
                    "utc_start_ns": str(self._utc_start_ns),
                    "clock_start_s": repr(self._clock_start_s)}
            for key, value in (metadata or {}).items():
                meta[str(key)] = value if isinstance(value, str) else json.dumps(_plain(value))
            self._writer.write_metadata(METADATA_NAME, meta)
            self._writer.flush()
            (path.parent / LAYOUT_NAME).write_text(foxglove_layout() + "\n", encoding="utf-8")
            self._sync_fd = os.open(path, os.O_RDONLY)
        self._server = None
        if live is not False and live is not None:
            port = 0 if live is True else int(live)
            try:
                self._server = foxglove.start_server(
                    name="avloc", host="127.0.0.1", port=port, context=self._ctx)
            except Exception as err:  # port taken, no permission: nothing left open
                if self._writer is not None:
                    self._writer.close()
                if self._sync_fd is not None:
                    os.close(self._sync_fd)
                raise RunLogWriteError(f"live server on 127.0.0.1:{port}: {err}") from err
        self._make_channels()
        self._thread = threading.Thread(target=self._run, name="avloc-runlog", daemon=True)
        self._thread.start()

    # ---- construction --------------------------------------------------------------

    @classmethod
    def open(cls, run_dir: str | Path | None, metadata: Mapping[str, Any] | None = None, *,
             clock: Callable[[], float] = time.monotonic, live: bool | int = False,
             utc_start_ns: int | None = None, queue_size: int = 20000,
             max_pending_image_bytes: int = 256 << 20, flush_interval_s: float = 0.5,
             png_compression: int = 1, chunk_size: int = 1 << 20,
             fsync: bool = True, block: bool = False,
             block_timeout_s: float = 30.0) -> RunLog:
        """Start logging to `run_dir/log.mcap` (None: live only) and/or a live server.

        `clock`: the run's clock (the backend's `now_s`); `live`: True (a free port) or a
        port number to also serve the channels on ws://127.0.0.1:PORT (see `live_port`).
        `metadata` values that are not strings are stored as JSON.
        `block`: when the queue is full, wait (up to `block_timeout_s`, then drop) instead
        of dropping at once -- for simulated runs that produce faster than real time and
        must lose nothing; hardware runs keep the default (the control loop never waits).
        """
        if run_dir is None and (live is False or live is None):
            raise InputError("RunLog.open: give a run folder, live=True, or both")
        path = None if run_dir is None else Path(run_dir) / LOG_NAME
        if path is not None and path.exists():
            raise InputError(f"{path}: a run log is already there (choose a new run folder)")
        return cls(path, metadata, clock, live, utc_start_ns, queue_size,
                   max_pending_image_bytes, flush_interval_s, png_compression, chunk_size,
                   fsync, block_timeout_s if block else None)

    def _make_channels(self) -> None:
        ctx = self._ctx
        self._json: dict[str, Any] = {}
        for topic, (title, props) in _SCHEMAS.items():
            schema = foxglove.Schema(name=title, encoding="jsonschema",
                                     data=_schema_bytes(title, props))
            self._json[topic] = foxglove.Channel(topic, schema=schema, message_encoding="json",
                                                 context=ctx)
        self._fg_gps = fc.LocationFixChannel(FG_GPS, context=ctx)
        self._fg_target = fc.LocationFixChannel(FG_TARGET, context=ctx)
        self._fg_image = fc.CompressedImageChannel(FG_IMAGE, context=ctx)
        self._fg_det = fc.ImageAnnotationsChannel(FG_DETECTIONS, context=ctx)
        self._fg_pose = fc.PoseInFrameChannel(FG_POSE, context=ctx)
        self._fg_tf = fc.FrameTransformChannel(FG_TF, context=ctx)
        self._fg_state = fc.LogChannel(FG_STATE, context=ctx)

    # ---- public API ---------------------------------------------------------------

    @property
    def live_port(self) -> int | None:
        """The live server's port (None without `live`)."""
        return None if self._server is None else int(self._server.port)

    @property
    def error(self) -> BaseException | None:
        """The writer thread's failure, if writing stopped."""
        return self._error

    @property
    def dropped(self) -> int:
        return self._dropped

    def log_gps(self, fix: GpsFix) -> None:
        self._put("gps", fix)

    def log_compass(self, reading: CompassReading) -> None:
        self._put("compass", reading)

    def log_encoders(self, reading: EncoderReading) -> None:
        self._put("encoders", reading)

    def log_tick(self, t_s: float) -> None:
        """A control tick (the loop asked for a pose at t_s): replay repeats it in order."""
        self._put("tick", Tick(float(t_s)))

    def log_command(self, cmd: WheelCommand, t_s: float) -> None:
        self._put("command", Command(float(t_s), cmd))

    def log_waypoints(self, t_s: float, waypoints: Sequence[Sequence[float]],
                      reason: str = "") -> None:
        route = tuple((float(w[0]), float(w[1])) for w in waypoints)
        self._put("waypoints", Waypoints(float(t_s), route, reason))

    def log_capture(self, t_s: float, image: np.ndarray | bytes, *,
                    format: str | None = None) -> int:
        """Log a frame; returns its capture index (0, 1, ...) for `log_detection`.

        An array (gray or BGR uint8) is stored as PNG (lossless: replay sees the same
        pixels); bytes are stored as given, `format` "jpeg" (default) or "png".
        """
        with self._lock:
            index = self._capture_count
            self._capture_count += 1
        if isinstance(image, (bytes, bytearray, memoryview)):
            data: Any = bytes(image)
            fmt = format or "jpeg"
            nbytes = len(data)
        else:
            data = np.array(image, copy=True)  # the driver may reuse its buffer
            fmt = "png"
            nbytes = int(data.nbytes)
        self._put("capture", (float(t_s), index, fmt, data), nbytes=nbytes)
        return index

    def log_pose(self, pose: PoseEstimate, source: str = "ekf") -> None:
        cov = np.array(pose.covariance, dtype=np.float64, copy=True)
        frozen = PoseEstimate(pose.t_s, pose.x_m, pose.y_m, pose.yaw_rad, cov)
        self._put("pose", PoseLogged(frozen, source))

    def log_detection(self, t_s: float, capture_index: int,
                      result: DetectionResult | None, detector: str = "") -> None:
        if result is None:
            result = DetectionResult(detector=detector, candidates=())
        self._put("detection", DetectionLogged(float(t_s), int(capture_index), result))

    def log_locate(self, t_s: float, result: Any) -> None:
        """`result`: a vision.locate.LocateResult or its `to_dict()`."""
        data = result.to_dict() if hasattr(result, "to_dict") else dict(result)
        self._put("locate", LocateLogged(float(t_s), _plain(data)))

    def log_state(self, state: str, reason: str, t_s: float) -> None:
        self._put("state", StateChange(float(t_s), str(state), str(reason)))

    def log_event(self, name: str, t_s: float, data: Any) -> None:
        self._put("event", Event(float(t_s), str(name), _plain(data)))

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream"
               ) -> None:
        """Store a file in the log (e.g. the resolved configuration replay needs)."""
        self._put("attach", (str(name), bytes(data), str(media_type)), nbytes=len(data))

    def close(self, timeout_s: float = 30.0) -> RunLogStats:
        """Write what is queued, finish the file (summary, footer), stop the live server."""
        if not self._closed:
            self._closed = True
            self._queue.put(_STOP)
            self._wake.set()
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self._error = self._error or RunLogWriteError(
                    f"{self.path}: the writer did not finish within {timeout_s} s")
            self._finish()
        size = self.path.stat().st_size if self.path is not None and self.path.exists() else 0
        stats = RunLogStats(self._messages, self._dropped, self._failed, size,
                            self._max_depth, self._flushes, self._max_unflushed_age_s,
                            self._failure)
        if self._error is not None:
            raise RunLogWriteError(f"{self.path}: writing the run log failed: "
                                   f"{self._error}") from self._error
        return stats

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- caller side ----------------------------------------------------------------

    def _put(self, kind: str, payload: Any, nbytes: int = 0) -> None:
        if self._closed or self._error is not None:
            self._dropped += 1
            return
        with self._lock:
            if self._full(nbytes) and self._block_timeout_s is not None:
                self._wake.set()
            if self._full(nbytes) and not (
                    self._block_timeout_s is not None and self._space.wait_for(
                        lambda: not self._full(nbytes) or self._error is not None,
                        self._block_timeout_s) and self._error is None):
                self._dropped += 1
                return
            now_ns = self._utc_start_ns + round((self._clock() - self._clock_start_s) * 1e9)
            log_time_ns = max(now_ns, self._last_log_time_ns + 1, 0)
            self._last_log_time_ns = log_time_ns
            self._pending += 1
            self._pending_image_bytes += nbytes
            if self._pending > self._max_depth:
                self._max_depth = self._pending
            self._queue.put(_Item(kind, log_time_ns, payload, nbytes, time.monotonic()))

    def _full(self, nbytes: int) -> bool:
        return self._pending >= self._queue_size or bool(
            nbytes and self._pending > 0
            and self._pending_image_bytes + nbytes > self._max_pending_image_bytes)

    # ---- writer thread --------------------------------------------------------------

    def _stamp_ns(self, t_s: float) -> int:
        """A sample's time as UTC ns for Foxglove headers (garbage times: the run start)."""
        ns = self._utc_start_ns + (t_s - self._clock_start_s) * 1e9
        if not (math.isfinite(ns) and 0.0 <= ns < 2.0**63):
            return self._utc_start_ns
        return int(ns)

    def _run(self) -> None:
        # The writer wakes every poll_s and drains the queue, rather than waiting on it:
        # a put then never has to wake a thread, so the caller's cost stays a few us.
        # oldest_s: when the oldest message not yet in a closed chunk was queued; a chunk
        # is closed once it is flush_interval_s old, so a kill loses at most about that.
        # When behind (a backlog of old messages), flush no more often than every quarter
        # interval: a flush per message would only fall further behind.
        oldest_s: float | None = None
        last_flush_s = time.monotonic()
        spacing_s = self._flush_interval_s / 4
        stop = False
        while not stop:
            self._wake.wait(self._poll_s)
            self._wake.clear()
            try:
                done = done_bytes = 0
                while True:
                    try:
                        item = self._queue.get_nowait()
                    except queue.Empty:
                        break
                    if item is _STOP:
                        stop = True
                        break
                    if oldest_s is None:
                        oldest_s = item.queued_s
                    if self._error is None:
                        try:
                            self._write(item)
                            self._messages += 1
                        except (ValueError, TypeError, OverflowError) as err:
                            # one message that cannot be encoded: count it, keep logging
                            self._failed += 1
                            self._failure = f"{item.kind}: {type(err).__name__}: {err}"
                    done += 1
                    done_bytes += item.nbytes
                    if done >= 256 or done_bytes:
                        self._release(done, done_bytes)
                        done = done_bytes = 0
                    now = time.monotonic()
                    if (now - oldest_s >= self._flush_interval_s
                            and now - last_flush_s >= spacing_s):
                        break
                self._release(done, done_bytes)
                now = time.monotonic()
                if oldest_s is not None and (stop or (
                        now - oldest_s >= self._flush_interval_s
                        and now - last_flush_s >= spacing_s)):
                    self._flush()
                    last_flush_s = time.monotonic()
                    self._max_unflushed_age_s = max(self._max_unflushed_age_s,
                                                    last_flush_s - oldest_s)
                    oldest_s = None
            except Exception as err:  # disk full, closed folder: stop writing
                self._error = err
                oldest_s = None
                self._release(0, 0)

    def _release(self, done: int, done_bytes: int) -> None:
        """Give back queue room for `done` written messages and wake blocked callers."""
        with self._lock:
            self._pending -= done
            self._pending_image_bytes -= done_bytes
            self._space.notify_all()

    def _flush(self) -> None:
        if self._writer is None or self._error is not None:
            return
        self._writer.flush()  # ends the chunk and writes it out
        if self._fsync and self._sync_fd is not None:
            os.fsync(self._sync_fd)  # on Linux fsync covers the file, whichever descriptor
        self._flushes += 1

    def _finish(self) -> None:
        try:
            if self._writer is not None:
                if self._error is None:
                    self._writer.write_metadata(CLOSE_METADATA_NAME, {
                        "messages": str(self._messages), "dropped": str(self._dropped),
                        "failed": str(self._failed), "failure": self._failure})
                self._writer.close()
                if self._sync_fd is not None:
                    if self._fsync:
                        os.fsync(self._sync_fd)
                    os.close(self._sync_fd)
                    self._sync_fd = None
        except Exception as err:
            self._error = self._error or err
        finally:
            if self._server is not None:
                self._server.stop()
                self._server = None

    def _checked(self, kind: str, obj: Any) -> Any:
        """Refuse (ValueError: counted in `failed`) a sample the reader would refuse: one
        bad field written would end every later read of the log at that message."""
        for name, want in _FIELD_TYPES[kind]:
            value = getattr(obj, name)
            if not _is_type(value, want):
                raise ValueError(f"{type(obj).__name__}.{name} = {value!r} is not {want}")
        return obj

    def _log_json(self, topic: str, log_time_ns: int, obj: Any) -> None:
        # the channel's base: the Python wrapper only re-checks the type of bytes we built
        self._json[topic].base.log(_json_bytes(obj), log_time_ns, None)

    def _write(self, item: _Item) -> None:
        k, t, p = item.kind, item.log_time_ns, item.payload
        if k == "gps":
            self._log_json(TOPIC_GPS, t, self._checked(k, p))
            self._fg_gps.log(_gps_fix_message(p, self._stamp_ns(p.t_s)), log_time=t)
        elif k == "compass":
            self._log_json(TOPIC_COMPASS, t, self._checked(k, p))
        elif k == "encoders":
            self._log_json(TOPIC_ENCODERS, t, self._checked(k, p))
        elif k == "tick":
            self._log_json(TOPIC_TICK, t, self._checked(k, p))
        elif k == "command":
            self._checked(k, p.command)
            self._log_json(TOPIC_COMMAND, t, {"t_s": p.t_s, "left": p.command.left,
                                              "right": p.command.right})
        elif k == "waypoints":
            self._log_json(TOPIC_WAYPOINTS, t, p)
        elif k == "capture":
            t_s, index, fmt, data = p
            if isinstance(data, np.ndarray):
                data = _encode_png(data, self._png_params)
            stamp = self._stamp_ns(t_s)
            self._capture_stamp_ns[index] = stamp
            self._fg_image.log(fm.CompressedImage(timestamp=_ts(stamp), frame_id=CAMERA_FRAME,
                                                  data=data, format=fmt), log_time=t)
            self._log_json(TOPIC_CAPTURE, t, {"t_s": t_s, "index": index, "format": fmt,
                                              "bytes": len(data)})
        elif k == "pose":
            pose = self._checked(k, p.pose)
            if pose.covariance.shape != (3, 3):
                raise ValueError(f"pose covariance of shape {pose.covariance.shape}, not 3x3")
            self._log_json(TOPIC_POSE, t, {"t_s": pose.t_s, "x_m": pose.x_m, "y_m": pose.y_m,
                                           "yaw_rad": pose.yaw_rad,
                                           "covariance": pose.covariance.tolist(),
                                           "source": p.source})
            # /pose and /tf are for the eye: at most 10 Hz (every pose is in /avloc/pose)
            if abs(pose.t_s - self._last_view_pose_t_s) < _VIEW_POSE_PERIOD_S:
                return
            self._last_view_pose_t_s = pose.t_s
            stamp = _ts(self._stamp_ns(pose.t_s))
            position = fm.Vector3(x=_finite(pose.x_m), y=_finite(pose.y_m), z=0.0)
            orientation = _yaw_quaternion(pose.yaw_rad)
            self._fg_pose.log(fm.PoseInFrame(timestamp=stamp, frame_id=WORLD_FRAME,
                                             pose=fm.Pose(position=position,
                                                          orientation=orientation)),
                              log_time=t)
            self._fg_tf.log(fm.FrameTransform(timestamp=stamp, parent_frame_id=WORLD_FRAME,
                                              child_frame_id=BODY_FRAME, translation=position,
                                              rotation=orientation), log_time=t)
        elif k == "detection":
            self._log_json(TOPIC_DETECTION, t, {
                "t_s": p.t_s, "capture_index": p.capture_index, "detector": p.result.detector,
                "candidates": [c.to_dict() for c in p.result.candidates]})
            stamp = self._capture_stamp_ns.get(p.capture_index, self._stamp_ns(p.t_s))
            self._fg_det.log(_annotations(p.result, stamp), log_time=t)
        elif k == "locate":
            self._log_json(TOPIC_LOCATE, t, {"t_s": p.t_s, "result": p.result})
            fix = _target_fix(p.result, self._stamp_ns(p.t_s))
            if fix is not None:
                self._fg_target.log(fix, log_time=t)
        elif k == "state":
            self._log_json(TOPIC_STATE, t, p)
            self._fg_state.log(fm.Log(timestamp=_ts(self._stamp_ns(p.t_s)),
                                      level=fm.LogLevel.Info, name="avloc.mission",
                                      message=f"{p.state}: {p.reason}" if p.reason
                                      else p.state), log_time=t)
        elif k == "event":
            self._log_json(TOPIC_EVENT, t, p)
        elif k == "attach":
            name, data, media_type = p
            if self._writer is not None:
                self._writer.attach(log_time=t, create_time=t, name=name,
                                    media_type=media_type, data=data)
        else:  # pragma: no cover - every kind above is produced by a log_* method
            raise AssertionError(f"unknown log item {k}")


def foxglove_layout() -> str:
    """A Foxglove layout for a run: the map (GPS path, target), the captures with the
    detections drawn on them, the state changes, and the fused pose over time."""
    import foxglove.layouts as fl

    def split(direction: str, *panels: Any) -> Any:
        return fl.SplitContainer(direction=direction,  # type: ignore[arg-type]
                                 items=[fl.SplitItem(content=p) for p in panels])

    image = fl.ImagePanel(title="captures", config=fl.ImageConfig(image_mode=fl.ImageModeConfig(
        image_topic=FG_IMAGE, annotations={FG_DETECTIONS: fl.ImageAnnotationSettings(
            visible=True)})))
    mapped = fl.MapPanel(title="path and target", config=fl.MapConfig(follow_topic=FG_GPS))
    states = fl.LogPanel(title="mission state", config=fl.LogConfig(topic_to_render=FG_STATE))
    pose = fl.PlotPanel(title="fused pose (m, local ENU)", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f"{TOPIC_POSE}.x_m", label="x (east)"),
        fl.PlotSeries(value=f"{TOPIC_POSE}.y_m", label="y (north)")]))
    layout = fl.Layout(content=split("column", split("row", mapped, image),
                                     split("row", states, pose)))
    return layout.to_json()


_REAL, _INTEGER, _BOOL_T, _OPT_REAL = "a number", "an integer", "a boolean", "a number or None"
_FIELD_TYPES: dict[str, tuple[tuple[str, str], ...]] = {
    "gps": (("t_s", _REAL), ("lat_deg", _REAL), ("lon_deg", _REAL), ("alt_m", _REAL),
            ("quality", _INTEGER), ("num_satellites", _INTEGER), ("hdop", _OPT_REAL),
            ("sigma_e_m", _OPT_REAL), ("sigma_n_m", _OPT_REAL), ("utc_s", _OPT_REAL)),
    "compass": (("t_s", _REAL), ("heading_deg", _REAL), ("is_true", _BOOL_T)),
    "encoders": (("t_s", _REAL), ("left_counts", _INTEGER), ("right_counts", _INTEGER)),
    "tick": (("t_s", _REAL),),
    "command": (("left", _REAL), ("right", _REAL)),
    "pose": (("t_s", _REAL), ("x_m", _REAL), ("y_m", _REAL), ("yaw_rad", _REAL)),
}


def _is_type(value: Any, want: str) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return want == _BOOL_T
    if want == _INTEGER:
        return isinstance(value, numbers.Integral)
    if want == _OPT_REAL and value is None:
        return True
    return want in (_REAL, _OPT_REAL) and isinstance(value, numbers.Real)


def _encode_png(image: np.ndarray, params: list[int]) -> bytes:
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, params[1]])
    if not ok:
        raise ValueError(f"cannot encode a {image.shape} {image.dtype} image as PNG")
    return buf.tobytes()


def _ts(stamp_ns: int):
    return fm.Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)


def _finite(x: float) -> float:
    return float(x) if math.isfinite(x) else 0.0


def _yaw_quaternion(yaw_rad: float):
    """Rotation about ENU +z by yaw (CCW from East, the internal yaw of DESIGN.md)."""
    half = 0.5 * _finite(yaw_rad)
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


def _gps_fix_message(fix: GpsFix, stamp_ns: int):
    if fix.sigma_e_m is not None and fix.sigma_n_m is not None:
        var_e, var_n = float(fix.sigma_e_m) ** 2, float(fix.sigma_n_m) ** 2
        # ENU row-major; the receiver gives no vertical sigma: mark it approximated.
        cov = [var_e, 0.0, 0.0, 0.0, var_n, 0.0, 0.0, 0.0, max(var_e, var_n)]
        kind = fm.LocationFixPositionCovarianceType.Approximated
    else:
        cov = [0.0] * 9
        kind = fm.LocationFixPositionCovarianceType.Unknown
    return fm.LocationFix(timestamp=_ts(stamp_ns), frame_id="gps",
                       latitude=_finite(fix.lat_deg), longitude=_finite(fix.lon_deg),
                       altitude=_finite(fix.alt_m), position_covariance=cov,
                       position_covariance_type=kind)


def _target_fix(result: Mapping[str, Any], stamp_ns: int):
    lat, lon = result.get("latitude"), result.get("longitude")
    if not isinstance(lat, (int, float)) or not isinstance(lon, (int, float)):
        return None
    try:
        cov = [float(c) for row in result["covariance_enu"] for c in row]
    except (KeyError, TypeError, ValueError):
        cov = []
    known = len(cov) == 9
    return fm.LocationFix(timestamp=_ts(stamp_ns), frame_id="target", latitude=float(lat),
                       longitude=float(lon), altitude=float(result.get("up", 0.0) or 0.0),
                       position_covariance=cov if known else [0.0] * 9,
                       position_covariance_type=(fm.LocationFixPositionCovarianceType.Known
                                                 if known else
                                                 fm.LocationFixPositionCovarianceType.Unknown))


def _annotations(result: DetectionResult, stamp_ns: int):
    green = fm.Color(r=0.1, g=0.9, b=0.2, a=1.0)
    stamp = _ts(stamp_ns)
    circles, points, texts = [], [], []
    for rank, det in enumerate(result.candidates):
        cu, cv = float(det.center_px[0]), float(det.center_px[1])
        circles.append(fm.CircleAnnotation(timestamp=stamp, position=fm.Point2(x=cu, y=cv),
                                           diameter=float(det.diameter_px), thickness=2.0,
                                           outline_color=green))
        x0, y0, x1, y1 = (float(b) for b in det.bbox)
        points.append(fm.PointsAnnotation(
            timestamp=stamp, type=fm.PointsAnnotationType.LineLoop, thickness=1.0,
            outline_color=green, points=[fm.Point2(x=x0, y=y0), fm.Point2(x=x1, y=y0),
                                         fm.Point2(x=x1, y=y1), fm.Point2(x=x0, y=y1)]))
        texts.append(fm.TextAnnotation(timestamp=stamp, position=fm.Point2(x=x0, y=y0 - 4.0),
                                       text=f"#{rank} {det.score:.2f}", font_size=14.0,
                                       text_color=green))
    return fm.ImageAnnotations(timestamp=stamp, circles=circles, points=points, texts=texts)


# --------------------------------------------------------------------------------------
# Reader

_MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_ATTACHMENT, _OP_METADATA, _OP_DATA_END = 0x06, 0x09, 0x0C, 0x0F
_MAX_CHUNK_BYTES = 512 << 20
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")
_CHANNEL_ID = struct.Struct("<H")
_JSON = json.JSONDecoder()  # json.loads without its per-call encoding detection


class _Bad(Exception):
    """Damage found inside one record (turned into RunLogError with the record's offset)."""


def log_path(path: str | Path) -> Path:
    """`run_dir/log.mcap` for a run folder, or the file itself."""
    p = Path(path)
    return p / LOG_NAME if p.is_dir() else p


def read_run(path: str | Path, kinds: Sequence[str] | None = None) -> RunContents:
    """Read a whole log (a run folder or a .mcap). Damage does not raise: see `.damage`.

    A missing or unreadable file raises RunLogError (offset 0).
    """
    reader = RunReader(log_path(path), kinds)
    records = list(reader.iter_records())
    return RunContents(reader.path, reader.metadata, records, reader.attachments,
                       reader.damage, reader.closed_cleanly)


def iter_run(path: str | Path, kinds: Sequence[str] | None = None,
             strict: bool = True) -> Iterator[LogRecord]:
    """Stream the records in log-time order; at damage, raise RunLogError (strict) or stop."""
    reader = RunReader(log_path(path), kinds)
    yield from reader.iter_records()
    if strict and reader.damage is not None:
        raise reader.damage


def read_metadata(path: str | Path) -> dict[str, str]:
    """The `avloc` metadata (format_version, utc_start_ns, and what the run stored)."""
    reader = RunReader(log_path(path), kinds=())
    for _ in reader.iter_records():
        pass
    if not reader.metadata and reader.damage is not None:
        raise reader.damage
    return reader.metadata


class RunReader:
    """Streams a log: iterate for the records (log-time order), then look at `damage`.

    `metadata` fills as the file is read (it comes first in an avloc log); `damage` is None
    after a complete read of an intact, cleanly closed log.
    """

    def __init__(self, path: str | Path, kinds: Sequence[str] | None = None) -> None:
        self.path = log_path(path)
        self.kinds = None if kinds is None else frozenset(kinds)
        self.metadata: dict[str, str] = {}
        self.attachments: dict[str, bytes] = {}
        self.damage: RunLogError | None = None
        self.closed_cleanly = False
        self._schemas: dict[int, tuple[str, str, bytes]] = {}
        self._channels: dict[int, tuple[str, str, int]] = {}
        # channel id -> whether its messages are decoded (`kinds`); filled with _channels
        self._wanted: dict[int, bool] = {}
        self._image_decoders: dict[int, Callable[[bytes], Any]] = {}
        self._pending_image: tuple[int, bytes, str] | None = None
        self._last_log_time = -1
        self._meta_names: set[str] = set()

    def __iter__(self) -> Iterator[LogRecord]:
        return self.iter_records()

    def iter_records(self) -> Iterator[LogRecord]:
        try:
            f = open(self.path, "rb")  # noqa: SIM115 - closed in finally
        except OSError as err:
            raise RunLogError(self.path, 0, f"cannot open the run log: {err.strerror}") from None
        try:
            size = os.fstat(f.fileno()).st_size
            yield from self._records(f, size)
        finally:
            f.close()

    def _fail(self, offset: int, reason: str, truncated: bool = False) -> None:
        self.damage = RunLogError(self.path, offset, reason, truncated)

    def _records(self, f: io.BufferedReader, size: int) -> Iterator[LogRecord]:
        magic = f.read(8)
        if magic != _MAGIC:
            short = len(magic) < 8 and _MAGIC.startswith(magic)
            self._fail(0, "the log is empty or ends inside the MCAP magic" if short
                       else "not an MCAP file (bad magic)", truncated=short)
            return
        offset = 8
        seen_header = False
        while True:
            head = f.read(9)
            if len(head) < 9:
                self._fail(offset, "the log ends without a footer (the writer did not close:"
                           " crash or kill)" if not head else "the log ends inside a record",
                           truncated=True)
                return
            opcode, length = struct.unpack("<BQ", head)
            if length > size - offset - 9:
                self._fail(offset, f"record 0x{opcode:02x} of {length} bytes runs past the end"
                           f" of the file ({size} bytes): truncated", truncated=True)
                return
            body = f.read(length)
            if len(body) < length:
                self._fail(offset, "the log ends inside a record", truncated=True)
                return
            try:
                if not seen_header:
                    if opcode != _OP_HEADER:
                        raise _Bad("the first record is not an MCAP header")
                    seen_header = True
                elif opcode == _OP_FOOTER:
                    if f.read(8) != _MAGIC:
                        self._fail(offset + 9 + length, "the closing MCAP magic is missing "
                                   "(truncated after the footer)", truncated=True)
                        return
                    self.closed_cleanly = CLOSE_METADATA_NAME in self._meta_names
                    return
                else:
                    yield from self._top_level(opcode, body)
            except _Bad as err:
                self._fail(offset, str(err))
                return
            except Exception as err:  # any parse failure of a damaged record
                self._fail(offset, f"damaged record 0x{opcode:02x}: "
                           f"{type(err).__name__}: {err}"[:300])
                return
            offset += 9 + length

    def _top_level(self, opcode: int, body: bytes) -> Iterator[LogRecord]:
        if opcode in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
            rec = self._inner(opcode, body)
            if rec is not None:
                yield rec
        elif opcode == _OP_CHUNK:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
            data = _decompress(chunk)
            pos, end = 0, len(data)
            view = memoryview(data)
            wanted, meta = self._wanted, bool(self.metadata)
            while pos < end:
                if end - pos < 9:
                    raise _Bad("a chunk ends inside a record header")
                op, ln = _RECORD_HEAD.unpack_from(data, pos)
                if ln > end - pos - 9:
                    raise _Bad("a record runs past the end of its chunk")
                # A message of a kind not asked for is skipped here, undecoded (the same
                # checks as _inner's before it skips: length, metadata, known channel).
                if op == _OP_MESSAGE and ln >= 22 and meta and wanted.get(
                        _CHANNEL_ID.unpack_from(data, pos + 9)[0]) is False:
                    pos += 9 + ln
                    continue
                rec = self._inner(op, view[pos + 9:pos + 9 + ln])
                if rec is not None:
                    yield rec
                pos += 9 + ln
        elif opcode == _OP_METADATA:
            meta = Metadata.read(ReadDataStream(io.BytesIO(body)))
            if not isinstance(meta.metadata, dict):
                raise _Bad("bad metadata record")
            self._meta_names.add(meta.name)
            if meta.name == METADATA_NAME:
                version = meta.metadata.get("format_version", "")
                if not version.isdigit():
                    raise _Bad(f"metadata: format_version {version!r} is not a number")
                if int(version) > FORMAT_VERSION:
                    raise _Bad(f"format_version {version} is newer than this avloc reads "
                               f"({FORMAT_VERSION}): update avloc")
                self.metadata.update(meta.metadata)
        elif opcode == _OP_ATTACHMENT:
            if len(body) < 4 or zlib.crc32(body[:-4]) != struct.unpack("<I", body[-4:])[0]:
                crc = struct.unpack("<I", body[-4:])[0] if len(body) >= 4 else None
                if crc != 0:
                    raise _Bad("attachment CRC mismatch")
            att = Attachment.read(ReadDataStream(io.BytesIO(body)))
            self.attachments[att.name] = att.data
        # other records (indexes, statistics, summary, data end) carry nothing new

    def _inner(self, opcode: int, body: bytes | memoryview) -> LogRecord | None:
        if opcode == _OP_SCHEMA:
            s = Schema.read(ReadDataStream(io.BytesIO(body)))
            self._schemas[s.id] = (s.name, s.encoding, s.data)
        elif opcode == _OP_CHANNEL:
            c = Channel.read(ReadDataStream(io.BytesIO(body)))
            self._channels[c.id] = (c.topic, c.message_encoding, c.schema_id)
            kind = "capture" if c.topic == FG_IMAGE else _KIND_OF_TOPIC.get(c.topic)
            self._wanted[c.id] = kind is not None and (self.kinds is None
                                                       or kind in self.kinds)
        elif opcode == _OP_MESSAGE:
            if len(body) < 22:
                raise _Bad("a message record is too short")
            if not self.metadata:
                raise _Bad("a message before the avloc metadata: not an avloc run log")
            # Message: channel u16, sequence u32, log_time u64, publish_time u64, data
            channel_id, _, log_time, _ = _MESSAGE_HEAD.unpack_from(body)
            return self._message(channel_id, log_time, body[22:])
        return None

    def _message(self, channel_id: int, log_time: int, data: bytes | memoryview
                 ) -> LogRecord | None:
        if channel_id not in self._channels:
            raise _Bad(f"a message on unknown channel {channel_id}")
        topic, _, schema_id = self._channels[channel_id]
        if topic == FG_IMAGE:
            if self.kinds is not None and "capture" not in self.kinds:
                return None
            self._pending_image = (log_time, *self._decode_image(channel_id, schema_id,
                                                                  bytes(data)))
            return None
        kind = _KIND_OF_TOPIC.get(topic)
        if kind is None or (self.kinds is not None and kind not in self.kinds):
            return None
        if log_time < self._last_log_time:
            raise _Bad(f"log time goes backwards on {topic}")
        self._last_log_time = log_time
        try:
            obj = _JSON.decode(str(data, "utf-8"))
        except (ValueError, UnicodeDecodeError) as err:
            raise _Bad(f"{topic}: the message is not JSON ({err})") from None
        if not isinstance(obj, dict):
            raise _Bad(f"{topic}: the message is not a JSON object")
        try:
            value = _DECODERS[kind](obj, self)
        except (KeyError, TypeError, ValueError, IndexError) as err:
            raise _Bad(f"{topic}: {err}") from None
        if kind == "capture":
            self._pending_image = None
        return LogRecord(kind, log_time, value)

    def _decode_image(self, channel_id: int, schema_id: int, data: bytes) -> tuple[bytes, str]:
        dec = self._image_decoders.get(channel_id)
        if dec is None:
            from mcap_protobuf.decoder import DecoderFactory

            if schema_id not in self._schemas:
                raise _Bad(f"{FG_IMAGE}: its schema is missing")
            name, encoding, sdata = self._schemas[schema_id]
            if name != "foxglove.CompressedImage" or encoding != "protobuf":
                raise _Bad(f"{FG_IMAGE}: schema {name!r} ({encoding}) is not "
                           "foxglove.CompressedImage")
            dec = DecoderFactory().decoder_for(
                "protobuf", Schema(id=schema_id, data=sdata, encoding=encoding, name=name))
            if dec is None:
                raise _Bad(f"{FG_IMAGE}: no decoder for its schema")
            self._image_decoders[channel_id] = dec
        msg = dec(data)
        return bytes(msg.data), str(msg.format)


def _decompress(chunk: Any) -> bytes:
    expected = int(chunk.uncompressed_size)
    if expected > _MAX_CHUNK_BYTES:
        raise _Bad(f"a chunk claims {expected} bytes uncompressed (corrupt header)")
    if chunk.compression == "zstd":
        with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data)) as r:
            data = r.read(expected + 1)
    elif chunk.compression == "lz4":
        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=expected + 1)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise _Bad(f"unknown chunk compression {chunk.compression!r}")
    if len(data) != expected:
        raise _Bad(f"a chunk decompresses to {len(data)} bytes, its header says {expected}")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise _Bad("chunk CRC mismatch (corrupt data)")
    return data


# ---- typed decoding ----------------------------------------------------------------


def _num(obj: Mapping[str, Any], key: str, optional: bool = False) -> float | None:
    if key not in obj:
        raise KeyError(f"missing field {key!r}")
    v = obj[key]
    if v is None and optional:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError(f"field {key!r} is not a number ({type(v).__name__})")
    return float(v)


def _float(obj: Mapping[str, Any], key: str) -> float:
    v = _num(obj, key)
    assert v is not None
    return v


def _int(obj: Mapping[str, Any], key: str) -> int:
    if key not in obj:
        raise KeyError(f"missing field {key!r}")
    v = obj[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError(f"field {key!r} is not an integer")
    return v


def _str(obj: Mapping[str, Any], key: str, default: str | None = None) -> str:
    if key not in obj and default is not None:
        return default
    if key not in obj:
        raise KeyError(f"missing field {key!r}")
    v = obj[key]
    if not isinstance(v, str):
        raise TypeError(f"field {key!r} is not a string")
    return v


def _bool(obj: Mapping[str, Any], key: str, default: bool) -> bool:
    v = obj.get(key, default)
    if not isinstance(v, bool):
        raise TypeError(f"field {key!r} is not a boolean")
    return v


def _numbers(v: Any, n: int | None, what: str) -> list[float]:
    if not isinstance(v, list) or (n is not None and len(v) != n):
        raise TypeError(f"{what} is not a list of {n if n is not None else ''} numbers")
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise TypeError(f"{what} holds a non-number")
        out.append(float(x))
    return out


def _dec_gps(o: dict, _r: RunReader) -> GpsFix:
    return GpsFix(t_s=_float(o, "t_s"), lat_deg=_float(o, "lat_deg"),
                  lon_deg=_float(o, "lon_deg"), alt_m=_float(o, "alt_m"),
                  quality=_int(o, "quality"), num_satellites=_int(o, "num_satellites"),
                  hdop=_num(o, "hdop", True), sigma_e_m=_num(o, "sigma_e_m", True),
                  sigma_n_m=_num(o, "sigma_n_m", True), utc_s=_num(o, "utc_s", True))


def _dec_compass(o: dict, _r: RunReader) -> CompassReading:
    return CompassReading(t_s=_float(o, "t_s"), heading_deg=_float(o, "heading_deg"),
                          is_true=_bool(o, "is_true", False))


def _dec_encoders(o: dict, _r: RunReader) -> EncoderReading:
    return EncoderReading(t_s=_float(o, "t_s"), left_counts=_int(o, "left_counts"),
                          right_counts=_int(o, "right_counts"))


def _dec_tick(o: dict, _r: RunReader) -> Tick:
    return Tick(_float(o, "t_s"))


def _dec_command(o: dict, _r: RunReader) -> Command:
    return Command(_float(o, "t_s"), WheelCommand(left=_float(o, "left"),
                                                  right=_float(o, "right")))


def _dec_waypoints(o: dict, _r: RunReader) -> Waypoints:
    wps = o.get("waypoints")
    if not isinstance(wps, list):
        raise TypeError("field 'waypoints' is not a list")
    route = tuple(tuple(_numbers(w, 2, "a waypoint")) for w in wps)
    return Waypoints(_float(o, "t_s"), route, _str(o, "reason", ""))  # type: ignore[arg-type]


def _dec_capture(o: dict, r: RunReader) -> Capture:
    pending = r._pending_image
    index = _int(o, "index")
    if pending is None:
        raise ValueError(f"capture {index} has no image before it")
    _, data, fmt = pending
    n = _int(o, "bytes")
    if n != len(data):
        raise ValueError(f"capture {index}: image of {len(data)} bytes, expected {n}")
    return Capture(_float(o, "t_s"), index, _str(o, "format", fmt), data)


def _dec_pose(o: dict, _r: RunReader) -> PoseLogged:
    cov = o.get("covariance")
    if not isinstance(cov, list) or len(cov) != 3:
        raise TypeError("field 'covariance' is not a 3x3 matrix")
    rows = [_numbers(row, 3, "a covariance row") for row in cov]
    pose = PoseEstimate(t_s=_float(o, "t_s"), x_m=_float(o, "x_m"), y_m=_float(o, "y_m"),
                        yaw_rad=_float(o, "yaw_rad"), covariance=np.array(rows, np.float64))
    return PoseLogged(pose, _str(o, "source", ""))


def _dec_detection(o: dict, _r: RunReader) -> DetectionLogged:
    cands = o.get("candidates")
    if not isinstance(cands, list):
        raise TypeError("field 'candidates' is not a list")
    dets = []
    for c in cands:
        if not isinstance(c, dict):
            raise TypeError("a candidate is not an object")
        axes = _numbers(c.get("axes_px"), 2, "axes_px")
        bbox = _numbers(c.get("bbox"), 4, "bbox")
        # number fields Detection gained later (e.g. diameter_sigma_px), when logged
        extra = {name: _float(c, name) for name in _DETECTION_EXTRA_NUMBERS if name in c}
        dets.append(Detection(**extra,
            center_px=np.array(_numbers(c.get("center_px"), 2, "center_px")),
            diameter_px=_float(c, "diameter_px"), axes_px=(axes[0], axes[1]),
            angle_deg=_float(c, "angle_deg"), score=_float(c, "score"),
            bbox=(bbox[0], bbox[1], bbox[2], bbox[3]),
            ellipse_center_px=np.array(_numbers(c.get("ellipse_center_px"), 2,
                                                "ellipse_center_px")),
            center_method=_str(c, "center_method")))
    return DetectionLogged(_float(o, "t_s"), _int(o, "capture_index"),
                           DetectionResult(detector=_str(o, "detector", ""),
                                           candidates=tuple(dets)))


_DETECTION_BASE = frozenset({"center_px", "diameter_px", "axes_px", "angle_deg", "score",
                             "bbox", "ellipse_center_px", "center_method"})
_DETECTION_EXTRA_NUMBERS = tuple(
    f.name for f in fields(Detection) if f.name not in _DETECTION_BASE
    and f.type in ("float", float))


def _dec_locate(o: dict, _r: RunReader) -> LocateLogged:
    res = o.get("result")
    if not isinstance(res, dict):
        raise TypeError("field 'result' is not an object")
    return LocateLogged(_float(o, "t_s"), res)


def _dec_state(o: dict, _r: RunReader) -> StateChange:
    return StateChange(_float(o, "t_s"), _str(o, "state"), _str(o, "reason", ""))


def _dec_event(o: dict, _r: RunReader) -> Event:
    return Event(_float(o, "t_s"), _str(o, "name"), o.get("data"))


_DECODERS: dict[str, Callable[[dict, RunReader], Any]] = {
    "gps": _dec_gps, "compass": _dec_compass, "encoders": _dec_encoders,
    "tick": _dec_tick, "command": _dec_command, "waypoints": _dec_waypoints,
    "capture": _dec_capture,
    "pose": _dec_pose, "detection": _dec_detection, "locate": _dec_locate,
    "state": _dec_state, "event": _dec_event,
}
_KIND_OF_TOPIC: dict[str, str] = {
    TOPIC_GPS: "gps", TOPIC_COMPASS: "compass", TOPIC_ENCODERS: "encoders",
    TOPIC_TICK: "tick", TOPIC_COMMAND: "command", TOPIC_WAYPOINTS: "waypoints",
    TOPIC_CAPTURE: "capture",
    TOPIC_POSE: "pose", TOPIC_DETECTION: "detection", TOPIC_LOCATE: "locate",
    TOPIC_STATE: "state", TOPIC_EVENT: "event",
}


# --------------------------------------------------------------------------------------
# Measurements for the mission benchmark (tools/ prints them; no timing asserted in tests)


def measure_write_rate(run_dir: str | Path, sim_seconds: float = 30.0, *,
                       encoder_hz: float = 50.0, compass_hz: float = 50.0,
                       gps_hz: float = 2.0, control_hz: float = 50.0, frame_hz: float = 1.0,
                       frame_shape: tuple[int, ...] = (480, 640), seed: int = 0,
                       real_time: bool = False) -> dict[str, Any]:
    """Log `sim_seconds` of a run's traffic, as fast as the caller can (or `real_time`).

    Per simulated second: encoders, compass and GPS at their rates, a tick, a pose and a
    command per control step, and frames (PNG-encoded by the writer thread). Reports the
    caller's cost per call (what the control loop pays), the writer's sustained rate and
    how many times real time that is, and the oldest a message got before it was on disk
    (with `real_time`, what a SIGKILL would lose at the sensors' true rates).
    """
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:frame_shape[0], 0:frame_shape[1]]
    base = (96 + 64 * np.sin(xx / 37.0) * np.cos(yy / 23.0)).astype(np.float64)
    events: list[tuple[float, int, str]] = []
    for name, hz in (("enc", encoder_hz), ("compass", compass_hz), ("gps", gps_hz),
                     ("control", control_hz), ("frame", frame_hz)):
        if hz > 0:
            n = int(sim_seconds * hz)
            events += [(i / hz, i, name) for i in range(n)]
    events.sort()
    clock = [0.0]
    cost_s: list[float] = []
    perf = time.perf_counter
    t_start = perf()
    log = RunLog.open(run_dir, {"benchmark": "write_rate"}, clock=lambda: clock[0])
    calls = 0
    for t, i, name in events:
        clock[0] = t
        if real_time:
            ahead_s = t_start + t - perf()
            if ahead_s > 0:
                time.sleep(ahead_s)
        if name == "frame":
            noisy = base + rng.normal(0.0, 4.0, base.shape)
            frame = np.clip(noisy, 0, 255).astype(np.uint8)
            t0 = perf()
            log.log_capture(t, frame)
            cost_s.append(perf() - t0)
            calls += 1
            continue
        t0 = perf()
        if name == "enc":
            log.log_encoders(EncoderReading(t, 37 * i, 41 * i))
        elif name == "compass":
            log.log_compass(CompassReading(t, (0.37 * i) % 360.0))
        elif name == "gps":
            log.log_gps(GpsFix(t, 45.0 + 1e-7 * i, 7.0, 120.0, 1, 9, 0.9, 0.45, 0.4))
        else:
            log.log_tick(t)
            log.log_pose(PoseEstimate(t, 0.01 * i, 0.02 * i, 0.001 * i, np.eye(3) * 0.01))
            log.log_command(WheelCommand(0.5, 0.45), t)
        cost_s.append(perf() - t0)
        calls += 3 if name == "control" else 1
    t_enqueued = perf()
    stats = log.close()
    t_done = perf()
    wall_s = t_done - t_start
    costs = np.array(cost_s) * 1e6
    sensor_rate = encoder_hz + compass_hz + gps_hz + 3 * control_hz + frame_hz
    return {
        "sim_seconds": sim_seconds,
        "real_time": real_time,
        "messages": stats.messages,
        "dropped": stats.dropped,
        "required_msgs_per_s": sensor_rate,
        "written_msgs_per_s": stats.messages / wall_s,
        "multiple_of_real_time": sim_seconds / wall_s,
        "bytes": stats.bytes_written,
        "mb_per_s": stats.bytes_written / wall_s / 1e6,
        "caller_us_median": float(np.median(costs)),
        "caller_us_p99": float(np.percentile(costs, 99)),
        "caller_us_max": float(costs.max()),
        "enqueue_wall_s": t_enqueued - t_start,
        "drain_after_close_s": t_done - t_enqueued,
        "flushes": stats.flushes,
        "max_unflushed_age_s": stats.max_unflushed_age_s,
    }


_KILL_CHILD = """
import sys, time
from nav.samples import CompassReading, EncoderReading, GpsFix
from robot.runlog import RunLog
log = RunLog.open(sys.argv[1], {"child": "1"}, clock=time.monotonic)
t0 = time.monotonic()
i = 0
while True:  # 50 Hz encoders and compass, 2 Hz GPS, in real time, until killed
    t = time.monotonic()
    log.log_encoders(EncoderReading(t, i, 2 * i))
    log.log_compass(CompassReading(t, (i * 0.5) % 360.0))
    if i % 25 == 0:
        log.log_gps(GpsFix(t, 45.0 + i * 1e-7, 7.0, sigma_e_m=0.4, sigma_n_m=0.4))
    print(repr(t), flush=True)
    i += 1
    time.sleep(max(0.0, t0 + i * 0.02 - time.monotonic()))
"""


def measure_kill_loss(run_dir: str | Path, run_for_s: float = 2.5,
                      timeout_s: float = 60.0) -> dict[str, Any]:
    """SIGKILL a process logging 50 Hz sensors in real time; how much of its log survives.

    The child prints each sample's time once logged; after `run_for_s` of samples it is
    killed, and `lost_s` is the last printed time minus the last encoder time read back.
    """
    import signal
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([sys.executable, "-c", _KILL_CHILD, str(run_dir)], cwd=root,
                            stdout=subprocess.PIPE, text=True)
    printed: list[float] = []
    try:
        deadline = time.monotonic() + timeout_s
        assert proc.stdout is not None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            printed.append(float(line))
            if printed[-1] - printed[0] >= run_for_s:
                break
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(10)
        if proc.stdout is not None:
            proc.stdout.close()
    contents = read_run(run_dir)
    enc = contents.of_kind("encoders")
    return {
        "samples_logged": len(printed),
        "samples_read": len(enc),
        "logged_s": printed[-1] - printed[0] if printed else 0.0,
        "lost_s": (printed[-1] - enc[-1].t_s) if printed and enc else float("inf"),
        "counts_contiguous": [r.left_counts for r in enc] == list(range(len(enc))),
        "damage": None if contents.damage is None else str(contents.damage),
        "truncated": bool(contents.damage is not None and contents.damage.truncated),
        "metadata": contents.metadata,
    }
