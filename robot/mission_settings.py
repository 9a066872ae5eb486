"""Everything a mission is configured by, as one frozen value with a plain-data form.

`MissionSettings` holds the validated sections (the YAML files' top-level sections:
camera, mount, nav, control, manoeuvre, detect, target, sensors, mission, and sim for a
simulated run). `to_dict()` is what the run log stores at the start of a run;
`settings_from_dict()` validates such data again (replay), and `apply_overrides()` changes
dotted keys first (`--set nav.source=gps_compass`). A bad key or value is an InputError
naming it.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import pydantic
import yaml

from config.errors import InputError, validate
from nav.control import ControllerConfig, ManoeuvreConfig
from nav.nav_config import NavConfig
from robot.mission_config import MissionConfig
from robot.sim_config import SimConfig
from vision.camera import CameraModel
from vision.detect import DetectConfig
from vision.pose import CameraMount
from vision.sensor_config import SensorNoise
from vision.target import TargetSpec

# section name -> schema; the order is the order of the stored dict
SECTIONS: dict[str, Any] = {
    "camera": CameraModel, "mount": CameraMount, "nav": NavConfig,
    "control": ControllerConfig, "manoeuvre": ManoeuvreConfig, "detect": DetectConfig,
    "target": TargetSpec, "sensors": SensorNoise, "mission": MissionConfig, "sim": SimConfig,
}
OPTIONAL_SECTIONS = frozenset({"sim"})

_ADAPTERS = {name: pydantic.TypeAdapter(schema) for name, schema in SECTIONS.items()}


@dataclass(frozen=True)
class MissionSettings:
    camera: CameraModel
    mount: CameraMount
    nav: NavConfig
    control: ControllerConfig
    manoeuvre: ManoeuvreConfig
    detect: DetectConfig
    target: TargetSpec
    sensors: SensorNoise
    mission: MissionConfig
    sim: SimConfig | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, adapter in _ADAPTERS.items():
            value = getattr(self, name)
            if value is not None:
                out[name] = adapter.dump_python(value, mode="json")
        return out

    def replace(self, **sections: Any) -> MissionSettings:
        data = {name: getattr(self, name) for name in SECTIONS}
        data.update(sections)
        return MissionSettings(**data)


def validate_section(name: str, data: Any, source: str) -> Any:
    """One section, strictly (config.errors.validate: numbers must be numbers, bools are
    not numbers); a problem is one line naming `source`, the section and the field."""
    if name not in _ADAPTERS:
        raise InputError(f"{source}: unknown section '{name}' (known: {', '.join(SECTIONS)})")
    if isinstance(data, SECTIONS[name]):
        return data  # validated already (config.compose loaded it)
    return validate(SECTIONS[name], {} if data is None else data, f"{source}: {name}")


def settings_from_dict(data: Mapping[str, Any], source: str = "settings") -> MissionSettings:
    """Validate stored settings (every section but sim is required)."""
    if not isinstance(data, Mapping):
        raise InputError(f"{source}: settings must be a mapping of sections")
    unknown = set(data) - set(SECTIONS)
    if unknown:
        raise InputError(f"{source}: unknown section(s) {', '.join(sorted(unknown))}")
    values: dict[str, Any] = {}
    for name in SECTIONS:
        if name not in data:
            if name in OPTIONAL_SECTIONS:
                continue
            raise InputError(f"{source}: missing section '{name}'")
        values[name] = validate_section(name, data[name], source)
    return MissionSettings(**values)


def parse_override(text: str) -> tuple[str, Any]:
    """`key.path=value` -> (key.path, value parsed as YAML: numbers, true/false, lists)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise InputError(f"--set {text!r}: expected dotted.key=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key, value


def apply_overrides(data: Mapping[str, Any], overrides: list[tuple[str, Any]]
                    ) -> dict[str, Any]:
    """A deep copy of settings data with dotted keys set; the key must exist already."""
    out = copy.deepcopy(dict(data))
    for key, value in overrides:
        parts = key.split(".")
        node: Any = out
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node, dict) or part not in node:
                raise InputError(f"--set {key}: no setting '{'.'.join(parts[:i + 1])}'")
            node = node[part]
        last = parts[-1]
        if not isinstance(node, dict) or last not in node:
            raise InputError(f"--set {key}: no setting '{key}'")
        node[last] = value
    return out
