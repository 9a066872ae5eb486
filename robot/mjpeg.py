"""An HTTP MJPEG camera on 127.0.0.1 (multipart/x-mixed-replace), as network cameras such
as the thesis's Axis serve it; the rig's simulated camera and the tests use it.

One producer thread calls `frame_fn()` at `rate_hz` (or as fast as it returns, if that is
slower), JPEG-encodes the image and publishes it; every connected client gets the newest
frame as soon as it is published (a slow client skips frames rather than queueing them).
Each part carries Content-Length (so a reader can hand a frame over without waiting for
the next boundary) and `X-Frame-Seq`/`X-Timestamp` headers (the publish time on this
process's monotonic clock). Paths: `/video.mjpg` (the stream) and `/snapshot.jpg`.

Fault hook: `stall(True)` stops publishing while clients stay connected, as a camera
whose encoder hangs; `stall(False)` resumes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
from numpy.typing import NDArray

from config.errors import InputError

BOUNDARY = "avlocframe"
STREAM_PATH = "/video.mjpg"
SNAPSHOT_PATH = "/snapshot.jpg"


@dataclass(frozen=True)
class PublishedFrame:
    seq: int
    t_s: float      # monotonic time of publication
    jpeg: bytes
    render_s: float  # how long frame_fn took


class _Server(ThreadingHTTPServer):
    daemon_threads = False   # handlers are joined on close (each leaves within 0.5 s)
    block_on_close = True
    mjpeg: MjpegServer


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    timeout = 5.0  # a client that stops reading is dropped instead of blocking us forever

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002
        pass  # no request log on stderr

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        owner = self.server.mjpeg
        path = self.path.split("?", 1)[0]
        if path == STREAM_PATH:
            self._stream(owner)
        elif path == SNAPSHOT_PATH:
            frame = owner.wait_frame(after_seq=0, timeout_s=5.0)
            if frame is None:
                self.send_error(503, "no frame")
                return
            self.send_response(200)
            self.send_header("Content-Type", "image/jpeg")
            self.send_header("Content-Length", str(len(frame.jpeg)))
            self.end_headers()
            self.wfile.write(frame.jpeg)
        else:
            self.send_error(404, f"try {STREAM_PATH}")

    def _stream(self, owner: MjpegServer) -> None:
        self.send_response(200)
        self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        self.send_header("Cache-Control", "no-cache, no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        # Only frames published from now on: a stalled camera must not look alive to a
        # client that (re)connects, by re-sending the frame it has.
        last = owner._client_joined()
        try:
            while not owner.stopping:
                frame = owner.wait_frame(after_seq=last, timeout_s=0.5)
                if frame is None:
                    continue
                last = frame.seq
                head = (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                        f"Content-Length: {len(frame.jpeg)}\r\n"
                        f"X-Frame-Seq: {frame.seq}\r\nX-Timestamp: {frame.t_s:.6f}\r\n\r\n")
                self.wfile.write(head.encode("ascii") + frame.jpeg + b"\r\n")
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, TimeoutError, OSError):
            pass  # the client went away
        finally:
            owner._client_left()
            self.close_connection = True


class MjpegServer:
    """Serve `frame_fn()` images as an MJPEG stream; `start()` returns the stream URL.

    `on_publish(frame)` (optional) is called from the producer thread after each frame
    is published: tests and the bench use it to know what was sent when.
    """

    def __init__(self, frame_fn: Callable[[], NDArray[np.uint8]], *, rate_hz: float = 30.0,
                 host: str = "127.0.0.1", port: int = 0, jpeg_quality: int = 90,
                 on_publish: Callable[[PublishedFrame], None] | None = None) -> None:
        if not rate_hz > 0:
            raise InputError(f"mjpeg: rate_hz must be > 0 (got {rate_hz})")
        if not 1 <= jpeg_quality <= 100:
            raise InputError(f"mjpeg: jpeg_quality must be in 1..100 (got {jpeg_quality})")
        self._frame_fn = frame_fn
        self.rate_hz = float(rate_hz)
        self.host = host
        self.port = port
        self.jpeg_quality = int(jpeg_quality)
        self._on_publish = on_publish
        self._cond = threading.Condition()
        self._latest: PublishedFrame | None = None
        self._stalled = False
        self.stopping = False
        self.clients = 0
        self.frames_published = 0
        self.render_errors = 0
        self.last_error: str | None = None
        self._httpd: _Server | None = None
        self._threads: list[threading.Thread] = []
        self._started_s = 0.0

    # ---- lifecycle ----------------------------------------------------------------------
    def start(self) -> str:
        httpd = _Server((self.host, self.port), _Handler)
        httpd.mjpeg = self
        self._httpd = httpd
        self.port = httpd.server_address[1]
        self._started_s = time.monotonic()
        self._threads = [
            threading.Thread(target=self._produce, name="mjpeg-producer", daemon=True),
            threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.1},
                             name="mjpeg-http", daemon=True),
        ]
        for t in self._threads:
            t.start()
        return self.url

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}{STREAM_PATH}"

    def stop(self) -> None:
        """Stop producing, close every client connection and join all threads."""
        with self._cond:
            self.stopping = True
            self._cond.notify_all()
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()  # joins the handler threads (each within ~0.5 s)
        for t in self._threads:
            t.join(5.0)
        self._threads = []

    def __enter__(self) -> MjpegServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---- fault hook ---------------------------------------------------------------------
    def stall(self, stalled: bool = True) -> None:
        """Stop (True) or resume (False) publishing frames; connections stay open."""
        with self._cond:
            self._stalled = bool(stalled)
            self._cond.notify_all()

    @property
    def stalled(self) -> bool:
        return self._stalled

    # ---- producer -----------------------------------------------------------------------
    def achieved_rate_hz(self) -> float:
        elapsed = time.monotonic() - self._started_s
        return self.frames_published / elapsed if elapsed > 0 else 0.0

    def _produce(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        params = [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality]
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self.stopping,
                                    timeout=max(0.0, next_t - time.monotonic()))
                if self.stopping:
                    return
                stalled = self._stalled
            now = time.monotonic()
            # Slower than the rate: run at the rate we can (no burst to catch up).
            next_t = max(next_t + period, now)
            if stalled:
                continue
            t0 = time.monotonic()
            try:
                image = self._frame_fn()
                ok, buf = cv2.imencode(".jpg", image, params)
                if not ok:
                    raise ValueError("JPEG encoding failed")
            except Exception as err:  # noqa: BLE001 - a bad frame must not kill the camera
                self.render_errors += 1
                self.last_error = f"{type(err).__name__}: {err}"
                continue
            t_pub = time.monotonic()
            with self._cond:
                self.frames_published += 1
                frame = PublishedFrame(self.frames_published, t_pub, buf.tobytes(), t_pub - t0)
                self._latest = frame
                self._cond.notify_all()
            if self._on_publish is not None:
                self._on_publish(frame)

    def wait_frame(self, after_seq: int, timeout_s: float) -> PublishedFrame | None:
        """The newest frame once its seq exceeds `after_seq`, or None after `timeout_s`."""
        with self._cond:
            self._cond.wait_for(lambda: self.stopping or (
                self._latest is not None and self._latest.seq > after_seq), timeout=timeout_s)
            latest = self._latest
            if self.stopping or latest is None or latest.seq <= after_seq:
                return None
            return latest

    def _client_joined(self) -> int:
        with self._cond:
            self.clients += 1
            return self._latest.seq if self._latest is not None else 0

    def _client_left(self) -> None:
        with self._cond:
            self.clients -= 1


# ---- freshness probes: a frame counter drawn into the pixels ---------------------------
# A reader only sees decoded pixels (OpenCV does not expose the part headers), so tests
# and `avloc bench io` draw the publish counter into the image as 16 black/white blocks
# (robust to JPEG) and read it back to learn exactly which frame a capture returned.

COUNTER_BITS = 16
_BLOCK_PX = 24


def counter_image(n: int, width: int = 640, height: int = 480) -> NDArray[np.uint8]:
    """A grey image carrying `n` (mod 2**16) in its top row of blocks."""
    if width < COUNTER_BITS * _BLOCK_PX or height < _BLOCK_PX:
        raise InputError(f"counter_image: needs at least {COUNTER_BITS * _BLOCK_PX} x "
                         f"{_BLOCK_PX} px (got {width} x {height})")
    image = np.full((height, width), 128, np.uint8)
    for bit in range(COUNTER_BITS):
        value = 255 if (n >> bit) & 1 else 0
        image[:_BLOCK_PX, bit * _BLOCK_PX:(bit + 1) * _BLOCK_PX] = value
    return image


def read_counter(image: NDArray[np.uint8]) -> int:
    """The counter `counter_image` drew (grey or BGR image)."""
    gray = image if image.ndim == 2 else image.mean(axis=2)
    centre = _BLOCK_PX // 2
    return sum(1 << bit for bit in range(COUNTER_BITS)
               if gray[centre, bit * _BLOCK_PX + centre] > 128)


class CounterSource:
    """A frame callback for MjpegServer that draws its call count into each image and
    remembers when each count was produced (monotonic), for freshness checks."""

    def __init__(self, width: int = 640, height: int = 480) -> None:
        self.width, self.height = width, height
        self.count = 0
        self.produced_s: dict[int, float] = {}
        self._lock = threading.Lock()

    def __call__(self) -> NDArray[np.uint8]:
        with self._lock:
            self.count += 1
            n = self.count
            self.produced_s[n % (1 << COUNTER_BITS)] = time.monotonic()
        return counter_image(n, self.width, self.height)

    def latest(self) -> tuple[int, float]:
        """(count, production time) of the newest frame made so far (0, nan if none)."""
        with self._lock:
            n = self.count
            return n, self.produced_s.get(n % (1 << COUNTER_BITS), float("nan"))
