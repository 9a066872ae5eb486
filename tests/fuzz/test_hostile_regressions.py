"""Every hostile input that ever broke the CLI's contract (issue #8 and the fuzz suite's
finds, tests/fuzz/hostile_cases.py), run again: in this process where that is cheap, as a
child process under a memory limit and a timeout for the few that were bombs."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.fuzz.contract import run_main, run_subprocess, violations
from tests.fuzz.hostile_cases import CASES, build

# A few bombs of before the fix also as real processes, each under 2 GiB of address space
# and a timeout (generous: the suite shares two cores), so that a regression cannot take
# the test run's memory with it.
SUBPROCESS = {"locate-dev-zero", "locate-sensors-bomb", "dlt-many-points", "detect-fifo"}
# Cases that cost 10-30 s each even fixed (a limit reached only after real work): their
# long form under the slow marker (make test-slow), so the suite's tests/fuzz stays cheap.
HEAVY = {"dlt-many-points", "locate-sensors-nested"}
CHEAP_CHILD = {"locate-dev-zero"}


def _param(case, slow: bool):
    return pytest.param(case, id=case.name, marks=[pytest.mark.slow] if slow else [])


IN_PROCESS = [_param(c, c.name in HEAVY) for c in CASES]
CHILD = [_param(c, c.name not in CHEAP_CHILD) for c in CASES if c.name in SUBPROCESS]


@pytest.mark.parametrize("case", IN_PROCESS)
def test_hostile_input_in_process(case, tmp_path: Path) -> None:
    argv, stdin = build(case, tmp_path)
    out = run_main(argv, stdin)
    assert violations(out, json_out=case.json_out, expect=case.expect) == [], out.stderr[-500:]


@pytest.mark.parametrize("case", CHILD)
def test_hostile_input_subprocess(case, tmp_path: Path) -> None:
    argv, stdin = build(case, tmp_path)
    out = run_subprocess(argv, stdin, timeout_s=180.0, memory_bytes=2 << 30)
    assert violations(out, json_out=case.json_out, expect=case.expect) == [], out.stderr[-500:]
