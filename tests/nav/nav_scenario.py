"""A synthetic drive for navigation tests: truth and sensors with the filter's models.

The truth is a curvy drive: speed and turn rate are sinusoids with random phases, plus
(optionally) a random part driven by white jerk exactly as the filter's motion model
assumes, plus a white lateral slip. The sensors follow the noise models the filter
assumes: odometry steps with the OdometryParams noise, a white compass, white GPS with its
reported sigma. With the sinusoids off and the jerks equal to the filter's process noise
the truth is a draw from the filter's own model, which is what a NEES test needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from nav.frames import yaw_rad_to_heading_deg
from nav.odometry import OdometryParams, OdometryStep, step_from_wheels
from nav.samples import CompassReading

PARAMS = OdometryParams(wheel_diameter_m=0.3, counts_per_rev=16000, gear_ratio=10.0,
                        track_width_m=0.55, counter_bits=32)


@dataclass
class Sample:
    t_s: float
    truth: tuple[float, float, float]  # x, y, yaw
    step: OdometryStep
    compass: CompassReading | None = None
    gps: tuple[float, float, float, float] | None = None  # x, y, sigma_e, sigma_n


@dataclass
class Scenario:
    samples: list[Sample] = field(default_factory=list)


def drive(seed: int, duration_s: float = 40.0, rate_hz: float = 50.0, gps_hz: float = 2.0,
          compass_every: int = 1, sigma_gps_m: tuple[float, float] = (0.44, 0.38),
          sigma_compass_deg: float = 0.25, sigma_lateral: float = 0.02,
          start: tuple[float, float, float] = (0.0, 0.0, 0.3),
          params: OdometryParams = PARAMS, speed_m_s: float = 0.6,
          turn_rad_s: float = 0.15, speed_wobble: float = 0.25,
          heading_jerk_rad_s3: float = 0.0, path_jerk_m_s3: float = 0.0,
          initial_turn: tuple[float, float] = (0.0, 0.0), gps_bias_fraction: float = 0.0,
          gps_bias_tau_s: float = 60.0,
          odometry_scale: tuple[float, float] = (0.0, 0.0),
          measured_covariance: bool = False) -> Scenario:
    """The drive (module docstring). Each step's covariance is the noise model at the true
    wheel travels; `measured_covariance`: at the wheels as measured, as the robot's
    EncoderOdometry computes it (step_from_wheels on the counts)."""
    rng = np.random.default_rng(seed)
    phase_v, phase_w = rng.uniform(0, 2 * math.pi, 2)
    # Random parts (rate, acceleration) of the turn rate and the speed, driven by white jerk.
    turn = np.array(initial_turn, dtype=float)
    accel = np.zeros(2)
    jerk_rng = np.random.default_rng(seed + 10_000_019)
    dt = 1.0 / rate_hz
    x, y, yaw = start
    out = Scenario()
    gps_every = round(rate_hz / gps_hz)
    sigma_c = math.radians(sigma_compass_deg)
    # GPS error: a Gauss-Markov bias (its share of the variance) plus white noise; the bias
    # starts in its stationary law, as a receiver that has been running a while.
    gps_rng = np.random.default_rng(seed + 20_000_003)
    sigma_bias = [math.sqrt(gps_bias_fraction) * s for s in sigma_gps_m]
    sigma_white = [math.sqrt(1.0 - gps_bias_fraction) * s for s in sigma_gps_m]
    bias = [sb * gps_rng.standard_normal() for sb in sigma_bias]
    phi = math.exp(-1.0 / (gps_hz * gps_bias_tau_s))
    n_steps = round(duration_s * rate_hz)
    normals = rng.standard_normal((n_steps, 2)).tolist()
    chol_h = _ca_cholesky(heading_jerk_rad_s3, dt)
    chol_u = _ca_cholesky(path_jerk_m_s3, dt)
    for k in range(1, n_steps + 1):
        t = k * dt
        tm = t - 0.5 * dt
        v = speed_m_s + speed_wobble * speed_m_s * math.sin(0.3 * tm + phase_v)
        w = turn_rad_s * math.sin(0.2 * tm + phase_w)
        # The random parts: the exact discrete constant-acceleration chain (increment, rate,
        # acceleration) with its white-jerk noise, as nav.ekf models it.
        dth_rand, turn = _ca_step(turn, chol_h, jerk_rng, dt)
        du_rand, accel = _ca_step(accel, chol_u, jerk_rng, dt)
        du, dth = v * dt + du_rand, w * dt + dth_rand
        d_l = du - 0.5 * params.track_width_m * dth
        d_r = du + 0.5 * params.track_width_m * dth
        half = 0.5 * dth
        chord = du * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)
        x += chord * math.cos(yaw + half)
        y += chord * math.sin(yaw + half)
        lateral = rng.normal(0.0, sigma_lateral * math.sqrt(dt))
        x -= lateral * math.sin(yaw + half)
        y += lateral * math.cos(yaw + half)
        yaw += dth
        nominal = step_from_wheels(params, d_l, d_r, t, dt)
        n0, n1 = normals[k - 1]
        c = nominal.covariance  # 2x2 Cholesky by hand: this loop runs 10^5 times in tests
        l00 = math.sqrt(c[0, 0])
        l10 = c[1, 0] / l00 if l00 > 0 else 0.0
        l11 = math.sqrt(max(c[1, 1] - l10 * l10, 0.0))
        # The encoders read (1 + k) times the true travel and turn (slip, track error).
        step = replace(nominal, d_center_m=(1.0 + odometry_scale[0]) * du + l00 * n0,
                       d_theta_rad=(1.0 + odometry_scale[1]) * dth + l10 * n0 + l11 * n1)
        if measured_covariance:
            half_track = 0.5 * params.track_width_m
            step = step_from_wheels(params, step.d_center_m - half_track * step.d_theta_rad,
                                    step.d_center_m + half_track * step.d_theta_rad, t, dt)
        sample = Sample(t, (x, y, yaw), step)
        if k % compass_every == 0:
            heading = yaw_rad_to_heading_deg(yaw + rng.normal(0.0, sigma_c))
            sample.compass = CompassReading(t, float(heading), is_true=True)
        if k % gps_every == 0:
            bias = [phi * b + math.sqrt(1.0 - phi * phi) * sb * gps_rng.standard_normal()
                    for b, sb in zip(bias, sigma_bias, strict=True)]
            sample.gps = (x + bias[0] + rng.normal(0, sigma_white[0]),
                          y + bias[1] + rng.normal(0, sigma_white[1]),
                          sigma_gps_m[0], sigma_gps_m[1])
        out.samples.append(sample)
    return out


def _ca_cholesky(q: float, dt: float) -> np.ndarray | None:
    if q <= 0.0:
        return None
    dt2, dt3 = dt * dt, dt ** 3
    cov = q * q * np.array([[dt3 * dt2 / 20.0, dt2 * dt2 / 8.0, dt3 / 6.0],
                            [dt2 * dt2 / 8.0, dt3 / 3.0, dt2 / 2.0],
                            [dt3 / 6.0, dt2 / 2.0, dt]])
    return np.linalg.cholesky(cov)


def _ca_step(rate_acc: np.ndarray, chol: np.ndarray | None, rng: np.random.Generator,
             dt: float) -> tuple[float, np.ndarray]:
    """One step of (increment, rate, acceleration) under white jerk: increment and new state."""
    rate, acc = float(rate_acc[0]), float(rate_acc[1])
    increment = rate * dt + 0.5 * acc * dt * dt
    new = np.array([rate + acc * dt, acc])
    if chol is not None:
        noise = chol @ rng.standard_normal(3)
        increment += noise[0]
        new += noise[1:]
    return increment, new
