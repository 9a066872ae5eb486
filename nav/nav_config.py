"""Navigation configuration schemas (config/nav.yaml): odometry, noise, EKF, gating, source.

Validated once into frozen pydantic dataclasses (unknown keys rejected, NaN/inf rejected);
loading from a file is config.compose.load_nav. A bad value is an InputError naming the
file and field, e.g.
``nav.yaml: odometry.wheel_diameter_m: Input should be greater than 0 (got 0.0)``.
Every noise is a 1-sigma value named `sigma_*` (DESIGN.md, "noise").
"""

from __future__ import annotations

from typing import Literal

import pydantic
from pydantic.dataclasses import dataclass

from config.errors import STRICT_CONFIG, validate
from nav.odometry import OdometryParams

NavSourceName = Literal["encoders", "gps_compass", "ekf"]


@dataclass(config=STRICT_CONFIG, frozen=True)
class OdometryConfig:
    """Wheel geometry, encoder resolution and the odometry noise model (eqs. 3.4-3.7)."""

    # The thesis does not give its wheel size or track; these defaults are placeholders.
    wheel_diameter_m: float = pydantic.Field(default=0.30, gt=0)
    counts_per_rev: float = pydantic.Field(default=16000.0, gt=0,
                                           description="encoder counts per motor revolution")
    gear_ratio: float = pydantic.Field(default=10.0, gt=0, description="motor revs per wheel rev")
    track_width_m: float = pydantic.Field(default=0.60, gt=0)
    counter_bits: int | None = pydantic.Field(default=32, ge=8, le=64,
                                              description="counter roll-over width; null = none")
    max_wheel_speed_m_s: float = pydantic.Field(default=5.0, gt=0,
                                                description="faster = a counter reset")
    sigma_wheel_per_sqrt_m: float = pydantic.Field(default=0.01, ge=0)
    sigma_slip: float = pydantic.Field(default=0.055, ge=0,
                                       description="slip, fraction of a wheel's travel")
    sigma_scrub: float = pydantic.Field(default=0.03, ge=0,
                                        description="turn scrub, fraction of the turn")
    slip_tau_s: float = pydantic.Field(default=1.0, gt=0,
                                       description="correlation time of slip and scrub")

    def params(self) -> OdometryParams:
        return OdometryParams(
            wheel_diameter_m=self.wheel_diameter_m, counts_per_rev=self.counts_per_rev,
            gear_ratio=self.gear_ratio, track_width_m=self.track_width_m,
            counter_bits=self.counter_bits, max_wheel_speed_m_s=self.max_wheel_speed_m_s,
            sigma_wheel_per_sqrt_m=self.sigma_wheel_per_sqrt_m,
            sigma_slip=self.sigma_slip, sigma_scrub=self.sigma_scrub,
            slip_tau_s=self.slip_tau_s)


@dataclass(config=STRICT_CONFIG, frozen=True)
class ProcessNoiseConfig:
    """White-noise intensities driving the EKF's motion model (continuous time).

    A skid-steer robot starts and stops turning in a motor time constant (~0.15 s), so the
    turn rate must be free to change fast: a small heading jerk makes the filter lag every
    turn-in-place and then reject good compass readings.
    """

    sigma_heading_jerk_rad_s3: float = pydantic.Field(default=10.0, gt=0)
    sigma_path_jerk_m_s3: float = pydantic.Field(default=5.0, gt=0)
    sigma_lateral_m_per_sqrt_s: float = pydantic.Field(default=0.02, ge=0,
                                                       description="side slip / unmodelled")


@dataclass(config=STRICT_CONFIG, frozen=True)
class GpsNoiseConfig:
    """How a fix's 1-sigma is chosen: GST sigma, else HDOP x UERE(quality), else default."""

    sigma_default_m: float = pydantic.Field(default=0.44, gt=0,
                                            description="thesis OmniSTAR at rest, east")
    # User-equivalent range error per NMEA GGA fix quality (1 GPS, 2 DGPS, 4 RTK, 5 float).
    uere_by_quality_m: dict[int, float] = pydantic.Field(
        default_factory=lambda: {1: 1.8, 2: 0.5, 3: 1.8, 4: 0.02, 5: 0.3, 6: 5.0, 8: 1.8, 9: 0.5})
    min_sigma_m: float = pydantic.Field(default=0.01, gt=0)
    # GPS error is mostly a slowly wandering bias (multipath, atmosphere), not white noise:
    # this share of each fix's variance is modelled as a first-order Gauss-Markov bias with
    # correlation time bias_tau_s (two extra filter states); 0 = white fixes.
    bias_variance_fraction: float = pydantic.Field(default=0.6, ge=0.0, le=0.95)
    bias_tau_s: float = pydantic.Field(default=60.0, gt=0)

    @pydantic.field_validator("uere_by_quality_m")
    @classmethod
    def _positive(cls, value: dict[int, float]) -> dict[int, float]:
        for q, uere in value.items():
            if not uere > 0:
                raise ValueError(f"UERE for quality {q} must be > 0")
        return value


@dataclass(config=STRICT_CONFIG, frozen=True)
class GateConfig:
    """Chi-square innovation gates and the way out of a run of rejections."""

    enabled: bool = True
    probability: float = pydantic.Field(default=0.999, gt=0.5, lt=1.0,
                                        description="chi-square acceptance probability")
    gps_reset_after_s: float = pydantic.Field(default=5.0, gt=0,
                                              description="GPS rejected this long -> reset")
    gps_reset_radius_m: float = pydantic.Field(default=50.0, gt=0,
                                               description="2 fixes this far -> reset now")
    compass_reset_after_s: float = pydantic.Field(default=3.0, gt=0)
    reset_inflation: float = pydantic.Field(default=4.0, ge=1.0,
                                            description="sigma multiplier after a reset")
    # A run of rejections (the reset timers above) ends only after this many accepted
    # samples in a row: a heading or position that is wrong with a small variance is still
    # accepted now and then by chance (its variance grows between the rejections, or it
    # spins past the truth), and one such accept must not restart the timer; a filter that
    # agrees with the sensor again is accepted every time with `probability`.
    reset_clear_accepts: int = pydantic.Field(
        default=3, ge=1, description="accepts in a row that end a run of rejections")
    # The encoders are not gated, but when their heading changes over the last
    # rate_reset_window_steps steps are beyond this probability of their covariance (the
    # noise model at the travel the wheels measured, not the step's own covariance:
    # NavFilter._encoder_noise; the chi-square sum of their squared distances and the
    # signed sums of the last 1, 2, 4, .. steps share its tail, nav.ekf's
    # _EncoderResetWindow), the heading and its
    # rates are re-seeded from the encoders (NavFilter.update_odometry): a turn rate far
    # outside its covariance otherwise excuses itself (the noise model at the travel it
    # predicts grows with it) and never comes back. The probability is far beyond the
    # gates' because a reset costs the heading's precision: tested at every 50 Hz step,
    # 1e-9 is one false reset in ~5000 h of driving for a consistent filter. The window is
    # about a motor time constant (8 steps at 50 Hz, 0.16 s; ProcessNoiseConfig): a turn that
    # stays off its prediction that long is no start or stop the process noise allows.
    rate_reset_probability: float = pydantic.Field(
        default=1.0 - 1e-9, gt=0.5, lt=1.0,
        description="encoder turns beyond this chi-square probability -> rate reset")
    rate_reset_window_steps: int = pydantic.Field(
        default=8, ge=0, le=1000,
        description="encoder steps in the rate reset's test; 0 = no rate reset")
    # The encoders' path is tested the same way (the noise model at the travel the wheels
    # measured, NavFilter._encoder_noise; the same probability) and, beyond it, the path
    # speed and acceleration are re-seeded from the encoders and the position replayed from
    # the window's start along their paths. Its window is two steps: a glitch in the speed is
    # one step far beyond its covariance (1e4 m/s: the first step), a moderate one a few
    # steps of one sign (2 m/s where the robot drives 0.6: 2-8 sigma a step; on 4 of the 8
    # runaway drives of test_ekf_speed_reset never one step beyond the one-step limit,
    # 6.11, but two beyond the 2-step signed sum's 4.44 a step), and a speed bias that
    # persists shows in the position, which GPS and its reset look after. Over 8 steps the
    # shipped filter's own path channel is not chi-square(8) on gentle drives: its process
    # noise (an abrupt robot's) lets the speed follow two short 40 %-noisy readings down,
    # its noise at the prior's shorter travel then over-trusts the next long one, and a few
    # steps run at 3-4 sigma (8-step sums to 83 against 58.3 in 5 of 125 good 30 s drives,
    # test_ekf_rate_reset's seeds 300-324, and signed 8-step sums to 6.4-6.8 sigma on seeds
    # 700-724); single steps stay under 31 against 37.3, 2-step signed sums under 5.0
    # sigma against 6.28.
    path_reset_window_steps: int = pydantic.Field(
        default=2, ge=0, le=1000,
        description="encoder steps in the speed reset's test; 0 = no speed reset")


@dataclass(config=STRICT_CONFIG, frozen=True)
class BlendConfig:
    """The thesis's fixed weights (eqs. 3.25-3.27); it gives no values, these are ours."""

    psi_pos: float = pydantic.Field(default=0.3, ge=0.0, le=1.0)
    psi_head: float = pydantic.Field(default=0.3, ge=0.0, le=1.0)
    compass_max_age_s: float = pydantic.Field(default=0.5, gt=0)


@dataclass(config=STRICT_CONFIG, frozen=True)
class EkfConfig:
    """The EKF (nav/ekf.py, after eqs. 3.17-3.24) and how GPS enters it."""

    gps_update: Literal["kalman", "blend"] = "kalman"
    # Compass readings are magnetic until this is added (DESIGN.md): degrees, east positive.
    declination_deg: float = pydantic.Field(default=0.0, ge=-180.0, le=180.0)
    sigma_compass_deg: float = pydantic.Field(default=0.25, gt=0,
                                              description="thesis 0.5 deg is 2-sigma")
    max_predict_step_s: float = pydantic.Field(default=0.05, gt=0)
    max_sample_lag_s: float = pydantic.Field(default=0.05, ge=0,
                                             description="older than the filter: rejected")
    initial_sigma_position_m: float = pydantic.Field(default=10.0, gt=0)
    initial_sigma_heading_deg: float = pydantic.Field(default=180.0, gt=0)
    initial_sigma_speed_m_s: float = pydantic.Field(default=0.5, gt=0)
    initial_sigma_turn_rate_deg_s: float = pydantic.Field(default=10.0, gt=0)
    initial_sigma_turn_accel_deg_s2: float = pydantic.Field(default=20.0, gt=0)
    initial_sigma_accel_m_s2: float = pydantic.Field(default=1.0, gt=0)
    odometry_in_update: bool = True
    # The encoders read (1 + k) times the true travel (slip on grass, tyre wear) and turn
    # (track width, skid scrub): two filter states, learnt against GPS and compass, with
    # this initial 1-sigma and random-walk drift; 0 = no scale states.
    sigma_odometry_scale: float = pydantic.Field(default=0.03, ge=0, lt=0.5)
    sigma_odometry_scale_drift_per_sqrt_s: float = pydantic.Field(default=0.002, ge=0)
    process: ProcessNoiseConfig = pydantic.Field(default_factory=ProcessNoiseConfig)
    gps: GpsNoiseConfig = pydantic.Field(default_factory=GpsNoiseConfig)
    gate: GateConfig = pydantic.Field(default_factory=GateConfig)
    blend: BlendConfig = pydantic.Field(default_factory=BlendConfig)


@dataclass(config=STRICT_CONFIG, frozen=True)
class NavConfig:
    """The `nav:` section: which navigation source, and everything it needs."""

    source: NavSourceName = "ekf"
    odometry: OdometryConfig = pydantic.Field(default_factory=OdometryConfig)
    ekf: EkfConfig = pydantic.Field(default_factory=EkfConfig)


def nav_config_from(data: object, source: str = "<nav config>") -> NavConfig:
    """A NavConfig from plain data (a dict as in the `nav:` section)."""
    return validate(NavConfig, data, source)
