"""`avloc replay RUN...`: re-run navigation and vision on logged runs (robot/replay.py).

Each RUN (a run folder or its log.mcap) is replayed in simulated time: its logged
samples, control ticks and captures go through the same MissionCore as in the run, and
the result is compared with the logged one (every number to 1e-9 on the same version).
`--set dotted.key=value` (repeatable) replays with other settings and shows the
difference. Many runs go to `--workers N` local processes (with a progress bar) or to a
Dask cluster (`--scheduler tcp://HOST:PORT`), then a summary table per run and overall.

Output: for one run, the replayed result (the keys of `avloc run --json`, plus `replay`:
matches, max_difference, differences, speed) as JSON with `--json`, else text; for many,
the table (or a JSON list). Exit status: 0 ok (a damaged log that still gave a result:
warning on stderr); 1 a replay without `--set` that does not reproduce its log; 2 a
malformed or damaged log with no result (names the file and the byte offset).
"""

from __future__ import annotations

import argparse
import functools
import math
import statistics
import sys
from pathlib import Path
from typing import Any

from config.errors import InputError
from robot.mission_settings import parse_override
from robot.replay import replay_summary
from tools import jsonout, options
from tools.benchio import format_table


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run folder(s) or log.mcap")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="replay with a changed setting (dotted key, repeatable), e.g. "
                             "nav.source=gps_compass, detect.detector=hough")
    parser.add_argument("--workers", type=options.count(min=1, max=256), default=1, metavar="N",
                        help="local worker processes for many runs (default 1)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="a Dask distributed scheduler (tcp://HOST:PORT) instead")
    parser.add_argument("--json", action="store_true", help="JSON on stdout")


def _row(summary: dict[str, Any]) -> dict[str, Any]:
    result = summary.get("result") or {}
    ellipse = result.get("ellipse_95") or {}
    inside = None
    if "error_m" in result and ellipse:
        from robot.mission_report import inside_ellipse

        t = result["truth"]
        inside = inside_ellipse((t["easting"] - result["easting"],
                                 t["northing"] - result["northing"]), ellipse)
    return {"run": Path(summary["run"]).name, "views": result.get("views", 0),
            "error_m": result.get("error_m", math.nan),
            "semi_major_m": ellipse.get("semi_major_m", math.nan),
            "inside_95": "-" if inside is None else ("yes" if inside else "no"),
            "matches": "yes" if summary["matches"] else "no",
            "max_diff": summary["max_difference"],
            "speed_x": summary["speed_x"],
            "damage": "yes" if summary.get("damage") else ""}


def _aggregate(rows: list[dict[str, Any]]) -> dict[str, Any]:
    errors = [r["error_m"] for r in rows if math.isfinite(r["error_m"])]
    judged = [r for r in rows if r["inside_95"] != "-"]
    return {"runs": len(rows),
            "located": sum(1 for r in rows if math.isfinite(r["semi_major_m"])),
            "median_error_m": statistics.median(errors) if errors else math.nan,
            "max_error_m": max(errors) if errors else math.nan,
            "coverage_95": (sum(r["inside_95"] == "yes" for r in judged) / len(judged)
                            if judged else math.nan),
            "mean_views": statistics.fmean(r["views"] for r in rows) if rows else math.nan,
            "reproduced": sum(r["matches"] == "yes" for r in rows)}


def _one_result(summary: dict[str, Any]) -> dict[str, Any]:
    out = dict(summary.get("result") or {})
    out["run_dir"] = summary["run"]
    out["replay"] = {k: summary[k] for k in ("matches", "max_difference", "differences",
                                             "events", "sim_duration_s", "wall_s", "speed_x",
                                             "cpu_s", "parts_s", "damage", "overrides")
                     if k in summary}
    if summary.get("logged"):
        out["replay"]["logged"] = {k: summary["logged"].get(k) for k in
                                   ("easting", "northing", "up", "ellipse_95", "error_m")}
    return out


def run(args: argparse.Namespace) -> int:
    overrides = [parse_override(text) for text in args.set]
    if args.workers < 1:
        raise InputError(f"--workers: must be >= 1 (got {args.workers})")
    for path in args.runs:
        if not Path(path).exists():
            raise InputError(f"{path}: no such run folder or log")
    fn = functools.partial(replay_summary, overrides=overrides)
    if len(args.runs) == 1 and args.scheduler is None:
        summaries = [fn(Path(args.runs[0]))]
        errors: list[tuple[str, str, int]] = []
    else:
        from robot.parallel import map_runs

        outcomes = map_runs(fn, args.runs, workers=args.workers, scheduler=args.scheduler,
                            progress=not args.json, desc="replay")
        summaries = [o.value for o in outcomes if o.ok]
        errors = [(o.run, o.error or "", o.exit_code) for o in outcomes if not o.ok]
    for run_path, message, _ in errors:
        print(f"avloc replay: {run_path}: {message}", file=sys.stderr)
    for s in summaries:
        if s.get("damage"):
            print(f"avloc replay: warning: {s['run']}: the log is damaged; replayed up to "
                  f"{s['damage']}", file=sys.stderr)
    if len(args.runs) == 1 and summaries:
        one = _one_result(summaries[0])
        if args.json:
            print(jsonout.dumps(one, indent=1))
        else:
            _print_one(one)
    elif summaries or errors:
        rows = [_row(s) for s in summaries]
        agg = _aggregate(rows)
        if args.json:
            print(jsonout.dumps({"runs": [_one_result(s) for s in summaries],
                                 "failed": [{"run": r, "error": m} for r, m, _ in errors],
                                 "summary": agg}, indent=1))
        else:
            print(format_table(rows, title="replay per run"))
            print(format_table([agg], title="all runs"))
    if errors:
        return max(code for _, _, code in errors) or 1
    if not overrides and not all(s["matches"] for s in summaries):
        bad = [s["run"] for s in summaries if not s["matches"]]
        print(f"avloc replay: {len(bad)} run(s) did not reproduce their logged result: "
              f"{', '.join(bad)}", file=sys.stderr)
        return 1
    return 0


def _print_one(one: dict[str, Any]) -> None:
    r = one["replay"]
    if "easting" in one:
        e = one["ellipse_95"]
        print(f"replayed: easting {one['easting']:.3f} m, northing {one['northing']:.3f} m, "
              f"up {one['up']:.3f} m; 95 % semi-major {e['semi_major_m']:.3f} m, "
              f"{one['views']} views")
        if "error_m" in one:
            print(f"error against the simulator's truth: {one['error_m']:.3f} m")
    else:
        print("replayed: no result")
    logged = r.get("logged")
    if logged:
        print(f"logged:   easting {logged['easting']:.3f} m, northing "
              f"{logged['northing']:.3f} m, up {logged['up']:.3f} m; 95 % semi-major "
              f"{logged['ellipse_95']['semi_major_m']:.3f} m")
    if r["matches"]:
        print(f"reproduced to 1e-9 (largest difference {r['max_difference']:.2g})")
    else:
        print(f"{len(r['differences'])} field(s) differ (largest {r['max_difference']:.3g}):")
        for key, (a, b) in list(r["differences"].items())[:12]:
            print(f"  {key}: logged {a!r} -> replayed {b!r}")
    print(f"{r['events']} events, {r['sim_duration_s']:.1f} s of run in {r['wall_s']:.2f} s "
          f"({r['speed_x']:.0f}x real time)")
    if r.get("parts_s"):
        print("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in r["parts_s"].items())
              + f"; CPU {r['cpu_s']:.2f} s")
