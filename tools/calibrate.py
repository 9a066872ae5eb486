"""`avloc calibrate chessboard|focal|dlt`: calibrate the camera and where it sits on the robot.

chessboard  IMAGE... --pattern 9x6 --square-m 0.025 [--out camera.yaml] [--json]
            Intrinsics + distortion (OpenCV). Writes the `camera:` YAML that
            config.compose.load_camera reads; refuses a poor calibration (exit 3).
focal       --size-m 1.0 --distance-m 20 (--size-px 48.1 48.3 ... | IMAGE...) [--json]
            Focal length from an object of known size at a known distance (thesis eq. 5.1).
dlt         POINTS.json|POINTS.csv [--json] [--out mount.yaml]
            Intrinsics and pose from >= 6 non-coplanar control points (seeds 000, 001), or
            the pose alone with --camera CAMERA.yaml --known-intrinsics (PnP, >= 4 points);
            with the robot's pose, the camera mount and its 1-sigma (the `mount:` YAML that
            load_mount reads).

DLT input. CSV: a header naming the columns x, y, z (world, metres) and u, v (pixels), in
any order, optionally a `name` column; lines starting with '#' are comments. JSON:
``{"points": [{"x": .., "y": .., "z": .., "u": .., "v": .., "name": ".."}, ...],
"robot_pose": {"easting_m": .., "northing_m": .., "heading_deg": .., "sigma_position_m": ..,
"sigma_heading_deg": ..},
"origin_en": [E0, N0], "reference_up_m": 0.0}`` (only "points" is required; a bare list
of points is accepted too). World coordinates are ENU metres (x East, y North, z Up):
either UTM easting/northing like the robot pose, or local about origin_en (the UTM
easting/northing of the local frame's origin). z is 0 at the robot's reference point (the
level camera_pose puts its GPS antenna at) unless reference_up_m gives that point's z
(e.g. its ground height above sea level). The robot pose may also come from --robot-*.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import importlib.util
import io
import math
import sys
from pathlib import Path
from typing import Annotated, Any

import cv2
import numpy as np
import pydantic
import yaml
from pydantic.dataclasses import dataclass

from config.compose import load_camera, load_mount
from config.errors import (
    STRICT_CONFIG,
    AvlocError,
    DegenerateGeometryError,
    InputError,
    bounded,
    short_repr,
    validate,
)
from config.loader import parse_json, read_text
from nav.frames import bearing_deg
from tools import options
from tools.images import read_image
from tools.jsonout import dumps
from tools.options import positive, real
from vision.calibration import (
    MAX_CONTROL_POINTS,
    MOUNT_NAMES,
    CalibrationLimits,
    CalibrationRejected,
    ChessboardCalibration,
    DltCalibration,
    calibrate_chessboard,
    calibrate_dlt,
    find_chessboard_corners,
    focal_from_known_object,
    mount_covariance,
    mount_from_camera_pose,
    pose_from_control_points,
)
from vision.camera import CameraModel
from vision.pose import CameraMount

MAX_PATTERN_CORNERS = 10_000


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="method", metavar="METHOD", required=True)

    p = sub.add_parser("chessboard", help="intrinsics and distortion from chessboard images")
    p.add_argument("images", nargs="+", metavar="IMAGE")
    p.add_argument("--pattern", required=True, type=_pattern,
                   help="inner corners per row x per column, e.g. 9x6")
    p.add_argument("--square-m", required=True, type=positive(1e3), help="square side, metres")
    p.add_argument("--out", type=options.out_file, help="write the camera YAML here")
    p.add_argument("--pixel-pitch-um", type=positive(1e4),
                   help="sensor pixel size, to record in YAML")
    p.add_argument("--fix-aspect-ratio", action="store_true", help="keep fx = fy")
    p.add_argument("--subpix-window", type=options.count(min=1, max=100), default=None,
                   metavar="HALF_PX",
                   help="cornerSubPix half window (default: from the square size, <= 11)")
    p.add_argument("--max-rms-px", type=positive(1e4), default=CalibrationLimits.max_rms_px,
                   help="refuse a calibration with a larger RMS reprojection error")
    p.add_argument("--min-images", type=options.count(min=1, max=100_000),
                   default=CalibrationLimits.min_images,
                   help="refuse with fewer images where the board was found")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(method_run=_run_chessboard)

    p = sub.add_parser("focal", help="focal length from an object of known size (eq. 5.1)")
    p.add_argument("images", nargs="*", metavar="IMAGE",
                   help="images of the target (measured with vision.detect)")
    p.add_argument("--size-px", nargs="+", type=positive(1e6), metavar="PX",
                   help="apparent sizes measured by hand, one per shot, instead of images")
    p.add_argument("--size-m", required=True, type=real(min=1e-6, max=1e6),
                   help="true size of the object, m")
    p.add_argument("--distance-m", required=True, type=real(min=1e-6, max=1e6),
                   help="camera to object, m")
    p.add_argument("--sigma-distance-m", type=real(min=0.0, max=1e6), default=0.0)
    p.add_argument("--sigma-size-m", type=real(min=0.0, max=1e6), default=0.0)
    p.add_argument("--sigma-px", type=real(min=0.0, max=1e6), default=0.0,
                   help="1-sigma of one apparent-size measurement, px")
    p.add_argument("--pixel-pitch-um", type=positive(1e4), help="pixel size, for the focal in mm")
    p.add_argument("--detector", choices=("pattern", "hough"), default="pattern",
                   help="how to measure the target in IMAGE files")
    p.add_argument("--json", action="store_true")
    p.set_defaults(method_run=_run_focal)

    p = sub.add_parser("dlt", help="intrinsics, pose and camera mount from control points")
    p.add_argument("points", type=Path, metavar="POINTS", help="control points, .json or .csv")
    p.add_argument("--camera", type=Path,
                   help="camera YAML whose distortion is removed from the pixels first")
    p.add_argument("--known-intrinsics", action="store_true",
                   help="take fx, fy, cx, cy and distortion from --camera and solve for the "
                        "pose only (PnP; needs >= 4 points, far better attitude)")
    p.add_argument("--fix-skew", action="store_true", help="hold the skew at zero")
    p.add_argument("--max-rms-px", type=positive(1e4), default=3.0,
                   help="refuse a fit with a larger RMS residual (a mismatched point?)")
    p.add_argument("--robot-easting-m", type=real(min=-1e8, max=1e8))
    p.add_argument("--robot-northing-m", type=real(min=-1e8, max=1e8))
    p.add_argument("--robot-heading-deg", type=real(min=-3600.0, max=3600.0))
    p.add_argument("--sigma-robot-position-m", type=real(min=0.0, max=1e4),
                   help="1-sigma of the robot's surveyed easting and northing (each)")
    p.add_argument("--sigma-robot-heading-deg", type=real(min=0.0, max=360.0),
                   help="1-sigma of the robot's heading when the markers were shot")
    p.add_argument("--out", type=options.out_file,
                   help="write the camera mount YAML here (needs a pose)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(method_run=_run_dlt)


def run(args: argparse.Namespace) -> int:
    try:
        return int(args.method_run(args) or 0)
    except AvlocError:
        raise
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as err:
        # numbers that defeat the computation itself (overflow, a singular system)
        raise DegenerateGeometryError(f"{args.method}: cannot be computed with these numbers "
                                      f"({type(err).__name__}: {bounded(str(err), 120)})") \
            from None


def _pattern(text: str) -> tuple[int, int]:
    try:
        if len(text) > 20:
            raise ValueError(text)
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected COLSxROWS such as 9x6 (got {text!r})") \
            from None
    if cols < 2 or rows < 2:
        raise argparse.ArgumentTypeError(f"need at least 2x2 inner corners (got {text!r})")
    if cols * rows > MAX_PATTERN_CORNERS:
        raise argparse.ArgumentTypeError(f"more than {MAX_PATTERN_CORNERS} inner corners (the "
                                         f"limit MAX_PATTERN_CORNERS) (got {text!r})")
    return cols, rows


def _emit(payload: dict[str, Any], text: str, as_json: bool) -> None:
    sys.stdout.write(dumps(payload) + "\n" if as_json else text)


def _read_gray(path: str) -> np.ndarray:
    """8-bit grayscale image; unreadable files are an InputError naming the file
    (tools/images.py: bounded in bytes and pixels, regular files only)."""
    return read_image(path, cv2.IMREAD_GRAYSCALE)


# ---------------------------------------------------------------------------- chessboard


def _run_chessboard(args: argparse.Namespace) -> int:
    corners, size = [], None
    for path in args.images:
        img = _read_gray(path)
        shape = (img.shape[1], img.shape[0])
        if size is None:
            size = shape
        elif shape != size:
            raise InputError(f"{path}: image is {shape[0]}x{shape[1]}, the first was "
                             f"{size[0]}x{size[1]}: one calibration needs one image size")
        try:
            corners.append(find_chessboard_corners(img, args.pattern,
                                                   subpix_half_window=args.subpix_window))
        except cv2.error as err:  # e.g. an image too small for OpenCV's thresholds
            raise InputError(f"{path}: OpenCV cannot search this {shape[0]}x{shape[1]} image "
                             f"for a chessboard ({bounded(str(err).splitlines()[-1], 120)})") \
                from None
    limits = CalibrationLimits(max_rms_px=args.max_rms_px, min_images=args.min_images)
    pitch_m = args.pixel_pitch_um * 1e-6 if args.pixel_pitch_um else None
    for i, c in enumerate(corners):
        if c is None:
            print(f"avloc calibrate: {args.images[i]}: no {args.pattern[0]}x{args.pattern[1]} "
                  "chessboard found; image skipped", file=sys.stderr)
    result = calibrate_chessboard(corners, args.pattern, args.square_m, size,
                                  fix_aspect_ratio=args.fix_aspect_ratio,
                                  pixel_pitch_m=pitch_m, limits=limits)
    yaml_text = camera_yaml(result, args.images, args.pattern, args.square_m)
    if args.out is not None:
        _write_camera_yaml(args.out, yaml_text)
    cam = result.camera
    payload = {
        "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
        "distortion": list(cam.distortion), "rms_px": result.rms_px,
        "image_size": [cam.width, cam.height],
        "sigma": dict(zip(("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"),
                          result.sigma_intrinsics, strict=True)),
        "images_used": len(result.used),
        "per_image_rms_px": {args.images[i]: e for i, e in
                             zip(result.used, result.per_image_rms_px, strict=True)},
        "not_found": [args.images[i] for i in result.not_found],
        "out": str(args.out) if args.out else None,
    }
    lines = [f"chessboard calibration from {len(result.used)} of {len(args.images)} images "
             f"({cam.width}x{cam.height})",
             f"  fx {cam.fx:.3f}  fy {cam.fy:.3f}  cx {cam.cx:.3f}  cy {cam.cy:.3f} px",
             "  distortion k1 k2 p1 p2 k3: " + " ".join(f"{d:.6g}" for d in cam.distortion),
             "  1-sigma (OpenCV): " + "  ".join(
                 f"{k} {v:.3g}" for k, v in zip(("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2",
                                                 "k3"), result.sigma_intrinsics, strict=True)),
             f"  RMS reprojection error {result.rms_px:.4f} px"]
    lines += [f"    {args.images[i]}: {e:.4f} px" for i, e in
              zip(result.used, result.per_image_rms_px, strict=True)]
    lines += [f"  no board: {args.images[i]}" for i in result.not_found]
    text = "\n".join(lines) + "\n"
    text += f"wrote {args.out}\n" if args.out else "\n" + yaml_text
    _emit(payload, text, args.json)
    return 0


def camera_yaml(result: ChessboardCalibration, images: list[str], pattern: tuple[int, int],
                square_m: float) -> str:
    """The `camera:` section (config/camera.yaml's format) with a provenance comment."""
    cam = result.camera
    section: dict[str, Any] = {
        "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
        "width": cam.width, "height": cam.height, "distortion": list(cam.distortion),
    }
    if cam.pixel_pitch_m is not None:
        section["pixel_pitch_m"] = cam.pixel_pitch_m
    header = (f"# avloc calibrate chessboard: {len(result.used)} of {len(images)} images, "
              f"pattern {pattern[0]}x{pattern[1]}, square {square_m} m\n"
              f"# RMS reprojection error {result.rms_px:.4f} px; distortion is k1, k2, p1, p2, "
              "k3 (OpenCV order)\n")
    return header + yaml.safe_dump({"camera": section}, default_flow_style=None,
                                   sort_keys=False)


def _write_camera_yaml(path: Path, text: str) -> None:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as err:
        raise InputError(f"{path}: cannot write: {err.strerror or err}") from None
    load_camera(path)  # what we wrote must load as the rest of avloc reads it


# ---------------------------------------------------------------------------- focal


def _measure_sizes_px(images: list[str], detector: str) -> list[float]:
    """Apparent diameter of the target in each image, from vision.detect."""
    if importlib.util.find_spec("vision.detect") is None:
        raise InputError("focal from images needs vision/detect.py, which this build lacks; "
                         "measure the sizes and pass --size-px")
    sizes = []
    for path in images:
        img = _read_gray(path)
        found = detect_diameter_px(img, detector)
        if found is None:
            raise InputError(f"{path}: target not found; pass its size with --size-px instead")
        sizes.append(found)
    return sizes


def detect_diameter_px(image: np.ndarray, detector: str = "pattern") -> float | None:
    """The best detection's apparent diameter (the major axis on an oblique view), px."""
    from vision import detect

    best = detect.detect(image, detector=detector).best
    return None if best is None else float(best.diameter_px)


def _run_focal(args: argparse.Namespace) -> int:
    if args.size_px and args.images:
        raise InputError("give either --size-px or IMAGE files, not both")
    if not args.size_px and not args.images:
        raise InputError("no shots: give the apparent sizes with --size-px or IMAGE files")
    sizes = args.size_px or _measure_sizes_px(args.images, args.detector)
    pitch_m = args.pixel_pitch_um * 1e-6 if args.pixel_pitch_um is not None else None
    est = focal_from_known_object(sizes, args.size_m, args.distance_m,
                                  sigma_size_m=args.sigma_size_m,
                                  sigma_distance_m=args.sigma_distance_m,
                                  sigma_px=args.sigma_px, pixel_pitch_m=pitch_m)
    payload = {"focal_px": est.focal_px, "sigma_px": est.sigma_px,
               "sigma_random_px": est.sigma_random_px,
               "sigma_systematic_px": est.sigma_systematic_px, "n_shots": est.n_shots,
               "per_shot_focal_px": list(est.per_shot_px), "size_px": list(sizes),
               "focal_mm": est.focal_mm, "sigma_mm": est.sigma_mm}
    text = (f"focal length {est.focal_px:.2f} +/- {est.sigma_px:.2f} px (1 sigma) from "
            f"{est.n_shots} shot(s): random {est.sigma_random_px:.2f}, systematic "
            f"{est.sigma_systematic_px:.2f} px\n")
    if est.focal_mm is not None:
        text += f"  = {est.focal_mm:.4f} +/- {est.sigma_mm:.4f} mm\n"
    _emit(payload, text, args.json)
    return 0


# ---------------------------------------------------------------------------- dlt


# Ranges far beyond any survey (UTM metres, pixels): they keep the numbers finite.
Metres = Annotated[float, pydantic.Field(ge=-1e8, le=1e8)]
Pixel = Annotated[float, pydantic.Field(ge=-1e6, le=1e6)]


@dataclass(config=STRICT_CONFIG, frozen=True)
class ControlPoint:
    x: Metres
    y: Metres
    z: Metres
    u: Pixel
    v: Pixel
    name: str | None = None


@dataclass(config=STRICT_CONFIG, frozen=True)
class RobotPose:
    easting_m: Metres
    northing_m: Metres
    heading_deg: float = pydantic.Field(ge=-3600.0, le=3600.0)
    sigma_position_m: float = pydantic.Field(default=0.0, ge=0.0, le=1e4)
    sigma_heading_deg: float = pydantic.Field(default=0.0, ge=0.0, le=360.0)


@dataclass(config=STRICT_CONFIG, frozen=True)
class DltInput:
    points: list[ControlPoint]
    robot_pose: RobotPose | None = None
    origin_en: tuple[Metres, Metres] = (0.0, 0.0)
    reference_up_m: Metres = 0.0


def read_control_points(path: Path) -> DltInput:
    """Parse a DLT input file (format in this module's docstring)."""
    text, _ = read_text(path)  # bounded; a BOM (spreadsheets write one) is dropped
    if path.suffix.lower() == ".json":
        data = parse_json(text, str(path))
        if isinstance(data, list):
            data = {"points": data}
        if isinstance(data, dict) and isinstance(data.get("points"), list) \
                and len(data["points"]) > MAX_CONTROL_POINTS:
            raise InputError(f"{path}: points: {len(data['points'])} control points exceed the "
                             f"limit MAX_CONTROL_POINTS = {MAX_CONTROL_POINTS}")
        return validate(DltInput, data, str(path))
    if path.suffix.lower() == ".csv":
        return DltInput(points=_csv_points(path, text))
    raise InputError(f"{path}: control points must be a .json or .csv file")


def _csv_points(path: Path, text: str) -> list[ControlPoint]:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    reader = csv.reader(io.StringIO("\n".join(lines)))
    try:
        header = [h.strip().lower() for h in next(reader)]
    except StopIteration:
        raise InputError(f"{path}: empty CSV (need a header x,y,z,u,v)") from None
    missing = [c for c in ("x", "y", "z", "u", "v") if c not in header]
    if missing:
        raise InputError(f"{path}: CSV header lacks column(s) {', '.join(missing)} "
                         f"(got {','.join(header)})")
    if len(lines) - 1 > MAX_CONTROL_POINTS:
        raise InputError(f"{path}: {len(lines) - 1} control points exceed the limit "
                         f"MAX_CONTROL_POINTS = {MAX_CONTROL_POINTS}")
    points = []
    for row_no, row in enumerate(reader, start=2):
        if len(row) != len(header):
            raise InputError(f"{path}: data row {row_no}: {len(row)} fields, header has "
                             f"{len(header)}")
        data = dict(zip(header, (c.strip() for c in row), strict=True))
        try:
            values = {k: float(data[k]) for k in ("x", "y", "z", "u", "v")}
        except ValueError:
            bad = next(k for k in ("x", "y", "z", "u", "v") if not _is_float(data[k]))
            raise InputError(f"{path}: data row {row_no}: {bad}: not a number "
                             f"(got {short_repr(data[bad])})") from None
        points.append(validate(ControlPoint, {**values, "name": data.get("name")},
                               f"{path}: data row {row_no}"))
    return points


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _undistort(camera: CameraModel, pixels: np.ndarray) -> np.ndarray:
    """Pixels the ideal (distortion-free) camera with the same K would have seen."""
    xy = camera.normalized_from_pixels(pixels)
    return np.column_stack((xy[:, 0] * camera.fx + camera.cx, xy[:, 1] * camera.fy + camera.cy))


def _run_dlt(args: argparse.Namespace) -> int:
    data = read_control_points(args.points)
    world = np.array([[p.x, p.y, p.z] for p in data.points], dtype=float).reshape(-1, 3)
    pixels = np.array([[p.u, p.v] for p in data.points], dtype=float).reshape(-1, 2)
    if args.known_intrinsics and args.camera is None:
        raise InputError("--known-intrinsics needs --camera CAMERA.yaml")
    if args.known_intrinsics:
        result = pose_from_control_points(load_camera(args.camera), world, pixels)
    else:
        if args.camera is not None:
            pixels = _undistort(load_camera(args.camera), pixels)
        result = calibrate_dlt(world, pixels, fix_skew=args.fix_skew)
    if result.rms_px > args.max_rms_px:
        worst = int(np.argmax(np.linalg.norm(result.residuals_px, axis=1)))
        name = data.points[worst].name or f"#{worst + 1}"
        raise CalibrationRejected(
            f"DLT residual RMS {result.rms_px:.2f} px exceeds {args.max_rms_px} px (worst "
            f"point {name}: {np.linalg.norm(result.residuals_px[worst]):.2f} px)")
    pose = _robot_pose(args, data)
    mount = mount_sigma = None
    if pose is not None:
        where = (pose.easting_m, pose.northing_m, pose.heading_deg, data.origin_en,
                 data.reference_up_m)
        mount = mount_from_camera_pose(result.pose, *where)
        cov = mount_covariance(result, *where, sigma_position_m=pose.sigma_position_m,
                               sigma_heading_deg=pose.sigma_heading_deg)
        mount_sigma = dict(zip(MOUNT_NAMES, np.sqrt(np.clip(np.diag(cov), 0, None)).tolist(),
                               strict=True))
    if args.out is not None:
        if mount is None:
            raise InputError("--out writes the camera mount, which needs the robot pose "
                             "(robot_pose in the JSON or --robot-easting-m/-northing-m/"
                             "-heading-deg)")
        _write_mount_yaml(args.out, mount, result)
    payload = dlt_payload(result, data, mount)
    payload["mount_sigma"] = mount_sigma
    payload["out"] = str(args.out) if args.out else None
    _emit(payload, _dlt_text(payload), args.json)
    return 0


def _robot_pose(args: argparse.Namespace, data: DltInput) -> RobotPose | None:
    given = (args.robot_easting_m, args.robot_northing_m, args.robot_heading_deg)
    sigmas = {k: v for k, v in (("sigma_position_m", args.sigma_robot_position_m),
                                ("sigma_heading_deg", args.sigma_robot_heading_deg))
              if v is not None}
    if all(v is None for v in given):
        if data.robot_pose is None or not sigmas:
            return data.robot_pose
        return validate(RobotPose, {**dataclasses.asdict(data.robot_pose), **sigmas},
                        "command line")
    if any(v is None for v in given):
        raise InputError("the robot pose needs all of --robot-easting-m, --robot-northing-m "
                         "and --robot-heading-deg")
    return validate(RobotPose, {**dict(zip(("easting_m", "northing_m", "heading_deg"), given,
                                           strict=True)), **sigmas}, "command line")


def dlt_payload(result: DltCalibration, data: DltInput, mount: CameraMount | None
                ) -> dict[str, Any]:
    axis = result.pose.r_world_camera[:, 2]  # optical axis in ENU
    out: dict[str, Any] = {
        "fx": result.fx, "fy": result.fy, "cx": result.cx, "cy": result.cy,
        "skew": result.skew,
        "camera_center_m": result.pose.center_enu_m.tolist(),
        "r_world_camera": result.pose.r_world_camera.tolist(),
        "optical_axis_heading_deg": float(bearing_deg(axis[0], axis[1])),
        "optical_axis_elevation_deg": math.degrees(math.asin(float(np.clip(axis[2], -1, 1)))),
        "rms_px": result.rms_px, "linear_rms_px": result.linear_rms_px,
        "iterations": result.iterations, "n_points": len(data.points),
        "residuals_px": {(p.name or f"#{i + 1}"): r.tolist()
                         for i, (p, r) in enumerate(zip(data.points, result.residuals_px,
                                                        strict=True))},
        "method": result.method,
        "sigma": result.sigmas,
        "dlt_parameters": list(result.dlt_parameters),
        "mount": None if mount is None else dataclasses.asdict(mount),
    }
    return out


def _dlt_text(p: dict[str, Any]) -> str:
    c = p["camera_center_m"]
    what = "DLT" if p["method"] == "dlt" else "PnP (known intrinsics)"
    how = (f" (linear DLT {p['linear_rms_px']:.3f} px, {p['iterations']} Gauss-Newton "
           "iterations)") if p["method"] == "dlt" else ""
    lines = [f"{what} from {p['n_points']} control points: residual RMS {p['rms_px']:.3f} px"
             + how,
             f"  fx {p['fx']:.2f}  fy {p['fy']:.2f}  cx {p['cx']:.2f}  cy {p['cy']:.2f}  "
             f"skew {p['skew']:.3f} px",
             f"  camera centre E {c[0]:.3f}  N {c[1]:.3f}  U {c[2]:.3f} m; optical axis "
             f"heading {p['optical_axis_heading_deg']:.2f} deg, elevation "
             f"{p['optical_axis_elevation_deg']:.2f} deg"]
    sig = p["sigma"]
    lines.append("  1-sigma: " + "  ".join(f"{k} {v:.3g}" for k, v in sig.items() if v))
    m, ms = p["mount"], p["mount_sigma"]
    if m is not None:
        lines.append("  mount: " + "  ".join(f"{k} {m[k]:.3f} +/- {ms[k]:.3f}"
                                             for k in MOUNT_NAMES))
    if p["out"]:
        lines.append(f"wrote {p['out']}")
    return "\n".join(lines) + "\n"


def _write_mount_yaml(path: Path, mount: CameraMount, result: DltCalibration) -> None:
    section = dataclasses.asdict(mount)
    text = (f"# avloc calibrate dlt: residual RMS {result.rms_px:.3f} px\n"
            + yaml.safe_dump({"mount": section}, sort_keys=False))
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as err:
        raise InputError(f"{path}: cannot write: {err.strerror or err}") from None
    load_mount(path)
