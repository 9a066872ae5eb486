"""Camera calibration: focal length from a known object, chessboard intrinsics, DLT.

Three ways to calibrate, all pure (arrays in, frozen results out; tools/calibrate.py does
the file reading):

- `focal_from_known_object`: the thesis's eq. 5.1, f = z y' p / y, over several shots of
  an object of known size y at a known distance z, with a first-order uncertainty (6.1).
- `calibrate_chessboard`: full intrinsics and Brown distortion from chessboard corners
  (OpenCV's Zhang calibration), checked against quality limits so that a poor
  calibration is refused instead of silently used. `find_chessboard_corners` finds the
  corners in one image; `render_chessboard` draws a synthetic board for tests.
- `calibrate_dlt`: the direct linear transform of seeds 000 (eqs. 1-5) and 001 (eq. 7,
  section 2.3) from >= 6 non-coplanar control points: the 11 parameters by linear least
  squares on normalised data, then Gauss-Newton on the reprojection error with the six
  rotation constraints and an SVD orthogonalisation of R, with a first-order covariance.
  `pose_from_control_points` solves the pose alone when the intrinsics are known (PnP).
  `mount_from_camera_pose` turns either pose, with the robot's pose at the time, into the
  camera's mount on the robot; `mount_covariance` propagates both poses' uncertainty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from config.errors import DegenerateGeometryError, InputError
from nav.frames import (
    R_BODY_CAMERA,
    heading_deg_to_yaw_rad,
    mount_angles_from_rotation,
    rotation_world_body,
    wrap_deg_180,
)
from vision.camera import CameraModel
from vision.pose import CameraMount, CameraPose


class CalibrationRejected(DegenerateGeometryError):
    """The data do not determine the camera well enough to trust the result (exit 3)."""


# --------------------------------------------------------------------------------------
# Focal length from an object of known size at a known distance (eq. 5.1)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FocalEstimate:
    """Focal length from eq. 5.1 averaged over shots, with its 1-sigma uncertainty.

    `sigma_random_px` is the scatter part (standard error of the mean over shots, or the
    a-priori pixel sigma over sqrt(N) when that is larger), `sigma_systematic_px` the part
    that averaging cannot reduce (distance and object size, shared by every shot).
    """

    focal_px: float
    sigma_px: float
    sigma_random_px: float
    sigma_systematic_px: float
    n_shots: int
    per_shot_px: tuple[float, ...]
    focal_mm: float | None = None
    sigma_mm: float | None = None


def focal_from_known_object(size_px: ArrayLike, size_m: float, distance_m: ArrayLike, *,
                            sigma_size_m: float = 0.0, sigma_distance_m: float = 0.0,
                            sigma_px: float = 0.0,
                            pixel_pitch_m: float | None = None) -> FocalEstimate:
    """Focal length f = z y' / y in pixels (eq. 5.1 without p), times p for metres.

    size_px: the object's apparent size y' in each shot (px); distance_m: z, one value or
    one per shot; size_m: the object's true size y. The sigmas are 1-sigma: of the
    distance (a tape or GPS bias, common to all shots), of the object size, and of one
    pixel measurement (random per shot). First-order propagation (eq. 6.1) of f = z y'/y:
    df/f = dz/z + dy'/y' - dy/y.
    """
    y_px = np.atleast_1d(np.asarray(size_px, dtype=float)).ravel()
    z_m = np.broadcast_to(np.atleast_1d(np.asarray(distance_m, dtype=float)).ravel(),
                          y_px.shape) if np.size(distance_m) in (1, y_px.size) else None
    if y_px.size == 0:
        raise InputError("focal: no shots given (need at least one apparent size in px)")
    if z_m is None:
        raise InputError(f"focal: {np.size(distance_m)} distances for {y_px.size} shots")
    for name, values in (("size_px", y_px), ("distance_m", z_m), ("size_m", [size_m])):
        arr = np.asarray(values, dtype=float)
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
            raise InputError(f"focal: {name} must be finite and > 0 (got {arr.tolist()})")
    for name, value in (("sigma_size_m", sigma_size_m), ("sigma_distance_m", sigma_distance_m),
                        ("sigma_px", sigma_px)):
        if not math.isfinite(value) or value < 0.0:
            raise InputError(f"focal: {name} must be finite and >= 0 (got {value})")
    if pixel_pitch_m is not None and not (math.isfinite(pixel_pitch_m) and pixel_pitch_m > 0):
        raise InputError(f"focal: pixel pitch must be > 0 (got {pixel_pitch_m})")

    per_shot = z_m * y_px / size_m  # eq. 5.1 in pixels
    n = per_shot.size
    focal = float(per_shot.mean())
    sem = float(per_shot.std(ddof=1) / math.sqrt(n)) if n > 1 else 0.0
    # The pixel sigma predicts the same scatter the SEM measures; with few shots the SEM
    # is itself noisy, so take the larger of the two rather than adding them twice.
    prior = float(np.sqrt(np.mean((z_m / size_m) ** 2)) * sigma_px / math.sqrt(n))
    random_px = max(sem, prior)
    z_mean = float(z_m.mean())
    systematic_px = focal * math.hypot(sigma_distance_m / z_mean, sigma_size_m / size_m)
    total = math.hypot(random_px, systematic_px)
    focal_mm = sigma_mm = None
    if pixel_pitch_m is not None:
        focal_mm, sigma_mm = focal * pixel_pitch_m * 1e3, total * pixel_pitch_m * 1e3
    return FocalEstimate(focal_px=focal, sigma_px=total, sigma_random_px=random_px,
                         sigma_systematic_px=systematic_px, n_shots=n,
                         per_shot_px=tuple(float(f) for f in per_shot),
                         focal_mm=focal_mm, sigma_mm=sigma_mm)


# --------------------------------------------------------------------------------------
# Chessboard calibration (OpenCV)
# --------------------------------------------------------------------------------------

# Control points a DLT or PnP accepts (README, "Limits"): a survey has tens; the cost is
# linear in N (reduced SVD, Gauss-Newton on 2N residuals).
MAX_CONTROL_POINTS = 100_000

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-4)
_CALIB_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-12)


@dataclass(frozen=True)
class CalibrationLimits:
    """When a chessboard calibration is refused (see `check_calibration`)."""

    max_rms_px: float = 1.0
    min_images: int = 5
    max_aspect_deviation: float = 0.2       # |fx / fy - 1|
    max_principal_offset: float = 0.2       # |c - image centre| as a fraction of the size
    min_hfov_deg: float = 0.5
    max_hfov_deg: float = 160.0


@dataclass(frozen=True)
class ChessboardCalibration:
    """Result of `calibrate_chessboard`. Indices refer to the list of images passed in."""

    camera: CameraModel
    rms_px: float
    per_image_rms_px: tuple[float, ...]     # one per used image, in `used` order
    used: tuple[int, ...]
    not_found: tuple[int, ...]
    # OpenCV's 1-sigma estimates of (fx, fy, cx, cy, k1, k2, p1, p2, k3) from the residuals
    # (0 for a parameter held fixed, e.g. fy's ratio under fix_aspect_ratio)
    sigma_intrinsics: tuple[float, ...]
    rvecs: tuple[tuple[float, float, float], ...]
    tvecs: tuple[tuple[float, float, float], ...]

    @property
    def image_size(self) -> tuple[int, int]:
        return self.camera.width, self.camera.height


def board_object_points(pattern: tuple[int, int], square_m: float) -> NDArray[np.float32]:
    """Inner-corner coordinates on the board plane (z = 0), in findChessboardCorners order:
    `pattern` = (columns, rows) of inner corners, row by row."""
    cols, rows = pattern
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    return np.column_stack((grid, np.zeros(len(grid)))).astype(np.float32)


def find_chessboard_corners(image: NDArray, pattern: tuple[int, int], *,
                            subpix_half_window: int | None = None) -> NDArray | None:
    """Sub-pixel inner corners (N, 2) of a chessboard in an 8-bit image, or None.

    subpix_half_window: cornerSubPix's half window in px; None picks it from the corner
    spacing (at most 11, OpenCV's calibration sample's fixed value).
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    gray = np.ascontiguousarray(gray, dtype=np.uint8)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
    if found:
        pts = corners.reshape(-1, 2)
        # The refinement window must stay inside one square (OpenCV's sample uses 11, i.e. a
        # 23 px window, which swallows whole squares on a small or distant board).
        half = subpix_half_window or int(np.clip(0.4 * _min_corner_spacing(pts, pattern), 2, 11))
        corners = cv2.cornerSubPix(gray, corners, (half, half), (-1, -1), _SUBPIX_CRITERIA)
        return corners.reshape(-1, 2).astype(np.float64)
    # The sector-based detector is slower but copes with blur and uneven light.
    found, corners = cv2.findChessboardCornersSB(gray, pattern,
                                                 flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    return corners.reshape(-1, 2).astype(np.float64) if found else None


def _min_corner_spacing(pts: NDArray, pattern: tuple[int, int]) -> float:
    grid = pts.reshape(pattern[1], pattern[0], 2)
    along_rows = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    along_cols = np.linalg.norm(np.diff(grid, axis=0), axis=2)
    return float(min(along_rows.min(), along_cols.min()))


def calibrate_chessboard(corners: Sequence[NDArray | None], pattern: tuple[int, int],
                         square_m: float, image_size: tuple[int, int], *,
                         fix_aspect_ratio: bool = False,
                         pixel_pitch_m: float | None = None,
                         limits: CalibrationLimits | None = None) -> ChessboardCalibration:
    """Intrinsics and distortion (k1, k2, p1, p2, k3) from the corners found in each image
    (None where no board was found), then `check_calibration` against `limits`.

    image_size is (width, height). fix_aspect_ratio keeps fx = fy (square pixels), as
    OpenCV's calibration sample does with `-a 1`.
    """
    limits = limits or CalibrationLimits()
    width, height = image_size
    used = tuple(i for i, c in enumerate(corners) if c is not None)
    not_found = tuple(i for i, c in enumerate(corners) if c is None)
    if len(used) < limits.min_images:
        raise CalibrationRejected(
            f"chessboard found in {len(used)} of {len(corners)} images; need at least "
            f"{limits.min_images} for a calibration")
    obj = board_object_points(pattern, square_m)
    object_points = [obj] * len(used)
    image_points = [np.asarray(corners[i], dtype=np.float32).reshape(-1, 1, 2) for i in used]
    flags = cv2.CALIB_FIX_ASPECT_RATIO if fix_aspect_ratio else 0
    try:
        rms, k, dist, rvecs, tvecs, std_int, _, per_view = cv2.calibrateCameraExtended(
            object_points, image_points, (width, height), np.eye(3), np.zeros(5),
            flags=flags, criteria=_CALIB_CRITERIA)
    except cv2.error as err:
        raise CalibrationRejected(f"OpenCV could not calibrate: {_cv_message(err)}") from None
    dist = np.asarray(dist, dtype=float).ravel()[:5]
    # OpenCV's per-view error is the RMS over that view's corners, like the total.
    per_image = [float(e) for e in np.ravel(per_view)]
    sigmas = np.ravel(std_int).astype(float)[:9]
    values = [float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), *dist.tolist()]
    if not all(math.isfinite(v) for v in values) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise CalibrationRejected(f"calibration diverged (fx, fy, cx, cy, dist = {values})")
    camera = CameraModel(fx=float(k[0, 0]), fy=float(k[1, 1]), cx=float(k[0, 2]),
                         cy=float(k[1, 2]), width=int(width), height=int(height),
                         distortion=tuple(float(d) for d in dist), pixel_pitch_m=pixel_pitch_m)
    result = ChessboardCalibration(
        camera=camera, rms_px=float(rms), per_image_rms_px=tuple(per_image), used=used,
        not_found=not_found,
        sigma_intrinsics=tuple(float(v) for v in sigmas),
        rvecs=tuple(tuple(float(x) for x in np.ravel(r)) for r in rvecs),
        tvecs=tuple(tuple(float(x) for x in np.ravel(t)) for t in tvecs))
    check_calibration(result, limits)
    return result


def _cv_message(err: cv2.error) -> str:
    text = str(err).strip().splitlines()
    return text[-1].strip() if text else "cv2.error"


def check_calibration(result: ChessboardCalibration, limits: CalibrationLimits) -> None:
    """Raise CalibrationRejected (one line) if the calibration is not to be trusted."""
    cam = result.camera
    if result.rms_px > limits.max_rms_px:
        worst = int(np.argmax(result.per_image_rms_px))
        raise CalibrationRejected(
            f"RMS reprojection error {result.rms_px:.3f} px exceeds {limits.max_rms_px} px "
            f"(worst image #{result.used[worst]}: {result.per_image_rms_px[worst]:.3f} px)")
    aspect = cam.fx / cam.fy
    if abs(aspect - 1.0) > limits.max_aspect_deviation:
        raise CalibrationRejected(f"fx/fy = {aspect:.3f} is implausible for a real sensor "
                                  f"(fx {cam.fx:.1f}, fy {cam.fy:.1f} px)")
    for name, c, size in (("cx", cam.cx, cam.width), ("cy", cam.cy, cam.height)):
        if abs(c - (size - 1) / 2.0) > limits.max_principal_offset * size:
            raise CalibrationRejected(f"principal point {name} = {c:.1f} px is too far from the "
                                      f"image centre {(size - 1) / 2.0:.1f}")
    hfov = cam.horizontal_fov_deg()
    if not limits.min_hfov_deg <= hfov <= limits.max_hfov_deg:
        raise CalibrationRejected(f"horizontal field of view {hfov:.1f} deg is outside "
                                  f"[{limits.min_hfov_deg}, {limits.max_hfov_deg}]")
    # A radial polynomial fitted to too few or badly spread views can fold back on itself
    # inside the image: the distorted radius must grow with the true radius out to the
    # image corners, or the model maps two directions to one pixel (or none to a corner).
    k1, k2, _, _, k3 = cam.distortion
    corners = np.array([[0.0, 0.0], [cam.width - 1.0, 0.0], [0.0, cam.height - 1.0],
                        [cam.width - 1.0, cam.height - 1.0]])
    with np.errstate(all="ignore"):
        xy = cam.normalized_from_pixels(corners)
        back = cam.pixels_from_normalized(xy)
        folded = not np.all(np.isfinite(back)) or np.max(np.abs(back - corners)) > 0.5
    if not folded:
        r = np.linspace(0.0, float(np.max(np.linalg.norm(xy, axis=1))), 200)
        folded = bool(np.any(1.0 + 3.0 * k1 * r**2 + 5.0 * k2 * r**4 + 7.0 * k3 * r**6 <= 0.0))
    if folded:
        raise CalibrationRejected(
            f"radial distortion (k1 {k1:.3g}, k2 {k2:.3g}, k3 {k3:.3g}) folds back inside the "
            "image: spread the board over the whole field of view, or use more images")


def render_chessboard(camera: CameraModel, rvec: ArrayLike, tvec: ArrayLike,
                      pattern: tuple[int, int], square_m: float, *, background: int = 110,
                      supersample: int = 4, edge_points: int = 8) -> NDArray[np.uint8]:
    """A synthetic 8-bit image of a chessboard (white margin of one square) seen by
    `camera` (distortion included) with board pose (rvec, tvec) as in cv2.projectPoints.

    Squares are filled as polygons whose edges are sampled at `edge_points` points each and
    projected through the distortion, at `supersample`x resolution, then area-averaged.
    """
    ss = int(supersample)
    cols, rows = pattern
    k_hi = camera.matrix * ss
    k_hi[2, 2] = 1.0
    k_hi[0, 2] = camera.cx * ss + (ss - 1) / 2.0  # hi-res pixel centres of low-res pixel 0
    k_hi[1, 2] = camera.cy * ss + (ss - 1) / 2.0
    img = np.full((camera.height * ss, camera.width * ss), background, np.uint8)
    rvec = np.asarray(rvec, dtype=float).reshape(3)
    tvec = np.asarray(tvec, dtype=float).reshape(3)
    shift = 4

    def quad(x0: float, y0: float, x1: float, y1: float) -> NDArray[np.int32]:
        t = np.linspace(0.0, 1.0, edge_points, endpoint=False)
        xs = np.concatenate((x0 + (x1 - x0) * t, np.full_like(t, x1),
                             x1 - (x1 - x0) * t, np.full_like(t, x0)))
        ys = np.concatenate((np.full_like(t, y0), y0 + (y1 - y0) * t,
                             np.full_like(t, y1), y1 - (y1 - y0) * t))
        pts = np.column_stack((xs, ys, np.zeros_like(xs))) * square_m
        uv, _ = cv2.projectPoints(pts, rvec, tvec, k_hi, camera.dist_coeffs)
        return np.round(uv.reshape(-1, 2) * (1 << shift)).astype(np.int32)

    cv2.fillPoly(img, [quad(-2, -2, cols + 1, rows + 1)], 235, cv2.LINE_8, shift)
    blacks = [quad(a, b, a + 1, b + 1) for a in range(-1, cols) for b in range(-1, rows)
              if (a + b) % 2 == 0]
    cv2.fillPoly(img, blacks, 25, cv2.LINE_8, shift)
    return cv2.resize(img, (camera.width, camera.height), interpolation=cv2.INTER_AREA)


# --------------------------------------------------------------------------------------
# DLT from control points (seeds 000 and 001)
# --------------------------------------------------------------------------------------


# Order of DltCalibration.covariance: intrinsics (px), the rotation vector of R world ->
# camera (rad), the camera centre in the world frame (m).
PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "skew", "rot_x", "rot_y", "rot_z",
                   "center_x", "center_y", "center_z")


@dataclass(frozen=True)
class DltCalibration:
    """Camera from control points. `pose` maps camera to world (X_w = R X_c + C)."""

    fx: float
    fy: float
    cx: float
    cy: float
    skew: float
    pose: CameraPose
    rms_px: float                      # after Gauss-Newton, with R orthonormal
    linear_rms_px: float               # of the linear DLT alone
    residuals_px: NDArray[np.float64]  # (N, 2), observed - projected
    dlt_parameters: tuple[float, ...]  # L1..L11 with L12 = 1 (seed 001 eq. 7); () for PnP
    iterations: int
    # First-order covariance of PARAMETER_NAMES from the residuals: s^2 (J^T J)^-1 with
    # s^2 = sum |e|^2 / (2N - free parameters); zero rows/columns for fixed parameters.
    covariance: NDArray[np.float64]
    method: str = "dlt"                # "dlt", or "pnp" with known intrinsics

    @property
    def sigmas(self) -> dict[str, float]:
        """1-sigma of each of PARAMETER_NAMES (rotation vector in radians)."""
        return dict(zip(PARAMETER_NAMES, np.sqrt(np.clip(np.diag(self.covariance), 0, None))
                        .tolist(), strict=True))

    @property
    def matrix(self) -> NDArray[np.float64]:
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy],
                         [0.0, 0.0, 1.0]])

    @property
    def projection(self) -> NDArray[np.float64]:
        """3x4 projection matrix P = K [R | t] (seed 000 eq. 3)."""
        r_cw = self.pose.r_world_camera.T
        return self.matrix @ np.column_stack((r_cw, -r_cw @ self.pose.center_enu_m))

    def project(self, points_world: ArrayLike) -> NDArray[np.float64]:
        x = np.asarray(points_world, dtype=float).reshape(-1, 3)
        h = np.column_stack((x, np.ones(len(x)))) @ self.projection.T
        return h[:, :2] / h[:, 2:3]


def _normalizer(points: NDArray) -> NDArray:
    """Similarity (Hartley) taking points to centroid 0, mean distance sqrt(dim)."""
    dim = points.shape[1]
    centre = points.mean(axis=0)
    spread = np.linalg.norm(points - centre, axis=1).mean()
    s = math.sqrt(dim) / spread
    t = np.eye(dim + 1)
    t[:dim, :dim] *= s
    t[:dim, dim] = -s * centre
    return t


def _control_point_arrays(points_world: ArrayLike, pixels: ArrayLike,
                          method: str) -> tuple[NDArray, NDArray]:
    """World points (N, 3) and pixels (N, 2) as float arrays, or an InputError."""
    world = np.asarray(points_world, dtype=float)
    uv = np.asarray(pixels, dtype=float)
    if world.ndim != 2 or world.shape[1] != 3 or uv.shape != (len(world), 2):
        raise InputError(f"{method}: need world points (N, 3) and pixels (N, 2) "
                         f"(got {world.shape} and {uv.shape})")
    if not (np.all(np.isfinite(world)) and np.all(np.isfinite(uv))):
        raise InputError(f"{method}: control points must be finite numbers")
    if len(world) > MAX_CONTROL_POINTS:
        raise InputError(f"{method}: {len(world)} control points exceed the limit "
                         f"MAX_CONTROL_POINTS = {MAX_CONTROL_POINTS}")
    return world, uv


def _dlt_control_points(points_world: ArrayLike,
                        pixels: ArrayLike) -> tuple[NDArray, NDArray]:
    world, uv = _control_point_arrays(points_world, pixels, "dlt")
    if len(world) < 6:
        raise DegenerateGeometryError(
            f"dlt: need at least 6 control points for the 11 DLT parameters (got {len(world)})")
    spread = np.linalg.svd(world - world.mean(axis=0), compute_uv=False)
    if spread[0] == 0.0 or spread[2] / spread[0] < 1e-3:
        raise DegenerateGeometryError(
            "dlt: control points are coplanar (or collinear): the DLT needs points off one "
            f"plane (relative thickness {spread[2] / max(spread[0], 1e-300):.2g})")
    if np.linalg.svd(uv - uv.mean(axis=0), compute_uv=False)[1] < 1e-9:
        raise DegenerateGeometryError("dlt: the control points' pixels are all on one line")
    return world, uv


def _linear_dlt(world: NDArray, pixels: NDArray) -> NDArray:
    """P (3x4) minimising the algebraic error of seed 000 eq. 5 on normalised data."""
    tw, tp = _normalizer(world), _normalizer(pixels)
    xw = np.column_stack((world, np.ones(len(world)))) @ tw.T
    uv = (np.column_stack((pixels, np.ones(len(pixels)))) @ tp.T)[:, :2]
    zeros = np.zeros_like(xw)
    rows_u = np.hstack((xw, zeros, -uv[:, :1] * xw))
    rows_v = np.hstack((zeros, xw, -uv[:, 1:] * xw))
    # The reduced SVD: the full one would build a 2N x 2N matrix U (TiB for 10^5 points).
    _, sv, vt = np.linalg.svd(np.vstack((rows_u, rows_v)), full_matrices=False)
    if sv[-2] < 1e-9 * sv[0]:
        raise DegenerateGeometryError("dlt: control points do not determine the camera "
                                      "(the linear system has more than one solution)")
    p_norm = vt[-1].reshape(3, 4)
    return np.linalg.inv(tp) @ p_norm @ tw


def _decompose(p: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """P = lambda K [R | t] with K upper triangular, positive diagonal, K[2,2] = 1."""
    if np.linalg.det(p[:, :3]) < 0.0:
        p = -p
    k, r = scipy.linalg.rq(p[:, :3])
    d = np.diag(np.sign(np.diag(k)))
    k, r = k @ d, d @ r
    lam = k[2, 2]
    k = k / lam
    t = np.linalg.solve(k, p[:, 3]) / lam
    return k, r, t


def _project(params: NDArray, xw: NDArray) -> tuple[NDArray, NDArray]:
    """Pixels (2N,) [u1, v1, u2, ...] and camera-frame points of the 17 parameters
    [fx, fy, cx, cy, skew, r11..r33, t1..t3] (R not necessarily orthonormal)."""
    fx, fy, cx, cy, s = params[:5]
    r = params[5:14].reshape(3, 3)
    xc = xw @ r.T + params[14:17]
    x, y = xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2]
    return np.column_stack((fx * x + s * y + cx, fy * y + cy)).ravel(), xc


def _gauss_newton(params: NDArray, xw: NDArray, uv: NDArray, *, fix_skew: bool,
                  constraint_weight: float = 1e5, max_iter: int = 50
                  ) -> tuple[NDArray, int]:
    """Gauss-Newton on the reprojection error with the six rotation constraints (seed 001):
    rows of R of unit length and mutually orthogonal, as heavily weighted extra equations."""
    n = len(xw)
    target = uv.ravel()
    active = np.ones(17, bool)
    if fix_skew:
        params = params.copy()
        params[4] = 0.0
        active[4] = False
    pairs = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))

    def residuals(p: NDArray) -> tuple[NDArray, NDArray]:
        proj, xc = _project(p, xw)
        r = p[5:14].reshape(3, 3)
        cons = np.array([r[i] @ r[j] - (1.0 if i == j else 0.0) for i, j in pairs])
        return np.concatenate((target - proj, constraint_weight * cons)), xc

    def jacobian(p: NDArray, xc: NDArray) -> NDArray:
        fx, fy, _, _, s = p[:5]
        r = p[5:14].reshape(3, 3)
        x, y, z = xc[:, 0], xc[:, 1], xc[:, 2]
        jac = np.zeros((2 * n + 6, 17))
        ju, jv = jac[0:2 * n:2], jac[1:2 * n:2]
        ju[:, 0], ju[:, 2], ju[:, 4] = x / z, 1.0, y / z
        jv[:, 1], jv[:, 3] = y / z, 1.0
        # d(u, v) / d(camera point)
        du = np.column_stack((fx / z, s / z, -(fx * x + s * y) / z**2))
        dv = np.column_stack((np.zeros(n), fy / z, -fy * y / z**2))
        for i in range(3):  # camera coordinate i depends on row i of R and on t_i
            ju[:, 5 + 3 * i:8 + 3 * i] = du[:, i:i + 1] * xw
            jv[:, 5 + 3 * i:8 + 3 * i] = dv[:, i:i + 1] * xw
            ju[:, 14 + i], jv[:, 14 + i] = du[:, i], dv[:, i]
        for row, (i, j) in enumerate(pairs):
            jc = jac[2 * n + row]
            jc[5 + 3 * i:8 + 3 * i] += constraint_weight * r[j]
            jc[5 + 3 * j:8 + 3 * j] += constraint_weight * r[i]
        return -jac  # of the residual (observed - model)

    res, xc = residuals(params)
    cost = float(res @ res)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is reported
        jac = jacobian(params, xc)[:, active]
        step = np.linalg.lstsq(jac, -res, rcond=None)[0]
        full = np.zeros(17)
        full[active] = step
        scale = 1.0
        while scale > 1e-6:  # step halving keeps each iteration downhill
            trial = params + scale * full
            t_res, t_xc = residuals(trial)
            t_cost = float(t_res @ t_res)
            if np.all(t_xc[:, 2] > 0.0) and t_cost <= cost:
                break
            scale *= 0.5
        else:
            break
        converged = cost - t_cost <= 1e-14 * max(cost, 1e-300)
        params, res, xc, cost = trial, t_res, t_xc, t_cost
        if converged:
            break
    return params, it


def _rms(residuals: NDArray) -> float:
    return float(np.sqrt(np.mean(np.sum(residuals.reshape(-1, 2) ** 2, axis=1))))


def calibrate_dlt(points_world: ArrayLike, pixels: ArrayLike, *,
                  fix_skew: bool = False) -> DltCalibration:
    """Intrinsics and pose of an undistorted camera from >= 6 non-coplanar control points.

    points_world (N, 3) in any metric world frame (local ENU for a mount calibration);
    pixels (N, 2). Remove lens distortion from the pixels first if it matters (the DLT
    model has none, seed 000). fix_skew holds the skew at 0 during refinement.
    """
    world, uv = _dlt_control_points(points_world, pixels)
    p = _linear_dlt(world, uv)
    h = np.column_stack((world, np.ones(len(world)))) @ p.T
    if np.all(h[:, 2] < 0.0):
        h = -h
    if np.any(h[:, 2] <= 0.0):
        raise DegenerateGeometryError(
            "dlt: the fitted camera sees some control points behind it: check that each world "
            "point is paired with its own pixel")
    linear_res = uv - h[:, :2] / h[:, 2:3]
    k, r, t = _decompose(p)

    # Refine in a normalised world frame X_n = s (X_w - c) for conditioning: X_c / s =
    # R (X_w - c) + t_n / s gives the same pixels, so only t changes when mapping back.
    tw = _normalizer(world)
    s, centre = tw[0, 0], -tw[:3, 3] / tw[0, 0]
    xn = (world - centre) * s
    t_n = s * (t + r @ centre)
    start = np.concatenate(([k[0, 0], k[1, 1], k[0, 2], k[1, 2], k[0, 1]], r.ravel(), t_n))
    refined, iters = _gauss_newton(start, xn, uv, fix_skew=fix_skew)
    # SVD orthogonalisation (seed 001): the nearest rotation to the refined R.
    u_svd, _, vt_svd = np.linalg.svd(refined[5:14].reshape(3, 3))
    r_ref = u_svd @ np.diag([1.0, 1.0, np.linalg.det(u_svd @ vt_svd)]) @ vt_svd
    refined[5:14] = r_ref.ravel()
    proj, xc = _project(refined, xn)
    if np.any(xc[:, 2] <= 0.0):
        raise DegenerateGeometryError(
            "dlt: no physical camera fits these control points (the best fit sees some behind "
            "it): check each world point's pixel, add points (6 is the bare minimum for 11 "
            "parameters) or solve with known intrinsics")
    t_ref = refined[14:17] / s - r_ref @ centre
    fx, fy, cx, cy, skew = (float(v) for v in refined[:5])
    pose = CameraPose(center_enu_m=-r_ref.T @ t_ref, r_world_camera=r_ref.T)
    residuals = uv - proj.reshape(-1, 2)
    lparams = (p / p[2, 3]).ravel()[:11] if abs(p[2, 3]) > 1e-12 * np.abs(p).max() else \
        (p / np.abs(p).max()).ravel()[:11]
    free = np.ones(11, bool)
    free[4] = not fix_skew
    cov = _covariance(lambda q: _pinhole_pixels(q, world), _physical_vector(
        np.array([fx, fy, cx, cy, skew]), pose), residuals, free, _scene_scale(world))
    return DltCalibration(fx=fx, fy=fy, cx=cx, cy=cy, skew=skew, pose=pose,
                          rms_px=_rms(residuals), linear_rms_px=_rms(linear_res),
                          residuals_px=residuals, dlt_parameters=tuple(float(v) for v in lparams),
                          iterations=iters, covariance=cov)


def _physical_vector(intrinsics: NDArray, pose: CameraPose) -> NDArray:
    rvec, _ = cv2.Rodrigues(np.ascontiguousarray(pose.r_world_camera.T))
    return np.concatenate((intrinsics, rvec.ravel(), pose.center_enu_m))


def _pinhole_pixels(q: NDArray, world: NDArray) -> NDArray:
    """Pixels (N, 2) of the PARAMETER_NAMES vector q for an undistorted camera."""
    fx, fy, cx, cy, s = q[:5]
    r_cw, _ = cv2.Rodrigues(np.ascontiguousarray(q[5:8]))
    xc = (world - q[8:11]) @ r_cw.T
    x, y = xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2]
    return np.column_stack((fx * x + s * y + cx, fy * y + cy))


def _scene_scale(world: NDArray) -> float:
    return float(np.linalg.norm(world - world.mean(axis=0), axis=1).mean())


def _covariance(pixels_of, q: NDArray, residuals: NDArray, free: NDArray,
                scale_m: float) -> NDArray:
    """s^2 (J^T J)^-1 over the free parameters, J by central differences (eq. 6.4-6.5)."""
    steps = np.concatenate((1e-6 * np.maximum(1.0, np.abs(q[:5])), np.full(3, 1e-7),
                            np.full(3, 1e-7 * max(scale_m, 1e-3))))
    cols = []
    for i in np.flatnonzero(free):
        up, down = q.copy(), q.copy()
        up[i] += steps[i]
        down[i] -= steps[i]
        cols.append((pixels_of(up) - pixels_of(down)).ravel() / (2.0 * steps[i]))
    jac = np.column_stack(cols)
    dof = residuals.size - jac.shape[1]
    cov = np.zeros((11, 11))
    if dof <= 0:
        cov[:] = np.nan  # exactly determined: the residuals say nothing about the noise
        return cov
    s2 = float(np.sum(residuals**2)) / dof
    idx = np.flatnonzero(free)
    try:
        cov[np.ix_(idx, idx)] = s2 * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        cov[np.ix_(idx, idx)] = np.inf
    return cov


def pose_from_control_points(camera: CameraModel, points_world: ArrayLike,
                             pixels: ArrayLike) -> DltCalibration:
    """Camera pose alone (6 parameters) from >= 4 control points when the intrinsics and
    distortion are already known (e.g. from `calibrate_chessboard`): OpenCV's SQPnP, then
    Levenberg-Marquardt on the reprojection error. With the intrinsics fixed the attitude
    is several times better determined than by the 11-parameter DLT."""
    world, uv = _control_point_arrays(points_world, pixels, "pnp")
    if len(world) < 4:
        raise DegenerateGeometryError(
            f"pnp: need at least 4 control points for the camera pose (got {len(world)})")
    centre = world.mean(axis=0)  # PnP in a local frame: UTM-sized numbers lose precision
    local = world - centre
    if np.linalg.svd(local, compute_uv=False)[1] < 1e-6 * max(_scene_scale(world), 1e-300):
        raise DegenerateGeometryError("pnp: control points are collinear")
    k, dist = camera.matrix, camera.dist_coeffs
    ok, rvec, tvec = cv2.solvePnP(local, uv, k, dist, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise DegenerateGeometryError("pnp: OpenCV found no pose for these control points")
    rvec, tvec = cv2.solvePnPRefineLM(local, uv, k, dist, rvec, tvec, _CALIB_CRITERIA)
    r_cw, _ = cv2.Rodrigues(rvec)
    xc = local @ r_cw.T + tvec.ravel()
    if np.any(xc[:, 2] <= 0.0):
        raise DegenerateGeometryError("pnp: the pose puts control points behind the camera")
    proj, _ = cv2.projectPoints(local, rvec, tvec, k, dist)
    residuals = uv - proj.reshape(-1, 2)
    pose = CameraPose(center_enu_m=-r_cw.T @ tvec.ravel() + centre, r_world_camera=r_cw.T)

    def pixels_of(q: NDArray) -> NDArray:
        r, _ = cv2.Rodrigues(np.ascontiguousarray(q[5:8]))
        t = -r @ (q[8:11] - centre)
        out, _ = cv2.projectPoints(local, np.ascontiguousarray(q[5:8]), t, k, dist)
        return out.reshape(-1, 2)

    free = np.zeros(11, bool)
    free[5:] = True
    q = _physical_vector(np.array([camera.fx, camera.fy, camera.cx, camera.cy, 0.0]), pose)
    cov = _covariance(pixels_of, q, residuals, free, _scene_scale(world))
    rms = _rms(residuals)
    return DltCalibration(fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy, skew=0.0,
                          pose=pose, rms_px=rms, linear_rms_px=rms, residuals_px=residuals,
                          dlt_parameters=(), iterations=0, covariance=cov, method="pnp")


def mount_from_camera_pose(pose: CameraPose, easting_m: float, northing_m: float,
                           heading_deg: float, origin_en: tuple[float, float] = (0.0, 0.0),
                           reference_up_m: float = 0.0) -> CameraMount:
    """The camera mount that makes `vision.pose.camera_pose` reproduce `pose` for a robot
    at (easting, northing, heading), level on the ground.

    `pose` is in the local ENU frame of the control points, whose (E, N) origin is
    `origin_en` and in which the robot's reference point (the antenna, up = 0 in
    camera_pose) is at height `reference_up_m`.
    """
    yaw = float(heading_deg_to_yaw_rad(heading_deg))
    r_wb = rotation_world_body(yaw)
    antenna = np.array([easting_m - origin_en[0], northing_m - origin_en[1], reference_up_m])
    offset = r_wb.T @ (np.asarray(pose.center_enu_m, dtype=float) - antenna)
    # Invert rotation_world_camera = R_wb(yaw) R_bm(mount) R_BODY_CAMERA.
    r_bm = r_wb.T @ pose.r_world_camera @ R_BODY_CAMERA.T
    yaw_deg, pitch_deg, roll_deg = mount_angles_from_rotation(r_bm)
    return CameraMount(forward_m=float(offset[0]), left_m=float(offset[1]),
                       up_m=float(offset[2]), yaw_deg=yaw_deg, pitch_deg=pitch_deg,
                       roll_deg=roll_deg)


MOUNT_NAMES = ("forward_m", "left_m", "up_m", "yaw_deg", "pitch_deg", "roll_deg")


def mount_covariance(result: DltCalibration, easting_m: float, northing_m: float,
                     heading_deg: float, origin_en: tuple[float, float] = (0.0, 0.0),
                     reference_up_m: float = 0.0, *, sigma_position_m: float = 0.0,
                     sigma_heading_deg: float = 0.0) -> NDArray[np.float64]:
    """First-order covariance (eq. 6.1) of the mount (MOUNT_NAMES order) from the pose's
    covariance and the robot pose's own 1-sigma (position per axis, heading) at the time:
    J Sigma J^T with J by central differences (eqs. 6.4-6.5)."""
    r_vec, _ = cv2.Rodrigues(np.ascontiguousarray(result.pose.r_world_camera.T))
    x0 = np.concatenate((r_vec.ravel(), result.pose.center_enu_m,
                         [easting_m, northing_m, heading_deg]))
    cov_in = np.zeros((9, 9))
    cov_in[:6, :6] = result.covariance[5:, 5:]
    cov_in[6, 6] = cov_in[7, 7] = sigma_position_m**2
    cov_in[8, 8] = sigma_heading_deg**2

    def mount_vec(x: NDArray) -> NDArray:
        r_cw, _ = cv2.Rodrigues(np.ascontiguousarray(x[:3]))
        pose = CameraPose(center_enu_m=x[3:6], r_world_camera=r_cw.T)
        m = mount_from_camera_pose(pose, x[6], x[7], x[8], origin_en, reference_up_m)
        return np.array([getattr(m, name) for name in MOUNT_NAMES])

    steps = np.array([1e-7] * 3 + [1e-6] * 5 + [1e-5])
    jac = np.empty((6, 9))
    for i in range(9):
        up, down = x0.copy(), x0.copy()
        up[i] += steps[i]
        down[i] -= steps[i]
        diff = mount_vec(up) - mount_vec(down)
        diff[3:] = np.asarray(wrap_deg_180(diff[3:]))  # angles across +-180
        jac[:, i] = diff / (2.0 * steps[i])
    return jac @ cov_in @ jac.T
