"""The camera and MAVLink rows of `avloc bench io` measure real streams and links."""

from __future__ import annotations

import math
from typing import Any

from tools import bench_io_camera as bench


def stub_camera_rows(quick: bool) -> dict[str, Any]:
    """Rows of the right shape for tests of the report only (not a measurement)."""
    age = {k: 0.0 for k in bench.CAPTURE_COLUMNS}
    age.update(reader="stub", input="stub for the table only")
    render = {k: 0.0 for k in bench.RENDER_COLUMNS}
    render.update(input="stub")
    rt = {k: 0.0 for k in bench.MAVLINK_COLUMNS}
    rt.update(input="stub")
    return {"capture_age": [age], "sim_camera_render": render,
            "mavlink_command_round_trip": rt}


def test_capture_age_rows_for_both_readers() -> None:
    for reader in ("mjpeg", "opencv"):
        row = bench.bench_capture_age(reader, captures=12)
        assert row["captures"] == 12 and 0 <= row["superseded"] <= 12
        assert row["median_age_ms"] <= row["p95_age_ms"] <= row["worst_age_ms"]
        # a capture waits for a fresh frame: at most ~2 frame periods plus the transport
        assert 0.0 < row["median_wait_ms"] < 2000.0
        assert row["median_latency_ms"] > 0.0  # arrival comes after publication


def test_sim_camera_and_mavlink_rows() -> None:
    render = bench.bench_sim_camera(frames=2, stream_s=0.5)
    assert render["median_ms"] > 0 and math.isfinite(render["max_fps_from_median"])
    assert 0 < render["stream_fps_achieved"] <= 30.0 * 1.2
    rt = bench.bench_mavlink_round_trip(5)
    assert rt["commands"] == 5 and 0 < rt["median_ms"] <= rt["worst_ms"]
