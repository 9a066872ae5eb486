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

from typing import Protocol, runtime_checkable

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
class RobotBackend(Clock, GpsSource, CompassSource, EncoderSource, DriveSink, Protocol):
    """Everything a mission needs from one robot."""
