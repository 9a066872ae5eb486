"""vision.crlb: the Cramér–Rao bound against closed forms and Monte Carlo of the fused
(efficient) estimator, and the fused estimator's covariance against Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vision import crlb as cr
from vision.camera import CameraModel
from vision.pose import CameraMount
from vision.uncertainty import CHI2_95_3DOF

CAMERA = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480)
MOUNT = CameraMount(up_m=1.5)


@pytest.mark.parametrize(("baseline_m", "depth_m", "sigma_px"),
                         [(2.0, 20.0, 0.5), (0.5, 5.0, 1.0), (8.0, 30.0, 0.3)])
def test_parallel_stereo_closed_form(baseline_m: float, depth_m: float,
                                     sigma_px: float) -> None:
    """Known poses, parallel optical axes, target at camera height: Z = b f / d (5.5) with
    a disparity of two independent pixels, so sigma_Z = sqrt(2) sigma_px Z^2 / (b f)."""
    model = cr.ViewModel(CAMERA, MOUNT, 2)
    noise = cr.Noise(sigma_pixel=np.full(2, sigma_px), pose_covariance=np.zeros((6, 6)))
    theta = cr.theta_from([baseline_m / 2, depth_m, 1.5], [[0, 0, 0], [baseline_m, 0, 0]])
    bound = cr.crlb(model, noise, theta[None])[0]
    expected = math.sqrt(2.0) * sigma_px * depth_m ** 2 / (baseline_m * CAMERA.fx)
    assert math.sqrt(bound[1, 1]) == pytest.approx(expected, rel=1e-4)
    # lateral: X = Z (x_l + x_r) / 2f about the midpoint -> sigma_X = Z sigma / (sqrt 2 f)
    assert math.sqrt(bound[0, 0]) == pytest.approx(
        depth_m * sigma_px / (math.sqrt(2.0) * CAMERA.fx), rel=1e-3)


def test_pose_noise_only_adds_information_loss() -> None:
    model = cr.ViewModel(CAMERA, MOUNT, 2)
    theta = cr.theta_from([1.0, 20.0, 0.5], [[0, 0, 3], [2, 0, -3]])
    exact = cr.Noise(np.full(2, 0.5), np.zeros((6, 6)))
    noisy = cr.Noise(np.full(2, 0.5), cr.independent_pose_covariance(0.5, 0.25, 2))
    corr = cr.Noise(np.full(2, 0.5), cr.independent_pose_covariance(0.5, 0.25, 2, 0.9, 0.9))
    b_exact, b_noisy, b_corr = (np.trace(cr.crlb(model, n, theta[None])[0])
                                for n in (exact, noisy, corr))
    assert b_exact < b_corr < b_noisy


def _monte_carlo(model: cr.ViewModel, noise: cr.Noise, theta: np.ndarray, trials: int,
                 seed: int) -> tuple[np.ndarray, cr.FusedSolution]:
    rng = np.random.default_rng(seed)
    truth_img = model.predict(theta[None])[0]
    img = truth_img + rng.standard_normal((trials, len(truth_img))) * noise.image_sigmas(model)
    poses = theta[3:] + rng.multivariate_normal(np.zeros(3 * model.n_views),
                                                noise.pose_covariance, trials)
    start = np.tile(theta[:3], (trials, 1)) + rng.normal(0.0, 0.5, (trials, 3))
    sol = cr.fused_solve(model, noise, img, poses, start)
    return sol.point - theta[:3], sol


@pytest.mark.parametrize("correlation", [0.0, 0.8])
def test_fused_estimator_attains_the_bound_on_easy_geometry(correlation: float) -> None:
    """Two views 8 m apart converging on a target 15 m away (a 30 deg angle), thesis
    noise: the Monte Carlo spread of the fused estimator equals the CRLB within a few
    per cent per axis, and its reported covariance holds the truth ~95 % of the time."""
    model = cr.ViewModel(CAMERA, MOUNT, 2)
    noise = cr.Noise(np.full(2, 0.5), cr.independent_pose_covariance(
        0.5, 0.25, 2, correlation, correlation))
    theta = cr.theta_from([4.0, 15.0, 1.0], [[0, 0, 15], [8, 0, -15]])
    err, sol = _monte_carlo(model, noise, theta, 2000, seed=3)
    bound = cr.crlb(model, noise, theta[None])[0]
    ratio = np.sqrt(np.diag(np.cov(err.T)) / np.diag(bound))
    assert np.all(np.abs(ratio - 1.0) < 0.05), ratio
    d2 = np.einsum("mi,mij,mj->m", err, np.linalg.inv(sol.point_covariance), err)
    assert 0.93 <= np.mean(d2 <= CHI2_95_3DOF) <= 0.97


def test_known_size_diameters_shrink_the_range_bound() -> None:
    """A short baseline under compass noise leaves the range poorly known; apparent
    diameters (0.3 px on a 1 m target at 20 m) pin it down, and the fused estimator
    attains that bound."""
    theta = cr.theta_from([0.0, 20.0, 0.5], [[-1, 0, 2.86], [1, 0, -2.86]])
    plain = cr.ViewModel(CAMERA, MOUNT, 2)
    sized = cr.ViewModel(CAMERA, MOUNT, 2, with_diameter=(True, True), target_diameter_m=1.0)
    pose_cov = cr.independent_pose_covariance(0.0, 0.5, 2)
    n_plain = cr.Noise(np.full(2, 0.5), pose_cov)
    n_sized = cr.Noise(np.full(2, 0.5), pose_cov, sigma_diameter_px=np.full(2, 0.3))
    s_plain = math.sqrt(cr.crlb(plain, n_plain, theta[None])[0][1, 1])
    s_sized = math.sqrt(cr.crlb(sized, n_sized, theta[None])[0][1, 1])
    # one diameter alone: sigma_r = r^2 sigma_d / (f D) = 400 * 0.3 / 968 = 0.124 m
    assert s_sized < 0.124 < s_plain / 10
    err, _ = _monte_carlo(sized, n_sized, theta, 1500, seed=4)
    assert np.std(err[:, 1]) == pytest.approx(s_sized, rel=0.06)


def test_diameter_model_matches_known_size_ranging() -> None:
    from vision.ranging import range_from_known_size

    model = cr.ViewModel(CAMERA, MOUNT, 1, with_diameter=(True,), target_diameter_m=1.0)
    theta = cr.theta_from([3.0, 25.0, 1.5], [[0, 0, 0]])
    u, v, d = model.predict(theta[None])[0]
    depth, _ = range_from_known_size(1.0, d, CAMERA)
    assert depth == pytest.approx(25.0, rel=1e-9)
    assert u > CAMERA.cx and v == pytest.approx(CAMERA.cy)


def test_behind_the_camera_is_nan() -> None:
    model = cr.ViewModel(CAMERA, MOUNT, 2)
    noise = cr.Noise(np.full(2, 0.5), cr.independent_pose_covariance(0.5, 0.25, 2))
    theta = cr.theta_from([0.0, -20.0, 0.5], [[0, 0, 0], [2, 0, 0]])
    assert np.all(np.isnan(cr.crlb(model, noise, theta[None])))
