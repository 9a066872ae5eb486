"""Map one per-run function over many run folders: local processes or a Dask cluster.

`map_runs(fn, runs, workers=N)` runs `fn(run_path)` for every run in `N` local processes
(`workers=1`: in this process), with a progress bar on stderr; `scheduler="tcp://HOST:PORT"`
sends the same calls to an existing Dask distributed cluster instead (the runs' paths must
be readable by its workers, and avloc installed there). `fn` must be picklable: a
module-level function, or a functools.partial of one.

Results come back in the order of `runs`, one `RunOutcome` each; a run that fails (an
exception, or a worker process that dies) gets its error there and the others go on.
"""

from __future__ import annotations

import multiprocessing
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from config.errors import AvlocError, InputError


@dataclass(frozen=True)
class RunOutcome:
    """What `fn` returned for one run, or why it failed (one line)."""

    run: str
    value: Any = None
    error: str | None = None
    error_type: str | None = None
    exit_code: int = 0  # the failure's avloc exit code (2 malformed, 3 degenerate, 1 other)
    elapsed_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None


def call_one(fn: Callable[[Path], Any], run: str) -> RunOutcome:
    """Run `fn` on one run, turning any exception into a RunOutcome (runs in the worker)."""
    t0 = time.perf_counter()
    try:
        value = fn(Path(run))
    except Exception as err:  # one bad run must not end the batch
        code = err.exit_code if isinstance(err, AvlocError) else 1
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        if not isinstance(err, AvlocError):
            where = traceback.extract_tb(err.__traceback__)[-1:]
            if where:
                message += f" ({Path(where[0].filename).name}:{where[0].lineno})"
        return RunOutcome(run, error=message, error_type=type(err).__name__, exit_code=code,
                          elapsed_s=time.perf_counter() - t0)
    return RunOutcome(run, value=value, elapsed_s=time.perf_counter() - t0)


def _progress(total: int, enabled: bool | None, desc: str):
    from tqdm import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit="run", file=sys.stderr, disable=not enabled,
                leave=False)


def map_runs(fn: Callable[[Path], Any], runs: Sequence[str | Path], *, workers: int = 1,
             scheduler: str | None = None, progress: bool | None = None,
             desc: str = "runs", connect_timeout_s: float = 10.0) -> list[RunOutcome]:
    """`fn(run)` for every run; outcomes in the order of `runs`.

    `workers`: local processes (1 = this process). `scheduler`: a Dask scheduler address
    (tcp://HOST:PORT), used instead of local processes. `progress`: a bar on stderr
    (None: only when stderr is a terminal).
    """
    paths = [str(r) for r in runs]
    if workers < 1:
        raise InputError(f"--workers: must be at least 1 (got {workers})")
    bar = _progress(len(paths), progress, desc)
    try:
        if scheduler is not None:
            return _map_dask(fn, paths, scheduler, bar, connect_timeout_s)
        if workers == 1 or len(paths) <= 1:
            out = []
            for p in paths:
                out.append(call_one(fn, p))
                bar.update(1)
            return out
        return _map_processes(fn, paths, workers, bar)
    finally:
        bar.close()


def _map_processes(fn: Callable[[Path], Any], paths: list[str], workers: int,
                   bar: Any) -> list[RunOutcome]:
    # forkserver: workers are forked from a clean server process, never from this one
    # (which may hold threads: a live log, a Dask client) -- fork with threads can hang.
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["robot.parallel", "robot.runlog"])  # workers start warm
    results: dict[int, RunOutcome] = {}
    todo = list(range(len(paths)))
    while todo:
        suspects: list[int] = []
        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx) as pool:
            futures: dict[Future, int] = {pool.submit(call_one, fn, paths[i]): i for i in todo}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = futures[fut]
                    try:
                        results[i] = fut.result()
                        bar.update(1)
                    except BrokenProcessPool:
                        suspects.append(i)
        # A worker died (segfault, os._exit, OOM kill): every run not yet finished failed
        # with it. Re-run those in order in one single-worker pool: the first to fail there
        # is the one that kills its worker; the runs after it go round again.
        todo = []
        if suspects:
            suspects.sort()
            with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as alone:
                futs = [alone.submit(call_one, fn, paths[i]) for i in suspects]
                for k, (i, fut) in enumerate(zip(suspects, futs, strict=True)):
                    try:
                        results[i] = fut.result()
                        bar.update(1)
                    except BrokenProcessPool:
                        results[i] = _died(paths[i])
                        bar.update(1)
                        todo = suspects[k + 1:]
                        break
    return [results[i] for i in range(len(paths))]


def _died(run: str) -> RunOutcome:
    return RunOutcome(run, error="its worker process died (crash or killed)",
                      error_type="WorkerDied", exit_code=1)


def _map_dask(fn: Callable[[Path], Any], paths: list[str], scheduler: str,
              bar: Any, connect_timeout_s: float) -> list[RunOutcome]:
    from distributed import Client, as_completed

    try:
        # the default client: distributed.as_completed looks it up
        client = Client(scheduler, timeout=connect_timeout_s)
    except (OSError, TimeoutError, ValueError) as err:
        raise InputError(f"--scheduler {scheduler}: cannot reach the Dask scheduler "
                         f"({type(err).__name__}: {err})") from None
    results: dict[int, RunOutcome] = {}
    try:
        stamp = time.time_ns()
        futures = [client.submit(call_one, fn, p, pure=False, key=f"avloc-run-{stamp}-{i}")
                   for i, p in enumerate(paths)]
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in as_completed(futures):
            i = index[fut.key]
            try:
                results[i] = fut.result()
            except Exception as err:  # KilledWorker, a lost connection: this run only
                results[i] = RunOutcome(paths[i], error=f"on the cluster: {err}".splitlines()[0],
                                        error_type=type(err).__name__, exit_code=1)
            bar.update(1)
    finally:
        client.close()
    return [results[i] for i in range(len(paths))]


def run_summary(run: Path) -> dict[str, Any]:
    """What a run log holds: messages per kind, the time span, and any damage (picklable)."""
    from robot.runlog import RunReader

    reader = RunReader(run)
    counts: dict[str, int] = {}
    first = last = None
    for rec in reader:
        counts[rec.kind] = counts.get(rec.kind, 0) + 1
        t = rec.t_s
        first = t if first is None else first
        last = t
    return {"run": str(run), "counts": counts, "t_first_s": first, "t_last_s": last,
            "closed_cleanly": reader.closed_cleanly,
            "damage": None if reader.damage is None else str(reader.damage)}
