"""vision/disc_diameter: the rim model's fit on rendered discs (clean, with a horizon just
above a 100 m disc), the model against the physics where the bars meet the rim, its
covariance against Monte Carlo in white noise, and a round disc's major axis (not the
larger of two noisy axes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vision import disc_diameter as dd
from vision.camera import CameraModel
from vision.render import SceneOptions, facing_target, render_scene
from vision.target import TargetSpec

CAM = CameraModel.from_focal_mm(5.4, 5.6, 640, 480)
SPEC = TargetSpec()
HALF_WIDTH_Q = 0.5 * SPEC.line_width_m / SPEC.radius_m
GAMMA = 2.2
BLUR0_PX = 0.8  # the detector's first blur sigma (template_blur_px 0.7 with the pixel)
CLEAN = SceneOptions(background="flat", noise_sigma_dn=0.0, blur_sigma_px=0.5)


def _scene(dist, obliq=0.0, *, options=CLEAN, seed=0, up=0.75, roll=20.0):
    """A rendered frame and the lines' image angles through the centre (what the cross
    fit hands the rim model)."""
    pose, placement = facing_target(dist, obliq, center_up_m=up, roll_deg=roll,
                                    lateral_m=0.05 * dist, spec=SPEC)
    frame = render_scene(CAM, pose, placement, options, np.random.default_rng(seed))
    c = frame.truth.center_px
    thetas = []
    for a in SPEC.line_angles_rad():
        p = placement.center_m + 0.3 * (math.cos(a) * placement.x_axis
                                        + math.sin(a) * placement.y_axis)
        d = CAM.project(pose.to_camera(p[None, :]))[0] - c
        thetas.append(math.atan2(d[1], d[0]))
    return frame, thetas


def _start(t, scale=1.0, shift=(0.0, 0.0)):
    """A first ellipse about the truth's: scaled and shifted (the rim-ray ellipse's
    errors)."""
    th = math.radians(t.angle_deg)
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    e = rot @ np.diag([0.5 * t.axes_px[0] * scale, 0.5 * t.axes_px[1] * scale])
    return t.ellipse_center_px + np.asarray(shift, dtype=float), e


def _fit(image, t, thetas, scale=1.0, shift=(0.0, 0.0), rough=False, origin=(0, 0)):
    """The fit from a first ellipse about the truth's; `image` may be a crop whose
    top-left pixel is `origin` of the frame."""
    c, e = _start(t, scale, shift)
    o = np.asarray(origin, dtype=float)
    return dd.fit_diameter(image, c - o, e, t.center_px - o, thetas, HALF_WIDTH_Q, GAMMA,
                           BLUR0_PX, rough)


def _crop(frame, half_px=40):
    """A window of the frame about the target and its top-left pixel (x, y)."""
    cx, cy = (int(round(v)) for v in frame.truth.center_px)
    x0, y0 = cx - half_px, cy - half_px
    return frame.image[y0:y0 + 2 * half_px, x0:x0 + 2 * half_px].astype(float), (x0, y0)


@pytest.mark.parametrize("dist,obliq", [(10.0, 0.0), (20.0, 30.0), (50.0, 0.0),
                                        (80.0, 30.0), (100.0, 0.0)])
def test_the_fit_is_unbiased_on_clean_renders(dist, obliq) -> None:
    # from a first rim 8 % large (the rim rays' bias at 100 m was +7-15 %)
    frame, thetas = _scene(dist, obliq)
    t = frame.truth
    fit = _fit(frame.image, t, thetas, scale=1.08, shift=(0.3, -0.2))
    assert fit is not None
    assert fit.major_px == pytest.approx(t.diameter_px, rel=0.01)
    assert fit.minor_px == pytest.approx(t.axes_px[1], rel=0.015)
    assert 0.4 < fit.blur_sigma_px < 0.75  # 0.5 px optics and the pixel's footprint


def test_a_small_discs_rough_size_is_found_by_the_scan() -> None:
    frame, thetas = _scene(100.0)
    t = frame.truth
    fit = _fit(frame.image, t, thetas, scale=1.45, rough=True)  # the small path's grid top
    assert fit is not None and fit.major_px == pytest.approx(t.diameter_px, rel=0.02)


def test_a_horizon_just_above_a_100m_disc_does_not_pull_the_rim() -> None:
    # the disc's centre 0.6 m below the camera's height: the horizon runs ~1 px above its
    # rim; the sky's level, filled in along the rows, stays out of the disc (one level per
    # sector read such discs 3-6 % large on the bench; the bound at 100 m is 5 %)
    errs = []
    for seed in range(4):
        opts = SceneOptions(noise_sigma_dn=1.0, blur_sigma_px=0.5)
        frame, thetas = _scene(100.0, options=opts, seed=seed, up=0.9)
        t = frame.truth
        fit = _fit(frame.image, t, thetas, scale=1.05)
        assert fit is not None
        errs.append(fit.major_px / t.diameter_px - 1.0)
    assert abs(float(np.mean(errs))) < 0.05, errs


def test_the_fits_covariance_matches_monte_carlo_in_white_noise() -> None:
    # one clean 50 m disc at 30 degrees, 4 DN of white noise drawn 100 times: the fit's
    # formal 1-sigma (its reported one / formal_scale, the factor for textured and JPEG
    # scenes) against the scatter of the major and minor axes
    frame, thetas = _scene(50.0, 30.0, options=SceneOptions(background="flat",
                                                           noise_sigma_dn=0.0,
                                                           blur_sigma_px=0.8))
    t = frame.truth
    rng = np.random.default_rng(5)
    base, origin = _crop(frame)
    majors, minors, sig_major, sig_minor = [], [], [], []
    for _ in range(100):
        noisy = np.clip(np.rint(base + rng.normal(0.0, 4.0, base.shape)), 0, 255)
        fit = _fit(noisy.astype(np.uint8), t, thetas, origin=origin)
        assert fit is not None
        majors.append(fit.major_px)
        minors.append(fit.minor_px)
        k = dd.formal_scale(fit.major_px)
        sig_major.append(math.sqrt(fit.axes_cov_px2[0, 0]) / k)
        sig_minor.append(math.sqrt(fit.axes_cov_px2[1, 1]) / k)
    # (100 draws: the sample sigma is within ~14 % of the true one at 2 sigma)
    assert float(np.std(majors)) / float(np.mean(sig_major)) == pytest.approx(1.0, abs=0.2)
    assert float(np.std(minors)) / float(np.mean(sig_minor)) == pytest.approx(1.0, abs=0.2)
    assert float(np.mean(majors)) == pytest.approx(t.diameter_px, rel=0.005)


def test_a_round_discs_major_axis_is_not_the_larger_of_two_noisy_axes() -> None:
    # straight on the disc is round: the larger of two noisy axes would read ~0.56 sigma
    # large; the half-difference less its variance does not
    frame, thetas = _scene(80.0, options=SceneOptions(background="flat", noise_sigma_dn=0.0,
                                                      blur_sigma_px=0.8))
    t = frame.truth
    rng = np.random.default_rng(6)
    base, origin = _crop(frame, 20)
    err, sig = [], []
    for _ in range(80):
        noisy = np.clip(np.rint(base + rng.normal(0.0, 6.0, base.shape)), 0, 255)
        fit = _fit(noisy.astype(np.uint8), t, thetas, origin=origin)
        assert fit is not None
        err.append(fit.major_px - t.diameter_px)
        half = math.sqrt(fit.axes_cov_px2[0, 0])
        sig.append(half)
    assert abs(float(np.mean(err))) < 0.25 * float(np.mean(sig))


def _exact_render(radius_px, sigma_px, background, line_reflectance, center, theta0,
                  fine=16):
    """A plain-grid image of the target by the physics itself, not the renderer: the
    scene (disc, two radial bars of SPEC's width, background; linear light) on a grid
    `fine` times finer than the pixels, blurred by a Gaussian of `sigma_px` there, then
    averaged over each pixel's square (its footprint), then the camera's gamma."""
    from scipy.ndimage import gaussian_filter

    n_px = int(2 * radius_px + 14)
    xs = (np.arange(n_px * fine) + 0.5) / fine - 0.5  # pixel i spans [i - 0.5, i + 0.5)
    gx, gy = np.meshgrid(xs, xs)
    dx, dy = gx - center[0], gy - center[1]
    disc = dx * dx + dy * dy <= radius_px ** 2
    bars = np.zeros_like(disc)
    thetas = [theta0, theta0 + 0.5 * math.pi]
    for th in thetas:
        bars |= np.abs(-math.sin(th) * dx + math.cos(th) * dy) <= HALF_WIDTH_Q * radius_px
    scene = np.where(disc, np.where(bars, line_reflectance, SPEC.disc_reflectance),
                     background)
    light = gaussian_filter(scene, sigma_px * fine, mode="nearest")
    light = light.reshape(n_px, fine, n_px, fine).mean(axis=(1, 3))
    return np.clip(np.rint(255.0 * light ** (1.0 / GAMMA)), 0, 255).astype(np.uint8), thetas


@pytest.mark.parametrize("background", [0.22, 0.6])
def test_the_model_is_the_blurred_targets_light_where_the_bars_meet_the_rim(background) -> None:
    # An 80 m disc (12 px) with a 0.8 px blur rendered from the physics (a Gaussian PSF
    # and the pixel's square over the scene): the model must be that light, the bars' ends
    # at the curved rim included (blur(disc x bar); blur(disc) x blur(bar) left 0.80-0.87
    # DN RMS on the dark background, 0.54-0.56 on the light one, and read the mean axis
    # +0.05 % / -0.36 %; this model 0.23-0.27 DN, -0.06 % / -0.09 %). 8-bit rounding
    # alone leaves ~0.29 DN RMS.
    rng = np.random.default_rng(3)
    errs = []
    for _ in range(4):
        r_px = 6.0
        c = 13.0 + rng.uniform(-0.5, 0.5, 2)
        img, thetas = _exact_render(r_px, 0.8, background, SPEC.line_reflectance, c,
                                    float(rng.uniform(0.0, 0.5 * math.pi)))
        fit = dd.fit_diameter(img, c + 0.1, np.eye(2) * r_px * 1.05, c, thetas,
                              HALF_WIDTH_Q, GAMMA, BLUR0_PX)
        assert fit is not None
        assert fit.residual_dn < 0.45
        assert fit.blur_sigma_px == pytest.approx(math.sqrt(0.8 ** 2 + 1.0 / 12.0), abs=0.03)
        errs.append(0.5 * (fit.major_px + fit.minor_px) / (2.0 * r_px) - 1.0)
    assert abs(float(np.mean(errs))) < 0.0015, errs
