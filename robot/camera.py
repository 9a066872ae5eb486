"""Camera sources behind robot.interfaces.CameraSource: streams, files, folders, simulation.

- `StreamCamera`: OpenCV VideoCapture on a device index, a video file, or an RTSP or
  HTTP(S) MJPEG URL (the thesis's Axis camera served MJPEG over HTTP). A live source is
  read by a grabber thread that keeps only the newest frame and the moment it arrived;
  `capture()` waits for a frame that arrived AFTER the call, so a frame buffered while the
  robot was elsewhere can never be returned (it would silently corrupt the
  triangulation). A stream that stops delivering is an error after `timeout_s`; the
  grabber reopens it with back-off, so the stream can come back. A video file is read
  frame by frame instead (a file has no "now").
- `MjpegCamera`: an HTTP(S) MJPEG stream read directly (the default for http URLs), so
  that the grabber can drain the socket and decode only the newest frame: frames that
  queued while the process was not scheduled are skipped, where OpenCV's reader would
  hand them out one by one as if just arrived (`avloc bench io` measures both).
- `FolderCamera`: the images of a folder in name order, one per capture.
- `SimulatedCamera`: vision.render draws the target from the simulated robot's pose
  through the camera mount (config/mount.yaml), stamped with the simulated time.

Every failure is a `CameraError` (an InputError, exit 2) with one line naming the camera.
"""

from __future__ import annotations

import base64
import contextlib
import math
import os
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from urllib.parse import unquote, urlsplit

import cv2
import numpy as np
from numpy.typing import NDArray

from config.errors import InputError
from nav.samples import PoseEstimate
from robot.interfaces import Frame
from vision.camera import CameraModel
from vision.pose import CameraMount, camera_pose
from vision.render import (
    RenderedFrame,
    SceneOptions,
    TargetPlacement,
    make_background,
    render_scene,
)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
STREAM_SCHEMES = ("http", "https", "rtsp", "rtsps")
DEFAULT_TIMEOUT_S = 2.0

# OpenCV and FFmpeg print their own warnings on a refused URL or a dropped stream; the
# one-line CameraError is the message for the user (set OPENCV_FFMPEG_LOGLEVEL to see
# FFmpeg's; -8 is AV_LOG_QUIET).
cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")


class CameraError(InputError):
    """A camera that cannot be opened, stalls or ends; the message names it."""


def monotonic_s() -> float:
    """The clock stamping real (non-simulated) frames."""
    return time.monotonic()


def _to_gray(image: NDArray[np.uint8], grayscale: bool) -> NDArray[np.uint8]:
    if grayscale and image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        return cv2.cvtColor(image, code)
    return image


def probe_url(url: str, timeout_s: float) -> None:
    """Raise CameraError unless the URL's host accepts a TCP connection in `timeout_s`:
    a precise one-line reason ("connection refused") instead of FFmpeg's noise."""
    parts = urlsplit(url)
    default_port = {"http": 80, "https": 443, "rtsp": 554, "rtsps": 322}[parts.scheme]
    try:
        port = parts.port or default_port
    except ValueError:
        raise CameraError(f"camera {url}: bad port in URL") from None
    if not parts.hostname:
        raise CameraError(f"camera {url}: no host in URL")
    try:
        with socket.create_connection((parts.hostname, port), timeout=timeout_s):
            pass
    except TimeoutError:
        raise CameraError(f"camera {url}: no answer from {parts.hostname}:{port} "
                          f"within {timeout_s:g} s") from None
    except OSError as err:
        reason = err.strerror or str(err)
        raise CameraError(f"camera {url}: cannot connect to {parts.hostname}:{port}: "
                          f"{reason}") from None


class _LiveSource:
    """What the stream readers share: the newest frame, and the wait for a fresh one."""

    name: str
    timeout_s: float
    _clock: Callable[[], float]
    _cond: threading.Condition
    _latest: Frame | None
    _closed: bool
    _failure: str | None

    def _wait_fresh(self, timeout_s: float | None) -> Frame:
        """The newest frame once one has arrived after this call (shared by the readers)."""
        timeout = self.timeout_s if timeout_s is None else float(timeout_s)
        t_request = self._clock()
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                if self._closed:
                    raise CameraError(f"camera {self.name}: closed")
                latest = self._latest
                if latest is not None and latest.t_s > t_request:
                    return latest
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    why = (self._failure or "stream stalled").removeprefix(
                        f"camera {self.name}: ")
                    raise CameraError(f"camera {self.name}: no new frame within "
                                      f"{timeout:g} s ({why})")
                self._cond.wait(remaining)

    def _set_failure(self, message: str) -> None:
        with self._cond:
            self._failure = message
            self._cond.notify_all()

    def _sleep_unless_closed(self, seconds: float) -> bool:
        with self._cond:
            self._cond.wait_for(lambda: self._closed, timeout=seconds)
            return self._closed


class StreamCamera(_LiveSource):
    """OpenCV VideoCapture source; see the module docstring for the freshness rule.

    `source`: a device index, a video file path, or an http(s)/rtsp URL.
    `timeout_s`: how long `capture()` waits for a fresh frame by default, and how long
    FFmpeg may block on one read (so a stalled stream never hangs the grabber).
    """

    def __init__(self, source: int | str, *, grayscale: bool = True,
                 timeout_s: float = DEFAULT_TIMEOUT_S, open_timeout_s: float = 5.0,
                 clock: Callable[[], float] = monotonic_s,
                 reconnect_backoff_s: tuple[float, float] = (0.2, 2.0)) -> None:
        if not (timeout_s > 0 and open_timeout_s > 0):
            raise CameraError(f"camera {source}: timeouts must be > 0")
        self.name = str(source)
        self.grayscale = grayscale
        self.timeout_s = float(timeout_s)
        self.open_timeout_s = float(open_timeout_s)
        self._clock = clock
        self._backoff = reconnect_backoff_s
        self._is_url = isinstance(source, str) and urlsplit(source).scheme in STREAM_SCHEMES
        self._source = source
        self._live = self._is_url or isinstance(source, int)
        self.frames_read = 0
        self.reconnects = 0
        self.frames_skipped = 0
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._closed = False
        self._failure: str | None = None  # why the stream is down right now
        self._cap = self._open()
        self._thread: threading.Thread | None = None
        if self._live:
            self._thread = threading.Thread(target=self._grab_loop, daemon=True,
                                            name=f"camera-grabber {self.name}")
            self._thread.start()

    # ---- opening ------------------------------------------------------------------------
    def _open(self) -> cv2.VideoCapture:
        source = self._source
        if self._is_url:
            assert isinstance(source, str)
            probe_url(source, self.open_timeout_s)
            params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(self.open_timeout_s * 1000),
                      cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(self.timeout_s * 1000)]
            cap = cv2.VideoCapture(source, cv2.CAP_FFMPEG, params)
        elif isinstance(source, int):
            cap = cv2.VideoCapture(source)
        else:
            if not Path(source).is_file():
                raise CameraError(f"camera {source}: no such file")
            cap = cv2.VideoCapture(source)
        if not cap.isOpened():
            cap.release()
            what = "stream" if self._is_url else ("device" if isinstance(source, int)
                                                   else "video file")
            raise CameraError(f"camera {self.name}: OpenCV cannot open the {what}")
        # Devices that honour it keep one frame queued instead of several: less to drain.
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        return cap

    # ---- grabber ------------------------------------------------------------------------
    def _grab_loop(self) -> None:
        backoff = self._backoff[0]
        cap: cv2.VideoCapture | None = self._cap
        # The first frame after each (re)connection may be one a server kept from before
        # (many re-send their last image to a new client): never trust it as fresh.
        skip = 1
        while True:
            with self._cond:
                if self._closed:
                    break
            if cap is None:
                try:
                    cap = self._open()
                    with self._cond:
                        self._cap = cap
                        self.reconnects += 1
                    backoff = self._backoff[0]
                    skip = 1
                except CameraError as err:
                    self._set_failure(str(err))
                    if self._sleep_unless_closed(backoff):
                        break
                    backoff = min(self._backoff[1], 2.0 * backoff)
                    continue
            ok = cap.grab()  # blocks until the next frame (or FFmpeg's read timeout)
            t = self._clock()
            image = cap.retrieve()[1] if ok else None
            if image is None:
                self._set_failure(f"camera {self.name}: stream stopped delivering frames")
                cap.release()
                cap = None
                with self._cond:
                    self._cap = None
                continue
            if skip > 0:
                skip -= 1
                self.frames_skipped += 1
                continue
            with self._cond:
                self.frames_read += 1
                self._latest = Frame(t, _to_gray(image, self.grayscale), self.frames_read,
                                     self.name)
                self._failure = None
                self._cond.notify_all()
        if cap is not None:
            cap.release()

    # ---- CameraSource -------------------------------------------------------------------
    def capture(self, timeout_s: float | None = None) -> Frame:
        if not self._live:
            return self._read_file_frame()
        return self._wait_fresh(timeout_s)

    def _read_file_frame(self) -> Frame:
        cap = self._cap
        if cap is None or self._closed:
            raise CameraError(f"camera {self.name}: closed")
        ok, image = cap.read()
        if not ok or image is None:
            raise CameraError(f"camera {self.name}: end of video after {self.frames_read} frames")
        self.frames_read += 1
        return Frame(self._clock(), _to_gray(image, self.grayscale), self.frames_read, self.name)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread is not None:
            # The grabber leaves after its current read (FFmpeg's read timeout) or reopen.
            self._thread.join(self.timeout_s + 2.0 * self.open_timeout_s + 1.0)
        elif self._cap is not None:
            self._cap.release()
        self._cap = None

    def __enter__(self) -> StreamCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class MjpegCamera(_LiveSource):
    """An HTTP(S) MJPEG stream (multipart/x-mixed-replace) read without OpenCV's reader,
    so that the grabber can drain: each time the socket is readable it takes everything
    the kernel holds, keeps only the newest complete JPEG, stamps its arrival and decodes
    that one alone. Frames that queued while this process was not scheduled are thus
    skipped instead of being handed out one by one as if they had just arrived (which
    OpenCV's FFmpeg reader does: `avloc bench io` measures both).

    Same freshness rule, timeouts, reconnection and errors as StreamCamera. The URL may
    carry `user:password@` (HTTP Basic, as Axis cameras take it).
    """

    def __init__(self, url: str, *, grayscale: bool = True,
                 timeout_s: float = DEFAULT_TIMEOUT_S, open_timeout_s: float = 5.0,
                 clock: Callable[[], float] = monotonic_s,
                 reconnect_backoff_s: tuple[float, float] = (0.2, 2.0),
                 max_frame_bytes: int = 16 << 20) -> None:
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise CameraError(f"camera {url}: not an http(s) URL")
        if not (timeout_s > 0 and open_timeout_s > 0):
            raise CameraError(f"camera {url}: timeouts must be > 0")
        self.name = url
        self.url = url
        self.grayscale = grayscale
        self.timeout_s = float(timeout_s)
        self.open_timeout_s = float(open_timeout_s)
        self.max_frame_bytes = int(max_frame_bytes)
        self._clock = clock
        self._backoff = reconnect_backoff_s
        self.frames_read = 0
        self.frames_skipped = 0   # the first after each connection
        self.frames_drained = 0   # complete frames dropped because a newer one was there
        self.reconnects = 0
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._closed = False
        self._failure: str | None = None
        self._sock, self._boundary, self._buf = self._open()
        self._thread = threading.Thread(target=self._grab_loop, daemon=True,
                                        name=f"mjpeg-grabber {url}")
        self._thread.start()

    # ---- HTTP ---------------------------------------------------------------------------
    def _open(self) -> tuple[socket.socket, bytes, bytearray]:
        parts = urlsplit(self.url)
        port = parts.port or (443 if parts.scheme == "https" else 80)
        host = parts.hostname or ""
        try:
            sock = socket.create_connection((host, port), timeout=self.open_timeout_s)
        except TimeoutError:
            raise CameraError(f"camera {self.url}: no answer from {host}:{port} within "
                              f"{self.open_timeout_s:g} s") from None
        except OSError as err:
            raise CameraError(f"camera {self.url}: cannot connect to {host}:{port}: "
                              f"{err.strerror or err}") from None
        try:
            if parts.scheme == "https":
                import ssl

                sock = ssl.create_default_context().wrap_socket(sock, server_hostname=host)
            path = (parts.path or "/") + (f"?{parts.query}" if parts.query else "")
            head = [f"GET {path} HTTP/1.1", f"Host: {parts.netloc.rsplit('@', 1)[-1]}",
                    "Accept: multipart/x-mixed-replace, image/jpeg", "Connection: close"]
            if parts.username is not None:
                token = base64.b64encode(f"{unquote(parts.username)}:"
                                         f"{unquote(parts.password or '')}".encode()).decode()
                head.append(f"Authorization: Basic {token}")
            sock.sendall(("\r\n".join(head) + "\r\n\r\n").encode("latin-1"))
            buf = bytearray()
            while b"\r\n\r\n" not in buf:
                chunk = sock.recv(65536)
                if not chunk or len(buf) > 65536:
                    raise CameraError(f"camera {self.url}: no HTTP response header")
                buf += chunk
            header, _, rest = bytes(buf).partition(b"\r\n\r\n")
            lines = header.decode("latin-1").split("\r\n")
            status = lines[0].split(" ", 2)
            if len(status) < 2 or status[1] != "200":
                raise CameraError(f"camera {self.url}: HTTP {' '.join(status[1:]) or '?'}")
            fields = {k.strip().lower(): v.strip() for k, _, v in
                      (line.partition(":") for line in lines[1:])}
            ctype = fields.get("content-type", "")
            boundary = next((p.split("=", 1)[1].strip().strip('"') for p in ctype.split(";")
                             if p.strip().lower().startswith("boundary=")), None)
            if not ctype.lower().startswith("multipart/") or not boundary:
                raise CameraError(f"camera {self.url}: not an MJPEG stream "
                                  f"(Content-Type: {ctype or 'none'})")
        except CameraError:
            sock.close()
            raise
        except OSError as err:
            sock.close()
            raise CameraError(f"camera {self.url}: {err.strerror or err}") from None
        sock.settimeout(None)
        sock.setblocking(False)
        marker = b"--" + boundary.removeprefix("--").encode("latin-1")
        return sock, marker, bytearray(rest)

    def _parts(self, buf: bytearray) -> list[bytes]:
        """Complete JPEG bodies at the front of `buf` (consumed from it)."""
        out = []
        marker = self._boundary
        while True:
            start = buf.find(marker)
            if start < 0:
                del buf[:max(0, len(buf) - len(marker))]
                return out
            head_end = buf.find(b"\r\n\r\n", start)
            if head_end < 0:
                del buf[:start]
                return out
            headers = bytes(buf[start + len(marker):head_end]).decode("latin-1").lower()
            body = head_end + 4
            length = None
            for line in headers.split("\r\n"):
                if line.startswith("content-length:"):
                    with contextlib.suppress(ValueError):
                        length = int(line.split(":", 1)[1])
            if length is not None and 0 <= length <= self.max_frame_bytes:
                if len(buf) < body + length:
                    del buf[:start]
                    return out
                out.append(bytes(buf[body:body + length]))
                del buf[:body + length]
                continue
            end = buf.find(marker, body)  # no length: up to the next boundary
            if end < 0:
                if len(buf) - body > self.max_frame_bytes:
                    del buf[:body]  # runaway part: drop it
                else:
                    del buf[:start]
                return out
            out.append(bytes(buf[body:end]).rstrip(b"\r\n"))
            del buf[:end]

    # ---- grabber ------------------------------------------------------------------------
    def _grab_loop(self) -> None:
        sock: socket.socket | None = self._sock
        buf = self._buf
        skip = 1
        backoff = self._backoff[0]
        while True:
            with self._cond:
                if self._closed:
                    break
            if sock is None:
                try:
                    sock, self._boundary, buf = self._open()
                    self.reconnects += 1
                    skip, backoff = 1, self._backoff[0]
                except CameraError as err:
                    self._set_failure(str(err))
                    if self._sleep_unless_closed(backoff):
                        break
                    backoff = min(self._backoff[1], 2.0 * backoff)
                    continue
            ready, _, _ = select.select([sock], [], [], min(self.timeout_s, 0.25))
            if not ready:
                if self._silent_for() > self.timeout_s:
                    self._drop(sock, "stream stopped delivering frames")
                    sock = None
                continue
            ended = False
            try:
                while True:  # drain everything the kernel holds now
                    chunk = sock.recv(1 << 20)
                    if not chunk:
                        ended = True
                        break
                    buf += chunk
            except (BlockingIOError, InterruptedError):
                pass
            except OSError:
                ended = True
            t = self._clock()
            self._last_data_s = time.monotonic()
            jpegs = self._parts(buf)
            if jpegs:
                while skip > 0 and jpegs:
                    jpegs.pop(0)
                    skip -= 1
                    self.frames_skipped += 1
            if jpegs:
                self.frames_drained += len(jpegs) - 1
                flag = cv2.IMREAD_GRAYSCALE if self.grayscale else cv2.IMREAD_COLOR
                image = cv2.imdecode(np.frombuffer(jpegs[-1], np.uint8), flag)
                if image is not None:
                    with self._cond:
                        self.frames_read += 1
                        self._latest = Frame(t, image, self.frames_read, self.name)
                        self._failure = None
                        self._cond.notify_all()
            if ended:
                self._drop(sock, "the server closed the stream")
                sock = None
        if sock is not None:
            sock.close()

    _last_data_s = 0.0

    def _silent_for(self) -> float:
        if not self._last_data_s:
            self._last_data_s = time.monotonic()
        return time.monotonic() - self._last_data_s

    def _drop(self, sock: socket.socket, why: str) -> None:
        sock.close()
        self._last_data_s = 0.0
        self._set_failure(f"camera {self.name}: {why}")

    def capture(self, timeout_s: float | None = None) -> Frame:
        return self._wait_fresh(timeout_s)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(self.timeout_s + 2.0 * self.open_timeout_s + 1.0)

    def __enter__(self) -> MjpegCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FolderCamera:
    """The images of a folder, in name order, one per capture (`loop` to start over)."""

    def __init__(self, folder: str | Path, *, grayscale: bool = True, loop: bool = False,
                 clock: Callable[[], float] = monotonic_s) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise CameraError(f"camera {folder}: not a folder")
        self.paths = sorted(p for p in self.folder.iterdir()
                            if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not self.paths:
            raise CameraError(f"camera {folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
        self.name = str(folder)
        self.grayscale = grayscale
        self.loop = loop
        self._clock = clock
        self._next = 0
        self.frames_read = 0

    def capture(self, timeout_s: float | None = None) -> Frame:
        if self._next >= len(self.paths):
            if not self.loop:
                raise CameraError(f"camera {self.name}: no more images after "
                                  f"{len(self.paths)}")
            self._next = 0
        path = self.paths[self._next]
        self._next += 1
        flag = cv2.IMREAD_GRAYSCALE if self.grayscale else cv2.IMREAD_COLOR
        image = cv2.imread(str(path), flag)
        if image is None:
            raise CameraError(f"camera {self.name}: cannot read image {path.name}")
        self.frames_read += 1
        return Frame(self._clock(), image, self.frames_read, str(path))

    def close(self) -> None:
        self._next = len(self.paths)
        self.loop = False


def default_target(pose: PoseEstimate, distance_m: float = 20.0,
                   center_up_m: float = 1.0) -> TargetPlacement:
    """A standing target `distance_m` straight ahead of `pose`, facing it."""
    heading = pose.heading_deg
    h = math.radians(heading)
    east = pose.x_m + distance_m * math.sin(h)
    north = pose.y_m + distance_m * math.cos(h)
    return TargetPlacement.standing(east, north, (heading + 180.0) % 360.0,
                                    center_up_m=center_up_m)


class SimulatedCamera:
    """Renders the scene from the pose `pose_fn()` returns (local ENU, the robot's own
    frame; yaw CCW from East) through `mount`; the frame's `t_s` is the pose's time.

    `static_background` draws the field and sky once (the costly part of a render,
    ~120 ms against ~35 ms per frame at 640x480) and keeps it: right for a camera that
    stays level, as on a ground robot on flat ground. The target, blur and sensor noise
    are drawn per frame from the seeded generator.
    """

    def __init__(self, pose_fn: Callable[[], PoseEstimate], camera: CameraModel,
                 mount: CameraMount, target: TargetPlacement | None, *,
                 options: SceneOptions | None = None, seed: int = 0,
                 static_background: bool = True, name: str = "sim") -> None:
        self._pose_fn = pose_fn
        self.camera = camera
        self.mount = mount
        self.target = target
        self.name = name
        self._rng = np.random.default_rng(seed)
        self._options = options or SceneOptions()
        self._static_background = static_background and self._options.background_radiance is None
        self._background: NDArray[np.float32] | None = None
        self._lock = threading.Lock()  # one render at a time: the generator is shared
        self.frames_rendered = 0
        self.last: RenderedFrame | None = None

    @classmethod
    def from_robot(cls, robot: object, camera: CameraModel, mount: CameraMount,
                   target: TargetPlacement | None = None, *,
                   lock: threading.Lock | threading.RLock | None = None,
                   **kwargs: object) -> SimulatedCamera:
        """Look from a robot.sim.SimulatedRobot's true pose (under `lock` if the robot is
        stepped by another thread); without `target`, one 20 m ahead of its start."""
        truth_pose: Callable[[], PoseEstimate] = robot.truth_pose  # type: ignore[attr-defined]

        def pose_fn() -> PoseEstimate:
            if lock is None:
                return truth_pose()
            with lock:
                return truth_pose()

        if target is None:
            target = default_target(pose_fn())
        return cls(pose_fn, camera, mount, target, **kwargs)  # type: ignore[arg-type]

    def render(self) -> tuple[PoseEstimate, RenderedFrame]:
        """The pose and the rendered frame (with the target's truth) of one capture."""
        with self._lock:
            pose = self._pose_fn()
            cam_pose = camera_pose(pose.x_m, pose.y_m, pose.heading_deg, self.mount)
            options = self._options
            if self._static_background:
                if self._background is None:
                    self._background = make_background(self.camera, cam_pose, options,
                                                       self._rng)
                options = _with_background(options, self._background)
            frame = render_scene(self.camera, cam_pose, self.target, options, self._rng)
            self.frames_rendered += 1
            self.last = frame
            return pose, frame

    def render_image(self) -> NDArray[np.uint8]:
        """Just the pixels (the MJPEG server's frame callback)."""
        return self.render()[1].image

    def capture(self, timeout_s: float | None = None) -> Frame:
        pose, frame = self.render()
        return Frame(pose.t_s, frame.image, self.frames_rendered, self.name)

    def close(self) -> None:
        pass


def _with_background(options: SceneOptions, background: NDArray[np.float32]) -> SceneOptions:
    return replace(options, background_radiance=background)


def open_camera(spec: str, *, grayscale: bool = True, timeout_s: float = DEFAULT_TIMEOUT_S,
                opencv: bool = False) -> StreamCamera | MjpegCamera | FolderCamera:
    """A camera from a command-line string: a device index ("0"), an http(s) MJPEG URL
    (MjpegCamera; `opencv=True` reads it with OpenCV instead), an rtsp URL, a folder of
    images, or a video file."""
    text = spec.strip()
    if text.isdigit():
        return StreamCamera(int(text), grayscale=grayscale, timeout_s=timeout_s)
    scheme = urlsplit(text).scheme.lower()
    if scheme in ("http", "https") and not opencv:
        return MjpegCamera(text, grayscale=grayscale, timeout_s=timeout_s)
    if scheme in STREAM_SCHEMES:
        return StreamCamera(text, grayscale=grayscale, timeout_s=timeout_s)
    if "://" in text:
        raise CameraError(f"camera {spec}: unsupported URL scheme {scheme!r} "
                          f"(use {', '.join(STREAM_SCHEMES)})")
    path = Path(text)
    if path.is_dir():
        return FolderCamera(path, grayscale=grayscale)
    if path.is_file():
        return StreamCamera(str(path), grayscale=grayscale, timeout_s=timeout_s)
    raise CameraError(f"camera {spec}: no such device, file or folder")
