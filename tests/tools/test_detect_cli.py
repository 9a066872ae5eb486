"""`avloc detect`: JSON output, per-file errors, annotation."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tools import cli
from vision.camera import CameraModel
from vision.render import SceneOptions, facing_target, render_scene

CAM = CameraModel.from_focal_mm(5.4, 5.6, 640, 480)


@pytest.fixture(scope="module")
def images(tmp_path_factory) -> dict[str, object]:
    d = tmp_path_factory.mktemp("imgs")
    pose, placement = facing_target(30.0, 20.0, center_up_m=0.7, roll_deg=15.0)
    frame = render_scene(CAM, pose, placement, SceneOptions(plain_discs=1),
                         np.random.default_rng(0))
    target = d / "target.png"
    cv2.imwrite(str(target), frame.image)
    colour = d / "target_colour.jpg"
    cv2.imwrite(str(colour), cv2.cvtColor(frame.image, cv2.COLOR_GRAY2BGR),
                [cv2.IMWRITE_JPEG_QUALITY, 95])
    empty = d / "empty.png"
    cv2.imwrite(str(empty), render_scene(CAM, pose, None, SceneOptions(plain_discs=2),
                                         np.random.default_rng(1)).image)
    bad = d / "notes.png"
    bad.write_text("this is not an image", encoding="utf-8")
    return {"target": target, "colour": colour, "empty": empty, "bad": bad,
            "truth": frame.truth, "missing": d / "missing.png"}


def run(capsys, *args) -> tuple[int, str, str]:
    code = cli.main(["detect", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_result_per_image(images, capsys) -> None:
    code, out, err = run(capsys, images["target"], images["colour"], images["empty"], "--json")
    assert code == 0 and err == ""
    res = json.loads(out)
    assert [r["image"] for r in res] == [str(images["target"]), str(images["colour"]),
                                         str(images["empty"])]
    truth = images["truth"]
    for r in res[:2]:
        assert r["found"] is True
        assert np.hypot(*(np.array(r["center_px"]) - truth.center_px)) < 0.3
        assert r["diameter_px"] == pytest.approx(truth.diameter_px, rel=0.05)
        assert 0.7 < r["score"] <= 1.0 and len(r["bbox"]) == 4
    assert res[2]["found"] is False and "center_px" not in res[2]


def test_unreadable_files_are_reported_and_the_rest_processed(images, capsys) -> None:
    code, out, err = run(capsys, images["bad"], images["target"], images["missing"], "--json")
    assert code == 2
    res = json.loads(out)
    assert len(res) == 3
    assert res[0]["found"] is False and "not an image" in res[0]["error"]
    assert res[1]["found"] is True
    assert "cannot read" in res[2]["error"]
    assert str(images["bad"]) in err and str(images["missing"]) in err
    assert "Traceback" not in err


def test_human_output(images, capsys) -> None:
    code, out, _ = run(capsys, images["target"], images["empty"], images["bad"])
    lines = out.strip().splitlines()
    assert code == 2 and len(lines) == 3
    assert "found at" in lines[0] and "not found" in lines[1] and "error" in lines[2]


def test_annotate_writes_each_image(images, capsys, tmp_path) -> None:
    out_dir = tmp_path / "ann"
    code, out, _ = run(capsys, images["target"], images["empty"], "--annotate", out_dir,
                       "--json")
    assert code == 0
    res = json.loads(out)
    for r in res:
        img = cv2.imread(r["annotated"], cv2.IMREAD_COLOR)
        assert img is not None and img.shape == (480, 640, 3)
    drawn = cv2.imread(res[0]["annotated"], cv2.IMREAD_COLOR)
    plain = cv2.imread(str(images["target"]), cv2.IMREAD_COLOR)
    changed = np.any(drawn != plain, axis=2)
    ys, xs = np.nonzero(changed)
    assert changed.sum() > 50  # the ellipse, cross and box were drawn near the target
    assert abs(np.median(xs) - images["truth"].center_px[0]) < 30


def test_hough_option_and_roi(images, capsys) -> None:
    code, out, _ = run(capsys, images["target"], "--detector", "hough", "--json")
    assert code == 0 and json.loads(out)[0]["detector"] == "hough"
    x0, y0, x1, y1 = images["truth"].bbox
    code, out, _ = run(capsys, images["target"], "--json", "--roi",
                       f"{x0 - 10},{y0 - 10},{x1 + 10},{y1 + 10}",
                       "--expected-diameter", str(images["truth"].diameter_px))
    assert code == 0 and json.loads(out)[0]["found"] is True


@pytest.mark.parametrize("args,msg", [(("--roi", "1,2,3"), "--roi"),
                                      (("--roi", "10,10,5,20"), "--roi"),
                                      (("--expected-diameter", "-3"), "expected-diameter")])
def test_bad_options_are_one_line_errors(images, capsys, args, msg) -> None:
    code, out, err = run(capsys, images["target"], *args)
    assert code == 2 and msg in err and len(err.strip().splitlines()) == 1


def test_bad_config_file(images, capsys, tmp_path: Path) -> None:
    cfg = tmp_path / "detect.yaml"
    cfg.write_text("detect:\n  detector: sift\n", encoding="utf-8")
    code, _, err = run(capsys, images["target"], "--config", cfg)
    assert code == 2 and "detect.yaml" in err and "detector" in err
