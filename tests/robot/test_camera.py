"""Camera sources against real HTTP MJPEG on loopback, real files and rendered frames."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from config.compose import load_camera, load_mount
from nav.samples import WheelCommand
from robot.camera import (
    CameraError,
    FolderCamera,
    MjpegCamera,
    SimulatedCamera,
    StreamCamera,
    open_camera,
)
from robot.interfaces import CameraSource, Frame
from robot.mjpeg import CounterSource, MjpegServer, counter_image, read_counter
from robot.sim import SimulatedRobot
from tools.cli import main as avloc_main
from vision.detect import detect


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def counter_stream():
    source = CounterSource()
    server = MjpegServer(source, rate_hz=30.0)
    url = server.start()
    try:
        yield server, source, url
    finally:
        server.stop()


def test_counter_survives_jpeg() -> None:
    for n in (0, 1, 77, 40_000, 65_535):
        ok, buf = cv2.imencode(".jpg", counter_image(n), [cv2.IMWRITE_JPEG_QUALITY, 60])
        assert ok
        assert read_counter(cv2.imdecode(buf, cv2.IMREAD_COLOR)) == n


def test_opencv_videocapture_reads_the_stream(counter_stream) -> None:
    server, source, url = counter_stream
    cap = cv2.VideoCapture(url, cv2.CAP_FFMPEG)
    try:
        assert cap.isOpened()
        counts = []
        for _ in range(10):
            ok, image = cap.read()
            assert ok and image.shape == (480, 640, 3)
            counts.append(read_counter(image))
    finally:
        cap.release()
    assert counts == sorted(counts) and len(set(counts)) == len(counts)
    assert counts[-1] <= source.count


@pytest.mark.parametrize("reader", [MjpegCamera, StreamCamera])
def test_capture_is_never_older_than_the_request(counter_stream, reader) -> None:
    server, source, url = counter_stream
    rng = np.random.default_rng(1)
    with reader(url, timeout_s=2.0) as camera:
        assert isinstance(camera, CameraSource)
        previous = 0
        for _ in range(25):
            time.sleep(float(rng.uniform(0.0, 0.07)))
            t_request = time.monotonic()
            frame = camera.capture()
            assert isinstance(frame, Frame)
            assert frame.t_s > t_request  # arrived after it was asked for
            count = read_counter(frame.image)
            assert count > previous  # never the same or an older frame twice
            previous = count
            assert frame.image.ndim == 2  # grey by default
        assert camera.frames_read >= 25
    # How often a capture still returns a frame older than the newest one produced at the
    # request (it was being encoded or sent) is measured by `avloc bench io`, not
    # asserted: on a starved machine it is a matter of scheduling.


@pytest.mark.parametrize("reader", [MjpegCamera, StreamCamera])
def test_stall_is_an_error_within_the_timeout_and_the_stream_comes_back(counter_stream,
                                                                        reader) -> None:
    server, source, url = counter_stream
    with reader(url, timeout_s=0.5) as camera:
        camera.capture()
        server.stall(True)
        time.sleep(0.1)  # let the frame in flight land
        t0 = time.monotonic()
        with pytest.raises(CameraError, match="no new frame within 0.5 s") as err:
            camera.capture()
        assert time.monotonic() - t0 < 1.5
        assert url in str(err.value) and "\n" not in str(err.value)
        server.stall(False)
        frame = camera.capture(timeout_s=10.0)
        assert read_counter(frame.image) > 0


def test_refused_url_is_one_line_error_and_exit_2(capsys) -> None:
    url = f"http://127.0.0.1:{_free_port()}/video.mjpg"
    t0 = time.monotonic()
    for reader in (MjpegCamera, StreamCamera):
        with pytest.raises(CameraError, match="Connection refused"):
            reader(url)
    assert time.monotonic() - t0 < 3.0
    assert avloc_main(["camera", url, "--frames", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and url in err[0] and "refused" in err[0]


def test_cli_captures_from_the_stream(counter_stream, capsys, tmp_path) -> None:
    server, source, url = counter_stream
    assert avloc_main(["camera", url, "--frames", "3", "--save", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3
    assert len(list(tmp_path.glob("frame_*.png"))) == 3


def test_server_stops_cleanly_with_a_client_connected() -> None:
    before = set(threading.enumerate())
    server = MjpegServer(CounterSource(), rate_hz=30.0)
    camera = StreamCamera(server.start(), timeout_s=1.0)
    camera.capture()
    t0 = time.monotonic()
    server.stop()
    assert time.monotonic() - t0 < 3.0
    camera.close()
    assert set(threading.enumerate()) <= before


def test_bad_sources_are_one_line_errors(tmp_path) -> None:
    for spec, words in ((str(tmp_path / "missing.avi"), "no such"),
                        ("ftp://example.invalid/x", "unsupported URL scheme"),
                        (str(tmp_path), "no images")):
        with pytest.raises(CameraError, match=words) as err:
            open_camera(spec)
        assert "\n" not in str(err.value)


def test_folder_camera_in_name_order_then_error(tmp_path: Path) -> None:
    for n in (3, 1, 2):
        cv2.imwrite(str(tmp_path / f"img{n}.png"), counter_image(n))
    (tmp_path / "notes.txt").write_text("not an image")
    camera = open_camera(str(tmp_path))
    assert isinstance(camera, FolderCamera) and isinstance(camera, CameraSource)
    assert [read_counter(camera.capture().image) for _ in range(3)] == [1, 2, 3]
    with pytest.raises(CameraError, match="no more images"):
        camera.capture()
    (tmp_path / "img4.png").write_bytes(b"\x89PNG broken")
    camera = FolderCamera(tmp_path)
    for _ in range(3):
        camera.capture()
    with pytest.raises(CameraError, match="cannot read image img4.png"):
        camera.capture()


def test_video_file_frame_by_frame(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    assert writer.isOpened()
    for n in range(1, 6):
        writer.write(cv2.cvtColor(counter_image(n), cv2.COLOR_GRAY2BGR))
    writer.release()
    camera = open_camera(str(path))
    try:
        assert [read_counter(camera.capture().image) for _ in range(5)] == [1, 2, 3, 4, 5]
        with pytest.raises(CameraError, match="end of video after 5 frames"):
            camera.capture()
    finally:
        camera.close()


def test_simulated_camera_follows_the_robot_and_the_detector_finds_the_target() -> None:
    robot = SimulatedRobot(seed=3)
    camera = SimulatedCamera.from_robot(robot, load_camera(), load_mount())
    assert isinstance(camera, CameraSource)
    frame = camera.capture()
    assert frame.t_s == robot.now_s()
    truth = camera.last.truth
    assert truth is not None and truth.visible
    found = detect(frame.image).best
    assert found is not None
    assert math.dist(found.center_px, truth.center_px) < 1.0
    u_ahead = found.center_px[0]
    # Turn right in place: the target, straight ahead, must move left in the image.
    robot.run_for(0.3, WheelCommand(0.15, -0.15))
    robot.run_for(0.5, WheelCommand(0.0, 0.0))
    turned_deg = robot.truth.heading_deg
    assert 3.0 < turned_deg < 15.0  # the target stays in the 36 degree field of view
    frame2 = camera.capture()
    assert frame2.t_s == pytest.approx(robot.now_s())
    found2 = detect(frame2.image).best
    assert found2 is not None
    expected_shift_px = load_camera().fx * math.tan(math.radians(turned_deg))
    assert u_ahead - found2.center_px[0] == pytest.approx(expected_shift_px, rel=0.05)


def test_simulated_camera_served_as_mjpeg_is_detected() -> None:
    robot = SimulatedRobot(seed=4)
    sim_camera = SimulatedCamera.from_robot(robot, load_camera(), load_mount())
    server = MjpegServer(sim_camera.render_image, rate_hz=15.0)
    try:
        with StreamCamera(server.start(), timeout_s=3.0) as camera:
            frame = camera.capture()
        found = detect(frame.image).best
        truth = sim_camera.last.truth
        assert found is not None and truth is not None
        assert math.dist(found.center_px, truth.center_px) < 1.5  # through JPEG q90
    finally:
        server.stop()


def test_mjpeg_reader_refuses_what_is_not_an_mjpeg_stream(counter_stream) -> None:
    server, source, url = counter_stream
    base = url.rsplit("/", 1)[0]
    with pytest.raises(CameraError, match="HTTP 404"):
        MjpegCamera(base + "/nothing")
    with pytest.raises(CameraError, match=r"not an MJPEG stream \(Content-Type: image/jpeg\)"):
        MjpegCamera(base + "/snapshot.jpg")


def test_mjpeg_reader_drains_a_burst_and_returns_only_the_newest_frame() -> None:
    """Frames that queued while the reader was not scheduled (here: sent in one burst)
    are skipped: the capture gets the newest, not the first of the queue."""
    import socket as socket_mod

    def part(n: int) -> bytes:
        jpeg = cv2.imencode(".jpg", counter_image(n))[1].tobytes()
        return (b"--b\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(jpeg)
                + jpeg + b"\r\n")

    listener = socket_mod.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    go, done = threading.Event(), threading.Event()

    def serve() -> None:
        conn, _ = listener.accept()
        with conn:
            conn.recv(4096)
            conn.sendall(b"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; "
                         b"boundary=b\r\n\r\n" + part(1))  # the first frame is dropped
            go.wait(5.0)
            conn.sendall(b"".join(part(n) for n in range(2, 7)))  # 5 frames at once
            done.wait(5.0)

    server = threading.Thread(target=serve, daemon=True)
    server.start()
    camera = MjpegCamera(f"http://127.0.0.1:{listener.getsockname()[1]}/", timeout_s=3.0)
    try:
        threading.Timer(0.3, go.set).start()
        frame = camera.capture()
        assert read_counter(frame.image) == 6
        assert camera.frames_drained == 4 and camera.frames_read == 1
    finally:
        done.set()
        camera.close()
        server.join(5.0)
        listener.close()
