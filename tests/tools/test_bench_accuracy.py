"""`avloc bench accuracy`: the thesis's geometry, the rows' contract, the plot."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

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


def test_two_view_states_each_fixs_time_and_the_users_receiver_model() -> None:
    """`two_view` gives locate each fix's time and the receiver model its user configures
    (RECEIVER_GPS_MODEL, locate's default when a preset is not named), never the
    simulator's own Sensors fields; the joint-covariance methods carry no times."""
    from dataclasses import replace

    for s in (ba.THESIS, ba.PRESETS[1]):
        other_truth = replace(s, gps_bias_fraction=0.1, gps_tau_s=5.0)
        for truth in (s, other_truth):
            trial = ba.geometry_trials(14.9, truth, 1, seed=1)[0]
            data = ba._problem(trial, [0, 1], False, False)
            assert [v["time_s"] for v in data["views"]] == pytest.approx(trial.times_s[:2])
            assert trial.times_s[1] - trial.times_s[0] == pytest.approx(
                6.0 + ba.closed_baseline_m(14.9) / 0.5)
            model = {k: v for k, v in data["sigma"].items() if k.startswith("position_bias")}
            assert model == ba.RECEIVER_GPS_MODEL.get(s.name, {})
            joint = ba._problem(trial, [0, 1], True, False)
            assert all("time_s" not in v for v in joint["views"])
    assert ba.RECEIVER_GPS_MODEL["single_point_gps"]["position_bias_fraction"] == 0.8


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


def test_next_best_view_adds_views_until_the_ellipse_is_small() -> None:
    rows, table = ba.next_best_view_rows((20.07,), ba.THESIS, 4, seed=3)
    (row,) = rows
    assert row["method"] == "next_best_view" and row["valid"] == 4
    assert 2 < row["views_used_mean"] <= ba.NBV_MAX_VIEWS
    by_k = {t["views"]: t for t in table}
    # Each planned view shrinks the predicted-and-reported ellipse; it stops at the
    # tolerance or the view budget.
    ks = sorted(by_k)
    assert ks[0] == 2 and len(ks) >= 2
    assert by_k[ks[-1]]["median_semi_major_95_m"] < 0.6 * by_k[2]["median_semi_major_95_m"]
    assert row["reached_tolerance"] == 1.0 or row["views_used_max"] == ba.NBV_MAX_VIEWS
    # The same trials' first two views as the geometry rows (views 1-2 of seed 3).
    (two,) = [r for r in ba.geometry_rows((20.07,), (ba.THESIS,), lambda s: ("joint_pose",),
                                          4, 3)]
    assert by_k[2]["median_error_m"] == pytest.approx(two["median_horizontal_error_m"])


def test_next_best_view_rows_do_not_depend_on_the_chunking(monkeypatch) -> None:
    whole = ba.next_best_view_rows((20.07,), ba.THESIS, 5, seed=3)
    monkeypatch.setattr(ba, "NBV_CHUNK", 2)
    assert ba.next_best_view_rows((20.07,), ba.THESIS, 5, seed=3) == whole


# (trials a distance, distances): the quick form at one distance, the long form pooled
# over the five.
NBV_MC_FORMS = [(16, (11.7,)),
                pytest.param(60, tuple(ba.THESIS_CLOSED), marks=pytest.mark.slow)]


@pytest.mark.parametrize(("count", "distances"), NBV_MC_FORMS)
def test_next_best_view_stopped_ellipse_is_honest_on_monte_carlo(
        count: int, distances: tuple[float, ...]) -> None:
    """Stopping when the reported ellipse falls under the tolerance would select trials
    whose ellipse came out small if that ellipse depended on the views' noise (e.g. a
    range under-estimate giving a smaller linearised covariance). The stopped ellipse must
    be the one of the truth (the CRLB at the true target and true poses of the views
    used) and its NEES chi-square with 2 dof."""
    nees, ratio = [], []
    for d_i, d in enumerate(distances):
        outs, used, _ = ba._nbv_job((d, ba.THESIS, 900 + d_i, 0, count))
        for out, tr in zip(outs, used, strict=True):
            assert out is not None
            e = out.point[:2] - tr.target[:2]
            nees.append(float(e @ np.linalg.solve(out.cov_en, e)))
            truth = ba.bound_en(tr, list(range(len(tr.poses))), False)
            ratio.append(math.sqrt(np.linalg.eigvalsh(out.cov_en)[-1]
                                   / np.linalg.eigvalsh(truth)[-1]))
    n = len(nees)
    # Over 4000 trials on seeds 9100-9204 the stopped semi-major was the truth's to
    # sd 0.5 % (0.982-1.022): a stop biased to small ellipses would read well under 1.
    assert 0.97 < min(ratio) and max(ratio) < 1.03
    assert abs(float(np.mean(ratio)) - 1.0) < 0.01
    # The mean of n chi-square(2) NEES lies in this range with probability 0.998.
    lo, hi = chi2.ppf([0.001, 0.999], 2 * n) / n
    assert lo < float(np.mean(nees)) < hi


def test_mission_rows_score_the_daemons_missions() -> None:
    (row,) = ba.mission_rows((14.9,), 1, seed=0, workers=1)
    assert row["method"] == "mission_daemon" and row["level"] == "pipeline"
    assert row["valid"] == 1 and row["views"] >= 2
    for key in REQUIRED:
        assert key in row
    # A located target: range error well under the thesis's at this distance.
    assert row["median_range_error_pct"] < ba.THESIS_CLOSED[14.9]
    assert math.isfinite(row["nees_mean"]) and math.isfinite(row["rmse_over_crlb"])


def test_pipeline_views_carry_the_detectors_diameter_sigma() -> None:
    rig = ba._Rig(20.07, 4, "low", ("gps_compass",))
    got = rig.capture()
    assert got is not None
    _, diameter_px, sigma_px = got
    # 48 px expected at 20 m: the detector's own sigma, not the bench's old stand-in.
    assert abs(diameter_px - ba.CAMERA.fx / 20.07) < 3.0
    assert 0.0 < sigma_px < 0.2 * diameter_px
    assert sigma_px != pytest.approx(ba._sigma_d_fallback(diameter_px))


def test_json_rows_on_stdout_are_strict_json(tmp_path, capsys, monkeypatch) -> None:
    import json

    from tools.cli import main

    # thesis_* rows have no NEES (nan): stdout must say null, not the non-JSON NaN
    rows = ba.geometry_rows((8.4,), (ba.THESIS,), lambda s: ("thesis_two_view", "two_view"),
                           4, 5)
    assert any(isinstance(r["nees_mean"], float) and math.isnan(r["nees_mean"]) for r in rows)
    summary = ba.summarise(rows)
    payload = {"rows": rows, "summary": summary, "wall_time_s": 1.0, "geometry_time_s": 1.0}
    monkeypatch.setattr(ba, "run_bench", lambda quick, seed, **_: payload)
    assert main(["bench", "accuracy", "--quick", "--json", "--out", str(tmp_path)]) == 0

    def refuse(name: str) -> None:
        raise AssertionError(f"non-JSON constant {name} on stdout")

    out = json.loads(capsys.readouterr().out, parse_constant=refuse)
    assert len(out) == len(rows) and any(r["nees_mean"] is None for r in out)


def test_no_false_detection_on_a_ground_speck_in_a_closed_loop_view(monkeypatch) -> None:
    """Trial 33 of the 14.9 m closed-loop pipeline rows (seed 233): at view 2 the target
    (dark on dark ground) was lost and a 10 x 3 px speck of the ground passed as a target
    128 px lower (15 m off): its lines would be 0.3 px wide, too narrow to be seen. No
    detection there now: whatever view 2 gives is the target."""
    views = []
    original = ba.detect

    def spy(image, *args, **kwargs):
        result = original(image, *args, **kwargs)
        views.append(result.best)
        return result

    monkeypatch.setattr(ba, "detect", spy)
    truths = []
    render = ba.render_scene

    def spy_render(*args, **kwargs):
        frame = render(*args, **kwargs)
        truths.append(frame.truth)
        return frame

    monkeypatch.setattr(ba, "render_scene", spy_render)
    ba.pipeline_closed(14.9, 233)
    # view 1, then view 2 and any re-acquisition looks after it: none takes the speck
    assert len(views) >= 2 and len(truths) == len(views)
    for best, truth in zip(views[1:], truths[1:], strict=True):
        assert best is None or (truth is not None and np.hypot(
            *(best.center_px - truth.center_px)) < 0.25 * truth.diameter_px)


def test_reacquisition_looks_either_side_of_the_facing_heading() -> None:
    from robot.mission_core import half_fov_deg, reacquire_headings_deg

    half = half_fov_deg(ba.CAMERA.cx, ba.CAMERA.width, ba.CAMERA.fx)
    assert half == pytest.approx(ba.CAMERA.horizontal_fov_deg() / 2.0)
    looks = reacquire_headings_deg(10.0, half, 2)
    assert looks == pytest.approx([10.0 + 0.8 * half, 10.0 - 0.8 * half,
                                   10.0 + 1.6 * half, 10.0 - 1.6 * half])
    assert reacquire_headings_deg(10.0, half, 0) == []


def test_closed_loop_view_two_is_reacquired_when_the_edge_cuts_the_target(monkeypatch) -> None:
    """Seed 200006 at 8.4 m (not a bench seed): the robot overshoots the baseline east by
    ~0.27 m, the disc's edge leaves the image and the first look at view 2 misses. As the
    daemon does, the trial looks either side of the heading it faced and keeps the view
    (before, the trial was lost: that tail of the navigation error went unscored)."""
    looks = []
    original = ba._Rig.capture

    def spy(self):
        got = original(self)
        looks.append((self.true_pose(), got))
        return got

    monkeypatch.setattr(ba._Rig, "capture", spy)
    sets = ba.pipeline_closed(8.4, 200006)
    assert len(looks) >= 3 and looks[1][1] is None        # view 2's first look missed
    assert sets is not None
    heading_deg = math.remainder(looks[-1][0][2], 360.0)
    half = ba.CAMERA.horizontal_fov_deg() / 2.0
    assert abs(heading_deg) > 0.5 * half                  # seen from a turned heading
    trial = sets["ekf"]
    assert trial.true_poses[1] == pytest.approx(looks[-1][0])
    assert trial.true_poses[1][0] > ba.closed_baseline_m(8.4)   # the overshoot is kept


def test_trial_seeds_keep_the_first_hundred_and_never_repeat() -> None:
    seeds = [ba.trial_seed(0, row, k, 5) for row in range(5) for k in range(1000)]
    assert len(set(seeds)) == len(seeds) and max(seeds) < 5000  # below the open-loop seeds
    assert [ba.trial_seed(0, 2, k, 5) for k in range(100)] == [200 + k for k in range(100)]


def test_trial_count_options_reach_run_bench(tmp_path, monkeypatch) -> None:
    from tools.cli import main

    rows = ba.geometry_rows((8.4,), (ba.THESIS,), lambda s: ("two_view",), 4, 5)
    payload = {"rows": rows, "summary": ba.summarise(rows), "wall_time_s": 1.0,
               "geometry_time_s": 1.0}
    seen = {}

    def fake(quick, seed, **kw):
        seen.update(kw)
        return payload

    monkeypatch.setattr(ba, "run_bench", fake)
    assert main(["bench", "accuracy", "--quick", "--pipeline-trials", "300",
                 "--mission-trials", "50", "--nbv-trials", "400", "--out", str(tmp_path)]) == 0
    assert seen == {"pipeline_trials": 300, "mission_trials": 50, "nbv_trials": 400}
    with pytest.raises(ValueError, match="at most 1000"):
        ba.pipeline_rows((8.4,), (), 1001, 0, seed=0, workers=1)


def test_one_thread_a_worker_renders_and_detects_the_same_numbers() -> None:
    import cv2

    threadpoolctl = pytest.importorskip("threadpoolctl")
    pose = camera_pose(0.4, 0.0, 2.0, ba.MOUNT)
    placement = ba.TargetPlacement.standing(0.0, 8.4, 180.0, center_up_m=ba.TARGET_UP_M)

    def view():
        frame = ba.render_scene(ba.CAMERA, pose, placement, ba.SceneOptions(jpeg_quality=90),
                                np.random.default_rng(3))
        return frame.image, ba.detect(frame.image).best

    image, best = view()
    threads = cv2.getNumThreads()
    with threadpoolctl.threadpool_limits(None):
        try:
            ba.one_thread_each()
            image_1, best_1 = view()
        finally:
            cv2.setNumThreads(threads)
    assert np.array_equal(image, image_1)
    assert best is not None and best_1 is not None
    assert np.array_equal(best.center_px, best_1.center_px)
    assert best.diameter_px == best_1.diameter_px
