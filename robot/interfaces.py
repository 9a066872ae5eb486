"""The driver interfaces every robot backend implements (hardware or simulator).

A daemon talks to these Protocols only, so it cannot tell a serial NMEA GPS from the
simulated one. Sources are polled: each `read_*` returns, oldest first, every sample that
arrived since the previous call and never blocks (an empty list when nothing is new).
Samples are the frozen, timestamped dataclasses of nav/samples.py; `t_s` is on the
backend's monotonic clock (`Clock.now_s`), simulated time in the simulator.
These are drivers (they produce samples); nav/sources.py's NavSource classes are the
pose sources that consume them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from nav.samples import CompassReading, EncoderReading, GpsFix, WheelCommand


@runtime_checkable
class Clock(Protocol):
    def now_s(self) -> float:
        """Seconds on the backend's monotonic clock (the one stamping its samples)."""
        ...


@runtime_checkable
class GpsSource(Protocol):
    def read_gps(self) -> list[GpsFix]:
        """Fixes received since the last call, oldest first."""
        ...


@runtime_checkable
class CompassSource(Protocol):
    def read_compass(self) -> list[CompassReading]:
        """Headings received since the last call, oldest first (magnetic unless is_true)."""
        ...


@runtime_checkable
class EncoderSource(Protocol):
    def read_encoders(self) -> list[EncoderReading]:
        """Cumulative raw counts received since the last call, oldest first."""
        ...


@runtime_checkable
class DriveSink(Protocol):
    def command(self, cmd: WheelCommand) -> None:
        """Set both wheel efforts (normalised [-1, 1]); held until the next command."""
        ...

    def stop(self) -> None:
        """Both wheels to zero effort."""
        ...


@runtime_checkable
class WaypointDrive(Protocol):
    """A vehicle that steers itself to a point (an autopilot in GUIDED mode): the daemon
    gives waypoints instead of wheel efforts and watches GpsSource for the arrival."""

    def goto(self, lat_deg: float, lon_deg: float) -> None:
        """Drive to this WGS84 point. Returns once the vehicle has accepted it; raises an
        AvlocError naming the vehicle if it refuses or does not answer in time."""
        ...

    def hold(self) -> None:
        """Stop where it is (the vehicle's hold mode)."""
        ...


@runtime_checkable
class TargetReporter(Protocol):
    def report_target(self, lat_deg: float, lon_deg: float, alt_m: float,
                      h_acc_m: float, v_acc_m: float, text: str | None = None) -> None:
        """Tell the vehicle (and its ground station) where the located target is, with
        its 1-sigma horizontal and vertical accuracy in metres."""
        ...


@runtime_checkable
class RobotBackend(Clock, GpsSource, CompassSource, EncoderSource, DriveSink, Protocol):
    """Everything a mission needs from one robot."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One camera image and the moment it was captured, on the backend's clock.

    For a stream, `t_s` is when the frame arrived (the exposure was earlier by the
    transport latency; `avloc bench io` measures it); for the simulated camera it is the
    simulated time of the pose the image was rendered from. `seq` counts the source's
    frames (gaps mean frames the source dropped or a reader skipped as stale).
    """

    t_s: float
    image: NDArray[np.uint8]  # (H, W) grey, or (H, W, 3) BGR
    seq: int = 0
    source: str = ""


@runtime_checkable
class CameraSource(Protocol):
    def capture(self, timeout_s: float | None = None) -> Frame:
        """A frame taken no earlier than this call (a stream's older, buffered frames are
        never returned). Blocks up to `timeout_s` (None: the source's default), then
        raises an AvlocError whose one-line message names the camera."""
        ...

    def close(self) -> None:
        """Release the device or connection and stop any reader thread."""
        ...
