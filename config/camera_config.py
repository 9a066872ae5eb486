"""Loading the camera and its mount from YAML (config/camera.yaml, config/mount.yaml)."""

from __future__ import annotations

from pathlib import Path

from config.loader import default_path, load_yaml
from vision.camera import CameraModel
from vision.pose import CameraMount


def load_camera(path: str | Path | None = None) -> CameraModel:
    """The `camera:` section of a YAML file (default: the shipped config/camera.yaml)."""
    return load_yaml(CameraModel, path or default_path("camera.yaml"), section="camera")


def load_mount(path: str | Path | None = None) -> CameraMount:
    """The `mount:` section of a YAML file (default: the shipped config/mount.yaml)."""
    return load_yaml(CameraMount, path or default_path("mount.yaml"), section="mount")
