"""The parallel runner: results per run in order, one bad run never ends the batch, on
local processes and on a Dask cluster (a LocalCluster started and stopped here)."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest

from config.errors import InputError
from nav.samples import CompassReading, EncoderReading
from robot.parallel import RunOutcome, call_one, map_runs, run_summary
from robot.runlog import LOG_NAME, RunLog


def _make_run(run_dir: Path, n: int) -> Path:
    t = [0.0]
    with RunLog.open(run_dir, {"n": str(n)}, clock=lambda: t[0]) as log:
        for i in range(n):
            t[0] = i * 0.02
            log.log_encoders(EncoderReading(t[0], i, -i))
            log.log_compass(CompassReading(t[0], 90.0))
    return run_dir


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("runs")
    good = [_make_run(root / f"run{i}", 10 * (i + 1)) for i in range(3)]
    bad = root / "corrupt"
    bad.mkdir()
    (bad / LOG_NAME).write_bytes(b"\x89MCAP0\r\n" + b"\xff" * 64)
    missing = root / "missing"  # no folder at all
    return [good[0], bad, good[1], missing, good[2]]


def _encoder_count(run: Path, fail_on: str = "") -> int:
    if run.name == fail_on:
        raise RuntimeError("deliberate failure")
    summary = run_summary(run)
    if summary["damage"]:
        raise InputError(summary["damage"])
    return summary["counts"]["encoders"]


def _die_on(run: Path, name: str) -> int:
    if run.name == name:
        os._exit(3)  # a worker that crashes hard (segfault, OOM kill)
    return _encoder_count(run)


def _check(outcomes: list[RunOutcome], runs: list[Path]) -> None:
    assert [o.run for o in outcomes] == [str(r) for r in runs]
    assert [o.value for o in outcomes if o.ok] == [10, 20, 30]
    bad = {Path(o.run).name: o for o in outcomes if not o.ok}
    assert set(bad) == {"corrupt", "missing"}
    assert bad["corrupt"].exit_code == 2 and "byte" in bad["corrupt"].error
    assert bad["missing"].exit_code == 2 and "cannot open" in bad["missing"].error


def test_in_process(runs: list[Path]) -> None:
    _check(map_runs(_encoder_count, runs, workers=1, progress=False), runs)


def test_local_processes_survive_errors_and_a_dying_worker(runs: list[Path]) -> None:
    some = [runs[0], runs[1], runs[2], runs[4]]  # run0, corrupt, run1, run2
    outcomes = map_runs(functools.partial(_die_on, name="run1"), some, workers=2,
                        progress=False)
    assert [o.run for o in outcomes] == [str(r) for r in some]
    by_name = {Path(o.run).name: o for o in outcomes}
    assert by_name["run1"].error_type == "WorkerDied"
    assert by_name["corrupt"].exit_code == 2
    assert by_name["run0"].value == 10 and by_name["run2"].value == 30


def test_dask_local_cluster(runs: list[Path]) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        outcomes = map_runs(_encoder_count, runs, scheduler=cluster.scheduler_address,
                            progress=False)
    _check(outcomes, runs)


def test_an_unreachable_scheduler_is_an_input_error(runs: list[Path]) -> None:
    with pytest.raises(InputError, match="cannot reach"):
        map_runs(_encoder_count, runs[:1], scheduler="tcp://127.0.0.1:9",
                 connect_timeout_s=1.0)


def test_call_one_names_where_an_unexpected_error_happened(runs: list[Path]) -> None:
    out = call_one(functools.partial(_encoder_count, fail_on="run0"), str(runs[0]))
    assert not out.ok and out.exit_code == 1 and out.error_type == "RuntimeError"
    assert "deliberate failure (test_parallel.py:" in out.error


def test_workers_must_be_positive(runs: list[Path]) -> None:
    with pytest.raises(InputError, match="workers"):
        map_runs(_encoder_count, runs, workers=0)
