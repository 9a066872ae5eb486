"""The simulated side of a mission: the camera that renders what the simulated robot sees,
the pacer that steps simulated time, and fault injection for tests.

SimCamera renders the target (vision.render) from the simulator's TRUE pose and mount,
and hands the daemon a JPEG as a real camera would; the daemon never sees the truth.
SimPacer advances the simulator by a control period instead of sleeping, so a mission
runs much faster than real time; `realtime=RATE` also sleeps to keep RATE simulated seconds
per wall second (to watch a run live).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from nav.frames import bearing_deg, wrap_heading_deg
from nav.samples import CompassReading, EncoderReading, GpsFix, WheelCommand
from robot.mission_core import Capture
from robot.mission_settings import MissionSettings
from robot.sim import SimulatedRobot
from vision.camera import CameraModel
from vision.pose import CameraMount, camera_pose
from vision.render import SceneOptions, TargetPlacement, render_scene
from vision.target import TargetSpec


@dataclass(frozen=True)
class SimTarget:
    """Where the simulated target stands (local ENU metres of the simulator's origin)."""

    east_m: float
    north_m: float
    center_up_m: float
    facing_heading_deg: float

    @classmethod
    def facing_start(cls, east_m: float, north_m: float, center_up_m: float,
                     offset_deg: float = 0.0, start_en: tuple[float, float] = (0.0, 0.0)
                     ) -> SimTarget:
        facing = float(wrap_heading_deg(bearing_deg(start_en[0] - east_m, start_en[1] - north_m)
                                        + offset_deg))
        return cls(float(east_m), float(north_m), float(center_up_m), facing)


class SimCamera:
    """Renders JPEG frames of the scene from the simulated robot's true pose."""

    def __init__(self, sim: SimulatedRobot, camera: CameraModel, mount: CameraMount,
                 target: SimTarget, spec: TargetSpec, seed: int, jpeg_quality: int = 90,
                 noise_sigma_dn: float = 2.0) -> None:
        self.sim = sim
        self.camera = camera
        self.mount = mount
        self.placement = TargetPlacement.standing(target.east_m, target.north_m,
                                                  target.facing_heading_deg,
                                                  center_up_m=target.center_up_m, spec=spec)
        self.options = SceneOptions(noise_sigma_dn=noise_sigma_dn)
        self.seed = int(seed)
        self.jpeg_quality = int(jpeg_quality)
        self.frames = 0

    def capture(self, timeout_s: float = 5.0) -> Capture | None:
        truth = self.sim.truth
        pose = camera_pose(truth.x_m, truth.y_m, truth.heading_deg, self.mount)
        rng = np.random.default_rng([self.seed, self.frames])
        self.frames += 1
        frame = render_scene(self.camera, pose, self.placement, self.options, rng)
        ok, buf = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            return None
        return Capture(t_s=self.sim.now_s(), format="jpeg", data=buf.tobytes())


class SimPacer:
    """Steps the simulator by each control period; with `realtime` (simulated seconds per
    wall second) it also sleeps to keep that pace."""

    def __init__(self, sim: SimulatedRobot, realtime: float | None = None) -> None:
        self.sim = sim
        self.realtime = realtime
        self._wall0: float | None = None
        self._sim0 = sim.now_s()

    def wait(self, dt_s: float) -> None:
        self.sim.step(dt_s)
        if self.realtime:
            if self._wall0 is None:
                self._wall0 = time.monotonic()
            ahead = (self.sim.now_s() - self._sim0) / self.realtime \
                - (time.monotonic() - self._wall0)
            if ahead > 0.0:
                time.sleep(ahead)


class FaultyBackend:
    """A backend wrapper that silences sensors from given times (fault injection).

    `silent_from_s` maps "gps" | "compass" | "encoders" to the backend time from which that
    sensor delivers nothing; `drive_log` records every command as (t_s, left, right).
    """

    def __init__(self, backend: SimulatedRobot, silent_from_s: dict[str, float] | None = None
                 ) -> None:
        self.backend = backend
        self.silent_from_s = dict(silent_from_s or {})
        self.drive_log: list[tuple[float, float, float]] = []

    def _live(self, sensor: str) -> bool:
        return self.backend.now_s() < self.silent_from_s.get(sensor, math.inf)

    def now_s(self) -> float:
        return self.backend.now_s()

    def read_gps(self) -> list[GpsFix]:
        out = self.backend.read_gps()
        return out if self._live("gps") else []

    def read_compass(self) -> list[CompassReading]:
        out = self.backend.read_compass()
        return out if self._live("compass") else []

    def read_encoders(self) -> list[EncoderReading]:
        out = self.backend.read_encoders()
        return out if self._live("encoders") else []

    def command(self, cmd: WheelCommand) -> None:
        self.drive_log.append((self.backend.now_s(), cmd.left, cmd.right))
        self.backend.command(cmd)

    def stop(self) -> None:
        self.drive_log.append((self.backend.now_s(), 0.0, 0.0))
        self.backend.stop()

    def __getattr__(self, name: str):  # truth, step, ... of the wrapped simulator
        return getattr(self.backend, name)


@dataclass
class SimRig:
    """The in-process simulated robot of `avloc run --sim`, with its truth."""

    robot: SimulatedRobot
    camera: SimCamera
    pacer: SimPacer
    target: SimTarget

    def truth_pose_utm(self) -> tuple[float, float, float]:
        """(easting, northing, grid heading_deg) of the robot (UTM of the sim's zone)."""
        t = self.robot.truth
        return (self.robot.origin_en[0] + t.x_m, self.robot.origin_en[1] + t.y_m,
                t.heading_deg)

    @property
    def target_utm(self) -> tuple[float, float, float]:
        """(easting, northing, up) of the target's centre."""
        return (self.robot.origin_en[0] + self.target.east_m,
                self.robot.origin_en[1] + self.target.north_m, self.target.center_up_m)


def build_sim(settings: MissionSettings, realtime: float | None = None) -> SimRig:
    """The simulated robot, camera and pacer for `settings` (its `sim` section)."""
    from robot.sim_config import SimConfig

    sim_cfg = settings.sim if settings.sim is not None else SimConfig()
    robot = SimulatedRobot(sim_cfg)
    s = settings.mission.simulation
    start = (sim_cfg.initial.x_m, sim_cfg.initial.y_m)
    target = SimTarget.facing_start(start[0] + s.target_east_m, start[1] + s.target_north_m,
                                    s.target_center_up_m, s.target_facing_offset_deg, start)
    camera = SimCamera(robot, settings.camera, settings.mount, target, settings.target,
                       seed=sim_cfg.seed, jpeg_quality=s.jpeg_quality,
                       noise_sigma_dn=s.image_noise_sigma_dn)
    return SimRig(robot, camera, SimPacer(robot, realtime), target)
