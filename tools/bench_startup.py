"""`avloc bench startup`: how long `avloc` takes to start, against a bare interpreter.

Each case is a fresh process of this interpreter running the console script's entry
point (`tools.cli.main`, as the installed `avloc` script does). The cases run
round-robin, `--repeats` times each, so that machine noise hits them alike; the table
gives the median wall time, the median minus the bare `python -c pass` of the same run,
and the import time the interpreter reports (`-X importtime`, top-level imports summed,
one extra run). The target of issue #7: `avloc --help` and an error exit on a malformed
file at most 0.3 s above bare python. The other cases are reported for information.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tools.benchio import format_table, publish

TARGET_S = 0.3
_ENTRY = "import sys; from tools.cli import main; sys.exit(main())"
_IMPORT_LINE = re.compile(r"^import time:\s+(\d+)\s+\|\s+(\d+)\s+\|( *)(\S+)")


def _cases(tmp: Path) -> list[tuple[str, list[str] | None, int, bool]]:
    """(name, avloc arguments or None for bare python, expected exit code, has a target)."""
    bad_json = tmp / "malformed.json"
    bad_json.write_text('{"views": [\n', encoding="utf-8")
    bad_field = tmp / "bad_field.json"
    bad_field.write_text('{"camera": {"fx": -1}, "views": []}\n', encoding="utf-8")
    bad_yaml = tmp / "malformed.yaml"
    bad_yaml.write_text("detect: {detector: [\n", encoding="utf-8")
    image = tmp / "absent.png"
    return [
        ("python -c pass", None, 0, False),
        ("avloc --help", ["--help"], 0, True),
        ("avloc locate malformed.json", ["locate", str(bad_json)], 2, True),
        ("avloc bench --help", ["bench", "--help"], 0, False),
        ("avloc locate --help", ["locate", "--help"], 0, False),
        ("avloc locate bad_field.json", ["locate", str(bad_field)], 2, False),
        ("avloc detect --config malformed.yaml", ["detect", "--config", str(bad_yaml),
                                                  str(image)], 2, False),
    ]


def _command(args: list[str] | None, importtime: bool = False) -> list[str]:
    flags = ["-X", "importtime"] if importtime else []
    if args is None:
        return [sys.executable, *flags, "-c", "pass"]
    return [sys.executable, *flags, "-c", _ENTRY, *args]


def _run_once(args: list[str] | None, expected: int, cwd: Path) -> float:
    start = time.perf_counter()
    proc = subprocess.run(_command(args), cwd=cwd, capture_output=True, timeout=120)
    wall = time.perf_counter() - start
    if proc.returncode != expected:
        raise RuntimeError(f"{args}: exit {proc.returncode}, expected {expected}: "
                           f"{proc.stderr.decode(errors='replace').strip()[-300:]}")
    return wall


def import_time_s(args: list[str] | None, cwd: Path) -> float:
    """Sum of the top-level imports' cumulative times that `-X importtime` reports."""
    proc = subprocess.run(_command(args, importtime=True), cwd=cwd, capture_output=True,
                          timeout=120)
    total_us = 0
    for line in proc.stderr.decode(errors="replace").splitlines():
        m = _IMPORT_LINE.match(line)
        if m and len(m.group(3)) == 1:  # one space after the bar: a top-level import
            total_us += int(m.group(2))
    return total_us / 1e6


def bench(repeats: int) -> list[dict[str, object]]:
    with tempfile.TemporaryDirectory(prefix="avloc-startup-") as tmp_name:
        tmp = Path(tmp_name)
        cases = _cases(tmp)
        walls: dict[str, list[float]] = {name: [] for name, _, _, _ in cases}
        for _ in range(repeats):
            for name, args, expected, _ in cases:
                walls[name].append(_run_once(args, expected, tmp))
        bare = statistics.median(walls["python -c pass"])
        rows = []
        for name, args, _, has_target in cases:
            median = statistics.median(walls[name])
            above = median - bare
            rows.append({
                "command": name,
                "wall_median_s": round(median, 4),
                "above_bare_s": round(above, 4),
                "wall_min_s": round(min(walls[name]), 4),
                "import_time_s": round(import_time_s(args, tmp), 4),
                "target": (("met" if above <= TARGET_S else "MISSED") + f" (<= {TARGET_S} s)"
                           if has_target else "-"),
            })
    return rows


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=15,
                        help="runs of each case, round-robin (default 15)")
    parser.add_argument("--quick", action="store_true", help="3 runs of each case")
    parser.add_argument("--json", action="store_true", help="print the JSON payload instead")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="where to write bench_startup.md/.json (default bench_results/)")


def run(args: argparse.Namespace) -> int:
    repeats = 3 if args.quick else args.repeats
    if repeats < 1:
        from config.errors import InputError

        raise InputError(f"--repeats: must be >= 1 (got {repeats})")
    rows = bench(repeats)
    title = f"avloc start-up, median of {repeats} runs each (wall s)"
    text = format_table(rows, title=title)
    payload = {"bench": "startup", "repeats": repeats, "target_s": TARGET_S,
               "python": sys.executable, "rows": rows}
    publish("bench_startup", text, payload, args.out, args.json)
    return 0
