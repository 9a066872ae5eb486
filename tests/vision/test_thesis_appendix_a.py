"""The thesis's Appendix A.1 (Experiment2.m) reproduced with avloc's geometry.

Experiment2.m, with rx = 640, b = 0.4318 m, f = 4.41 mm, ps = 5.6 um, p1 = 399, p2 = 237:

    x1 = (p1 - rx/2) ps,  xr = (p2 - rx/2) ps
    Z = b f / (x1 - xr)                      -> prints Z  = 2.0990 (eq. 5.5)
    R = [cos b 0 -sin b; 0 1 0; sin b 0 cos b], beta = 0;  T = [b; 0; 0]
    A = [R [xl/f; yl/f; 1], -[xr/f; yr/f; 1]];  B = -T;  distance = A \\ B
    zl = -distance(1), zr = -distance(2)    -> prints zl = 2.0990, zr = 2.0990

(The listing defines `x1`, "x one", but the general part uses `xl`, "x ell"; as printed it
would stop on an undefined variable. Both mean the left image's x', taken so here.)

How the MATLAB's frames relate to avloc's (DESIGN.md):

- Signs. A \\ B with B = -T and z = -distance solves zl (R m_l) - zr m_r = T, i.e.
  X_r = R X_l - T: the MATLAB's T is the right camera's displacement (b along +x, to the
  right), expressed in the right camera's axes. avloc's relative pose is X2 = R X1 + T
  (vision.pose.relative_pose), so avloc's T is minus the MATLAB's. Negating both unknowns
  and B is only a change of sign: the least-squares solution is the same.
- Axes. Its camera has x to the right and z along the optical axis; for a right-handed
  frame y is down, as in OpenCV. Its R = [c 0 -s; 0 1 0; s 0 c] is the rotation of a
  point's coordinates when the camera turns by beta about its (down) y axis, i.e. to the
  right, clockwise seen from above, so beta = heading2 - heading1 as Error_Propagation.m
  sets it. That matches avloc's camera frame and relative_pose exactly (checked below).
- World. The MATLAB has no world frame: Error_Propagation.m puts tx = easting difference,
  tz = northing difference straight into the camera-frame T and takes the angle about y
  as the heading change. That is only right when the camera faces north (heading 0) and
  is level, and T must also be in the second camera's axes (R applied) once beta != 0.
  avloc instead builds each view's pose in local ENU from easting, northing, heading and
  the mount (vision.pose.camera_pose), with the OpenCV camera convention, and
  triangulates in ENU; the test below shows that for the Experiment2 set-up (camera
  facing north, second view 0.4318 m east) this reproduces the MATLAB's numbers.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.camera import CameraModel
from vision.pose import CameraMount, camera_pose, relative_pose
from vision.triangulate import parallel_stereo, triangulate_views, two_view_depths

# Appendix A.1, Experiment2.m
RX = 640
B_M = 0.4318
F_M = 4.41e-3
PS_M = 5.6e-6
P1 = 399
P2 = 237

# What Experiment2.m prints ("format short"): Z, zl and zr, all b f / (x1 - xr).
EXPECTED_Z_M = B_M * F_M / ((P1 - P2) * PS_M)      # 2.09902777... m
MATLAB_PRINTS = "2.0990"

SEED = Path(__file__).resolve().parents[2] / ".." / "shared" / "seeds"


def matlab_rotation(beta_rad: float) -> np.ndarray:
    """R of Experiment2.m / Error_Propagation.m, "rotation about y"."""
    c, s = math.cos(beta_rad), math.sin(beta_rad)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def matlab_general(xl: float, yl: float, xr: float, yr: float, f: float, beta_rad: float,
                   t: np.ndarray) -> tuple[float, float]:
    """The MATLAB's general part, literally: A \\ B with B = -T, z = -distance."""
    a = np.column_stack((matlab_rotation(beta_rad) @ [xl / f, yl / f, 1.0],
                         -np.array([xr / f, yr / f, 1.0])))
    distance, *_ = np.linalg.lstsq(a, -np.asarray(t, dtype=float), rcond=None)
    return -float(distance[0]), -float(distance[1])


def sensor_x_m(p: float) -> float:
    return (p - RX / 2) * PS_M


def test_listing_constants_match_the_thesis_text():
    files = sorted(SEED.glob("004_*.txt")) if SEED.is_dir() else []
    if not files:
        pytest.skip(f"thesis text not found under {SEED} (shared seeds absent)")
    text = files[0].read_text(encoding="utf-8")
    listing = text[text.index("Experiment2.m"):text.index("Error\\_Propagation.m")]

    def value(name: str) -> str:
        return re.search(rf"^{name} = ([^;]+);", listing, re.MULTILINE).group(1).strip()

    assert value("rx") == str(RX)
    assert value("b") == str(B_M)
    assert value("f") == "4.41*10^-3"
    assert value("ps") == "5.6*10^-6"
    assert value("p1") == str(P1)
    assert value("p2") == str(P2)
    assert "B = -T;" in listing and "zl = -distance(1)" in listing


def test_parallel_case_reproduces_experiment2():
    x1, xr = sensor_x_m(P1), sensor_x_m(P2)
    x, y, z = parallel_stereo(x1, xr, 0.0, B_M, F_M)
    assert z == pytest.approx(EXPECTED_Z_M, rel=1e-12)
    assert f"{z:.4f}" == MATLAB_PRINTS   # what Experiment2.m prints ("format short")
    assert x == pytest.approx(x1 * EXPECTED_Z_M / F_M, rel=1e-12)   # X = x1 Z / f (5.6)
    assert y == 0.0


def test_general_case_with_beta_zero_reproduces_experiment2():
    xl, xr = sensor_x_m(P1), sensor_x_m(P2)
    t_matlab = np.array([B_M, 0.0, 0.0])
    zl, zr = matlab_general(xl, 0.0, xr, 0.0, F_M, 0.0, t_matlab)
    assert f"{zl:.4f}" == MATLAB_PRINTS and f"{zr:.4f}" == MATLAB_PRINTS
    # avloc: X2 = R X1 + T, so T = -T_matlab.
    z1, z2 = two_view_depths([xl / F_M, 0.0, 1.0], [xr / F_M, 0.0, 1.0], matlab_rotation(0.0),
                             -t_matlab)
    assert z1 == pytest.approx(EXPECTED_Z_M, rel=1e-12)
    assert z2 == pytest.approx(EXPECTED_Z_M, rel=1e-12)
    assert (z1, z2) == pytest.approx((zl, zr), rel=1e-12)


def test_enu_triangulation_of_the_experiment2_setup():
    # Camera 1 at the origin facing north (camera x = East, z = North, y = down), camera
    # 2 B_M east of it, same heading; pixel centre at rx/2 as the MATLAB takes it.
    cam = CameraModel(fx=F_M / PS_M, fy=F_M / PS_M, cx=RX / 2, cy=240.0, width=RX, height=480,
                      pixel_pitch_m=PS_M)
    poses = [camera_pose(0.0, 0.0, 0.0, CameraMount()), camera_pose(B_M, 0.0, 0.0, CameraMount())]
    result = triangulate_views([cam, cam], poses, [[P1, 240.0], [P2, 240.0]])
    east, north, up = result.point_enu_m
    assert north == pytest.approx(EXPECTED_Z_M, rel=1e-9)
    assert east == pytest.approx(sensor_x_m(P1) * EXPECTED_Z_M / F_M, rel=1e-9)
    assert up == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(result.depths_m, [EXPECTED_Z_M] * 2, rtol=1e-9)
    # ... and relative_pose gives exactly the MATLAB's (R, -T) for this set-up.
    rot, t = relative_pose(*poses)
    np.testing.assert_allclose(rot, matlab_rotation(0.0), atol=1e-15)
    np.testing.assert_allclose(t, [-B_M, 0.0, 0.0], atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(beta_deg=st.floats(-30, 30, allow_nan=False),
       east=st.floats(-2, 2, allow_nan=False), north=st.floats(-1, 1, allow_nan=False))
def test_matlab_rotation_is_avlocs_relative_pose_for_a_heading_change(beta_deg, east, north):
    # Camera 1 faces north; camera 2 is moved (east, north) and turned right by beta.
    poses = [camera_pose(0.0, 0.0, 0.0, CameraMount()),
             camera_pose(east, north, beta_deg % 360.0, CameraMount())]
    rot, t = relative_pose(*poses)
    r_m = matlab_rotation(math.radians(beta_deg))
    np.testing.assert_allclose(rot, r_m, atol=1e-12)
    # The MATLAB's T would have to be the displacement in camera 2's axes, R C, with C =
    # (east, 0, north) in camera 1's axes; then X2 = R X1 - T_matlab = R X1 + T.
    np.testing.assert_allclose(t, -r_m @ [east, 0.0, north], atol=1e-12)


def test_general_case_with_rotation_matches_the_scene():
    # Experiment2.m's general part with beta != 0, given a T in the right camera's axes:
    # the MATLAB system, two_view_depths and ENU triangulation all find the target.
    cam = CameraModel(fx=F_M / PS_M, fy=F_M / PS_M, cx=RX / 2, cy=240.0, width=RX, height=480)
    beta_deg = 6.0
    poses = [camera_pose(0.0, 0.0, 0.0, CameraMount()),
             camera_pose(B_M, 0.0, beta_deg, CameraMount())]
    target = np.array([0.35, 2.2, 0.05])
    px = np.vstack([cam.project(p.to_camera(target)) for p in poses])
    (xl, yl), (xr, yr) = (px - [cam.cx, cam.cy]) * PS_M
    r_m = matlab_rotation(math.radians(beta_deg))
    t_matlab = r_m @ [B_M, 0.0, 0.0]
    zl, zr = matlab_general(xl, yl, xr, yr, F_M, math.radians(beta_deg), t_matlab)
    truth = [p.to_camera(target)[0, 2] for p in poses]
    np.testing.assert_allclose((zl, zr), truth, rtol=1e-9)
    z = two_view_depths([xl / F_M, yl / F_M], [xr / F_M, yr / F_M], r_m, -t_matlab)
    np.testing.assert_allclose(z, truth, rtol=1e-9)
    np.testing.assert_allclose(triangulate_views([cam, cam], poses, px).point_enu_m, target,
                               atol=1e-9)
    # Experiment2.m as written puts T = [b; 0; 0] unrotated: with beta = 6 degrees that
    # is a different (wrong) geometry, and the depth comes out measurably off.
    zl_lit, _ = matlab_general(xl, yl, xr, yr, F_M, math.radians(beta_deg),
                               np.array([B_M, 0.0, 0.0]))
    assert abs(zl_lit - truth[0]) > 1e-3
