"""Hypothesis strategies for hostile input: any JSON, hostile scalars, mutations of a
valid document (one field replaced, removed or added)."""

from __future__ import annotations

import copy
from typing import Any

from hypothesis import strategies as st

HOSTILE_SCALARS = st.sampled_from([
    None, True, False, 0, -1, 1, 0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, 1e308, 2**63,
    -(2**63), 10**39, float("nan"), float("inf"), float("-inf"), "", "1", "968", "nan",
    "yes", "x" * 300, "\u00e9", [], {}, [1], [1, 2], [[]], {"a": 1},
])

JSON_SCALARS = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-(10**45), max_value=10**45),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12), HOSTILE_SCALARS)

ANY_JSON = st.recursive(
    JSON_SCALARS,
    lambda children: st.one_of(st.lists(children, max_size=4),
                               st.dictionaries(st.text(max_size=8), children, max_size=4)),
    max_leaves=16)


def paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (keys / indices) into `doc`, containers included."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += paths(v, prefix + (i,))
    return out


def replaced(doc: Any, path: tuple, value: Any, delete: bool = False) -> Any:
    """A copy of `doc` with the node at `path` replaced by `value` (or removed)."""
    doc = copy.deepcopy(doc)  # (not a JSON round trip: YAML's integer keys must stay)
    if not path:
        return value
    node = doc
    for part in path[:-1]:
        node = node[part]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


@st.composite
def mutated(draw: st.DrawFn, doc: Any, max_mutations: int = 3) -> Any:
    """`doc` with 1..max_mutations of its nodes replaced, removed, or a key added."""
    for _ in range(draw(st.integers(1, max_mutations))):
        all_paths = paths(doc)
        path = draw(st.sampled_from(all_paths))
        action = draw(st.sampled_from(["hostile", "any", "delete", "add"]))
        if action == "delete" and path:
            doc = replaced(doc, path, None, delete=True)
        elif action == "add":
            target = path
            node = doc
            for part in target:
                node = node[part]
            if isinstance(node, dict):
                doc = replaced(doc, target + (draw(st.text(max_size=6)),),
                               draw(HOSTILE_SCALARS))
            else:
                doc = replaced(doc, path, draw(HOSTILE_SCALARS))
        else:
            value = draw(HOSTILE_SCALARS if action == "hostile" else ANY_JSON)
            doc = replaced(doc, path, value)
    return doc


def bytes_mutation(data: bytes) -> st.SearchStrategy[bytes]:
    """`data` truncated, with bytes flipped, or with a run of random bytes inserted."""
    n = len(data)

    @st.composite
    def go(draw: st.DrawFn) -> bytes:
        kind = draw(st.sampled_from(["truncate", "flip", "insert"]))
        if kind == "truncate":
            return data[: draw(st.integers(0, n))]
        if kind == "flip":
            out = bytearray(data)
            for _ in range(draw(st.integers(1, 8))):
                out[draw(st.integers(0, n - 1))] = draw(st.integers(0, 255))
            return bytes(out)
        at = draw(st.integers(0, n))
        return data[:at] + draw(st.binary(min_size=1, max_size=64)) + data[at:]
    return go()
