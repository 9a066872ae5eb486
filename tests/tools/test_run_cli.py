"""`avloc run`: the command line, its files, its errors and its signals."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest

from tests.tools.run_process import start_run, stop, wait_for_progress
from tools import cli

ROOT = Path(__file__).resolve().parents[2]
LOCATE_KEYS = ("easting", "northing", "up", "latitude", "longitude", "covariance_enu",
               "ellipse_95", "ranges_m", "range_sigma_m", "triangulation_angle_deg",
               "reprojection_rms_px", "covariance_method")


def test_run_sim_json_writes_the_report(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    code = cli.main(["run", "--sim", "--json", "--seed", "7", "--target-east", "-3",
                     "--target-north", "18", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert captured.err == ""  # quiet with --json
    result = json.loads(captured.out)
    for key in LOCATE_KEYS + ("views", "run_dir", "truth", "error_m"):
        assert key in result, key
    assert result["run_dir"] == str(out)
    assert result["truth"]["northing"] - result["northing"] == pytest.approx(0.0, abs=3.0)
    stored = json.loads((out / "result.json").read_text())
    assert stored["easting"] == result["easting"]
    geo = json.loads((out / "target.geojson").read_text())
    kinds = [f["geometry"]["type"] for f in geo["features"]]
    assert kinds[:2] == ["Point", "Polygon"]
    ring = geo["features"][1]["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) > 20
    lon, lat = geo["features"][0]["geometry"]["coordinates"]
    assert lat == pytest.approx(result["latitude"]) and lon == pytest.approx(result["longitude"])
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(list((out / "captures").glob("*.png"))) == result["captures"]


def test_a_bad_config_field_fails_at_start_naming_it(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "mission.yaml"
    bad.write_text("mission:\n  baseline:\n    max_leg_m: -3\n")
    code = cli.main(["run", "--sim", str(bad), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2
    assert str(bad) in err and "baseline.max_leg_m" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_a_bad_file_in_the_config_dir_is_named(tmp_path: Path, capsys) -> None:
    (tmp_path / "nav.yaml").write_text("nav:\n  source: sonar\n")
    code = cli.main(["run", "--sim", "--config-dir", str(tmp_path), "--out",
                     str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and "nav.yaml" in err and "source" in err


def test_an_unknown_set_key_is_refused(capsys) -> None:
    assert cli.main(["run", "--sim", "--set", "nav.sorce=ekf"]) == 2
    assert "nav.sorce" in capsys.readouterr().err


def test_no_backend_is_an_error(capsys) -> None:
    assert cli.main(["run"]) == 2
    assert "--sim" in capsys.readouterr().err


def test_sigterm_stops_the_mission_and_still_reports(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = start_run(["--sim", "--realtime"], out)
    try:
        # start-up alone takes a minute at load 20
        seen = wait_for_progress(proc, " drive:", timeout_s=300.0)
        assert " drive:" in seen, seen
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        stop(proc)
    assert proc.returncode == 143, stderr
    result = json.loads((out / "result.json").read_text())
    assert result["status"] == "interrupted"
    assert "signal 15" in result["reason"]
    assert result["last_command"] == [0.0, 0.0]
