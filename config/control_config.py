"""Loading the waypoint controller and the open-loop manoeuvre (config/control.yaml)."""

from __future__ import annotations

from pathlib import Path

from config.loader import default_path, load_yaml
from nav.control import ControllerConfig, ManoeuvreConfig


def load_controller_config(path: str | Path | None = None) -> ControllerConfig:
    """The `control:` section of a YAML file (default: the shipped config/control.yaml)."""
    return load_yaml(ControllerConfig, path or default_path("control.yaml"), section="control")


def load_manoeuvre_config(path: str | Path | None = None) -> ManoeuvreConfig:
    """The `manoeuvre:` section of a YAML file (default: the shipped config/control.yaml)."""
    return load_yaml(ManoeuvreConfig, path or default_path("control.yaml"), section="manoeuvre")
