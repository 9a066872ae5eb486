"""Schema of a mission file (config/mission.yaml, `mission:`): what `avloc run` does.

Every field has a default, so `avloc run --sim` needs no file. Loading (YAML, one-line
errors naming the file and field) happens above robot/ (config.compose.load_mission,
composed by tools/run.py); this module only declares the validated, frozen model.

Distances are metres in the run's local ENU frame, measured from where the robot stands
when the mission starts; headings degrees clockwise from north; times seconds.
"""

from __future__ import annotations

from typing import Literal

import pydantic
from pydantic import Field

from config.errors import STRICT_CONFIG

# Validated like every config (config.errors.validate: pydantic's strict JSON mode, so a
# number must be a number: "2.5", true and yes are refused, 3.0 where an integer belongs).
_STRICT = pydantic.ConfigDict(**STRICT_CONFIG, frozen=True)

MissionMode = Literal["closed_loop", "open_loop"]


class _Model(pydantic.BaseModel):
    model_config = _STRICT


class SearchConfig(_Model):
    """Finding the target for view 1: capture, and if it is not in view turn in place by
    `step_deg` and look again, up to `max_turn_deg` in total."""

    step_deg: float = Field(30.0, gt=0.0, le=180.0)  # below the camera's field of view
    max_turn_deg: float = Field(360.0, ge=0.0, le=720.0)
    # A later view that misses the target looks this far either side of the prediction.
    reacquire_steps: int = Field(2, ge=0, le=8)


class BaselineConfig(_Model):
    """Where the later views are taken from.

    auto: from view 1's bearing and a range prior (known-size ranging of the target's
    apparent diameter), the viewpoint that minimises the predicted covariance within the
    field of view (with a margin), the distance budget and the geofence. waypoints: the
    listed (east, north) points in turn, metres from the start.
    """

    mode: Literal["auto", "waypoints"] = "auto"
    waypoints: tuple[tuple[float, float], ...] = ()
    max_leg_m: float = Field(15.0, gt=0.0)          # one drive between two views
    min_leg_m: float = Field(2.0, gt=0.0)
    min_standoff_m: float = Field(5.0, ge=0.0)      # never plan closer to the target
    fov_margin_deg: float = Field(4.0, ge=0.0)      # keep the predicted target this far in
    # A flat target seen from views this far apart (angle at the target) gets too oblique.
    max_view_angle_deg: float = Field(50.0, gt=0.0, le=170.0)
    # Views nearer collinear than this (angle at the target) are not planned: the bound
    # then credits most of the range to the vertical pixels, which the estimate does not
    # bear out (predicted 1.6 m, achieved 6.9 m at 11 degrees).
    min_view_angle_deg: float = Field(20.0, ge=0.0, le=90.0)
    range_prior_sigma_fraction: float = Field(0.1, gt=0.0, le=1.0)  # of the apparent size
    grid_step_m: float = Field(1.0, gt=0.0)
    grid_step_deg: float = Field(10.0, gt=0.0, le=90.0)

    @pydantic.model_validator(mode="after")
    def _consistent(self) -> BaselineConfig:
        if self.mode == "waypoints" and not self.waypoints:
            raise ValueError("mode 'waypoints' needs at least one waypoint")
        if self.min_view_angle_deg > self.max_view_angle_deg:
            raise ValueError(f"min_view_angle_deg must be <= max_view_angle_deg (got "
                             f"{self.min_view_angle_deg} > {self.max_view_angle_deg})")
        if self.min_leg_m > self.max_leg_m:
            raise ValueError(f"min_leg_m must be <= max_leg_m (got {self.min_leg_m} > "
                             f"{self.max_leg_m})")
        return self


class SettleConfig(_Model):
    """Before a capture: stopped for `min_s`, and the heading steady within
    `heading_tolerance_deg` over the last `window_s`; given up after `max_s`."""

    min_s: float = Field(0.6, ge=0.0)
    window_s: float = Field(0.4, gt=0.0)
    heading_tolerance_deg: float = Field(1.0, gt=0.0)
    max_s: float = Field(5.0, gt=0.0)
    face_tolerance_deg: float = Field(1.5, gt=0.0)  # turning to face the predicted target


class StartConfig(_Model):
    """The mission starts once the navigation pose is this good (the EKF needs a moment
    after the first fix to settle its heading from the compass)."""

    max_sigma_position_m: float = Field(3.0, gt=0.0)
    max_sigma_heading_deg: float = Field(5.0, gt=0.0)


class FailsafeConfig(_Model):
    """Limits that stop the motors and end the mission."""

    gps_timeout_s: float = Field(2.5, gt=0.0)
    compass_timeout_s: float = Field(1.0, gt=0.0)
    encoders_timeout_s: float = Field(0.5, gt=0.0)
    camera_timeout_s: float = Field(5.0, gt=0.0)
    pose_timeout_s: float = Field(1.0, gt=0.0)       # stale or invalid pose for this long
    geofence_radius_m: float = Field(60.0, gt=0.0)   # from the start
    startup_timeout_s: float = Field(60.0, gt=0.0)   # for the first fix and heading
    max_mission_s: float = Field(900.0, gt=0.0)
    max_path_m: float = Field(120.0, gt=0.0)         # distance budget over the mission
    max_drive_s: float = Field(120.0, gt=0.0)        # one leg


class SimulationConfig(_Model):
    """The simulated scene (`--sim`): where the target stands, metres from the start."""

    target_east_m: float = 5.0
    target_north_m: float = 20.0
    target_center_up_m: float = Field(0.75, ge=0.0)
    # The target faces the start (plus this turn, clockwise): the thesis's setting.
    target_facing_offset_deg: float = Field(0.0, ge=-90.0, le=90.0)
    jpeg_quality: int = Field(90, ge=1, le=100)
    image_noise_sigma_dn: float = Field(2.0, ge=0.0)


class GroundGateConfig(_Model):
    """A detection smaller than a disc of the target's diameter would look where its line of
    sight meets the ground (vision.plausibility) is not the target: ground specks far below
    the horizon. `tilt_margin_deg`: the robot's pitch and the mount's error allowed for;
    `size_fraction`: of that least size, a detection must have."""

    enabled: bool = True
    tilt_margin_deg: float = Field(3.0, ge=0.0, le=45.0)
    size_fraction: float = Field(0.5, gt=0.0, le=1.0)


class ReportConfig(_Model):
    plot: bool = True
    annotate: bool = True


class MissionConfig(_Model):
    """One mission (config/mission.yaml)."""

    mode: MissionMode = "closed_loop"
    tolerance_m: float = Field(2.5, gt=0.0)   # 95 % ellipse semi-major to stop at
    max_views: int = Field(4, ge=2, le=20)
    control_rate_hz: float = Field(50.0, gt=0.0, le=500.0)
    # Each view's noise for `locate`: "nav" = the navigation source's covariance at the
    # capture (position and heading), "sensors" = config/sensors.yaml's fixed sigmas.
    view_sigma: Literal["nav", "sensors"] = "nav"
    start: StartConfig = StartConfig()
    search: SearchConfig = SearchConfig()
    baseline: BaselineConfig = BaselineConfig()
    settle: SettleConfig = SettleConfig()
    failsafe: FailsafeConfig = FailsafeConfig()
    simulation: SimulationConfig = SimulationConfig()
    ground_gate: GroundGateConfig = GroundGateConfig()
    report: ReportConfig = ReportConfig()
