"""Loading the target and detector settings from YAML (config/target.yaml, detect.yaml)."""

from __future__ import annotations

from pathlib import Path

from config.loader import default_path, load_yaml
from vision.detect import DetectConfig
from vision.target import TargetSpec


def load_target(path: str | Path | None = None) -> TargetSpec:
    """The `target:` section of a YAML file (default: the shipped config/target.yaml)."""
    return load_yaml(TargetSpec, path or default_path("target.yaml"), section="target")


def load_detect_config(path: str | Path | None = None) -> DetectConfig:
    """The `detect:` section of a YAML file (default: the shipped config/detect.yaml)."""
    return load_yaml(DetectConfig, path or default_path("detect.yaml"), section="detect")
