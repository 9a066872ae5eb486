"""Differential-drive encoder odometry (thesis eqs. 3.4-3.10) with a noise model.

Raw cumulative counts -> per-step wheel distances -> centre distance and heading change,
with a 2x2 covariance over (d_center, d_theta) so a filter can weigh the step:

- c_m = pi D / (n C_e) metres per count (3.4; D in metres here, the thesis uses mm);
- dU_L,R = c_m N_L,R (3.5); dU = (dU_R + dU_L) / 2 (3.6); dtheta = (dU_R - dU_L) / l (3.7);
- pose integration (3.8-3.10), done along the arc (exact for a constant-curvature step).

Noise model (all 1-sigma, in a form that does not depend on the sample rate): each
wheel's distance error over a step of travel dU in dt has variance
sigma_wheel^2 |dU| + 2 sigma_slip^2 tau_slip dU^2 / dt, and the heading change gets an
extra 2 sigma_scrub^2 tau_slip dtheta^2 / dt. The first term is the encoder / wheel-radius
randomness, a random walk in distance. The others are terrain slip (and a skid-steer's
scrub on turns), which is a fraction of the travel that wanders over a correlation time
tau_slip (a wet patch, a rut), as robot/sim.py's slip does (a Gauss-Markov fraction plus
bumps): integrated over many tau_slip at speed v its error has variance
2 sigma^2 tau v^2 t, the white noise the terms above are. A random walk in distance
instead (this model until 2026-12-20) takes a wheel creeping at 3 mm/s as noisy per metre
as one driving at 0.6 m/s: around every stop the filter took encoders reading no turn as
~0.3 deg of heading noise a step and let its heading ride the compass.
Systematic errors (a wrong wheel diameter, steady slip on grass, a skid-steer's turn
scrub) are not white: an error k of scale grows the error with the distance, not with its
square root. `integrate_dead_reckoning` carries them as two constant unknowns (the true
travel and turn are (1 - k_u) and (1 - k_theta) x what the encoders read: slip's own form,
exact in k; to first order the EKF's k_u, k_theta) in a 5x5 covariance, so a pose from
the encoders alone says how far off it may be after a long drive; the EKF learns them
against GPS and compass instead.

Counter roll-over (counter_bits) is unwrapped by modular arithmetic; a jump that would
need a wheel faster than max_wheel_speed_m_s is taken as a counter reset (controller
reboot): the baseline is re-taken and the step dropped. Readings whose timestamp does not
advance are dropped. Every outcome is counted in `EncoderOdometry.stats`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Integral

import numpy as np
from numpy.typing import NDArray

from config.errors import InputError
from nav.frames import wrap_angle_rad
from nav.samples import EncoderReading, PoseEstimate


@dataclass(frozen=True)
class OdometryParams:
    """Wheel geometry, encoder resolution and noise terms (all SI, 1-sigma)."""

    wheel_diameter_m: float
    counts_per_rev: float  # encoder counts per motor revolution (C_e)
    gear_ratio: float  # motor revolutions per wheel revolution (n)
    track_width_m: float  # l, distance between the wheel contact lines
    counter_bits: int | None = 32  # roll-over width of the counters; None = no roll-over
    max_wheel_speed_m_s: float = 5.0  # a faster-looking step is a counter reset
    sigma_wheel_per_sqrt_m: float = 0.01
    # Grass with bumps (the thesis's terrain): at the daemon's 0.6 m/s the slip terms are
    # the 0.06 per sqrt(m) of the random walk they replace, and 0.05 per sqrt(rad) of scrub
    # at its 1.43 rad/s turn in place (module docstring).
    sigma_slip: float = 0.055  # per wheel, fraction of the travel
    sigma_scrub: float = 0.03  # fraction of the turn
    slip_tau_s: float = 1.0  # their correlation time

    def __post_init__(self) -> None:
        for name in ("wheel_diameter_m", "counts_per_rev", "gear_ratio", "track_width_m",
                     "max_wheel_speed_m_s", "slip_tau_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InputError(f"odometry.{name}: must be a finite number > 0 (got {value!r})")
        for name in ("sigma_wheel_per_sqrt_m", "sigma_slip", "sigma_scrub"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise InputError(f"odometry.{name}: must be a finite number >= 0 (got {value!r})")
        bits = self.counter_bits
        if bits is not None and not (isinstance(bits, int) and 8 <= bits <= 64):
            raise InputError(f"odometry.counter_bits: must be 8..64 or null (got {bits!r})")

    @property
    def metres_per_count(self) -> float:
        """c_m = pi D / (n C_e), eq. 3.4."""
        return math.pi * self.wheel_diameter_m / (self.gear_ratio * self.counts_per_rev)


@dataclass(frozen=True)
class OdometryStep:
    """One odometry increment between two encoder readings, ending at t_s."""

    t_s: float
    dt_s: float
    d_left_m: float
    d_right_m: float
    d_center_m: float  # eq. 3.6
    d_theta_rad: float  # eq. 3.7, positive counter-clockwise (a left turn)
    covariance: NDArray[np.float64] = field(default_factory=lambda: np.zeros((2, 2)))
    # The noise model the covariance came from, so a filter can re-evaluate it at its own
    # predicted motion (weights that depend on the noisy measurement bias the estimate).
    params: OdometryParams | None = field(default=None, compare=False, repr=False)

    def covariance_at(self, abs_left_m: float, abs_right_m: float,
                      abs_turn_rad: float) -> NDArray[np.float64]:
        """The noise model's covariance for other (absolute) travels; this step's own
        covariance when it carries no model."""
        if self.params is None:
            return np.asarray(self.covariance, dtype=float)
        return noise_covariance(self.params, abs_left_m, abs_right_m, abs_turn_rad,
                                self.dt_s)


def noise_covariance(params: OdometryParams, abs_left_m: float, abs_right_m: float,
                     abs_turn_rad: float, dt_s: float) -> NDArray[np.float64]:
    """The noise model: 2x2 covariance over (d_center, d_theta) for wheel travels |dU_L,R|
    and a heading change |dtheta| over dt_s (the module docstring gives the terms)."""
    if not dt_s > 0.0:
        raise InputError(f"odometry noise: dt_s must be > 0 (got {dt_s!r})")
    track = params.track_width_m
    wheel = params.sigma_wheel_per_sqrt_m ** 2
    # 2 sigma^2 tau / dt: the white equivalent of a slip fraction correlated over tau.
    per_travel = 2.0 * params.slip_tau_s / dt_s
    slip = params.sigma_slip ** 2 * per_travel
    var_l = (wheel + slip * abs_left_m) * abs_left_m
    var_r = (wheel + slip * abs_right_m) * abs_right_m
    # J diag(var_l, var_r) J^T with J = d(d_center, d_theta)/d(d_left, d_right).
    return np.array([
        [0.25 * (var_l + var_r), 0.5 * (var_r - var_l) / track],
        [0.5 * (var_r - var_l) / track, (var_l + var_r) / track ** 2
         + params.sigma_scrub ** 2 * per_travel * abs_turn_rad * abs_turn_rad],
    ])


def step_from_wheels(params: OdometryParams, d_left_m: float, d_right_m: float, t_s: float,
                     dt_s: float) -> OdometryStep:
    """Eqs. 3.6-3.7 and the noise model for given wheel distances."""
    d_center = 0.5 * (d_right_m + d_left_m)
    d_theta = (d_right_m - d_left_m) / params.track_width_m
    cov = noise_covariance(params, abs(d_left_m), abs(d_right_m), abs(d_theta), dt_s)
    return OdometryStep(t_s=t_s, dt_s=dt_s, d_left_m=d_left_m, d_right_m=d_right_m,
                        d_center_m=d_center, d_theta_rad=d_theta, covariance=cov,
                        params=params)


def _is_count(value: object) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


class EncoderOdometry:
    """Turns cumulative encoder readings into OdometrySteps; remembers the last reading."""

    def __init__(self, params: OdometryParams) -> None:
        self.params = params
        self._last: EncoderReading | None = None
        self.last_reason = ""
        self._stats = {"accepted": 0, "first": 0, "duplicate": 0, "out_of_order": 0,
                       "invalid": 0, "reset": 0}

    @property
    def stats(self) -> dict[str, int]:
        """Counts of readings by outcome (a snapshot)."""
        return dict(self._stats)

    def _reject(self, reason: str) -> None:
        self._stats[reason] += 1
        self.last_reason = reason

    def _delta_counts(self, new: int, old: int) -> int:
        bits = self.params.counter_bits
        if bits is None:
            return int(new) - int(old)
        modulus = 1 << bits
        delta = (int(new) - int(old)) % modulus
        return delta - modulus if delta >= modulus // 2 else delta

    def update(self, reading: EncoderReading) -> OdometryStep | None:
        """The step since the previous accepted reading, or None (first / rejected)."""
        t = reading.t_s
        if not (isinstance(t, int | float) and math.isfinite(t)
                and _is_count(reading.left_counts) and _is_count(reading.right_counts)):
            self._reject("invalid")
            return None
        last = self._last
        if last is None:
            self._last = reading
            self._reject("first")
            return None
        dt = t - last.t_s
        if dt <= 0.0:
            self._reject("duplicate" if dt == 0.0 else "out_of_order")
            return None
        c_m = self.params.metres_per_count
        d_left = c_m * self._delta_counts(reading.left_counts, last.left_counts)  # eq. 3.5
        d_right = c_m * self._delta_counts(reading.right_counts, last.right_counts)
        self._last = reading
        limit_m = self.params.max_wheel_speed_m_s * dt + 2.0 * c_m
        if max(abs(d_left), abs(d_right)) > limit_m:
            self._reject("reset")  # counters restarted: the motion in this interval is lost
            return None
        self._stats["accepted"] += 1
        self.last_reason = "accepted"
        return step_from_wheels(self.params, d_left, d_right, t, dt)


def _arc_chord(d_center_m: float, d_theta_rad: float) -> tuple[float, float, float]:
    """Chord length of the arc and its derivatives by d_center and by d_theta."""
    half = 0.5 * d_theta_rad
    if abs(half) < 1e-6:
        sinc, dsinc = 1.0 - half * half / 6.0, -half / 3.0
    else:
        sinc = math.sin(half) / half
        dsinc = (half * math.cos(half) - math.sin(half)) / (half * half)
    return d_center_m * sinc, sinc, 0.5 * d_center_m * dsinc


def integrate_pose(x_m: float, y_m: float, yaw_rad: float,
                   step: OdometryStep) -> tuple[float, float, float]:
    """Eqs. 3.8-3.10 along the arc: the chord at the mid-step heading.

    The thesis uses the end heading theta_i with the arc length, which is first-order
    accurate; the chord form is exact for a step of constant curvature.
    """
    chord, _, _ = _arc_chord(step.d_center_m, step.d_theta_rad)
    mid = yaw_rad + 0.5 * step.d_theta_rad
    return (x_m + chord * math.cos(mid), y_m + chord * math.sin(mid),
            float(wrap_angle_rad(yaw_rad + step.d_theta_rad)))


def integrate_pose_estimate(pose: PoseEstimate, step: OdometryStep) -> PoseEstimate:
    """Dead reckoning with first-order covariance propagation (3x3 over x, y, yaw), the
    encoders' scale taken as exact (integrate_dead_reckoning with no scale error)."""
    covariance = dead_reckoning_covariance(pose.covariance, 0.0)
    return integrate_dead_reckoning(pose, covariance, step)[0]


def dead_reckoning_covariance(pose_covariance: NDArray, sigma_scale: float) -> NDArray[np.float64]:
    """The 5x5 covariance over (x, y, yaw, k_u, k_theta) of a start pose: its own 3x3 and
    the encoders' scale errors, independent of it, each with 1-sigma `sigma_scale`."""
    cov = np.zeros((5, 5))
    cov[:3, :3] = np.asarray(pose_covariance, dtype=float)
    cov[3, 3] = cov[4, 4] = sigma_scale ** 2
    return cov


def integrate_dead_reckoning(pose: PoseEstimate, covariance: NDArray, step: OdometryStep,
                             scale_drift_var: float = 0.0
                             ) -> tuple[PoseEstimate, NDArray[np.float64]]:
    """Dead reckoning with the encoders' scale errors (module docstring): the pose moved
    by the step as measured (k is zero-mean: nothing here measures it), and the 5x5
    covariance over (x, y, yaw, k_u, k_theta) propagated to first order. The true travel
    and turn are (1 - k) x the measured ones, so the step is off by -k x each;
    `scale_drift_var` (variance added to each k for this step) lets k wander.
    Returns the pose (its 3x3 block as covariance) and the 5x5 covariance."""
    x, y, yaw = integrate_pose(pose.x_m, pose.y_m, pose.yaw_rad, step)
    chord, sinc, dchord = _arc_chord(step.d_center_m, step.d_theta_rad)
    mid = pose.yaw_rad + 0.5 * step.d_theta_rad
    c, s = math.cos(mid), math.sin(mid)
    g = np.array([[sinc * c, dchord * c - 0.5 * chord * s],
                  [sinc * s, dchord * s + 0.5 * chord * c],
                  [0.0, 1.0]])
    f = np.eye(5)
    f[0, 2], f[1, 2] = -chord * s, chord * c
    f[:3, 3:] = -g * np.array([step.d_center_m, step.d_theta_rad])
    cov = f @ np.asarray(covariance, dtype=float) @ f.T
    cov[:3, :3] += g @ step.covariance @ g.T
    cov[3, 3] += scale_drift_var
    cov[4, 4] += scale_drift_var
    cov = 0.5 * (cov + cov.T)
    return PoseEstimate(t_s=step.t_s, x_m=x, y_m=y, yaw_rad=yaw, covariance=cov[:3, :3]), cov
