"""The deterministic heart of a mission: a time-ordered event stream in, estimates out.

Everything that turns inputs into estimates lives here, and nothing else: the navigation
source (nav.sources: encoders, GPS + compass, or the EKF), the target detector
(vision.detect) and the triangulation with its covariance (vision.locate). The daemon
(robot/mission.py) feeds it live, from the drivers; replay (robot/replay.py) feeds it the
same events from a run log. Given the same settings and the same events in the same order,
it computes the same numbers, bit for bit: it reads no clock, draws no random number it
does not seed, and keeps no state outside itself.

Events, each a method:
- `add_sample(GpsFix | CompassReading | EncoderReading)`: a sensor sample;
- `tick(t_s)`: a control tick; the navigation source is asked for its pose at t_s (the
  EKF predicts up to it, so the ticks are part of the stream);
- `add_capture(Capture)`: a camera frame (encoded bytes, exactly as logged); the target
  is detected in it and, if found, a view is formed with the pose at the frame's time;
- `locate()`: triangulate the views so far.

The navigation source is created at the first valid GPS fix, which also places the run's
LocalEnuFrame (UTM in the fix's zone); dead reckoning (`nav.source: encoders`) starts
from that fix and the latest compass heading, the thesis's "known starting position".
In open-loop mode a second, encoder-only dead reckoning from (0, 0, north) runs beside it
for the manoeuvre, which only needs relative motion.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from config.errors import DegenerateGeometryError, InputError
from nav.ekf import PoseClone, gate_distance, gps_sigma_m
from nav.frames import (
    heading_deg_to_yaw_rad,
    heading_difference_deg,
    pose_covariance_yaw_to_heading,
    yaw_rad_to_heading_deg,
)
from nav.geodesy import LocalEnuFrame, compass_to_grid_heading_deg
from nav.samples import CompassReading, EncoderReading, GpsFix, PoseEstimate
from nav.sources import DeadReckoningSource, EkfSource, NavSource, make_source
from robot.mission_settings import MissionSettings
from vision.detect import Detection, detect
from vision.locate import LocateResult, locate, parse_problem
from vision.plausibility import first_plausible
from vision.ranging import range_from_known_size

Sample = GpsFix | CompassReading | EncoderReading


@dataclass(frozen=True)
class Capture:
    """One camera frame as the camera delivered it: encoded bytes (JPEG or PNG) and the
    time it was exposed, on the backend's clock."""

    t_s: float
    format: str  # "jpeg" | "png"
    data: bytes
    frame_id: str = "camera"


@dataclass(frozen=True)
class View:
    """A capture in which the target was found, with the pose it was taken from."""

    index: int                 # capture number in the run (0-based)
    t_s: float
    x_m: float                 # local ENU of the antenna
    y_m: float
    easting: float
    northing: float
    heading_deg: float         # grid heading of the robot
    pixel: tuple[float, float]
    diameter_px: float
    sigma_position_m: float
    sigma_heading_deg: float
    range_prior_m: float
    range_prior_sigma_m: float
    bearing_deg: float         # grid bearing of the target's ray (heading + pixel offset)
    heading_source: str = "nav"  # SettledPose.heading_source of the view's pose
    window_poses: int = 1        # navigation poses the view's pose was formed from

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class CaptureOutcome:
    index: int
    t_s: float
    detection: Detection | None
    view: View | None
    reason: str  # "found" | "not_found" | "no_pose" | "unreadable"

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"capture": self.index, "t_s": self.t_s,
                               "found": self.detection is not None, "reason": self.reason}
        if self.detection is not None:
            out.update(self.detection.to_dict())
        if self.view is not None:
            out["view"] = self.view.to_dict()
        return out


@dataclass(frozen=True)
class SettledPose:
    """The pose a view is taken from, formed over the settle window (the robot stopped).

    One navigation pose is one draw of a filter that a single bad sample can throw off (a
    compass spike accepted after a scheduling gap moved the EKF heading 21 deg for the
    whole of a capture). Over the `settle.window_s` up to the last control tick before the
    frame the robot stands still, so every tick's pose in it estimates the same thing: the
    pose is the mean of those within a robust band about their median, and its covariance
    the mean of their covariances
    (they are strongly correlated, so averaging does not shrink it) plus their scatter.
    Where the navigation source reads the compass, the heading is checked against the
    robust mean of the window's compass readings (grid): when they disagree beyond the
    EKF's gate, the navigation heading is not trusted and the compass mean replaces it,
    with the compass's sigma (undivided: its bias does not average out) plus its scatter.
    """

    pose: PoseEstimate
    poses: int                    # navigation poses in the window
    rejected: int                 # of those, outside the robust band
    compass: int                  # compass readings in the window
    heading_source: str           # "nav" | "compass" (nav disagreed) | "nav_unchecked"
    nav_minus_compass_deg: float  # NaN when unchecked

    @property
    def consistent(self) -> bool:
        return self.heading_source != "compass"


@dataclass(frozen=True)
class ViewLink:
    """What ties a view's pose to the navigation filter: the filter's clone of its pose at
    the capture (None when the source does not clone) and the settled pose the view was
    given (its mean and covariance)."""

    clone: PoseClone | None
    settled: PoseEstimate
    heading_from_compass: bool


def joint_view_covariance(clone_joint: np.ndarray, links: Sequence[ViewLink]) -> np.ndarray:
    """The joint covariance (3N x 3N over easting m, northing m, heading deg) of N views
    whose poses are settled poses, from the filter's joint covariance of their clones
    (x, y, yaw; cross terms exact).

    A view's pose is the robust mean of the settle window's poses (SettledPose), not the
    clone (the filter's pose at the capture, the robot standing still since). Under the
    filter's posterior the clone's error is N(0, P_clone) and the settled mean differs
    from the clone by the known offset d = settled - clone, so the settled mean's mean
    squared error is P_clone + d d^T: that is the view's own block; its cross terms with
    the other views are the clones' (the offset is a constant). Where the heading came
    from the compass (the filter's was not trusted), the view's heading has the settled
    (compass) variance and no correlation with anything.
    """
    cov = np.array(clone_joint, dtype=float, copy=True)
    for k, link in enumerate(links):
        assert link.clone is not None
        c, sp = link.clone.pose, link.settled
        d = np.array([sp.x_m - c.x_m, sp.y_m - c.y_m,
                      math.remainder(sp.yaw_rad - c.yaw_rad, 2.0 * math.pi)])
        h = 3 * k + 2
        if link.heading_from_compass:
            d[2] = 0.0
            cov[h, :] = 0.0
            cov[:, h] = 0.0
            cov[h, h] = float(np.asarray(sp.covariance)[2, 2])
        cov[3 * k:3 * k + 3, 3 * k:3 * k + 3] += np.outer(d, d)
    out = pose_covariance_yaw_to_heading(cov)
    return 0.5 * (out + out.T)


def half_fov_deg(cx_px: float, width_px: int, fx_px: float) -> float:
    """The horizontal half field of view (deg) to the nearer image edge from the principal
    point (pixel centres 0.5 px inside the edges)."""
    return math.degrees(math.atan(min(cx_px + 0.5, width_px - cx_px - 0.5) / fx_px))


def reacquire_headings_deg(face_deg: float, half_fov: float, steps: int) -> list[float]:
    """Where a later view looks when it misses the target: `steps` turns of 0.8 half field
    of view (so consecutive views overlap) either side of the heading the mission meant
    to face, nearest first and the positive side first."""
    step_deg = 0.8 * half_fov
    return [face_deg + sign * k * step_deg for k in range(1, steps + 1)
            for sign in (1.0, -1.0)]


def _robust_keep(offsets: np.ndarray, floor: float) -> np.ndarray:
    """Mask of the values within max(3 MAD-sigma, floor) of their median."""
    med = float(np.median(offsets))
    mad_sigma = 1.4826 * float(np.median(np.abs(offsets - med)))
    return np.abs(offsets - med) <= max(3.0 * mad_sigma, floor)


@dataclass
class LocateOutcome:
    result: LocateResult | None
    views: int
    error: str | None = None   # why there is no result
    data: dict[str, Any] = field(default_factory=dict)  # result.to_dict() + views


def decode_capture(capture: Capture) -> np.ndarray | None:
    """The grey image of a capture, or None when its bytes do not decode."""
    buf = np.frombuffer(capture.data, dtype=np.uint8)
    if buf.size == 0:
        return None
    image = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return image


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


class MissionCore:
    """Navigation + detection + triangulation over one event stream (deterministic)."""

    def __init__(self, settings: MissionSettings) -> None:
        self.settings = settings
        self.frame: LocalEnuFrame | None = None
        self.nav: NavSource | None = None
        zero = PoseEstimate(0.0, 0.0, 0.0, float(heading_deg_to_yaw_rad(0.0)), np.zeros((3, 3)))
        # Relative dead reckoning for the open-loop manoeuvre only (it costs a tenth of
        # the EKF's time; closed loop never reads it).
        self.odometry: DeadReckoningSource | None = (DeadReckoningSource(settings.nav, None, zero)
                                               if settings.mission.mode == "open_loop" else None)
        self.pose: PoseEstimate | None = None
        self.odometry_pose: PoseEstimate = zero
        self.last_compass: CompassReading | None = None
        self.first_fix: GpsFix | None = None
        self.captures = 0
        self.views: list[View] = []
        self.view_links: list[ViewLink] = []  # one a view, in order
        self.outcomes: list[CaptureOutcome] = []
        self.results: list[LocateOutcome] = []
        self.events = 0
        # Recent navigation poses (one per tick) and compass grid headings, for the
        # settled pose of a capture; kept a little longer than the settle window.
        self._history_s = 2.0 * settings.mission.settle.window_s + 1.0
        self._poses: deque[tuple[float, PoseEstimate]] = deque()  # (tick t_s, pose)
        self._compass_grid: deque[tuple[float, float]] = deque()

    # ---- events --------------------------------------------------------------------------
    def add_sample(self, sample: Sample) -> None:
        self.events += 1
        if isinstance(sample, EncoderReading):
            if self.odometry is not None:
                self.odometry.add_encoder(sample)
            if self.nav is not None:
                self.nav.add_encoder(sample)
        elif isinstance(sample, CompassReading):
            if _finite(sample.t_s, sample.heading_deg):
                self.last_compass = sample
                if self.frame is not None:
                    grid = compass_to_grid_heading_deg(
                        sample.heading_deg, self.settings.nav.ekf.declination_deg,
                        self.frame.convergence_deg, sample.is_true)
                    self._compass_grid.append((float(sample.t_s), float(grid)))
                    while self._compass_grid and \
                            self._compass_grid[0][0] < sample.t_s - self._history_s:
                        self._compass_grid.popleft()
            if self.nav is not None:
                self.nav.add_compass(sample)
        elif isinstance(sample, GpsFix):
            if self.nav is None:
                self._start_nav(sample)
            if self.nav is not None:
                self.nav.add_gps(sample)
        else:
            raise TypeError(f"not a sensor sample: {type(sample).__name__}")

    def _start_nav(self, fix: GpsFix) -> None:
        cfg = self.settings.nav
        if not _finite(fix.t_s, fix.lat_deg, fix.lon_deg):
            return
        sigmas = gps_sigma_m(fix, cfg.ekf.gps)
        if sigmas is None:
            return
        if cfg.source == "encoders" and self.last_compass is None:
            return  # dead reckoning needs a starting heading too
        self.frame = LocalEnuFrame.at(fix.lat_deg, fix.lon_deg)
        self.first_fix = fix
        initial = None
        if cfg.source == "encoders":
            c = self.last_compass
            assert c is not None
            grid_deg = compass_to_grid_heading_deg(c.heading_deg, cfg.ekf.declination_deg,
                                                   self.frame.convergence_deg, c.is_true)
            var_yaw = math.radians(cfg.ekf.sigma_compass_deg) ** 2
            initial = PoseEstimate(fix.t_s, 0.0, 0.0, float(heading_deg_to_yaw_rad(grid_deg)),
                                   np.diag([sigmas[0] ** 2, sigmas[1] ** 2, var_yaw]))
        self.nav = make_source(cfg, self.frame, initial)

    def tick(self, t_s: float) -> PoseEstimate | None:
        """The navigation pose at control tick `t_s` (None before the first fix)."""
        self.events += 1
        if self.odometry is not None:
            self.odometry_pose = self.odometry.pose()
        if self.nav is None:
            self.pose = None
            return None
        self.pose = self.nav.pose(t_s)
        pose = self.pose
        if pose is not None and _finite(pose.t_s, pose.x_m, pose.y_m, pose.yaw_rad):
            self._poses.append((float(t_s), pose))
            while self._poses and self._poses[0][0] < t_s - self._history_s:
                self._poses.popleft()
        return self.pose

    def settled_pose(self, t_s: float) -> SettledPose | None:
        """The pose over the settle window ending at `t_s` (see SettledPose); None without
        a finite navigation pose at `t_s`."""
        if self.nav is None or self.frame is None:
            return None
        settle = self.settings.mission.settle
        # The window ends at the last control tick: a capture waits for a fresh frame
        # (0.45 s through the loaded rig) with no ticks meanwhile, and the navigation pose
        # at the frame's time is then a prediction whose covariance has grown with it
        # (and asking for it would move the filter past the samples still to come). The
        # robot stands still from the tick to the frame: settle made sure.
        t_ref = min(t_s, self._poses[-1][0]) if self._poses else t_s
        t0 = t_ref - settle.window_s
        poses = [p for t, p in self._poses if t0 <= t <= t_ref]
        if not poses:
            now = self.nav.pose(t_s)
            if now is None or not _finite(now.x_m, now.y_m, now.yaw_rad):
                return None
            poses = [now]
        ref_pose = poses[-1]
        ref = ref_pose.heading_deg
        d = np.array([float(heading_difference_deg(p.heading_deg, ref)) for p in poses])
        covs = np.array([np.asarray(p.covariance, dtype=float) for p in poses])
        sigma_h_deg = math.degrees(math.sqrt(max(float(np.median(covs[:, 2, 2])), 0.0)))
        keep = _robust_keep(d, max(settle.heading_tolerance_deg, 3.0 * sigma_h_deg))
        xy = np.array([(p.x_m, p.y_m) for p in poses])
        kept_xy = xy[keep]
        # Positions: the same band idea, on the distance from the median position.
        dist = np.hypot(*(kept_xy - np.median(kept_xy, axis=0)).T)
        sigma_p = math.sqrt(max(float(np.median(covs[keep][:, 0, 0] + covs[keep][:, 1, 1])),
                                0.0))
        keep_idx = np.flatnonzero(keep)[_robust_keep(dist, max(3.0 * sigma_p, 0.05))]
        mask = np.zeros(len(poses), dtype=bool)
        mask[keep_idx] = True
        heading = ref + float(np.mean(d[mask]))
        x, y = (float(v) for v in np.mean(xy[mask], axis=0))
        cov = np.mean(covs[mask], axis=0)
        if mask.sum() > 1:
            scatter = np.diag([float(np.var(xy[mask, 0])), float(np.var(xy[mask, 1])),
                               math.radians(float(np.std(d[mask]))) ** 2])
            cov = cov + scatter
        source, diff = "nav_unchecked", math.nan
        compass = [h for t, h in self._compass_grid if t0 <= t <= t_s]
        if self.settings.nav.source in ("ekf", "gps_compass") and len(compass) >= 3:
            sigma_c = self.settings.nav.ekf.sigma_compass_deg
            c = np.array([float(heading_difference_deg(h, ref)) for h in compass])
            c = c[_robust_keep(c, 3.0 * sigma_c)]
            c_mean = ref + float(np.mean(c))
            diff = float(heading_difference_deg(heading, c_mean))
            limit = gate_distance(self.settings.nav.ekf.gate.probability, 1) * math.sqrt(
                math.radians(sigma_c) ** 2 + float(cov[2, 2]))
            if abs(math.radians(diff)) <= limit:
                source = "nav"
            else:
                source = "compass"
                heading = c_mean
                var_h = math.radians(sigma_c) ** 2 + math.radians(float(np.std(c))) ** 2
                cov = cov.copy()
                cov[2, :] = 0.0
                cov[:, 2] = 0.0
                cov[2, 2] = var_h
        pose = PoseEstimate(float(t_s), x, y, float(heading_deg_to_yaw_rad(heading)),
                            0.5 * (cov + cov.T))
        return SettledPose(pose, len(poses), int(len(poses) - mask.sum()), len(compass),
                           source, diff)

    @property
    def ready(self) -> bool:
        """A fix and a heading, both settled: the mission can start."""
        if self.pose is None or self.last_compass is None:
            return False
        cov = np.asarray(self.pose.covariance, dtype=float)
        if not np.all(np.isfinite(cov)):
            return False
        start = self.settings.mission.start
        sigma_pos = math.sqrt(max(float(np.linalg.eigvalsh(cov[:2, :2])[-1]), 0.0))
        sigma_head = math.degrees(math.sqrt(max(float(cov[2, 2]), 0.0)))
        return sigma_pos <= start.max_sigma_position_m and \
            sigma_head <= start.max_sigma_heading_deg

    def add_capture(self, capture: Capture) -> CaptureOutcome:
        self.events += 1
        index = self.captures
        self.captures += 1
        image = decode_capture(capture)
        if image is None:
            outcome = CaptureOutcome(index, capture.t_s, None, None, "unreadable")
            self.outcomes.append(outcome)
            return outcome
        s = self.settings
        found = detect(image, s.detect.detector, s.detect, s.target)
        det = self.best_plausible(found.candidates)
        if det is None:
            outcome = CaptureOutcome(index, capture.t_s, None, None, "not_found")
        else:
            settled = self.settled_pose(capture.t_s)
            if settled is None:
                outcome = CaptureOutcome(index, capture.t_s, det, None, "no_pose")
            else:
                view = self._view(index, capture.t_s, settled, det)
                self.views.append(view)
                self.view_links.append(self._link(settled))
                outcome = CaptureOutcome(index, capture.t_s, det, view, "found")
        self.outcomes.append(outcome)
        return outcome

    def best_plausible(self, candidates: Sequence[Detection]) -> Detection | None:
        """The best-ranked candidate that could be the target where it is seen
        (mission.ground_gate, vision.plausibility), or None."""
        s = self.settings
        gate = s.mission.ground_gate
        if not gate.enabled:
            return candidates[0] if candidates else None
        return first_plausible(candidates, s.camera, s.mount, s.target.diameter_m,
                               tilt_margin_deg=gate.tilt_margin_deg,
                               size_fraction=gate.size_fraction)

    def _link(self, settled: SettledPose) -> ViewLink:
        """Clone the filter's pose for a new view (an EKF source only): the joint covariance
        of the views' poses is then the filter's (nav.ekf: stochastic cloning). The filter
        stands at its latest sample, at or after the settle window's last tick; the robot
        has stood still since (settle), so its pose now is the view's."""
        clone = self.nav.filter.clone_pose() if isinstance(self.nav, EkfSource) else None
        return ViewLink(clone, settled.pose, settled.heading_source == "compass")

    def pose_covariance(self, views: Sequence[View] | None = None) -> np.ndarray | None:
        """The joint covariance of the views' poses (3N x 3N over easting m, northing m,
        heading deg; joint_view_covariance), or None unless every view has a filter clone
        and `mission.view_sigma` is `nav`."""
        views = self.views if views is None else views
        if self.settings.mission.view_sigma != "nav" or not isinstance(self.nav, EkfSource):
            return None
        links = {v.index: link for v, link in zip(self.views, self.view_links, strict=True)}
        chosen = [links.get(v.index) for v in views]
        if any(link is None or link.clone is None for link in chosen):
            return None
        ids = [link.clone.clone_id for link in chosen]  # type: ignore[union-attr]
        return joint_view_covariance(self.nav.filter.clone_covariance(ids),
                                     chosen)  # type: ignore[arg-type]

    def _view(self, index: int, t_s: float, settled: SettledPose, det: Detection) -> View:
        s = self.settings
        assert self.frame is not None
        pose = settled.pose
        if s.mission.view_sigma == "nav":
            cov = np.asarray(pose.covariance, dtype=float)
            sigma_pos = math.sqrt(max(float(np.linalg.eigvalsh(cov[:2, :2]).max()), 0.0))
            sigma_head = math.degrees(math.sqrt(max(float(cov[2, 2]), 0.0)))
        else:
            sigma_pos = s.sensors.gps.sigma_position_m
            sigma_head = s.sensors.compass.sigma_heading_deg
        u, v = float(det.center_px[0]), float(det.center_px[1])
        range_m, range_sigma = range_from_known_size(
            s.target.diameter_m, det.diameter_px, s.camera,
            sigma_size_px=s.mission.baseline.range_prior_sigma_fraction * det.diameter_px,
            pixel=(u, v))
        heading = pose.heading_deg
        ray = s.camera.normalized_from_pixels(np.array([[u, v]]))[0]
        bearing = float(yaw_rad_to_heading_deg(heading_deg_to_yaw_rad(
            heading + s.mount.yaw_deg + math.degrees(math.atan(float(ray[0]))))))
        return View(index=index, t_s=t_s, x_m=pose.x_m, y_m=pose.y_m,
                    easting=self.frame.origin_e_m + pose.x_m,
                    northing=self.frame.origin_n_m + pose.y_m, heading_deg=heading,
                    pixel=(u, v), diameter_px=float(det.diameter_px),
                    sigma_position_m=sigma_pos, sigma_heading_deg=sigma_head,
                    range_prior_m=float(range_m), range_prior_sigma_m=float(range_sigma),
                    bearing_deg=bearing, heading_source=settled.heading_source,
                    window_poses=settled.poses - settled.rejected)

    def problem(self, views: Sequence[View] | None = None) -> dict[str, Any]:
        """The `avloc locate` problem of the views (plain data, as its JSON)."""
        s = self.settings
        assert self.frame is not None
        views = self.views if views is None else views
        cam = s.camera
        sigma: dict[str, Any] = s.sensors.locate_sigma()
        m = s.mount
        data: dict[str, Any] = {
            "camera": {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
                       "width": cam.width, "height": cam.height,
                       "distortion": list(cam.distortion)},
            "mount": {"forward_m": m.forward_m, "left_m": m.left_m, "up_m": m.up_m,
                      "yaw_deg": m.yaw_deg, "pitch_deg": m.pitch_deg, "roll_deg": m.roll_deg},
            "sigma": sigma,
            "views": [{"easting": v.easting, "northing": v.northing,
                       "heading_deg": v.heading_deg, "pixel": [v.pixel[0], v.pixel[1]],
                       "sigma": {"position_m": v.sigma_position_m,
                                 "heading_deg": v.sigma_heading_deg}} for v in views],
            "utm": {"zone": self.frame.zone.zone, "hemisphere": self.frame.zone.hemisphere},
            "heading_reference": "grid",
        }
        joint = self.pose_covariance(views)
        if joint is not None:
            # The filter's joint covariance of the views' poses, cross terms included (a
            # GPS bias shared by fixes seconds apart, the heading change the encoders
            # measured): it replaces the per-view sigmas, and locate runs its fused
            # estimator over pixels and pose priors.
            data["pose_covariance"] = joint.tolist()
        elif self.nav is not None and not isinstance(self.nav, DeadReckoningSource):
            # Per-view sigmas: the views' positions come from GPS fixes seconds apart,
            # whose errors share the receiver's slowly wandering bias (the EKF's own model,
            # nav.ekf.gps); locate shares it between the views by each capture's time
            # rather than take them as independent (which averages the bias away).
            # Dead reckoning's errors are no GPS bias: its views stay as they are.
            gps = s.nav.ekf.gps
            sigma["position_bias_fraction"] = gps.bias_variance_fraction
            sigma["position_bias_tau_s"] = gps.bias_tau_s
            for view, v in zip(data["views"], views, strict=True):
                view["time_s"] = v.t_s
        return data

    def locate(self) -> LocateOutcome:
        """Triangulate all views so far (a LocateOutcome with `error` when it cannot)."""
        self.events += 1
        n = len(self.views)
        if n < 2:
            outcome = LocateOutcome(None, n, f"{n} view(s): at least 2 are needed")
        else:
            try:
                result = locate(parse_problem(self.problem(), "mission views"))
            except (DegenerateGeometryError, InputError) as err:
                outcome = LocateOutcome(None, n, str(err))
            else:
                data = result.to_dict()
                data["views"] = n
                data["local_east_m"] = float(result.easting - self.frame.origin_e_m)
                data["local_north_m"] = float(result.northing - self.frame.origin_n_m)
                outcome = LocateOutcome(result, n, None, data)
        self.results.append(outcome)
        return outcome

    @property
    def latest(self) -> LocateOutcome | None:
        """The most recent locate with a result."""
        for outcome in reversed(self.results):
            if outcome.result is not None:
                return outcome
        return None
