"""Schema of the hardware-in-the-loop rig (robot/hil.py, config/hil.yaml).

The simulated robot itself is configured by config/sim.yaml (its own schema); this
file says where it starts, where the target stands, what the rig's ports speak and which
faults it injects. Times of faults are simulated seconds since the rig started.
Files are loaded by tools/hil.py (through the config loader, errors naming the field).
"""

from __future__ import annotations

import math
from typing import Literal

import pydantic
from pydantic import Field

from config.errors import STRICT_CONFIG

_STRICT = pydantic.ConfigDict(**STRICT_CONFIG, frozen=True)


class _Model(pydantic.BaseModel):
    model_config = _STRICT


class StartConfig(_Model):
    """Where the robot starts, stationary (None: config/sim.yaml's origin)."""

    lat_deg: float | None = Field(None, ge=-80.0, le=84.0)
    lon_deg: float | None = Field(None, ge=-180.0, le=180.0)
    heading_deg: float = Field(0.0, ge=-360.0, le=360.0)  # grid heading, cw from north


class TargetConfig(_Model):
    """The target: `range_m` ahead at `bearing_deg` off the start heading, or at
    `east_m`/`north_m` (local ENU of the start) when given; standing, facing the start."""

    range_m: float = Field(20.0, gt=0.0, le=2000.0)
    bearing_deg: float = Field(0.0, ge=-180.0, le=180.0)
    east_m: float | None = None
    north_m: float | None = None
    center_up_m: float = Field(0.5, ge=0.0, le=50.0)

    def position(self, start_heading_deg: float) -> tuple[float, float]:
        if self.east_m is not None and self.north_m is not None:
            return self.east_m, self.north_m
        h = math.radians(start_heading_deg + self.bearing_deg)
        return self.range_m * math.sin(h), self.range_m * math.cos(h)

    @pydantic.model_validator(mode="after")
    def _both_or_none(self) -> TargetConfig:
        if (self.east_m is None) != (self.north_m is None):
            raise ValueError("give both east_m and north_m, or neither")
        return self


class NmeaPortConfig(_Model):
    talker: str = Field("GP", pattern=r"^[A-Z]{2}$")
    baudrate: int = Field(4800, gt=0)


class CompassPortConfig(_Model):
    talker: str = Field("HC", pattern=r"^[A-Z]{2}$")
    # HDG (magnetic + variation), HDM (magnetic), HDT/THS (true: declination removed).
    sentence: Literal["HDG", "HDM", "HDT", "THS"] = "HDG"


class MotorsPortConfig(_Model):
    address: int = Field(0x80, ge=0x80, le=0x87)
    full_speed_duty: int = Field(32767, gt=0, le=32767)  # duty that means effort 1.0


class StreamFaults(_Model):
    """Per-sentence fault probabilities on an NMEA stream, and its added latency."""

    garbage_rate: float = Field(0.0, ge=0.0, le=1.0)       # noise bytes before a sentence
    bad_checksum_rate: float = Field(0.0, ge=0.0, le=1.0)
    drop_rate: float = Field(0.0, ge=0.0, le=1.0)          # sentence never sent
    latency_s: float = Field(0.0, ge=0.0, le=10.0)          # wall seconds added


class Unplug(_Model):
    """The port disappears at `at_s` for `for_s` (simulated seconds) and comes back."""

    port: Literal["gps", "compass", "motors"]
    at_s: float = Field(ge=0.0)
    for_s: float = Field(gt=0.0)


class Window(_Model):
    at_s: float = Field(ge=0.0)
    for_s: float = Field(gt=0.0)


class MavlinkConfig(_Model):
    enabled: bool = True   # a GUIDED-mode rover on 127.0.0.1 UDP (robot/mavlink_vehicle.py)


class CameraConfig(_Model):
    enabled: bool = True   # the simulated camera as HTTP MJPEG on 127.0.0.1 (robot/mjpeg.py)
    rate_hz: float = Field(10.0, gt=0.0, le=60.0)  # ~36 ms a render at 640x480
    jpeg_quality: int = Field(90, ge=1, le=100)


class FaultConfig(_Model):
    seed: int = 0
    gps: StreamFaults = StreamFaults()
    compass: StreamFaults = StreamFaults()
    # GPS dropouts: the receiver reports "no fix" (GGA quality 0, RMC V) in the window.
    gps_dropouts: tuple[Window, ...] = ()
    # GPS jumps and compass spikes are the simulator's own (sim.yaml gps.jumps,
    # compass.spike_rate_hz); these add to them.
    gps_jumps: tuple[tuple[float, float, float, float], ...] = ()  # t_s, dur_s, dE, dN
    compass_spike_rate_hz: float | None = Field(None, ge=0.0)
    unplug: tuple[Unplug, ...] = ()
    motors_lost_reply_rate: float = Field(0.0, ge=0.0, le=1.0)
    motors_bad_crc_rate: float = Field(0.0, ge=0.0, le=1.0)
    camera_stalls: tuple[Window, ...] = ()


class HilConfig(_Model):
    rate: float = Field(1.0, gt=0.0, le=50.0)      # simulated seconds per real second
    tick_hz: float = Field(200.0, ge=10.0, le=2000.0)  # simulation steps per real second
    start: StartConfig = StartConfig()
    target: TargetConfig = TargetConfig()
    gps: NmeaPortConfig = NmeaPortConfig()
    compass: CompassPortConfig = CompassPortConfig()
    motors: MotorsPortConfig = MotorsPortConfig()
    mavlink: MavlinkConfig = MavlinkConfig()
    camera: CameraConfig = CameraConfig()
    faults: FaultConfig = FaultConfig()
    # UTC of simulated time 0 in the NMEA sentences (ISO 8601); None: the wall clock.
    utc_start: str | None = None
