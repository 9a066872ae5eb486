"""Command-line option types: every option is checked when it is parsed, before any work.

argparse `type=` factories. A bad value ends the command at once with one line
(``avloc detect: error: argument --roi: X0 must be a finite number (got 'nan')``, exit 2),
never after a benchmark has run for minutes. Use these for every numeric and output option
of every tool (tools/cli.py prints argparse's errors on one line).

    p.add_argument("--sigma-px", type=real(min=0.0), default=0.0)
    p.add_argument("--frames", type=count(min=1))
    p.add_argument("--out", type=out_dir)        # created and write-probed at parse time
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from config.errors import short_repr

MAX_SEED = 2**63 - 1
MAX_BAUD = 100_000_000  # serial ports: above any real UART's rate


def _bounds_text(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    return " and ".join(parts)


def check_real(value: float, name: str = "value", *, min: float | None = None,
               max: float | None = None, min_open: bool = False,
               max_open: bool = False) -> float:
    """`value` if finite and within the bounds; ValueError naming `name` otherwise."""
    bounds = _bounds_text(min, max, min_open, max_open)
    ok = math.isfinite(value)
    if ok and min is not None:
        ok = value > min if min_open else value >= min
    if ok and max is not None:
        ok = value < max if max_open else value <= max
    if not ok:
        raise ValueError(f"{name} must be a finite number{' ' + bounds if bounds else ''} "
                         f"(got {value!r})")
    return value


def real(*, min: float | None = None, max: float | None = None, min_open: bool = False,
         max_open: bool = False) -> Callable[[str], float]:
    """A finite float within [min, max] (open ends with min_open/max_open)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number (got {short_repr(text)})") from None
        try:
            return check_real(value, "the value", min=min, max=max, min_open=min_open,
                              max_open=max_open)
        except ValueError as err:
            raise argparse.ArgumentTypeError(f"{err} (from {short_repr(text)})") from None
    parse.__name__ = "real"
    return parse


def positive(max: float | None = None) -> Callable[[str], float]:
    """A finite float > 0 (and <= max)."""
    return real(min=0.0, min_open=True, max=max)


def count(*, min: int | None = 0, max: int | None = None) -> Callable[[str], int]:
    """An integer within [min, max]."""
    def parse(text: str) -> int:
        stripped = text.strip()
        if len(stripped.lstrip("+-")) > 30 or not stripped.lstrip("+-").isdigit():
            raise argparse.ArgumentTypeError(f"not a whole number (got {short_repr(text)})")
        value = int(stripped)
        if (min is not None and value < min) or (max is not None and value > max):
            raise argparse.ArgumentTypeError(
                f"must be a whole number {_bounds_text(min, max, False, False)} "
                f"(got {short_repr(text)})")
        return value
    parse.__name__ = "count"
    return parse


seed = count(min=0, max=MAX_SEED)


def reals(n: int, names: tuple[str, ...]) -> Callable[[str], tuple[float, ...]]:
    """`n` comma-separated finite floats, e.g. an ROI ``X0,Y0,X1,Y1``."""
    def parse(text: str) -> tuple[float, ...]:
        parts = text.split(",")
        if len(parts) != n:
            raise argparse.ArgumentTypeError(f"expected {','.join(names)} ({n} numbers) "
                                             f"(got {short_repr(text)})")
        values = []
        for name, part in zip(names, parts, strict=True):
            try:
                values.append(check_real(float(part), name))
            except ValueError as err:
                msg = str(err) if "finite" in str(err) else f"{name} must be a number"
                raise argparse.ArgumentTypeError(f"{msg} (from {short_repr(text)})") from None
        return tuple(values)
    parse.__name__ = "reals"
    return parse


def _probe_writable(directory: Path, what: str) -> None:
    try:
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as err:
        raise argparse.ArgumentTypeError(f"{what} {short_repr(str(directory))}: not writable: "
                                         f"{err.strerror or err}") from None


def out_dir(text: str) -> Path:
    """An output directory: created now if missing, and proven writable."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{short_repr(text)} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise argparse.ArgumentTypeError(f"cannot create directory {short_repr(text)}: "
                                         f"{err.strerror or err}") from None
    _probe_writable(path, "directory")
    return path


def new_dir(text: str) -> Path:
    """An output directory that is checked now but created only when the work starts (a
    command that fails on its input leaves nothing behind): not a file, and it or its
    nearest existing parent is a directory we can write to."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{short_repr(text)} exists and is not a directory")
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise argparse.ArgumentTypeError(f"cannot create directory {short_repr(text)}: "
                                         f"{short_repr(str(existing))} is not a directory")
    _probe_writable(existing, "directory")
    return path


def out_file(text: str) -> Path:
    """An output file: not a directory, in an existing directory we can write to."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{short_repr(text)} is a directory")
    parent = path.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"no such directory {short_repr(str(parent))}")
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"{short_repr(text)}: not writable")
    _probe_writable(parent, "directory")
    return path
