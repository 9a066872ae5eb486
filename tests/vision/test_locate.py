"""vision.locate: the problem schema, triangulation in the world, honest uncertainty."""

from __future__ import annotations

import copy
import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from config.compose import load_sensors
from config.errors import DegenerateGeometryError, InputError
from nav.geodesy import UtmZone, grid_convergence_deg, utm_to_latlon
from vision import uncertainty as unc
from vision.camera import CameraModel
from vision.locate import (
    SigmaSpec,
    UtmSpec,
    build_scene,
    locate,
    locate_data,
    parse_problem,
    synthetic_problem,
)
from vision.pose import CameraMount, camera_pose

CAMERA = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480)
DISTORTED = CameraModel(fx=900.0, fy=910.0, cx=330.0, cy=235.0, width=640, height=480,
                        distortion=(-0.25, 0.08, 0.001, -0.0005, 0.0))
MAST = CameraMount(up_m=1.5)
ORIGIN = (500_000.0, 4_000_000.0)


# --------------------------------------------------------------------------------------
# Random well-conditioned scenes
# --------------------------------------------------------------------------------------

@st.composite
def scenes(draw, min_views: int = 2, max_views: int = 4):
    """(camera, mount, target, views): a target 10-40 m ahead seen from 2-4 points spread
    over a baseline that gives a triangulation angle of at least ~10 deg."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    camera = draw(st.sampled_from([CAMERA, DISTORTED]))
    if draw(st.booleans()):
        mount = CameraMount(forward_m=rng.uniform(-0.5, 0.5), left_m=rng.uniform(-0.3, 0.3),
                            up_m=rng.uniform(0.5, 2.0), yaw_deg=rng.uniform(-20, 20),
                            pitch_deg=rng.uniform(-5, 5), roll_deg=rng.uniform(-3, 3))
    else:
        mount = MAST
    n = draw(st.integers(min_views, max_views))
    dist = rng.uniform(10.0, 40.0)
    bearing = rng.uniform(0.0, 360.0)
    target = np.array([dist * math.sin(math.radians(bearing)),
                       dist * math.cos(math.radians(bearing)), rng.uniform(-0.5, 1.5)])
    views = []
    baseline = dist * rng.uniform(0.3, 0.8)
    for k in range(n):
        # spread the viewpoints along a line across the line of sight
        side = (k / (n - 1) - 0.5) * baseline
        perp = math.radians(bearing + 90.0)
        east = side * math.sin(perp) + rng.normal(0, 1.0)
        north = side * math.cos(perp) + rng.normal(0, 1.0)
        to_target = math.degrees(math.atan2(target[0] - east, target[1] - north))
        heading = to_target - mount.yaw_deg + rng.uniform(-8, 8)
        views.append((east, north, heading))
    return camera, mount, target, views


def _problem(scene, sigma: SigmaSpec | None = None, rng=None, **extra) -> dict:
    camera, mount, target, views = scene
    data = synthetic_problem(camera, target, views, mount=mount, origin_en=ORIGIN,
                             sigma=sigma, rng=rng)
    data.update(extra)
    return data


def _local_error(result, target) -> np.ndarray:
    est = np.array([result.easting - ORIGIN[0], result.northing - ORIGIN[1], result.up])
    return est - np.asarray(target)


# --------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(scenes())
def test_noise_free_views_locate_the_truth(scene) -> None:
    result = locate_data(_problem(scene))
    assert np.max(np.abs(_local_error(result, scene[2]))) < 1e-6
    assert result.reprojection_rms_px < 1e-6
    _, mount, target, views = scene
    for (e, n, h), r in zip(views, result.ranges_m, strict=True):
        centre = camera_pose(e, n, h, mount).center_enu_m
        assert r == pytest.approx(np.linalg.norm(target - centre), rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(scenes(), st.integers(0, 2**32 - 1))
def test_batched_poses_equal_camera_pose(scene, seed: int) -> None:
    """Scene.geometry rebuilds poses for perturbed inputs; it must agree with
    vision.pose.camera_pose (the one home of the convention) for any heading."""
    problem = parse_problem(_problem(scene))
    sc = build_scene(problem)
    rng = np.random.default_rng(seed)
    rows = sc.nominal + rng.normal(size=(5, sc.n_inputs)) * np.tile([3, 3, 40, 5, 5],
                                                                  sc.n_views)
    centers, r_wc, pixels, _ = sc.geometry(rows)
    for m in range(len(rows)):
        for i in range(sc.n_views):
            e, n, h = rows[m, 5 * i: 5 * i + 3]
            pose = camera_pose(e, n, h, problem.mount)
            np.testing.assert_allclose(centers[m, i], pose.center_enu_m, atol=1e-9)
            np.testing.assert_allclose(r_wc[m, i], pose.r_world_camera, atol=1e-12)
            np.testing.assert_array_equal(pixels[m, i], rows[m, 5 * i + 3: 5 * i + 5])


@settings(max_examples=10, deadline=None)
@given(scenes(min_views=2, max_views=3), st.booleans(), st.integers(0, 1000))
def test_refined_jacobian_equals_retriangulating(scene, focal: bool, seed: int) -> None:
    """The implicit-function Jacobian equals finite differences of re-running the full
    triangulation at each step, even with GPS noise leaving pixels of residual."""
    sigma = SigmaSpec(focal_px=8.0 if focal else None)
    problem = parse_problem(_problem(scene, sigma, np.random.default_rng(seed)))
    sc = build_scene(problem)
    cams, poses, pixels = sc.cameras_and_poses(sc.nominal)
    from vision.triangulate import triangulate_views

    tri = triangulate_views(cams, poses, pixels)
    jac = sc.refined_jacobian(tri.point_enu_m, 0.01 * sc.sigmas)
    ref = unc.linear_covariance(sc.outputs_refined, sc.nominal, sc.sigmas, step_scale=0.05)
    scale = np.abs(ref.jacobian).max(axis=1, keepdims=True)
    np.testing.assert_allclose(jac / scale, ref.jacobian / scale, atol=2e-3)


@settings(max_examples=10, deadline=None)
@given(scenes(min_views=2, max_views=4), st.booleans(), st.integers(0, 1000))
def test_batch_outputs_equal_the_reported_triangulation(scene, focal: bool, seed: int) -> None:
    """What sigma points and Monte Carlo propagate (`outputs_batch`, vectorised) is the
    estimator `locate` reports (`outputs_refined`: triangulate_views row by row), focal
    noise included (with distortion too), for perturbed inputs."""
    sigma = SigmaSpec(focal_px=8.0 if focal else None)
    rng = np.random.default_rng(seed)
    sc = build_scene(parse_problem(_problem(scene, sigma, rng)))
    rows = sc.nominal + rng.standard_normal((8, sc.n_inputs)) * sc.sigmas
    batch = sc.outputs_batch(rows)
    single = sc.outputs_refined(rows)
    ok = np.all(np.isfinite(single), axis=1)
    assert np.sum(ok) >= 6
    np.testing.assert_array_equal(np.isfinite(batch[:, 0]), ok)
    np.testing.assert_allclose(batch[ok], single[ok], atol=1e-6)


# --------------------------------------------------------------------------------------
# Uncertainty: FD versus Monte Carlo, and coverage
# --------------------------------------------------------------------------------------

SMALL_NOISE = SigmaSpec(position_m=0.05, heading_deg=0.05, pixel=0.2, focal_px=2.0)


@settings(max_examples=6, deadline=None)
@given(scenes(min_views=2, max_views=3))
def test_fd_covariance_agrees_with_monte_carlo(scene) -> None:
    """Small noise: the first-order covariance matches a Monte Carlo of the full refined
    triangulation within 10 % in every direction (sqrt of the generalised eigenvalues;
    2000 samples give ~1.6 % sampling error per direction)."""
    data = _problem(scene, SMALL_NOISE, uncertainty={"method": "linear"})
    result = locate_data(data)
    sc = build_scene(parse_problem(data))
    mc = unc.monte_carlo(sc.outputs_refined, sc.nominal, sc.sigmas,
                         np.random.default_rng(1), 2000)
    assert mc.valid_fraction == 1.0
    p_fd = result.covariance_enu
    p_mc = mc.covariance[:3, :3]
    w, v = np.linalg.eigh(p_fd)
    whiten = v / np.sqrt(w)
    ratios = np.sqrt(np.linalg.eigvalsh(whiten.T @ p_mc @ whiten))
    assert np.all((ratios > 0.9) & (ratios < 1.1)), ratios
    sd_mc = np.sqrt(np.diag(mc.covariance)[3:])
    np.testing.assert_allclose(result.range_sigma_m, sd_mc, rtol=0.1)


def _trials(scene, sigma: SigmaSpec, trials: int, seed: int, method: str = "auto",
            **options) -> dict:
    """Locate `trials` noisy copies of `scene`; per answered trial the error (local ENU),
    the error of view 0's range, and whether the reported ellipsoid, horizontal ellipse
    and range interval (+-1.96 sigma) hold the truth."""
    rng = np.random.default_rng(seed)
    rec: dict = {"err": [], "range_err": [], "in3": [], "in2": [], "in_range": [],
                 "methods": {}, "failed": 0}
    camera, mount, target, views = scene
    true_range = float(np.linalg.norm(target - camera_pose(*views[0], mount).center_enu_m))
    for _ in range(trials):
        data = _problem(scene, sigma, rng, uncertainty={"method": method, **options})
        try:
            result = locate_data(data)
        except DegenerateGeometryError:
            rec["failed"] += 1     # refused (exit 3): no region reported, counted apart
            continue
        rec["methods"][result.covariance_method] = \
            rec["methods"].get(result.covariance_method, 0) + 1
        err = _local_error(result, target)
        range_err = result.ranges_m[0] - true_range
        rec["err"].append(err)
        rec["range_err"].append(range_err)
        rec["in3"].append(bool(unc.contains(err, result.covariance_enu)[0]))
        rec["in2"].append(bool(unc.ellipse_contains(result.ellipse_95, err[:2])[0]))
        rec["in_range"].append(abs(range_err) <= 1.96 * result.range_sigma_m[0])
    return {k: np.asarray(v) if isinstance(v, list) else v for k, v in rec.items()}


def _coverage(scene, sigma: SigmaSpec, trials: int, seed: int, method: str = "auto",
              **options):
    rec = _trials(scene, sigma, trials, seed, method, **options)
    return float(np.mean(rec["in3"])), float(np.mean(rec["in2"])), rec["methods"], \
        rec["failed"]


def _coverage_band(trials: int) -> tuple[float, float]:
    """Where the share of `trials` independent seeded trials whose 95 % region holds the
    truth may fall: 0.95 +- 4.1 binomial sigmas (a region that is exactly 95 % leaves it
    about once in 25000 checks). That is the band 0.93-0.97 at 2000 trials; fewer trials
    widen it as they must."""
    half = 4.1 * math.sqrt(0.95 * 0.05 / trials)
    return 0.95 - half, 0.95 + half


def _assert_covers(share: float, trials: int) -> None:
    low, high = _coverage_band(trials)
    assert low <= share <= high, (share, trials, low, high)


# Coverage checks: a cheap seeded form in `make test` (its band widened for its trials) and
# the long form under `slow` (`make test-slow`), with the trials the figures were set on.
def _trials_param(quick: int, full: int) -> list:
    return [quick, pytest.param(full, marks=pytest.mark.slow)]


WELL_CONDITIONED = [
    (CAMERA, MAST, np.array([6.0, 21.0, 0.3]), [(0.0, 0.0, 15.0), (8.0, 0.0, -5.0)]),
    (DISTORTED, CameraMount(forward_m=0.3, left_m=-0.2, up_m=1.2, yaw_deg=10.0, pitch_deg=3.0),
     np.array([-12.0, 25.0, 1.0]),
     [(0.0, 0.0, -35.0), (-6.0, 3.0, -40.0), (5.0, 2.0, -45.0)]),
]


@pytest.mark.parametrize("trials", _trials_param(400, 2000))
@pytest.mark.parametrize("index", [0, 1])
def test_95_percent_regions_hold_the_truth_95_percent(index: int, trials: int) -> None:
    """Noisy trials with the thesis's noise (GPS 0.5 m, compass 0.25 deg, pixel 0.5): the
    3-D ellipsoid (chi2 3 dof) and the horizontal ellipse each hold the truth in 95 % of
    them, within the binomial band (93-97 % at 2000 trials, 0.5 % binomial 1-sigma)."""
    in3, in2, methods, failed = _coverage(WELL_CONDITIONED[index], SigmaSpec(), trials,
                                          seed=5)
    assert failed == 0
    assert methods.get("linear", 0) >= 0.95 * trials  # well conditioned: first order suffices
    _assert_covers(in3, trials)
    _assert_covers(in2, trials)


SMALL_ANGLE = (CAMERA, MAST, np.array([0.0, 20.0, 0.0]),
               [(-1.0, 0.0, 2.8624), (1.0, 0.0, -2.8624)])
COMPASS_1DEG = SigmaSpec(position_m=0.0, heading_deg=1.0, pixel=0.5)


def test_small_angle_is_detected_and_propagated_nonlinearly() -> None:
    """2 m baseline, 20 m range, independent compass noise 1 deg: the first-order range
    sigma is about 5 m; the actual error has a long tail away from the cameras (range ~
    baseline / angle, and the angle's noise is a quarter of it); `auto` notices and
    reports the Monte Carlo region instead, which is much larger."""
    data = _problem(SMALL_ANGLE, COMPASS_1DEG)
    lin = locate_data({**data, "uncertainty": {"method": "linear"}})
    auto = locate_data(data)
    assert 4.5 < lin.range_sigma_m[0] < 5.5
    assert auto.covariance_method == "monte_carlo"
    assert auto.nonlinearity is not None and auto.nonlinearity > 0.1
    assert auto.ellipse_95.semi_major_m > 1.25 * lin.ellipse_95.semi_major_m
    assert auto.range_sigma_m[0] > 1.25 * lin.range_sigma_m[0]
    # the actual spread of the estimate: far beyond the 5 m the linear model predicts
    rng = np.random.default_rng(0)
    ranges = []
    for _ in range(400):
        try:
            noisy = locate_data({**_problem(SMALL_ANGLE, COMPASS_1DEG, rng),
                                 "uncertainty": {"method": "linear"}})
        except DegenerateGeometryError:
            continue
        ranges.append(noisy.ranges_m[0])
    err = np.asarray(ranges) - 20.0
    # skewed: the far tail reaches twice as far as the linear 1.96 sigma, the near one not
    assert np.quantile(err, 0.975) > 1.5 * 1.96 * lin.range_sigma_m[0]
    assert -np.quantile(err, 0.025) < 1.96 * lin.range_sigma_m[0]
    assert np.std(err) > lin.range_sigma_m[0]


@functools.cache
def _small_angle_auto_trials(trials: int) -> dict:
    """Seeded noisy copies of the small-angle scene located with `auto` (each trial runs a
    Monte Carlo, so a set is run once and shared)."""
    return _trials(SMALL_ANGLE, COMPASS_1DEG, trials, seed=2)


@pytest.mark.parametrize("trials", _trials_param(250, 1000))
def test_small_angle_reported_ellipse_is_honest(trials: int) -> None:
    """The region and the range interval `auto` reports hold the truth ~95 % of the time.
    Under 1.5 % of the trials are refused as unbounded (exit 3; their noise drew the rays
    nearly parallel); coverage is over the answered ones."""
    rec = _small_angle_auto_trials(trials)
    in3, in2 = float(np.mean(rec["in3"])), float(np.mean(rec["in2"]))
    methods, failed = rec["methods"], rec["failed"]
    answered = trials - failed
    assert methods.get("monte_carlo", 0) >= 0.95 * trials
    assert failed <= 0.015 * trials
    _assert_covers(in3, answered)
    _assert_covers(in2, answered)
    _assert_covers(float(np.mean(rec["in_range"])), answered)


@pytest.mark.slow
def test_small_angle_linear_region_misses_the_truth() -> None:
    """On the same 1000 trials the first-order region holds the truth in under 93 %. The
    shortfall (0.908 over the first 250 trials) is under 3 binomial sigmas at 250 trials,
    so only the long form checks it; the quick suite still sees the linear range interval
    fall short (test_small_angle_figures_of_the_issue, 2000 trials)."""
    lin3, _, _, _ = _coverage(SMALL_ANGLE, COMPASS_1DEG, 1000, seed=2, method="linear")
    assert lin3 < 0.93, lin3


def test_small_angle_figures_of_the_issue() -> None:
    """The issue: "independent compass noise of 1 deg with a 2 m baseline at 20 m: about
    5 m predicted, about 13 m real". Measured here for that set-up (compass 1 deg per view,
    pixel 0.5, no GPS noise; GPS and pixel noise are not in the statement, and GPS 0.5 m
    would make the prediction 8.7 m, not 5):

    - predicted: the first-order range sigma is 5.0 m (1.96 sigma = 9.7 m);
    - real, 2000 trials: the core is first order (68 % half-width ~5.2 m) but the far
      tail is not: the central 95 % of the range error spans about -6.5 .. +17..19 m, a
      half-width of ~12-13 m (12.7 m in theory: range ~ baseline / angle and the angle's
      noise is 24.7 % of it; 12.6 m over 20000 trials, where the symmetric 95 % bound of
      |error| is 13.7 m). The standard deviation (~7 m, what was measured before) is not
      a stable figure: the error has a 1/x tail, no finite variance.

    So "13 m" is the real 95 % half-width set against the predicted 1-sigma; like for like
    it is 9.7 m predicted against ~12.5 m real (95 %), and the far side is 2x the linear
    one. The reported (Monte Carlo) range sigma is honest: +-1.96 sigma (~13.6 m) is close
    to the symmetric 95 % bound of the real error and holds it in 93-97 % of trials."""
    nominal = _problem(SMALL_ANGLE, COMPASS_1DEG)
    lin = locate_data({**nominal, "uncertainty": {"method": "linear"}})
    auto = locate_data(nominal)
    assert 4.8 < lin.range_sigma_m[0] < 5.1
    real = _trials(SMALL_ANGLE, COMPASS_1DEG, 2000, seed=0, method="linear")
    assert real["failed"] == 0
    err = real["range_err"]
    q025, q16, q84, q975 = np.quantile(err, [0.025, 0.16, 0.84, 0.975])
    assert 4.5 < (q84 - q16) / 2 < 5.8                   # the core: first order holds
    assert 11.0 < (q975 - q025) / 2 < 14.5               # the issue's "about 13 m"
    assert -7.5 < q025 < -5.5 and 16.0 < q975 < 21.0     # skewed away from the cameras
    assert np.mean(real["in_range"]) < 0.94              # linear +-1.96 sigma: too short
    # What `auto` reports (its coverage: test_small_angle_reported_ellipse_is_honest).
    assert auto.covariance_method == "monte_carlo"
    bound95 = float(np.quantile(np.abs(err), 0.95))
    assert 1.96 * auto.range_sigma_m[0] == pytest.approx(bound95, rel=0.15)


def test_nonlinearity_weighs_a_mean_shift_by_the_spread_it_causes() -> None:
    """The detector compares the sigma points' second moment about the reported estimate
    with the linear covariance: a mean shift of b linear sigmas counts as a sigma growth
    of sqrt(1 + b^2) - 1 along it (0.1 sigma: 0.5 %, harmless to a 95 % region), a
    spread difference at face value."""
    from vision.locate import _nonlinearity

    lin = np.diag([4.0, 1.0, 0.25, 9.0])
    value = np.array([1.0, 2.0, 3.0, 20.0])

    def ut(shift_sigmas: np.ndarray, scale: float) -> unc.UnscentedPropagation:
        mean = value.copy()
        mean[:3] += shift_sigmas * np.sqrt(np.diag(lin)[:3])
        return unc.UnscentedPropagation(mean=mean, covariance=lin * scale ** 2, valid=True)

    assert _nonlinearity(lin, ut(np.zeros(3), 1.0), value) == pytest.approx(0.0, abs=1e-6)
    assert _nonlinearity(lin, ut(np.array([0.0, 0.1, 0.0]), 1.0), value) == \
        pytest.approx(math.sqrt(1.01) - 1.0, rel=1e-3)
    assert _nonlinearity(lin, ut(np.array([0.0, 0.0, 0.6]), 1.0), value) == \
        pytest.approx(math.sqrt(1.36) - 1.0, rel=1e-3)
    assert _nonlinearity(lin, ut(np.zeros(3), 1.2), value) == pytest.approx(0.2, rel=1e-3)
    assert _nonlinearity(lin, ut(np.zeros(3), 0.8), value) == pytest.approx(0.2, rel=1e-3)
    invalid = unc.UnscentedPropagation(mean=value, covariance=lin, valid=False)
    assert _nonlinearity(lin, invalid, value) == math.inf


def test_monte_carlo_is_deterministic_per_seed() -> None:
    data = _problem(SMALL_ANGLE, COMPASS_1DEG)
    a = locate_data(data).to_dict()
    b = locate_data(copy.deepcopy(data)).to_dict()
    assert a == b
    c = locate_data({**data, "uncertainty": {"seed": 1}}).to_dict()
    assert c["ellipse_95"] != a["ellipse_95"]
    assert c["ellipse_95"]["semi_major_m"] == pytest.approx(a["ellipse_95"]["semi_major_m"],
                                                            rel=0.1)


@pytest.mark.parametrize("method", ["linear", "sigma_points", "monte_carlo"])
def test_methods_agree_on_well_conditioned_problem(method: str) -> None:
    data = _problem(WELL_CONDITIONED[0], SigmaSpec())
    ref = locate_data({**data, "uncertainty": {"method": "linear"}})
    res = locate_data({**data, "uncertainty": {"method": method, "samples": 20000}})
    assert res.covariance_method == method
    assert res.ellipse_95.semi_major_m == pytest.approx(ref.ellipse_95.semi_major_m, rel=0.05)
    np.testing.assert_allclose(res.range_sigma_m, ref.range_sigma_m, rtol=0.05)


def test_zero_noise_gives_zero_covariance() -> None:
    data = _problem(WELL_CONDITIONED[0], SigmaSpec(position_m=0.0, heading_deg=0.0,
                                                   pixel=0.0))
    result = locate_data(data)
    assert np.all(result.covariance_enu == 0.0)
    assert result.ellipse_95.semi_major_m == 0.0


def test_per_view_sigma_overrides_and_focal_sigma() -> None:
    data = _problem(WELL_CONDITIONED[0], SigmaSpec())
    data["views"][1]["sigma"] = {"pixel": 3.0, "position_m": 0.0}
    sc = build_scene(parse_problem(data))
    np.testing.assert_array_equal(sc.sigmas, [0.5, 0.5, 0.25, 0.5, 0.5,
                                              0.0, 0.0, 0.25, 3.0, 3.0])
    base = locate_data(_problem(WELL_CONDITIONED[0], SigmaSpec()))
    with_focal = locate_data(_problem(WELL_CONDITIONED[0], SigmaSpec(focal_px=30.0)))
    assert np.all(with_focal.range_sigma_m > base.range_sigma_m)
    zero_focal = _problem(WELL_CONDITIONED[0], SigmaSpec())
    zero_focal["sigma"]["focal_px"] = 0.0
    np.testing.assert_allclose(locate_data(zero_focal).covariance_enu, base.covariance_enu)


def test_sensor_config_defaults_match_the_schema_defaults() -> None:
    assert load_sensors().locate_sigma() == {"position_m": SigmaSpec().position_m,
                                             "heading_deg": SigmaSpec().heading_deg,
                                             "pixel": SigmaSpec().pixel}
    assert SigmaSpec() == SigmaSpec(position_m=0.5, heading_deg=0.25, pixel=0.5)


# --------------------------------------------------------------------------------------
# UTM, headings
# --------------------------------------------------------------------------------------

def test_true_headings_are_turned_into_grid_headings() -> None:
    """Far from the central meridian grid north is ~2 deg off true north: true headings
    are converted (default with utm), and treating them as grid misplaces the target."""
    zone = UtmZone(17, "N")
    origin = (700_000.0, 4_500_000.0)
    conv = grid_convergence_deg(*origin, zone)
    assert abs(conv) > 1.0
    camera, mount, target, views = WELL_CONDITIONED[0]
    data = synthetic_problem(camera, target, views, mount=mount, origin_en=origin,
                             utm=UtmSpec(zone=17))
    for v in data["views"]:
        v["heading_deg"] += grid_convergence_deg(v["easting"], v["northing"], zone)
    del data["heading_reference"]
    result = locate_data(data)
    assert result.heading_reference == "true"
    est = np.array([result.easting - origin[0], result.northing - origin[1], result.up])
    assert np.max(np.abs(est - target)) < 1e-3
    lat, lon = utm_to_latlon(result.easting, result.northing, zone)
    assert (result.latitude, result.longitude) == pytest.approx((lat, lon), abs=1e-12)
    as_grid = locate_data({**data, "heading_reference": "grid"})
    assert np.hypot(as_grid.easting - result.easting, as_grid.northing - result.northing) > 0.3


def test_no_utm_means_no_latlon_and_grid_headings() -> None:
    result = locate_data(_problem(WELL_CONDITIONED[0]))
    assert result.latitude is None and "latitude" not in result.to_dict()
    data = _problem(WELL_CONDITIONED[0], heading_reference="true")
    with pytest.raises(InputError, match="heading_reference"):
        locate_data(data)


# --------------------------------------------------------------------------------------
# Bad input and degenerate geometry
# --------------------------------------------------------------------------------------

def _good() -> dict:
    return _problem(WELL_CONDITIONED[0])


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["views"][1].pop("pixel"), r"views\[1\]\.pixel"),
    (lambda d: d["views"][0].__setitem__("easting", "abc"), r"views\[0\]\.easting"),
    (lambda d: d["views"][0].__setitem__("easting", "549793.6"), r"views\[0\]\.easting"),
    (lambda d: d["views"][1].__setitem__("heading_deg", float("nan")),
     r"views\[1\]\.heading_deg"),
    (lambda d: d["views"][1].__setitem__("pixel", [1.0, 2.0, 3.0]), r"views\[1\]\.pixel"),
    (lambda d: d["camera"].__setitem__("fx", 0.0), r"camera\.fx"),
    (lambda d: d["camera"].__setitem__("fy", -968.0), r"camera\.fy"),
    (lambda d: d["sigma"].__setitem__("pixel", -1.0), r"sigma\.pixel"),
    (lambda d: d.__setitem__("extra", 1), r"extra"),
    (lambda d: d.pop("camera"), r"camera"),
    (lambda d: d["views"][0].__setitem__("pixel", [2000.0, 100.0]), r"views\[0\]\.pixel"),
    (lambda d: d["views"][1].__setitem__("pixel", [300.0, -200.0]), r"views\[1\]\.pixel"),
    (lambda d: d.__setitem__("views", d["views"][:1]), r"views: need at least 2"),
    (lambda d: d.__setitem__("utm", {"zone": 61}), r"utm\.zone"),
])
def test_bad_input_names_the_field(mutate, field: str) -> None:
    data = _good()
    mutate(data)
    with pytest.raises(InputError, match=field) as info:
        locate_data(data, "p.json")
    assert "\n" not in str(info.value)
    assert str(info.value).startswith("p.json: ")


def test_pixels_slightly_outside_are_accepted() -> None:
    # The margin is 10 % of the larger image side (64 px here): 20 px out is located, the
    # same view 100 px out is refused, naming the pixel.
    data = _good()
    data["views"][0]["pixel"][0] = 640.0 + 20.0
    result = locate_data(data)
    assert np.all(np.isfinite([result.easting, result.northing, result.up]))
    assert np.all(np.isfinite(result.covariance_enu))
    data["views"][0]["pixel"][0] = 640.0 + 100.0
    with pytest.raises(InputError, match=r"views\[0\]\.pixel"):
        locate_data(data)


def test_degenerate_geometry() -> None:
    # parallel rays: same heading, same pixel, side by side
    data = _good()
    for v in data["views"]:
        v["heading_deg"] = 0.0
        v["pixel"] = [319.5, 239.5]
    with pytest.raises(DegenerateGeometryError):
        locate_data(data)
    # rays meeting behind the cameras
    data = _good()
    data["views"][0]["pixel"], data["views"][1]["pixel"] = (data["views"][1]["pixel"],
                                                            data["views"][0]["pixel"])
    data["views"][0]["heading_deg"] -= 30.0
    data["views"][1]["heading_deg"] += 30.0
    with pytest.raises(DegenerateGeometryError):
        locate_data(data)


def test_unbounded_region_is_refused() -> None:
    """Noise so large that many sampled rays diverge: no bounded 95 % region exists."""
    data = _problem(SMALL_ANGLE, SigmaSpec(position_m=0.0, heading_deg=3.0, pixel=0.5))
    with pytest.raises(DegenerateGeometryError, match="bounded"):
        locate_data(data)


def test_locate_accepts_a_validated_problem() -> None:
    # A problem validated once (parse_problem) locates to exactly what the plain data does.
    problem = parse_problem(_good())
    assert locate(problem).to_dict() == locate_data(_good()).to_dict()


# --------------------------------------------------------------------------------------
# Views at very different ranges: every method describes the reported (refined) estimate
# --------------------------------------------------------------------------------------

def _aimed(target: np.ndarray, points_en, offset_deg: float) -> list[tuple[float, float, float]]:
    """Views at local (east, north) headed at the target, turned by offset_deg."""
    return [(e, n, math.degrees(math.atan2(target[0] - e, target[1] - n)) + offset_deg)
            for e, n in points_en]


FAR_TARGET = np.array([0.0, 40.0, 0.3])
# ranges 40.0, 8.5 and 36.4 m (4.7x); a distorted camera with focal-length noise too
UNEQUAL_THREE = (DISTORTED, MAST, FAR_TARGET,
                 _aimed(FAR_TARGET, [(0.0, 0.0), (6.0, 34.0), (-10.0, 5.0)], 3.0))
# ranges 40.0 and 9.9 m (4.0x)
UNEQUAL_TWO = (CAMERA, MAST, FAR_TARGET, _aimed(FAR_TARGET, [(0.0, 0.0), (7.0, 33.0)], -3.0))
UNEQUAL = {"three_views": (UNEQUAL_THREE, SigmaSpec(focal_px=5.0)),
           "two_views": (UNEQUAL_TWO, SigmaSpec())}


def test_unequal_range_scenes_are_what_they_claim() -> None:
    for (_camera, mount, target, views), _ in UNEQUAL.values():
        centres = [camera_pose(e, n, h, mount).center_enu_m for e, n, h in views]
        ranges = np.linalg.norm(target - np.array(centres), axis=1)
        assert ranges.max() / ranges.min() >= 4.0


# ranges 40 and 9 m, 4 deg apart at the target: the near view sits almost on the far ray
_NEAR_ON_RAY = (-9.0 * math.sin(math.radians(4.0)), 40.0 - 9.0 * math.cos(math.radians(4.0)))
UNEQUAL_NARROW = (CAMERA, MAST, FAR_TARGET, _aimed(FAR_TARGET, [(0.0, 0.0), _NEAR_ON_RAY], 2.0))


def test_unequal_ranges_narrow_angle_falls_back() -> None:
    """Ranges 40 and 9 m at a 4 deg triangulation angle, thesis noise: first order holds
    the truth in only ~87 % (3-D) of trials, and `auto` notices in every trial (Monte
    Carlo, or refused as unbounded when over 5 % of its samples diverge). With the sigma
    points through the midpoint triangulation (before), `auto` fell back in only 53 of
    these 199 trials (over 800 trials its answered regions held the truth in 0.86 in 3-D).
    Measured now over 800 trials at the default 2000 samples: 15 % refused, the answered
    Monte Carlo regions hold the truth in 0.968 (3-D) and 0.981 (2-D): conservative
    here. This test runs Monte Carlo with 200 samples: the selection does not depend on
    them."""
    rng = np.random.default_rng(4)
    in3_linear = []
    fell_back = 0
    for _ in range(200):
        data = _problem(UNEQUAL_NARROW, SigmaSpec(), rng)
        try:
            lin = locate_data({**data, "uncertainty": {"method": "linear"}})
        except DegenerateGeometryError:
            continue              # the measured rays themselves are degenerate (~0.4 %)
        in3_linear.append(bool(unc.contains(_local_error(lin, FAR_TARGET),
                                            lin.covariance_enu)[0]))
        try:
            auto = locate_data({**data, "uncertainty": {"samples": 200}})
        except DegenerateGeometryError as err:
            assert "bounded" in str(err)
            fell_back += 1
            continue
        fell_back += auto.covariance_method == "monte_carlo"
    assert len(in3_linear) >= 196
    assert np.mean(in3_linear) < 0.91, np.mean(in3_linear)
    assert fell_back >= 0.98 * len(in3_linear), fell_back


@pytest.mark.parametrize("trials", _trials_param(300, 1000))
@pytest.mark.parametrize("name", sorted(UNEQUAL))
def test_unequal_ranges_linear_region_holds_the_truth(name: str, trials: int) -> None:
    """One view 4-4.7x further than another, thesis noise: first order is adequate for
    the refined estimate (wide triangulation angle), `auto` keeps it, and the 95 %
    ellipsoid and ellipse each hold the truth in 95 % of the trials (binomial band)."""
    scene, sigma = UNEQUAL[name]
    in3, in2, methods, failed = _coverage(scene, sigma, trials, seed=11)
    assert failed == 0
    assert methods.get("linear", 0) >= 0.97 * trials, methods
    _assert_covers(in3, trials)
    _assert_covers(in2, trials)


@pytest.mark.parametrize("long_form", [False, pytest.param(True, marks=pytest.mark.slow)])
@pytest.mark.parametrize("name", sorted(UNEQUAL))
@pytest.mark.parametrize("method", ["monte_carlo", "sigma_points"])
def test_unequal_ranges_sampled_regions_describe_the_reported_estimate(
        name: str, method: str, long_form: bool) -> None:
    """The sampled methods propagate the refined triangulation that is reported. Through
    the midpoint triangulation instead (as before), the 3-D ellipsoid held the truth in
    only ~62-76 % of trials here (NEES 6-9 against 3): the midpoint's Up spread is not
    the refined estimate's. Now 95 % within the binomial band of the trials (Monte Carlo:
    1000 samples a problem to keep it quick; its 2-view coverage sits near 0.94, measured
    0.942 over 1500 trials at the default 2000 samples, the per-problem calibration's own
    sampling noise)."""
    scene, sigma = UNEQUAL[name]
    trials = {"monte_carlo": 400 if name == "three_views" else 800,
              "sigma_points": 600}[method]
    if not long_form:
        trials //= 2 if method == "sigma_points" else 4
    options = {"samples": 1000} if method == "monte_carlo" else {}
    in3, in2, methods, failed = _coverage(scene, sigma, trials, seed=11, method=method,
                                          **options)
    assert failed == 0
    assert methods == {method: trials}
    _assert_covers(in3, trials)
    _assert_covers(in2, trials)


# The closed-loop scenario of `avloc bench accuracy` at 20.07 m (the thesis's baseline: the
# target just inside the view from view 2, 5.49 m) with its two noisiest presets. The bench's
# rows there (150 trials) read 90.0-92.7 %, outside 93-97 %; 1050 trials on the same seeds
# read 93.8-95.0 % with RMSE/CRLB 0.99-1.02: the first 150 were an unlucky draw, not a
# covariance too small. This pins it on independent views (what `locate` is told).
CLOSED_LOOP_20M = (CAMERA, MAST, np.array([0.0, 20.07, 0.75]),
                   [(0.0, 0.0, 0.0), (5.487, 0.0, 0.0)])
LARGE_BEARING_NOISE = {
    "compass_0.5deg": SigmaSpec(position_m=0.438, heading_deg=0.5, pixel=0.5),
    "pixel_1px": SigmaSpec(position_m=0.438, heading_deg=0.25, pixel=1.0),
}


@pytest.mark.parametrize("trials", _trials_param(300, 2000))
@pytest.mark.parametrize("name", sorted(LARGE_BEARING_NOISE))
def test_large_bearing_noise_regions_hold_the_truth(name: str, trials: int) -> None:
    """Compass 0.5 deg or pixel sigma 1 px at 20 m over a 5.5 m baseline: first order
    suffices (`auto` keeps `linear`), the estimate is unbiased to a tenth of its sigma, and
    the ellipsoid, the horizontal ellipse and the range interval hold the truth 95 %."""
    rec = _trials(CLOSED_LOOP_20M, LARGE_BEARING_NOISE[name], trials, seed=17)
    assert rec["failed"] == 0
    assert rec["methods"].get("linear", 0) == trials
    err = rec["err"]
    sd = err.std(axis=0)
    # bias within 4 standard errors plus 0.1 sigma
    assert np.all(np.abs(err.mean(axis=0)) <= 4.0 * sd / math.sqrt(trials) + 0.1 * sd)
    _assert_covers(float(np.mean(rec["in3"])), trials)
    _assert_covers(float(np.mean(rec["in2"])), trials)
    _assert_covers(float(np.mean(rec["in_range"])), trials)
