"""The hardware side of a mission: the camera and the pacer.

The robot itself is robot.serial_backend.SerialRobot (NMEA GPS and compass, RoboClaw),
stamped by one clock (`robot.serial_link.scaled_clock(rate)` against a rig that runs its
simulation at `rate` x real time, so every interval the daemon measures is simulated
seconds). `FrameCamera` adapts a robot.interfaces.CameraSource (robot/camera.py: a device,
a file or an MJPEG URL) to the daemon's camera: each frame PNG-encoded (lossless, so the
run log and the detector see the same pixels) and stamped on the same clock. `RealtimePacer`
sleeps to the next control tick at `rate`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import cv2

from config.errors import InputError
from robot.mission_core import Capture


class FrameCamera:
    """The daemon's camera over a CameraSource: PNG bytes stamped on the daemon's clock."""

    def __init__(self, source: Any, clock: Callable[[], float]) -> None:
        self.source = source
        self.clock = clock

    def capture(self, timeout_s: float = 5.0) -> Capture | None:
        from robot.camera import CameraError

        try:
            frame = self.source.capture(timeout_s)
        except CameraError:
            return None
        t_s = self.clock()  # the source waits for a frame that arrived after the call
        ok, buf = cv2.imencode(".png", frame.image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            return None
        return Capture(t_s=t_s, format="png", data=buf.tobytes())

    def close(self) -> None:
        self.source.close()


def open_camera_source(spec: str) -> Any:
    try:
        from robot.camera import open_camera
    except ModuleNotFoundError as err:
        raise InputError("--camera: the camera drivers (robot/camera.py) are not part of "
                         "this build") from err
    return open_camera(spec)


class RealtimePacer:
    """Sleeps to the next control tick; `rate` simulated seconds per wall second (a rig)."""

    def __init__(self, rate: float = 1.0) -> None:
        self.rate = float(rate)
        self._next: float | None = None

    def wait(self, dt_s: float) -> None:
        now = time.monotonic()
        step = dt_s / self.rate
        self._next = now + step if self._next is None else self._next + step
        if self._next < now:  # fell behind (a long capture): don't try to catch up
            self._next = now
        time.sleep(max(0.0, self._next - now))
