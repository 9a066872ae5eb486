"""`avloc locate`: JSON in, JSON out; exit 0 / 2 (malformed) / 3 (degenerate); batches."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tools import cli
from vision.camera import CameraModel
from vision.locate import UtmSpec, synthetic_problem
from vision.pose import CameraMount

REPO = Path(__file__).resolve().parents[2]
CAMERA = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480)


def good_problem(utm: bool = True) -> dict:
    return synthetic_problem(CAMERA, [6.0, 21.0, 0.3], [(0.0, 0.0, 15.0), (8.0, 0.0, -5.0)],
                             mount=CameraMount(up_m=1.5), origin_en=(549_790.0, 4_118_680.0),
                             utm=UtmSpec(zone=17) if utm else None)


def degenerate_problem() -> dict:
    data = good_problem()
    for v in data["views"]:
        v["heading_deg"] = 0.0
        v["pixel"] = [319.5, 239.5]
    return data


def run_cli(tmp_path: Path, capsys, content: str, *args: str) -> tuple[int, str, str]:
    path = tmp_path / "problem.json"
    path.write_text(content, encoding="utf-8")
    code = cli.main(["locate", str(path), *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_single_problem_json(tmp_path, capsys) -> None:
    code, out, err = run_cli(tmp_path, capsys, json.dumps(good_problem()))
    assert code == 0, err
    result = json.loads(out)
    for key in ("easting", "northing", "up", "covariance_enu", "ellipse_95", "ranges_m",
                "range_sigma_m", "triangulation_angle_deg", "reprojection_rms_px",
                "latitude", "longitude", "covariance_method"):
        assert key in result
    assert result["easting"] == pytest.approx(549_796.0, abs=1e-6)
    assert result["northing"] == pytest.approx(4_118_701.0, abs=1e-6)
    assert len(result["covariance_enu"]) == 3 and len(result["ranges_m"]) == 2
    assert set(result["ellipse_95"]) == {"semi_major_m", "semi_minor_m", "orientation_deg"}


def test_text_format(tmp_path, capsys) -> None:
    code, out, _ = run_cli(tmp_path, capsys, json.dumps(good_problem()), "--format", "text")
    assert code == 0
    assert "95 % ellipse" in out and "lat " in out and "UTM 17N" in out
    assert "549796.000" in out


def test_shipped_examples(capsys) -> None:
    assert cli.main(["locate", str(REPO / "examples" / "locate_demo.json")]) == 0
    assert json.loads(capsys.readouterr().out)["covariance_method"] == "linear"
    code = cli.main(["locate", str(REPO / "examples" / "locate_batch.json")])
    out = json.loads(capsys.readouterr().out)
    assert code == 3 and len(out) == 3
    assert "error" in out[1] and "easting" in out[0] and "easting" in out[2]


def test_stdin(tmp_path) -> None:
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "locate", "-"], cwd=REPO,
                          input=json.dumps(good_problem()), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["northing"] == pytest.approx(4_118_701.0, abs=1e-6)


def _bad(mutate) -> str:
    data = good_problem()
    mutate(data)
    return json.dumps(data)


BAD_INPUTS = {
    "bad_json": ('{"camera": {"fx": 968,\n  "fy": }', r"invalid JSON at line 2, column 9"),
    "not_an_object": ("42", r"expected a problem object"),
    "missing_field": (_bad(lambda d: d["views"][0].pop("heading_deg")),
                      r"views\[0\]\.heading_deg: Field required"),
    "non_numeric": (_bad(lambda d: d["views"][1].__setitem__("easting", "east")),
                    r"views\[1\]\.easting"),
    "nan": (_bad(lambda d: d["views"][1].__setitem__("northing", "NaN")).replace('"NaN"',
                                                                               "NaN"),
            r"views\[1\]\.northing: Input should be a finite number"),
    "zero_focal": (_bad(lambda d: d["camera"].__setitem__("fx", 0)), r"camera\.fx"),
    "negative_focal": (_bad(lambda d: d["camera"].__setitem__("fy", -1.0)), r"camera\.fy"),
    "pixel_outside": (_bad(lambda d: d["views"][1].__setitem__("pixel", [5000.0, 10.0])),
                      r"views\[1\]\.pixel: .* outside the 640x480 image"),
    "one_view": (_bad(lambda d: d.__setitem__("views", d["views"][:1])),
                 r"views: need at least 2 views"),
    "bad_sigma": (_bad(lambda d: d["sigma"].__setitem__("heading_deg", -0.1)),
                  r"sigma\.heading_deg"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_malformed_input_exits_2_with_one_line(tmp_path, capsys, case: str) -> None:
    content, pattern = BAD_INPUTS[case]
    code, out, err = run_cli(tmp_path, capsys, content)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert re.search(pattern, lines[0]), lines[0]
    assert "problem.json" in lines[0]


def test_missing_file_exits_2(tmp_path, capsys) -> None:
    code = cli.main(["locate", str(tmp_path / "nope.json")])
    err = capsys.readouterr().err
    assert code == 2 and "nope.json: cannot read" in err


def test_degenerate_exits_3(tmp_path, capsys) -> None:
    code, out, err = run_cli(tmp_path, capsys, json.dumps(degenerate_problem()))
    assert code == 3 and out == ""
    assert len(err.strip().splitlines()) == 1 and "parallel" in err
    assert "problem.json: triangulation" in err


def test_batch_all_ok_in_order(tmp_path, capsys) -> None:
    problems = [good_problem(), good_problem(utm=False)]
    problems[1]["views"][0]["easting"] += 1.0
    code, out, _ = run_cli(tmp_path, capsys, json.dumps(problems))
    results = json.loads(out)
    assert code == 0 and len(results) == 2
    assert "latitude" in results[0] and "latitude" not in results[1]
    assert results[0]["easting"] != results[1]["easting"]


def test_batch_with_failures(tmp_path, capsys) -> None:
    bad = good_problem()
    bad["views"][0]["pixel"] = ["x", 1]
    problems = [good_problem(), bad, degenerate_problem(), good_problem(), 7]
    code, out, err = run_cli(tmp_path, capsys, json.dumps(problems))
    results = json.loads(out)
    assert len(results) == 5
    assert "easting" in results[0] and "easting" in results[3]
    assert set(results[1]) == {"error"} and "[1]: views[0].pixel[0]" in results[1]["error"]
    assert set(results[2]) == {"error"} and "parallel" in results[2]["error"]
    assert results[2]["error"].startswith(str(tmp_path / "problem.json") + "[2]: ")
    assert set(results[4]) == {"error"}
    assert code == 2                       # a malformed problem outranks a degenerate one
    assert "3 of 5 problems failed" in err


def test_batch_only_degenerate_failures_exits_3(tmp_path, capsys) -> None:
    code, out, _ = run_cli(tmp_path, capsys, json.dumps([good_problem(),
                                                         degenerate_problem()]))
    assert code == 3 and len(json.loads(out)) == 2


def test_batch_text(tmp_path, capsys) -> None:
    code, out, _ = run_cli(tmp_path, capsys, json.dumps([good_problem(),
                                                         degenerate_problem()]),
                           "--format", "text")
    assert code == 3
    assert "problem 0:" in out and "problem 1: error:" in out


def test_empty_batch(tmp_path, capsys) -> None:
    code, out, _ = run_cli(tmp_path, capsys, "[]")
    assert code == 0 and json.loads(out) == []


def test_sigma_defaults_come_from_sensor_config(tmp_path, capsys) -> None:
    explicit = good_problem()
    explicit["sigma"] = {"position_m": 2.0, "heading_deg": 1.0, "pixel": 3.0}
    code, out, _ = run_cli(tmp_path, capsys, json.dumps(explicit))
    expect = json.loads(out)
    sensors = tmp_path / "sensors.yaml"
    sensors.write_text("sensors:\n  gps: {sigma_position_m: 2.0}\n"
                       "  compass: {sigma_heading_deg: 1.0}\n"
                       "  camera: {sigma_pixel_px: 3.0}\n", encoding="utf-8")
    implicit = good_problem()
    del implicit["sigma"]
    code, out, _ = run_cli(tmp_path, capsys, json.dumps(implicit), "--sensors", str(sensors))
    assert code == 0
    assert json.loads(out)["covariance_enu"] == expect["covariance_enu"]
    # partial sigma: given fields win, the others come from the file
    partial = good_problem()
    partial["sigma"] = {"pixel": 3.0}
    code, out, _ = run_cli(tmp_path, capsys, json.dumps(partial), "--sensors", str(sensors))
    assert json.loads(out)["covariance_enu"] == expect["covariance_enu"]
    # the shipped defaults equal the thesis's sigmas written out
    shipped = good_problem()
    del shipped["sigma"]
    code, out, _ = run_cli(tmp_path, capsys, json.dumps(shipped))
    written = good_problem()
    written["sigma"] = {"position_m": 0.5, "heading_deg": 0.25, "pixel": 0.5}
    code2, out2, _ = run_cli(tmp_path, capsys, json.dumps(written))
    assert code == code2 == 0
    assert json.loads(out)["covariance_enu"] == json.loads(out2)["covariance_enu"]


def test_bad_sensor_config_exits_2(tmp_path, capsys) -> None:
    sensors = tmp_path / "sensors.yaml"
    sensors.write_text("sensors:\n  gps: {sigma_position_m: -1}\n", encoding="utf-8")
    code, _, err = run_cli(tmp_path, capsys, json.dumps(good_problem()), "--sensors",
                           str(sensors))
    assert code == 2 and "gps.sigma_position_m" in err
