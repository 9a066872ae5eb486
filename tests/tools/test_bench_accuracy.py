"""`avloc bench accuracy`: the thesis's geometry, the rows' contract, the plot."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tools.bench_accuracy as ba
from vision.pose import camera_pose

REQUIRED = ("scenario", "mode", "level", "method", "distance_m", "trials",
            "median_range_error_pct", "p95_range_error_pct", "coverage_95", "nees_mean",
            "rmse_over_crlb")


@pytest.mark.parametrize("distance_m", list(ba.THESIS_CLOSED))
def test_closed_loop_baseline_keeps_the_target_just_inside_the_view(distance_m: float) -> None:
    b = ba.closed_baseline_m(distance_m)
    pc = camera_pose(b, 0.0, 0.0, ba.MOUNT).to_camera(ba._target(distance_m)[None])[0]
    u = ba.CAMERA.project(pc[None])[0][0]
    margin_px = ba.CAMERA.fx * (math.tan(math.atan2(320, ba.CAMERA.fx))
                                - math.tan(math.atan2(320, ba.CAMERA.fx)
                                           - math.radians(ba.FOV_MARGIN_DEG)))
    assert 0.0 < u < margin_px + 1.0     # near the left edge, inside


def test_geometry_rows_contract_and_sanity() -> None:
    rows = ba.geometry_rows((14.9,), (ba.THESIS,), lambda s: tuple(ba.GEOMETRY_METHODS), 24, 3)
    assert {r["method"] for r in rows} == set(ba.GEOMETRY_METHODS)
    by = {r["method"]: r for r in rows}
    for r in rows:
        for key in REQUIRED:
            assert key in r
        assert r["trials"] == 24 and r["valid"] >= 22
        assert r["level"] == "geometry" and r["mode"] == "closed_loop"
    # Known size with 0.3 px diameters at 15 m: far better than two views under compass
    # noise; the thesis formula and locate agree on the plain two-view range.
    assert by["known_size"]["median_range_error_pct"] < 0.3 * by["two_view"][
        "median_range_error_pct"]
    assert by["thesis_two_view"]["median_range_error_pct"] == pytest.approx(
        by["two_view"]["median_range_error_pct"], rel=0.2)
    # RMSE cannot beat the bound by much (24 trials: sampling noise)
    for name in ("joint_pose", "known_size", "fused"):
        assert 0.6 < by[name]["rmse_over_crlb"] < 1.5


def test_score_counts_coverage_and_failures() -> None:
    trials = ba.geometry_trials(20.07, ba.THESIS, 5, seed=1)
    truth = trials[0]
    good = ba.Outcome(truth.target.copy(), np.eye(2), 0.0, 1.0)
    far = ba.Outcome(truth.target + np.array([10.0, 0.0, 0.0]), np.eye(2), 0.0, 1.0)
    row = ba.score([good, far, None, good, good], trials, np.eye(2))
    assert row["valid"] == 4 and row["trials"] == 5
    assert row["coverage_95"] == pytest.approx(0.75)


def test_summary_plot_and_table(tmp_path) -> None:
    rows = ba.geometry_rows((8.4, 20.07), (ba.THESIS,), lambda s: ("two_view", "known_size"),
                           6, 5)
    summary = ba.summarise(rows)
    assert {s["method"] for s in summary} == {"two_view", "known_size"}
    for s in summary:
        assert s["closed_distances"] == 2
        assert s["improvement_over_thesis_8.1pct"] == pytest.approx(
            8.07 / s["mean_median_range_error_pct"])
    png = tmp_path / "a.png"
    ba.plot(rows, png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = ba.render({"rows": rows, "summary": summary, "wall_time_s": 1.0,
                      "geometry_time_s": 1.0})
    assert "thesis_range_error_pct" in text and "Targets" in text
