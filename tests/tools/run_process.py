"""`avloc run` as a process of its own, for the tests that signal it mid-mission."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def start_run(args: list[str], out: Path) -> subprocess.Popen:
    """`python -m tools.cli run ARGS --out OUT`, its stdout and stderr piped as text."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "tools.cli", "run", *args, "--out", str(out)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def wait_for_progress(proc: subprocess.Popen, marker: str, timeout_s: float,
                      count: int = 1) -> str:
    """The progress read from stderr until `count` lines held `marker`, the stream ended, or
    `timeout_s` passed (checked between lines: the daemon prints one every ~2 s)."""
    deadline = time.monotonic() + timeout_s
    seen = ""
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        seen += line
        if not line or seen.count(marker) >= count:
            break
    return seen


def stop(proc: subprocess.Popen) -> None:
    """Kill the process if it is still running (a failed test must not leave it behind)."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
