"""Load YAML/JSON into validated, frozen models with errors that name the file and field.

Every configuration file and every JSON problem goes through `validate` so that an error
reads, on one line: ``camera.yaml: camera.fx: must be > 0 (got -3)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import pydantic
import yaml

from config.errors import InputError

T = TypeVar("T")

DEFAULT_DIR = Path(__file__).resolve().parent


def format_validation_error(err: pydantic.ValidationError, source: str) -> str:
    """The first problem of a pydantic error as ``source: a.b[2].c: message (got x)``."""
    first = err.errors()[0]
    loc = ""
    for part in first.get("loc", ()):
        loc += f"[{part}]" if isinstance(part, int) else (f".{part}" if loc else str(part))
    msg = first.get("msg", "invalid value")
    msg = msg.removeprefix("Value error, ")
    got = first.get("input")
    shown = "" if first.get("type") == "missing" or isinstance(got, Mapping) else f" (got {got!r})"
    n_more = len(err.errors()) - 1
    more = f" [+{n_more} more]" if n_more else ""
    return f"{source}: {loc or '<top>'}: {msg}{shown}{more}"


def validate(model: type[T], data: Any, source: str) -> T:
    """Build `model` (a pydantic model or pydantic dataclass) from plain data."""
    try:
        return pydantic.TypeAdapter(model).validate_python(data)
    except pydantic.ValidationError as err:
        raise InputError(format_validation_error(err, source)) from None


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
