"""`avloc bench mission`: the whole simulated mission, its replay and its log, measured.

- mission wall time: `avloc run --sim`'s mission (robot.mission.Mission on the simulated
  robot and camera, in simulated time, with the run log written) from start to report,
  median over a few seeds (aim < 10 s; must stay < 60 s);
- replay speed: the same runs replayed from their logs (robot.replay, in this process: no
  start-up), as a multiple of the run's simulated duration (aim >= 1000x), the median of 3
  replays each, by wall time and by CPU time (a shared machine's load inflates the wall),
  with the wall time per part (read: reading the log and the loop; nav; detect; locate);
- log write rate: messages per second of run time per topic, against the sensors' rates,
  and the writer's throughput and drops; the writer's capacity flat out and at real-time
  pace (caller cost per call, oldest unflushed message), and what a SIGKILL loses;
- accuracy: located horizontal error and 95 % ellipse coverage (the truth inside the
  reported ellipse) over seeded missions, closed and open loop (>= 20 each in full mode).

`--quick` runs a few missions (seconds to a minute); the full run takes minutes on two
processes. Tables are printed and written to bench_results/mission.md and .json.
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from tools import options
from tools.benchio import format_table, publish

MODES = ("closed_loop", "open_loop")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="a few missions only")
    parser.add_argument("--json", action="store_true", help="print the JSON payload")
    parser.add_argument("--out", metavar="DIR", type=options.out_dir,
                        help="directory for mission.md/.json")
    parser.add_argument("--seeds", type=options.count(min=1, max=10_000), default=None,
                        help="missions per mode for accuracy (default 20, quick 3)")
    parser.add_argument("--workers", type=options.count(min=1, max=64), default=2,
                        help="processes (default 2)")


def one_mission(seed: int, mode: str, run_dir: str | None, log: bool = True
                ) -> dict[str, Any]:
    """Run one simulated mission; return its figures (runs in a worker process)."""
    from robot.mission import MemorySink, Mission
    from robot.mission_report import build_result, write_report
    from robot.mission_sim import build_sim
    from tools.run import load_settings, open_log

    settings = load_settings(overrides=[f"sim.seed={seed}", f"mission.mode={mode}"])
    rig = build_sim(settings)
    t0 = time.perf_counter()
    sink: Any = MemorySink()
    log_handle = None
    if log and run_dir is not None:
        log_handle, sink = open_log(Path(run_dir), settings, rig.robot.now_s, block=True)
    outcome = Mission(settings, rig.robot, rig.camera, rig.pacer, sink=sink,
                      truth=rig.truth_pose_utm, truth_target=rig.target_utm).run()
    t_mission = time.perf_counter() - t0
    stats = log_handle.close() if log_handle is not None else None
    t_log = time.perf_counter() - t0
    if run_dir is not None:
        result = write_report(Path(run_dir), outcome, rig.target_utm, plot=True, annotate=True)
    else:
        result = build_result(outcome, Path("-"), rig.target_utm)
    t_total = time.perf_counter() - t0
    counts: dict[str, int] = {}
    if isinstance(sink, MemorySink):
        for topic, _, _ in sink.events:
            counts[topic] = counts.get(topic, 0) + 1
    out = {"seed": seed, "mode": mode, "status": outcome.status, "reason": outcome.reason,
           "views": result["views"], "error_m": result.get("error_m", math.nan),
           "semi_major_m": result.get("ellipse_95", {}).get("semi_major_m", math.nan),
           "inside_95": result.get("inside_ellipse_95"),
           "sim_s": outcome.duration_s, "wall_mission_s": t_mission,
           "wall_with_log_s": t_log, "wall_total_s": t_total, "captures": outcome.core.captures,
           "run_dir": run_dir, "counts": counts}
    if stats is not None:
        out["log"] = {"messages": stats.messages, "dropped": stats.dropped,
                      "bytes": stats.bytes_written, "max_queue_depth": stats.max_queue_depth}
    return out


def _replay(run_dir: str, repeats: int = 3) -> dict[str, Any]:
    """Replay a run `repeats` times in this process (replay alone: no process start-up, the
    log read and decoded each time); the median replay's figures. Wall time on a shared
    machine is inflated by other processes' load: CPU time is reported beside it."""
    from robot.replay import replay_run

    rows = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        c0 = time.process_time()
        r = replay_run(run_dir)
        wall = time.perf_counter() - t0
        rows.append((wall, time.process_time() - c0, r))
    wall, cpu, r = sorted(rows, key=lambda row: row[0])[len(rows) // 2]
    return {"run": run_dir, "matches": r.matches, "max_difference": r.max_difference,
            "sim_s": r.sim_duration_s, "wall_s": wall, "speed_x": r.sim_duration_s / wall,
            "cpu_s": cpu, "speed_x_cpu": r.sim_duration_s / cpu if cpu > 0 else math.inf,
            "events": r.events, **{f"{k}_s": v for k, v in r.parts_s.items()}}


def _log_rates(run_dir: str, sim_s: float) -> list[dict[str, Any]]:
    from robot import runlog

    contents = runlog.read_run(run_dir)
    counts: dict[str, int] = {}
    for record in contents.records:
        counts[record.kind] = counts.get(record.kind, 0) + 1
    from config.compose import load_sim_config

    sim = load_sim_config()
    sensor_hz = {"encoders": sim.encoders.rate_hz, "compass": sim.compass.rate_hz,
                 "gps": sim.gps.rate_hz, "tick": 50.0, "command": 50.0}
    rows = []
    for kind, n in sorted(counts.items()):
        rows.append({"kind": kind, "messages": n, "per_s_of_run": n / sim_s if sim_s else 0.0,
                     "sensor_hz": sensor_hz.get(kind, math.nan)})
    return rows


def _accuracy_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for mode in MODES:
        rs = [r for r in results if r["mode"] == mode]
        located = [r for r in rs if math.isfinite(r["error_m"])]
        errors = sorted(r["error_m"] for r in located)
        judged = [r for r in located if r["inside_95"] is not None]
        rows.append({
            "mode": mode, "missions": len(rs),
            "ok": sum(r["status"] == "ok" for r in rs), "located": len(located),
            "median_error_m": statistics.median(errors) if errors else math.nan,
            "p95_error_m": errors[min(len(errors) - 1, int(math.ceil(0.95 * len(errors))) - 1)]
            if errors else math.nan,
            "max_error_m": errors[-1] if errors else math.nan,
            "coverage_95": (sum(bool(r["inside_95"]) for r in judged) / len(judged))
            if judged else math.nan,
            "median_semi_major_m": statistics.median(r["semi_major_m"] for r in located)
            if located else math.nan,
            "mean_views": statistics.fmean(r["views"] for r in rs) if rs else math.nan,
            "median_sim_s": statistics.median(r["sim_s"] for r in rs) if rs else math.nan,
        })
    return rows


def _log_capacity(tmp: str, quick: bool) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """What the run log sustains beyond one mission's traffic (robot.runlog's measurements):
    its writer flat out and at real-time pace on the sensors' rates (50 Hz encoders,
    compass and control, 2 Hz GPS, 1 Hz 640x480 PNG frames), and what SIGKILLs of a
    process logging in real time lose."""
    from robot import runlog

    keys = ("sim_seconds", "messages", "dropped", "required_msgs_per_s", "written_msgs_per_s",
            "multiple_of_real_time", "mb_per_s", "caller_us_median", "caller_us_p99",
            "caller_us_max", "flushes", "max_unflushed_age_s")
    capacity = []
    for label, sim_s, real_time in (("flat out", 10.0 if quick else 30.0, False),
                                    ("real time", 3.0 if quick else 10.0, True)):
        m = runlog.measure_write_rate(Path(tmp) / f"capacity-{label.replace(' ', '-')}",
                                      sim_seconds=sim_s, real_time=real_time)
        capacity.append({"pace": label, **{k: m[k] for k in keys}})
    kills = []
    for i, after_s in enumerate((2.3,) if quick else (2.1, 2.3, 2.45)):
        m = runlog.measure_kill_loss(Path(tmp) / f"kill-{i}", run_for_s=after_s)
        kills.append({"kill_after_s": after_s, "samples_logged": m["samples_logged"],
                      "samples_read": m["samples_read"], "lost_s": m["lost_s"],
                      "contiguous": m["counts_contiguous"], "truncated": m["truncated"]})
    return capacity, kills


def run(args: argparse.Namespace) -> int:
    seeds = args.seeds if args.seeds is not None else (3 if args.quick else 20)
    timing_seeds = (100,) if args.quick else (100, 101, 102)
    with tempfile.TemporaryDirectory(prefix="avloc-bench-mission-") as tmp:
        # 1. wall time of whole missions, one at a time (nothing else running in parallel)
        timing = [one_mission(s, "closed_loop", str(Path(tmp) / f"timing-{s}"))
                  for s in timing_seeds]
        # 2. replay speed of those runs (from their logs)
        replays = [_replay(t["run_dir"]) for t in timing]
        rates = _log_rates(timing[0]["run_dir"], timing[0]["sim_s"])
        capacity, kills = _log_capacity(tmp, args.quick)
        # 3. accuracy over seeded missions, closed and open loop (in parallel, no log)
        jobs = [(s, mode, None, False) for mode in MODES for s in range(seeds)]
        with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
            results = list(pool.map(one_mission, *zip(*jobs, strict=True)))
    timing_rows = [{"seed": t["seed"], "status": t["status"], "views": t["views"],
                    "sim_s": t["sim_s"], "wall_mission_s": t["wall_mission_s"],
                    "wall_with_log_s": t["wall_with_log_s"],
                    "wall_total_s": t["wall_total_s"],
                    "x_real_time": t["sim_s"] / t["wall_mission_s"],
                    "log_messages": t.get("log", {}).get("messages", 0),
                    "log_dropped": t.get("log", {}).get("dropped", 0),
                    "log_bytes": t.get("log", {}).get("bytes", 0)} for t in timing]
    replay_rows = [{k: r[k] for k in ("matches", "max_difference", "events", "sim_s", "wall_s",
                                      "speed_x", "cpu_s", "speed_x_cpu", "read_s", "nav_s",
                                      "detect_s", "locate_s")} for r in replays]
    accuracy = _accuracy_rows(results)
    summary = {
        "median_mission_wall_s": statistics.median(t["wall_total_s"] for t in timing),
        "median_replay_speed_x": statistics.median(r["speed_x"] for r in replays),
        "median_replay_speed_x_cpu": statistics.median(r["speed_x_cpu"] for r in replays),
        "replays_reproduced": sum(r["matches"] for r in replays),
    }
    text = "".join([
        format_table([summary], title="mission: summary"),
        "\n", format_table(timing_rows, title="whole missions (closed loop, log written)"),
        "\n", format_table(replay_rows, title="replay of those runs from their logs"),
        "\n", format_table(rates, title="log: messages per second of run vs sensor rates"),
        "\n", format_table(capacity, title="log write capacity (robot.runlog.measure_write_rate)"),
        "\n", format_table(kills, title="log after SIGKILL (robot.runlog.measure_kill_loss)"),
        "\n", format_table(accuracy, title=f"accuracy over {seeds} seeded missions per mode"),
    ])
    payload = {"summary": summary, "timing": timing_rows, "replay": replay_rows,
               "log_rates": rates, "log_capacity": capacity, "log_kill": kills,
               "accuracy": accuracy,
               "missions": [{k: v for k, v in r.items() if k != "counts"} for r in results]}
    publish("mission", text, payload, args.out, args.json)
    return 0
