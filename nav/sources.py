"""The thesis's three navigation sources behind one interface (NavSource), selected by config.

These are pose sources (samples in, pose out), not drivers: the drivers that produce the
samples are robot/interfaces.py's GpsSource, CompassSource and EncoderSource.

- "encoders" (DeadReckoningSource): dead reckoning from the wheel encoders only
  (eqs. 3.4-3.10), with the odometry noise model propagated into a growing covariance;
  compass and GPS ignored.
- "gps_compass" (GpsCompassSource): the latest GPS fix and the latest compass heading,
  unfiltered (the thesis's OmniSTAR mode, sec. 3.6); covariance from the fix's sigma and
  the compass sigma.
- "ekf" (EkfSource): encoders, compass and GPS fused by nav.ekf.NavFilter.

Each source takes samples (`add`, or `add_encoder` / `add_compass` / `add_gps`) and gives a
PoseEstimate (x, y, yaw in the run's LocalEnuFrame, grid yaw) with its 3x3 covariance.
GPS fixes are turned into local x, y by the LocalEnuFrame given (or one placed at the
first valid fix); compass readings become grid yaw by adding the configured declination
and subtracting the frame's grid convergence (nav.geodesy.compass_to_grid_heading_deg).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Protocol

import numpy as np

from nav.ekf import GateDecision, NavFilter, gps_sigma_m
from nav.frames import heading_deg_to_yaw_rad
from nav.geodesy import LocalEnuFrame, compass_to_grid_heading_deg
from nav.nav_config import NavConfig
from nav.odometry import (
    EncoderOdometry,
    dead_reckoning_covariance,
    integrate_dead_reckoning,
)
from nav.samples import CompassReading, EncoderReading, GpsFix, PoseEstimate

Sample = EncoderReading | CompassReading | GpsFix


class NavSource(Protocol):
    """Samples in, pose out. Decisions (None when a source ignores that sensor)."""

    name: str

    def add_encoder(self, reading: EncoderReading) -> GateDecision | None: ...

    def add_compass(self, reading: CompassReading) -> GateDecision | None: ...

    def add_gps(self, fix: GpsFix) -> GateDecision | None: ...

    def add(self, sample: Sample) -> GateDecision | None: ...

    def pose(self, t_s: float | None = None) -> PoseEstimate | None: ...

    @property
    def stats(self) -> dict[str, dict[str, int]]: ...


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


class _Base:
    name = ""

    def __init__(self, config: NavConfig, frame: LocalEnuFrame | None) -> None:
        self.config = config
        self.frame = frame
        self._counts: dict[str, Counter[str]] = {
            s: Counter() for s in ("encoders", "compass", "gps")}

    def _frame_for(self, fix: GpsFix) -> LocalEnuFrame:
        if self.frame is None:
            self.frame = LocalEnuFrame.at(fix.lat_deg, fix.lon_deg)
            self._on_frame(self.frame)
        return self.frame

    def _on_frame(self, frame: LocalEnuFrame) -> None:
        pass

    @property
    def convergence_deg(self) -> float:
        return self.frame.convergence_deg if self.frame is not None else 0.0

    def add(self, sample: Sample) -> GateDecision | None:
        if isinstance(sample, EncoderReading):
            return self.add_encoder(sample)
        if isinstance(sample, CompassReading):
            return self.add_compass(sample)
        if isinstance(sample, GpsFix):
            return self.add_gps(sample)
        raise TypeError(f"not a navigation sample: {type(sample).__name__}")

    def _count(self, sensor: str, accepted: bool, reason: str) -> GateDecision:
        counts = self._counts[sensor]
        counts["accepted" if accepted else "rejected"] += 1
        if reason not in ("accepted", ""):
            counts[reason] += 1
        return GateDecision(accepted, math.nan, reason, sensor)

    @property
    def stats(self) -> dict[str, dict[str, int]]:
        out = {}
        for sensor, counts in self._counts.items():
            row = {"accepted": 0, "rejected": 0, "resets": 0}
            row.update(counts)
            out[sensor] = row
        return out


class DeadReckoningSource(_Base):
    """Dead reckoning from the encoders only, from a known start pose. Its covariance
    carries the encoders' scale errors (nav.odometry.integrate_dead_reckoning), with the
    EKF's prior `ekf.sigma_odometry_scale` and drift: the same unknowns, not learnt here."""

    name = "encoders"

    def __init__(self, config: NavConfig, frame: LocalEnuFrame | None = None,
                 initial: PoseEstimate | None = None) -> None:
        super().__init__(config, frame)
        self.odometry = EncoderOdometry(config.odometry.params())
        self._pose = initial or PoseEstimate(0.0, 0.0, 0.0, 0.0, np.zeros((3, 3)))
        self._covariance = dead_reckoning_covariance(self._pose.covariance,
                                                     config.ekf.sigma_odometry_scale)
        self._scale_drift_var_per_s = (config.ekf.sigma_odometry_scale_drift_per_sqrt_s ** 2
                                       if config.ekf.sigma_odometry_scale > 0 else 0.0)

    def add_encoder(self, reading: EncoderReading) -> GateDecision:
        step = self.odometry.update(reading)
        if step is None:
            reason = self.odometry.last_reason
            return self._count("encoders", reason == "first", reason)
        self._pose, self._covariance = integrate_dead_reckoning(
            self._pose, self._covariance, step, self._scale_drift_var_per_s * step.dt_s)
        return self._count("encoders", True, "accepted")

    def add_compass(self, reading: CompassReading) -> None:
        return None

    def add_gps(self, fix: GpsFix) -> None:
        return None

    def pose(self, t_s: float | None = None) -> PoseEstimate:
        return self._pose


class GpsCompassSource(_Base):
    """The latest fix and compass heading as they are (no filtering)."""

    name = "gps_compass"

    def __init__(self, config: NavConfig, frame: LocalEnuFrame | None = None,
                 initial: PoseEstimate | None = None) -> None:
        super().__init__(config, frame)
        self._xy: tuple[float, float, float, float, float] | None = None  # t, x, y, sx, sy
        self._yaw: tuple[float, float] | None = None  # t, yaw
        if initial is not None:
            self._yaw = (initial.t_s, initial.yaw_rad)

    def add_encoder(self, reading: EncoderReading) -> None:
        return None

    def add_compass(self, reading: CompassReading) -> GateDecision:
        if not _finite(reading.t_s, reading.heading_deg):
            return self._count("compass", False, "non_finite")
        if self._yaw is not None and reading.t_s <= self._yaw[0]:
            return self._count("compass", False, "out_of_order")
        grid_deg = compass_to_grid_heading_deg(reading.heading_deg,
                                               self.config.ekf.declination_deg,
                                               self.convergence_deg, reading.is_true)
        self._yaw = (reading.t_s, float(heading_deg_to_yaw_rad(grid_deg)))
        return self._count("compass", True, "accepted")

    def add_gps(self, fix: GpsFix) -> GateDecision:
        if not _finite(fix.t_s, fix.lat_deg, fix.lon_deg):
            return self._count("gps", False, "non_finite")
        sigmas = gps_sigma_m(fix, self.config.ekf.gps)
        if sigmas is None:
            return self._count("gps", False, "no_fix")
        if self._xy is not None and fix.t_s <= self._xy[0]:
            return self._count("gps", False, "out_of_order")
        x, y = self._frame_for(fix).to_local(fix.lat_deg, fix.lon_deg)
        self._xy = (fix.t_s, x, y, sigmas[0], sigmas[1])
        return self._count("gps", True, "accepted")

    def pose(self, t_s: float | None = None) -> PoseEstimate | None:
        if self._xy is None:
            return None
        t, x, y, sx, sy = self._xy
        if self._yaw is None:
            yaw, var_yaw = 0.0, math.pi ** 2
        else:
            yaw, var_yaw = self._yaw[1], math.radians(self.config.ekf.sigma_compass_deg) ** 2
            # The pose is as old as its older part: a GPS dropout must make it stale
            # even while the compass keeps reporting.
            t = min(t, self._yaw[0])
        return PoseEstimate(t, x, y, yaw, np.diag([sx * sx, sy * sy, var_yaw]))


class EkfSource(_Base):
    """Encoders, compass and GPS fused by the 8-state EKF."""

    name = "ekf"

    def __init__(self, config: NavConfig, frame: LocalEnuFrame | None = None,
                 initial: PoseEstimate | None = None) -> None:
        super().__init__(config, frame)
        self.odometry = EncoderOdometry(config.odometry.params())
        self.filter = NavFilter(config.ekf, initial, self.convergence_deg)
        self._has_pose = initial is not None

    def _on_frame(self, frame: LocalEnuFrame) -> None:
        self.filter.convergence_deg = frame.convergence_deg

    def add_encoder(self, reading: EncoderReading) -> GateDecision:
        step = self.odometry.update(reading)
        if step is None:
            reason = self.odometry.last_reason
            return self._count("encoders", reason == "first", reason)
        decision = self.filter.update_odometry(step)
        self._counts["encoders"]["accepted" if decision.accepted else "rejected"] += 1
        return decision

    def add_compass(self, reading: CompassReading) -> GateDecision:
        return self.filter.update_compass(reading)

    def add_gps(self, fix: GpsFix) -> GateDecision:
        if not _finite(fix.t_s, fix.lat_deg, fix.lon_deg):
            return self.filter.update_gps_fix(fix, lambda lat, lon: (math.nan, math.nan))
        decision = self.filter.update_gps_fix(fix, self._frame_for(fix).to_local)
        self._has_pose = self._has_pose or decision.accepted
        return decision

    def pose(self, t_s: float | None = None) -> PoseEstimate | None:
        if t_s is not None:
            self.filter.predict_to(t_s)
        return self.filter.pose() if self._has_pose else None

    @property
    def stats(self) -> dict[str, dict[str, int]]:
        out = self.filter.stats
        enc = super().stats["encoders"]
        enc.update({f"odometry_{k}": v for k, v in self.odometry.stats.items()})
        out["encoders"] = enc
        return out


_SOURCES = {"encoders": DeadReckoningSource, "gps_compass": GpsCompassSource,
            "ekf": EkfSource}


def make_source(config: NavConfig, frame: LocalEnuFrame | None = None,
                initial: PoseEstimate | None = None) -> NavSource:
    """The navigation source `config.source` names ("encoders", "gps_compass", "ekf")."""
    return _SOURCES[config.source](config, frame, initial)
