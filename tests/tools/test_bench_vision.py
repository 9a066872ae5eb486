"""`avloc bench vision --quick`: the rows, the files, the thesis comparison."""

from __future__ import annotations

import json

import pytest

from tools import cli
from tools.bench_vision import ROW_KEYS, make_plan, thesis_rows, wilson

REQUIRED = {"detector", "distance_m", "obliquity_deg", "resolution", "clutter", "noise",
            "detection_rate", "false_positive_rate", "center_rms_px", "diameter_error_pct",
            "ms_per_frame"}


def test_quick_bench_json(tmp_path, capsys) -> None:
    code = cli.main(["bench", "vision", "--quick", "--json", "--out", str(tmp_path)])
    out, _ = capsys.readouterr()
    assert code == 0
    rows = json.loads(out)
    plan = make_plan(True, None, None)
    cells = len(plan.distances_m) * len(plan.obliquities_deg) * len(plan.conditions)
    for r in rows:  # the same keys in every row (null where they do not apply)
        assert set(ROW_KEYS) <= set(r)
    detectors = [r for r in rows if r["detector"] in ("pattern", "hough")]
    procedural = [r for r in detectors if r["clutter"] != "real"]
    assert len(procedural) == 2 * cells
    for r in detectors:
        assert REQUIRED <= set(r)
        assert 0.0 <= r["detection_rate"] <= 1.0 and 0.0 <= r["false_positive_rate"] <= 1.0
        lo, hi = r["detection_ci95"]
        assert lo <= r["detection_rate"] <= hi
        assert r["ms_per_frame"] > 0 and r["ms_p95"] >= r["ms_per_frame"]
    for r in procedural:
        assert r["frames"] == plan.frames["640x480"]
    real = [r for r in detectors if r["clutter"] == "real"]
    if real:  # scikit-image's or ../shared's real photographs as backgrounds
        assert {r["detector"] for r in real} == {"pattern", "hough"}
        assert all(r["frames"] == plan.real_frames for r in real)
    assert {r["detector"] for r in rows} >= {"pattern", "hough", "aruco", "pattern_tracking"}
    (aruco,) = [r for r in rows if r["detector"] == "aruco"]
    assert aruco["ms_per_frame"] > 0 and aruco["detection_rate"] is None
    tracking = [r for r in rows if r["detector"] == "pattern_tracking"]
    assert len(tracking) == 6
    for r in tracking:
        assert r["frames"] == plan.track_frames and 0.0 <= r["same_as_full"] <= 1.0
    clean_track = [r for r in tracking if r["distance_m"] == 20.0 and r["noise"] == "low"]
    assert clean_track[0]["detection_rate"] == 1.0 and clean_track[0]["same_as_full"] == 1.0
    # pattern matching finds the clean, straight-on, 20 m target
    clean = [r for r in procedural if r["detector"] == "pattern" and r["distance_m"] == 20.0
             and r["obliquity_deg"] == 0.0 and r["noise"] == "low"]
    assert clean[0]["detection_rate"] == 1.0 and clean[0]["center_rms_px"] < 0.3
    assert json.loads((tmp_path / "bench_vision.json").read_text()) == rows
    text = (tmp_path / "bench_vision.md").read_text()
    assert "Table 4.1" in text and "thesis_pattern" in text
    assert "pattern_over_aruco" in text and "Tracking mode" in text


def test_wilson_interval() -> None:
    # 64/64 cannot tell 99 % from 95 %; 0/200 bounds a rate under 2 %
    lo, hi = wilson(64, 64)
    assert hi == 1.0 and 0.94 < lo < 0.945
    lo, hi = wilson(0, 200)
    assert lo == 0.0 and 0.018 < hi < 0.019
    lo, hi = wilson(50, 100)
    assert lo == pytest.approx(1 - hi) and 0.40 < lo < 0.41
    assert wilson(0, 0) is None


def test_thesis_table_lines_up_with_table_4_1() -> None:
    rows = [{"detector": d, "resolution": "640x480", "distance_m": 20.0, "obliquity_deg": 0.0,
             "noise": "low", "clutter": "none", "frames": 4, "detection_rate": rate,
             "center_rms_px": 0.1, "diameter_error_pct": 1.0, "false_positive_rate": 0.0,
             "negatives": 3, "ms_per_frame": ms}
            for d, rate, ms in (("pattern", 1.0, 5.0), ("hough", 0.5, 2.0))]
    table = thesis_rows(rows)
    assert table[0] == {"distance_m": 20.0, "thesis_hough": "No", "thesis_pattern": "Yes",
                        "avloc_pattern": "4/4", "avloc_hough": "2/4"}
    assert table[-1]["thesis_pattern"] == "~50 ms" and table[-1]["avloc_pattern"] == "5.0 ms"



def test_small_disc_path_finds_the_benchmarks_distant_targets() -> None:
    # the benchmark's own 100 m high-noise scenes (another seed than the benchmark's):
    # the disc is ~9.6 px and its blurred lines cover most of it; the small-disc model
    # (fitted in linear light) must find clearly more than particle analysis alone. The
    # crossing-led search fits the same model in its lines-end look (14d35b1), so particle
    # analysis alone is both off: with only the small path off it found all 24 here too.
    import dataclasses

    import numpy as np

    from config.compose import load_detect_config
    from tools import bench_vision as bv
    from vision.detect import DetectConfig, detect
    from vision.render import facing_target, render_scene
    from vision.target import TargetSpec

    cfg = load_detect_config()
    off = DetectConfig(pattern=dataclasses.replace(cfg.pattern, small_max_diameter_px=0.0,
                                                   cross_max_diameter_px=0.0))
    cam = bv.camera_for("640x480")
    rng = np.random.default_rng(12345)
    pose0, _ = facing_target(50.0, camera_height_m=bv.CAMERA_HEIGHT_M)
    backgrounds = bv._backgrounds(cam, pose0, rng)[:4]
    hits = hits_off = 0
    for k in range(24):
        pose, placement = bv._scene(cam, 100.0, 30.0 * (k % 2), rng, TargetSpec())
        opts = bv._options("high", "none", backgrounds[k % 4], rng)
        frame = render_scene(cam, pose, placement, opts, rng)
        for c, on in ((cfg, True), (off, False)):
            best = detect(frame.image, "pattern", c).best
            ok = best is not None \
                and float(np.hypot(*(best.center_px - frame.truth.center_px))) < 0.5
            hits += ok and on
            hits_off += ok and not on
    assert hits >= 16, f"{hits}/24 found at 100 m (by particle analysis alone {hits_off})"
    assert hits >= hits_off + 3, f"{hits} vs {hits_off} by particle analysis alone"


def test_resolution_split_gives_the_same_rows(tmp_path) -> None:
    """`--resolution` runs one resolution of the plan; each has its own seeded stream, so
    the full plan can be split over processes and give the rows of one run."""
    from dataclasses import replace

    from config.compose import load_detect_config
    from tools.bench_vision import run_bench

    full = make_plan(False, None, None)
    assert full.resolutions == ("640x480", "1280x960")
    assert make_plan(False, None, None, ("1280x960",)).resolutions == ("1280x960",)
    tiny = replace(full, distances_m=(30.0,), obliquities_deg=(0.0,),
                   conditions=(("low", "none"),), frames={"640x480": 1, "1280x960": 1},
                   negatives={"640x480": 1, "1280x960": 1}, real_frames=0, track_frames=0,
                   track_sequences=0)
    config = load_detect_config(None)
    keys = ("detector", "resolution", "detections", "frames", "center_rms_px",
            "false_positives")

    def picked(rows: list[dict]) -> list[tuple]:
        return sorted(tuple(str(r.get(k)) for k in keys) for r in rows
                      if r["resolution"] == "1280x960")

    both = run_bench(tiny, config, seed=3)
    alone = run_bench(replace(tiny, resolutions=("1280x960",)), config, seed=3)
    assert picked(both) and picked(both) == picked(alone)
