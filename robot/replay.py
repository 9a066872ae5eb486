"""Replay: feed a logged run's inputs to a fresh MissionCore and compare the results.

A run's event stream (robot.mission's topics, in the order the daemon wrote them) holds
the settings first, then every sensor sample, control tick, capture and locate call.
Replay feeds the samples, ticks and captures to robot.mission_core.MissionCore exactly as
the daemon did and locates wherever the daemon located; on the same version and
settings it reproduces every number (compared to 1e-9). `overrides` (dotted keys, as
`--set nav.source=gps_compass`) change the settings before the core is built; the
result then differs, and `differences` says by how much.

Nothing here reads a clock or drives hardware: replay runs as fast as the estimator.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from config.errors import InputError
from nav.samples import CompassReading, EncoderReading, GpsFix
from robot.mission import (
    TOPIC_CONFIG,
    TOPIC_IMAGE,
    TOPIC_LOCATE,
    TOPIC_POSE,
    TOPIC_TRUTH_TARGET,
)
from robot.mission_core import Capture, MissionCore
from robot.mission_settings import apply_overrides, settings_from_dict

TOLERANCE = 1e-9
# Result fields compared between the logged and the replayed result.
COMPARED = ("easting", "northing", "up", "covariance_enu", "ellipse_95", "ranges_m",
            "range_sigma_m", "triangulation_angle_deg", "reprojection_rms_px",
            "latitude", "longitude", "views")


@dataclass
class ReplayOutcome:
    run: str
    result: dict[str, Any] | None            # the replayed final locate (+ truth, error_m)
    logged: dict[str, Any] | None            # the logged final locate
    differences: dict[str, tuple[Any, Any]] = field(default_factory=dict)
    max_difference: float = 0.0
    events: int = 0
    sim_duration_s: float = 0.0
    wall_s: float = 0.0
    damage: str | None = None                # where a damaged log stopped
    overrides: list[tuple[str, Any]] = field(default_factory=list)
    locates: int = 0
    truth: dict[str, float] | None = None
    cpu_s: float = 0.0
    # wall seconds per part: "nav" (samples and ticks), "detect" (captures: decode and
    # detection), "locate", and "read" (the rest: reading and decoding the log, the loop)
    parts_s: dict[str, float] = field(default_factory=dict)

    @property
    def matches(self) -> bool:
        """The replayed result equals the logged one (to TOLERANCE), or both are absent."""
        if self.result is None or self.logged is None:
            return self.result is None and self.logged is None
        return not self.differences

    @property
    def speed_x(self) -> float:
        return self.sim_duration_s / self.wall_s if self.wall_s > 0 else math.inf


def _leaves(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            _leaves(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _leaves(f"{prefix}[{i}]", v, out)
    else:
        out[prefix] = value


def compare(logged: Mapping[str, Any], replayed: Mapping[str, Any],
            tolerance: float = TOLERANCE) -> tuple[dict[str, tuple[Any, Any]], float]:
    """Fields that differ by more than `tolerance` (absolute, or relative to the value's
    size when it is above 1), and the largest relative-or-absolute difference."""
    a: dict[str, Any] = {}
    b: dict[str, Any] = {}
    for key in COMPARED:
        _leaves(key, logged.get(key), a)
        _leaves(key, replayed.get(key), b)
    diffs: dict[str, tuple[Any, Any]] = {}
    worst = 0.0
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, int | float) and isinstance(y, int | float) \
                and not isinstance(x, bool) and not isinstance(y, bool):
            d = abs(float(x) - float(y)) / max(1.0, abs(float(x)))
            if math.isnan(d):
                d = 0.0 if (math.isnan(float(x)) and math.isnan(float(y))) else math.inf
            worst = max(worst, d)
            if d > tolerance:
                diffs[key] = (x, y)
        elif x != y:
            diffs[key] = (x, y)
            worst = math.inf
    return diffs, worst


def with_truth(result: dict[str, Any], truth: Mapping[str, float] | None) -> dict[str, Any]:
    if truth is None or "easting" not in result:
        return result
    out = dict(result)
    out["truth"] = dict(truth)
    out["error_m"] = math.hypot(result["easting"] - truth["easting"],
                                result["northing"] - truth["northing"])
    return out


def replay_events(events: Iterable[tuple[str, float, Any]], run: str = "<events>",
                  overrides: list[tuple[str, Any]] | None = None) -> ReplayOutcome:
    """Replay one run's event stream (topic, t_s, payload) in order.

    The first event must be the settings (robot.mission.TOPIC_CONFIG). A stream that
    ends early (a damaged log) replays up to where it ends.
    """
    overrides = list(overrides or [])
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    clock = time.perf_counter
    t_nav = t_detect = t_locate = 0.0
    iterator = iter(events)
    first = next(iterator, None)
    if first is None or first[0] != TOPIC_CONFIG:
        raise InputError(f"{run}: the log does not start with the mission settings "
                         f"({TOPIC_CONFIG}); not an avloc run log")
    data = first[2]
    if overrides:
        data = apply_overrides(data, overrides)
    settings = settings_from_dict(data, f"{run}: settings")
    core = MissionCore(settings)
    out = ReplayOutcome(run=run, result=None, logged=None, overrides=overrides)
    t_first = t_last = float(first[1])
    logged_result = None
    replayed = None
    n = 1
    for topic, t_s, payload in iterator:
        n += 1
        if isinstance(payload, EncoderReading | CompassReading | GpsFix):
            t0 = clock()
            core.add_sample(payload)
            t_nav += clock() - t0
        elif topic == TOPIC_POSE:
            t0 = clock()
            core.tick(t_s)
            t_nav += clock() - t0
            t_last = t_s
        elif topic == TOPIC_IMAGE:
            capture = payload if isinstance(payload, Capture) else Capture(**payload)
            t0 = clock()
            core.add_capture(capture)
            t_detect += clock() - t0
        elif topic == TOPIC_LOCATE:
            out.locates += 1
            if "easting" in payload:
                logged_result = dict(payload)
            t0 = clock()
            outcome = core.locate()
            t_locate += clock() - t0
            if outcome.result is not None:
                replayed = dict(outcome.data)
        elif topic == TOPIC_TRUTH_TARGET:
            out.truth = {"easting": payload["easting"], "northing": payload["northing"],
                         "up": payload["up"]}
    out.events = n
    out.sim_duration_s = t_last - t_first
    out.logged = with_truth(logged_result, out.truth) if logged_result else None
    out.result = with_truth(replayed, out.truth) if replayed else None
    if out.logged is not None and out.result is not None:
        out.differences, out.max_difference = compare(out.logged, out.result)
    out.wall_s = time.perf_counter() - wall0
    out.cpu_s = time.process_time() - cpu0
    out.parts_s = {"read": out.wall_s - t_nav - t_detect - t_locate, "nav": t_nav,
                   "detect": t_detect, "locate": t_locate}
    return out


def replay_run(path: str | Path, overrides: list[tuple[str, Any]] | None = None
               ) -> ReplayOutcome:
    """Replay a run folder (or its log.mcap). A damaged log replays up to the damage
    (`damage` says where); with no result then, the damage is raised (RunLogError:
    exit 2, naming the file and the byte offset)."""
    from robot.mission_log import events_from_log

    stream = events_from_log(path)
    try:
        out = replay_events(stream, str(path), overrides)
    except InputError:
        if stream.damage is not None:
            raise stream.damage from None
        raise
    if stream.damage is not None:
        out.damage = str(stream.damage)
        if out.result is None:
            raise stream.damage
    return out


def replay_summary(path: str | Path, overrides: list[tuple[str, Any]] | None = None
                   ) -> dict[str, Any]:
    """Plain data of one replay (what a worker process sends back)."""
    out = replay_run(path, overrides)
    return {"run": out.run, "result": out.result, "logged": out.logged,
            "matches": out.matches, "max_difference": out.max_difference,
            "differences": {k: list(v) for k, v in out.differences.items()},
            "events": out.events, "sim_duration_s": out.sim_duration_s, "wall_s": out.wall_s,
            "speed_x": out.speed_x, "cpu_s": out.cpu_s, "parts_s": out.parts_s,
            "damage": out.damage, "locates": out.locates,
            "overrides": [[k, v] for k, v in out.overrides]}
