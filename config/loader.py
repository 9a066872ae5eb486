"""Read YAML files into validated, frozen models with errors that name the file and field.

Every configuration file goes through `load_yaml` (and `config.errors.validate`) so that
an error reads, on one line: ``camera.yaml: camera.fx: must be > 0 (got -3)``.
File I/O and YAML live here, above nav/ and vision/: only robot/ and tools/ import it.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from config.errors import InputError, validate

T = TypeVar("T")

DEFAULT_DIR = Path(__file__).resolve().parent


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; a missing file or bad syntax is an InputError naming the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror or err}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise InputError(f"{path}: invalid YAML{where}: {problem}") from None


def load_yaml(model: type[T], path: str | Path, section: str | None = None) -> T:
    """Read `path` and validate it (or its top-level `section`) as `model`."""
    data = read_yaml(path)
    source = str(path)
    if section is not None:
        if not isinstance(data, Mapping) or section not in data:
            raise InputError(f"{source}: missing top-level section '{section}'")
        data = data[section]
    return validate(model, data, source)


def default_path(name: str) -> Path:
    """Path of a default configuration file shipped in config/ (e.g. ``camera.yaml``)."""
    return DEFAULT_DIR / name
