"""`avloc replay`: reproduces runs from their MCAP logs, --set shows the difference,
damaged logs replay up to the damage, a SIGKILLed run's partial log still replays, many
runs in parallel, and the committed reference run still reproduces."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tools import cli

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "tests" / "data" / "reference_run"


@pytest.fixture(scope="module")
def logged_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("runs") / "run"
    assert cli.main(["run", "--sim", "--json", "--seed", "21", "--target-east", "2",
                     "--target-north", "14", "--set", "mission.report.plot=false",
                     "--out", str(run)]) == 0
    return run


def test_replay_reproduces_the_logged_result(logged_run: Path, capsys) -> None:
    capsys.readouterr()
    assert cli.main(["replay", str(logged_run), "--json"]) == 0
    replayed = json.loads(capsys.readouterr().out)
    stored = json.loads((logged_run / "result.json").read_text())
    assert replayed["replay"]["matches"] is True
    assert replayed["replay"]["max_difference"] <= 1e-9
    for key in ("easting", "northing", "up", "views", "error_m"):
        assert replayed[key] == pytest.approx(stored[key], rel=1e-12, abs=1e-9), key
    assert replayed["ellipse_95"] == pytest.approx(stored["ellipse_95"], rel=1e-9)
    assert replayed["truth"] == stored["truth"]
    assert stored["log"]["dropped"] == 0
    # where the replay's time went: the parts add up to its wall time
    r = replayed["replay"]
    parts = r["parts_s"]
    assert set(parts) == {"read", "nav", "detect", "locate"}
    assert all(v >= 0 for v in parts.values()) and parts["nav"] > 0 and parts["detect"] > 0
    assert sum(parts.values()) == pytest.approx(r["wall_s"], rel=1e-9)
    assert r["cpu_s"] > 0


def test_replay_with_set_shows_the_difference(logged_run: Path, capsys) -> None:
    capsys.readouterr()
    assert cli.main(["replay", str(logged_run), "--set", "nav.source=gps_compass"]) == 0
    out = capsys.readouterr().out
    assert "differ" in out and "easting" in out


def test_replay_of_a_truncated_log_names_file_and_offset(logged_run: Path, tmp_path: Path,
                                                         capsys) -> None:
    cut = tmp_path / "cut"
    cut.mkdir()
    data = (logged_run / "log.mcap").read_bytes()
    (cut / "log.mcap").write_bytes(data[: len(data) // 10])
    capsys.readouterr()
    assert cli.main(["replay", str(cut)]) == 2
    err = capsys.readouterr().err
    assert "log.mcap" in err and "byte" in err
    assert len(err.strip().splitlines()) == 1


def test_replay_of_a_log_damaged_after_the_result_warns_and_succeeds(logged_run: Path,
                                                                     tmp_path: Path,
                                                                     capsys) -> None:
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    data = bytearray((logged_run / "log.mcap").read_bytes())
    # the last few kB (after the final locate): the report's states and the summary
    data = data[: len(data) - 3000]
    (damaged / "log.mcap").write_bytes(bytes(data))
    capsys.readouterr()
    code = cli.main(["replay", str(damaged), "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "warning" in captured.err and "damaged" in captured.err
    replayed = json.loads(captured.out)
    assert replayed["replay"]["damage"]
    assert "easting" in replayed


def test_many_runs_in_parallel_give_a_table(logged_run: Path, tmp_path: Path, capsys) -> None:
    twin = tmp_path / "twin"
    shutil.copytree(logged_run, twin)
    capsys.readouterr()
    assert cli.main(["replay", str(logged_run), str(twin), "--workers", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["summary"]["runs"] == 2 and out["summary"]["reproduced"] == 2
    assert out["runs"][0]["easting"] == out["runs"][1]["easting"]


def test_sigkill_mid_run_leaves_a_log_that_replays(tmp_path: Path) -> None:
    run = tmp_path / "killed"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # tolerance never met: after the 2-view locate it drives on to a third view
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "run", "--sim",
                             "--realtime", "8", "--set", "mission.tolerance_m=0.05",
                             "--out", str(run)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300.0  # start-up alone takes a minute at load 20
        seen = ""
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            seen += line
            if "another view" in seen and " drive:" in line:
                break
        assert "another view" in seen, seen
        time.sleep(1.5)  # more than a flush interval after the locate was logged
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (run / "result.json").exists()
    result = subprocess.run([sys.executable, "-m", "tools.cli", "replay", str(run), "--json"],
                            cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "damaged" in result.stderr
    replayed = json.loads(result.stdout)
    assert replayed["views"] == 2
    assert replayed["replay"]["matches"] is True  # the 2-view result as it was logged


@pytest.mark.skipif(not (REFERENCE / "log.mcap").exists(), reason="no reference run")
def test_the_reference_run_reproduces_its_stored_result(capsys) -> None:
    """Regenerate on purpose (when a change is meant to alter results): `make reference-run`."""
    stored = json.loads((REFERENCE / "result.json").read_text())
    capsys.readouterr()
    assert cli.main(["replay", str(REFERENCE), "--json"]) == 0
    replayed = json.loads(capsys.readouterr().out)
    assert replayed["replay"]["matches"] is True
    for key in ("easting", "northing", "up"):
        assert abs(replayed[key] - stored[key]) <= 1e-9, key
    for row, stored_row in zip(replayed["covariance_enu"], stored["covariance_enu"],
                               strict=True):
        assert row == pytest.approx(stored_row, rel=1e-9, abs=1e-12)
