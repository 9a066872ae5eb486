"""Timestamped samples that flow from drivers (robot/) into navigation (nav/).

Frozen dataclasses with units in the names. Every sample carries `t_s`, float seconds on
the monotonic clock of the process that produced it (simulated time in the simulator).
Add fields only with defaults, and never reuse a retired name, so old run logs stay
readable.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class GpsFix:
    """One position fix. sigma_* come from the receiver (GST) when it reports them."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0
    quality: int = 1  # NMEA GGA fix quality: 0 none, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float
    num_satellites: int = 0
    hdop: float | None = None
    sigma_e_m: float | None = None
    sigma_n_m: float | None = None
    utc_s: float | None = None


@dataclass(frozen=True)
class CompassReading:
    """A heading in degrees clockwise from north, [0, 360); magnetic unless `is_true`."""

    t_s: float
    heading_deg: float
    is_true: bool = False


@dataclass(frozen=True)
class EncoderReading:
    """Cumulative raw wheel-encoder counts as the controller reports them (may roll over)."""

    t_s: float
    left_counts: int
    right_counts: int


@dataclass(frozen=True)
class WheelCommand:
    """Normalised wheel efforts in [-1, 1] (positive drives forward)."""

    left: float
    right: float


@dataclass(frozen=True)
class PoseEstimate:
    """A planar pose in the local ENU frame with its 3x3 covariance over (x, y, yaw)."""

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    covariance: NDArray[np.float64] = field(default_factory=lambda: np.zeros((3, 3)))

    @property
    def heading_deg(self) -> float:
        from nav.frames import yaw_rad_to_heading_deg

        return float(yaw_rad_to_heading_deg(self.yaw_rad))


@dataclass(frozen=True)
class AttitudeReading:
    """A vehicle's attitude as its autopilot reports it (MAVLink ATTITUDE), degrees.

    heading_deg is clockwise from north in [0, 360) (true north unless not `is_true`);
    pitch positive nose up, roll positive right side down.
    """

    t_s: float
    roll_deg: float
    pitch_deg: float
    heading_deg: float
    is_true: bool = True


@dataclass(frozen=True)
class VehiclePosition:
    """An autopilot's own fused position (MAVLink GLOBAL_POSITION_INT): not a raw fix."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float               # above mean sea level
    relative_alt_m: float      # above the home position
    velocity_north_mps: float
    velocity_east_mps: float
    velocity_down_mps: float
    heading_deg: float | None = None  # clockwise from true north; None when unknown


@dataclass(frozen=True)
class GroundSpeedReading:
    """Speed over ground and heading as a HUD shows them (MAVLink VFR_HUD)."""

    t_s: float
    ground_speed_mps: float
    heading_deg: float  # clockwise from true north, whole degrees
    throttle_pct: float


@dataclass(frozen=True)
class WheelDistanceReading:
    """Cumulative distance travelled by each wheel, metres (MAVLink WHEEL_DISTANCE)."""

    t_s: float
    distances_m: tuple[float, ...]

