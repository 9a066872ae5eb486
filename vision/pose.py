"""Where a camera is in the world: robot position + heading + the camera mount.

A view's pose comes from the GPS antenna's easting/northing (UTM, metres), the heading
(degrees clockwise from north, already in the grid frame the coordinates use), and the
camera mount: the camera's offset from the antenna in the body frame (forward, left, up,
metres) and its yaw (added to the heading), pitch (positive up) and roll.

Positions are local ENU about an `origin_en` (easting, northing) so the numbers stay
small; Up is above the local ground at the robot (the antenna sits at up = 0 unless the
mount says otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pydantic
from numpy.typing import NDArray
from pydantic.dataclasses import dataclass as checked_dataclass

from config.errors import STRICT_CONFIG
from nav.frames import heading_deg_to_yaw_rad, rotation_world_body, rotation_world_camera


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class CameraMount:
    """The camera's placement on the robot (DESIGN.md, "camera mount")."""

    forward_m: float = pydantic.Field(default=0.0, ge=-1000.0, le=1000.0)
    left_m: float = pydantic.Field(default=0.0, ge=-1000.0, le=1000.0)
    up_m: float = pydantic.Field(default=0.0, ge=-1000.0, le=1000.0)
    yaw_deg: float = pydantic.Field(default=0.0, ge=-360.0, le=360.0)
    pitch_deg: float = pydantic.Field(default=0.0, ge=-90.0, le=90.0)
    roll_deg: float = pydantic.Field(default=0.0, ge=-180.0, le=180.0)

    @property
    def offset_body_m(self) -> NDArray[np.float64]:
        return np.array([self.forward_m, self.left_m, self.up_m])


@dataclass(frozen=True)
class CameraPose:
    """Camera centre in local ENU metres and the rotation camera -> world (X_w = R X_c + C)."""

    center_enu_m: NDArray[np.float64]
    r_world_camera: NDArray[np.float64]

    def to_camera(self, points_enu_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """World points (N, 3) into this camera's frame."""
        return (np.asarray(points_enu_m, dtype=float).reshape(-1, 3) - self.center_enu_m) \
            @ self.r_world_camera


def camera_pose(easting_m: float, northing_m: float, heading_deg: float, mount: CameraMount,
                origin_en: tuple[float, float] = (0.0, 0.0)) -> CameraPose:
    """The camera pose of one view, in local ENU about `origin_en`."""
    yaw = float(heading_deg_to_yaw_rad(heading_deg))
    antenna = np.array([easting_m - origin_en[0], northing_m - origin_en[1], 0.0])
    center = antenna + rotation_world_body(yaw) @ mount.offset_body_m
    rot = rotation_world_camera(heading_deg, mount.yaw_deg, mount.pitch_deg, mount.roll_deg)
    return CameraPose(center_enu_m=center, r_world_camera=rot)


def relative_pose(first: CameraPose, second: CameraPose) -> tuple[NDArray, NDArray]:
    """(R, T) with X2 = R X1 + T for a point in camera 1 and camera 2 frames (DESIGN.md)."""
    r = second.r_world_camera.T @ first.r_world_camera
    t = second.r_world_camera.T @ (first.center_enu_m - second.center_enu_m)
    return r, t
