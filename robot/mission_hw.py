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


class MavlinkRobot:
    """A rover run by an autopilot (robot.mavlink_backend.MavlinkBackend) as the daemon's
    backend. It drives by waypoint (`goto`: GUIDED position targets; the daemon arrives
    along the line from the target instead of turning in place), `stop()` is HOLD, and it
    has no wheel encoders (the daemon skips their fail-safe; navigate on gps_compass).
    GPS fixes are GPS_RAW_INT, headings ATTITUDE (true north). `report_target` sends the
    located target back (CAMERA_TRACKING_GEO_STATUS + STATUSTEXT, which a GCS shows).
    """

    drives_by_waypoint = True
    has_encoders = False

    def __init__(self, link: Any) -> None:
        self.link = link
        self.holds = 0
        self.gotos: list[tuple[float, float]] = []

    def now_s(self) -> float:
        return self.link.now_s()

    def read_gps(self) -> list[Any]:
        return self.link.read_gps()

    def read_compass(self) -> list[Any]:
        return self.link.read_compass()

    def read_encoders(self) -> list[Any]:
        return []

    def command(self, cmd: Any) -> None:
        """Wheel efforts do not reach an autopilot in GUIDED; the daemon sends only stops
        between waypoints, and those are HOLDs (`stop`)."""
        if cmd.left or cmd.right:
            raise RuntimeError("MavlinkRobot drives by waypoint: no wheel efforts")

    def goto(self, lat_deg: float, lon_deg: float) -> None:
        if not self.link.armed:
            self.link.arm(True)
        self.link.goto(lat_deg, lon_deg)
        self.gotos.append((lat_deg, lon_deg))

    def stop(self) -> None:
        """HOLD; a link already lost cannot be told (the autopilot's own GCS fail-safe
        holds it), which is not a second error to raise while stopping."""
        from robot.mavlink_backend import MavlinkError

        try:
            if self.link.link_ok:
                self.link.hold()
                self.holds += 1
        except MavlinkError:
            pass

    def report_target(self, lat_deg: float, lon_deg: float, alt_m: float, h_acc_m: float,
                      v_acc_m: float, text: str | None = None) -> None:
        self.link.report_target(lat_deg, lon_deg, alt_m, h_acc_m, v_acc_m, text)

    def close(self) -> None:
        self.stop()
        self.link.close()
