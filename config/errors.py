"""The one leaf module: avloc's error types, their exit codes, and strict validation.

Every layer may import this module and it imports nothing of avloc, so nav/ and vision/
can define and validate their schemas without loading files, YAML or OpenCV. nav/ and
vision/ raise these errors; tools/ turns them into one-line messages. Pure: no I/O.
pydantic is imported only when something is validated: `avloc --help` and a command's
first error exit import this module and should not pay for pydantic.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    import pydantic

T = TypeVar("T")

# Every schema (a frozen pydantic dataclass or model) is built with this: an unknown key
# is an error (a typo must not silently fall back to a default), NaN and inf are refused.
# (A pydantic.ConfigDict is a plain dict: spelt as one, this module needs no pydantic.)
STRICT_CONFIG: pydantic.ConfigDict = {"extra": "forbid", "allow_inf_nan": False}


class AvlocError(Exception):
    """Base of avloc's own errors: the message is meant for the user, on one line."""

    exit_code = 1


class InputError(AvlocError, ValueError):
    """Malformed input or configuration; the message names the file and field."""

    exit_code = 2


class DegenerateGeometryError(AvlocError, ValueError):
    """The views cannot determine the target (near-parallel rays, behind a camera, ...)."""

    exit_code = 3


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
    """Build `model` (a pydantic model or pydantic dataclass) from plain data.

    A problem is an InputError naming `source` and the field, on one line.
    """
    import pydantic

    try:
        return pydantic.TypeAdapter(model).validate_python(data)
    except pydantic.ValidationError as err:
        raise InputError(format_validation_error(err, source)) from None
