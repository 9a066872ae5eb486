"""The run log: every kind round-trips exactly, in call order; writing never blocks; a log
cut by SIGKILL still reads; damaged logs read up to the damage and say where."""

from __future__ import annotations

import json
import struct
import time
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest

from config.errors import InputError
from nav.samples import CompassReading, EncoderReading, GpsFix, PoseEstimate, WheelCommand
from robot.runlog import (
    FG_DETECTIONS,
    FG_GPS,
    FG_IMAGE,
    FG_STATE,
    FORMAT_VERSION,
    LAYOUT_NAME,
    LOG_NAME,
    TOPIC_POSE,
    Capture,
    Command,
    DetectionLogged,
    Event,
    LocateLogged,
    PoseLogged,
    RunLog,
    RunLogError,
    RunReader,
    StateChange,
    Tick,
    Waypoints,
    iter_run,
    measure_kill_loss,
    measure_write_rate,
    read_metadata,
    read_run,
)
from vision.detect import Detection, DetectionResult


class FakeClock:
    """A simulated clock the test advances (the daemon passes its backend's now_s)."""

    def __init__(self) -> None:
        self.t_s = 0.0

    def __call__(self) -> float:
        return self.t_s


def _tricky_floats(rng: np.random.Generator, n: int) -> list[float]:
    """Random doubles from random bit patterns (all exponents, subnormals), finite ones."""
    bits = rng.integers(0, 2**63, size=4 * n, dtype=np.int64).view(np.float64)
    vals = [float(v) for v in bits if np.isfinite(v)][:n]
    return vals + [0.1, 1 / 3, -0.0, 5e-324, 1.7976931348623157e308, 2.0**-1074 * 3]


def _same(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is b
    return struct.pack("<d", a) == struct.pack("<d", b)


def _detection(u: float, v: float) -> Detection:
    return Detection(center_px=np.array([u, v]), diameter_px=12.25, axes_px=(12.25, 11.0),
                     angle_deg=3.5, score=0.875, bbox=(u - 6, v - 6, u + 6, v + 6),
                     ellipse_center_px=np.array([u + 0.01, v - 0.02]), center_method="lines")


def write_everything(run_dir: Path, n: int = 200, seed: int = 0) -> tuple[list, RunLog]:
    """A log holding every kind of message; returns what was logged, in call order."""
    rng = np.random.default_rng(seed)
    floats = iter(_tricky_floats(rng, 40 * n))
    clock = FakeClock()
    log = RunLog.open(run_dir, {"mission": {"target": [1.5, 2.0]}, "seed": str(seed)},
                      clock=clock, utc_start_ns=1_750_000_000_000_000_000)
    logged: list = []
    for i in range(n):
        clock.t_s = i * 0.02 + 1 / 3
        if i % 10 == 0:  # the clock may also stand still between calls (simulated time)
            clock.t_s -= 0.02
        enc = EncoderReading(clock.t_s, int(rng.integers(-2**40, 2**40)), -i)
        comp = CompassReading(next(floats), next(floats), is_true=bool(i % 2))
        pose = PoseEstimate(next(floats), next(floats), next(floats), next(floats),
                            np.array([[next(floats) for _ in range(3)] for _ in range(3)]))
        cmd = WheelCommand(next(floats), next(floats))
        log.log_encoders(enc)
        log.log_tick(clock.t_s)
        log.log_compass(comp)
        log.log_pose(pose, source="ekf")
        log.log_command(cmd, clock.t_s)
        logged += [("encoders", enc), ("tick", clock.t_s), ("compass", comp), ("pose", pose),
                   ("command", cmd)]
        if i % 25 == 0:
            fix = GpsFix(next(floats), next(floats), next(floats), next(floats), quality=2,
                         num_satellites=11, hdop=next(floats), sigma_e_m=None,
                         sigma_n_m=next(floats), utc_s=next(floats))
            log.log_gps(fix)
            logged.append(("gps", fix))
    gray = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    color = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    ok, jpeg = cv2.imencode(".jpg", color)
    assert ok
    for image in (gray, color, jpeg.tobytes()):
        index = log.log_capture(clock.t_s, image)
        logged.append(("capture", (index, image)))
        result = DetectionResult("pattern", (_detection(next(floats), 20.5),
                                             _detection(3.0, 4.0)))
        log.log_detection(clock.t_s, index, result)
        logged.append(("detection", (index, result)))
    log.log_detection(clock.t_s, 2, None, detector="hough")
    logged.append(("detection", (2, DetectionResult("hough", ()))))
    locate = {"easting": next(floats), "northing": 1 / 7, "up": 0.0, "latitude": 45.25,
              "longitude": 7.5, "covariance_enu": [[1.0, 0.1, 0], [0.1, 2.0, 0], [0, 0, 3.0]],
              "ellipse_95": {"semi_major_m": 4.2}, "nonlinearity": None}
    log.log_locate(clock.t_s, locate)
    log.log_state("view_1", "target found at 23.4 m", clock.t_s)
    log.log_waypoints(clock.t_s, [(1 / 3, 2.0), (3.0, next(floats))], reason="baseline")
    log.log_event("truth", clock.t_s, {"easting": 1.25, "tags": ["a", 1]})
    log.attach("mission.yaml", b"target_east_m: 30\n", "application/yaml")
    logged += [("locate", locate), ("state", ("view_1", "target found at 23.4 m")),
               ("waypoints", None), ("event", None)]
    return logged, log


def test_every_kind_reads_back_exactly_and_in_call_order(tmp_path: Path) -> None:
    logged, log = write_everything(tmp_path / "run")
    stats = log.close()
    assert stats.dropped == 0 and stats.failed == 0
    assert stats.messages == len(logged) + 1  # and the attachment
    contents = read_run(tmp_path / "run")
    assert contents.damage is None and contents.closed_cleanly
    assert contents.metadata["format_version"] == str(FORMAT_VERSION)
    assert contents.metadata["seed"] == "0"
    assert contents.metadata["mission"] == '{"target": [1.5, 2.0]}'
    assert contents.attachments == {"mission.yaml": b"target_east_m: 30\n"}
    assert [r.kind for r in contents.records] == [k for k, _ in logged]
    times = [r.log_time_ns for r in contents.records]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))  # strictly increasing

    for rec, (kind, want) in zip(contents.records, logged, strict=True):
        got = rec.value
        if kind in ("encoders", "compass", "gps"):
            assert type(got) is type(want)
            for name in want.__dataclass_fields__:
                a, b = getattr(got, name), getattr(want, name)
                assert _same(a, b) if isinstance(b, float) else a == b, (kind, name)
        elif kind == "pose":
            assert isinstance(got, PoseLogged) and got.source == "ekf"
            for name in ("t_s", "x_m", "y_m", "yaw_rad"):
                assert _same(getattr(got.pose, name), getattr(want, name))
            assert got.pose.covariance.tobytes() == want.covariance.tobytes()
        elif kind == "tick":
            assert got == Tick(want)
        elif kind == "command":
            assert isinstance(got, Command)
            assert _same(got.command.left, want.left) and _same(got.command.right, want.right)
        elif kind == "capture":
            index, image = want
            assert isinstance(got, Capture) and got.index == index
            if isinstance(image, bytes):
                assert got.format == "jpeg" and got.data == image
            else:
                assert got.format == "png"
                np.testing.assert_array_equal(got.image(), image)  # lossless
        elif kind == "detection":
            index, result = want
            assert isinstance(got, DetectionLogged) and got.capture_index == index
            assert got.result.detector == result.detector
            assert json.dumps([c.to_dict() for c in got.result.candidates]) == json.dumps(
                [c.to_dict() for c in result.candidates])  # (NaN fields compare as text)
        elif kind == "locate":
            assert isinstance(got, LocateLogged) and got.result == want
        elif kind == "state":
            assert got == StateChange(got.t_s, *want)
        elif kind == "waypoints":
            assert isinstance(got, Waypoints) and got.reason == "baseline"
            assert got.waypoints[0] == (1 / 3, 2.0)
        elif kind == "event":
            assert got == Event(got.t_s, "truth", {"easting": 1.25, "tags": ["a", 1]})


def test_a_foxglove_layout_is_written_beside_the_log(tmp_path: Path) -> None:
    RunLog.open(tmp_path / "r").close()
    layout = json.loads((tmp_path / "r" / LAYOUT_NAME).read_text())
    text = json.dumps(layout)
    for topic in (FG_GPS, FG_IMAGE, FG_DETECTIONS, FG_STATE, TOPIC_POSE):
        assert f'"{topic}' in text
    assert layout["content"]["type"] == "split"


def test_kinds_filter_and_streaming(tmp_path: Path) -> None:
    logged, log = write_everything(tmp_path / "run", n=60)
    log.close()
    gps = [r.value for r in iter_run(tmp_path / "run" / LOG_NAME, kinds=["gps"])]
    assert gps == [v for k, v in logged if k == "gps"]
    assert read_metadata(tmp_path / "run")["seed"] == "0"
    reader = RunReader(tmp_path / "run")
    kinds = Counter(r.kind for r in reader)
    assert kinds["tick"] == 60 and reader.damage is None and reader.closed_cleanly
    assert reader.metadata["seed"] == "0"


def test_non_finite_values_round_trip(tmp_path: Path) -> None:
    log = RunLog.open(tmp_path / "r", clock=FakeClock())
    log.log_pose(PoseEstimate(1.0, float("nan"), float("inf"), -float("inf"),
                              np.full((3, 3), np.nan)))
    log.close()
    (rec,) = read_run(tmp_path / "r").records
    assert np.isnan(rec.value.pose.x_m) and rec.value.pose.y_m == float("inf")
    assert np.isnan(rec.value.pose.covariance).all()


def test_a_sample_the_reader_would_refuse_is_not_written(tmp_path: Path) -> None:
    log = RunLog.open(tmp_path / "r", clock=FakeClock())
    log.log_encoders(EncoderReading(1.0, 1, 2))
    log.log_encoders(EncoderReading(2.0, None, 2))  # a driver bug: a count missing
    log.log_compass(CompassReading(3.0, "north"))  # a heading that is no number
    log.log_pose(PoseEstimate(4.0, 1.0, 2.0, 0.0, np.eye(2)))  # wrong covariance shape
    log.log_encoders(EncoderReading(np.float64(5.0), np.int64(3), 4))  # numpy is fine
    stats = log.close()
    assert stats.failed == 3 and "covariance" in stats.failure
    contents = read_run(tmp_path / "r")
    assert contents.damage is None  # everything after the bad samples still reads
    assert [r.value.left_counts for r in contents.records] == [1, 3]


def test_log_calls_never_block_and_a_full_queue_drops_and_counts(tmp_path: Path) -> None:
    log = RunLog.open(tmp_path / "r", clock=time.monotonic, queue_size=50)
    n = 20000
    worst_s = 0.0
    for i in range(n):
        t0 = time.perf_counter()
        log.log_encoders(EncoderReading(float(i), i, i))
        worst_s = max(worst_s, time.perf_counter() - t0)
    stats = log.close()
    assert stats.messages + stats.dropped == n
    assert stats.max_queue_depth <= 50
    # what was written reads back, and says how many were lost
    contents = read_run(tmp_path / "r")
    assert len(contents.records) == stats.messages
    assert worst_s < 0.5, "a log call waited (it must never wait for the disk)"


def test_block_mode_waits_for_space_and_loses_nothing(tmp_path: Path) -> None:
    clock = FakeClock()
    log = RunLog.open(tmp_path / "r", clock=clock, queue_size=8, block=True)
    for i in range(3000):  # a simulated run: far faster than the writer, must lose nothing
        clock.t_s = i * 0.02
        log.log_encoders(EncoderReading(clock.t_s, i, i))
    stats = log.close()
    assert stats.dropped == 0 and stats.messages == 3000 and stats.max_queue_depth <= 8
    counts = [r.value.left_counts for r in read_run(tmp_path / "r").records]
    assert counts == list(range(3000))


def test_open_refuses_an_existing_log_and_nothing_to_write(tmp_path: Path) -> None:
    RunLog.open(tmp_path / "r").close()
    with pytest.raises(InputError, match="already there"):
        RunLog.open(tmp_path / "r")
    with pytest.raises(InputError, match="run folder"):
        RunLog.open(None)


# ---- crash safety -------------------------------------------------------------------

def test_sigkill_loses_at_most_the_last_second(tmp_path: Path) -> None:
    run = tmp_path / "killed"
    m = measure_kill_loss(run, run_for_s=2.5)
    assert m["samples_logged"] > 100, "the child did not get going"
    assert m["truncated"] and m["metadata"]["child"] == "1"
    assert m["samples_read"] > 0, "nothing survived the kill"
    assert m["lost_s"] <= 1.0, f"the kill lost {m['lost_s']:.2f} s of data"
    assert m["counts_contiguous"]  # what survived is what was logged, from the start
    contents = read_run(run)
    assert not contents.closed_cleanly
    assert contents.damage is not None
    assert contents.damage.offset_bytes <= (run / LOG_NAME).stat().st_size


# ---- damage -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def intact(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list]:
    run = tmp_path_factory.mktemp("intact") / "run"
    _, log = write_everything(run, n=80, seed=3)
    log.close()
    data = (run / LOG_NAME).read_bytes()
    return data, [(r.kind, r.log_time_ns) for r in read_run(run).records]


def _read_bytes(tmp_path: Path, data: bytes) -> tuple[list, RunLogError | None]:
    path = tmp_path / "damaged.mcap"
    path.write_bytes(data)
    contents = read_run(path)
    return [(r.kind, r.log_time_ns) for r in contents.records], contents.damage


def test_truncated_logs_read_a_prefix_and_say_where(tmp_path: Path, intact) -> None:
    data, full = intact
    rng = np.random.default_rng(1)
    cuts = sorted({0, 1, 8, 9, 20, len(data) - 1, *rng.integers(0, len(data), 30).tolist()})
    lengths = []
    for cut in cuts:
        got, damage = _read_bytes(tmp_path, data[:cut])
        assert got == full[:len(got)], f"cut at {cut}: not a prefix"
        assert damage is not None and damage.offset_bytes <= cut
        assert str(damage).startswith(str(tmp_path / "damaged.mcap"))
        lengths.append(len(got))
    assert lengths == sorted(lengths)  # a longer file never reads less
    assert lengths[-2] > len(full) // 2


def test_corrupt_bytes_read_a_prefix_and_never_raise_anything_else(tmp_path: Path,
                                                                      intact) -> None:
    data, full = intact
    rng = np.random.default_rng(2)
    damaged_reads = 0
    for _ in range(80):
        buf = bytearray(data)
        at = int(rng.integers(0, len(buf)))
        for k in range(int(rng.integers(1, 4))):
            if at + k < len(buf):
                buf[at + k] ^= int(rng.integers(1, 256))
        got, damage = _read_bytes(tmp_path, bytes(buf))  # must not raise
        assert got == full[:len(got)], f"flip at {at}: the records are not a prefix"
        if damage is not None:
            damaged_reads += 1
            assert 0 <= damage.offset_bytes < len(buf)
    assert damaged_reads > 25  # CRCs and checks catch most damage


def test_damage_inside_a_chunk_is_caught_by_its_crc(tmp_path: Path, intact) -> None:
    data, full = intact
    # the first chunk (opcode 0x06) after the header: flip a byte in its compressed data
    at = data.index(b"zstd") + 40
    buf = bytearray(data)
    buf[at] ^= 0xFF
    got, damage = _read_bytes(tmp_path, bytes(buf))
    assert damage is not None and not damage.truncated
    assert damage.offset_bytes < at
    assert got == full[:len(got)] and len(got) < len(full)


@pytest.mark.parametrize("content,match", [
    (b"", "empty"),
    (b"not an mcap file at all", "bad magic"),
    (b"\x89MCAP0\r\n", "without a footer"),
])
def test_not_a_log(tmp_path: Path, content: bytes, match: str) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    contents = read_run(path)
    assert contents.records == [] and contents.damage is not None
    assert match in contents.damage.reason
    with pytest.raises(RunLogError, match=match):
        list(iter_run(path))


def test_missing_log_is_a_one_line_input_error(tmp_path: Path) -> None:
    with pytest.raises(RunLogError, match="cannot open") as info:
        read_run(tmp_path)  # a folder without log.mcap
    assert info.value.exit_code == 2 and "\n" not in str(info.value)


def test_a_newer_format_version_is_refused(tmp_path: Path) -> None:
    import foxglove

    path = tmp_path / "new.mcap"
    ctx = foxglove.Context()
    with foxglove.open_mcap(path, context=ctx) as writer:
        writer.write_metadata("avloc", {"format_version": str(FORMAT_VERSION + 1)})
    contents = read_run(path)
    assert contents.damage is not None and "newer" in contents.damage.reason


def test_a_foreign_mcap_without_avloc_metadata_is_refused(tmp_path: Path) -> None:
    import foxglove

    path = tmp_path / "foreign.mcap"
    ctx = foxglove.Context()
    with foxglove.open_mcap(path, context=ctx):
        foxglove.Channel("/avloc/gps", context=ctx).log({"t_s": 1.0})
    contents = read_run(path)
    assert contents.records == []
    assert contents.damage is not None and "not an avloc run log" in contents.damage.reason


def test_a_message_with_wrong_field_types_is_damage(tmp_path: Path) -> None:
    import foxglove

    path = tmp_path / "typed.mcap"
    ctx = foxglove.Context()
    with foxglove.open_mcap(path, context=ctx) as writer:
        writer.write_metadata("avloc", {"format_version": "1"})
        ch = foxglove.Channel("/avloc/compass", context=ctx)
        ch.log({"t_s": 1.0, "heading_deg": 10.0}, log_time=1)
        ch.log({"t_s": 2.0, "heading_deg": "north"}, log_time=2)
    contents = read_run(path)
    assert [r.value.heading_deg for r in contents.records] == [10.0]
    assert contents.damage is not None and "heading_deg" in contents.damage.reason


def test_counter_kinds_of_a_typical_run(tmp_path: Path) -> None:
    logged, log = write_everything(tmp_path / "run", n=50)
    log.close()
    counts = Counter(r.kind for r in read_run(tmp_path / "run").records)
    assert counts["encoders"] == 50 and counts["capture"] == 3 and counts["detection"] == 4


def test_writing_at_the_sensors_real_time_rates_loses_nothing(tmp_path: Path) -> None:
    # 1 s at real-time pace: 50 Hz encoders, compass and control (tick, pose, command),
    # 2 Hz GPS and a frame: the writer keeps up (nothing dropped, nothing failed) and the
    # callers never wait for it (the caller cost is reported by `avloc bench mission`).
    m = measure_write_rate(tmp_path / "rt", sim_seconds=1.0, frame_shape=(48, 64),
                           real_time=True)
    assert m["dropped"] == 0 and m["messages"] == 50 + 50 + 2 + 150 + 1
    assert len(read_run(tmp_path / "rt").records) == m["messages"]


def test_write_rate_measurement_reports_what_it_wrote(tmp_path: Path) -> None:
    m = measure_write_rate(tmp_path / "bench", sim_seconds=2.0, frame_shape=(48, 64))
    # 2 s: 100 encoder + 100 compass + 4 GPS + 100 x (tick, pose, command) + 2 frames
    assert m["messages"] + m["dropped"] == 100 + 100 + 4 + 300 + 2
    assert m["required_msgs_per_s"] == 50 + 50 + 2 + 150 + 1
    assert len(read_run(tmp_path / "bench").records) == m["messages"]
    assert m["multiple_of_real_time"] > 0 and m["caller_us_median"] > 0
