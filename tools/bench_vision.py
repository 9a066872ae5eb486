"""`avloc bench vision`: detection rate, false positives, accuracy and speed of both
detectors on rendered images, side by side with the thesis's Table 4.1.

Scenes (vision.render, seeded): a camera 1.5 m up looking level; the thesis's target (1 m
black disc, two 0.1 m white lines) standing 20, 30, 50, 80 and 100 m away, at a random
place across the field of view, its centre 0.5-1.0 m up, its pattern turned at random,
seen straight on or turned 30 or 60 degrees (either way); on a procedural field and sky.
Cameras: the thesis's 5.4 mm lens on a 640 x 480 sensor of 5.6 um pixels (f = 964 px),
and the same lens and field of view at 1280 x 960. Conditions: noise "low" (2 DN, blur
0.5 px) or "high" (4 DN + shot noise, blur 0.8 px, exposure 0.7-1.3x, JPEG quality 80),
clutter "none" or "clutter" (2 plain black discs of 20-80 px without the cross, 3 dark
blobs, 2 pairs of crossing lines, half of them on dark squares, 2 bright circles).

A detection counts when the best candidate's centre is within max(2 px, D/4) of the
truth. False positives: any detection on target-free images of the same condition.
Centre error: RMS over the counted detections, px; diameter error: RMS, % of the true
apparent diameter (major axis). Time: median CPU time per frame of `detect` alone, with
OpenCV on one thread (cv2.setNumThreads(1)), so one core.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from config.compose import load_detect_config
from tools.benchio import format_table, publish
from vision.camera import CameraModel
from vision.detect import DETECTORS, DetectConfig, detect
from vision.pose import CameraPose
from vision.render import (
    SceneOptions,
    TargetPlacement,
    facing_target,
    make_background,
    render_scene,
)
from vision.target import TargetSpec

FOCAL_MM = 5.4
RESOLUTIONS: dict[str, tuple[int, int, float]] = {  # name: width, height, pixel pitch um
    "640x480": (640, 480, 5.6),
    "1280x960": (1280, 960, 2.8),
}
DISTANCES_M = (20.0, 30.0, 50.0, 80.0, 100.0)
OBLIQUITIES_DEG = (0.0, 30.0, 60.0)
NOISE: dict[str, dict[str, Any]] = {
    "low": {"noise_sigma_dn": 2.0, "blur_sigma_px": 0.5},
    "high": {"noise_sigma_dn": 4.0, "shot_noise": 0.2, "blur_sigma_px": 0.8,
             "jpeg_quality": 80},
}
CLUTTER: dict[str, dict[str, Any]] = {
    "none": {},
    "clutter": {"plain_discs": 2, "dark_blobs": 3, "crossing_lines": 2, "bright_circles": 2},
}
THESIS_TABLE_4_1 = {20.0: ("No", "Yes"), 30.0: ("No", "Yes"), 50.0: ("No", "Yes"),
                    80.0: ("No", "Yes"), 100.0: ("No", "Yes")}
CAMERA_HEIGHT_M = 1.5
N_BACKGROUNDS = 6


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the JSON rows instead")
    parser.add_argument("--quick", action="store_true", help="a tiny run (seconds)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="where to write bench_vision.md/.json (default bench_results/)")
    parser.add_argument("--frames", type=int, default=None,
                        help="target frames per cell (default 16 at 640x480, 8 at 1280x960)")
    parser.add_argument("--negatives", type=int, default=None,
                        help="target-free frames per condition (default 60)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", metavar="YAML", default=None,
                        help="detector settings (default: config/detect.yaml)")


@dataclass(frozen=True)
class Plan:
    resolutions: tuple[str, ...]
    distances_m: tuple[float, ...]
    obliquities_deg: tuple[float, ...]
    conditions: tuple[tuple[str, str], ...]
    frames: dict[str, int]
    negatives: int


def make_plan(quick: bool, frames: int | None, negatives: int | None) -> Plan:
    if quick:
        return Plan(("640x480",), (20.0, 100.0), (0.0, 60.0),
                    (("low", "none"), ("high", "clutter")), {"640x480": frames or 2},
                    negatives or 3)
    conditions = tuple((n, c) for n in NOISE for c in CLUTTER)
    per_res = {"640x480": frames or 16, "1280x960": frames or 8}
    return Plan(tuple(RESOLUTIONS), DISTANCES_M, OBLIQUITIES_DEG, conditions, per_res,
                negatives or 60)


def camera_for(resolution: str) -> CameraModel:
    w, h, pitch_um = RESOLUTIONS[resolution]
    return CameraModel.from_focal_mm(FOCAL_MM, pitch_um, w, h)


def _scene(camera: CameraModel, distance_m: float, obliquity_deg: float,
           rng: np.random.Generator, spec: TargetSpec) -> tuple[CameraPose, TargetPlacement]:
    half_fov = (camera.width / 2 - 0.15 * camera.width) / camera.fx  # keep off the edges
    lateral = float(rng.uniform(-half_fov, half_fov)) * distance_m
    sign = 1.0 if rng.random() < 0.5 else -1.0
    return facing_target(distance_m, sign * obliquity_deg, camera_height_m=CAMERA_HEIGHT_M,
                         center_up_m=float(rng.uniform(0.5, 1.0)), lateral_m=lateral,
                         roll_deg=float(rng.uniform(0.0, 90.0)), spec=spec)


def _options(noise: str, clutter: str, background: np.ndarray,
             rng: np.random.Generator) -> SceneOptions:
    extra: dict[str, Any] = dict(NOISE[noise])
    if noise == "high":
        extra["exposure"] = float(rng.uniform(0.7, 1.3))
    return SceneOptions(background_radiance=background, **extra, **CLUTTER[clutter])


def _backgrounds(camera: CameraModel, pose: CameraPose, rng: np.random.Generator
                 ) -> list[np.ndarray]:
    """A few procedural backgrounds (and their mirror images) reused across frames: the
    costly part of rendering; the target, clutter and noise stay per frame."""
    out = []
    for _ in range(N_BACKGROUNDS):
        bg = make_background(camera, pose, SceneOptions(), rng)
        out += [bg, np.ascontiguousarray(bg[:, ::-1])]
    return out


class _Cell:
    def __init__(self) -> None:
        self.hits = 0
        self.frames = 0
        self.center_err: list[float] = []
        self.diam_err: list[float] = []
        self.ms: list[float] = []
        self.diameter_true: list[float] = []

    def row(self) -> dict[str, Any]:
        ce = np.asarray(self.center_err)
        de = np.asarray(self.diam_err)
        return {"frames": self.frames,
                "detection_rate": self.hits / self.frames if self.frames else math.nan,
                "center_rms_px": float(np.sqrt(np.mean(ce ** 2))) if len(ce) else math.nan,
                "center_max_px": float(np.max(ce)) if len(ce) else math.nan,
                "diameter_error_pct": float(np.sqrt(np.mean(de ** 2))) if len(de) else math.nan,
                "diameter_bias_pct": float(np.mean(de)) if len(de) else math.nan,
                "ms_per_frame": float(np.median(self.ms)) if self.ms else math.nan,
                "apparent_diameter_px": float(np.mean(self.diameter_true))
                if self.diameter_true else math.nan}


def _timed_detect(image: np.ndarray, detector: str, config: DetectConfig) -> tuple[Any, float]:
    """The result and the CPU time it took, ms (one thread: robust to other processes on a
    shared machine, unlike wall-clock time)."""
    t0 = time.process_time()
    result = detect(image, detector, config)
    return result, (time.process_time() - t0) * 1e3


def run_bench(plan: Plan, config: DetectConfig, seed: int = 0,
              detectors: Iterable[str] = DETECTORS) -> list[dict[str, Any]]:
    """All rows: one per detector x resolution x distance x obliquity x noise x clutter."""
    detectors = tuple(detectors)
    spec = TargetSpec()
    rows: list[dict[str, Any]] = []
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        for res in plan.resolutions:
            camera = camera_for(res)
            rng = np.random.default_rng([seed, list(RESOLUTIONS).index(res)])
            pose0, _ = facing_target(50.0, camera_height_m=CAMERA_HEIGHT_M)
            backgrounds = _backgrounds(camera, pose0, rng)
            fp: dict[tuple[str, str, str], list[int]] = {}
            fp_ms: dict[tuple[str, str, str], list[float]] = {}
            for noise, clutter in plan.conditions:
                for _ in range(plan.negatives):
                    bg = backgrounds[int(rng.integers(len(backgrounds)))]
                    frame = render_scene(camera, pose0, None, _options(noise, clutter, bg, rng),
                                         rng)
                    for det in detectors:
                        result, ms = _timed_detect(frame.image, det, config)
                        fp.setdefault((det, noise, clutter), []).append(int(result.found))
                        fp_ms.setdefault((det, noise, clutter), []).append(ms)
            for dist in plan.distances_m:
                for obl in plan.obliquities_deg:
                    for noise, clutter in plan.conditions:
                        cells = {d: _Cell() for d in detectors}
                        for _ in range(plan.frames[res]):
                            pose, placement = _scene(camera, dist, obl, rng, spec)
                            bg = backgrounds[int(rng.integers(len(backgrounds)))]
                            frame = render_scene(camera, pose, placement,
                                                 _options(noise, clutter, bg, rng), rng)
                            truth = frame.truth
                            assert truth is not None
                            for det in detectors:
                                result, ms = _timed_detect(frame.image, det, config)
                                cell = cells[det]
                                cell.frames += 1
                                cell.ms.append(ms)
                                cell.diameter_true.append(truth.diameter_px)
                                best = result.best
                                if best is None:
                                    continue
                                err = float(np.hypot(*(best.center_px - truth.center_px)))
                                if err <= max(2.0, 0.25 * truth.diameter_px):
                                    cell.hits += 1
                                    cell.center_err.append(err)
                                    cell.diam_err.append(
                                        100.0 * (best.diameter_px / truth.diameter_px - 1.0))
                        for det in detectors:
                            negatives = fp[(det, noise, clutter)]
                            rows.append({"detector": det, "resolution": res,
                                         "distance_m": dist, "obliquity_deg": obl,
                                         "noise": noise, "clutter": clutter,
                                         **cells[det].row(),
                                         "false_positive_rate": float(np.mean(negatives)),
                                         "negatives": len(negatives),
                                         "ms_per_empty_frame":
                                         float(np.median(fp_ms[(det, noise, clutter)]))})
    finally:
        cv2.setNumThreads(threads)
    return rows


def _pooled(rows: list[dict[str, Any]], keys: tuple[str, ...]) -> list[dict[str, Any]]:
    """Rows pooled over the other conditions (frame-weighted rates, pooled RMS)."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for key, rs in groups.items():
        n = sum(r["frames"] for r in rs)
        hits = sum(r["frames"] * r["detection_rate"] for r in rs)

        def pooled_rms(name: str, rs: list[dict[str, Any]] = rs) -> float:
            num = sum(r["frames"] * r["detection_rate"] * r[name] ** 2 for r in rs
                      if not math.isnan(r[name]))
            den = sum(r["frames"] * r["detection_rate"] for r in rs if not math.isnan(r[name]))
            return math.sqrt(num / den) if den else math.nan

        neg = sum(r["negatives"] for r in rs)
        out.append({**dict(zip(keys, key, strict=True)), "frames": n,
                    "detected": f"{round(hits)}/{n}", "detection_rate": hits / n,
                    "center_rms_px": pooled_rms("center_rms_px"),
                    "diameter_error_pct": pooled_rms("diameter_error_pct"),
                    "false_positive_rate": sum(r["false_positive_rate"] * r["negatives"]
                                               for r in rs) / neg if neg else math.nan,
                    "ms_per_frame": float(np.median([r["ms_per_frame"] for r in rs]))})
    return out


def thesis_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Table 4.1 beside ours: straight on, 640 x 480, pooled over noise and clutter."""
    out = []
    pooled = _pooled([r for r in rows if r["resolution"] == "640x480"
                      and r["obliquity_deg"] == 0.0], ("detector", "distance_m"))
    by = {(r["detector"], r["distance_m"]): r for r in pooled}
    for dist, (th_hough, th_pattern) in THESIS_TABLE_4_1.items():
        if ("pattern", dist) not in by and ("hough", dist) not in by:
            continue
        row: dict[str, Any] = {"distance_m": dist, "thesis_hough": th_hough,
                               "thesis_pattern": th_pattern}
        for det in DETECTORS:
            r = by.get((det, dist))
            row[f"avloc_{det}"] = r["detected"] if r else "-"
        out.append(row)
    timing: dict[str, Any] = {"distance_m": "time/frame", "thesis_hough": "> 1 s",
                              "thesis_pattern": "~50 ms"}
    for det in DETECTORS:
        ms = [r["ms_per_frame"] for r in rows if r["detector"] == det
              and r["resolution"] == "640x480"]
        timing[f"avloc_{det}"] = f"{np.median(ms):.1f} ms" if ms else "-"
    out.append(timing)
    return out


def report(rows: list[dict[str, Any]], plan: Plan) -> str:
    parts = [format_table(thesis_rows(rows), title="Thesis Table 4.1 (straight on, 640x480) "
                          "vs avloc (detected/frames, pooled over noise and clutter)")]
    summary = _pooled(rows, ("detector", "resolution", "distance_m", "obliquity_deg"))
    parts.append(format_table(summary, ["detector", "resolution", "distance_m", "obliquity_deg",
                                        "detected", "detection_rate", "center_rms_px",
                                        "diameter_error_pct", "ms_per_frame"],
                              title="By distance and obliquity (pooled over noise and clutter)"))
    fp_rows = _pooled(rows, ("detector", "resolution", "noise", "clutter"))
    parts.append(format_table(fp_rows, ["detector", "resolution", "noise", "clutter",
                                        "false_positive_rate", "detection_rate",
                                        "ms_per_frame"],
                              title=f"False positives on {plan.negatives} target-free frames "
                                    "per condition"))
    parts.append(format_table(rows, ["detector", "resolution", "distance_m", "obliquity_deg",
                                     "noise", "clutter", "frames", "detection_rate",
                                     "false_positive_rate", "center_rms_px",
                                     "diameter_error_pct", "diameter_bias_pct",
                                     "ms_per_frame"], title="All cells"))
    return "\n".join(parts)


def run(args: argparse.Namespace) -> int:
    config = load_detect_config(args.config)
    plan = make_plan(args.quick, args.frames, args.negatives)
    t0 = time.perf_counter()
    rows = run_bench(plan, config, seed=args.seed)
    elapsed = time.perf_counter() - t0
    text = report(rows, plan) + f"\nRun time {elapsed:.0f} s (`avloc bench vision" \
        + (" --quick" if args.quick else "") + "`).\n"
    publish("bench_vision", text, rows, args.out, args.json)
    return 0
