"""vision.planning: the planned viewpoint obeys every limit and beats the alternatives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from config.errors import DegenerateGeometryError, InputError
from vision import crlb as cr
from vision.camera import CameraModel
from vision.planning import (
    PlanLimits,
    PlanNoise,
    ViewPose,
    plan_baseline,
    plan_next_view,
    predicted_covariance,
)
from vision.pose import CameraMount, camera_pose

CAMERA = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480)
MOUNT = CameraMount(forward_m=0.2, up_m=1.5)
VIEW1 = ViewPose(10.0, -5.0, 30.0)
PIXEL = (300.0, 260.0)


def _semi_major(cov: np.ndarray) -> float:
    return math.sqrt(5.991464547107979 * float(np.linalg.eigvalsh(cov[:2, :2])[-1]))


def _sees(pose: ViewPose, point: np.ndarray, margin_deg: float) -> bool:
    cam = camera_pose(pose.x_m, pose.y_m, pose.heading_deg, MOUNT)
    pc = cam.to_camera(point[None])[0]
    half = math.atan2(CAMERA.width / 2, CAMERA.fx) - math.radians(margin_deg)
    return pc[2] > 0 and abs(pc[0] / pc[2]) <= math.tan(half) + 1e-6


@pytest.mark.parametrize("limits", [
    PlanLimits(),
    PlanLimits(max_leg_m=6.0, geofence_center_en=(10.0, -5.0), geofence_radius_m=4.0),
    PlanLimits(max_leg_m=10.0, fov_margin_deg=8.0, max_view_angle_deg=25.0),
])
def test_plan_obeys_the_limits_and_beats_the_grid(limits: PlanLimits) -> None:
    noise = PlanNoise()
    plan = plan_baseline(CAMERA, MOUNT, VIEW1, PIXEL, 20.0, 2.0, noise, limits)
    p = plan.pose
    assert limits.min_leg_m - 1e-6 <= plan.leg_m <= limits.max_leg_m + 1e-6
    assert math.dist((p.x_m, p.y_m), limits.geofence_center_en) <= limits.geofence_radius_m + 1e-6
    target = plan.target_enu_m
    assert math.dist((p.x_m, p.y_m), target[:2]) >= limits.min_standoff_m
    base = cr.ViewModel(CAMERA, MOUNT, 1)
    for r in (16.0, 20.0, 24.0):   # the range prior +-2 sigma stays in view
        assert _sees(p, cr.ray_point(base, (VIEW1.x_m, VIEW1.y_m, VIEW1.heading_deg),
                                     PIXEL, r), limits.fov_margin_deg)
    # the plan's covariance is the CRLB of the two views
    again = predicted_covariance(CAMERA, MOUNT, [VIEW1, p], target, noise)
    np.testing.assert_allclose(again, plan.covariance_enu, rtol=1e-9)
    # no feasible alternative on a fine random sample does better
    rng = np.random.default_rng(0)
    best_other = math.inf
    for _ in range(150):
        r = rng.uniform(limits.min_leg_m, limits.max_leg_m)
        a = rng.uniform(0, 2 * math.pi)
        x, y = VIEW1.x_m + r * math.sin(a), VIEW1.y_m + r * math.cos(a)
        if math.dist((x, y), limits.geofence_center_en) > limits.geofence_radius_m:
            continue
        heading = math.degrees(math.atan2(target[0] - x, target[1] - y))
        cand = ViewPose(x, y, heading)
        v_old = np.array([VIEW1.x_m, VIEW1.y_m, 0.0]) - target
        v_new = np.array([x, y, 0.0]) - target
        ang = math.degrees(math.acos(np.dot(v_old, v_new) / np.linalg.norm(v_old)
                                     / np.linalg.norm(v_new)))
        if ang > limits.max_view_angle_deg or np.linalg.norm(v_new[:2]) < limits.min_standoff_m:
            continue
        if not all(_sees(cand, cr.ray_point(base, (VIEW1.x_m, VIEW1.y_m, VIEW1.heading_deg),
                                            PIXEL, rr), limits.fov_margin_deg)
                   for rr in (16.0, 20.0, 24.0)):
            continue
        best_other = min(best_other, _semi_major(
            predicted_covariance(CAMERA, MOUNT, [VIEW1, cand], target, noise)))
    assert plan.semi_major_95_m <= best_other * 1.02


def test_next_best_view_shrinks_the_ellipse_and_correlation_helps() -> None:
    limits = PlanLimits(max_leg_m=8.0)
    first = plan_baseline(CAMERA, MOUNT, VIEW1, PIXEL, 20.0, 2.0, PlanNoise(), limits)
    nxt = plan_next_view(CAMERA, MOUNT, [VIEW1, first.pose], first.target_enu_m, PlanNoise(),
                         limits, target_covariance_enu=first.covariance_enu)
    assert nxt.current_semi_major_95_m == pytest.approx(first.semi_major_95_m, rel=1e-6)
    assert nxt.semi_major_95_m < first.semi_major_95_m
    filtered = plan_baseline(CAMERA, MOUNT, VIEW1, PIXEL, 20.0, 2.0,
                             PlanNoise(position_correlation=0.9, heading_correlation=0.9),
                             limits)
    assert filtered.semi_major_95_m < first.semi_major_95_m


def test_known_size_plan_is_bounded_with_one_view() -> None:
    plan = plan_baseline(CAMERA, MOUNT, VIEW1, PIXEL, 20.0, 2.0,
                         PlanNoise(sigma_diameter_px=0.3), PlanLimits(max_leg_m=3.0))
    assert math.isfinite(plan.current_semi_major_95_m)
    assert plan.semi_major_95_m < plan.current_semi_major_95_m


def test_infeasible_and_bad_limits() -> None:
    with pytest.raises(DegenerateGeometryError):   # the fence leaves no room to move
        plan_baseline(CAMERA, MOUNT, VIEW1, PIXEL, 20.0, 2.0, PlanNoise(),
                      PlanLimits(geofence_center_en=(100.0, 100.0), geofence_radius_m=1.0))
    with pytest.raises(InputError):
        plan_baseline(CAMERA, MOUNT, VIEW1, PIXEL, 20.0, 2.0, PlanNoise(),
                      PlanLimits(min_leg_m=5.0, max_leg_m=2.0))
    with pytest.raises(InputError):
        plan_baseline(CAMERA, MOUNT, VIEW1, PIXEL, -3.0, 2.0)
