"""The one JSON writer of avloc's command-line tools: strict JSON, always.

Python's json writes NaN and Infinity, which are not JSON (a strict reader refuses the
whole document). Here a non-finite float becomes null, numpy scalars and arrays become
plain numbers and lists, and tuples lists; the text is what `json.loads` (or any strict
JSON reader) reads back.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def plain(obj: Any) -> Any:
    """`obj` as plain JSON data: non-finite floats -> None, numpy -> Python."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, str | int):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k) if not isinstance(k, str) else k: plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.generic):
        return plain(obj.item())
    raise TypeError(f"not JSON data: {type(obj).__name__}")


def dumps(obj: Any, indent: int | None = 2) -> str:
    """Strict JSON text of `obj` (see the module docstring)."""
    return json.dumps(plain(obj), indent=indent, allow_nan=False)
