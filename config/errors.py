"""The one leaf module: avloc's error types, their exit codes, and strict validation.

Every layer may import this module and it imports nothing of avloc, so nav/ and vision/
can define and validate their schemas without loading files, YAML or OpenCV. nav/ and
vision/ raise these errors; tools/ turns them into one-line messages. Pure: no I/O.
pydantic is imported only when something is validated (or `Real`/`Count` are asked for):
`avloc --help` and a command's first error exit import this module and should not pay
for pydantic.

Numbers must be numbers: `validate` checks plain data in pydantic's strict JSON mode, so
every numeric field of every schema refuses strings ("968"), booleans (true, YAML's `yes`)
and non-finite values, and an integer field refuses 3.0; arrays still fill tuples.
(A schema must not use a `model_validator(mode="before")` that hands back Python lists:
strict JSON mode refuses those for tuples; use mode="after".) `Real` and `Count` keep a
field strict when a model is built from Python objects too.

Messages are bounded: every AvlocError's text is one line of at most MAX_MESSAGE_CHARS
(a hostile 5 MB value must not be echoed back); `short_repr` quotes a value in a message.
"""

from __future__ import annotations

import dataclasses
import json
import reprlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

if TYPE_CHECKING:
    import pydantic

T = TypeVar("T")

# Every schema (a frozen pydantic dataclass or model) is built with this: an unknown key
# is an error (a typo must not silently fall back to a default), NaN and inf are refused.
# (A pydantic.ConfigDict is a plain dict: spelt as one, this module needs no pydantic.)
STRICT_CONFIG: pydantic.ConfigDict = {"extra": "forbid", "allow_inf_nan": False}


def __getattr__(name: str) -> Any:
    """The strict number types, built on first use (so importing this module does not load
    pydantic): `Real` is a JSON/YAML number (not "12.5", not true/yes), finite; `Count` a
    strict integer."""
    if name not in ("Real", "Count"):  # e.g. the import system asking for __path__
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import pydantic

    if name == "Real":
        return Annotated[float, pydantic.Strict(), pydantic.AllowInfNan(False)]
    return Annotated[int, pydantic.Strict()]


MAX_MESSAGE_CHARS = 400

_REPR = reprlib.Repr()
_REPR.maxstring = 40
_REPR.maxother = 40
_REPR.maxlong = 40
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 4
_REPR.maxlevel = 2


def short_repr(value: Any) -> str:
    """repr(value) cut short (strings, long ints and nested containers alike); cheap on
    any input: it never builds the full repr."""
    return _REPR.repr(value)


def bounded(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """`text` on one line and at most `limit` characters (an ellipsis marks the cut)."""
    text = str(text)
    one = " ".join(text.split()) if ("\n" in text or "\r" in text) else text
    return one if len(one) <= limit else one[: limit - 3] + "..."


class AvlocError(Exception):
    """Base of avloc's own errors: the message is meant for the user, on one line."""

    exit_code = 1

    def __init__(self, message: object = "", *args: object) -> None:
        super().__init__(bounded(str(message)), *args)


class InputError(AvlocError, ValueError):
    """Malformed input or configuration; the message names the file and field."""

    exit_code = 2


class DegenerateGeometryError(AvlocError, ValueError):
    """The views cannot determine the target (near-parallel rays, behind a camera, ...)."""

    exit_code = 3


def format_validation_error(err: pydantic.ValidationError, source: str) -> str:
    """The first problem of a pydantic error as ``source: a.b[2].c: message (got x)``."""
    first = err.errors(include_url=False)[0]
    loc = ""
    for part in first.get("loc", ()):
        loc += f"[{part}]" if isinstance(part, int) else (f".{part}" if loc else str(part))
    if len(loc) > 80:
        loc = loc[:77] + "..."
    msg = first.get("msg", "invalid value")
    msg = msg.removeprefix("Value error, ")
    got = first.get("input")
    shown = ("" if first.get("type") == "missing" or isinstance(got, Mapping)
             else f" (got {short_repr(got)})")
    n_more = err.error_count() - 1
    more = f" [+{n_more} more]" if n_more else ""
    return f"{source}: {loc or '<top>'}: {msg}{shown}{more}"


def _plain(obj: Any) -> Any:
    """JSON encoding of what json cannot encode itself (numpy scalars and arrays,
    dataclasses, models; YAML dates as their text)."""
    import pydantic

    if isinstance(obj, pydantic.BaseModel):
        return obj.model_dump()
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    for method in ("tolist", "item"):  # numpy arrays, then numpy scalars
        if callable(getattr(obj, method, None)):
            return getattr(obj, method)()
    return str(obj)


_ADAPTERS: dict[Any, Any] = {}


def _adapter(model: Any) -> pydantic.TypeAdapter:
    """One cached TypeAdapter per model (building one costs far more than validating)."""
    import pydantic

    try:
        return _ADAPTERS[model]
    except KeyError:
        return _ADAPTERS.setdefault(model, pydantic.TypeAdapter(model))
    except TypeError:  # an unhashable type expression
        return pydantic.TypeAdapter(model)


def validate(model: type[T], data: Any, source: str) -> T:
    """Build `model` (a pydantic model or pydantic dataclass) from plain data, strictly:
    every field as pydantic's strict mode validates JSON (numbers must be numbers).

    A problem is an InputError naming `source` and the field, on one line.
    """
    try:
        text = json.dumps(data, default=_plain)
    except (TypeError, ValueError) as err:
        raise InputError(f"{source}: not plain data ({bounded(str(err), 100)})") from None
    except RecursionError:
        raise InputError(f"{source}: nested too deeply") from None
    return validate_json(model, text, source)


def validate_json(model: type[T], text: str | bytes, source: str) -> T:
    """`validate` for data already encoded as JSON text."""
    import pydantic

    try:
        return _adapter(model).validate_json(text, strict=True)
    except pydantic.ValidationError as err:
        raise InputError(format_validation_error(err, source)) from None
