"""The mission's event stream to and from the MCAP run log (robot/runlog.py).

`RunLogSink` takes the daemon's events (robot.mission's topics) and writes each through
the run log's typed calls, so Foxglove shows the path, captures, detections and the
estimate; `events_from_log` reads a run log back into the same event stream, in log
order, for robot/replay.py, and reports where a damaged log stopped.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nav.samples import CompassReading, EncoderReading, GpsFix, PoseEstimate, WheelCommand
from robot import runlog
from robot.mission import (
    TOPIC_COMMAND,
    TOPIC_COMPASS,
    TOPIC_CONFIG,
    TOPIC_DETECTION,
    TOPIC_ENCODERS,
    TOPIC_GPS,
    TOPIC_IMAGE,
    TOPIC_LOCATE,
    TOPIC_PLAN,
    TOPIC_POSE,
    TOPIC_STATE,
    TOPIC_TRUTH,
    TOPIC_TRUTH_TARGET,
)
from robot.mission_core import Capture, CaptureOutcome
from vision.detect import DetectionResult

# log_event names of the mission's own channels
EVENT_NAMES = {TOPIC_CONFIG: "config", TOPIC_TRUTH_TARGET: "sim_target", TOPIC_TRUTH: "truth",
               TOPIC_PLAN: "plan"}
TOPIC_OF_EVENT = {name: topic for topic, name in EVENT_NAMES.items()}


class RunLogSink:
    """robot.mission.EventSink over a robot.runlog.RunLog."""

    def __init__(self, log: runlog.RunLog, detector: str = "") -> None:
        self.log = log
        self.detector = detector

    def write(self, topic: str, t_s: float, payload: Any) -> None:
        log = self.log
        if isinstance(payload, GpsFix):
            log.log_gps(payload)
        elif isinstance(payload, CompassReading):
            log.log_compass(payload)
        elif isinstance(payload, EncoderReading):
            log.log_encoders(payload)
        elif topic == TOPIC_POSE:
            log.log_tick(t_s)
            if payload.get("valid"):
                log.log_pose(PoseEstimate(payload["pose_t_s"], payload["x_m"], payload["y_m"],
                                          payload["yaw_rad"],
                                          np.asarray(payload["covariance"], dtype=float)))
        elif topic == TOPIC_COMMAND:
            log.log_command(WheelCommand(payload["left"], payload["right"]), t_s)
        elif topic == TOPIC_IMAGE:
            log.log_capture(t_s, payload.data, format=payload.format)
        elif topic == TOPIC_DETECTION:
            outcome: CaptureOutcome = payload
            result = None
            if outcome.detection is not None:
                result = DetectionResult(detector=self.detector, candidates=(outcome.detection,))
            log.log_detection(t_s, outcome.index, result, detector=self.detector)
        elif topic == TOPIC_LOCATE:
            if "easting" in payload:
                log.log_locate(t_s, payload)
            else:
                log.log_event("locate_failed", t_s, payload)
        elif topic == TOPIC_STATE:
            log.log_state(payload["state"], payload["reason"], t_s)
        elif topic == TOPIC_PLAN:
            log.log_waypoints(t_s, [(payload["x_m"], payload["y_m"])],
                              reason=f"view {payload['view']}")
            log.log_event("plan", t_s, payload)
        elif topic in EVENT_NAMES:
            log.log_event(EVENT_NAMES[topic], t_s, payload)
        else:
            log.log_event(topic, t_s, payload)


@dataclass
class LogStream:
    """The event stream of one run log; `damage` is set once iteration has stopped early."""

    path: Path
    damage: runlog.RunLogError | None = None
    metadata: dict[str, str] | None = None

    def __iter__(self) -> Iterator[tuple[str, float, Any]]:
        # Only the kinds _event turns into events are decoded (the logged poses, commands,
        # detections and states are outputs replay recomputes: skipped undecoded).
        reader = runlog.RunReader(self.path, kinds=EVENT_KINDS)
        try:
            for record in reader:
                event = _event(record)
                if event is not None:
                    yield event
        finally:
            self.damage = reader.damage
            self.metadata = getattr(reader, "metadata", None)


EVENT_KINDS = ("gps", "compass", "encoders", "tick", "capture", "locate", "event")


def _event(record: runlog.LogRecord) -> tuple[str, float, Any] | None:
    kind, value = record.kind, record.value
    if kind == "gps":
        return TOPIC_GPS, value.t_s, value
    if kind == "compass":
        return TOPIC_COMPASS, value.t_s, value
    if kind == "encoders":
        return TOPIC_ENCODERS, value.t_s, value
    if kind == "tick":
        return TOPIC_POSE, value.t_s, None
    if kind == "capture":
        return TOPIC_IMAGE, value.t_s, Capture(value.t_s, value.format, value.data)
    if kind == "locate":
        return TOPIC_LOCATE, value.t_s, value.result
    if kind == "event":
        if value.name == "locate_failed":
            return TOPIC_LOCATE, value.t_s, value.data
        topic = TOPIC_OF_EVENT.get(value.name)
        if topic is not None:
            return topic, value.t_s, value.data
    return None


def events_from_log(path: str | Path) -> LogStream:
    """The event stream of a run folder or log.mcap (iterate it; then read `.damage`)."""
    return LogStream(runlog.log_path(path))
