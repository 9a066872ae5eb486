"""Proportional waypoint control (thesis eqs. 3.11-3.16) and the open-loop manoeuvre (6.1).

Pure: no clock (the caller passes `now_s`), no I/O. Poses are PoseEstimates in local ENU
(yaw CCW from East); headings are degrees clockwise from north via nav.frames.

Sign convention. The thesis's theta is counter-clockwise positive and its controller is
left = drive - differential, right = drive + differential (3.14-3.15) with
differential = gain x heading error (3.16). Our heading error is clockwise positive
(`heading_difference_deg(desired, current)`, wrapped to (-180, 180] so the robot always
turns the short way — the thesis's robot did not). A clockwise error must turn the robot
right, i.e. drive the LEFT wheel faster, so the differential is gain x the
counter-clockwise error: differential = -gain x error_cw. With that, 3.14-3.15 stand as
written: a positive (clockwise) error gives a negative differential, left > right.

Saturation keeps the turn: the differential is clipped to `max_differential`, then the
drive is reduced so that neither wheel exceeds 1 (turning has priority over speed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import pydantic
from pydantic import Field
from pydantic.dataclasses import dataclass as checked_dataclass

from config.errors import STRICT_CONFIG, InputError
from nav.frames import bearing_deg, heading_difference_deg, wrap_heading_deg
from nav.samples import PoseEstimate, WheelCommand

STOP = WheelCommand(0.0, 0.0)


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class ControllerConfig:
    """Gains and thresholds of the waypoint controller (config/control.yaml `control:`)."""

    gain_per_deg: float = Field(0.01, gt=0.0)        # eq. 3.16: effort per degree of error
    drive_effort: float = Field(0.6, gt=0.0, le=1.0)  # "Drive Speed" of 3.14-3.15
    min_drive_effort: float = Field(0.15, ge=0.0, le=1.0)  # floor while slowing down
    arrival_radius_m: float = Field(1.0, gt=0.0)     # thesis: 1 m
    slow_radius_m: float = Field(2.0, ge=0.0)        # slow down linearly inside this range
    turn_in_place_deg: float = Field(60.0, gt=0.0, le=180.0)  # |error| above: drive 0
    resume_drive_deg: float = Field(20.0, gt=0.0, le=180.0)   # ... until |error| below this
    min_turn_effort: float = Field(0.08, ge=0.0, le=1.0)  # overcome friction turning in place
    # 0.5 turns in place at up to 2 x 0.5 x v_max / track (95 deg/s on the default sim
    # robot): faster skid turns scrub on grass and whip a camera mast, and outrun the EKF's
    # turn-rate model (the compass then gets gated at every corner).
    max_differential: float = Field(0.5, gt=0.0, le=1.0)
    finish_line: bool = True  # also arrive on crossing the line through the waypoint
    finish_line_half_width_m: float | None = Field(5.0, gt=0.0)  # None: any lateral offset
    max_pose_age_s: float = Field(0.5, gt=0.0)       # older pose -> stop

    @pydantic.model_validator(mode="after")
    def _consistent(self) -> ControllerConfig:
        if self.resume_drive_deg > self.turn_in_place_deg:
            raise ValueError(f"resume_drive_deg must be <= turn_in_place_deg "
                             f"(got {self.resume_drive_deg} > {self.turn_in_place_deg})")
        if self.min_drive_effort > self.drive_effort:
            raise ValueError(f"min_drive_effort must be <= drive_effort "
                             f"(got {self.min_drive_effort} > {self.drive_effort})")
        return self


class Mode(StrEnum):
    DRIVE = "drive"
    TURN_IN_PLACE = "turn_in_place"
    FINISHED = "finished"
    STALE = "stale"      # pose older than max_pose_age_s: stopped
    INVALID = "invalid"  # non-finite pose or time: stopped


@dataclass(frozen=True)
class Arrival:
    """A waypoint reached: by entering the radius or by crossing its finish line."""

    index: int
    t_s: float
    reason: str  # "radius" | "finish_line"
    x_m: float
    y_m: float
    distance_m: float  # estimated distance to the waypoint at arrival


@dataclass(frozen=True)
class ControlOutput:
    command: WheelCommand
    mode: Mode
    waypoint_index: int           # the waypoint being driven to (len(route) when finished)
    distance_m: float = math.nan  # to that waypoint, from the pose
    desired_heading_deg: float = math.nan
    heading_error_deg: float = math.nan  # clockwise positive, (-180, 180]
    arrival: Arrival | None = None


def heading_to_waypoint_deg(x_m: float, y_m: float, waypoint_x_m: float,
                            waypoint_y_m: float) -> float:
    """Eqs. 3.11-3.13: heading (clockwise from north, [0, 360)) of the position error."""
    return float(bearing_deg(waypoint_x_m - x_m, waypoint_y_m - y_m))


def heading_error_deg(desired_heading_deg: float, heading_deg: float) -> float:
    """Signed turn from the current heading to the desired one: clockwise positive,
    wrapped to (-180, 180] so the turn is always the short way."""
    return float(heading_difference_deg(desired_heading_deg, heading_deg))


def wheel_efforts(drive: float, heading_error_cw_deg: float, gain_per_deg: float,
                  max_differential: float = 1.0) -> WheelCommand:
    """Eqs. 3.14-3.16 with saturation; a clockwise (positive) error speeds the left wheel."""
    differential = -gain_per_deg * heading_error_cw_deg  # CCW-positive, as the thesis's theta
    differential = max(-max_differential, min(max_differential, differential))
    headroom = max(0.0, 1.0 - abs(differential))
    drive = max(-headroom, min(headroom, drive))
    left = drive - differential    # eq. 3.14
    right = drive + differential   # eq. 3.15
    return WheelCommand(max(-1.0, min(1.0, left)), max(-1.0, min(1.0, right)))


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def _pose_problem(pose: PoseEstimate, now_s: float, max_age_s: float) -> Mode | None:
    if not _finite(pose.t_s, pose.x_m, pose.y_m, pose.yaw_rad, now_s):
        return Mode.INVALID
    if now_s - pose.t_s > max_age_s:
        return Mode.STALE
    return None


class WaypointController:
    """Drives through `waypoints_en` (local ENU metres) in order, one update per pose.

    The first leg starts where the robot is at the first update (or `start_en`); each
    later leg starts at the previous waypoint. A waypoint is reached inside
    `arrival_radius_m`, or on crossing the finish line: the line through the waypoint
    perpendicular to its leg (within `finish_line_half_width_m` of the waypoint), so a
    robot that just missed the radius goes on instead of circling back.
    """

    def __init__(self, config: ControllerConfig, waypoints_en: Sequence[Sequence[float]],
                 start_en: Sequence[float] | None = None) -> None:
        self.config = config
        points: list[tuple[float, float]] = []
        for i, wp in enumerate(waypoints_en):
            if len(wp) != 2 or not _finite(float(wp[0]), float(wp[1])):
                raise InputError(f"route.waypoints[{i}]: must be a finite (east, north) pair "
                                 f"(got {tuple(wp)!r})")
            points.append((float(wp[0]), float(wp[1])))
        if not points:
            raise InputError("route.waypoints: at least one waypoint is needed")
        if start_en is not None and not _finite(float(start_en[0]), float(start_en[1])):
            raise InputError(f"route.start: must be finite (got {tuple(start_en)!r})")
        self.waypoints: tuple[tuple[float, float], ...] = tuple(points)
        self._leg_start = None if start_en is None else (float(start_en[0]), float(start_en[1]))
        self.index = 0
        self.arrivals: list[Arrival] = []
        self._turning = False
        self._prev_along: float | None = None
        self.stale_count = 0
        self.invalid_count = 0

    @property
    def finished(self) -> bool:
        return self.index >= len(self.waypoints)

    @property
    def leg_start(self) -> tuple[float, float] | None:
        return self._leg_start

    def _finish_line_crossed(self, x: float, y: float) -> bool:
        """Did the robot just go from before to past the waypoint's finish line?"""
        if not self.config.finish_line or self._leg_start is None:
            return False
        wx, wy = self.waypoints[self.index]
        ux, uy = wx - self._leg_start[0], wy - self._leg_start[1]
        length = math.hypot(ux, uy)
        if length < 1e-9:
            return False
        ux, uy = ux / length, uy / length
        along = (x - wx) * ux + (y - wy) * uy       # > 0: past the line
        lateral = abs(-(x - wx) * uy + (y - wy) * ux)
        prev, self._prev_along = self._prev_along, along
        half_width = self.config.finish_line_half_width_m
        return (prev is not None and prev < 0.0 <= along
                and (half_width is None or lateral <= half_width))

    def _advance(self, pose: PoseEstimate, reason: str, distance_m: float) -> Arrival:
        arrival = Arrival(self.index, pose.t_s, reason, pose.x_m, pose.y_m, distance_m)
        self.arrivals.append(arrival)
        self._leg_start = self.waypoints[self.index]
        self.index += 1
        self._prev_along = None
        self._turning = False
        return arrival

    def update(self, pose: PoseEstimate, now_s: float) -> ControlOutput:
        """The wheel command for this pose; stops when finished, stale or invalid."""
        cfg = self.config
        problem = _pose_problem(pose, now_s, cfg.max_pose_age_s)
        if problem is Mode.INVALID:
            self.invalid_count += 1
            return ControlOutput(STOP, Mode.INVALID, self.index)
        if problem is Mode.STALE:
            self.stale_count += 1
            return ControlOutput(STOP, Mode.STALE, self.index)
        if self.finished:
            return ControlOutput(STOP, Mode.FINISHED, self.index)
        if self._leg_start is None:
            self._leg_start = (pose.x_m, pose.y_m)

        arrival = None
        while not self.finished:
            wx, wy = self.waypoints[self.index]
            distance = math.hypot(wx - pose.x_m, wy - pose.y_m)
            if distance <= cfg.arrival_radius_m:
                arrival = self._advance(pose, "radius", distance)
            elif self._finish_line_crossed(pose.x_m, pose.y_m):
                arrival = self._advance(pose, "finish_line", distance)
            else:
                break
        if self.finished:
            return ControlOutput(STOP, Mode.FINISHED, self.index, arrival=arrival)

        desired = heading_to_waypoint_deg(pose.x_m, pose.y_m, wx, wy)  # eqs. 3.11-3.13
        error = heading_error_deg(desired, pose.heading_deg)
        if self._turning:
            self._turning = abs(error) > cfg.resume_drive_deg
        else:
            self._turning = abs(error) > cfg.turn_in_place_deg
        if self._turning:
            effort = max(cfg.min_turn_effort, min(cfg.max_differential,
                                                  cfg.gain_per_deg * abs(error)))
            command = wheel_efforts(0.0, math.copysign(effort / cfg.gain_per_deg, error),
                                    cfg.gain_per_deg, cfg.max_differential)
            return ControlOutput(command, Mode.TURN_IN_PLACE, self.index, distance, desired,
                                 error, arrival)
        drive = cfg.drive_effort
        if cfg.slow_radius_m > 0.0 and distance < cfg.slow_radius_m:
            drive = max(cfg.min_drive_effort, drive * distance / cfg.slow_radius_m)
        # Less speed while the heading is still far off: a tighter, overshoot-free turn.
        drive *= max(0.0, 1.0 - abs(error) / cfg.turn_in_place_deg)
        command = wheel_efforts(drive, error, cfg.gain_per_deg, cfg.max_differential)
        return ControlOutput(command, Mode.DRIVE, self.index, distance, desired, error, arrival)


# ---- the thesis's open-loop manoeuvre (section 6.1) ----------------------------------------


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class ManoeuvreConfig:
    """Turn `turn_deg` (clockwise positive), drive `distance_m`, turn back `turn_back_deg`
    (default: back to the starting heading), then settle: the second view is taken there.
    """

    turn_deg: float = Field(ge=-180.0, le=180.0)
    distance_m: float = Field(gt=0.0)
    turn_back_deg: float | None = Field(None, ge=-180.0, le=180.0)
    gain_per_deg: float = Field(0.01, gt=0.0)
    turn_effort: float = Field(0.3, gt=0.0, le=1.0)
    min_turn_effort: float = Field(0.05, ge=0.0, le=1.0)
    drive_effort: float = Field(0.4, gt=0.0, le=1.0)
    min_drive_effort: float = Field(0.08, ge=0.0, le=1.0)
    slow_distance_m: float = Field(0.5, ge=0.0)
    heading_tolerance_deg: float = Field(1.0, gt=0.0)
    settle_s: float = Field(0.5, ge=0.0)
    max_pose_age_s: float = Field(0.5, gt=0.0)


class Phase(StrEnum):
    IDLE = "idle"
    TURN = "turn"
    DRIVE = "drive"
    TURN_BACK = "turn_back"
    SETTLE = "settle"
    DONE = "done"


@dataclass(frozen=True)
class ManoeuvreResult:
    """What the odometry says the manoeuvre did: the baseline between the two views."""

    start: PoseEstimate
    end: PoseEstimate
    baseline_m: float
    heading_change_deg: float  # end heading - start heading, clockwise positive


@dataclass(frozen=True)
class ManoeuvreOutput:
    command: WheelCommand
    phase: Phase
    result: ManoeuvreResult | None = None
    held: bool = False  # stopped for a stale or invalid pose (the phase is kept)


class OpenLoopManoeuvre:
    """The encoder-only target-acquisition move of section 6.1 as a state machine.

    Feed it the dead-reckoning pose (nav.odometry) each control tick. Turns are in place
    and proportional (clipped to [min_turn_effort, turn_effort]); the drive holds the
    turned heading and slows over the last `slow_distance_m`.
    """

    def __init__(self, config: ManoeuvreConfig) -> None:
        self.config = config
        self.phase = Phase.IDLE
        self.result: ManoeuvreResult | None = None
        self._start: PoseEstimate | None = None
        self._drive_from: tuple[float, float] | None = None
        self._target_deg = 0.0
        self._settle_until = 0.0

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    def _turn(self, pose: PoseEstimate) -> tuple[WheelCommand, bool]:
        cfg = self.config
        error = heading_error_deg(self._target_deg, pose.heading_deg)
        if abs(error) <= cfg.heading_tolerance_deg:
            return STOP, True
        effort = max(cfg.min_turn_effort, min(cfg.turn_effort, cfg.gain_per_deg * abs(error)))
        return wheel_efforts(0.0, math.copysign(effort / cfg.gain_per_deg, error),
                             cfg.gain_per_deg, 1.0), False

    def update(self, pose: PoseEstimate, now_s: float) -> ManoeuvreOutput:
        cfg = self.config
        if self.phase is Phase.DONE:
            return ManoeuvreOutput(STOP, self.phase, self.result)
        if _pose_problem(pose, now_s, cfg.max_pose_age_s) is not None:
            return ManoeuvreOutput(STOP, self.phase, held=True)
        if self.phase is Phase.IDLE:
            self._start = pose
            self._target_deg = float(wrap_heading_deg(pose.heading_deg + cfg.turn_deg))
            self.phase = Phase.TURN
        if self.phase is Phase.TURN:
            command, reached = self._turn(pose)
            if not reached:
                return ManoeuvreOutput(command, self.phase)
            self.phase = Phase.DRIVE
            self._drive_from = (pose.x_m, pose.y_m)
        if self.phase is Phase.DRIVE:
            assert self._drive_from is not None
            travelled = math.hypot(pose.x_m - self._drive_from[0],
                                   pose.y_m - self._drive_from[1])
            remaining = cfg.distance_m - travelled
            if remaining > 0.0:
                drive = cfg.drive_effort
                if cfg.slow_distance_m > 0.0 and remaining < cfg.slow_distance_m:
                    drive = max(cfg.min_drive_effort, drive * remaining / cfg.slow_distance_m)
                error = heading_error_deg(self._target_deg, pose.heading_deg)
                return ManoeuvreOutput(wheel_efforts(drive, error, cfg.gain_per_deg), self.phase)
            assert self._start is not None
            back = -cfg.turn_deg if cfg.turn_back_deg is None else cfg.turn_back_deg
            self._target_deg = float(wrap_heading_deg(self._target_deg + back))
            self.phase = Phase.TURN_BACK
        if self.phase is Phase.TURN_BACK:
            command, reached = self._turn(pose)
            if not reached:
                return ManoeuvreOutput(command, self.phase)
            self.phase = Phase.SETTLE
            self._settle_until = now_s + cfg.settle_s
        if self.phase is Phase.SETTLE:
            if now_s < self._settle_until:
                return ManoeuvreOutput(STOP, self.phase)
            assert self._start is not None
            start = self._start
            self.result = ManoeuvreResult(
                start=start, end=pose,
                baseline_m=math.hypot(pose.x_m - start.x_m, pose.y_m - start.y_m),
                heading_change_deg=heading_error_deg(pose.heading_deg, start.heading_deg))
            self.phase = Phase.DONE
        return ManoeuvreOutput(STOP, self.phase, self.result)
