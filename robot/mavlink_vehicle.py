"""The rig's MAVLink vehicle: a GUIDED-mode rover (as ArduPilot Rover behaves) over
robot.sim.SimulatedRobot, on 127.0.0.1 UDP.

`MavlinkVehicle(robot).start()` binds a UDP port and returns the connection string a
client passes to pymavlink (`udpout:127.0.0.1:PORT`); it answers whoever spoke last,
as an autopilot's telemetry port does. One thread (`control_rate_hz`) does everything:

- receives: HEARTBEAT (the client's; in GUIDED, none for `gcs_failsafe_s` switches to
  HOLD), COMMAND_LONG SET_MESSAGE_INTERVAL / DO_SET_MODE / COMPONENT_ARM_DISARM /
  REQUEST_MESSAGE (each answered with a COMMAND_ACK; anything else UNSUPPORTED),
  SET_MODE, SET_POSITION_TARGET_GLOBAL_INT (honoured in GUIDED only, as ArduPilot does;
  echoed with POSITION_TARGET_GLOBAL_INT), CAMERA_TRACKING_GEO_STATUS and STATUSTEXT
  (kept in `target_reports` / `statustexts`);
- steps the simulation in real time x `time_scale` (or leaves that to the rig:
  `step_robot=False`), and in GUIDED with a target, armed, drives the robot there with
  nav.control.WaypointController on the truth or on `nav_source`'s estimate;
- sends HEARTBEAT at 1 Hz and, only once asked with SET_MESSAGE_INTERVAL (as real
  autopilots), GLOBAL_POSITION_INT, GPS_RAW_INT (the simulator's noisy fixes),
  ATTITUDE, VFR_HUD, WHEEL_DISTANCE and POSITION_TARGET_GLOBAL_INT.

Modes are ArduPilot Rover's custom modes: MANUAL 0 (the vehicle leaves the wheels
alone, so another driver may command the robot), HOLD 4 (stopped), GUIDED 15.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from nav.control import ControllerConfig, Mode, WaypointController
from nav.frames import heading_deg_to_yaw_rad, wrap_heading_deg
from nav.geodesy import utm_to_latlon
from nav.samples import CompassReading, GpsFix, PoseEstimate, WheelCommand
from nav.sources import NavSource
from robot.mavlink_backend import DIALECT, ROVER_MODES, mavlink2, mavutil
from robot.sim import SimulatedRobot

MANUAL, HOLD, GUIDED = ROVER_MODES["MANUAL"], ROVER_MODES["HOLD"], ROVER_MODES["GUIDED"]
SUPPORTED_MODES = frozenset(ROVER_MODES.values())
_m = mavlink2
STREAMABLE = {_m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, _m.MAVLINK_MSG_ID_GPS_RAW_INT,
              _m.MAVLINK_MSG_ID_ATTITUDE, _m.MAVLINK_MSG_ID_VFR_HUD,
              _m.MAVLINK_MSG_ID_WHEEL_DISTANCE, _m.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT,
              _m.MAVLINK_MSG_ID_HEARTBEAT}
_DEFAULT_INTERVAL_S = {_m.MAVLINK_MSG_ID_HEARTBEAT: 1.0}  # all else off until asked
_POSITION_IGNORED = (_m.POSITION_TARGET_TYPEMASK_X_IGNORE | _m.POSITION_TARGET_TYPEMASK_Y_IGNORE)
_GLOBAL_FRAMES = {_m.MAV_FRAME_GLOBAL_INT, _m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                  _m.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}


@dataclass(frozen=True)
class TargetReport:
    """A CAMERA_TRACKING_GEO_STATUS the vehicle received (vehicle monotonic time)."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    h_acc_m: float
    v_acc_m: float
    tracking_status: int
    source_system: int


class MavlinkVehicle:
    """See the module docstring. `lock` guards the robot when another thread (the rig)
    also uses it; `pose_fn` overrides where the vehicle thinks it is (default: the
    truth, or `nav_source`'s estimate fed with the samples the vehicle pulls)."""

    def __init__(self, robot: SimulatedRobot, *, host: str = "127.0.0.1", port: int = 0,
                 lock: threading.Lock | threading.RLock | None = None,
                 controller: ControllerConfig | None = None, step_robot: bool = True,
                 time_scale: float = 1.0, pull_sensors: bool = True,
                 nav_source: NavSource | None = None,
                 pose_fn: Callable[[], PoseEstimate] | None = None,
                 control_rate_hz: float = 50.0, system_id: int = 1, component_id: int = 1,
                 gcs_failsafe_s: float | None = 5.0) -> None:
        if not (time_scale > 0 and control_rate_hz > 0):
            raise ValueError("time_scale and control_rate_hz must be > 0")
        self.robot = robot
        self.host, self.port = host, port
        self._robot_lock = lock if lock is not None else threading.RLock()
        self.controller_config = controller or ControllerConfig()
        self.step_robot = step_robot
        self.time_scale = float(time_scale)
        self.pull_sensors = pull_sensors
        self.nav_source = nav_source
        self._pose_fn = pose_fn
        self.period_s = 1.0 / control_rate_hz
        self.system_id, self.component_id = system_id, component_id
        self.gcs_failsafe_s = gcs_failsafe_s

        self._state = threading.Lock()
        self.mode = MANUAL
        self.armed = False
        self.target_latlon: tuple[float, float] | None = None
        self.target_en: tuple[float, float] | None = None
        self.arrived = False
        self.target_reports: list[TargetReport] = []
        self.statustexts: list[tuple[float, int, str]] = []
        self.received: Counter[str] = Counter()
        self.acks: Counter[str] = Counter()
        self.ignored_targets = 0
        self.last_client_heartbeat_s: float | None = None
        self.intervals_s: dict[int, float] = dict(_DEFAULT_INTERVAL_S)
        self._next_due: dict[int, float] = {}
        self._controller: WaypointController | None = None
        self._last_fix: GpsFix | None = None
        self._last_command = WheelCommand(0.0, 0.0)
        self._conn: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._boot_s = 0.0
        self.error: str | None = None

    # ---- lifecycle ----------------------------------------------------------------------
    def start(self) -> str:
        """Bind the UDP port, start the vehicle thread; return the client's connection
        string (`udpout:HOST:PORT`)."""
        conn = mavutil.mavlink_connection(f"udpin:{self.host}:{self.port}",
                                          source_system=self.system_id,
                                          source_component=self.component_id, dialect=DIALECT,
                                          udp_timeout=5)  # a client silent 5 s is dropped
        self._conn = conn
        self.port = conn.port.getsockname()[1]
        self._boot_s = time.monotonic()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mavlink-vehicle", daemon=True)
        self._thread.start()
        return self.connection_string

    @property
    def connection_string(self) -> str:
        return f"udpout:{self.host}:{self.port}"

    def stop(self) -> None:
        """Stop the thread, the robot's wheels (if the vehicle drove them), the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        if self.mode != MANUAL:
            with self._robot_lock:
                self.robot.stop()
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> MavlinkVehicle:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---- rig side -----------------------------------------------------------------------
    def feed_gps(self, fix: GpsFix) -> None:
        """With pull_sensors=False: a fix the rig took from the simulator."""
        with self._state:
            self._last_fix = fix
        if self.nav_source is not None:
            self.nav_source.add_gps(fix)

    def feed_compass(self, reading: CompassReading) -> None:
        if self.nav_source is not None:
            self.nav_source.add_compass(reading)

    def distance_to_target_m(self) -> float | None:
        """True distance from the robot to the GUIDED target (None without one)."""
        if self.target_en is None:
            return None
        with self._robot_lock:
            truth = self.robot.truth
        return math.hypot(self.target_en[0] - truth.x_m, self.target_en[1] - truth.y_m)

    # ---- the loop -----------------------------------------------------------------------
    def _run(self) -> None:
        last = time.monotonic()
        next_tick = last
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                self._receive_all(now)
                if self.step_robot:
                    # The autopilot's loop runs at control_rate_hz of simulated time, even
                    # when this thread was late (a loaded machine) or time_scale > 1:
                    # control on big steps would overshoot every turn.
                    remaining = (now - last) * self.time_scale
                    while remaining > 1e-9:
                        h = min(self.period_s, remaining)
                        with self._robot_lock:
                            self.robot.step(h)
                        remaining -= h
                        self._pull_sensors()
                        self._control(now)
                else:
                    self._pull_sensors()
                    self._control(now)
                last = now
                self._send_due(now)
            except Exception as err:  # noqa: BLE001 - report, stop the wheels, go on
                self.error = f"{type(err).__name__}: {err}"
                with self._robot_lock:
                    self.robot.stop()
            next_tick = max(next_tick + self.period_s, time.monotonic())
            self._stop.wait(max(0.0, next_tick - time.monotonic()))

    def _receive_all(self, now: float) -> None:
        conn = self._conn
        for _ in range(200):  # bounded: a flood cannot starve the control loop
            msg = conn.recv_msg()
            if msg is None:
                return
            self._handle(msg, now)

    def _pull_sensors(self) -> None:
        if not self.pull_sensors:
            return
        with self._robot_lock:
            fixes = self.robot.read_gps()
            compass = self.robot.read_compass()
            encoders = self.robot.read_encoders()
        if fixes:
            with self._state:
                self._last_fix = fixes[-1]
        if self.nav_source is not None:
            for sample in sorted([*fixes, *compass, *encoders], key=lambda s: s.t_s):
                self.nav_source.add(sample)

    def _pose(self) -> PoseEstimate:
        if self._pose_fn is not None:
            return self._pose_fn()
        with self._robot_lock:
            if self.nav_source is None:
                return self.robot.truth_pose()
            now = self.robot.now_s()
        pose = self.nav_source.pose(now)
        if pose is None:  # no estimate yet (no fix): not a pose to drive on
            return PoseEstimate(-math.inf, math.nan, math.nan, math.nan)
        return pose

    def _control(self, now: float) -> None:
        gcs_lost = (self.gcs_failsafe_s is not None and self.last_client_heartbeat_s is not None
                    and now - self.last_client_heartbeat_s > self.gcs_failsafe_s)
        if self.mode == GUIDED and gcs_lost:
            self._set_mode(HOLD)
            self._statustext(_m.MAV_SEVERITY_CRITICAL, "Failsafe: GCS heartbeat lost, HOLD")
        if self.mode == MANUAL:
            return
        command = WheelCommand(0.0, 0.0)
        if self.mode == GUIDED and self.armed and self._controller is not None:
            with self._robot_lock:
                sim_now = self.robot.now_s()
            out = self._controller.update(self._pose(), sim_now)
            command = out.command
            if out.mode is Mode.FINISHED and not self.arrived:
                self.arrived = True
                self._statustext(_m.MAV_SEVERITY_INFO, "Reached destination")
        with self._robot_lock:
            self.robot.command(command)
        self._last_command = command

    # ---- receiving ----------------------------------------------------------------------
    def _handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        self.received[kind] += 1
        if kind == "HEARTBEAT":
            self.last_client_heartbeat_s = now
        elif kind == "COMMAND_LONG":
            self._command(msg)
        elif kind == "SET_MODE":
            if msg.target_system == self.system_id and int(msg.custom_mode) in SUPPORTED_MODES:
                self._set_mode(int(msg.custom_mode))
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            self._position_target(msg)
        elif kind == "CAMERA_TRACKING_GEO_STATUS":
            with self._state:
                self.target_reports.append(TargetReport(
                    now, msg.lat * 1e-7, msg.lon * 1e-7, float(msg.alt), float(msg.h_acc),
                    float(msg.v_acc), int(msg.tracking_status), msg.get_srcSystem()))
        elif kind == "STATUSTEXT":
            with self._state:
                self.statustexts.append((now, int(msg.severity), str(msg.text)))

    def _ack(self, command: int, result: int, msg: Any) -> None:
        name = _m.enums["MAV_RESULT"][result].name
        self.acks[name] += 1
        self._conn.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(),
                                        msg.get_srcComponent())

    def _command(self, msg: Any) -> None:
        if msg.target_system not in (0, self.system_id):
            return
        cmd = int(msg.command)
        if cmd == _m.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(msg.param1), float(msg.param2)
            if msg_id not in STREAMABLE:
                self._ack(cmd, _m.MAV_RESULT_UNSUPPORTED, msg)
                return
            if interval_us < 0:
                self.intervals_s.pop(msg_id, None)
            elif interval_us == 0:  # the default rate
                if msg_id in _DEFAULT_INTERVAL_S:
                    self.intervals_s[msg_id] = _DEFAULT_INTERVAL_S[msg_id]
                else:
                    self.intervals_s.pop(msg_id, None)
            else:
                self.intervals_s[msg_id] = max(interval_us * 1e-6, 0.02)  # at most 50 Hz
            self._next_due.pop(msg_id, None)
            self._ack(cmd, _m.MAV_RESULT_ACCEPTED, msg)
        elif cmd == _m.MAV_CMD_DO_SET_MODE:
            custom = int(msg.param2)
            if not int(msg.param1) & _m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED \
                    or custom not in SUPPORTED_MODES:
                self._ack(cmd, _m.MAV_RESULT_DENIED, msg)
                return
            self._set_mode(custom)
            self._ack(cmd, _m.MAV_RESULT_ACCEPTED, msg)
        elif cmd == _m.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 > 0.5
            if not self.armed:
                with self._robot_lock:
                    self.robot.stop()
            self._ack(cmd, _m.MAV_RESULT_ACCEPTED, msg)
            self._send_heartbeat()
        elif cmd == _m.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(msg.param1)
            if msg_id not in STREAMABLE:
                self._ack(cmd, _m.MAV_RESULT_UNSUPPORTED, msg)
                return
            self._ack(cmd, _m.MAV_RESULT_ACCEPTED, msg)
            self._send_stream(msg_id)
        else:
            self._ack(cmd, _m.MAV_RESULT_UNSUPPORTED, msg)

    def _set_mode(self, custom: int) -> None:
        if custom != self.mode:
            self.mode = custom
            if custom != GUIDED:
                self._controller = None
                self.target_latlon = self.target_en = None
            if custom == HOLD:
                with self._robot_lock:
                    self.robot.stop()
        self._send_heartbeat()

    def _position_target(self, msg: Any) -> None:
        usable = (msg.target_system in (0, self.system_id) and self.mode == GUIDED
                  and int(msg.coordinate_frame) in _GLOBAL_FRAMES
                  and not int(msg.type_mask) & _POSITION_IGNORED)
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        if not usable or not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self.ignored_targets += 1
            return
        with self._robot_lock:
            east, north = self.robot.local_from_latlon(lat, lon)
        self.target_latlon = (lat, lon)
        self.target_en = (east, north)
        self.arrived = False
        self._controller = WaypointController(self.controller_config, [(east, north)])
        self._send_stream(_m.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT)  # the echo

    # ---- sending ------------------------------------------------------------------------
    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._boot_s) * 1000) & 0xFFFFFFFF

    def _statustext(self, severity: int, text: str) -> None:
        self._conn.mav.statustext_send(severity, text[:50].encode("ascii", "replace"))

    def _send_heartbeat(self) -> None:
        base = _m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= _m.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode == GUIDED:
            base |= _m.MAV_MODE_FLAG_GUIDED_ENABLED
        status = _m.MAV_STATE_ACTIVE if self.armed else _m.MAV_STATE_STANDBY
        self._conn.mav.heartbeat_send(_m.MAV_TYPE_GROUND_ROVER, _m.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                      base, self.mode, status)

    def _send_due(self, now: float) -> None:
        if not self._conn.clients:
            return  # nobody has spoken yet: nowhere to send
        for msg_id, interval in list(self.intervals_s.items()):
            due = self._next_due.get(msg_id, now)
            if now + 1e-9 >= due:
                self._send_stream(msg_id)
                self._next_due[msg_id] = max(due + interval, now)

    def _true_heading_deg(self, pose: PoseEstimate) -> float:
        """The pose's grid heading turned to true north, as an autopilot reports it."""
        return float(wrap_heading_deg(pose.heading_deg + self.robot.convergence_deg))

    def _send_stream(self, msg_id: int) -> None:
        mav = self._conn.mav
        if msg_id == _m.MAVLINK_MSG_ID_HEARTBEAT:
            self._send_heartbeat()
            return
        if msg_id == _m.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT:
            if self.target_latlon is not None:
                lat, lon = self.target_latlon
                mav.position_target_global_int_send(
                    self._boot_ms(), _m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0xFF8,
                    round(lat * 1e7), round(lon * 1e7), 0.0, 0, 0, 0, 0, 0, 0, 0, 0)
            return
        if msg_id == _m.MAVLINK_MSG_ID_GPS_RAW_INT:
            with self._state:
                fix = self._last_fix
            if fix is not None:
                sigma = (math.hypot(fix.sigma_e_m, fix.sigma_n_m)
                         if fix.sigma_e_m is not None and fix.sigma_n_m is not None else 0.0)
                fix_type = {0: 1, 1: 3, 2: 4, 4: 6, 5: 5}.get(fix.quality, 3)
                eph = round(fix.hdop * 100) if fix.hdop is not None else 65535
                mav.gps_raw_int_send(round(fix.t_s * 1e6), fix_type, round(fix.lat_deg * 1e7),
                                     round(fix.lon_deg * 1e7), round(fix.alt_m * 1000), eph,
                                     65535, 65535, 65535, fix.num_satellites, 0,
                                     round(sigma * 1000), 0, 0, 0, 0)
            return
        pose = self._pose()
        if not math.isfinite(pose.x_m):
            return  # no estimate yet
        with self._robot_lock:
            truth = self.robot.truth
            wheel_counts = self.robot.wheel_counts()
        heading = self._true_heading_deg(pose)
        if msg_id == _m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            e0, n0 = self.robot.origin_en
            lat, lon = utm_to_latlon(e0 + pose.x_m, n0 + pose.y_m, self.robot.zone)
            speed = 0.5 * (truth.left_ground_mps + truth.right_ground_mps)
            yaw = float(heading_deg_to_yaw_rad(pose.heading_deg))
            mav.global_position_int_send(self._boot_ms(), round(lat * 1e7), round(lon * 1e7),
                                         0, 0, round(100 * speed * math.sin(yaw)),
                                         round(100 * speed * math.cos(yaw)), 0,
                                         round(heading * 100) % 36000)
        elif msg_id == _m.MAVLINK_MSG_ID_ATTITUDE:
            yaw_ned = math.radians(heading if heading <= 180.0 else heading - 360.0)
            mav.attitude_send(self._boot_ms(), 0.0, 0.0, yaw_ned, 0.0, 0.0, 0.0)
        elif msg_id == _m.MAVLINK_MSG_ID_VFR_HUD:
            speed = abs(0.5 * (truth.left_ground_mps + truth.right_ground_mps))
            throttle = round(50 * (abs(self._last_command.left) + abs(self._last_command.right)))
            mav.vfr_hud_send(speed, speed, round(heading) % 360, throttle, 0.0, 0.0)
        elif msg_id == _m.MAVLINK_MSG_ID_WHEEL_DISTANCE:
            per_m = self.robot.counts_per_m
            distances = [wheel_counts[0] / per_m, wheel_counts[1] / per_m] + [0.0] * 14
            mav.wheel_distance_send(round(truth.t_s * 1e6), 2, distances)
