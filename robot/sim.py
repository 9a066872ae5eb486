"""A simulated differential-drive robot that produces exactly what the hardware would.

Kinematics (thesis eq. 3.3) are integrated on a fine fixed step (`integration_dt_s`) in
simulated time: `step(dt_s)` advances the world, never sleeps, and is deterministic for a
seed. The robot implements the driver Protocols of robot/interfaces.py (encoders, GPS,
compass, drive, clock), so a daemon cannot tell it from hardware:

- encoders: cumulative raw counts of each wheel's rotation (counts_per_rev on the motor
  shaft x gear_ratio per wheel turn), quantised, rolling over at `counter_bits`;
- GPS: WGS84 lat/lon fixes at `rate_hz` from the truth in the fixed UTM zone of the
  origin, with a first-order Gauss-Markov bias plus white noise, dropouts and jumps;
- compass: magnetic heading (true - declination) with noise, bias and rare spikes; the
  truth is in the grid (UTM) frame, so the meridian convergence at the origin is added;
- drive: normalised efforts -> wheel rim speeds through a first-order motor lag and the
  speed limit; ground speed = rim speed x (1 - slip) with terrain-dependent slip.

The truth stays accessible (`truth`, `truth_pose()`) for tests and benchmarks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from config.errors import InputError
from nav.frames import (
    heading_deg_to_yaw_rad,
    wrap_angle_rad,
    wrap_heading_deg,
    yaw_rad_to_heading_deg,
)
from nav.geodesy import UtmZone, grid_convergence_deg, latlon_to_utm, utm_to_latlon, zone_for
from nav.samples import CompassReading, EncoderReading, GpsFix, PoseEstimate, WheelCommand
from robot.sim_config import SimConfig

_EPS_S = 1e-9


@dataclass(frozen=True)
class TruthState:
    """The simulator's ground truth at `t_s` (local ENU metres, yaw CCW from East)."""

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    left_ground_mps: float
    right_ground_mps: float
    left_slip: float
    right_slip: float
    path_length_m: float

    @property
    def heading_deg(self) -> float:
        """Grid heading, clockwise from grid north, [0, 360)."""
        return float(yaw_rad_to_heading_deg(self.yaw_rad))


class _Stream:
    """Buffered draws from one numpy Generator: scalar draws are slow one by one."""

    def __init__(self, rng: np.random.Generator, block: int = 2048) -> None:
        self._rng = rng
        self._block = block
        self._normals = rng.standard_normal(block)
        self._uniforms = rng.random(block)
        self._i_n = 0
        self._i_u = 0

    def normal(self) -> float:
        if self._i_n >= self._block:
            self._normals = self._rng.standard_normal(self._block)
            self._i_n = 0
        value = self._normals[self._i_n]
        self._i_n += 1
        return float(value)

    def normal_pair(self) -> tuple[float, float]:
        """Two normal() draws, in order (one buffer read when both are in it)."""
        i = self._i_n
        if i + 2 > self._block:
            return self.normal(), self.normal()
        self._i_n = i + 2
        return float(self._normals[i]), float(self._normals[i + 1])

    def uniform(self) -> float:
        if self._i_u >= self._block:
            self._uniforms = self._rng.random(self._block)
            self._i_u = 0
        value = self._uniforms[self._i_u]
        self._i_u += 1
        return float(value)


class SimulatedRobot:
    """Differential-drive robot + encoders + GPS + compass in simulated time.

    Implements robot.interfaces.RobotBackend. `seed` overrides `config.seed`.
    """

    def __init__(self, config: SimConfig | None = None, seed: int | None = None) -> None:
        self.config = config if config is not None else SimConfig()
        cfg = self.config
        root = np.random.SeedSequence(cfg.seed if seed is None else int(seed))
        # One independent stream per error source: changing one sensor's rate or noise
        # leaves the others' draws unchanged.
        s_slip, s_gps, s_compass = (_Stream(np.random.default_rng(s)) for s in root.spawn(3))
        self._rng_slip, self._rng_gps, self._rng_compass = s_slip, s_gps, s_compass

        self.zone: UtmZone = zone_for(cfg.origin.lat_deg, cfg.origin.lon_deg)
        self.origin_en: tuple[float, float] = latlon_to_utm(cfg.origin.lat_deg,
                                                            cfg.origin.lon_deg, self.zone)
        # Truth lives on the UTM grid; a compass sees true (then magnetic) north. Over a
        # few hundred metres the convergence changes by thousandths of a degree, so the
        # value at the origin serves the whole run.
        self.convergence_deg = grid_convergence_deg(*self.origin_en, self.zone)

        g = cfg.robot
        self.circumference_m = math.pi * g.wheel_diameter_m
        self.counts_per_m = g.counts_per_rev * g.gear_ratio / self.circumference_m
        self._slip = cfg.terrain.params

        self._t = 0.0
        self._x = cfg.initial.x_m
        self._y = cfg.initial.y_m
        self._yaw = float(heading_deg_to_yaw_rad(cfg.initial.heading_deg))
        self._effort = (0.0, 0.0)
        self._rim = [0.0, 0.0]          # wheel rim speeds, m/s (what the encoders see)
        self._ground = [0.0, 0.0]
        self._wheel_m = [0.0, 0.0]      # cumulative rim travel, m
        self._path_m = 0.0
        sp = self._slip
        self._slip_gm = [sp.sigma * self._rng_slip.normal(), sp.sigma * self._rng_slip.normal()]
        self._bump_left_s = [0.0, 0.0]
        self._slip_now = [0.0, 0.0]
        self._phi_cache: dict[float, tuple[float, float, float]] = {}

        gps = cfg.gps
        self._gps_sigma_bias = (math.sqrt(gps.bias_variance_fraction) * gps.sigma_e_m,
                                math.sqrt(gps.bias_variance_fraction) * gps.sigma_n_m)
        self._gps_sigma_white = (math.sqrt(1.0 - gps.bias_variance_fraction) * gps.sigma_e_m,
                                 math.sqrt(1.0 - gps.bias_variance_fraction) * gps.sigma_n_m)
        # Start the bias in its stationary distribution, as a receiver that has run a while.
        self._gps_bias = [self._gps_sigma_bias[0] * self._rng_gps.normal(),
                          self._gps_sigma_bias[1] * self._rng_gps.normal()]
        self._gps_phi = math.exp(-1.0 / (gps.rate_hz * gps.bias_tau_s))

        self._period = {"enc": 1.0 / cfg.encoders.rate_hz, "gps": 1.0 / gps.rate_hz,
                        "compass": 1.0 / cfg.compass.rate_hz}
        self._next = {"enc": 0.0, "gps": 0.0, "compass": 0.0}
        self._queues: dict[str, list] = {"enc": [], "gps": [], "compass": []}
        self.gps_fixes_dropped = 0
        self._emit_due()  # first samples at t = 0, as a driver delivers on start-up

    # ---- Clock / DriveSink ---------------------------------------------------------------
    def now_s(self) -> float:
        return self._t

    def command(self, cmd: WheelCommand) -> None:
        left, right = float(cmd.left), float(cmd.right)
        if not (math.isfinite(left) and math.isfinite(right)):
            raise InputError(f"wheel command: efforts must be finite (got {left}, {right})")
        self._effort = (min(1.0, max(-1.0, left)), min(1.0, max(-1.0, right)))

    def stop(self) -> None:
        self._effort = (0.0, 0.0)

    # ---- sources -------------------------------------------------------------------------
    def read_encoders(self) -> list[EncoderReading]:
        out, self._queues["enc"] = self._queues["enc"], []
        return out

    def read_gps(self) -> list[GpsFix]:
        out, self._queues["gps"] = self._queues["gps"], []
        return out

    def read_compass(self) -> list[CompassReading]:
        out, self._queues["compass"] = self._queues["compass"], []
        return out

    # ---- truth ---------------------------------------------------------------------------
    @property
    def truth(self) -> TruthState:
        return TruthState(self._t, self._x, self._y, self._yaw, self._ground[0],
                          self._ground[1], self._slip_now[0], self._slip_now[1], self._path_m)

    def truth_pose(self) -> PoseEstimate:
        """The true pose as a PoseEstimate (zero covariance): closed loop on the truth."""
        return PoseEstimate(self._t, self._x, self._y, self._yaw)

    def local_from_latlon(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """Local ENU (east, north) metres of a WGS84 point, in this run's zone and origin."""
        e, n = latlon_to_utm(lat_deg, lon_deg, self.zone)
        return e - self.origin_en[0], n - self.origin_en[1]

    def wheel_counts(self) -> tuple[int, int]:
        """The raw counter values right now (what the next encoder sample will report)."""
        return self._counts(0), self._counts(1)

    # ---- simulation ----------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance simulated time by `dt_s` (split into steps of at most integration_dt_s)."""
        dt = float(dt_s)
        if not math.isfinite(dt) or dt < 0.0:
            raise InputError(f"sim.step: dt_s must be finite and >= 0 (got {dt_s!r})")
        if dt == 0.0:
            return
        n = max(1, math.ceil(dt / self.config.integration_dt_s - 1e-9))
        h = dt / n
        nxt = self._next
        for _ in range(n):
            self._substep(h)
            # _emit_due's own test, inlined: most sub-steps emit nothing (a daemon mission
            # steps 4 sub-steps a 50 Hz tick through here, ~7500 a mission).
            t_due = self._t + _EPS_S
            if t_due >= nxt["enc"] or t_due >= nxt["compass"] or t_due >= nxt["gps"]:
                self._emit_due()

    def run_for(self, duration_s: float, cmd: WheelCommand | None = None,
                dt_s: float = 0.02) -> None:
        """Hold `cmd` (if given) for `duration_s` in steps of `dt_s`; samples queue up."""
        if cmd is not None:
            self.command(cmd)
        end = self._t + duration_s
        while self._t < end - _EPS_S:
            self.step(min(dt_s, end - self._t))

    def _phis(self, h: float) -> tuple[float, float, float]:
        cached = self._phi_cache.get(h)
        if cached is None:
            tau_m = self.config.robot.motor_time_constant_s
            alpha = 1.0 - math.exp(-h / tau_m) if tau_m > 0.0 else 1.0
            phi = math.exp(-h / self._slip.tau_s)
            cached = (alpha, phi, math.sqrt(1.0 - phi * phi))
            self._phi_cache[h] = cached
        return cached

    def _substep(self, h: float) -> None:
        # Written on local names (each wheel spelled out, clamps as comparisons, the slip
        # two slip draws at once) because it runs ~7500 times a mission; the
        # arithmetic is the same expressions in the same order as the per-wheel loop it
        # replaced, and the draws the same in the same order, so the same numbers come out.
        sp = self._slip
        alpha, phi, q = self._phis(h)
        v_max = self.config.robot.max_wheel_speed_mps
        bump = self._bump_left_s
        stream = self._rng_slip
        if sp.bump_rate_hz > 0.0 and stream.uniform() < sp.bump_rate_hz * h:
            wheel = 0 if stream.uniform() < 0.5 else 1
            bump[wheel] = sp.bump_duration_s
        effort_l, effort_r = self._effort
        rim, gm = self._rim, self._slip_gm
        rim_l = rim[0] + alpha * (effort_l * v_max - rim[0])
        rim_r = rim[1] + alpha * (effort_r * v_max - rim[1])
        rim[0], rim[1] = rim_l, rim_r
        sigma = sp.sigma
        if sigma > 0.0:
            n_l, n_r = stream.normal_pair()
            gm[0] = phi * gm[0] + q * sigma * n_l
            gm[1] = phi * gm[1] + q * sigma * n_r
        mean = sp.mean
        slip_l = mean + gm[0]
        if bump[0] > 0.0:
            slip_l += sp.bump_slip
            bump[0] -= h
        slip_r = mean + gm[1]
        if bump[1] > 0.0:
            slip_r += sp.bump_slip
            bump[1] -= h
        # min(0.95, max(0.0, slip)) as comparisons (the same value, NaN included: 0.95)
        slip_l = slip_l if slip_l > 0.0 else 0.0
        slip_l = slip_l if slip_l < 0.95 else 0.95
        slip_r = slip_r if slip_r > 0.0 else 0.0
        slip_r = slip_r if slip_r < 0.95 else 0.95
        self._slip_now[0], self._slip_now[1] = slip_l, slip_r
        ground_l = rim_l * (1.0 - slip_l)
        ground_r = rim_r * (1.0 - slip_r)
        self._ground[0], self._ground[1] = ground_l, ground_r
        wheel_m = self._wheel_m
        wheel_m[0] += rim_l * h
        wheel_m[1] += rim_r * h
        v = 0.5 * (ground_l + ground_r)                                        # eq. 3.1
        w = (ground_r - ground_l) / (self.config.robot.track_width_m * sp.track_scale)  # 3.2
        half = 0.5 * w * h
        # Exact for a step of constant wheel speeds: the chord of the arc at mid-heading.
        chord = v * h * (math.sin(half) / half if abs(half) > 1e-9 else 1.0)
        yaw = self._yaw
        self._x += chord * math.cos(yaw + half)
        self._y += chord * math.sin(yaw + half)
        self._yaw = float(wrap_angle_rad(yaw + w * h))
        self._path_m += abs(v) * h
        self._t += h

    def _due(self, name: str) -> bool:
        if self._t + _EPS_S < self._next[name]:
            return False
        period = self._period[name]
        self._next[name] += period
        if self._next[name] <= self._t + _EPS_S:  # sensor faster than the step: catch up
            self._next[name] = self._t + period
        return True

    def _emit_due(self) -> None:
        if self._due("enc"):
            self._queues["enc"].append(EncoderReading(self._t, self._counts(0), self._counts(1)))
        if self._due("compass"):
            self._queues["compass"].append(self._compass_sample())
        if self._due("gps"):
            fix = self._gps_sample()
            if fix is not None:
                self._queues["gps"].append(fix)

    def _counts(self, wheel: int) -> int:
        g = self.config.robot
        initial = g.initial_counts_left if wheel == 0 else g.initial_counts_right
        raw = initial + math.floor(self._wheel_m[wheel] * self.counts_per_m)
        modulus = 1 << g.counter_bits
        raw %= modulus
        if g.counter_signed and raw >= modulus >> 1:
            raw -= modulus
        return raw

    def _compass_sample(self) -> CompassReading:
        c = self.config.compass
        rng = self._rng_compass
        true_deg = yaw_rad_to_heading_deg(self._yaw) + self.convergence_deg
        reading = true_deg - c.declination_deg + c.bias_deg + c.sigma_deg * rng.normal()
        spike = rng.uniform() < c.spike_rate_hz / c.rate_hz
        spike_deg = c.spike_sigma_deg * rng.normal()  # drawn always: keeps streams aligned
        if spike:
            reading += spike_deg
        return CompassReading(self._t, float(wrap_heading_deg(reading)), is_true=False)

    def _gps_sample(self) -> GpsFix | None:
        gps = self.config.gps
        rng = self._rng_gps
        phi = self._gps_phi
        q = math.sqrt(1.0 - phi * phi)
        err = [0.0, 0.0]
        for i in (0, 1):
            self._gps_bias[i] = phi * self._gps_bias[i] + q * self._gps_sigma_bias[i] * rng.normal()
            err[i] = self._gps_bias[i] + self._gps_sigma_white[i] * rng.normal()
        t = self._t
        if any(start <= t < end for start, end in gps.dropouts):
            self.gps_fixes_dropped += 1
            return None
        for jump in gps.jumps:
            if jump.t_s <= t < jump.t_s + jump.duration_s:
                err[0] += jump.d_east_m
                err[1] += jump.d_north_m
        lat, lon = utm_to_latlon(self.origin_en[0] + self._x + err[0],
                                 self.origin_en[1] + self._y + err[1], self.zone)
        return GpsFix(t_s=t, lat_deg=lat, lon_deg=lon, alt_m=0.0, quality=gps.quality,
                      num_satellites=gps.num_satellites, hdop=gps.hdop,
                      sigma_e_m=gps.sigma_e_m if gps.report_sigma else None,
                      sigma_n_m=gps.sigma_n_m if gps.report_sigma else None)
