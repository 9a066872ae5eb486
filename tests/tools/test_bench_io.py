"""`avloc bench io --quick` runs end to end and reports what it measured."""

from __future__ import annotations

import json
import math

from tools import bench_io


def test_bench_io_quick(tmp_path, capsys) -> None:
    rows = bench_io.bench_parse("rig", bench_io._rig_bytes(200), 1)
    assert rows["sentences"] == 600 and rows["records"] == 200
    rt = bench_io.bench_roboclaw(20)
    assert rt["failed"] == 0 and 0 < rt["median_ms"] <= rt["max_ms"]
    assert math.isfinite(rt["p95_ms"])


def test_bench_io_publishes(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setattr(bench_io, "bench_roboclaw", lambda n: {
        "bench": "roboclaw_round_trip", "input": "stub for the table only", "requests": n,
        "failed": 0, "median_ms": 1.0, "p95_ms": 1.0, "max_ms": 1.0})
    real = bench_io._gpsd_bytes()
    if real is not None:  # the real logs, cut short: this tests the report, not the speed
        monkeypatch.setattr(bench_io, "_gpsd_bytes", lambda: real[:20000])
    monkeypatch.setattr(bench_io, "_rig_bytes", lambda: bench_io.gst(
        bench_io.GpsFix(0.0, 42.0, -83.0), 1e9) * 50)
    from tests.tools.test_bench_io_camera import stub_camera_rows

    monkeypatch.setattr(bench_io, "camera_rows", stub_camera_rows)  # measured in its own test
    args = bench_io.argparse.Namespace(quick=True, json=True, out=str(tmp_path))
    assert bench_io.run(args) == 0
    payload = json.loads((tmp_path / "io.json").read_text())
    assert payload["nmea_parse"][-1]["median_sentences_per_s"] > 0
    assert (tmp_path / "io.md").read_text().count("|") > 10
