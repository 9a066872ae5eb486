"""Fuzz profiles: a few thousand examples in the suite; `make fuzz` sets AVLOC_FUZZ=1 for
>= 100,000 (the entry points' shares below), randomised instead of derandomised."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

FUZZ = bool(os.environ.get("AVLOC_FUZZ"))
FUZZ_TOTAL = int(os.environ.get("AVLOC_FUZZ_EXAMPLES", "100000"))
_HEALTH = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much,
           HealthCheck.function_scoped_fixture, HealthCheck.large_base_example]


def fuzz_settings(ci_examples: int, share: float) -> settings:
    """`ci_examples` in the suite; `share` of AVLOC_FUZZ_EXAMPLES under `make fuzz`."""
    if FUZZ:
        return settings(max_examples=max(ci_examples, int(share * FUZZ_TOTAL)),
                        derandomize=False, deadline=None, suppress_health_check=_HEALTH,
                        database=None)
    return settings(max_examples=ci_examples, deadline=None, suppress_health_check=_HEALTH)


def count_example(name: str) -> None:
    """Under `make fuzz`, count an example of a test whose @given is nested (hypothesis's
    statistics do not report those) in the file AVLOC_FUZZ_COUNTS names, one line each."""
    path = os.environ.get("AVLOC_FUZZ_COUNTS")
    if FUZZ and path:
        with open(path, "a", encoding="utf-8") as f:
            f.write(name + "\n")
