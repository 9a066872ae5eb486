"""`avloc bench nav --quick`: runs, prints one JSON object with the documented keys."""

from __future__ import annotations

import contextlib
import io
import json
import math

import pytest

from tools import cli
from tools.bench_nav import SQUARE, _overshoot_deg, run_route, summarise

ROW_KEYS = {"route", "source", "slip", "finished", "arrival_error_m", "cross_track_rms_m",
            "final_error_m", "heading_overshoot_deg", "time_to_finish_s"}


@pytest.fixture(scope="module")
def quick_payload(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("bench")
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = cli.main(["bench", "nav", "--quick", "--json", "--out", str(out_dir)])
    assert code == 0
    return json.loads(buffer.getvalue()), out_dir


def test_quick_json_has_the_required_keys(quick_payload):
    payload, _ = quick_payload
    for key in ("rows", "ekf_predict_us", "ekf_update_us", "nees_position_mean",
                "nees_heading_mean", "nees_position_band95", "nees_heading_band95",
                "ekf_cpu_fraction_50hz", "sim_step_us", "sim_realtime_factor"):
        assert key in payload
    rows = payload["rows"]
    assert {r["source"] for r in rows} == {"encoders", "gps_compass", "ekf"}
    for row in rows:
        assert ROW_KEYS <= row.keys()
        assert row["route"] == "square_6m" and row["slip"] == "low"
    assert payload["ekf_predict_us"] > 0 and payload["ekf_update_us"] > 0
    low, high = payload["nees_position_band95"]
    assert 0 < low < 2 < high
    assert math.isfinite(payload["nees_position_mean"]) and payload["nees_heading_mean"] > 0
    dr = payload["dead_reckoning_rows"]  # the terrain's scale prior, and none (0)
    assert [r["sigma_odometry_scale"] for r in dr] == [0.03, 0.0]
    for r in dr:
        assert r["runs"] == 3 and r["nees_position_mean"] > 0 and 0 <= r["position_inside_95"] <= 1


def test_quick_square_is_finished_by_every_source(quick_payload):
    payload, _ = quick_payload
    for row in payload["rows"]:
        assert row["finished"] and row["waypoints_reached"] == 4
        assert row["arrival_error_m"] < 3.0  # 1 m radius + navigation error


def test_report_files_written(quick_payload):
    _, out_dir = quick_payload
    assert (out_dir / "nav.md").read_text(encoding="utf-8").count("| square_6m") == 3
    assert json.loads((out_dir / "nav.json").read_text(encoding="utf-8"))["rows"]


def test_bad_option_is_a_one_line_error(capsys):
    assert cli.main(["bench", "nav", "--quick", "--nees-runs", "0"]) == 2
    err = capsys.readouterr().err
    assert "--nees-runs" in err and len(err.strip().splitlines()) == 1


def test_truth_closed_loop_metrics_without_slip():
    """Encoders without slip are the truth: final error ~0, arrival error = the radius."""
    trace = run_route(SQUARE, "encoders", "none", seed=3)
    row = summarise("square_6m", SQUARE, "encoders", "none", trace, 1.0)
    assert row["finished"] and row["final_error_m"] < 1e-3
    assert row["arrival_error_m"] == pytest.approx(1.0, abs=0.02)


def test_overshoot_counts_only_the_swing_past_the_target():
    legs = [0] * 6
    far = [10.0] * 6
    assert _overshoot_deg([40.0, 20.0, 5.0, -3.0, -1.0, 0.0], far, legs, 1, 1.0) == 3.0
    assert _overshoot_deg([40.0, 20.0, 5.0, 1.0, 0.5, 0.2], far, legs, 1, 1.0) == 0.0
    # a one-tick spike is removed by the median filter
    assert _overshoot_deg([40.0, 20.0, 0.0, -50.0, 0.0, 0.0], far, legs, 1, 1.0,
                          median_of=3) == 0.0
