"""`avloc hil`: the simulated robot on real serial ports, until SIGINT/SIGTERM.

The first line on stdout is one JSON object naming the endpoints (the strings a client
passes to pyserial): {"gps": "/dev/pts/N", "compass": ..., "motors": ..., "mavlink": ...,
"camera": ..., "links": {...}, "rate": r, "target": {...}, ...}. `links` are stable paths
(symlinks) that survive an injected unplug, when the pty itself is replaced. At the end
one JSON line of statistics goes to stderr (what was sent, every fault injected).

Settings: config/hil.yaml (--config), the robot: config/sim.yaml (--sim); flags override.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from typing import Any

from config.compose import load_camera, load_mount, load_sim_config, load_target
from config.errors import InputError, short_repr, validate
from config.loader import default_path, read_yaml
from robot.hil import HilRig, sim_for_rig
from robot.hil_config import HilConfig
from tools.options import check_real, out_dir, positive, real, seed


def _at_for(at: str, dur: str) -> tuple[float, float]:
    """A fault window's start (>= 0) and length (> 0), simulated seconds."""
    return (check_real(float(at), "AT_S", min=0.0),
            check_real(float(dur), "FOR_S", min=0.0, min_open=True))


def _window(text: str) -> dict[str, float]:
    try:
        at, dur = _at_for(*text.split(":"))
    except (TypeError, ValueError) as err:
        why = str(err) if "finite" in str(err) else "expected AT_S:FOR_S"
        raise argparse.ArgumentTypeError(f"{why} (got {short_repr(text)})") from None
    return {"at_s": at, "for_s": dur}


def _unplug(text: str) -> dict[str, Any]:
    try:
        port, at, dur = text.split(":")
        at_s, for_s = _at_for(at, dur)
    except (TypeError, ValueError) as err:
        why = (str(err) if "finite" in str(err)
               else "expected PORT:AT_S:FOR_S, PORT gps|compass|motors")
        raise argparse.ArgumentTypeError(f"{why} (got {short_repr(text)})") from None
    return {"port": port, "at_s": at_s, "for_s": for_s}


def _jump(text: str) -> list[float]:
    try:
        values = [check_real(float(v), "a jump value") for v in text.split(":")]
    except ValueError as err:
        if "finite" in str(err):
            raise argparse.ArgumentTypeError(f"{err} (got {short_repr(text)})") from None
        values = []
    if len(values) != 4:
        raise argparse.ArgumentTypeError(
            f"expected AT_S:FOR_S:D_EAST_M:D_NORTH_M (got {short_repr(text)})")
    at, dur, *_ = values
    if at < 0 or dur <= 0:
        raise argparse.ArgumentTypeError(f"AT_S must be >= 0 and FOR_S > 0 "
                                         f"(got {short_repr(text)})")
    return values


def configure(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a("--config", metavar="YAML", default=None, help="rig settings (default config/hil.yaml)")
    a("--sim", metavar="YAML", default=None, help="the robot (default config/sim.yaml)")
    # Ranges as in robot/hil_config.py, checked here so a bad flag stops at parse time.
    a("--rate", type=positive(max=50.0), default=None,
      help="simulated seconds per real second")
    a("--lat", type=real(min=-80.0, max=84.0), default=None, help="start latitude, degrees")
    a("--lon", type=real(min=-180.0, max=180.0), default=None,
      help="start longitude, degrees")
    a("--heading", type=real(min=-360.0, max=360.0), default=None,
      help="start heading, degrees from north")
    a("--target-range", type=positive(max=2000.0), default=None, metavar="M",
      help="target range ahead")
    a("--target-bearing", type=real(min=-180.0, max=180.0), default=None, metavar="DEG",
      help="target bearing off the start heading")
    a("--target-east", type=real(min=-1e5, max=1e5), default=None, metavar="M")
    a("--target-north", type=real(min=-1e5, max=1e5), default=None, metavar="M")
    a("--compass-sentence", choices=("HDG", "HDM", "HDT", "THS"), default=None)
    a("--no-mavlink", action="store_true", help="no MAVLink vehicle")
    a("--no-camera", action="store_true", help="no MJPEG camera")
    a("--camera", metavar="YAML", default=None, help="camera model (default config/camera.yaml)")
    a("--mount", metavar="YAML", default=None, help="camera mount (default config/mount.yaml)")
    a("--truth-dir", type=out_dir, metavar="DIR", default=None,
      help="write truth.json (target, origin, the robot's true path) there at the end")
    a("--duration", type=positive(max=1e6), default=None, metavar="S",
      help="stop after S real seconds (default: until SIGINT/SIGTERM)")
    f = parser.add_argument_group("faults (times in simulated seconds)")
    b = f.add_argument
    b("--seed", type=seed, default=None, help="fault random seed")
    probability = real(min=0.0, max=1.0)
    for stream in ("gps", "compass"):
        b(f"--{stream}-garbage", type=probability, default=None, metavar="P",
          help=f"probability of noise bytes before a {stream} sentence")
        b(f"--{stream}-bad-checksum", type=probability, default=None, metavar="P")
        b(f"--{stream}-drop", type=probability, default=None, metavar="P")
        b(f"--{stream}-latency", type=real(min=0.0, max=10.0), default=None, metavar="S")
    b("--gps-dropout", type=_window, action="append", default=[], metavar="AT:FOR")
    b("--gps-jump", type=_jump, action="append", default=[], metavar="AT:FOR:DE:DN")
    b("--compass-spike-rate", type=real(min=0.0, max=1000.0), default=None, metavar="HZ")
    b("--unplug", type=_unplug, action="append", default=[], metavar="PORT:AT:FOR")
    b("--motors-lost-reply", type=probability, default=None, metavar="P")
    b("--motors-bad-crc", type=probability, default=None, metavar="P")
    b("--camera-stall", type=_window, action="append", default=[], metavar="AT:FOR")


def _mapping(value: Any, source: str) -> dict[str, Any]:
    """A YAML section that must be a mapping (null: empty); else one line naming it."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise InputError(f"{source}: must be a mapping (got {short_repr(value)})")
    return value


def _set(d: dict[str, Any], path: str, value: Any, source: str = "hil") -> None:
    if value is None:
        return
    *head, last = path.split(".")
    where = source
    for key in head:
        where += f".{key}"
        d[key] = _mapping(d.get(key), where)
        d = d[key]
    d[last] = value


def rig_config(args: argparse.Namespace) -> HilConfig:
    path = args.config or default_path("hil.yaml")
    data = read_yaml(path) or {}
    if not isinstance(data, dict) or "hil" not in data:
        raise InputError(f"{path}: missing top-level section 'hil'")
    cfg: dict[str, Any] = dict(_mapping(data["hil"], f"{path}: hil"))
    source = f"{path}: hil"
    _set(cfg, "rate", args.rate, source)
    _set(cfg, "start.lat_deg", args.lat, source)
    _set(cfg, "start.lon_deg", args.lon, source)
    _set(cfg, "start.heading_deg", args.heading, source)
    _set(cfg, "target.range_m", args.target_range, source)
    _set(cfg, "target.bearing_deg", args.target_bearing, source)
    _set(cfg, "target.east_m", args.target_east, source)
    _set(cfg, "target.north_m", args.target_north, source)
    _set(cfg, "compass.sentence", args.compass_sentence, source)
    _set(cfg, "faults.seed", args.seed, source)
    for stream in ("gps", "compass"):
        for flag, key in (("garbage", "garbage_rate"), ("bad_checksum", "bad_checksum_rate"),
                          ("drop", "drop_rate"), ("latency", "latency_s")):
            _set(cfg, f"faults.{stream}.{key}", getattr(args, f"{stream}_{flag}"), source)
    faults = cfg["faults"] = _mapping(cfg.get("faults"), f"{path}: hil.faults")
    for key, extra in (("gps_dropouts", args.gps_dropout), ("gps_jumps", args.gps_jump),
                       ("unplug", args.unplug), ("camera_stalls", args.camera_stall)):
        if extra:
            logged = faults.get(key) or []
            if not isinstance(logged, list):
                raise InputError(f"{path}: hil.faults.{key}: must be a list "
                                 f"(got {short_repr(logged)})")
            faults[key] = [*logged, *extra]
    _set(cfg, "faults.compass_spike_rate_hz", args.compass_spike_rate, source)
    _set(cfg, "faults.motors_lost_reply_rate", args.motors_lost_reply, source)
    _set(cfg, "faults.motors_bad_crc_rate", args.motors_bad_crc, source)
    if args.no_mavlink:
        _set(cfg, "mavlink.enabled", False, source)
    if args.no_camera:
        _set(cfg, "camera.enabled", False, source)
    return validate(HilConfig, cfg, str(path))


def _optional(module: str) -> Any:
    """mavcam's modules (MAVLink vehicle, camera, MJPEG server), None if not in this build."""
    import importlib

    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as err:
        if err.name == module:
            return None
        raise


def attach_mavlink(rig: HilRig) -> Any:
    mod = _optional("robot.mavlink_vehicle")
    if mod is None or not rig.config.mavlink.enabled:
        return None
    # The rig steps the simulation and fans the samples out; the vehicle drives the wheels
    # only in GUIDED/HOLD (in MANUAL the RoboClaw port does).
    vehicle = mod.MavlinkVehicle(rig.sim, lock=rig.sim_lock, step_robot=False,
                                 time_scale=rig.config.rate, pull_sensors=False)
    rig.attach_vehicle(vehicle, vehicle.start())
    return vehicle


def attach_camera(rig: HilRig, camera_path: str | None, mount_path: str | None) -> Any:
    cam_mod, mjpeg = _optional("robot.camera"), _optional("robot.mjpeg")
    if cam_mod is None or mjpeg is None or not rig.config.camera.enabled:
        return None
    import math

    from vision.render import TargetPlacement

    e, n, up = rig.target_enu()
    facing = math.degrees(math.atan2(-e, -n))  # its face looks back at the start
    target = TargetPlacement.standing(e, n, facing, center_up_m=up, spec=load_target())
    cam = cam_mod.SimulatedCamera.from_robot(rig.sim, load_camera(camera_path),
                                             load_mount(mount_path), target, lock=rig.sim_lock)
    server = mjpeg.MjpegServer(cam.render_image, rate_hz=rig.config.camera.rate_hz,
                               jpeg_quality=rig.config.camera.jpeg_quality)
    rig.attach_camera(server, server.start())
    return server


def run(args: argparse.Namespace) -> int:
    config = rig_config(args)
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration: must be > 0 (got {args.duration})")
    sim = sim_for_rig(config, load_sim_config(args.sim))
    rig = HilRig(config, sim)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set())
                for s in (signal.SIGINT, signal.SIGTERM)}
    vehicle = server = None
    try:
        vehicle = attach_mavlink(rig)
        server = attach_camera(rig, args.camera, args.mount)
        endpoints = rig.start()
        print(json.dumps(endpoints), flush=True)
        if args.duration is not None:
            timer = threading.Timer(args.duration, stop.set)
            timer.daemon = True
            timer.start()
        rig.run(stop)
    finally:
        for part in (vehicle, server):
            if part is not None:
                part.stop()
        rig.close(truth_dir=args.truth_dir)
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(json.dumps(rig.stats.as_dict()), file=sys.stderr, flush=True)
    return 0
