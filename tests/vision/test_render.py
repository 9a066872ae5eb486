"""vision/render: the rendered image and its truth against direct projection."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.camera import CameraModel
from vision.render import (
    CAMERA_FRAME_POSE,
    SceneOptions,
    TargetPlacement,
    facing_target,
    render_scene,
)
from vision.target import TargetSpec

CAM = CameraModel.from_focal_mm(5.4, 5.6, 640, 480)
CAM_DIST = CameraModel(fx=900.0, fy=905.0, cx=322.0, cy=236.0, width=640, height=480,
                       distortion=(-0.25, 0.08, 0.001, -0.0005, 0.0))
CLEAN = SceneOptions(background="flat", noise_sigma_dn=0.0, blur_sigma_px=0.0, gamma=1.0)


def _rim_px(camera, pose, placement, n=720):
    return camera.project(pose.to_camera(placement.rim_points_m(n)))


@settings(max_examples=12, deadline=None)
@given(dist=st.floats(8.0, 60.0), obliq=st.floats(-60.0, 60.0), lateral=st.floats(-0.25, 0.25),
       up=st.floats(0.5, 2.0), distorted=st.booleans())
def test_truth_matches_direct_projection(dist, obliq, lateral, up, distorted) -> None:
    camera = CAM_DIST if distorted else CAM
    pose, placement = facing_target(dist, obliq, lateral_m=lateral * dist, center_up_m=up)
    frame = render_scene(camera, pose, placement, CLEAN, np.random.default_rng(0))
    t = frame.truth
    assert t is not None
    center = camera.project(pose.to_camera(placement.center_m[None, :]))[0]
    np.testing.assert_allclose(t.center_px, center, atol=1e-9)
    rim = _rim_px(camera, pose, placement)
    np.testing.assert_allclose(t.bbox, [rim[:, 0].min(), rim[:, 1].min(), rim[:, 0].max(),
                                        rim[:, 1].max()], atol=0.05)
    # the major axis is the longest chord through the ellipse centre (antipodal rim points
    # of the fitted ellipse); a perspective circle has its axes close to 2 * max/min radius
    radii = np.hypot(*(rim - t.ellipse_center_px).T)
    assert t.diameter_px == pytest.approx(2 * radii.max(), rel=0.01, abs=0.05)
    assert t.axes_px[1] == pytest.approx(2 * radii.min(), rel=0.01, abs=0.05)
    sight = pose.center_enu_m - placement.center_m
    cos_ob = float(placement.normal @ sight) / float(np.linalg.norm(sight))
    assert t.obliquity_deg == pytest.approx(math.degrees(math.acos(cos_ob)), abs=1e-6)
    assert t.obliquity_deg <= abs(obliq) + math.degrees(math.atan(abs(lateral)) +
                                                        math.atan(abs(up - 1.5) / dist)) + 1e-6
    assert t.distance_m == pytest.approx(float(np.linalg.norm(pose.center_enu_m
                                                              - placement.center_m)))
    assert t.visible == bool(camera.contains(center[None, :])[0])


def test_straight_on_size_is_f_d_over_z() -> None:
    for dist in (20.0, 50.0, 100.0):
        pose, placement = facing_target(dist, 0.0)
        t = render_scene(CAM, pose, placement, CLEAN).truth
        assert t.diameter_px == pytest.approx(CAM.fx * 1.0 / dist, rel=1e-3)
        assert t.axes_px[1] / t.axes_px[0] == pytest.approx(1.0, abs=1e-3)


def test_oblique_view_is_foreshortened_by_cos_obliquity() -> None:
    for obl in (30.0, 60.0):
        pose, placement = facing_target(50.0, obl)
        t = render_scene(CAM, pose, placement, CLEAN).truth
        assert t.axes_px[1] / t.axes_px[0] == pytest.approx(math.cos(math.radians(obl)),
                                                            abs=0.01)
        assert t.obliquity_deg == pytest.approx(obl, abs=0.05)


@pytest.mark.parametrize("camera", [CAM, CAM_DIST])
def test_pixels_show_the_target_where_the_truth_says(camera) -> None:
    pose, placement = facing_target(12.0, 20.0, lateral_m=1.5, center_up_m=1.2)
    frame = render_scene(camera, pose, placement, CLEAN, np.random.default_rng(1))
    img = frame.image.astype(float)
    t = frame.truth
    u, v = np.round(t.center_px).astype(int)
    spec = placement.spec
    assert img[v, u] > 200  # the line crossing: white (0.85 radiance, gamma 1)
    # a point in a quadrant (45 degrees between the lines, half the radius out) is black
    q = placement.center_m + 0.3 * (placement.x_axis + placement.y_axis)
    qu, qv = np.round(camera.project(pose.to_camera(q[None, :]))[0]).astype(int)
    assert img[qv, qu] < 255 * spec.disc_reflectance + 3
    # the dark-or-line area inside the rim matches the projected disc's area
    rim = _rim_px(camera, pose, placement)
    area = cv2.contourArea(rim.astype(np.float32))
    background = float(np.median(img))
    coverage = np.abs(img - background) / np.abs(img - background).max()
    on_target = float((np.abs(img - background) > 5).sum())
    assert on_target == pytest.approx(area, rel=0.05)
    assert coverage.max() == 1.0


def test_antialiased_edge_is_subpixel() -> None:
    # a large disc on flat grey: the grey-level area equals the projected area closely
    spec = TargetSpec(line_count=0)
    pose, placement = facing_target(10.0, 35.0, spec=spec, center_up_m=1.5)
    frame = render_scene(CAM, pose, placement, CLEAN)
    img = frame.image.astype(float)
    bg = float(img[0, 0])
    disc = 255 * spec.disc_reflectance
    cover = np.clip((bg - img) / (bg - disc), 0, 1)
    area = cv2.contourArea(_rim_px(CAM, pose, placement).astype(np.float32))
    assert cover.sum() == pytest.approx(area, rel=0.003)


def test_target_free_scenes_and_determinism() -> None:
    pose, _ = facing_target(30.0)
    opts = SceneOptions(plain_discs=2, dark_blobs=2, bright_circles=2, crossing_lines=2,
                        jpeg_quality=70, shot_noise=0.2)
    a = render_scene(CAM, pose, None, opts, np.random.default_rng(7))
    b = render_scene(CAM, pose, None, opts, np.random.default_rng(7))
    c = render_scene(CAM, pose, None, opts, np.random.default_rng(8))
    assert a.truth is None and a.image.shape == (480, 640) and a.image.dtype == np.uint8
    np.testing.assert_array_equal(a.image, b.image)
    assert np.abs(a.image.astype(int) - c.image).mean() > 1.0
    kinds = sorted({d["kind"] for d in a.distractors})
    assert kinds == ["bright_circle", "crossing_lines", "dark_blob", "plain_disc"]


def test_distractors_keep_off_the_target() -> None:
    pose, placement = facing_target(20.0)
    frame = render_scene(CAM, pose, placement, SceneOptions(plain_discs=6, dark_blobs=6),
                         np.random.default_rng(3))
    x0, y0, x1, y1 = frame.truth.bbox
    for d in frame.distractors:
        cx, cy = d["center_px"]
        assert not (x0 < cx < x1 and y0 < cy < y1)


def test_occlusion_and_visibility() -> None:
    pose, placement = facing_target(20.0)
    t = render_scene(CAM, pose, placement, SceneOptions(occlusion_fraction=0.3),
                     np.random.default_rng(2)).truth
    assert 0.1 < t.occluded_fraction < 0.4 and t.visible
    t = render_scene(CAM, pose, placement, SceneOptions(occlusion_fraction=0.9),
                     np.random.default_rng(2)).truth
    assert t.occluded_fraction > 0.6 and not t.visible
    back = TargetPlacement.standing(0.0, 20.0, 0.0, center_up_m=1.5)  # facing away
    t = render_scene(CAM, pose, back, CLEAN).truth
    assert t is not None and not t.visible and t.obliquity_deg == pytest.approx(0.0, abs=1e-6)
    behind = TargetPlacement.standing(0.0, -20.0, 0.0, center_up_m=1.5)
    frame = render_scene(CAM, pose, behind, CLEAN)
    assert frame.truth is None


def test_lying_target_and_camera_frame_placement() -> None:
    pose, _ = facing_target(10.0, camera_height_m=1.5)
    lying = TargetPlacement.lying(0.0, 6.0)
    t = render_scene(CAM, pose, lying, CLEAN).truth
    # a flat disc seen at elevation e is foreshortened by sin(e); being e below the optical
    # axis stretches the image vertically by 1 / cos(e) more than across: tan(e) in all
    expected = 1.5 / 6.0
    assert t.axes_px[1] / t.axes_px[0] == pytest.approx(expected, rel=0.01)
    assert abs(t.angle_deg % 180.0) == pytest.approx(0.0, abs=1.0) or \
        abs(t.angle_deg % 180.0 - 180.0) < 1.0  # major axis horizontal
    # the same target placed directly in the camera frame (x right, y down, z forward)
    cam_frame = TargetPlacement(center_m=np.array([0.0, 0.0, 15.0]),
                                normal=np.array([0.0, 0.0, -1.0]),
                                x_axis=np.array([1.0, 0.0, 0.0]))
    frame = render_scene(CAM, CAMERA_FRAME_POSE, cam_frame, SceneOptions(world_up=(0, -1, 0)))
    np.testing.assert_allclose(frame.truth.center_px, [CAM.cx, CAM.cy], atol=1e-9)
    assert frame.truth.diameter_px == pytest.approx(CAM.fx / 15.0, rel=1e-3)
    sky, ground = frame.image[:100].mean(), frame.image[-100:].mean()
    assert sky > ground + 40  # world_up = -y: sky at the top


def test_bad_options_are_rejected() -> None:
    with pytest.raises(ValueError):
        SceneOptions(background="moon")
    with pytest.raises(ValueError):
        SceneOptions(occlusion_fraction=1.5)
    with pytest.raises(ValueError):
        SceneOptions(jpeg_quality=0)
    pose, placement = facing_target(20.0)
    with pytest.raises(ValueError):
        render_scene(CAM, pose, placement, SceneOptions(background_radiance=np.zeros((3, 3))))
