"""`avloc bench locate`: how long `locate` takes, per problem and in a batch of 1,000.

Scenarios (synthetic, seeded; each problem gets its own sensor noise):
- two_view_linear: 2 views, 8 m apart, target ~22 m away, thesis noise (GPS 0.5 m,
  compass 0.25 deg, pixel 0.5): the `auto` method keeps the first-order covariance;
- three_view_linear: the same plus a third view;
- small_angle_fallback: 2 views 2 m apart, target 20 m away, compass 1 deg: `auto`
  finds the problem too nonlinear and falls back to Monte Carlo (2000 samples, each
  through the refined triangulation, the estimator that is reported);
- unequal_ranges_linear: 3 views at 40, 8.5 and 36 m from the target (one 4.7x further
  than another), thesis noise: `auto` keeps the first-order covariance.

Single: each problem timed on its own (validation + locate + JSON encoding), median and
p90. Batch: the whole list through the same code path as `avloc locate` on a JSON list
(total and per problem).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from config.compose import load_sensors
from config.errors import AvlocError
from tools import options
from tools.benchio import DEFAULT_DIR, format_table, publish
from tools.locate import with_default_sigma
from vision.camera import CameraModel
from vision.locate import SigmaSpec, locate_data, synthetic_problem
from vision.pose import CameraMount

_CAMERA = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480)
_MOUNT = CameraMount(up_m=1.5)

SCENARIOS: dict[str, dict[str, Any]] = {
    "two_view_linear": {"target": (6.0, 21.0, 0.3),
                        "views": ((0.0, 0.0, 15.0), (8.0, 0.0, -5.0)),
                        "sigma": SigmaSpec()},
    "three_view_linear": {"target": (6.0, 21.0, 0.3),
                          "views": ((0.0, 0.0, 15.0), (8.0, 0.0, -5.0), (4.0, -4.0, 5.0)),
                          "sigma": SigmaSpec()},
    "small_angle_fallback": {"target": (0.0, 20.0, 0.0),
                             "views": ((-1.0, 0.0, 2.8624), (1.0, 0.0, -2.8624)),
                             "sigma": SigmaSpec(position_m=0.0, heading_deg=1.0, pixel=0.5)},
    # headings: the bearing to the target (0, 40) plus 3 deg
    "unequal_ranges_linear": {"target": (0.0, 40.0, 0.3),
                              "views": ((0.0, 0.0, 3.0), (6.0, 34.0, -42.0),
                                        (-10.0, 5.0, 18.9455)),
                              "sigma": SigmaSpec()},
}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the JSON payload instead")
    parser.add_argument("--quick", action="store_true", help="a tiny run (seconds)")
    parser.add_argument("--out", metavar="DIR", type=options.out_dir,
                        default=str(DEFAULT_DIR),
                        help="where to write bench_locate.md/.json (default bench_results/)")
    parser.add_argument("--seed", type=options.seed, default=0)


def make_problems(name: str, count: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    spec = SCENARIOS[name]
    return [synthetic_problem(_CAMERA, spec["target"], spec["views"], mount=_MOUNT,
                              sigma=spec["sigma"], rng=rng) for _ in range(count)]


def _solve(problem: dict[str, Any], defaults: dict[str, Any]) -> tuple[str, str]:
    try:
        result = locate_data(with_default_sigma(problem, defaults))
    except AvlocError as err:
        return json.dumps({"error": str(err)}), "error"
    return json.dumps(result.to_dict(), allow_nan=False), result.covariance_method


def bench(quick: bool = False, seed: int = 0) -> list[dict[str, Any]]:
    n_single = 20 if quick else 300
    n_batch = 20 if quick else 1000
    defaults = load_sensors().locate_sigma()
    rows = []
    for name in SCENARIOS:
        rng = np.random.default_rng(seed)
        singles = make_problems(name, n_single, rng)
        _solve(singles[0], defaults)                     # warm-up (imports, caches)
        times_ms = []
        methods: dict[str, int] = {}
        for problem in singles:
            t0 = time.perf_counter()
            _, method = _solve(problem, defaults)
            times_ms.append(1e3 * (time.perf_counter() - t0))
            methods[method] = methods.get(method, 0) + 1
        batch = make_problems(name, n_batch, rng)
        t0 = time.perf_counter()
        outputs = [_solve(p, defaults)[0] for p in batch]
        encoded = "[" + ",".join(outputs) + "]"
        total_s = time.perf_counter() - t0
        rows.append({
            "scenario": name,
            "methods": ", ".join(f"{k} {v}" for k, v in sorted(methods.items())),
            "single_n": n_single,
            "single_median_ms": float(np.median(times_ms)),
            "single_p90_ms": float(np.percentile(times_ms, 90)),
            "batch_n": n_batch,
            "batch_total_s": total_s,
            "batch_per_problem_ms": 1e3 * total_s / n_batch,
            "batch_json_kb": len(encoded) / 1024.0,
        })
    return rows


def run(args: argparse.Namespace) -> int:
    rows = bench(quick=args.quick, seed=args.seed)
    title = "avloc locate timing" + (" (quick)" if args.quick else "")
    text = format_table(rows, title=title)
    payload = {"bench": "locate", "quick": bool(args.quick), "seed": args.seed, "rows": rows}
    publish("bench_locate", text, payload, args.out, args.json)
    return 0
