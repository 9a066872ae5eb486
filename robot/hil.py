"""Hardware in the loop: the simulated robot served on real pseudo-terminals.

`HilRig` runs robot/sim.py's SimulatedRobot at `rate` times real time and speaks, each on
its own pty, what the hardware would:

- GPS: NMEA 0183 GST, GGA, RMC per fix (the simulator's fixes, its noise, jumps and
  dropouts), UTC = `utc_start` + simulated time;
- compass: HDG (magnetic, with the site's variation), HDM, HDT or THS (true) per reading;
- motors: a RoboClaw controller (robot/roboclaw.py's device side): duties drive the
  simulated wheels (effort = duty / full_speed_duty, M1 left), encoder reads answer the
  simulated counters at the moment of the request.

Faults (robot/hil_config.py FaultConfig) are injected on the wire and counted in
`HilRig.stats`: garbage bytes before a sentence, bad checksums, dropped sentences, added
latency, GPS dropouts ("no fix" sentences), ports that disappear and come back, RoboClaw
replies lost or with a bad CRC.

Time: the simulation advances by `rate` x the real time elapsed. A client's drivers stamp
samples with the host monotonic clock; a daemon driving this rig at rate r should run
its own clock as r x time.monotonic() (robot.serial_link.scaled_clock(r)) and give that
clock to its drivers, so that every interval it measures is simulated seconds.
"""

from __future__ import annotations

import json
import math
import os
import select
import shutil
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from nav.frames import wrap_heading_deg
from nav.geodesy import utm_to_latlon
from nav.samples import CompassReading, GpsFix, WheelCommand
from robot import roboclaw as rc
from robot.hil_config import HilConfig, StreamFaults
from robot.pty_port import PtyPort
from robot.sim import SimulatedRobot

KNOT_MPS = 1852.0 / 3600.0
_NOISE_BYTES = bytes(b for b in range(256) if b not in b"$!\r\n")


# ---- NMEA encoding (what a receiver prints) -------------------------------------------
def nmea(body: str) -> bytes:
    xor = 0
    for ch in body.encode("ascii"):
        xor ^= ch
    return f"${body}*{xor:02X}\r\n".encode("ascii")


def _hms(utc_s: float) -> str:
    stamp = datetime.fromtimestamp(utc_s, UTC)
    return stamp.strftime("%H%M%S") + f".{stamp.microsecond // 10000:02d}"


def _ddmmyy(utc_s: float) -> str:
    return datetime.fromtimestamp(utc_s, UTC).strftime("%d%m%y")


def _lat(lat_deg: float) -> str:
    a = abs(lat_deg)
    d = int(a)
    return f"{d:02d}{(a - d) * 60.0:010.7f},{'N' if lat_deg >= 0 else 'S'}"


def _lon(lon_deg: float) -> str:
    a = abs(lon_deg)
    d = int(a)
    return f"{d:03d}{(a - d) * 60.0:010.7f},{'E' if lon_deg >= 0 else 'W'}"


def gga(fix: GpsFix, utc_s: float, talker: str = "GP") -> bytes:
    hdop = f"{fix.hdop:.1f}" if fix.hdop is not None else ""
    return nmea(f"{talker}GGA,{_hms(utc_s)},{_lat(fix.lat_deg)},{_lon(fix.lon_deg)},"
                f"{fix.quality},{fix.num_satellites:02d},{hdop},{fix.alt_m:.3f},M,0.0,M,,")


def rmc(fix: GpsFix, utc_s: float, speed_mps: float, course_deg: float,
        talker: str = "GP") -> bytes:
    mode = "D" if fix.quality == 2 else "A"
    return nmea(f"{talker}RMC,{_hms(utc_s)},A,{_lat(fix.lat_deg)},{_lon(fix.lon_deg)},"
                f"{speed_mps / KNOT_MPS:.3f},{course_deg:.2f},{_ddmmyy(utc_s)},,,{mode}")


def gst(fix: GpsFix, utc_s: float, talker: str = "GP") -> bytes:
    se = fix.sigma_e_m if fix.sigma_e_m is not None else 0.0
    sn = fix.sigma_n_m if fix.sigma_n_m is not None else 0.0
    rms = math.hypot(se, sn)
    return nmea(f"{talker}GST,{_hms(utc_s)},{rms:.3f},{max(se, sn):.3f},{min(se, sn):.3f},"
                f"{0.0 if sn >= se else 90.0:.1f},{sn:.3f},{se:.3f},{2.0 * max(se, sn):.3f}")


def no_fix(utc_s: float, talker: str = "GP") -> list[bytes]:
    """What a receiver that lost its fix prints: empty fields, quality 0, status V."""
    return [nmea(f"{talker}GGA,{_hms(utc_s)},,,,,0,00,,,M,,M,,"),
            nmea(f"{talker}RMC,{_hms(utc_s)},V,,,,,,,{_ddmmyy(utc_s)},,,N")]


def compass_sentence(kind: str, talker: str, magnetic_deg: float,
                     declination_deg: float) -> bytes:
    if kind == "HDG":
        var = f"{abs(declination_deg):.1f},{'E' if declination_deg >= 0 else 'W'}"
        return nmea(f"{talker}HDG,{magnetic_deg:.2f},,,{var}")
    if kind == "HDM":
        return nmea(f"{talker}HDM,{magnetic_deg:.2f},M")
    true_deg = float(wrap_heading_deg(magnetic_deg + declination_deg))
    if kind == "HDT":
        return nmea(f"{talker}HDT,{true_deg:.2f},T")
    return nmea(f"{talker}THS,{true_deg:.2f},A")


# ---- faults on a stream ---------------------------------------------------------------
@dataclass
class StreamStats:
    sentences: int = 0        # produced by the simulated device
    written: int = 0          # reached the wire
    garbage: int = 0          # written with noise bytes before them
    bad_checksum: int = 0     # written with a wrong checksum
    dropped: int = 0
    lost_unplugged: int = 0
    samples: int = 0          # fixes or headings produced (before faults)
    samples_written: int = 0  # ... that reached the wire intact (in some sentence)
    late: int = 0             # not sent: a newer one was due in the same tick (rig behind)


class _Stream:
    """One NMEA port: faults, latency, and the pty (which may be unplugged)."""

    def __init__(self, port: PtyPort, faults: StreamFaults, rng: np.random.Generator) -> None:
        self.port = port
        self.faults = faults
        self.rng = rng
        self.stats = StreamStats()
        # (release wall time, bytes, epoch whose sample it carries intact, garbage, bad)
        self._queue: deque[tuple[float, bytes, int | None, bool, bool]] = deque()
        self._last_delivered = 0

    def send(self, sentences: list[bytes], now_wall: float, carriers: tuple[int, ...]) -> None:
        """Queue one epoch's sentences; `carriers` index those holding its sample (GGA and
        RMC both hold the position: the epoch is delivered if either arrives intact)."""
        f = self.faults
        epoch = None
        if carriers:
            self.stats.samples += 1
            epoch = self.stats.samples
        for i, s in enumerate(sentences):
            self.stats.sentences += 1
            if f.drop_rate and self.rng.random() < f.drop_rate:
                self.stats.dropped += 1
                continue
            bad = garbage = False
            if f.bad_checksum_rate and self.rng.random() < f.bad_checksum_rate:
                star = s.rindex(b"*")
                wrong = (int(s[star + 1:star + 3], 16) + 1 + int(self.rng.integers(254))) % 256
                s = s[:star + 1] + f"{wrong:02X}".encode() + s[star + 3:]
                bad = True
            if f.garbage_rate and self.rng.random() < f.garbage_rate:
                n = int(self.rng.integers(1, 24))
                noise = bytes(self.rng.choice(np.frombuffer(_NOISE_BYTES, np.uint8), n))
                s = noise + s
                garbage = True
            carrier = epoch if (i in carriers and not bad) else None
            self._queue.append((now_wall + f.latency_s, s, carrier, garbage, bad))

    def flush(self, now_wall: float) -> None:
        while self._queue and self._queue[0][0] <= now_wall:
            _, data, epoch, garbage, bad = self._queue.popleft()
            if not self.port.plugged:
                self.stats.lost_unplugged += 1
                continue
            self.port.write(data)
            # Faults are counted when they reach the wire (not while queued or unplugged).
            self.stats.written += 1
            self.stats.garbage += garbage
            self.stats.bad_checksum += bad
            if epoch is not None and epoch != self._last_delivered:
                self._last_delivered = epoch  # epochs leave the queue in order
                self.stats.samples_written += 1


# ---- the motors -----------------------------------------------------------------------
class _SimMotors(rc.DeviceHandler):
    def __init__(self, rig: HilRig) -> None:
        self._rig = rig
        self.duty = [0, 0]
        self._offset = (0, 0)

    def set_duty(self, m1: int | None, m2: int | None) -> None:
        if m1 is not None:
            self.duty[0] = m1
        if m2 is not None:
            self.duty[1] = m2
        # What the controller was told, as a test of a client's shutdown reads it back.
        stats = self._rig.stats.motors
        stats.duty_commands += 1
        stats.nonzero_duty_commands += bool(self.duty[0] or self.duty[1])
        stats.last_duty = list(self.duty)
        full = float(self._rig.config.motors.full_speed_duty)
        with self._rig.sim_lock:
            self._rig.catch_up(time.monotonic())  # the duty acts from now on, not earlier
            self._rig.sim.command(WheelCommand(max(-1.0, min(1.0, self.duty[0] / full)),
                                               max(-1.0, min(1.0, self.duty[1] / full))))

    def encoders(self) -> tuple[int, int]:
        # A real counter runs on while the rig's loop is starved of CPU: the counts are
        # those of the moment the request is served, not of the loop's last step.
        with self._rig.sim_lock:
            self._rig.catch_up(time.monotonic())
            left, right = self._rig.sim.wheel_counts()
        return left - self._offset[0], right - self._offset[1]

    def reset_encoders(self) -> None:
        with self._rig.sim_lock:
            self._rig.catch_up(time.monotonic())
            self._offset = self._rig.sim.wheel_counts()


@dataclass
class MotorStats:
    requests: int = 0
    lost_replies: int = 0
    bad_crc_replies: int = 0
    lost_unplugged: int = 0
    duty_commands: int = 0            # duty writes received (M1/M2/both)
    nonzero_duty_commands: int = 0    # ... that left a wheel driven
    last_duty: list[int] = field(default_factory=lambda: [0, 0])  # M1, M2 after the last


@dataclass
class RigStats:
    gps: StreamStats = field(default_factory=StreamStats)
    compass: StreamStats = field(default_factory=StreamStats)
    motors: MotorStats = field(default_factory=MotorStats)
    unplugs: dict[str, int] = field(default_factory=dict)
    gps_no_fix_epochs: int = 0
    camera_stalls: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    max_lag_s: float = 0.0  # how far the simulation fell behind rate x real time

    def as_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return asdict(self)


def sim_for_rig(config: HilConfig, sim_config: Any) -> SimulatedRobot:
    """The simulated robot at the rig's start, with the rig's GPS jumps and compass spikes
    added to the simulator's own (`sim_config`: a SimConfig, e.g. from sim.yaml)."""
    changes: dict[str, Any] = {"initial": {"x_m": 0.0, "y_m": 0.0,
                                           "heading_deg": config.start.heading_deg}}
    if config.start.lat_deg is not None and config.start.lon_deg is not None:
        changes["origin"] = {"lat_deg": config.start.lat_deg, "lon_deg": config.start.lon_deg}
    f = config.faults
    if f.gps_jumps:
        jumps = [j.model_dump() for j in sim_config.gps.jumps]
        jumps += [{"t_s": t, "duration_s": d, "d_east_m": de, "d_north_m": dn}
                  for t, d, de, dn in f.gps_jumps]
        changes["gps"] = {"jumps": jumps}
    if f.compass_spike_rate_hz is not None:
        changes["compass"] = {"spike_rate_hz": f.compass_spike_rate_hz}
    return SimulatedRobot(sim_config.with_changes(**changes))


class HilRig:
    """The simulated robot on real ptys. `start()` -> endpoints; `run(stop)` until set."""

    def __init__(self, config: HilConfig, sim: SimulatedRobot,
                 run_dir: str | Path | None = None) -> None:
        self.config = config
        self.sim = sim
        self.sim_lock = threading.RLock()
        self._own_dir = run_dir is None
        self.run_dir = Path(run_dir or tempfile.mkdtemp(prefix="avloc-hil-"))
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.stats = RigStats()
        rng = np.random.default_rng(config.faults.seed)
        r_gps, r_compass, r_motors = (np.random.default_rng(s) for s in
                                      np.random.SeedSequence(config.faults.seed).spawn(3))
        del rng
        self._rng_motors = r_motors
        self.ports = {name: PtyPort(self.run_dir / name) for name in ("gps", "compass", "motors")}
        self._gps = _Stream(self.ports["gps"], config.faults.gps, r_gps)
        self._compass = _Stream(self.ports["compass"], config.faults.compass, r_compass)
        self._gps.stats = self.stats.gps
        self._compass.stats = self.stats.compass
        self.motors = _SimMotors(self)
        self.device = rc.RoboClawDevice(self.motors, address=config.motors.address,
                                        reply_filter=self._motor_fault)
        self.utc_start_s = (datetime.fromisoformat(config.utc_start).timestamp()
                            if config.utc_start else time.time())
        self._unplugged: dict[str, float] = {}
        self._truth_path: list[tuple[float, float, float, float]] = []
        self._t0_wall: float | None = None
        self.extra_endpoints: dict[str, Any] = {}
        self.vehicle: Any = None       # a MAVLink vehicle fed the same GPS fixes (attach_*)
        self.camera_server: Any = None  # an MJPEG server with a stall(bool) hook
        self._stalled = False

    def attach_vehicle(self, vehicle: Any, connection: str) -> None:
        """A MAVLink vehicle (robot/mavlink_vehicle.py, pull_sensors=False) on this sim:
        it gets every GPS fix and compass reading the rig takes from the simulator."""
        self.vehicle = vehicle
        self.extra_endpoints["mavlink"] = connection

    def attach_camera(self, server: Any, url: str) -> None:
        """An MJPEG server of the simulated camera; camera_stalls call server.stall()."""
        self.camera_server = server
        self.extra_endpoints["camera"] = url

    # ---- endpoints ------------------------------------------------------------------------
    def target_enu(self) -> tuple[float, float, float]:
        tc = self.config.target
        e, n = tc.position(self.config.start.heading_deg)
        return e, n, tc.center_up_m

    def endpoints(self) -> dict[str, Any]:
        e, n, up = self.target_enu()
        lat, lon = utm_to_latlon(self.sim.origin_en[0] + e, self.sim.origin_en[1] + n,
                                 self.sim.zone)
        origin = self.sim.config.origin
        out: dict[str, Any] = {
            "gps": self.ports["gps"].pty_name, "compass": self.ports["compass"].pty_name,
            "motors": self.ports["motors"].pty_name, "mavlink": None, "camera": None,
            "links": {k: p.path for k, p in self.ports.items()},
            "rate": self.config.rate,
            "clock": "a client at rate r stamps with r * time.monotonic() "
                     "(robot.serial_link.scaled_clock)",
            "baud": {"gps": self.config.gps.baudrate, "compass": 4800, "motors": 38400},
            "start": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg,
                      "heading_deg": self.config.start.heading_deg},
            "target": {"east_m": e, "north_m": n, "up_m": up, "lat_deg": lat, "lon_deg": lon},
            "utm": {"zone": self.sim.zone.zone, "hemisphere": self.sim.zone.hemisphere,
                    "origin_easting_m": self.sim.origin_en[0],
                    "origin_northing_m": self.sim.origin_en[1]},
            "run_dir": str(self.run_dir),
        }
        out.update(self.extra_endpoints)
        return out

    # ---- faults ---------------------------------------------------------------------------
    def _motor_fault(self, command: int, reply: bytes) -> bytes:
        f = self.config.faults
        self.stats.motors.requests += 1
        if f.motors_lost_reply_rate and self._rng_motors.random() < f.motors_lost_reply_rate:
            self.stats.motors.lost_replies += 1
            return b""
        if f.motors_bad_crc_rate and self._rng_motors.random() < f.motors_bad_crc_rate:
            self.stats.motors.bad_crc_replies += 1
            return reply[:-1] + bytes([reply[-1] ^ 0x5A])
        return reply

    def _apply_unplugs(self, t_sim: float) -> None:
        for u in self.config.faults.unplug:
            port = self.ports[u.port]
            key = f"{u.port}@{u.at_s}"
            if u.at_s <= t_sim < u.at_s + u.for_s and key not in self._unplugged:
                port.unplug()
                self._unplugged[key] = t_sim
                self.stats.unplugs[u.port] = self.stats.unplugs.get(u.port, 0) + 1
            elif t_sim >= u.at_s + u.for_s and key in self._unplugged and not port.plugged:
                port.replug()

    def _apply_stalls(self, t_sim: float) -> None:
        if self.camera_server is None:
            return
        stalled = any(w.at_s <= t_sim < w.at_s + w.for_s for w in self.config.faults.camera_stalls)
        if stalled != self._stalled:
            self._stalled = stalled
            self.camera_server.stall(stalled)
            if stalled:
                self.stats.camera_stalls += 1

    def _in_dropout(self, t_sim: float) -> bool:
        return any(w.at_s <= t_sim < w.at_s + w.for_s for w in self.config.faults.gps_dropouts)

    # ---- one tick -------------------------------------------------------------------------
    def _emit(self, now_wall: float) -> None:
        cfg = self.config
        with self.sim_lock:
            fixes = self.sim.read_gps()
            headings: list[CompassReading] = self.sim.read_compass()
            self.sim.read_encoders()  # the RoboClaw answers from the counters themselves
            truth = self.sim.truth
        # A tick that catches up after the rig was kept from the CPU finds several samples
        # of one sensor due; written together they reach the client microseconds apart,
        # which no device on a 4800-baud line can do (one HDG sentence is 54 ms of wire),
        # and the client stamps them so: three headings 6 deg apart 1 us apart read as a
        # turn rate of thousands of deg/s, and the EKF's heading ran away while driving
        # (a loaded run of the faulted mission: distance budget spent). Only the newest of each
        # is sent, as a device whose older output was lost; the others are counted `late`.
        fixes, late_fixes = fixes[-1:], len(fixes[:-1])
        headings, late_headings = headings[-1:], len(headings[:-1])
        self._gps.stats.late += late_fixes
        self._compass.stats.late += late_headings
        if self.vehicle is not None:
            for fix in fixes:
                self.vehicle.feed_gps(fix)
            for h in headings:
                self.vehicle.feed_compass(h)
        declination = self.sim.config.compass.declination_deg
        speed = 0.5 * (truth.left_ground_mps + truth.right_ground_mps)
        course = float(wrap_heading_deg(truth.heading_deg + self.sim.convergence_deg))
        if speed < 0.0:
            speed, course = -speed, float(wrap_heading_deg(course + 180.0))
        for fix in fixes:
            utc = self.utc_start_s + fix.t_s
            if self._in_dropout(fix.t_s):
                self.stats.gps_no_fix_epochs += 1
                self._gps.send(no_fix(utc, cfg.gps.talker), now_wall, ())
                continue
            self._gps.send([gst(fix, utc, cfg.gps.talker), gga(fix, utc, cfg.gps.talker),
                            rmc(fix, utc, speed, course, cfg.gps.talker)], now_wall, (1, 2))
        for h in headings:
            self._compass.send([compass_sentence(cfg.compass.sentence, cfg.compass.talker,
                                                 h.heading_deg, declination)], now_wall, (0,))
        self._gps.flush(now_wall)
        self._compass.flush(now_wall)
        if not self._truth_path or truth.t_s - self._truth_path[-1][0] >= 0.1:
            self._truth_path.append((truth.t_s, truth.x_m, truth.y_m, truth.heading_deg))

    def _serve_motors(self, timeout_s: float) -> None:
        port = self.ports["motors"]
        fd = port.fileno()
        if fd is None:
            time.sleep(timeout_s)
            return
        try:
            ready, _, _ = select.select([fd], [], [], timeout_s)
        except (OSError, ValueError):
            return
        if not ready:
            return
        data = port.read()
        if data:
            reply = self.device.feed(data, time.monotonic())
            if reply:
                if port.write(reply) == 0 and not port.plugged:
                    self.stats.motors.lost_unplugged += 1

    # ---- lifecycle ------------------------------------------------------------------------
    def start(self) -> dict[str, Any]:
        self._t0_wall = time.monotonic()
        self.write_truth()
        return self.endpoints()

    def _motors_loop(self, stop: threading.Event) -> None:
        while not stop.is_set():
            self._serve_motors(0.05)

    def catch_up(self, now_wall: float) -> float:
        """Step the simulation to `rate` x the real time since start (call with sim_lock
        held); the simulated time reached. Bounded work per call: a slow machine lags
        instead of stalling the ports (the lag is reported)."""
        if self._t0_wall is None:
            return self.sim.now_s()
        behind = self.config.rate * (now_wall - self._t0_wall) - self.sim.now_s()
        if behind > 0.0:
            self.sim.step(min(behind, 0.25))
        return self.sim.now_s()

    def run(self, stop: threading.Event) -> None:
        """Advance the simulation and serve the ports until `stop` is set. The RoboClaw
        port has its own thread, so a reply never waits for a simulation step."""
        if self._t0_wall is None:
            self.start()
        t0 = self._t0_wall
        tick = 1.0 / self.config.tick_hz
        next_tick = time.monotonic()
        motors = threading.Thread(target=self._motors_loop, args=(stop,),
                                  name="hil-roboclaw", daemon=True)
        motors.start()
        try:
            while not stop.is_set():
                now = time.monotonic()
                with self.sim_lock:
                    t_sim = self.catch_up(now)
                self.stats.max_lag_s = max(self.stats.max_lag_s,
                                           self.config.rate * (now - t0) - t_sim)
                self._apply_unplugs(t_sim)
                self._apply_stalls(t_sim)
                self._emit(now)
                next_tick += tick
                if next_tick < now:
                    next_tick = now + tick
                stop.wait(max(0.0, next_tick - time.monotonic()))
        finally:
            stop.set()
            motors.join(2.0)
        self.stats.sim_time_s = self.sim.now_s()
        self.stats.wall_time_s = time.monotonic() - t0

    def write_truth(self) -> Path:
        e, n, up = self.target_enu()
        data = {"endpoints": self.endpoints(), "target_enu_m": [e, n, up],
                "utc_start_s": self.utc_start_s,
                "path": [list(p) for p in self._truth_path]}
        path = self.run_dir / "truth.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data) + "\n", encoding="utf-8")
        os.replace(tmp, path)
        return path

    def close(self, truth_dir: str | Path | None = None) -> None:
        """Close every port (ptys vanish) and leave truth.json in `truth_dir` if given."""
        with self.sim_lock:
            self.sim.stop()
        if truth_dir is not None:
            Path(truth_dir).mkdir(parents=True, exist_ok=True)
            shutil.copy(self.write_truth(), Path(truth_dir) / "truth.json")
        for port in self.ports.values():
            port.close()
        if self._own_dir:
            shutil.rmtree(self.run_dir, ignore_errors=True)
