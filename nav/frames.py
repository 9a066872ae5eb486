"""The one home of avloc's frame and angle conventions (see DESIGN.md, "Frames").

- world: local ENU metres (x East, y North, z Up) from UTM in one fixed zone;
- heading: degrees clockwise from (grid or true) north in [0, 360) at every interface;
- yaw: radians counter-clockwise from East, inside only: yaw = radians(90 - heading);
- body: x forward, y left, z up; pitch positive nose-up, roll positive right side down;
- camera: OpenCV, x right, y down, z along the optical axis.

Everyone converts through these functions; nobody re-derives them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

TWO_PI = 2.0 * math.pi

# Columns are the camera axes expressed in the body frame:
# camera x (right) = -body y, camera y (down) = -body z, camera z (optical axis) = body x.
R_BODY_CAMERA: NDArray[np.float64] = np.array(
    [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
)
R_BODY_CAMERA.setflags(write=False)


def wrap_angle_rad(angle_rad: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap to (-pi, pi]."""
    if type(angle_rad) is float:
        # Python's float % is numpy's floor-mod (fmod, then one add when the signs differ),
        # so this is the same number without numpy's per-call cost (the EKF wraps often).
        return math.pi - (math.pi - angle_rad) % TWO_PI
    a = np.asarray(angle_rad, dtype=float)
    wrapped = np.pi - np.mod(np.pi - a, TWO_PI)
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def wrap_deg_180(angle_deg: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap a heading difference to (-180, 180] degrees."""
    if isinstance(angle_deg, float):  # as wrap_angle_rad: Python's % is numpy's mod
        return float(180.0 - (180.0 - angle_deg) % 360.0)
    a = np.asarray(angle_deg, dtype=float)
    wrapped = 180.0 - np.mod(180.0 - a, 360.0)
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def wrap_heading_deg(heading_deg: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap a heading to [0, 360) degrees."""
    if isinstance(heading_deg, float):  # the same number without numpy's per-call cost
        wrapped = float(heading_deg % 360.0)
        return 0.0 if wrapped >= 360.0 else wrapped
    h = np.mod(np.asarray(heading_deg, dtype=float), 360.0)
    h = np.where(h >= 360.0, 0.0, h)  # mod of a tiny negative can round up to 360
    return float(h) if h.ndim == 0 else h


def heading_deg_to_yaw_rad(heading_deg: ArrayLike) -> NDArray[np.float64] | float:
    """Clockwise-from-north degrees to counter-clockwise-from-East radians, in (-pi, pi]."""
    if isinstance(heading_deg, float):  # math.radians is numpy's x * (pi / 180)
        return wrap_angle_rad(math.radians(90.0 - heading_deg))
    return wrap_angle_rad(np.radians(90.0 - np.asarray(heading_deg, dtype=float)))


def yaw_rad_to_heading_deg(yaw_rad: ArrayLike) -> NDArray[np.float64] | float:
    """Counter-clockwise-from-East radians to clockwise-from-north degrees, in [0, 360)."""
    if isinstance(yaw_rad, float):  # math.degrees is numpy's x * (180 / pi)
        return wrap_heading_deg(90.0 - math.degrees(yaw_rad))
    return wrap_heading_deg(90.0 - np.degrees(np.asarray(yaw_rad, dtype=float)))


def pose_covariance_yaw_to_heading(covariance: ArrayLike) -> NDArray[np.float64]:
    """A covariance over N poses' (x m, y m, yaw rad), 3N x 3N, as over (easting m,
    northing m, heading deg): J C J^T with J the Jacobian of yaw_rad_to_heading_deg per
    pose (-180 / pi on the angle, 1 on the position)."""
    cov = np.asarray(covariance, dtype=float)
    jac = np.kron(np.eye(cov.shape[0] // 3), np.diag([1.0, 1.0, -180.0 / math.pi]))
    return jac @ cov @ jac.T


def heading_difference_deg(to_deg: ArrayLike, from_deg: ArrayLike) -> NDArray[np.float64] | float:
    """Signed turn from `from_deg` to `to_deg`, in (-180, 180]: positive is clockwise."""
    if isinstance(to_deg, float) and isinstance(from_deg, float):
        return wrap_deg_180(float(to_deg - from_deg))
    return wrap_deg_180(np.asarray(to_deg, dtype=float) - np.asarray(from_deg, dtype=float))


def bearing_deg(d_east_m: ArrayLike, d_north_m: ArrayLike) -> NDArray[np.float64] | float:
    """Heading (clockwise from north, [0, 360)) of the vector (d_east, d_north)."""
    return wrap_heading_deg(np.degrees(np.arctan2(d_east_m, d_north_m)))


def rot_x(angle_rad: float) -> NDArray[np.float64]:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> NDArray[np.float64]:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> NDArray[np.float64]:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_world_body(yaw_rad: float, pitch_rad: float = 0.0, roll_rad: float = 0.0) -> NDArray:
    """Rotation taking body-frame (FLU) vectors to ENU world vectors.

    Z-Y-X order: yaw about Up, then pitch (positive nose-up, i.e. a negative rotation
    about the left axis), then roll about forward (positive right side down).
    """
    return rot_z(yaw_rad) @ rot_y(-pitch_rad) @ rot_x(roll_rad)


def rotation_body_mount(yaw_deg: float, pitch_deg: float, roll_deg: float) -> NDArray:
    """Rotation of a camera mount relative to the body (FLU), from its configured angles.

    The mount's yaw is added to the robot heading, so it is clockwise-positive (to the
    right), i.e. a negative rotation about body Up; pitch is positive up, roll positive
    right side down, as for the body.
    """
    return rotation_world_body(math.radians(-yaw_deg), math.radians(pitch_deg),
                               math.radians(roll_deg))


def rotation_world_camera(heading_deg: float, mount_yaw_deg: float = 0.0,
                          mount_pitch_deg: float = 0.0, mount_roll_deg: float = 0.0,
                          body_pitch_rad: float = 0.0, body_roll_rad: float = 0.0) -> NDArray:
    """Rotation taking OpenCV camera-frame vectors to ENU world vectors."""
    yaw = float(heading_deg_to_yaw_rad(heading_deg))
    return (rotation_world_body(yaw, body_pitch_rad, body_roll_rad)
            @ rotation_body_mount(mount_yaw_deg, mount_pitch_deg, mount_roll_deg)
            @ R_BODY_CAMERA)


def mount_angles_from_rotation(r_body_mount: NDArray) -> tuple[float, float, float]:
    """(yaw_deg, pitch_deg, roll_deg) of a mount rotation: the inverse of
    `rotation_body_mount` (yaw clockwise-positive, pitch up, roll right side down)."""
    r = np.asarray(r_body_mount, dtype=float)
    # rotation_body_mount = Rz(-yaw) Ry(-pitch) Rx(roll): read the Z-Y-X angles back.
    z = math.atan2(r[1, 0], r[0, 0])
    y = math.asin(float(np.clip(-r[2, 0], -1.0, 1.0)))
    x = math.atan2(r[2, 1], r[2, 2])
    return (float(wrap_deg_180(-math.degrees(z))), -math.degrees(y),
            float(wrap_deg_180(math.degrees(x))))
