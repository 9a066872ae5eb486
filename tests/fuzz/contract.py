"""The CLI's contract on hostile input, as a checker shared by the fuzz and regression tests.

- exit status 0, 2 (malformed input) or 3 (degenerate geometry), nothing else;
- never a traceback, never a Python warning on stderr;
- stderr bounded: every line at most MAX_LINE_CHARS, at most MAX_STDERR_CHARS in all, and a
  non-zero exit says why in an ``error:`` line;
- JSON on stdout is strict JSON (no NaN / Infinity);
- bounded time and memory: `run_subprocess` runs under a wall-clock timeout and an
  address-space limit; the in-process `run_main` reports its elapsed time.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import resource
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

MAX_LINE_CHARS = 1000
MAX_STDERR_CHARS = 20_000
ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Outcome:
    code: int | None        # None: crashed (exception escaped) or timed out
    stdout: str
    stderr: str
    seconds: float
    crash: str = ""         # the escaped exception or "timeout" / "memory"


def _strict_constant(name: str) -> float:
    raise ValueError(f"non-strict JSON constant {name}")


def violations(out: Outcome, *, json_out: bool = False, expect: int | None = None
               ) -> list[str]:
    """What `out` breaks of the contract (empty: it held)."""
    found: list[str] = []
    if out.crash:
        found.append(f"crash: {out.crash}")
    if out.code not in (0, 2, 3):
        found.append(f"exit status {out.code}")
    elif expect is not None and out.code != expect:
        found.append(f"exit status {out.code}, expected {expect}")
    if "Traceback" in out.stderr:
        found.append("traceback on stderr")
    if "Warning" in out.stderr:
        found.append("warning on stderr")
    if len(out.stderr) > MAX_STDERR_CHARS:
        found.append(f"stderr of {len(out.stderr)} chars")
    long = [ln for ln in out.stderr.splitlines() if len(ln) > MAX_LINE_CHARS]
    if long:
        found.append(f"stderr line of {len(long[0])} chars")
    if out.code not in (None, 0) and "error" not in out.stderr:
        found.append("non-zero exit without an error line")
    text = out.stdout.strip()
    if json_out or text[:1] in ("[", "{"):
        if json_out and not text:
            found.append("no JSON on stdout")
        elif text:
            try:
                json.loads(text, parse_constant=_strict_constant)
            except ValueError as err:
                found.append(f"stdout not strict JSON: {str(err)[:100]}")
    return found


def run_main(argv: Sequence[str], stdin: bytes | None = None) -> Outcome:
    """`avloc ARGV` in this process (tools.cli.main), stdout/stderr captured."""
    from tools.cli import main

    out, err = io.StringIO(), io.StringIO()
    stdin_stream = io.TextIOWrapper(io.BytesIO(stdin or b""), encoding="utf-8")
    saved = sys.stdin
    sys.stdin = stdin_stream
    crash = ""
    t0 = time.perf_counter()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code: int | None = main(list(argv))
            except SystemExit as exc:  # argparse
                code = exc.code if isinstance(exc.code, int) else 2
    except Exception as exc:  # noqa: BLE001 - the contract says none may escape
        code, crash = None, f"{type(exc).__name__}: {str(exc)[:200]}"
    finally:
        sys.stdin = saved
    return Outcome(code, out.getvalue(), err.getvalue(), time.perf_counter() - t0, crash)


def run_subprocess(argv: Sequence[str], stdin: bytes | None = None, *, timeout_s: float = 60.0,
                   memory_bytes: int = 3 << 30, cwd: Path | None = None) -> Outcome:
    """`avloc ARGV` as a child process under a timeout and an address-space limit."""
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))

    env = {**os.environ, "LC_ALL": "C.UTF-8", "PYTHONIOENCODING": "utf-8:strict"}
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-m", "tools.cli", *argv], input=stdin or b"",
                              capture_output=True, timeout=timeout_s, preexec_fn=limit,
                              cwd=cwd or ROOT, env=env)
    except subprocess.TimeoutExpired as exc:
        return Outcome(None, (exc.stdout or b"").decode(errors="replace"),
                       (exc.stderr or b"").decode(errors="replace"),
                       time.perf_counter() - t0, f"timeout after {timeout_s:g} s")
    err = proc.stderr.decode(errors="replace")
    crash = "out of memory" if "MemoryError" in err else ""
    return Outcome(proc.returncode, proc.stdout.decode(errors="replace"), err,
                   time.perf_counter() - t0, crash)
