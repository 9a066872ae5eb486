"""The mission daemon: the thesis's whole experiment as a state machine on one robot.

wait for a GPS fix and a heading -> view 1 (detect; if the target is not in view, turn
in place in steps and look again, up to a full turn) -> plan the next viewpoint -> drive
there (closed loop: nav.control's waypoint controller on the navigation pose; open loop:
the encoder-only turn-drive-turn-back manoeuvre) -> settle (stopped, heading steady) ->
view -> locate -> while the 95 % ellipse's semi-major axis exceeds the tolerance and the
view budget allows, plan and take another view -> report, motors stopped.

The daemon receives its ports (robot.interfaces.RobotBackend, a camera with
`capture(timeout_s) -> Capture | None`), its pacer (`wait(dt_s)`: sleeps on hardware,
steps the simulator in simulated time) and its event sink (the run log); it never reads
a clock of its own, so the simulator runs it far faster than real time. Every input it
feeds to the estimator (robot.mission_core.MissionCore), every output and every command
goes to the sink, in the order they happened, so replay can feed the same stream again.

Fail-safes (each stops the motors in the tick it is detected, and ends the mission with
its reason): a sensor silent beyond its timeout, no fix or heading at start-up, a stale
or invalid pose, leaving the geofence, the path, leg or mission time budget spent, the
camera silent. Long computations (detection, locate, planning) run only while stopped.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from config.errors import DegenerateGeometryError, InputError
from nav.control import (
    STOP,
    ManoeuvreConfig,
    Mode,
    OpenLoopManoeuvre,
    WaypointController,
    heading_error_deg,
    wheel_efforts,
)
from nav.frames import bearing_deg, heading_difference_deg, wrap_heading_deg
from nav.samples import CompassReading, EncoderReading, GpsFix, PoseEstimate, WheelCommand
from robot.interfaces import RobotBackend
from robot.mission_core import (
    Capture,
    CaptureOutcome,
    LocateOutcome,
    MissionCore,
    half_fov_deg,
    reacquire_headings_deg,
)
from robot.mission_settings import MissionSettings
from vision.detect import warm_up
from vision.planning import (
    PlanLimits,
    PlanNoise,
    ViewPose,
    plan_baseline,
    plan_next_view,
    predicted_covariance,
)
from vision.uncertainty import error_ellipse

# Run-log topics (robot/replay.py reads the same names).
TOPIC_GPS = "/sensors/gps"
TOPIC_COMPASS = "/sensors/compass"
TOPIC_ENCODERS = "/sensors/encoders"
TOPIC_IMAGE = "/camera/image"
TOPIC_COMMAND = "/control/command"
TOPIC_POSE = "/nav/pose"          # one per control tick: replay's tick marker
TOPIC_DETECTION = "/vision/detection"
TOPIC_LOCATE = "/vision/locate"   # one per locate: replay's locate marker
TOPIC_STATE = "/mission/state"
TOPIC_CONFIG = "/mission/config"
TOPIC_PLAN = "/mission/plan"
TOPIC_GOTO = "/mission/goto"      # a waypoint sent to an autopilot
TOPIC_TARGET_REPORT = "/mission/target_report"  # the located target sent to it
TOPIC_TRUTH = "/sim/truth"
TOPIC_TRUTH_TARGET = "/sim/target"  # the simulated target's UTM position, once at the start
TOPIC_WARM_UP = "/mission/warm_up"  # the detector's compile (vision.detect.warm_up), seconds
TOPIC_BEFORE_START = "/mission/before_start"  # samples stamped before the clock started: dropped
SAMPLE_TOPICS = {GpsFix: TOPIC_GPS, CompassReading: TOPIC_COMPASS, EncoderReading: TOPIC_ENCODERS}

# A backend that drives by waypoint (an autopilot in GUIDED: position targets only, no
# turning in place) reaches a viewpoint along the last APPROACH_M of the line from the
# predicted target, so it arrives facing it.
APPROACH_M = 3.0

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_INCOMPLETE = 4   # the mission ended without meeting its goal (reason given)


class Camera(Protocol):
    def capture(self, timeout_s: float = 5.0) -> Capture | None:
        """One frame, or None when none came within the timeout."""
        ...


class Pacer(Protocol):
    def wait(self, dt_s: float) -> None:
        """Until the next control tick (sleep on hardware, a simulator step in simulation)."""
        ...


class EventSink(Protocol):
    def write(self, topic: str, t_s: float, payload: Any) -> None: ...


class MemorySink:
    """Keeps every event in a list: tests, and runs without a log file."""

    def __init__(self) -> None:
        self.events: list[tuple[str, float, Any]] = []

    def write(self, topic: str, t_s: float, payload: Any) -> None:
        self.events.append((topic, t_s, payload))


class DiscardSink:
    """Keeps nothing: for runs whose log nobody reads (bench accuracy's missions). The
    mission skips building its per-tick records (the samples, the pose with its lat/lon,
    the command, the truth: ~6 % of a simulated mission's CPU) for a sink whose
    `keeps_events` is False; what it decides is the same with any sink (it never reads
    one back)."""

    keeps_events = False

    def write(self, topic: str, t_s: float, payload: Any) -> None:
        return None


class MissionInterrupted(BaseException):
    """SIGINT/SIGTERM arrived: stop the motors, write what we have, exit 128 + signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"signal {signum}")
        self.signum = signum


class State(StrEnum):
    WAIT_READY = "wait_ready"
    SETTLE = "settle"
    TURN = "turn"
    PLAN = "plan"
    DRIVE = "drive"
    MANOEUVRE = "manoeuvre"
    LOCATE = "locate"
    DONE = "done"          # reported (the goal met, or not: see status)
    FAILED = "failed"      # a fail-safe or an impossibility ended it


TERMINAL = (State.DONE, State.FAILED)


@dataclass
class Transition:
    t_s: float
    state: str
    previous: str
    reason: str


@dataclass
class PlanRecord:
    view: int                      # the view number (1-based) the plan is for
    x_m: float
    y_m: float
    leg_m: float
    predicted_semi_major_m: float
    predicted_cov_en: list[list[float]]
    achieved_semi_major_m: float | None = None


@dataclass(frozen=True)
class _Plan:
    """The next viewpoint (local ENU) and the target covariance predicted with it."""

    x_m: float
    y_m: float
    leg_m: float
    predicted_cov_en: np.ndarray   # 2x2, m^2 (vision.planning's bound, horizontal part)
    predicted_semi_major_m: float  # of its 95 % ellipse
    candidates: int


# Planned viewpoints keep this far inside the geofence (the drive there wanders).
GEOFENCE_MARGIN_M = 2.0


@dataclass
class MissionOutcome:
    status: str                    # ok | incomplete | failed | interrupted | error
    reason: str
    exit_code: int
    t_start_s: float
    t_end_s: float
    core: MissionCore
    transitions: list[Transition]
    plans: list[PlanRecord]
    path: list[tuple[float, float, float, float]]      # t, x, y, heading (navigation)
    truth_path: list[tuple[float, float, float, float]]  # t, easting, northing, heading
    captures: list[tuple[Capture, CaptureOutcome]]
    start_en: tuple[float, float] | None
    path_m: float
    last_command: tuple[float, float] = (0.0, 0.0)  # the last effort sent to the motors
    target_report: dict[str, Any] | None = None     # what was sent to the autopilot/GCS

    @property
    def duration_s(self) -> float:
        return self.t_end_s - self.t_start_s


@dataclass
class _Settle:
    since_s: float
    headings: deque = field(default_factory=deque)


def pose_dict(t_s: float, pose: PoseEstimate | None, core: MissionCore) -> dict[str, Any]:
    if pose is None:
        return {"t_s": t_s, "valid": False}
    out: dict[str, Any] = {"t_s": t_s, "valid": True, "pose_t_s": pose.t_s, "x_m": pose.x_m,
                           "y_m": pose.y_m, "yaw_rad": pose.yaw_rad,
                           "heading_deg": pose.heading_deg,
                           "covariance": np.asarray(pose.covariance, dtype=float).tolist()}
    if core.frame is not None:
        out["easting"] = core.frame.origin_e_m + pose.x_m
        out["northing"] = core.frame.origin_n_m + pose.y_m
        lat, lon = core.frame.to_latlon(pose.x_m, pose.y_m)
        out["latitude"], out["longitude"] = lat, lon
    return out


class Mission:
    """One mission on one backend. `run()` returns a MissionOutcome (never raises for a
    mission that fails; an unexpected exception is caught, the motors are stopped and the
    outcome says `error`; MissionInterrupted gives `interrupted`)."""

    def __init__(self, settings: MissionSettings, backend: RobotBackend, camera: Camera,
                 pacer: Pacer, sink: EventSink | None = None,
                 progress: Callable[[str], None] | None = None,
                 truth: Callable[[], tuple[float, float, float]] | None = None,
                 truth_target: tuple[float, float, float] | None = None) -> None:
        self.settings = settings
        self.cfg = settings.mission
        self.backend = backend
        self.camera = camera
        self.pacer = pacer
        self.sink = sink if sink is not None else MemorySink()
        # Per-tick records only for a sink that keeps them (DiscardSink does not).
        self._log_ticks = bool(getattr(self.sink, "keeps_events", True))
        self.progress = progress or (lambda text: None)
        self.truth = truth
        self.truth_target = truth_target
        self.core = MissionCore(settings)
        # An autopilot backend (robot.mission_hw.MavlinkRobot) drives by waypoint and has
        # no wheel encoders of its own; the serial robot and the simulator drive wheels.
        self.waypoint_drive = bool(getattr(backend, "drives_by_waypoint", False))
        self.has_encoders = bool(getattr(backend, "has_encoders", True))
        self._route: list[tuple[float, float]] = []
        self._route_from: tuple[float, float] = (0.0, 0.0)
        self._still: tuple[float, float, float] | None = None  # t, x, y where it last moved
        self.target_report: dict[str, Any] | None = None
        self.dt_s = 1.0 / self.cfg.control_rate_hz
        cam = settings.camera
        self.half_fov_deg = half_fov_deg(cam.cx, cam.width, cam.fx)
        self.state = State.WAIT_READY
        self.state_since_s = 0.0
        self.status = "running"
        self.reason = ""
        self.exit_code = EXIT_OK
        self.transitions: list[Transition] = []
        self.plans: list[PlanRecord] = []
        self.path: list[tuple[float, float, float, float]] = []
        self.truth_path: list[tuple[float, float, float, float]] = []
        self.captures: list[tuple[Capture, CaptureOutcome]] = []
        self.last_seen: dict[str, float] = {}
        self.start_en: tuple[float, float] | None = None
        self.path_m = 0.0
        self._prev_xy: tuple[float, float] | None = None
        self._settle: _Settle | None = None
        self._turn_target_deg = 0.0
        self._searched_deg = 0.0
        self._reacquire: list[float] | None = None
        self._face_deg: float | None = None
        self._controller: WaypointController | None = None
        self._manoeuvre: OpenLoopManoeuvre | None = None
        self._plan: _Plan | None = None
        self._leg_started_s = 0.0
        self._last_progress_s = -math.inf
        self._last_truth_s = -math.inf
        self._last_path_s = -math.inf
        self._command = STOP
        self.t0 = 0.0
        self.now = 0.0
        self.samples_before_start = 0  # dropped: stamped before the mission's clock started

    # ---- the loop ------------------------------------------------------------------------
    def run(self) -> MissionOutcome:
        # The detector's kernels compile (30-60 s in a fresh checkout, ~1 s from numba's
        # cache) before the clock starts, any motor command and the first frame: not on
        # view 1's frame while the start-up timeouts run
        wall_start_s = time.perf_counter()  # wall time: compiling is no simulated time
        warm_up(self.settings.detect, self.settings.target)
        warm_up_s = time.perf_counter() - wall_start_s
        self.t0 = self.now = self.backend.now_s()
        self.state_since_s = self.t0
        self.sink.write(TOPIC_CONFIG, self.t0, self.settings.to_dict())
        self.sink.write(TOPIC_WARM_UP, self.t0, {"seconds": warm_up_s})
        self.progress(f"detector warm-up: {warm_up_s:.2f} s")
        if self.truth_target is not None:
            e, n, u = self.truth_target
            self.sink.write(TOPIC_TRUTH_TARGET, self.t0, {"easting": e, "northing": n, "up": u})
        self._enter(State.WAIT_READY, "mission started: waiting for a GPS fix and a heading")
        try:
            while True:
                self._tick()
                if self.state in TERMINAL:
                    break
                self.pacer.wait(self.dt_s)
        except MissionInterrupted as sig:
            self._stop_motors()
            self.status, self.exit_code = "interrupted", 128 + sig.signum
            self.reason = f"interrupted by signal {sig.signum}"
            self._log_state("interrupted", self.reason)
        except Exception as err:  # motors first, then the error is reported by the caller
            self._stop_motors()
            self.status, self.exit_code = "error", EXIT_ERROR
            self.reason = f"{type(err).__name__}: {err}"
            self._log_state("error", self.reason)
        finally:
            self._stop_motors()
        self._report_target()
        return MissionOutcome(
            status=self.status, reason=self.reason, exit_code=self.exit_code,
            t_start_s=self.t0, t_end_s=self.now, core=self.core,
            transitions=self.transitions, plans=self.plans, path=self.path,
            truth_path=self.truth_path, captures=self.captures, start_en=self.start_en,
            path_m=self.path_m, last_command=(self._command.left, self._command.right),
            target_report=self.target_report)

    def _report_target(self) -> None:
        """The located target to the autopilot (and through it the GCS), when the backend
        takes one (robot.interfaces.TargetReporter): lat/lon, up, and the 95 % ellipse's
        semi-major axis and 2-sigma of up as the horizontal and vertical accuracy."""
        report = getattr(self.backend, "report_target", None)
        latest = self.core.latest
        if report is None or latest is None or latest.result is None:
            return
        d = latest.data
        if d.get("latitude") is None or d.get("longitude") is None:
            return
        cov = np.asarray(d["covariance_enu"], dtype=float)
        h_acc = float(d["ellipse_95"]["semi_major_m"])
        v_acc = 2.0 * math.sqrt(max(float(cov[2, 2]), 0.0))
        text = (f"avloc target {d['latitude']:.6f} {d['longitude']:.6f} "
                f"+-{h_acc:.1f}m {len(self.core.views)}v")
        payload = {"latitude": float(d["latitude"]), "longitude": float(d["longitude"]),
                   "up_m": float(d["up"]), "h_acc_m": h_acc, "v_acc_m": v_acc,
                   "text": text, "sent": False}
        try:
            report(payload["latitude"], payload["longitude"], payload["up_m"], h_acc, v_acc,
                   text)
            payload["sent"] = True
        except Exception as err:  # a lost link must not lose the result already written
            payload["error"] = f"{type(err).__name__}: {err}"
        self.target_report = payload
        self.sink.write(TOPIC_TARGET_REPORT, self.now, {"t_s": self.now, **payload})
        self.progress(f"[{self.now - self.t0:7.1f} s] target reported to the autopilot: "
                      + (text if payload["sent"] else f"FAILED ({payload['error']})"))

    def _tick(self) -> None:
        now = self.now = self.backend.now_s()
        batch = [*self.backend.read_encoders(), *self.backend.read_compass(),
                 *self.backend.read_gps()]
        batch = self._drop_before_start(batch)
        batch.sort(key=lambda s: s.t_s)  # stable: ties keep the order read
        log = self._log_ticks
        for sample in batch:
            topic = SAMPLE_TOPICS[type(sample)]
            if log:
                self.sink.write(topic, sample.t_s, sample)
            self.core.add_sample(sample)
            self.last_seen[topic] = now
        pose = self.core.tick(now)
        if log:
            self.sink.write(TOPIC_POSE, now, pose_dict(now, pose, self.core))
        self._record_path(now, pose)
        problem = self._failsafe(now, pose)
        if problem is not None:
            self._stop_motors()
            self._fail(problem)
            return
        command = self._step(now, pose)
        self._send(command)

    def _drop_before_start(self, batch: list[GpsFix | CompassReading | EncoderReading]
                           ) -> list[GpsFix | CompassReading | EncoderReading]:
        """The batch without the samples stamped before the mission's clock started.

        Live drivers read from the moment their ports open, which is before run() warms
        the detector up: a fresh compile takes 30-60 s idle and measured 248 s on the
        loaded 2-core machine (3 missions at once, load 16), and it holds the GIL for
        seconds at a time, so the reader threads deliver what they queued in bursts of a
        second or two stamped microseconds apart. Fed to the filter in the first tick,
        that backlog (6000 compass readings, 4000 encoder readings) took that tick 18-20 s,
        and in 2 runs of 3 the EKF's heading rates ran away inside it (a 1.9 s hole with
        its turn acceleration at 148 deg/s^2, then a burst that pins the heading but not
        its rates) and never came back: the heading spun through 150 deg while the robot
        stood still, and the mission failed on its distance budget with the nav pose
        jittering about. None of it is the mission's: the clock starts after the
        warm-up, the start-up timeout counts from there, and the robot may have been
        carried meanwhile. A sample with a non-finite time is kept (the filter refuses
        and counts it). The simulator stamps nothing before its start: no change there.
        """
        t0 = self.t0
        kept = [s for s in batch if not s.t_s < t0]
        dropped = len(batch) - len(kept)
        if dropped:
            self.samples_before_start += dropped
            times = [s.t_s for s in batch if s.t_s < t0]
            self.sink.write(TOPIC_BEFORE_START, self.now, {
                "t_s": self.now, "samples": dropped, "oldest_s": min(times),
                "newest_s": max(times)})
            self.progress(f"[{self.now - t0:7.1f} s] {dropped} sensor samples stamped before "
                          f"the start dropped (queued {t0 - min(times):.1f} s, while the "
                          "detector compiled)")
        return kept

    def _send(self, command: WheelCommand) -> None:
        self.backend.command(command)
        self._command = command
        if self._log_ticks:
            self.sink.write(TOPIC_COMMAND, self.now, {"t_s": self.now, "left": command.left,
                                                      "right": command.right,
                                                      "state": str(self.state)})

    def _stop_motors(self) -> None:
        try:
            self.backend.stop()
        finally:
            self._command = STOP
            self.sink.write(TOPIC_COMMAND, self.now, {"t_s": self.now, "left": 0.0,
                                                      "right": 0.0, "state": "stop"})

    def _record_path(self, now: float, pose: PoseEstimate | None) -> None:
        if pose is not None and all(math.isfinite(v) for v in (pose.x_m, pose.y_m)):
            if self._prev_xy is not None and self.start_en is not None:
                self.path_m += math.hypot(pose.x_m - self._prev_xy[0],
                                          pose.y_m - self._prev_xy[1])
            self._prev_xy = (pose.x_m, pose.y_m)
            if now - self._last_path_s >= 0.1:
                self._last_path_s = now
                self.path.append((now, pose.x_m, pose.y_m, pose.heading_deg))
        if self.truth is not None and now - self._last_truth_s >= 0.1:
            self._last_truth_s = now
            e, n, h = self.truth()
            self.truth_path.append((now, e, n, h))
            if self._log_ticks:
                self.sink.write(TOPIC_TRUTH, now, {"t_s": now, "easting": e, "northing": n,
                                                   "heading_deg": h})

    # ---- fail-safes ----------------------------------------------------------------------
    def _failsafe(self, now: float, pose: PoseEstimate | None) -> str | None:
        f = self.cfg.failsafe
        elapsed = now - self.t0
        if elapsed > f.max_mission_s:
            return f"mission time limit: {elapsed:.1f} s > {f.max_mission_s:g} s"
        if self.start_en is None:
            if elapsed > f.startup_timeout_s:
                missing = [name for name, ok in (("a GPS fix", self.core.pose is not None),
                                                 ("a compass heading",
                                                  self.core.last_compass is not None)) if not ok]
                return (f"start-up: no {' and no '.join(missing) or 'pose'} after "
                        f"{f.startup_timeout_s:g} s")
            return None
        for topic, name, timeout in ((TOPIC_GPS, "gps", f.gps_timeout_s),
                                     (TOPIC_COMPASS, "compass", f.compass_timeout_s),
                                     (TOPIC_ENCODERS, "encoders", f.encoders_timeout_s)):
            if topic == TOPIC_ENCODERS and not self.has_encoders:
                continue
            silent = now - self.last_seen.get(topic, self.t0)
            if silent > timeout:
                return f"sensor lost: {name} silent for {silent:.2f} s (timeout {timeout:g} s)"
        if pose is None or not all(math.isfinite(v) for v in (pose.x_m, pose.y_m, pose.yaw_rad,
                                                                pose.t_s)):
            return "invalid pose: the navigation source gave no finite pose"
        age = now - pose.t_s
        if age > f.pose_timeout_s:
            return f"stale pose: {age:.2f} s old (timeout {f.pose_timeout_s:g} s)"
        r = math.hypot(pose.x_m - self.start_en[0], pose.y_m - self.start_en[1])
        if r > f.geofence_radius_m:
            return f"left the geofence: {r:.1f} m from the start > {f.geofence_radius_m:g} m"
        if self.path_m > f.max_path_m:
            return f"distance budget spent: {self.path_m:.1f} m driven > {f.max_path_m:g} m"
        return None

    # ---- states --------------------------------------------------------------------------
    def _log_state(self, state: str, reason: str) -> None:
        self.sink.write(TOPIC_STATE, self.now, {"t_s": self.now, "state": state,
                                                "previous": str(self.state), "reason": reason})

    def _enter(self, state: State, reason: str) -> None:
        self.transitions.append(Transition(self.now, str(state), str(self.state), reason))
        self._log_state(str(state), reason)
        self.state = state
        self.state_since_s = self.now
        self.progress(f"[{self.now - self.t0:7.1f} s] {state}: {reason}")

    def _fail(self, reason: str) -> None:
        self.status, self.reason, self.exit_code = "failed", reason, EXIT_INCOMPLETE
        self._enter(State.FAILED, reason)

    def _finish(self, ok: bool, reason: str) -> None:
        self.status = "ok" if ok else "incomplete"
        self.reason = reason
        self.exit_code = EXIT_OK if ok else EXIT_INCOMPLETE
        self._enter(State.DONE, reason)

    def _settle_then_capture(self, reason: str) -> None:
        self._settle = _Settle(self.now)
        self._enter(State.SETTLE, reason)

    def _step(self, now: float, pose: PoseEstimate | None) -> WheelCommand:
        if self.state is State.WAIT_READY:
            if self.core.ready and pose is not None:
                self.start_en = (pose.x_m, pose.y_m)
                self._prev_xy = self.start_en
                self._settle_then_capture(
                    f"fix and heading: at ({pose.x_m:.2f}, {pose.y_m:.2f}) m, heading "
                    f"{pose.heading_deg:.1f} deg")
            return STOP
        assert pose is not None
        if self.state is State.SETTLE:
            return self._step_settle(now, pose)
        if self.state is State.TURN:
            return self._step_turn(pose)
        if self.state is State.PLAN:
            self._step_plan(pose)
            return STOP
        if self.state is State.DRIVE:
            return self._step_drive(now, pose)
        if self.state is State.MANOEUVRE:
            return self._step_manoeuvre(now)
        if self.state is State.LOCATE:
            self._step_locate()
            return STOP
        return STOP

    def _step_settle(self, now: float, pose: PoseEstimate) -> WheelCommand:
        s = self.cfg.settle
        st = self._settle
        assert st is not None
        st.headings.append((now, pose.heading_deg))
        while st.headings and st.headings[0][0] < now - s.window_s:
            st.headings.popleft()
        waited = now - st.since_s
        spread = 0.0
        if st.headings:
            ref = st.headings[-1][1]
            spread = max(abs(heading_difference_deg(h, ref)) for _, h in st.headings)
        steady = waited >= s.min_s and waited >= s.window_s and spread <= s.heading_tolerance_deg
        if steady:
            # The navigation heading must also agree with the window's compass readings:
            # a filter thrown off by a bad sample waits here for its gate to reset it.
            settled = self.core.settled_pose(now)
            steady = settled is not None and settled.consistent
        if steady or waited >= s.max_s:
            why = "settled" if steady else \
                f"settle timed out after {waited:.1f} s (heading spread {spread:.2f} deg" + \
                (", navigation heading disagrees with the compass)"
                 if spread <= s.heading_tolerance_deg else ")")
            self._capture(pose, why)
        return STOP

    def _step_turn(self, pose: PoseEstimate) -> WheelCommand:
        error = heading_error_deg(self._turn_target_deg, pose.heading_deg)
        if abs(error) <= self.cfg.settle.face_tolerance_deg:
            self._settle_then_capture(f"heading {pose.heading_deg:.1f} deg reached")
            return STOP
        c = self.settings.control
        effort = max(c.min_turn_effort, min(c.max_differential, c.gain_per_deg * abs(error)))
        return wheel_efforts(0.0, math.copysign(effort / c.gain_per_deg, error),
                             c.gain_per_deg, c.max_differential)

    def _turn_to(self, heading_deg: float, reason: str) -> None:
        self._turn_target_deg = float(wrap_heading_deg(heading_deg))
        self._enter(State.TURN, reason)

    # ---- views ---------------------------------------------------------------------------
    def _capture(self, pose: PoseEstimate, settle_reason: str) -> None:
        capture = self.camera.capture(self.cfg.failsafe.camera_timeout_s)
        if capture is None:
            self._fail(f"camera: no frame within {self.cfg.failsafe.camera_timeout_s:g} s")
            return
        self.sink.write(TOPIC_IMAGE, capture.t_s, capture)
        outcome = self.core.add_capture(capture)
        self.sink.write(TOPIC_DETECTION, capture.t_s, outcome)
        self.captures.append((capture, outcome))
        views = len(self.core.views)
        if outcome.view is not None:
            v = outcome.view
            self._reacquire = None
            what = (f"view {views}: target at pixel ({v.pixel[0]:.1f}, {v.pixel[1]:.1f}), "
                    f"bearing {v.bearing_deg:.1f} deg, range prior {v.range_prior_m:.1f} m "
                    f"({settle_reason})")
            if views == 1:
                self._enter(State.PLAN, what)
            else:
                self._enter(State.LOCATE, what)
            return
        if views == 0:
            step = self.cfg.search.step_deg
            if self.waypoint_drive:
                self._fail(f"target not in view ({outcome.reason}); this backend drives by "
                           "waypoint and cannot turn in place to search: point the robot at "
                           "the target")
                return
            if self._searched_deg + step <= self.cfg.search.max_turn_deg + 1e-9:
                self._searched_deg += step
                self._turn_to(pose.heading_deg + step,
                              f"target not in view ({outcome.reason}); searching: turn "
                              f"{step:g} deg ({self._searched_deg:g} of "
                              f"{self.cfg.search.max_turn_deg:g} deg)")
            else:
                self._fail(f"target not found: {self.core.captures} captures while turning "
                           f"{self._searched_deg:g} deg in {step:g} deg steps")
            return
        if self._reacquire is None and not self.waypoint_drive:
            face = self._face_deg if self._face_deg is not None else pose.heading_deg
            self._reacquire = reacquire_headings_deg(face, self.half_fov_deg,
                                                     self.cfg.search.reacquire_steps)
        if self._reacquire:
            target = self._reacquire.pop(0)
            self._turn_to(target, f"target not in view at viewpoint {views + 1}; looking at "
                                  f"{wrap_heading_deg(target):.1f} deg")
            return
        self._reacquire = None
        if self.core.latest is not None:
            self._finish(False, f"target lost: not found from viewpoint {views + 1}; "
                                f"reporting the {views}-view result")
        else:
            self._fail(f"target lost: not found from viewpoint {views + 1}")

    def _predicted_target(self) -> tuple[float, float, float]:
        """(x, y, sigma along the line of sight) of the target as known so far (local)."""
        latest = self.core.latest
        if latest is not None and latest.result is not None:
            r = latest.result
            cov = np.asarray(r.covariance_enu, dtype=float)[:2, :2]
            sigma = math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 0.0))
            return latest.data["local_east_m"], latest.data["local_north_m"], sigma
        v = self.core.views[-1]
        b = math.radians(v.bearing_deg)
        return (v.x_m + v.range_prior_m * math.sin(b), v.y_m + v.range_prior_m * math.cos(b),
                v.range_prior_sigma_m)

    def _plan_noise(self) -> PlanNoise:
        views = self.core.views
        s = self.settings
        return PlanNoise(sigma_position_m=float(np.mean([v.sigma_position_m for v in views])),
                         sigma_heading_deg=float(np.mean([v.sigma_heading_deg for v in views])),
                         sigma_pixel=s.sensors.camera.sigma_pixel_px,
                         target_diameter_m=s.target.diameter_m)

    def _target_up_m(self) -> float:
        """The target centre's height as known (the latest estimate; else camera height)."""
        latest = self.core.latest
        if latest is not None and latest.result is not None:
            return float(latest.data["up"])
        return float(self.settings.mount.up_m)

    def _plan_auto(self, pose: PoseEstimate, target: tuple[float, float, float]
                   ) -> _Plan | str:
        """vision.planning's next viewpoint (plan_baseline from view 1's pixel and range
        prior, plan_next_view about the current estimate), or why there is none."""
        b, f, s = self.cfg.baseline, self.cfg.failsafe, self.settings
        assert self.start_en is not None
        max_leg = min(b.max_leg_m, max(0.0, f.max_path_m - self.path_m))
        none = ("no viewpoint meets the constraints (field of view, leg and path budget, "
                "geofence, stand-off)")
        if max_leg < b.min_leg_m:
            return none + f": {max_leg:.1f} m of path left"
        limits = PlanLimits(max_leg_m=max_leg, min_leg_m=b.min_leg_m,
                            min_standoff_m=b.min_standoff_m, fov_margin_deg=b.fov_margin_deg,
                            max_view_angle_deg=b.max_view_angle_deg,
                            min_view_angle_deg=b.min_view_angle_deg,
                            geofence_center_en=self.start_en,
                            geofence_radius_m=f.geofence_radius_m - GEOFENCE_MARGIN_M,
                            grid_step_m=b.grid_step_m, grid_step_deg=b.grid_step_deg)
        views = [ViewPose(v.x_m, v.y_m, v.heading_deg) for v in self.core.views]
        latest = self.core.latest
        try:
            if latest is None and len(views) == 1:
                v = self.core.views[0]
                found = plan_baseline(s.camera, s.mount, views[0], v.pixel, v.range_prior_m,
                                      v.range_prior_sigma_m, self._plan_noise(), limits)
            else:
                cov = None if latest is None else latest.result.covariance_enu
                found = plan_next_view(s.camera, s.mount, views, target, self._plan_noise(),
                                       limits, target_covariance_enu=cov,
                                       start=ViewPose(pose.x_m, pose.y_m, pose.heading_deg))
        except (DegenerateGeometryError, InputError) as err:
            return f"{none} ({err})"
        return _Plan(found.pose.x_m, found.pose.y_m, found.leg_m,
                     np.asarray(found.covariance_enu, dtype=float)[:2, :2],
                     found.semi_major_95_m, found.candidates)

    def _plan_waypoint(self, pose: PoseEstimate, target: tuple[float, float, float],
                       wx: float, wy: float) -> _Plan:
        s = self.settings
        views = [ViewPose(v.x_m, v.y_m, v.heading_deg) for v in self.core.views]
        face = float(bearing_deg(target[0] - wx, target[1] - wy)) - s.mount.yaw_deg
        try:
            cov = predicted_covariance(s.camera, s.mount, [*views, ViewPose(wx, wy, face)],
                                       target, self._plan_noise())[:2, :2]
        except (DegenerateGeometryError, InputError, np.linalg.LinAlgError):
            cov = np.full((2, 2), np.nan)
        semi = error_ellipse(cov).semi_major_m if np.all(np.isfinite(cov)) else math.inf
        return _Plan(wx, wy, math.hypot(wx - pose.x_m, wy - pose.y_m), cov, semi, 1)

    def _step_plan(self, pose: PoseEstimate) -> None:
        b = self.cfg.baseline
        assert self.start_en is not None
        tx, ty, _ = self._predicted_target()
        target = (tx, ty, self._target_up_m())
        n = len(self.core.views)
        k = n + 1
        if b.mode == "waypoints":
            index = n - 1
            if index >= len(b.waypoints):
                self._finish(False, f"waypoints used up after {n} views; tolerance "
                                    f"{self.cfg.tolerance_m:g} m not met")
                return
            plan = self._plan_waypoint(pose, target, self.start_en[0] + b.waypoints[index][0],
                                       self.start_en[1] + b.waypoints[index][1])
        else:
            found = self._plan_auto(pose, target)
            if isinstance(found, str):
                if self.core.latest is not None:
                    self._finish(False, found)
                else:
                    self._fail(found)
                return
            plan = found
        self._plan = plan
        record = PlanRecord(view=k, x_m=plan.x_m, y_m=plan.y_m, leg_m=plan.leg_m,
                            predicted_semi_major_m=plan.predicted_semi_major_m,
                            predicted_cov_en=np.asarray(plan.predicted_cov_en).tolist())
        self.plans.append(record)
        self.sink.write(TOPIC_PLAN, self.now, {"t_s": self.now, **record.__dict__,
                                               "target_predicted_en": [tx, ty],
                                               "candidates": plan.candidates})
        self._leg_started_s = self.now
        what = (f"view {k} from ({plan.x_m:.1f}, {plan.y_m:.1f}) m, {plan.leg_m:.1f} m away; "
                f"predicted 95 % semi-major {plan.predicted_semi_major_m:.2f} m")
        if self.cfg.mode == "closed_loop" and self.waypoint_drive:
            # Arrive along the line from the predicted target: facing it, no turn needed.
            dx, dy = tx - plan.x_m, ty - plan.y_m
            norm = max(math.hypot(dx, dy), 1e-9)
            approach = (plan.x_m - APPROACH_M * dx / norm, plan.y_m - APPROACH_M * dy / norm)
            self._route = [approach, (plan.x_m, plan.y_m)]
            self._face_deg = float(bearing_deg(dx, dy))
            self._enter(State.DRIVE, what + f" (by waypoint: via ({approach[0]:.1f}, "
                                            f"{approach[1]:.1f}) m)")
            self._next_waypoint(pose)
        elif self.cfg.mode == "closed_loop":
            self._controller = WaypointController(self.settings.control, [(plan.x_m, plan.y_m)],
                                                  start_en=(pose.x_m, pose.y_m))
            self._enter(State.DRIVE, what)
        else:
            leg_heading = float(bearing_deg(plan.x_m - pose.x_m, plan.y_m - pose.y_m))
            face = float(bearing_deg(tx - plan.x_m, ty - plan.y_m))
            m = self.settings.manoeuvre
            cfg = ManoeuvreConfig(
                turn_deg=heading_difference_deg(leg_heading, pose.heading_deg),
                distance_m=plan.leg_m, turn_back_deg=heading_difference_deg(face, leg_heading),
                gain_per_deg=m.gain_per_deg, turn_effort=m.turn_effort,
                min_turn_effort=m.min_turn_effort, drive_effort=m.drive_effort,
                min_drive_effort=m.min_drive_effort, slow_distance_m=m.slow_distance_m,
                heading_tolerance_deg=m.heading_tolerance_deg, settle_s=m.settle_s,
                max_pose_age_s=m.max_pose_age_s)
            self._manoeuvre = OpenLoopManoeuvre(cfg)
            self._face_deg = face
            self._enter(State.MANOEUVRE, what + f" (open loop: turn {cfg.turn_deg:.1f} deg, "
                                                f"drive {cfg.distance_m:.1f} m, turn back "
                                                f"{cfg.turn_back_deg:.1f} deg)")

    def _leg_timeout(self, now: float) -> bool:
        if now - self._leg_started_s > self.cfg.failsafe.max_drive_s:
            self._stop_motors()
            self._fail(f"leg time limit: {now - self._leg_started_s:.1f} s > "
                       f"{self.cfg.failsafe.max_drive_s:g} s")
            return True
        return False

    def _next_waypoint(self, pose: PoseEstimate) -> None:
        """Send the route's next waypoint to the autopilot (GUIDED position target)."""
        assert self.core.frame is not None
        x, y = self._route[0]
        lat, lon = self.core.frame.to_latlon(x, y)
        self._route_from = (pose.x_m, pose.y_m)
        self._still = (self.now, pose.x_m, pose.y_m)
        self.backend.goto(lat, lon)  # type: ignore[attr-defined]
        self.sink.write(TOPIC_GOTO, self.now, {"t_s": self.now, "x_m": x, "y_m": y,
                                               "latitude": lat, "longitude": lon})

    def _waypoint_reached(self, now: float, pose: PoseEstimate) -> str | None:
        """Why the current route waypoint counts as reached (the autopilot's own rule,
        seen through our pose: inside the arrival radius or across the finish line), or
        stopped near it for 3 s (the autopilot arrived by its own estimate)."""
        c = self.settings.control
        x, y = self._route[0]
        dist = math.hypot(x - pose.x_m, y - pose.y_m)
        if dist <= c.arrival_radius_m:
            return f"within {c.arrival_radius_m:g} m"
        fx, fy = x - self._route_from[0], y - self._route_from[1]
        leg = math.hypot(fx, fy)
        if c.finish_line and leg > 1e-6:
            along = ((pose.x_m - x) * fx + (pose.y_m - y) * fy) / leg
            lateral = abs((pose.x_m - x) * fy - (pose.y_m - y) * fx) / leg
            width = c.finish_line_half_width_m
            if along >= 0.0 and (width is None or lateral <= width):
                return "finish line crossed"
        assert self._still is not None
        t0, x0, y0 = self._still
        if math.hypot(pose.x_m - x0, pose.y_m - y0) > 0.3:
            self._still = (now, pose.x_m, pose.y_m)
        elif now - t0 >= 3.0 and dist <= 3.0 * c.arrival_radius_m:
            return f"stopped {dist:.1f} m from it"
        return None

    def _step_drive_waypoints(self, now: float, pose: PoseEstimate) -> WheelCommand:
        if self._leg_timeout(now):
            return STOP
        why = self._waypoint_reached(now, pose)
        if why is not None:
            self._route.pop(0)
            if self._route:
                self._next_waypoint(pose)
            else:
                self._stop_motors()  # HOLD
                self._settle_then_capture(f"viewpoint reached by waypoint ({why}); facing "
                                          f"{self._face_deg:.1f} deg")
            return STOP
        if now - self._last_progress_s >= 2.0:
            self._last_progress_s = now
            x, y = self._route[-1]
            self.progress(f"[{now - self.t0:7.1f} s] drive: "
                          f"{math.hypot(x - pose.x_m, y - pose.y_m):.1f} m to go")
        return STOP

    def _step_drive(self, now: float, pose: PoseEstimate) -> WheelCommand:
        if self.waypoint_drive:
            return self._step_drive_waypoints(now, pose)
        assert self._controller is not None
        if self._leg_timeout(now):
            return STOP
        out = self._controller.update(pose, now)
        if out.mode is Mode.FINISHED:
            tx, ty, _ = self._predicted_target()
            self._face_deg = float(bearing_deg(tx - pose.x_m, ty - pose.y_m))
            how = out.arrival.reason if out.arrival is not None else "done"
            self._turn_to(self._face_deg, f"viewpoint reached ({how}); face the target")
            return STOP
        if now - self._last_progress_s >= 2.0:
            self._last_progress_s = now
            self.progress(f"[{now - self.t0:7.1f} s] drive: {out.distance_m:.1f} m to go")
        return out.command

    def _step_manoeuvre(self, now: float) -> WheelCommand:
        assert self._manoeuvre is not None
        if self._leg_timeout(now):
            return STOP
        out = self._manoeuvre.update(self.core.odometry_pose, now)
        if out.result is not None:
            self._settle_then_capture(
                f"manoeuvre done: encoders say {out.result.baseline_m:.2f} m baseline, "
                f"{out.result.heading_change_deg:.1f} deg turned")
            return STOP
        return out.command

    def _step_locate(self) -> None:
        outcome: LocateOutcome = self.core.locate()
        payload = dict(outcome.data) if outcome.result is not None else \
            {"error": outcome.error, "views": outcome.views}
        self.sink.write(TOPIC_LOCATE, self.now, payload)
        n = len(self.core.views)
        if outcome.result is None:
            if n < self.cfg.max_views:
                self._enter(State.PLAN, f"locate with {n} views failed ({outcome.error}); "
                                        "another view")
            elif self.core.latest is not None:
                self._finish(False, f"view budget spent; last locate failed: {outcome.error}")
            else:
                self._fail(f"no location: {outcome.error}")
            return
        semi = outcome.result.ellipse_95.semi_major_m
        for record in self.plans:
            if record.view == n:
                record.achieved_semi_major_m = semi
        r = outcome.data
        summary = (f"{n} views: target at ({r['local_east_m']:.2f}, {r['local_north_m']:.2f}) m, "
                   f"95 % semi-major {semi:.2f} m")
        if semi <= self.cfg.tolerance_m:
            self._finish(True, f"{summary} <= tolerance {self.cfg.tolerance_m:g} m")
        elif n >= self.cfg.max_views:
            self._finish(False, f"{summary} > tolerance {self.cfg.tolerance_m:g} m; view "
                                f"budget ({self.cfg.max_views}) spent")
        else:
            self._enter(State.PLAN, f"{summary} > tolerance {self.cfg.tolerance_m:g} m; "
                                    "another view")
