"""`avloc run [MISSION.yaml]`: the mission daemon (robot/mission.py) from the command line.

Configuration: every section (camera, mount, nav, control + manoeuvre, detect, target,
sensors, mission, sim) comes from config/'s default files; `--config-dir DIR` takes any of
those files from DIR instead; MISSION.yaml (a `mission:` section, and optionally any other
section) overrides both; `--set dotted.key=value` and the option flags override last. A
bad field fails at start with one line naming the file and the field (exit 2).

Backend: `--sim` (the simulated robot and camera, in simulated time: much faster than
real time; `--realtime` paces it to the wall clock), or the hardware flags
`--gps URL --compass URL --motors URL --camera URL`, or `--mavlink URL --camera URL`.

Output: a run folder (`--out DIR`, default runs/<UTC time>) with result.json,
target.geojson, plot.png, captures/ and the run log; the result on stdout (one JSON
object with `--json`, else a short text); progress on stderr unless `--json`.
Exit status: 0 located within tolerance; 4 the mission ended without meeting its goal
(target not found, budget spent, a fail-safe; the reason is printed and in result.json);
1 an unexpected error (motors stopped first); 2 bad configuration; 130/143 SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from config.errors import InputError, short_repr
from config.loader import read_yaml
from robot.mission import EXIT_ERROR, Mission, MissionInterrupted, MissionOutcome
from robot.mission_report import write_report
from robot.mission_settings import (
    SECTIONS,
    MissionSettings,
    apply_overrides,
    parse_override,
    settings_from_dict,
    validate_section,
)
from tools import jsonout
from tools.options import new_dir, positive, real, seed


def _sections_of(path: Path) -> dict[str, Any]:
    """A mission file's sections (any of SECTIONS), each validated strictly."""
    data = read_yaml(path)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise InputError(f"{path}: expected a mapping of sections at the top")
    unknown = [k for k in data if k not in SECTIONS]
    if unknown:
        raise InputError(f"{path}: unknown section '{unknown[0]}' (known: "
                         f"{', '.join(SECTIONS)})")
    return {k: validate_section(k, v, str(path)) for k, v in data.items()}


def load_settings(config_dir: str | Path | None = None, mission_file: str | Path | None = None,
                  overrides: list[str] | None = None) -> MissionSettings:
    """The mission's settings: defaults <- --config-dir files <- MISSION.yaml <- --set.

    The files are composed by config.compose.load_config (each validated strictly, a YAML
    file in DIR that is not one of its CONFIG_FILES refused, naming it)."""
    from config.compose import load_config

    directory = Path(config_dir) if config_dir is not None else None
    if directory is not None and not directory.is_dir():
        raise InputError(f"--config-dir {directory}: not a directory")
    cfg = load_config(directory)
    values: dict[str, Any] = {
        "camera": cfg.camera, "mount": cfg.mount, "nav": cfg.nav, "control": cfg.controller,
        "manoeuvre": cfg.manoeuvre, "detect": cfg.detect, "target": cfg.target,
        "sensors": cfg.sensors, "mission": cfg.mission, "sim": cfg.sim}
    if mission_file is not None:
        values.update(_sections_of(Path(mission_file)))
    for name, schema in SECTIONS.items():
        if name not in values:
            values[name] = validate_section(name, {}, f"<default {schema.__name__}>")
    return with_overrides(MissionSettings(**values), overrides)


def with_overrides(settings: MissionSettings, overrides: list[str] | None) -> MissionSettings:
    """`settings` with `--set KEY=VALUE` overrides applied (validated as a whole again)."""
    if not overrides:
        return settings
    data = apply_overrides(settings.to_dict(), [parse_override(o) for o in overrides])
    return settings_from_dict(data, "--set")


def _run_folder(text: str) -> Path:
    """--out: a folder to create or an existing one without a log, writable (checked at
    parse time, before the mission starts; created only when it starts)."""
    path = Path(text)
    if (path / "log.mcap").exists():
        raise argparse.ArgumentTypeError(f"{short_repr(text)}: a run log is already there "
                                         "(choose a new run folder)")
    return new_dir(text)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", nargs="?", metavar="MISSION.yaml",
                        help="mission file (default: config/mission.yaml)")
    parser.add_argument("--config-dir", metavar="DIR",
                        help="take camera/mount/nav/control/detect/target/sensors/mission/sim "
                             ".yaml from DIR where present")
    backend = parser.add_argument_group("backend (one of)")
    backend.add_argument("--sim", action="store_true",
                         help="the built-in simulated robot and camera (simulated time)")
    backend.add_argument("--hil", nargs="?", type=positive(max=50.0), const=2.0, default=None,
                         metavar="RATE",
                         help="start the hardware-in-the-loop rig (`avloc hil`, simulated robot "
                              "on ptys, camera over MJPEG) at RATE x real time (default 2) and "
                              "run the mission through avloc's real drivers")
    backend.add_argument("--hil-option", action="append", default=[], metavar="OPT",
                         help="an extra `avloc hil` option (repeatable), e.g. "
                              "--hil-option=--gps-garbage=0.05")
    backend.add_argument("--gps", metavar="URL", help="NMEA GPS port (serial URL)")
    backend.add_argument("--compass", metavar="URL", help="compass port (serial URL)")
    backend.add_argument("--motors", metavar="URL", help="motor controller port (serial URL)")
    backend.add_argument("--camera", metavar="URL", help="camera: device, file or MJPEG URL")
    backend.add_argument("--mavlink", metavar="URL",
                         help="MAVLink rover (e.g. udpin:0.0.0.0:14550)")
    parser.add_argument("--clock-rate", type=positive(max=1000.0), default=1.0, metavar="RATE",
                        help="with hardware ports: simulated seconds per second of a rig "
                             "(the drivers' clock is RATE x monotonic)")
    parser.add_argument("--realtime", nargs="?", type=positive(max=1000.0), const=1.0,
                        default=None,
                        metavar="RATE",
                        help="with --sim: pace simulated time to the wall clock (RATE "
                             "simulated seconds per second, default 1)")
    parser.add_argument("--seed", type=seed, help="simulator seed (sim.seed)")
    parser.add_argument("--target-east", type=real(min=-1e5, max=1e5), metavar="M",
                        help="simulated target, metres east of the start")
    parser.add_argument("--target-north", type=real(min=-1e5, max=1e5), metavar="M",
                        help="simulated target, metres north of the start")
    parser.add_argument("--preset", metavar="NAME",
                        help="simulated GPS preset: omnistar (thesis) | single_point")
    parser.add_argument("--mode", choices=("closed_loop", "open_loop"),
                        help="acquisition: closed loop (GPS+compass/EKF waypoints) or open "
                             "loop (encoder turn-drive-turn-back)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a setting by its dotted key (repeatable), e.g. "
                             "nav.source=gps_compass")
    parser.add_argument("--out", metavar="DIR", type=_run_folder,
                        help="run folder (default: runs/<UTC time>)")
    parser.add_argument("--live", action="store_true",
                        help="also serve the run on a Foxglove WebSocket (127.0.0.1)")
    parser.add_argument("--json", action="store_true",
                        help="print the result as one JSON object; no progress")


def settings_for_args(args: argparse.Namespace) -> MissionSettings:
    overrides = list(args.set)
    if getattr(args, "mavlink", None) and not any(o.strip().startswith("nav.source=")
                                                  for o in overrides):
        overrides.insert(0, "nav.source=gps_compass")  # an autopilot gives no wheel counts
    if args.seed is not None:
        overrides.append(f"sim.seed={args.seed}")
    if args.target_east is not None:
        overrides.append(f"mission.simulation.target_east_m={args.target_east}")
    if args.target_north is not None:
        overrides.append(f"mission.simulation.target_north_m={args.target_north}")
    if args.mode is not None:
        overrides.append(f"mission.mode={args.mode}")
    settings = load_settings(args.config_dir, args.mission, overrides)
    if args.preset is not None:
        if args.preset not in ("omnistar", "single_point", "custom"):
            raise InputError(f"--preset {args.preset!r}: expected omnistar, single_point or "
                             "custom")
        assert settings.sim is not None
        settings = settings.replace(sim=settings.sim.with_changes(gps={"preset": args.preset}))
    return settings


def open_log(run_dir: Path, settings: MissionSettings, clock: Any, *, block: bool = False,
             live: bool = False) -> tuple[Any, Any]:
    """The run's MCAP log (robot/runlog.py) and the mission's sink writing to it.

    `block`: in simulated time the daemon outpaces any disk, so the log waits for room
    rather than drop a message (replay needs every one); on hardware it never blocks."""
    from robot import runlog
    from robot.mission_log import RunLogSink

    metadata = {"command": "avloc run", "settings": settings.to_dict()}
    kwargs: dict[str, Any] = {"clock": clock, "live": live}
    if block:
        kwargs["block"] = True
    log = runlog.RunLog.open(run_dir, metadata, **kwargs)
    return log, RunLogSink(log, settings.detect.detector)


def default_run_dir() -> Path:
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    base = Path("runs") / stamp
    path, k = base, 1
    while path.exists():
        k += 1
        path = base.with_name(f"{stamp}-{k}")
    return path


class _Signals:
    """SIGINT/SIGTERM raise MissionInterrupted in the loop; afterwards they are only noted
    (the report is still written)."""

    def __init__(self) -> None:
        self.pending: int | None = None
        self._old: dict[int, Any] = {}

    def _raise(self, signum: int, frame: Any) -> None:
        raise MissionInterrupted(signum)

    def _note(self, signum: int, frame: Any) -> None:
        self.pending = signum

    def arm(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._raise)

    def defer(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._note)

    def restore(self) -> None:
        for sig, handler in self._old.items():
            signal.signal(sig, handler)


def _text_summary(result: Mapping[str, Any], log_path: Path | None) -> str:
    lines = []
    if "easting" in result:
        zone = result.get("utm", {})
        lines.append(f"target: easting {result['easting']:.2f} m, northing "
                     f"{result['northing']:.2f} m (UTM {zone.get('zone', '?')}"
                     f"{zone.get('hemisphere', '')}), up {result['up']:.2f} m")
        if result.get("latitude") is not None:
            lines.append(f"        lat {result['latitude']:.7f}, lon {result['longitude']:.7f}")
        e = result["ellipse_95"]
        lines.append(f"95 % ellipse: semi-major {e['semi_major_m']:.2f} m, semi-minor "
                     f"{e['semi_minor_m']:.2f} m, orientation {e['orientation_deg']:.1f} deg "
                     f"({result['covariance_method']})")
        if "error_m" in result:
            inside = "inside" if result.get("inside_ellipse_95") else "OUTSIDE"
            lines.append(f"error against the simulator's truth: {result['error_m']:.2f} m "
                         f"({inside} the 95 % ellipse)")
    else:
        lines.append("no target location")
    for p in result.get("plans", []):
        achieved = p.get("achieved_semi_major_m")
        lines.append(f"view {p['view']}: predicted semi-major {p['predicted_semi_major_m']:.2f} m"
                     f", achieved {'-' if achieved is None else f'{achieved:.2f} m'}")
    lines.append(f"status: {result['status']} ({result['reason']}); {result['views']} views, "
                 f"{result['path_m']:.1f} m driven, {result['duration_s']:.1f} s")
    files = result.get("files", {})
    lines.append(f"run folder: {result['run_dir']}")
    for key in ("plot", "geojson"):
        if key in files:
            lines.append(f"  {key}: {files[key]}")
    if log_path is not None:
        lines.append(f"  log: {log_path}")
    return "\n".join(lines)


@dataclass
class _Backend:
    robot: Any
    camera: Any
    pacer: Any
    truth_pose: Any = None            # () -> (easting, northing, heading) when simulated
    truth_target: tuple[float, float, float] | None = None
    clock: Any = None
    closers: list[Any] = field(default_factory=list)
    rig_stats: dict[str, Any] | None = None   # `avloc hil`'s statistics, once stopped

    def close(self) -> None:
        for close in reversed(self.closers):
            try:
                close()
            except Exception:  # every part gets closed
                pass
        self.closers = []


def _start_rig(args: argparse.Namespace, settings: MissionSettings,
               run_dir: Path | None = None) -> tuple[Any, dict[str, Any]]:
    """`avloc hil` as a child process; its endpoints (the first line it prints)."""
    import subprocess
    import tempfile

    import yaml

    s = settings.mission.simulation
    # The rig simulates the mission's robot (sim section: seed, GPS preset, ...) and renders
    # through the mission's camera and mount: written for it, read before its first line.
    data = settings.to_dict()
    with tempfile.TemporaryDirectory(prefix="avloc-run-rig-") as tmp:
        files = {}
        for name in ("sim", "camera", "mount"):
            if name in data:
                files[name] = Path(tmp) / f"{name}.yaml"
                files[name].write_text(yaml.safe_dump({name: data[name]}), encoding="utf-8")
        cmd = [sys.executable, "-m", "tools.cli", "hil", "--rate", repr(args.hil),
               "--target-east", repr(s.target_east_m), "--target-north", repr(s.target_north_m),
               *[f"--{name}={path}" for name, path in files.items()]]
        if args.seed is not None:
            cmd.append(f"--seed={args.seed}")  # the rig's fault draws
        if run_dir is not None:  # the rig's truth (the robot's true path) beside the run
            cmd.append(f"--truth-dir={run_dir / 'rig'}")
        cmd += ["--no-mavlink", *args.hil_option]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = proc.stdout.readline() if proc.stdout is not None else ""
    try:
        endpoints = json.loads(line)
    except json.JSONDecodeError:
        proc.kill()
        _, err = proc.communicate(timeout=10)
        last = (err or "").strip().splitlines()[-1:] or ["no output"]
        raise InputError(f"--hil: the rig did not start: {last[0]}") from None
    return proc, endpoints


def _stop_rig(proc: Any) -> dict[str, Any] | None:
    """Stop the rig; its statistics (the last line it writes to stderr: what it sent, every
    fault it injected, the last duty the motor controller was given), None if absent."""
    err = ""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=20)
    except Exception:
        proc.kill()
        _, err = proc.communicate()
    for line in reversed((err or "").strip().splitlines()):
        try:
            stats = json.loads(line)
        except json.JSONDecodeError:
            continue
        return stats if isinstance(stats, dict) else None
    return None


def open_backend(args: argparse.Namespace, settings: MissionSettings,
                 run_dir: Path | None = None) -> _Backend:
    hardware = [args.gps, args.compass, args.motors, args.mavlink]
    chosen = sum([bool(args.sim), args.hil is not None, any(hardware)])
    if chosen > 1:
        raise InputError("choose one backend: --sim, --hil, or hardware ports")
    if chosen == 0:
        raise InputError("no backend: give --sim, --hil, or --gps/--compass/--motors/--camera")
    if args.sim:
        if args.realtime is not None and not args.realtime > 0:
            raise InputError(f"--realtime: RATE must be > 0 (got {args.realtime})")
        from robot.mission_sim import build_sim

        rig = build_sim(settings, realtime=args.realtime)
        return _Backend(rig.robot, rig.camera, rig.pacer, rig.truth_pose_utm, rig.target_utm,
                        rig.robot.now_s)
    from robot.mission_hw import FrameCamera, RealtimePacer, open_camera_source
    from robot.serial_link import scaled_clock

    if args.mavlink:
        return _open_mavlink(args, settings)
    from robot.serial_backend import SerialRobot

    backend = _Backend(None, None, None)
    try:
        if args.hil is not None:
            if not args.hil > 0:
                raise InputError(f"--hil: RATE must be > 0 (got {args.hil})")
            proc, ends = _start_rig(args, settings, run_dir)

            def stop_rig() -> None:
                backend.rig_stats = _stop_rig(proc)

            backend.closers.append(stop_rig)
            rate = float(args.hil)
            # The drivers open the rig's stable links, never its /dev/pts/N: an injected
            # unplug frees that number, any process may be given it next (another rig, a
            # terminal), and a driver reopening it reads a stranger. Three concurrent
            # `--hil` missions at load 20 swapped streams that way (one daemon drove on
            # another rig's compass and a third rig's GPS: 3 of 3 ended with exit 4).
            links = ends["links"]
            gps, compass, motors, camera = links["gps"], links["compass"], links["motors"], \
                ends.get("camera")
            if not camera:
                raise InputError("--hil: the rig has no camera in this build (robot/camera.py, "
                                 "robot/mjpeg.py)")
            utm, t = ends["utm"], ends["target"]
            backend.truth_target = (utm["origin_easting_m"] + t["east_m"],
                                    utm["origin_northing_m"] + t["north_m"], t["up_m"])
        else:
            if not (args.gps and args.motors and args.camera):
                raise InputError("hardware needs --gps URL, --motors URL and --camera URL "
                                 "(--compass URL unless the GPS port also gives headings)")
            rate = float(args.clock_rate)
            gps, compass, motors, camera = args.gps, args.compass, args.motors, args.camera
        clock = scaled_clock(rate)
        backend.clock = clock
        source = open_camera_source(camera)
        backend.closers.append(source.close)
        robot = SerialRobot(gps, compass, motors, clock=clock).start()
        backend.closers.append(robot.close)
        backend.robot, backend.camera = robot, FrameCamera(source, clock)
        backend.pacer = RealtimePacer(rate)
    except BaseException:
        backend.close()
        raise
    return backend


def _open_mavlink(args: argparse.Namespace, settings: MissionSettings) -> _Backend:
    """`--mavlink URL --camera URL`: an autopilot-driven rover (robot.mission_hw.MavlinkRobot
    over robot.mavlink_backend.MavlinkBackend), the camera as for serial ports."""
    from robot.mavlink_backend import MavlinkBackend, MavlinkConfig
    from robot.mission_hw import FrameCamera, MavlinkRobot, RealtimePacer, open_camera_source
    from robot.serial_link import scaled_clock

    if settings.mission.mode != "closed_loop":
        raise InputError("--mavlink: open loop needs wheel encoders; the autopilot drives by "
                         "waypoint (--mode closed_loop)")
    if any(o.strip().startswith("nav.source=") for o in args.set) and \
            settings.nav.source != "gps_compass":
        raise InputError(f"--mavlink: nav.source {settings.nav.source} needs wheel encoders; "
                         "use gps_compass")
    if not args.camera:
        raise InputError("--mavlink needs --camera URL (a device, a file or an MJPEG URL)")
    rate = float(args.clock_rate)
    clock = scaled_clock(rate)
    # Link timeouts run on the daemon's clock; the autopilot heartbeats at 1 Hz real time.
    defaults = MavlinkConfig()
    config = MavlinkConfig(link_timeout_s=defaults.link_timeout_s * rate,
                           heartbeat_timeout_s=defaults.heartbeat_timeout_s * rate)
    backend = _Backend(None, None, None, clock=clock)
    try:
        source = open_camera_source(args.camera)
        backend.closers.append(source.close)
        robot = MavlinkRobot(MavlinkBackend(args.mavlink, config, clock=clock).connect())
        backend.closers.append(robot.close)
        backend.robot, backend.camera = robot, FrameCamera(source, clock)
        backend.pacer = RealtimePacer(rate)
    except BaseException:
        backend.close()
        raise
    return backend


def run(args: argparse.Namespace) -> int:
    settings = settings_for_args(args)
    quiet = args.json

    def progress(text: str) -> None:
        if not quiet:
            print(text, file=sys.stderr, flush=True)

    run_dir = Path(args.out) if args.out else default_run_dir()
    if (run_dir / "log.mcap").exists():
        raise InputError(f"{run_dir}: a run is already there (choose a new --out)")
    backend = open_backend(args, settings, run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        log, sink = open_log(run_dir, settings, backend.clock, block=bool(args.sim),
                             live=args.live)
        if args.live and log.live_port is not None:
            progress(f"live: Foxglove WebSocket on ws://127.0.0.1:{log.live_port}")
        signals = _Signals()
        signals.arm()
        try:
            mission = Mission(settings, backend.robot, backend.camera, backend.pacer, sink=sink,
                              progress=progress, truth=backend.truth_pose,
                              truth_target=backend.truth_target)
            outcome: MissionOutcome = mission.run()
        finally:
            signals.defer()
            backend.close()  # motors stopped (again), ports closed, the rig stopped
        try:
            stats = log.close()
            extra: dict[str, Any] = {"log": {"path": str(run_dir / "log.mcap"),
                                             "messages": stats.messages,
                                             "dropped": stats.dropped,
                                             "bytes": stats.bytes_written}}
            if backend.rig_stats is not None:
                extra["rig"] = backend.rig_stats
            result = write_report(run_dir, outcome, truth_utm=backend.truth_target,
                                  plot=settings.mission.report.plot,
                                  annotate=settings.mission.report.annotate, extra=extra)
        finally:
            signals.restore()
    finally:
        backend.close()
    log_path = run_dir / "log.mcap"
    if args.json:
        print(jsonout.dumps(result, indent=1))
    else:
        print(_text_summary(result, log_path))
    if outcome.status == "error":
        print(f"avloc run: error: {outcome.reason}", file=sys.stderr)
        return EXIT_ERROR
    if outcome.exit_code and not args.json and outcome.status != "interrupted":
        print(f"avloc run: mission {outcome.status}: {outcome.reason}", file=sys.stderr)
    if signals.pending is not None and outcome.status != "interrupted":
        return 128 + signals.pending
    return outcome.exit_code
