"""Camera and MAVLink rows of `avloc bench io` (tools/bench_io.py runs them).

- capture_age: each stream reader against robot.mjpeg.MjpegServer on 127.0.0.1 at
  `rate_hz` (30 fps, 640x480 grey, JPEG q90): robot.camera.MjpegCamera (the default for
  http URLs: drains the socket, decodes the newest frame only) and StreamCamera (OpenCV's
  FFmpeg reader + grabber thread, what devices and RTSP use). Each frame carries its
  publish counter in its pixels, so every capture is matched to the moment the server
  published it. Captures are asked for at random
  moments (pauses uniform in [0, 2] frame periods). Per capture:
  age_ms = request time - publish time of the frame returned (> 0: the frame left the
  server before it was asked for, i.e. it was in flight; < 0: taken after the request);
  wait_ms = return - request; latency_ms = arrival - publish. `superseded` counts captures
  that returned a frame older than the newest one published at the request (a stale,
  buffered frame): the freshness rule says 0.
- sim_camera_render: vision.render of the rig's simulated camera (robot.camera
  SimulatedCamera, cached background) at 640x480: median ms per frame and the rate the
  MJPEG producer then reaches when asked for 30 fps.
- mavlink_command_round_trip: COMMAND_LONG -> COMMAND_ACK between MavlinkBackend and the
  rig's MavlinkVehicle over loopback UDP (the vehicle's loop runs at 50 Hz, so up to
  20 ms of the wait is its polling period).
"""

from __future__ import annotations

import statistics
import threading
import time
from typing import Any

import numpy as np

from config.compose import load_camera, load_mount
from robot.camera import MjpegCamera, SimulatedCamera, StreamCamera
from robot.mavlink_backend import MavlinkBackend, mavlink2
from robot.mavlink_vehicle import MavlinkVehicle
from robot.mjpeg import CounterSource, MjpegServer, PublishedFrame, read_counter
from robot.sim import SimulatedRobot


def _stats(values: list[float]) -> tuple[float, float, float]:
    arr = np.asarray(values, dtype=float)
    return float(np.median(arr)), float(np.percentile(arr, 95)), float(arr.max())


def bench_capture_age(reader: str = "mjpeg", rate_hz: float = 30.0, captures: int = 300,
                      seed: int = 0) -> dict[str, Any]:
    source = CounterSource()
    published: dict[int, float] = {}
    lock = threading.Lock()

    def on_publish(frame: PublishedFrame) -> None:
        with lock:
            published[frame.seq] = frame.t_s

    server = MjpegServer(source, rate_hz=rate_hz, on_publish=on_publish)
    url = server.start()
    rng = np.random.default_rng(seed)
    ages, waits, latencies = [], [], []
    superseded = 0
    try:
        cls = MjpegCamera if reader == "mjpeg" else StreamCamera
        with cls(url, timeout_s=2.0) as camera:
            camera.capture()  # warm up
            for _ in range(captures):
                time.sleep(float(rng.uniform(0.0, 2.0 / rate_hz)))
                with lock:
                    newest = max(published) if published else 0
                t_request = time.monotonic()
                frame = camera.capture()
                t_return = time.monotonic()
                seq = read_counter(frame.image)  # publish seq == produce count here
                with lock:
                    t_pub = published[seq]
                superseded += seq < newest
                ages.append((t_request - t_pub) * 1e3)
                waits.append((t_return - t_request) * 1e3)
                latencies.append((frame.t_s - t_pub) * 1e3)
            skipped = camera.frames_skipped
    finally:
        server.stop()
    age_med, age_p95, age_max = _stats(ages)
    wait_med, _, wait_max = _stats(waits)
    lat_med, lat_p95, lat_max = _stats(latencies)
    name = "MjpegCamera" if reader == "mjpeg" else "StreamCamera (OpenCV)"
    return {"bench": "capture_age", "reader": name,
            "input": f"MJPEG {rate_hz:g} fps 640x480 loopback",
            "captures": captures, "superseded": superseded,
            "median_age_ms": age_med, "p95_age_ms": age_p95, "worst_age_ms": age_max,
            "median_wait_ms": wait_med, "worst_wait_ms": wait_max,
            "median_latency_ms": lat_med, "p95_latency_ms": lat_p95,
            "worst_latency_ms": lat_max, "frames_skipped_after_connect": skipped}


def bench_sim_camera(frames: int = 30, stream_s: float = 3.0) -> dict[str, Any]:
    robot = SimulatedRobot(seed=0)
    camera = SimulatedCamera.from_robot(robot, load_camera(), load_mount())
    camera.render()  # the background, drawn once
    times = []
    for _ in range(frames):
        t0 = time.perf_counter()
        camera.render()
        times.append((time.perf_counter() - t0) * 1e3)
    server = MjpegServer(camera.render_image, rate_hz=30.0)
    server.start()
    try:
        time.sleep(stream_s)
        achieved = server.achieved_rate_hz()
    finally:
        server.stop()
    med, p95, worst = _stats(times)
    return {"bench": "sim_camera_render", "input": "vision.render 640x480, cached background",
            "frames": frames, "median_ms": med, "p95_ms": p95, "worst_ms": worst,
            "max_fps_from_median": 1000.0 / med, "stream_fps_asked": 30.0,
            "stream_fps_achieved": achieved}


def bench_mavlink_round_trip(commands: int = 200) -> dict[str, Any]:
    vehicle = MavlinkVehicle(SimulatedRobot(seed=0))
    vehicle.start()
    times = []
    try:
        with MavlinkBackend(vehicle.connection_string) as backend:
            for _ in range(commands):
                t0 = time.perf_counter()
                backend.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                                     mavlink2.MAVLINK_MSG_ID_ATTITUDE, 50_000.0)
                times.append((time.perf_counter() - t0) * 1e3)
    finally:
        vehicle.stop()
    med, p95, worst = _stats(times)
    return {"bench": "mavlink_command_round_trip", "input": "SET_MESSAGE_INTERVAL, UDP loopback",
            "commands": commands, "median_ms": med, "p95_ms": p95, "worst_ms": worst,
            "mean_ms": statistics.fmean(times)}


CAPTURE_COLUMNS = ["reader", "input", "captures", "superseded", "median_age_ms", "p95_age_ms",
                   "worst_age_ms", "median_wait_ms", "median_latency_ms", "worst_latency_ms"]
RENDER_COLUMNS = ["input", "frames", "median_ms", "p95_ms", "max_fps_from_median",
                  "stream_fps_asked", "stream_fps_achieved"]
MAVLINK_COLUMNS = ["input", "commands", "median_ms", "p95_ms", "worst_ms"]


def camera_rows(quick: bool) -> dict[str, Any]:
    """The rows, measured one after the other."""
    n = 60 if quick else 300
    return {"capture_age": [bench_capture_age("mjpeg", captures=n),
                            bench_capture_age("opencv", captures=n)],
            "sim_camera_render": bench_sim_camera(frames=10 if quick else 30,
                                                  stream_s=1.5 if quick else 3.0),
            "mavlink_command_round_trip": bench_mavlink_round_trip(40 if quick else 200)}
