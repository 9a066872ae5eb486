"""`avloc calibrate chessboard|focal|dlt` through the console script's main()."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from config.compose import load_camera, load_mount
from tools import cli
from vision.calibration import render_chessboard
from vision.camera import CameraModel
from vision.pose import CameraMount, camera_pose
from vision.render import facing_target, render_scene

OPENCV_BOARDS = (Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "images"
                 / "opencv_stereo_chessboard")
CAMERA = CameraModel(fx=650.0, fy=650.0, cx=318.0, cy=242.0, width=640, height=480,
                     distortion=(-0.2, 0.05, 0.0, 0.0, 0.0))


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, expected_code: int, fragment: str) -> None:
    assert code == expected_code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("avloc calibrate: error: "), err
    assert fragment in lines[0], lines[0]
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def board_images(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    """Eight rendered 9x6 boards with 25 mm squares, written as PNG files."""
    rng = np.random.default_rng(77)
    root = tmp_path_factory.mktemp("boards")
    paths = []
    centre = np.array([4 * 0.025, 2.5 * 0.025, 0.0])
    for i in range(8):
        rvec = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.2, 0.2)])
        rot, _ = cv2.Rodrigues(rvec)
        aim = np.array([rng.uniform(-0.25, 0.25), rng.uniform(-0.2, 0.2), 1.0])
        tvec = aim * rng.uniform(0.45, 0.55) - rot @ centre
        img = render_chessboard(CAMERA, rvec, tvec, (9, 6), 0.025)
        path = root / f"board{i:02d}.png"
        cv2.imwrite(str(path), img)
        paths.append(str(path))
    return paths


def test_chessboard_json_and_camera_yaml(board_images: list[str], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out_yaml = tmp_path / "camera.yaml"
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    code, out, err = run_cli(["calibrate", "chessboard", *board_images, str(blank),
                              "--pattern", "9x6", "--square-m", "0.025", "--out", str(out_yaml),
                              "--pixel-pitch-um", "5.6", "--json"], capsys)
    assert code == 0, err
    res = json.loads(out)
    for key in ("fx", "fy", "cx", "cy", "distortion", "rms_px", "image_size"):
        assert key in res
    assert res["image_size"] == [640, 480]
    assert res["fx"] == pytest.approx(CAMERA.fx, rel=0.01)
    assert abs(res["cx"] - CAMERA.cx) < 4 and abs(res["cy"] - CAMERA.cy) < 4
    assert res["distortion"][0] == pytest.approx(CAMERA.distortion[0], abs=0.03)
    assert res["rms_px"] < 0.3
    assert 0.0 < res["sigma"]["fx"] < 3.0 and abs(res["fx"] - CAMERA.fx) < 4 * res["sigma"]["fx"]
    assert res["not_found"] == [str(blank)]
    assert "blank.png" in err and "no 9x6 chessboard found" in err  # a warning, not a failure
    cam = load_camera(out_yaml)  # what avloc reads back is what was printed
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (res["fx"], res["fy"], res["cx"], res["cy"])
    assert list(cam.distortion) == res["distortion"]
    assert cam.pixel_pitch_m == pytest.approx(5.6e-6)


def test_chessboard_text_output_prints_the_yaml(board_images: list[str],
                                                capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(["calibrate", "chessboard", *board_images, "--pattern", "9x6",
                            "--square-m", "0.025"], capsys)
    assert code == 0
    assert "RMS reprojection error" in out and "\ncamera:\n" in out


def test_chessboard_on_opencv_sample_images(capsys: pytest.CaptureFixture[str]) -> None:
    if not OPENCV_BOARDS.exists():
        pytest.skip(f"OpenCV sample chessboards not found at {OPENCV_BOARDS}")
    images = sorted(str(p) for p in OPENCV_BOARDS.glob("left*.jpg"))
    code, out, err = run_cli(["calibrate", "chessboard", *images, "--pattern", "9x6",
                              "--square-m", "0.025", "--fix-aspect-ratio", "--subpix-window",
                              "11", "--json"], capsys)
    assert code == 0, err
    res = json.loads(out)
    # left_intrinsics.yml: fx = fy = 535.916, cx 342.283, cy 235.571, RMS 0.393 px
    assert res["fx"] == res["fy"] and abs(res["fx"] - 535.916) < 1.0
    assert abs(res["cx"] - 342.283) < 1.0 and abs(res["cy"] - 235.571) < 1.0
    assert res["rms_px"] == pytest.approx(0.393, abs=0.05)
    assert res["images_used"] == 13


def test_chessboard_unreadable_image_is_one_line_error(board_images: list[str], tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    fake = tmp_path / "notes.png"
    fake.write_text("not an image\n")
    code, _, err = run_cli(["calibrate", "chessboard", *board_images[:3], str(fake),
                            "--pattern", "9x6", "--square-m", "0.025"], capsys)
    assert_one_line_error(code, err, 2, "notes.png: not an image")
    code, _, err = run_cli(["calibrate", "chessboard", str(tmp_path / "missing.png"),
                            "--pattern", "9x6", "--square-m", "0.025"], capsys)
    assert_one_line_error(code, err, 2, "missing.png: cannot read")


def test_chessboard_no_board_found_is_refused(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    paths = []
    for i in range(3):
        p = tmp_path / f"grey{i}.png"
        cv2.imwrite(str(p), np.full((120, 160), 90 + 30 * i, np.uint8))
        paths.append(str(p))
    code, _, err = run_cli(["calibrate", "chessboard", *paths, "--pattern", "9x6",
                            "--square-m", "0.025"], capsys)
    assert code == 3
    assert err.strip().splitlines()[-1].startswith("avloc calibrate: error: chessboard found "
                                                   "in 0 of 3 images")


def test_chessboard_poor_calibration_is_refused_and_nothing_written(
        board_images: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_yaml = tmp_path / "camera.yaml"
    code, _, err = run_cli(["calibrate", "chessboard", *board_images, "--pattern", "9x6",
                            "--square-m", "0.025", "--max-rms-px", "0.001", "--out",
                            str(out_yaml)], capsys)
    assert_one_line_error(code, err, 3, "RMS reprojection error")
    assert not out_yaml.exists()


def test_chessboard_mixed_image_sizes_refused(board_images: list[str], tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((240, 320), np.uint8))
    code, _, err = run_cli(["calibrate", "chessboard", board_images[0], str(small),
                            "--pattern", "9x6", "--square-m", "0.025"], capsys)
    assert_one_line_error(code, err, 2, "one calibration needs one image size")


# ---------------------------------------------------------------------------- focal


def test_focal_from_sizes_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(["calibrate", "focal", "--size-m", "1.0", "--distance-m", "20",
                              "--size-px", "48.1", "48.3", "48.6", "--pixel-pitch-um", "5.6",
                              "--sigma-distance-m", "0.1", "--json"], capsys)
    assert code == 0, err
    res = json.loads(out)
    assert res["focal_px"] == pytest.approx(20 * (48.1 + 48.3 + 48.6) / 3)
    assert res["focal_mm"] == pytest.approx(res["focal_px"] * 5.6e-3)
    assert res["n_shots"] == 3 and res["sigma_px"] > res["sigma_systematic_px"] > 0
    code, out, _ = run_cli(["calibrate", "focal", "--size-m", "1.0", "--distance-m", "20",
                            "--size-px", "48.4"], capsys)
    assert code == 0 and out.startswith("focal length 968.00 +/- 0.00 px")


@pytest.mark.parametrize("extra, fragment", [
    ([], "no shots"),
    (["x.png", "--size-px", "48"], "either --size-px or IMAGE"),
    (["--size-px", "-3"], "argument --size-px: the value must be a finite number > 0"),
])
def test_focal_bad_arguments(extra: list[str], fragment: str,
                             capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(["calibrate", "focal", "--size-m", "1", "--distance-m", "20", *extra],
                           capsys)
    assert_one_line_error(code, err, 2, fragment)


def test_focal_from_rendered_images_through_the_detector(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """IMAGE files -> vision.detect -> eq. 5.1: the CLI measures each image with the detector
    and averages exactly as focal_from_known_object does on those sizes."""
    from tools.calibrate import detect_diameter_px
    from vision.calibration import focal_from_known_object

    cam = CameraModel.from_focal_mm(5.42, 5.6, 640, 480)
    paths, sizes = [], []
    for seed in range(3):
        pose, placement = facing_target(20.0)
        frame = render_scene(cam, pose, placement, rng=np.random.default_rng(seed))
        path = tmp_path / f"target{seed}.png"
        cv2.imwrite(str(path), frame.image)
        paths.append(str(path))
        sizes.append(detect_diameter_px(frame.image))
    if None in sizes:
        pytest.fail(f"detector missed the 20 m target in a clean frame: {sizes}")
    code, out, err = run_cli(["calibrate", "focal", "--size-m", "1", "--distance-m", "20",
                              "--pixel-pitch-um", "5.6", "--json", *paths], capsys)
    assert code == 0, err
    res = json.loads(out)
    assert res["size_px"] == pytest.approx(sizes)
    assert res["focal_px"] == pytest.approx(focal_from_known_object(sizes, 1.0, 20.0).focal_px)
    assert res["focal_px"] == pytest.approx(cam.fx, rel=0.01)
    blank = tmp_path / "empty.png"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    code, _, err = run_cli(["calibrate", "focal", "--size-m", "1", "--distance-m", "20",
                            str(blank)], capsys)
    assert_one_line_error(code, err, 2, "empty.png: target not found")


def test_focal_unreadable_image(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fake = tmp_path / "shot.jpg"
    fake.write_bytes(b"\x00\x01garbage")
    code, _, err = run_cli(["calibrate", "focal", "--size-m", "1", "--distance-m", "20",
                            str(fake)], capsys)
    assert_one_line_error(code, err, 2, "shot.jpg")


# ---------------------------------------------------------------------------- dlt

MOUNT = CameraMount(forward_m=0.3, left_m=0.05, up_m=1.4, yaw_deg=-4.0, pitch_deg=-8.0,
                    roll_deg=1.0)
ROBOT = {"easting_m": 12.0, "northing_m": -3.0, "heading_deg": 300.0}


def _markers(n: int = 14, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pose = camera_pose(ROBOT["easting_m"], ROBOT["northing_m"], ROBOT["heading_deg"], MOUNT)
    cam = CameraModel.from_focal_mm(5.42, 5.6, 640, 480)
    pts_cam = np.column_stack((rng.uniform(-2, 2, n), rng.uniform(-1.2, 1.2, n),
                               rng.uniform(5, 12, n)))
    world = pts_cam @ pose.r_world_camera.T + pose.center_enu_m
    pixels = cam.project(pose.to_camera(world)) + rng.normal(0, 0.2, (n, 2))
    return world, pixels


def _write_csv(path: Path, world: np.ndarray, pixels: np.ndarray) -> None:
    rows = ["# surveyed markers, local ENU metres; pixels clicked", "name,u,v,x,y,z"]
    rows += [f"m{i},{u},{v},{x},{y},{z}" for i, ((x, y, z), (u, v)) in
             enumerate(zip(world, pixels, strict=True))]
    path.write_text("\n".join(rows) + "\n")


def test_dlt_json_with_robot_pose_gives_mount(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    world, pixels = _markers()
    points = [{"x": x, "y": y, "z": z, "u": u, "v": v} for (x, y, z), (u, v) in
              zip(world.tolist(), pixels.tolist(), strict=True)]
    src = tmp_path / "markers.json"
    src.write_text(json.dumps({"points": points, "robot_pose": ROBOT}))
    out_yaml = tmp_path / "mount.yaml"
    code, out, err = run_cli(["calibrate", "dlt", str(src), "--fix-skew", "--json", "--out",
                              str(out_yaml)], capsys)
    assert code == 0, err
    res = json.loads(out)
    assert res["n_points"] == 14 and res["rms_px"] < 0.5 and res["skew"] == 0.0
    assert res["fx"] == pytest.approx(967.86, rel=0.02)
    m = res["mount"]
    assert abs(m["forward_m"] - MOUNT.forward_m) < 0.1 and abs(m["up_m"] - MOUNT.up_m) < 0.1
    assert abs(m["pitch_deg"] - MOUNT.pitch_deg) < 1.0 and abs(m["yaw_deg"] - MOUNT.yaw_deg) < 1.0
    assert len(res["residuals_px"]) == 14 and len(res["dlt_parameters"]) == 11
    mount = load_mount(out_yaml)
    assert mount.pitch_deg == pytest.approx(m["pitch_deg"])


def test_dlt_json_bare_list_utm_markers_and_local_origin(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Markers surveyed in UTM with heights above sea level (reference_up_m = the robot's
    ground height), or in a local frame about origin_en with the robot pose in UTM: the
    same mount either way."""
    world, pixels = _markers()
    origin, up0 = (500000.0, 4100000.0), 87.5

    def as_points(w: np.ndarray) -> list[dict]:
        return [dict(zip("xyzuv", [*xyz, *uv], strict=True))
                for xyz, uv in zip(w.tolist(), pixels.tolist(), strict=True)]

    robot_utm = {**ROBOT, "easting_m": ROBOT["easting_m"] + origin[0],
                 "northing_m": ROBOT["northing_m"] + origin[1]}
    utm_world = world + [origin[0], origin[1], up0]
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(as_points(utm_world)))
    code, out, err = run_cli(["calibrate", "dlt", str(bare), "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["camera_center_m"][1] > 4e6 and json.loads(out)["mount"] is None
    utm = tmp_path / "utm.json"
    utm.write_text(json.dumps({"points": as_points(utm_world), "robot_pose": robot_utm,
                               "reference_up_m": up0}))
    local = tmp_path / "local.json"
    local.write_text(json.dumps({"points": as_points(world), "robot_pose": robot_utm,
                                 "origin_en": list(origin)}))
    mounts = []
    for src in (utm, local):
        code, out, err = run_cli(["calibrate", "dlt", str(src), "--json", "--fix-skew"], capsys)
        assert code == 0, err
        mounts.append(json.loads(out)["mount"])
    for name in ("forward_m", "left_m", "up_m", "yaw_deg", "pitch_deg", "roll_deg"):
        assert mounts[0][name] == pytest.approx(mounts[1][name], abs=1e-5), name
        assert abs(mounts[0][name] - getattr(MOUNT, name)) < (0.1 if name[-1] == "m" else 1.0)


def test_dlt_csv_and_robot_pose_options(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    world, pixels = _markers()
    src = tmp_path / "markers.csv"
    _write_csv(src, world, pixels)
    src.write_bytes(b"\xef\xbb\xbf" + src.read_bytes())  # a spreadsheet's byte-order mark
    code, out, err = run_cli(["calibrate", "dlt", str(src), "--json"], capsys)
    assert code == 0, err
    res = json.loads(out)
    assert res["mount"] is None and set(res["residuals_px"]) == {f"m{i}" for i in range(14)}
    code, out, err = run_cli(["calibrate", "dlt", str(src), "--robot-easting-m", "12",
                              "--robot-northing-m", "-3", "--robot-heading-deg", "300"], capsys)
    assert code == 0, err
    assert "mount: forward_m 0.3" in out and "1-sigma: fx" in out


def test_dlt_known_intrinsics_and_robot_pose_sigmas(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    world, pixels = _markers()
    src = tmp_path / "markers.csv"
    _write_csv(src, world, pixels)
    cam_yaml = tmp_path / "camera.yaml"
    cam = CameraModel.from_focal_mm(5.42, 5.6, 640, 480)
    cam_yaml.write_text(f"camera:\n  fx: {cam.fx}\n  fy: {cam.fy}\n  cx: {cam.cx}\n"
                        f"  cy: {cam.cy}\n  width: 640\n  height: 480\n")
    pose = ["--robot-easting-m", "12", "--robot-northing-m", "-3", "--robot-heading-deg", "300"]
    code, out, err = run_cli(["calibrate", "dlt", str(src), "--camera", str(cam_yaml),
                              "--known-intrinsics", "--json", *pose], capsys)
    assert code == 0, err
    pnp = json.loads(out)
    assert pnp["method"] == "pnp" and pnp["fx"] == cam.fx and pnp["sigma"]["fx"] == 0.0
    code, out, _ = run_cli(["calibrate", "dlt", str(src), "--fix-skew", "--json", *pose], capsys)
    dlt = json.loads(out)
    # fixing the intrinsics pins the attitude far better (0.2 px noise, 14 markers 5-12 m)
    assert pnp["mount_sigma"]["pitch_deg"] < dlt["mount_sigma"]["pitch_deg"] / 5
    assert abs(pnp["mount"]["pitch_deg"] - MOUNT.pitch_deg) < 4 * pnp["mount_sigma"]["pitch_deg"]
    # the robot's own position and heading uncertainty reach the mount
    code, out, _ = run_cli(["calibrate", "dlt", str(src), "--camera", str(cam_yaml),
                            "--known-intrinsics", "--json", *pose, "--sigma-robot-position-m",
                            "0.05", "--sigma-robot-heading-deg", "0.5"], capsys)
    noisy = json.loads(out)
    assert noisy["mount_sigma"]["forward_m"] > 0.04
    assert noisy["mount_sigma"]["yaw_deg"] == pytest.approx(
        math.hypot(0.5, pnp["mount_sigma"]["yaw_deg"]), rel=0.05)
    code, _, err = run_cli(["calibrate", "dlt", str(src), "--known-intrinsics"], capsys)
    assert_one_line_error(code, err, 2, "--known-intrinsics needs --camera")


def test_dlt_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    world, pixels = _markers()
    cases = []
    bad_header = tmp_path / "header.csv"
    bad_header.write_text("x,y,z,u\n1,2,3,4\n")
    cases.append((bad_header, 2, "lacks column(s) v"))
    bad_number = tmp_path / "number.csv"
    _write_csv(bad_number, world, pixels)
    bad_number.write_text(bad_number.read_text().replace(f"{pixels[3, 0]}", "12,5"))
    cases.append((bad_number, 2, "data row 5: 7 fields"))
    not_number = tmp_path / "nan.csv"
    _write_csv(not_number, world, pixels)
    not_number.write_text(not_number.read_text().replace(f"{world[2, 1]}", "north"))
    cases.append((not_number, 2, "data row 4: y: not a number"))
    bad_json = tmp_path / "syntax.json"
    bad_json.write_text('{"points": [1, 2,')
    cases.append((bad_json, 2, "invalid JSON"))
    missing = tmp_path / "missing.json"
    missing.write_text(json.dumps({"points": [{"x": 1, "y": 2, "z": 3, "u": 4}]}))
    cases.append((missing, 2, "points[0].v"))
    extra = tmp_path / "extra.json"
    extra.write_text(json.dumps({"points": [], "robot": {}}))
    cases.append((extra, 2, "robot"))
    few = tmp_path / "few.csv"
    _write_csv(few, world[:5], pixels[:5])
    cases.append((few, 3, "at least 6 control points"))
    flat = tmp_path / "flat.csv"
    flat_world = world.copy()
    flat_world[:, 2] = 0.0
    _write_csv(flat, flat_world, pixels)
    cases.append((flat, 3, "coplanar"))
    wrong_ext = tmp_path / "points.txt"
    wrong_ext.write_text("x,y,z,u,v\n")
    cases.append((wrong_ext, 2, ".json or .csv"))
    cases.append((tmp_path / "absent.csv", 2, "cannot read"))
    for path, expected, fragment in cases:
        code, _, err = run_cli(["calibrate", "dlt", str(path)], capsys)
        assert_one_line_error(code, err, expected, fragment)


def test_dlt_mismatched_point_is_refused_and_named(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    world, pixels = _markers()
    pixels[6] += [40.0, -25.0]  # one marker clicked in the wrong place
    src = tmp_path / "markers.csv"
    _write_csv(src, world, pixels)
    code, _, err = run_cli(["calibrate", "dlt", str(src)], capsys)
    assert_one_line_error(code, err, 3, "exceeds 3.0 px")


def test_dlt_out_needs_a_robot_pose(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    world, pixels = _markers()
    src = tmp_path / "markers.csv"
    _write_csv(src, world, pixels)
    code, _, err = run_cli(["calibrate", "dlt", str(src), "--out", str(tmp_path / "m.yaml"),
                            "--robot-easting-m", "1"], capsys)
    assert_one_line_error(code, err, 2, "needs all of")
    code, _, err = run_cli(["calibrate", "dlt", str(src), "--out", str(tmp_path / "m.yaml")],
                           capsys)
    assert_one_line_error(code, err, 2, "needs the robot pose")
