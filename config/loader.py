"""Read YAML/JSON into validated, frozen models with errors that name the file and field.

Every configuration file goes through `load_yaml` (and `config.errors.validate`, strict:
numbers must be numbers) so that an error reads, on one line:
``camera.yaml: camera.fx: must be > 0 (got -3)``.
File I/O and YAML live here, above nav/ and vision/: only robot/ and tools/ import it.

Outside data is read here under documented limits (README, "Limits"); beyond one the
input is refused as malformed (InputError, exit 2) with a message naming the limit:

- MAX_INPUT_BYTES: a JSON input (locate problems, DLT control points);
- MAX_CONFIG_BYTES: a YAML configuration file;
- MAX_NESTING_DEPTH: arrays/objects (mappings/sequences) inside one another;
- MAX_YAML_VALUES: values in a YAML file counted with its aliases expanded (a "billion
  laughs" file is a few hundred bytes that expand to 10^9 values);
- MAX_INT_DIGITS: digits of an integer literal.
"""

from __future__ import annotations

import json
import os
import stat
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from config.errors import InputError, validate

T = TypeVar("T")

DEFAULT_DIR = Path(__file__).resolve().parent

MAX_INPUT_BYTES = 64 * 1024 * 1024
MAX_CONFIG_BYTES = 1024 * 1024
MAX_NESTING_DEPTH = 32
MAX_YAML_VALUES = 100_000
MAX_INT_DIGITS = 40

_MIB = 1024 * 1024


def _size(n: int) -> str:
    return f"{n // _MIB} MiB" if n >= _MIB and n % _MIB == 0 else f"{n} bytes"


# ---------------------------------------------------------------------- bounded reading


def read_bytes(path: str | Path, limit: int = MAX_INPUT_BYTES, *,
               regular_only: bool = False) -> bytes:
    """The bytes of `path` ('-' = standard input), at most `limit` of them.

    More is refused (InputError naming the limit) without reading the rest, so /dev/zero
    or an endless pipe cannot exhaust memory. With `regular_only` anything but a regular
    file (a FIFO would block for ever, a device never ends) is refused before it is opened.
    """
    if str(path) == "-":
        stream = getattr(sys.stdin, "buffer", None)
        data = stream.read(limit + 1) if stream is not None else \
            sys.stdin.read(limit + 1).encode("utf-8", "surrogateescape")
        source = "<stdin>"
    else:
        source = str(path)
        try:
            mode = os.stat(path).st_mode
            if stat.S_ISDIR(mode):
                raise InputError(f"{source}: cannot read: is a directory")
            if regular_only and not stat.S_ISREG(mode):
                raise InputError(f"{source}: not a regular file (a pipe or a device)")
            with open(path, "rb") as f:
                data = f.read(limit + 1)
        except OSError as err:
            raise InputError(f"{source}: cannot read: {err.strerror or err}") from None
    if len(data) > limit:
        raise InputError(f"{source}: larger than {_size(limit)} (the input size limit)")
    return data


def decode_text(data: bytes, source: str) -> str:
    """UTF-8 text (a leading BOM dropped); otherwise an InputError giving the position."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        column = err.start - (data.rfind(b"\n", 0, err.start) + 1) + 1
        raise InputError(f"{source}: not UTF-8 text: byte 0x{data[err.start]:02x} at line "
                         f"{line}, column {column}") from None


def read_text(path: str | Path, limit: int = MAX_INPUT_BYTES) -> tuple[str, str]:
    """(UTF-8 text of `path` ('-' = stdin) within `limit` bytes, its name for messages)."""
    source = "<stdin>" if str(path) == "-" else str(path)
    return decode_text(read_bytes(path, limit), source), source


class _TooManyDigits(Exception):
    pass


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise _TooManyDigits(len(text.lstrip("-")))
    return int(text)


def check_nesting(data: Any, source: str, max_values: int | None = None) -> None:
    """Refuse data nested deeper than MAX_NESTING_DEPTH, integers longer than
    MAX_INT_DIGITS, or (with `max_values`) more values than that, counting a value
    reached twice (a YAML alias) twice. Iterative: any depth is safe."""
    stack: list[tuple[Any, int]] = [(data, 0)]
    count = 0
    big = 10 ** MAX_INT_DIGITS
    while stack:
        node, depth = stack.pop()
        count += 1
        if max_values is not None and count > max_values:
            raise InputError(f"{source}: more than {max_values} values with its aliases "
                             "expanded (the limit MAX_YAML_VALUES)")
        if isinstance(node, Mapping):
            children: Any = list(node.keys()) + list(node.values())
        elif isinstance(node, list | tuple):
            children = node
        else:
            if isinstance(node, int) and not isinstance(node, bool) and abs(node) >= big:
                raise InputError(f"{source}: an integer of more than {MAX_INT_DIGITS} digits "
                                 "(the limit MAX_INT_DIGITS)")
            continue
        if depth >= MAX_NESTING_DEPTH and len(children):
            raise InputError(f"{source}: nested deeper than {MAX_NESTING_DEPTH} levels (the "
                             "limit MAX_NESTING_DEPTH)")
        stack.extend((child, depth + 1) for child in children)


def parse_json(text: str, source: str) -> Any:
    """Parsed JSON within the limits. NaN/Infinity literals parse to floats here so the
    schema can name their field."""
    try:
        data = json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as err:
        raise InputError(f"{source}: invalid JSON at line {err.lineno}, column {err.colno}: "
                         f"{err.msg}") from None
    except RecursionError:
        raise InputError(f"{source}: nested deeper than {MAX_NESTING_DEPTH} levels (the limit "
                         "MAX_NESTING_DEPTH)") from None
    except _TooManyDigits as err:
        raise InputError(f"{source}: an integer of {err.args[0]} digits (the limit "
                         f"MAX_INT_DIGITS is {MAX_INT_DIGITS})") from None
    check_nesting(data, source)
    return data


def read_json(path: str | Path, limit: int = MAX_INPUT_BYTES) -> tuple[Any, str]:
    """(parsed JSON of `path` ('-' = stdin), its name for messages), within the limits."""
    text, source = read_text(path, limit)
    return parse_json(text, source), source


def parse_yaml(text: str, source: str) -> Any:
    """Parsed YAML within the limits (depth, values with aliases expanded, digits)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise InputError(f"{source}: invalid YAML{where}: {problem}") from None
    except RecursionError:
        raise InputError(f"{source}: nested deeper than {MAX_NESTING_DEPTH} levels (the limit "
                         "MAX_NESTING_DEPTH)") from None
    except ValueError as err:  # an integer longer than Python converts
        raise InputError(f"{source}: invalid YAML: {err}") from None
    check_nesting(data, source, max_values=MAX_YAML_VALUES)
    return data


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; a missing file or bad syntax is an InputError naming the file."""
    text, source = read_text(path, MAX_CONFIG_BYTES)
    return parse_yaml(text, source)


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
