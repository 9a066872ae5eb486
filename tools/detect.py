"""`avloc detect IMAGE...`: find the target in image files.

Prints one result per image (with --json a JSON list of objects)::

    {"image": "a.png", "found": true, "center_px": [u, v], "diameter_px": d,
     "score": s, "bbox": [x_min, y_min, x_max, y_max], ...}

or ``"found": false``. A file that cannot be read or is not an image gets
``"error": "..."`` in its result and a line on stderr; the other files are still
processed and the exit status is 2 if any file failed. --annotate DIR writes each image
with the detection drawn on it (DIR/<name>.detect.png).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from config.compose import load_detect_config, load_target
from config.errors import InputError, short_repr
from tools import images, options
from tools.jsonout import dumps
from vision.detect import DETECTORS, DetectionResult, detect


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("images", nargs="+", metavar="IMAGE", help="image files")
    parser.add_argument("--detector", choices=DETECTORS, default=None,
                        help="pattern matching (default, from detect.yaml) or Hough")
    parser.add_argument("--json", action="store_true", help="print a JSON list")
    parser.add_argument("--annotate", metavar="DIR", type=options.out_dir, default=None,
                        help="write each image with its detection drawn into DIR")
    parser.add_argument("--config", metavar="YAML", default=None,
                        help="detector settings (default: config/detect.yaml)")
    parser.add_argument("--target", metavar="YAML", default=None,
                        help="the target (default: config/target.yaml)")
    parser.add_argument("--roi", metavar="X0,Y0,X1,Y1", type=_roi, default=None,
                        help="search only this region (pixels)")
    parser.add_argument("--expected-diameter", metavar="PX", type=options.positive(max=1e5),
                        default=None,
                        help="expected apparent diameter, pixels (narrows the search)")


_ROI_COORDS = options.reals(4, ("X0", "Y0", "X1", "Y1"))
MAX_ROI_PX = 1e6


def _roi(text: str) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = _ROI_COORDS(text)
    if not (x1 > x0 and y1 > y0):
        raise argparse.ArgumentTypeError(f"expected X0,Y0,X1,Y1 with X1 > X0 and Y1 > Y0 "
                                         f"(got {short_repr(text)})")
    if max(abs(x0), abs(y0), abs(x1), abs(y1)) > MAX_ROI_PX:
        raise argparse.ArgumentTypeError(f"coordinates beyond {MAX_ROI_PX:g} px "
                                         f"(got {short_repr(text)})")
    return x0, y0, x1, y1


def read_image(path: Path) -> np.ndarray:
    """The image at `path` as loaded by OpenCV (grey or BGR); InputError if unreadable
    (tools/images.py: bounded in bytes and pixels, regular files only)."""
    return images.read_image(path, cv2.IMREAD_UNCHANGED)


def result_dict(path: str, result: DetectionResult, elapsed_ms: float) -> dict[str, Any]:
    out: dict[str, Any] = {"image": path, "found": result.found, "detector": result.detector}
    best = result.best
    if best is not None:
        out.update(best.to_dict())
        out["candidates"] = len(result.candidates)
    out["time_ms"] = round(elapsed_ms, 3)
    return out


def annotate(image: np.ndarray, result: DetectionResult) -> np.ndarray:
    """A BGR copy of `image` with the best detection (green) and the others (yellow)."""
    img = image
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    img = np.ascontiguousarray(img.copy())
    scale = 16  # 4 fractional bits for sub-pixel drawing
    for rank, det in reversed(list(enumerate(result.candidates))):
        colour = (0, 255, 0) if rank == 0 else (0, 220, 255)
        ec = tuple(int(round(v * scale)) for v in det.ellipse_center_px)
        axes = (int(round(det.axes_px[0] / 2 * scale)), int(round(det.axes_px[1] / 2 * scale)))
        cv2.ellipse(img, ec, axes, det.angle_deg, 0, 360, colour, 1, cv2.LINE_AA, 4)
        u, v = det.center_px
        arm = max(3.0, det.diameter_px * 0.15)
        for a, b in (((u - arm, v), (u + arm, v)), ((u, v - arm), (u, v + arm))):
            cv2.line(img, tuple(int(round(c * scale)) for c in a),
                     tuple(int(round(c * scale)) for c in b), (0, 0, 255), 1, cv2.LINE_AA, 4)
        x0, y0, x1, y1 = (int(round(c)) for c in det.bbox)
        cv2.rectangle(img, (x0, y0), (x1, y1), colour, 1)
        if rank == 0:
            cv2.putText(img, f"{det.score:.2f}", (x0, max(10, y0 - 3)),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
    if not result.found:
        cv2.putText(img, "not found", (5, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1,
                    cv2.LINE_AA)
    return img


def _annotated_path(out_dir: Path, image_path: Path, used: set[str]) -> Path:
    name = f"{image_path.stem}.detect.png"
    k = 1
    while name in used:
        name = f"{image_path.stem}.{k}.detect.png"
        k += 1
    used.add(name)
    return out_dir / name


def _human(res: dict[str, Any]) -> str:
    if "error" in res:
        return f"{res['image']}: error: {res['error']}"
    if not res["found"]:
        return f"{res['image']}: not found"
    u, v = res["center_px"]
    return (f"{res['image']}: found at ({u:.2f}, {v:.2f}) px, diameter {res['diameter_px']:.2f} px,"
            f" score {res['score']:.3f} ({res['detector']}, {res['center_method']})")


def run(args: argparse.Namespace) -> int:
    config = load_detect_config(args.config)
    target = load_target(args.target)
    detector = args.detector or config.detector
    roi = args.roi
    out_dir = args.annotate
    results: list[dict[str, Any]] = []
    used: set[str] = set()
    failed = 0
    for name in args.images:
        path = Path(name)
        try:
            image = read_image(path)
        except InputError as err:
            failed += 1
            message = str(err).removeprefix(f"{path}: ")
            print(f"avloc detect: error: {path}: {message}", file=sys.stderr)
            results.append({"image": name, "found": False, "error": message})
            if not args.json:
                print(_human(results[-1]))
            continue
        t0 = time.perf_counter()
        result = detect(image, detector, config, target, roi=roi,
                        expected_diameter_px=args.expected_diameter)
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        res = result_dict(name, result, elapsed_ms)
        if out_dir is not None:
            dest = _annotated_path(out_dir, path, used)
            if not cv2.imwrite(str(dest), annotate(image, result)):
                failed += 1
                res["error"] = f"cannot write {dest}"
                print(f"avloc detect: error: {path}: cannot write {dest}", file=sys.stderr)
            else:
                res["annotated"] = str(dest)
        results.append(res)
        if not args.json:
            print(_human(res))
    if args.json:
        print(dumps(results))
    return 2 if failed else 0
