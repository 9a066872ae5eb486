"""Each shipped configuration file loaded into its schema, and a full configuration
composed from a folder of them.

Schemas live beside the code they configure (nav/, vision/, robot/); this module only
knows which file and top-level section holds each. It sits beside tools/, above every
other layer: robot/ and tools/ pass the loaded objects down, nav/ and vision/ never load.
Each loader imports its schema when called, so a command that needs one file does not
import the rest (OpenCV, the EKF, the simulator) at start-up.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from config.errors import InputError
from config.loader import default_path, load_yaml

if TYPE_CHECKING:
    from nav.control import ControllerConfig, ManoeuvreConfig
    from nav.nav_config import NavConfig
    from robot.mission_config import MissionConfig
    from robot.sim_config import SimConfig
    from vision.camera import CameraModel
    from vision.detect import DetectConfig
    from vision.pose import CameraMount
    from vision.sensor_config import SensorNoise
    from vision.target import TargetSpec

PathLike = str | Path


def load_camera(path: PathLike | None = None) -> CameraModel:
    """The `camera:` section of a YAML file (default: the shipped config/camera.yaml)."""
    from vision.camera import CameraModel

    return load_yaml(CameraModel, path or default_path("camera.yaml"), section="camera")


def load_mount(path: PathLike | None = None) -> CameraMount:
    """The `mount:` section of a YAML file (default: the shipped config/mount.yaml)."""
    from vision.pose import CameraMount

    return load_yaml(CameraMount, path or default_path("mount.yaml"), section="mount")


def load_target(path: PathLike | None = None) -> TargetSpec:
    """The `target:` section of a YAML file (default: the shipped config/target.yaml)."""
    from vision.target import TargetSpec

    return load_yaml(TargetSpec, path or default_path("target.yaml"), section="target")


def load_detect_config(path: PathLike | None = None) -> DetectConfig:
    """The `detect:` section of a YAML file (default: the shipped config/detect.yaml)."""
    from vision.detect import DetectConfig

    return load_yaml(DetectConfig, path or default_path("detect.yaml"), section="detect")


def load_controller_config(path: PathLike | None = None) -> ControllerConfig:
    """The `control:` section of a YAML file (default: the shipped config/control.yaml)."""
    from nav.control import ControllerConfig

    return load_yaml(ControllerConfig, path or default_path("control.yaml"), section="control")


def load_manoeuvre_config(path: PathLike | None = None) -> ManoeuvreConfig:
    """The `manoeuvre:` section of a YAML file (default: the shipped config/control.yaml)."""
    from nav.control import ManoeuvreConfig

    return load_yaml(ManoeuvreConfig, path or default_path("control.yaml"), section="manoeuvre")


def load_nav(path: PathLike | None = None) -> NavConfig:
    """The `nav:` section of a YAML file (default: the shipped config/nav.yaml)."""
    from nav.nav_config import NavConfig

    return load_yaml(NavConfig, path or default_path("nav.yaml"), section="nav")


def load_sensors(path: PathLike | None = None) -> SensorNoise:
    """The `sensors:` section of a YAML file (default: the shipped config/sensors.yaml)."""
    from vision.sensor_config import SensorNoise

    return load_yaml(SensorNoise, path or default_path("sensors.yaml"), section="sensors")


def load_sim_config(path: PathLike | None = None) -> SimConfig:
    """The `sim:` section of a YAML file (default: the shipped config/sim.yaml)."""
    from robot.sim_config import SimConfig

    return load_yaml(SimConfig, path or default_path("sim.yaml"), section="sim")


def load_mission(path: PathLike | None = None) -> MissionConfig:
    """The `mission:` section of a YAML file (default: the shipped config/mission.yaml)."""
    from robot.mission_config import MissionConfig

    return load_yaml(MissionConfig, path or default_path("mission.yaml"), section="mission")


@dataclass(frozen=True)
class AvlocConfig:
    """A whole configuration: one validated object per shipped file."""

    camera: CameraModel
    mount: CameraMount
    target: TargetSpec
    detect: DetectConfig
    controller: ControllerConfig
    manoeuvre: ManoeuvreConfig
    nav: NavConfig
    sensors: SensorNoise
    sim: SimConfig
    mission: MissionConfig


# File name -> the loaders that read it (control.yaml holds two sections).
CONFIG_FILES = {
    "camera.yaml": (load_camera,),
    "mount.yaml": (load_mount,),
    "target.yaml": (load_target,),
    "detect.yaml": (load_detect_config,),
    "control.yaml": (load_controller_config, load_manoeuvre_config),
    "nav.yaml": (load_nav,),
    "sensors.yaml": (load_sensors,),
    "sim.yaml": (load_sim_config,),
    "mission.yaml": (load_mission,),
}


def load_config(folder: PathLike | None = None) -> AvlocConfig:
    """Every file of `folder` that is there, the shipped default for every one that is not.

    A YAML file in `folder` that is not one of CONFIG_FILES is an InputError (a misspelt
    file name must not silently leave the default in force).
    """
    values = []
    if folder is not None:
        folder = Path(folder)
        if not folder.is_dir():
            raise InputError(f"{folder}: not a configuration folder")
        unknown = sorted(p.name for p in folder.glob("*.y*ml") if p.name not in CONFIG_FILES)
        if unknown:
            raise InputError(f"{folder / unknown[0]}: not a configuration file "
                             f"(expected one of {', '.join(CONFIG_FILES)})")
    for name, loaders in CONFIG_FILES.items():
        path = folder / name if folder is not None and (folder / name).is_file() else None
        values.extend(loader(path) for loader in loaders)
    return AvlocConfig(*values)


__all__ = ["AvlocConfig", "CONFIG_FILES", "load_camera", "load_config", "load_controller_config",
           "load_detect_config", "load_manoeuvre_config", "load_mission", "load_mount", "load_nav",
           "load_sensors", "load_sim_config"]
