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
apparent diameter (major axis); each rate with its 95 % Wilson interval. Time: CPU time per
frame of `detect` alone, with OpenCV and OpenBLAS on one thread (cv2.setNumThreads(1),
threadpoolctl), so one core: the median (`ms_per_frame`) and the 95th percentile.

Beside the two detectors, on the same frames in the same run: OpenCV's ArUco marker
detector (cv2.aruco.ArucoDetector, 4x4 dictionary; the tool a user would pick instead of a
custom target), timed only ("detector": "aruco" rows, one per resolution); the pattern
detector's tracking mode (vision.detect.track, "pattern_tracking" rows) on sequences of a
robot driving towards the target while its camera sways, each frame predicted from the
last two detections, compared with a full search of the same frame; and real backgrounds
("clutter": "real" rows): target-free frames cut from real photographs (scikit-image's
bundled textures and photos, ../shared/realdata/images) and targets composited onto them.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from config.compose import load_detect_config
from tools import options
from tools.benchio import DEFAULT_DIR, format_table, publish
from vision.camera import CameraModel
from vision.detect import DETECTORS, DetectConfig, Detection, detect, track, warm_up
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
# in scope: every distance straight on and at 30 degrees, to 50 m at 60 degrees
IN_SCOPE_MAX_M = {0.0: 100.0, 30.0: 100.0, 60.0: 50.0}
REAL_CONDITION = ("low", "real")  # (noise, clutter) of the real-background rows
REAL_DISTANCES_M = (20.0, 50.0, 80.0)
# scikit-image's bundled images (no download): ground, wall, sky and everyday photos
SKIMAGE_IMAGES = ("grass", "gravel", "brick", "camera", "rocket", "astronaut", "coffee",
                  "chelsea", "moon", "page", "text", "coins", "clock", "hubble_deep_field")
REALDATA_IMAGES = Path(__file__).resolve().parents[1] / ".." / "shared" / "realdata" / "images"
TRACK_DISTANCES_M = (20.0, 50.0, 80.0)
TRACK_CONDITIONS = (("low", "none"), ("high", "clutter"))
ROW_KEYS = ("detector", "resolution", "distance_m", "obliquity_deg", "noise", "clutter",
            "frames", "detection_rate", "detection_ci95", "center_rms_px", "center_max_px",
            "diameter_error_pct", "diameter_bias_pct", "diameter_z_rms",
            "diameter_coverage95", "ms_per_frame", "ms_p95", "apparent_diameter_px",
            "false_positive_rate", "false_positive_ci95", "negatives", "ms_per_empty_frame")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the JSON rows instead")
    parser.add_argument("--quick", action="store_true", help="a tiny run (seconds)")
    parser.add_argument("--out", metavar="DIR", type=options.out_dir,
                        default=str(DEFAULT_DIR),
                        help="where to write bench_vision.md/.json (default bench_results/)")
    parser.add_argument("--frames", type=options.count(min=1, max=100_000), default=None,
                        help="target frames per cell (default 64 at 640x480, 16 at 1280x960)")
    parser.add_argument("--negatives", type=options.count(min=0, max=100_000), default=None,
                        help="target-free frames per condition (default 200 at 640x480, "
                        "50 at 1280x960)")
    parser.add_argument("--seed", type=options.seed, default=0)
    parser.add_argument("--config", metavar="YAML", default=None,
                        help="detector settings (default: config/detect.yaml)")
    parser.add_argument("--resolution", choices=tuple(RESOLUTIONS), action="append",
                        default=None,
                        help="run only this resolution (repeatable; default: all). Each "
                        "resolution has its own seeded stream, so two processes with one "
                        "each give the same rows as one run with both")
    parser.add_argument("--annotate", metavar="DIR", default=None,
                        help="write the pattern detector's misses and false positives as "
                        "images (truth green, detection red) into DIR")


@dataclass(frozen=True)
class Plan:
    resolutions: tuple[str, ...]
    distances_m: tuple[float, ...]
    obliquities_deg: tuple[float, ...]
    conditions: tuple[tuple[str, str], ...]
    frames: dict[str, int]
    negatives: dict[str, int]
    real_frames: int = 0        # per real-background cell (0: no real rows)
    track_frames: int = 0       # per tracking sequence (0: no tracking rows)
    track_sequences: int = 0    # per distance and condition
    hough_frames: int | None = None  # per cell, the first this many (None: all); Hough is
    # the thesis's comparison, not a target: it need not take the pattern cells' frames


def make_plan(quick: bool, frames: int | None, negatives: int | None,
              resolutions: tuple[str, ...] | None = None) -> Plan:
    if quick:
        return Plan(("640x480",), (20.0, 100.0), (0.0, 60.0),
                    (("low", "none"), ("high", "clutter")), {"640x480": frames or 2},
                    {"640x480": negatives or 3}, real_frames=2, track_frames=6,
                    track_sequences=1)
    conditions = tuple((n, c) for n in NOISE for c in CLUTTER)
    per_res = {"640x480": frames or 64, "1280x960": frames or 16}
    neg = {"640x480": negatives or 200, "1280x960": negatives or 50}
    chosen = tuple(r for r in RESOLUTIONS if resolutions is None or r in resolutions)
    return Plan(chosen, DISTANCES_M, OBLIQUITIES_DEG, conditions, per_res, neg,
                real_frames=32, track_frames=24, track_sequences=2,
                hough_frames=None if frames else 16)


def camera_for(resolution: str) -> CameraModel:
    w, h, pitch_um = RESOLUTIONS[resolution]
    return CameraModel.from_focal_mm(FOCAL_MM, pitch_um, w, h)


def wilson(k: int, n: int, z: float = 1.96) -> list[float] | None:
    """The 95 % Wilson score interval of a rate k/n, [lo, hi]; None when n = 0."""
    if n <= 0:
        return None
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [max(0.0, mid - half), min(1.0, mid + half)]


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
    return SceneOptions(background_radiance=background, **extra, **CLUTTER.get(clutter, {}))


def _backgrounds(camera: CameraModel, pose: CameraPose, rng: np.random.Generator
                 ) -> list[np.ndarray]:
    """A few procedural backgrounds (and their mirror images) reused across frames: the
    costly part of rendering; the target, clutter and noise stay per frame."""
    out = []
    for _ in range(N_BACKGROUNDS):
        bg = make_background(camera, pose, SceneOptions(), rng)
        out += [bg, np.ascontiguousarray(bg[:, ::-1])]
    return out


def real_images() -> tuple[list[tuple[str, np.ndarray]], str]:
    """Real grey-level photographs (name, uint8 image) and a note of what is missing:
    scikit-image's bundled ones (a dev/bench dependency) and ../shared/realdata/images."""
    out: list[tuple[str, np.ndarray]] = []
    notes = []
    try:
        import skimage.data
    except ImportError:
        notes.append("scikit-image not installed: no skimage.data images")
    else:
        for name in SKIMAGE_IMAGES:
            try:
                img = np.asarray(getattr(skimage.data, name)())
            except Exception as err:  # noqa: BLE001 (a missing bundled file: skip it)
                notes.append(f"skimage.data.{name}: {type(err).__name__}")
                continue
            if img.ndim == 3:
                img = cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2GRAY)
            if img.dtype != np.uint8:
                img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
            out.append((f"skimage:{name}", img))
    if REALDATA_IMAGES.is_dir():
        for path in sorted(REALDATA_IMAGES.glob("*/*.*")):
            if path.suffix.lower() in (".png", ".jpg"):
                img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
                if img is not None:
                    out.append((f"realdata:{path.parent.name}/{path.name}", img))
    else:
        notes.append("../shared/realdata/images absent")
    return out, "; ".join(notes)


def _real_background(images: list[tuple[str, np.ndarray]], camera: CameraModel,
                     rng: np.random.Generator) -> tuple[str, np.ndarray]:
    """A random crop of a real photograph (random scale 1-2x, maybe mirrored) at the
    camera's size, as radiance (linear light, the photo's gamma taken as 2.2)."""
    name, img = images[int(rng.integers(len(images)))]
    w, h = camera.width, camera.height
    k = max(w / img.shape[1], h / img.shape[0]) * float(rng.uniform(1.0, 2.0))
    big = cv2.resize(img, (max(w, int(math.ceil(img.shape[1] * k))),
                           max(h, int(math.ceil(img.shape[0] * k)))),
                     interpolation=cv2.INTER_AREA if k < 1 else cv2.INTER_LINEAR)
    x0 = int(rng.integers(big.shape[1] - w + 1))
    y0 = int(rng.integers(big.shape[0] - h + 1))
    crop = big[y0:y0 + h, x0:x0 + w]
    if rng.random() < 0.5:
        crop = crop[:, ::-1]
    radiance = (np.ascontiguousarray(crop).astype(np.float32) / 255.0) ** 2.2
    return name, np.clip(radiance, 0.02, 1.0)


class _Cell:
    def __init__(self) -> None:
        self.hits = 0
        self.frames = 0
        self.center_err: list[float] = []
        self.diam_err: list[float] = []
        self.diam_z: list[float] = []
        self.ms: list[float] = []
        self.diameter_true: list[float] = []

    def add(self, best: Detection | None, truth: Any, ms: float) -> bool:
        """Count one frame; whether it was a hit."""
        self.frames += 1
        self.ms.append(ms)
        self.diameter_true.append(truth.diameter_px)
        if best is None:
            return False
        err = float(np.hypot(*(best.center_px - truth.center_px)))
        if err > max(2.0, 0.25 * truth.diameter_px):
            return False
        self.hits += 1
        self.center_err.append(err)
        self.diam_err.append(100.0 * (best.diameter_px / truth.diameter_px - 1.0))
        if math.isfinite(best.diameter_sigma_px) and best.diameter_sigma_px > 0:
            self.diam_z.append((best.diameter_px - truth.diameter_px) / best.diameter_sigma_px)
        return True

    def row(self) -> dict[str, Any]:
        ce = np.asarray(self.center_err)
        de = np.asarray(self.diam_err)
        dz = np.asarray(self.diam_z)
        return {"frames": self.frames,
                "detection_rate": self.hits / self.frames if self.frames else math.nan,
                "detection_ci95": wilson(self.hits, self.frames),
                "center_rms_px": float(np.sqrt(np.mean(ce ** 2))) if len(ce) else math.nan,
                "center_max_px": float(np.max(ce)) if len(ce) else math.nan,
                "diameter_error_pct": float(np.sqrt(np.mean(de ** 2))) if len(de) else math.nan,
                "diameter_bias_pct": float(np.mean(de)) if len(de) else math.nan,
                "diameter_z_rms": float(np.sqrt(np.mean(dz ** 2))) if len(dz) else math.nan,
                "diameter_coverage95": float(np.mean(np.abs(dz) <= 1.96))
                if len(dz) else math.nan,
                "ms_per_frame": float(np.median(self.ms)) if self.ms else math.nan,
                "ms_p95": float(np.percentile(self.ms, 95)) if self.ms else math.nan,
                "apparent_diameter_px": float(np.mean(self.diameter_true))
                if self.diameter_true else math.nan}


class _Aruco:
    """OpenCV's ArUco marker detector (4x4 dictionary), for its time per frame."""

    def __init__(self) -> None:
        aruco = cv2.aruco
        self.detector = aruco.ArucoDetector(aruco.getPredefinedDictionary(aruco.DICT_4X4_50),
                                            aruco.DetectorParameters())

    def __call__(self, gray: np.ndarray) -> float:
        t0 = time.process_time()
        self.detector.detectMarkers(gray)
        return (time.process_time() - t0) * 1e3


def _timed_detect(image: np.ndarray, detector: str, config: DetectConfig) -> tuple[Any, float]:
    """The result and the CPU time it took, ms (one thread: robust to other processes on a
    shared machine, unlike wall-clock time)."""
    t0 = time.process_time()
    result = detect(image, detector, config)
    return result, (time.process_time() - t0) * 1e3


class _Annotator:
    """Writes frames the pattern detector got wrong, truth in green, detection in red."""

    def __init__(self, out_dir: str | None) -> None:
        self.dir = Path(out_dir) if out_dir else None
        self.count = 0
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)

    def write(self, name: str, image: np.ndarray, truth: Any, best: Detection | None) -> None:
        if self.dir is None:
            return
        img = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        if truth is not None:
            c = tuple(int(round(v)) for v in truth.center_px)
            cv2.circle(img, c, int(round(0.5 * truth.diameter_px + 3)), (0, 200, 0), 1)
        if best is not None:
            c = tuple(int(round(v)) for v in best.center_px)
            cv2.circle(img, c, int(round(0.5 * best.diameter_px + 5)), (0, 0, 255), 1)
        self.count += 1
        cv2.imwrite(str(self.dir / f"{self.count:04d}_{name}.png"), img)


def _null_row(detector: str, resolution: str, **values: Any) -> dict[str, Any]:
    row: dict[str, Any] = {k: None for k in ROW_KEYS}
    row.update(detector=detector, resolution=resolution, **values)
    return row


def _track_rows(plan: Plan, res: str, camera: CameraModel, config: DetectConfig,
                backgrounds: list[np.ndarray], rng: np.random.Generator) -> list[dict[str, Any]]:
    """Tracking sequences: the robot drives towards the target at 1 m per frame-pair
    (0.5 m a frame) while its camera sways; each frame is tracked from a constant-velocity
    prediction of the last two detections and also searched in full, for comparison."""
    spec = TargetSpec()
    rows = []
    for dist in TRACK_DISTANCES_M:
        for noise, clutter in TRACK_CONDITIONS:
            ms: list[float] = []
            searches: dict[str, int] = {}
            n = hits = same = 0
            max_diff = 0.0
            for _ in range(plan.track_sequences):
                lateral0 = float(rng.uniform(-0.15, 0.15)) * dist
                sway_px = float(rng.uniform(2.0, 6.0))  # image motion per frame, px
                phase = float(rng.uniform(0.0, 2 * math.pi))
                roll = float(rng.uniform(0.0, 90.0))
                bg = backgrounds[int(rng.integers(len(backgrounds)))]
                history: list[Detection] = []
                for k in range(plan.track_frames):
                    d_k = dist - 0.5 * k * dist / 100.0
                    lateral = lateral0 + sway_px * d_k / camera.fx * math.sin(phase + 0.4 * k) * 4
                    pose, placement = facing_target(d_k, 0.0, camera_height_m=CAMERA_HEIGHT_M,
                                                    center_up_m=0.75, lateral_m=lateral,
                                                    roll_deg=roll + k, spec=spec)
                    frame = render_scene(camera, pose, placement,
                                         _options(noise, clutter, bg, rng), rng)
                    pred_c = pred_d = None
                    prev = history[-1] if history else None
                    if len(history) >= 2:
                        a, b = history[-2], history[-1]
                        pred_c = 2.0 * b.center_px - a.center_px
                        pred_d = b.diameter_px * b.diameter_px / a.diameter_px
                    t0 = time.process_time()
                    got = track(frame.image, prev, config, spec, center_px=pred_c,
                                diameter_px=pred_d)
                    ms.append((time.process_time() - t0) * 1e3)
                    full = detect(frame.image, "pattern", config, spec)
                    searches[got.search] = searches.get(got.search, 0) + 1
                    n += 1
                    truth = frame.truth
                    if got.best is not None and truth is not None and float(np.hypot(
                            *(got.best.center_px - truth.center_px))) <= max(
                            2.0, 0.25 * truth.diameter_px):
                        hits += 1
                    if got.found and full.found:
                        diff = float(np.hypot(*(got.best.center_px - full.best.center_px)))
                        max_diff = max(max_diff, diff)
                        same += diff <= 0.05
                    else:
                        same += got.found == full.found
                    history = (history + [got.best])[-2:] if got.best is not None else []
            rows.append(_null_row(
                "pattern_tracking", res, distance_m=dist, obliquity_deg=0.0, noise=noise,
                clutter=clutter, frames=n, detection_rate=hits / n,
                detection_ci95=wilson(hits, n), ms_per_frame=float(np.median(ms)),
                ms_p95=float(np.percentile(ms, 95)), same_as_full=same / n,
                max_center_diff_px=max_diff,
                searches=",".join(f"{k}:{v}" for k, v in sorted(searches.items()))))
    return rows


def run_bench(plan: Plan, config: DetectConfig, seed: int = 0,
              detectors: Iterable[str] = DETECTORS, annotate: str | None = None
              ) -> list[dict[str, Any]]:
    """All rows: one per detector x resolution x distance x obliquity x noise x clutter;
    per resolution an "aruco" timing row and "pattern_tracking" rows; "real" rows."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # (a dev/bench dependency)
        threadpool_limits = None
    limits = threadpool_limits(1) if threadpool_limits is not None else None
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return _run(plan, config, seed, tuple(detectors), _Annotator(annotate))
    finally:
        cv2.setNumThreads(threads)
        if limits is not None:
            limits.restore_original_limits()


def _negative_frames(plan: Plan, res: str, camera: CameraModel, pose0: CameraPose,
                     backgrounds: list[np.ndarray], reals: list[tuple[str, np.ndarray]],
                     rng: np.random.Generator) -> Iterable[tuple[np.ndarray, str, str, str]]:
    """Target-free frames: (image, noise, clutter, background name) for each condition
    on the procedural backgrounds, then cut from real photographs (half as many)."""
    for noise, clutter in plan.conditions:
        for _ in range(plan.negatives[res]):
            bg = backgrounds[int(rng.integers(len(backgrounds)))]
            frame = render_scene(camera, pose0, None, _options(noise, clutter, bg, rng), rng)
            yield frame.image, noise, clutter, "procedural"
    if reals:
        for _ in range(max(plan.negatives[res] // 2, 1)):
            name, bg = _real_background(reals, camera, rng)
            frame = render_scene(camera, pose0, None, _options(*REAL_CONDITION, bg, rng), rng)
            yield frame.image, *REAL_CONDITION, name.replace("/", "_").replace(":", "_")


def _run(plan: Plan, config: DetectConfig, seed: int, detectors: tuple[str, ...],
         annotator: _Annotator) -> list[dict[str, Any]]:
    spec = TargetSpec()
    rows: list[dict[str, Any]] = []
    aruco = _Aruco()
    # numba's compile of the detector's kernels (once a checkout) and ArUco's first call
    # are no frame's time: both run once before any timed frame
    warm_up(config)
    aruco(np.zeros((48, 64), np.uint8))
    reals, _ = real_images() if plan.real_frames else ([], "")
    for res in plan.resolutions:
        camera = camera_for(res)
        rng = np.random.default_rng([seed, list(RESOLUTIONS).index(res)])
        pose0, _ = facing_target(50.0, camera_height_m=CAMERA_HEIGHT_M)
        backgrounds = _backgrounds(camera, pose0, rng)
        fp: dict[tuple[str, str, str], list[int]] = {}
        fp_ms: dict[tuple[str, str, str], list[float]] = {}
        aruco_ms: list[float] = []
        aruco_empty_ms: list[float] = []

        for image, noise, clutter, name in _negative_frames(plan, res, camera, pose0,
                                                            backgrounds, reals, rng):
            aruco_empty_ms.append(aruco(image))
            for det in detectors:
                result, ms = _timed_detect(image, det, config)
                fp.setdefault((det, noise, clutter), []).append(int(result.found))
                fp_ms.setdefault((det, noise, clutter), []).append(ms)
                if det == "pattern" and result.found:
                    annotator.write(f"fp_{res}_{noise}_{clutter}_{name}", image, None,
                                    result.best)
        cells_plan = [(d, o, n, c) for d in plan.distances_m for o in plan.obliquities_deg
                      for n, c in plan.conditions]
        if reals:
            cells_plan += [(d, 0.0, *REAL_CONDITION) for d in REAL_DISTANCES_M
                           if d in plan.distances_m or not plan.distances_m]
        for dist, obl, noise, clutter in cells_plan:
            cells = {d: _Cell() for d in detectors}
            n_frames = plan.real_frames if clutter == "real" else plan.frames[res]
            for i in range(n_frames):
                pose, placement = _scene(camera, dist, obl, rng, spec)
                if clutter == "real":
                    bg_name, bg = _real_background(reals, camera, rng)
                else:
                    bg_name, bg = "procedural", backgrounds[int(rng.integers(len(backgrounds)))]
                frame = render_scene(camera, pose, placement, _options(noise, clutter, bg, rng),
                                     rng)
                truth = frame.truth
                assert truth is not None
                aruco_ms.append(aruco(frame.image))
                for det in detectors:
                    if det == "hough" and plan.hough_frames is not None \
                            and i >= plan.hough_frames:
                        continue
                    result, ms = _timed_detect(frame.image, det, config)
                    hit = cells[det].add(result.best, truth, ms)
                    if det == "pattern" and not hit:
                        annotator.write(f"miss_{res}_{dist:.0f}m_{obl:.0f}deg_{noise}_"
                                        f"{clutter}_{bg_name.replace('/', '_').replace(':', '_')}",
                                        frame.image, truth, result.best)
            for det in detectors:
                negatives = fp[(det, noise, clutter)]
                row = {"detector": det, "resolution": res, "distance_m": dist,
                       "obliquity_deg": obl, "noise": noise, "clutter": clutter,
                       **cells[det].row(),
                       "false_positive_rate": float(np.mean(negatives)),
                       "false_positive_ci95": wilson(int(np.sum(negatives)), len(negatives)),
                       "negatives": len(negatives),
                       "ms_per_empty_frame": float(np.median(fp_ms[(det, noise, clutter)]))}
                rows.append({k: row.get(k) for k in ROW_KEYS})
        all_ms = aruco_ms + aruco_empty_ms
        rows.append(_null_row("aruco", res, frames=len(all_ms),
                              ms_per_frame=float(np.median(aruco_ms)),
                              ms_p95=float(np.percentile(aruco_ms, 95)),
                              negatives=len(aruco_empty_ms),
                              ms_per_empty_frame=float(np.median(aruco_empty_ms))))
        if plan.track_frames:
            rows += _track_rows(plan, res, camera, config, backgrounds, rng)
    return rows


def in_scope(row: dict[str, Any]) -> bool:
    return row["distance_m"] is not None and row["obliquity_deg"] is not None \
        and row["distance_m"] <= IN_SCOPE_MAX_M.get(row["obliquity_deg"], 0.0)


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
                      and r["detector"] in DETECTORS and r["clutter"] != "real"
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


def speed_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per resolution: the pattern detector's frame-weighted median and p95 over its target
    cells (procedural backgrounds), its median on target-free frames, ArUco's, the ratio,
    and the tracking mode's, all from one run."""
    out = []
    for res in dict.fromkeys(r["resolution"] for r in rows):
        pat = [r for r in rows if r["resolution"] == res and r["detector"] == "pattern"
               and r["clutter"] != "real"]
        aru = [r for r in rows if r["resolution"] == res and r["detector"] == "aruco"]
        trk = [r for r in rows if r["resolution"] == res and r["detector"] == "pattern_tracking"]
        if not pat or not aru:
            continue
        med = float(np.median([r["ms_per_frame"] for r in pat]))
        out.append({"resolution": res, "pattern_median_ms": med,
                    "pattern_p95_ms": float(np.median([r["ms_p95"] for r in pat])),
                    "pattern_empty_median_ms": float(np.median([r["ms_per_empty_frame"]
                                                                for r in pat])),
                    "aruco_median_ms": aru[0]["ms_per_frame"], "aruco_p95_ms": aru[0]["ms_p95"],
                    "aruco_empty_median_ms": aru[0]["ms_per_empty_frame"],
                    "pattern_over_aruco": med / aru[0]["ms_per_frame"],
                    "tracking_median_ms": float(np.median([r["ms_per_frame"] for r in trk]))
                    if trk else math.nan,
                    "tracking_p95_ms": float(np.max([r["ms_p95"] for r in trk]))
                    if trk else math.nan})
    return out


def _ci(ci: list[float] | None) -> str:
    return f"{100 * ci[0]:.1f}-{100 * ci[1]:.1f}" if ci else "-"


def report(rows: list[dict[str, Any]], plan: Plan, real_note: str = "") -> str:
    det_rows = [r for r in rows if r["detector"] in DETECTORS]
    proc = [r for r in det_rows if r["clutter"] != "real"]
    parts = [format_table(thesis_rows(rows), title="Thesis Table 4.1 (straight on, 640x480) "
                          "vs avloc (detected/frames, pooled over noise and clutter)")]
    parts.append(format_table(speed_rows(rows), title="Speed: CPU ms per frame, one thread "
                              "(pattern: median of its cells' medians and of their p95s; "
                              "ArUco 4x4 on the same target frames; tracking: median of "
                              "its sequences, worst p95)"))
    summary = _pooled(proc, ("detector", "resolution", "distance_m", "obliquity_deg"))
    parts.append(format_table(summary, ["detector", "resolution", "distance_m", "obliquity_deg",
                                        "detected", "detection_rate", "center_rms_px",
                                        "diameter_error_pct", "ms_per_frame"],
                              title="By distance and obliquity (pooled over noise and clutter)"))
    scope = [r for r in proc if r["detector"] == "pattern" and in_scope(r)]
    worst = sorted(scope, key=lambda r: r["detection_rate"])[:8]
    n_ok = sum(r["detection_rate"] >= 0.99 for r in scope)
    parts.append(format_table(
        [{**r, "detection_ci95": _ci(r["detection_ci95"]),
          "hits": f"{round(r['frames'] * r['detection_rate'])}/{r['frames']}"} for r in worst],
        ["resolution", "distance_m", "obliquity_deg", "noise", "clutter", "hits",
         "detection_rate", "detection_ci95"],
        title=f"Pattern: the worst in-scope cells ({n_ok} of {len(scope)} at or above 99 %; "
              "95 % Wilson intervals, %)"))
    fp_rows = []
    for r in _pooled(det_rows, ("detector", "resolution", "noise", "clutter")):
        one = next(x for x in det_rows if x["detector"] == r["detector"]
                   and x["resolution"] == r["resolution"] and x["noise"] == r["noise"]
                   and x["clutter"] == r["clutter"])
        fp_rows.append({**r, "negatives": one["negatives"],
                        "false_positive_ci95": _ci(one["false_positive_ci95"])})
    parts.append(format_table(fp_rows, ["detector", "resolution", "noise", "clutter",
                                        "negatives", "false_positive_rate",
                                        "false_positive_ci95", "detection_rate",
                                        "ms_per_frame"],
                              title="False positives on target-free frames per condition "
                                    "(clutter 'real': cut from real photographs"
                                    + (f"; {real_note}" if real_note else "") + ")"))
    trk = [r for r in rows if r["detector"] == "pattern_tracking"]
    if trk:
        parts.append(format_table(trk, ["resolution", "distance_m", "noise", "clutter",
                                        "frames", "detection_rate", "same_as_full",
                                        "max_center_diff_px", "ms_per_frame", "ms_p95",
                                        "searches"],
                                  title="Tracking mode (vision.detect.track) on driving "
                                        "sequences: same_as_full = same found/not found and "
                                        "centre within 0.05 px of a full search"))
    parts.append(format_table(
        [{**r, "detection_ci95": _ci(r["detection_ci95"])} for r in det_rows],
        ["detector", "resolution", "distance_m", "obliquity_deg", "noise", "clutter",
         "frames", "detection_rate", "detection_ci95", "false_positive_rate", "center_rms_px",
         "diameter_error_pct", "diameter_bias_pct", "diameter_z_rms", "diameter_coverage95",
         "ms_per_frame", "ms_p95"], title="All cells"))
    return "\n".join(parts)


def run(args: argparse.Namespace) -> int:
    config = load_detect_config(args.config)
    plan = make_plan(args.quick, args.frames, args.negatives,
                     tuple(args.resolution) if args.resolution else None)
    t0 = time.perf_counter()
    rows = run_bench(plan, config, seed=args.seed, annotate=args.annotate)
    elapsed = time.perf_counter() - t0
    _, real_note = real_images()
    text = report(rows, plan, real_note) + f"\nRun time {elapsed:.0f} s (`avloc bench vision" \
        + (" --quick" if args.quick else "") + "`).\n"
    publish("bench_vision", text, rows, args.out, args.json)
    return 0
