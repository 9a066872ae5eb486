"""Schema of the simulated robot (config/sim.yaml): geometry, motors, sensors, terrain.

Every noise is a 1-sigma value (DESIGN.md, "noise"). Loading it from a file is
config.compose.load_sim_config; a bad value is one line naming the file and the field,
e.g. ``sim.yaml: robot.wheel_diameter_m: Input should be greater than 0 (got 0)``.
"""

from __future__ import annotations

from typing import Any, Literal

import pydantic
from pydantic import Field

from config.errors import STRICT_CONFIG, validate

_STRICT = pydantic.ConfigDict(**STRICT_CONFIG, frozen=True)

SlipLevel = Literal["none", "low", "high"]
GpsPreset = Literal["omnistar", "single_point", "custom"]


class _Model(pydantic.BaseModel):
    model_config = _STRICT


class OriginConfig(_Model):
    """Where the local ENU frame is anchored (its UTM zone is kept for the whole run)."""

    # An open field at Oakland University (Rochester, MI), home of the IGVC the thesis's
    # robot was built for: an example site, replace with yours.
    lat_deg: float = Field(42.6675, ge=-80.0, le=84.0)
    lon_deg: float = Field(-83.2180, ge=-180.0, le=180.0)


class InitialPose(_Model):
    x_m: float = 0.0
    y_m: float = 0.0
    heading_deg: float = Field(0.0, ge=-360.0, le=360.0)


class RobotGeometry(_Model):
    """The differential-drive base (defaults: the thesis's Johnny 5 where it says)."""

    wheel_diameter_m: float = Field(0.30, gt=0.0)
    track_width_m: float = Field(0.60, gt=0.0)
    counts_per_rev: int = Field(16000, gt=0)   # encoder on the motor shaft (thesis 3.4)
    gear_ratio: float = Field(10.0, gt=0.0)    # 10:1 gear head between motor and wheel
    counter_bits: int = Field(32, ge=8, le=64)
    counter_signed: bool = True                # two's complement register, like most
    initial_counts_left: int = 0               # controllers; set near 2**31 to roll over
    initial_counts_right: int = 0
    max_wheel_speed_mps: float = Field(1.0, gt=0.0)  # effort 1.0 = this rim speed
    motor_time_constant_s: float = Field(0.15, ge=0.0)  # first-order lag of each wheel


class EncoderConfig(_Model):
    rate_hz: float = Field(50.0, gt=0.0, le=1000.0)


class GpsJump(_Model):
    """A glitch: every fix in [t_s, t_s + duration_s) is displaced by (d_east, d_north)."""

    t_s: float = Field(ge=0.0)
    duration_s: float = Field(gt=0.0)
    d_east_m: float = 0.0
    d_north_m: float = 0.0


class GpsConfig(_Model):
    """Fixes at `rate_hz`: truth + first-order Gauss-Markov bias + white noise.

    `sigma_*_m` is the total stationary 1-sigma per axis (what a receiver sitting still
    for a long time scatters by); `bias_variance_fraction` of its variance wanders slowly
    with time constant `bias_tau_s`, the rest is white. Presets:
    omnistar - the thesis's measured scatter at rest, 0.438 m east / 0.385 m north;
    single_point - 1.8 m per axis (the ProPak spec, table 3.1, taken as 1-sigma per axis,
    pessimistic on purpose: the OmniSTAR spec of 0.10 m measured 0.44 m).
    A preset fills only the fields you leave out.
    """

    preset: GpsPreset = "omnistar"
    rate_hz: float = Field(2.0, gt=0.0, le=50.0)
    sigma_e_m: float = Field(0.438, ge=0.0)
    sigma_n_m: float = Field(0.385, ge=0.0)
    bias_variance_fraction: float = Field(0.6, ge=0.0, le=1.0)
    bias_tau_s: float = Field(60.0, gt=0.0)
    report_sigma: bool = True      # fill GpsFix.sigma_e_m/sigma_n_m (like a GST sentence)
    hdop: float | None = Field(0.9, gt=0.0)
    quality: int = Field(2, ge=0, le=8)  # GGA quality: 2 = differential (OmniSTAR)
    num_satellites: int = Field(9, ge=0)
    dropouts: tuple[tuple[float, float], ...] = ()  # (start_s, end_s): no fixes in between
    jumps: tuple[GpsJump, ...] = ()

    @pydantic.model_validator(mode="after")
    def _apply_preset(self) -> GpsConfig:
        # After validation, not before: a "before" validator hands pydantic Python lists,
        # which strict JSON-mode validation (config.errors.validate) refuses for tuples.
        for key, value in _GPS_PRESETS.get(self.preset, {}).items():
            if key not in self.model_fields_set:
                object.__setattr__(self, key, value)
        return self

    @pydantic.field_validator("dropouts")
    @classmethod
    def _check_dropouts(cls, value: tuple[tuple[float, float], ...]) -> Any:
        for start, end in value:
            if not end > start:
                raise ValueError(f"each dropout must end after it starts (got {start}, {end})")
        return value


_GPS_PRESETS: dict[str, dict[str, Any]] = {
    "omnistar": {"sigma_e_m": 0.438, "sigma_n_m": 0.385, "quality": 2, "hdop": 0.9},
    "single_point": {"sigma_e_m": 1.8, "sigma_n_m": 1.8, "quality": 1, "hdop": 1.2,
                     "bias_variance_fraction": 0.8, "bias_tau_s": 120.0},
}


_GPS_PRESET_KEYS = frozenset(k for preset in _GPS_PRESETS.values() for k in preset)


class CompassConfig(_Model):
    """Magnetic heading at `rate_hz`: truth - declination + bias + noise + rare spikes."""

    rate_hz: float = Field(20.0, ge=10.0, le=50.0)
    sigma_deg: float = Field(0.25, ge=0.0)  # thesis: 0.5 deg accuracy, 2-sigma (eq. 6.2)
    bias_deg: float = 0.0                   # residual hard/soft-iron error
    # Declination of the site (east positive): magnetic = true - declination.
    declination_deg: float = Field(-7.5, ge=-180.0, le=180.0)
    spike_rate_hz: float = Field(0.05, ge=0.0)   # magnetic disturbances (a passing car...)
    spike_sigma_deg: float = Field(30.0, ge=0.0)


class SlipParams(_Model):
    """Longitudinal wheel slip: ground speed = rim speed * (1 - slip) for each wheel.

    slip = mean + first-order Gauss-Markov wander (sigma, tau), plus bumps: a Poisson
    stream (rate) of events on one random wheel adding `bump_slip` for `bump_duration_s`.
    `track_scale` > 1 is the scrubbing of a skid-steer turn on grass: the base turns as if
    its wheels were that much further apart.
    """

    mean: float = Field(0.0, ge=0.0, lt=1.0)
    sigma: float = Field(0.0, ge=0.0, lt=1.0)
    tau_s: float = Field(1.0, gt=0.0)
    bump_rate_hz: float = Field(0.0, ge=0.0)
    bump_slip: float = Field(0.0, ge=0.0, lt=1.0)
    bump_duration_s: float = Field(0.3, gt=0.0)
    track_scale: float = Field(1.0, ge=0.5, le=2.0)


SLIP_PRESETS: dict[str, SlipParams] = {
    "none": SlipParams(),
    # Mown grass, a few bumps: about 2-3 % distance error.
    "low": SlipParams(mean=0.02, sigma=0.02, tau_s=1.0, bump_rate_hz=0.1, bump_slip=0.3,
                      bump_duration_s=0.3, track_scale=1.03),
    # Grass with holes and bumps (thesis 3.7, 6.1: encoder distance off by up to ~14 %).
    "high": SlipParams(mean=0.06, sigma=0.05, tau_s=1.0, bump_rate_hz=0.5, bump_slip=0.5,
                       bump_duration_s=0.4, track_scale=1.10),
}


class TerrainConfig(_Model):
    slip: SlipLevel = "low"
    custom: SlipParams | None = None  # overrides the level when given

    @property
    def params(self) -> SlipParams:
        return self.custom if self.custom is not None else SLIP_PRESETS[self.slip]


class SimConfig(_Model):
    """The whole simulated robot."""

    seed: int = 0
    integration_dt_s: float = Field(0.005, gt=0.0, le=0.1)
    origin: OriginConfig = OriginConfig()
    initial: InitialPose = InitialPose()
    robot: RobotGeometry = RobotGeometry()
    encoders: EncoderConfig = EncoderConfig()
    gps: GpsConfig = GpsConfig()
    compass: CompassConfig = CompassConfig()
    terrain: TerrainConfig = TerrainConfig()

    @pydantic.model_validator(mode="after")
    def _sensors_within_step(self) -> SimConfig:
        # Sensors fire on the integration grid: one faster than it would silently slow down.
        limit_hz = 1.0 / self.integration_dt_s
        for name, rate in (("encoders.rate_hz", self.encoders.rate_hz),
                           ("gps.rate_hz", self.gps.rate_hz),
                           ("compass.rate_hz", self.compass.rate_hz)):
            if rate > limit_hz + 1e-9:
                raise ValueError(f"{name} ({rate:g} Hz) is faster than 1 / integration_dt_s "
                                 f"({limit_hz:g} Hz): lower it or the integration step")
        return self

    def with_changes(self, **sections: Any) -> SimConfig:
        """A copy with some fields replaced, validated again (e.g. terrain={"slip": "high"})."""
        data = self.model_dump()
        for key, value in sections.items():
            if isinstance(value, dict) and isinstance(data.get(key), dict):
                old = data[key]
                if key == "gps" and "preset" in value:  # a new preset resets what it sets
                    old = {k: v for k, v in old.items() if k not in _GPS_PRESET_KEYS}
                data[key] = {**old, **value}
            else:
                data[key] = value
        return sim_config_from_dict(data, "<with_changes>")


def sim_config_from_dict(data: Any, source: str = "<sim config>") -> SimConfig:
    """Validate plain data (e.g. the `sim:` section of a YAML file) as a SimConfig."""
    return validate(SimConfig, data if data is not None else {}, source)

