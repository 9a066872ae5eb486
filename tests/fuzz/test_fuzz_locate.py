"""Fuzz `avloc locate` (JSON problems on stdin): any JSON, mutated problems, mutated bytes,
single and batch. The contract: exit 0/2/3, no traceback, bounded stderr, strict JSON, and
in a batch every problem answered in place."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.conftest import fuzz_settings
from tests.fuzz.contract import run_main, violations
from tests.fuzz.hostile_cases import DEMO
from tests.fuzz.strategies import ANY_JSON, bytes_mutation, mutated

# Generous: the suite shares two cores with others; a real hang is caught anyway.
MAX_SECONDS = 60.0


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    run_main(["locate", "-"], b"{}")  # imports and caches outside the timed examples


def _check(data: bytes, batch_len: int | None = None) -> None:
    out = run_main(["locate", "-"], data)
    assert violations(out) == [], (out.stderr[-400:], data[:300])
    assert out.seconds < MAX_SECONDS
    if batch_len is not None and out.stdout.strip().startswith("["):
        results = json.loads(out.stdout)
        assert len(results) == batch_len
        assert all(("error" in r) != ("easting" in r) for r in results)


@fuzz_settings(12, 0.01)
@given(ANY_JSON)
def test_any_json(value) -> None:
    _check(json.dumps(value).encode())


@fuzz_settings(15, 0.01)
@given(mutated(DEMO))
def test_mutated_problem(problem) -> None:
    _check(json.dumps(problem).encode())


@fuzz_settings(6, 0.01)
@given(st.lists(mutated(DEMO, max_mutations=2), min_size=1, max_size=3))
def test_mutated_batch(problems) -> None:
    _check(json.dumps([DEMO, *problems]).encode(), batch_len=len(problems) + 1)


@fuzz_settings(12, 0.01)
@given(bytes_mutation(json.dumps(DEMO).encode()))
def test_mutated_bytes(data: bytes) -> None:
    _check(data)
