"""`locate` on views that carry the time of their GPS fix (`time_s`): the views' position
errors share the receiver's slowly wandering bias (sigma.position_bias_fraction, _tau_s),
and the reported covariance is checked against Monte Carlo of that process."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from config.errors import InputError
from nav.nav_config import GpsNoiseConfig
from vision.camera import CameraModel
from vision.locate import (
    DEFAULT_POSITION_BIAS_FRACTION,
    DEFAULT_POSITION_BIAS_TAU_S,
    build_scene,
    input_covariance,
    locate_data,
    parse_problem,
    pose_prior_covariance,
    synthetic_problem,
)
from vision.pose import CameraMount
from vision.uncertainty import CHI2_95_2DOF

CAMERA = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480)
MOUNT = CameraMount(up_m=1.5)
# One of the thesis's closed-loop cases: target 14.9 m ahead, a 4.08 m sideways baseline
# (the target just inside the view) driven at 0.5 m/s plus ~6 s of turns (the fixes
# 14.2 s apart), OmniSTAR-like GPS. Across the line of sight the bias the two fixes share
# moves the target more than anything else does.
TARGET = np.array([0.0, 14.9, 0.75])
VIEWS = ((0.0, 0.0, 0.0), (4.08, 0.0, 0.0))
TIMES_S = (0.0, 14.2)
SIGMA_POSITION_M = 0.44
GPS_RATE_HZ = 2.0


def _timed(data: dict, times=TIMES_S, **sigma) -> dict:
    out = copy.deepcopy(data)
    for v, t in zip(out["views"], times, strict=True):
        v["time_s"] = t
    out["sigma"].update(sigma)
    return out


def _base() -> dict:
    data = synthetic_problem(CAMERA, TARGET, VIEWS, mount=MOUNT)
    data["sigma"]["position_m"] = SIGMA_POSITION_M
    return data


def test_defaults_are_the_navigation_filters_gps_model() -> None:
    gps = GpsNoiseConfig()
    assert DEFAULT_POSITION_BIAS_FRACTION == gps.bias_variance_fraction
    assert DEFAULT_POSITION_BIAS_TAU_S == gps.bias_tau_s


def test_input_covariance_shares_the_bias_between_timed_views() -> None:
    data = synthetic_problem(CAMERA, TARGET, (*VIEWS, (1.0, -1.0, 0.0)), mount=MOUNT)
    data["sigma"]["position_m"] = SIGMA_POSITION_M
    data["views"][2]["sigma"] = {"position_m": 1.0}
    data = _timed(data, times=(0.0, 13.6, 40.0), position_bias_fraction=0.5,
                  position_bias_tau_s=30.0)
    prob = parse_problem(data)
    scene = build_scene(prob)
    cov = input_covariance(prob, scene)
    np.testing.assert_array_equal(np.diag(cov), scene.sigmas ** 2)
    sig = (SIGMA_POSITION_M, SIGMA_POSITION_M, 1.0)
    t = (0.0, 13.6, 40.0)
    for i in range(3):
        for j in range(3):
            if i == j:
                continue
            want = 0.5 * math.exp(-abs(t[i] - t[j]) / 30.0) * sig[i] * sig[j]
            for k in (0, 1):
                assert cov[5 * i + k, 5 * j + k] == pytest.approx(want, rel=1e-12)
            assert cov[5 * i, 5 * j + 1] == 0.0          # easting never with northing
    # Only the positions correlate: headings, pixels stay independent.
    off = cov - np.diag(np.diag(cov))
    pos = np.zeros(len(cov), dtype=bool)
    pos[np.concatenate([5 * np.arange(3), 5 * np.arange(3) + 1])] = True
    assert not np.any(off[~pos]) and not np.any(off[:, ~pos])
    assert np.linalg.eigvalsh(cov)[0] > 0.0
    # The pose prior (3N) the fused estimator and the bound use is the same model.
    prior = pose_prior_covariance(prob, scene)
    assert prior[0, 3] == pytest.approx(cov[0, 5]) and prior[4, 7] == pytest.approx(cov[6, 11])


def test_untimed_problems_are_unchanged() -> None:
    """Without time_s (or with a bias share of 0) the result is the independent one, bit
    for bit; the model's fields alone change nothing."""
    data = synthetic_problem(CAMERA, TARGET, VIEWS, mount=MOUNT,
                             rng=np.random.default_rng(3))
    plain = locate_data(data).to_dict()
    modelled = copy.deepcopy(data)
    modelled["sigma"].update(position_bias_fraction=0.9, position_bias_tau_s=5.0)
    assert locate_data(modelled).to_dict() == plain
    assert locate_data(_timed(data, position_bias_fraction=0.0)).to_dict() == plain
    timed = locate_data(_timed(data)).to_dict()
    assert timed["easting"] == plain["easting"]            # same estimator, same estimate
    assert timed["covariance_enu"] != plain["covariance_enu"]


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["views"][1].pop("time_s"), r"views\[1\]\.time_s: give time_s on every view"),
    (lambda d: d["views"][0].__setitem__("time_s", "12.5"), r"views\[0\]\.time_s"),
    (lambda d: d["views"][0].__setitem__("time_s", float("inf")), r"views\[0\]\.time_s"),
    (lambda d: d["sigma"].__setitem__("position_bias_fraction", 1.5),
     r"sigma\.position_bias_fraction"),
    (lambda d: d["sigma"].__setitem__("position_bias_tau_s", 0.0), r"sigma\.position_bias_tau_s"),
    (lambda d: d.__setitem__("pose_covariance", np.eye(6).tolist()),
     r"views\[0\]\.time_s: pose_covariance already"),
])
def test_bad_timing_names_the_field(mutate, field: str) -> None:
    data = _timed(_base())
    mutate(data)
    with pytest.raises(InputError, match=field) as info:
        locate_data(data, "p.json")
    assert "\n" not in str(info.value)


def _gauss_markov_fixes(rng: np.random.Generator, trials: int, fraction: float,
                        tau_s: float) -> np.ndarray:
    """GPS errors (trials, views, 2) at TIMES_S, simulated as a receiver makes them: a
    first-order Gauss-Markov bias stepped at GPS_RATE_HZ from its stationary spread, plus
    white noise; not from the covariance formula under test."""
    dt = 1.0 / GPS_RATE_HZ
    phi = math.exp(-dt / tau_s)
    sigma_bias = math.sqrt(fraction) * SIGMA_POSITION_M
    sigma_white = math.sqrt(1.0 - fraction) * SIGMA_POSITION_M
    steps = round(TIMES_S[-1] / dt)
    at = [round(t / dt) for t in TIMES_S]
    bias = rng.normal(0.0, sigma_bias, (trials, 2))
    out = np.zeros((trials, len(TIMES_S), 2))
    for k in range(steps + 1):
        if k in at:
            out[:, at.index(k)] = bias
        bias = phi * bias + rng.normal(0.0, sigma_bias * math.sqrt(1 - phi * phi), (trials, 2))
    return out + rng.normal(0.0, sigma_white, out.shape)


def _errors_and_covariances(trials: int, seed: int, timed: bool
                            ) -> tuple[np.ndarray, np.ndarray, dict]:
    base = _base()
    rng = np.random.default_rng(seed)
    gps = _gauss_markov_fixes(rng, trials, 0.6, 60.0)
    origin = np.array([base["views"][0]["easting"], base["views"][0]["northing"]])
    err, cov, methods = [], [], {}
    for k in range(trials):
        data = copy.deepcopy(base)
        for i, v in enumerate(data["views"]):
            v["easting"] += float(gps[k, i, 0])
            v["northing"] += float(gps[k, i, 1])
            v["heading_deg"] += float(rng.normal(0.0, data["sigma"]["heading_deg"]))
            v["pixel"] = [p + float(rng.normal(0.0, data["sigma"]["pixel"]))
                          for p in v["pixel"]]
        if timed:
            data = _timed(data)
        res = locate_data(data)
        methods[res.covariance_method] = methods.get(res.covariance_method, 0) + 1
        err.append(np.array([res.easting, res.northing]) - origin - TARGET[:2])
        cov.append(res.covariance_enu[:2, :2])
    return np.asarray(err), np.asarray(cov), methods


def _spread_ratios(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Square roots of the generalised eigenvalues of the errors' sample covariance
    against the mean reported covariance: 1 = the reported sigma in every direction."""
    p = np.mean(cov, axis=0)
    w, v = np.linalg.eigh(p)
    whiten = v / np.sqrt(w)
    sample = np.cov(err.T)
    return np.sqrt(np.linalg.eigvalsh(whiten.T @ sample @ whiten))


@pytest.mark.parametrize("trials", [400, pytest.param(2000, marks=pytest.mark.slow)])
def test_timed_covariance_matches_monte_carlo_of_the_receiver(trials: int) -> None:
    """Errors drawn by stepping the receiver's bias through time (the default model: 60 %
    of the variance a bias, tau 60 s): the covariance locate reports from the views' times
    matches the estimates' spread in every direction (within 12 %: ~3.4 sampling sigmas
    at 400 trials) and its 95 % ellipse holds the truth 95 % of the time (binomial band,
    4.1 sigma). On the same draws, the views taken as independent miss the spread."""
    err, cov, methods = _errors_and_covariances(trials, seed=17, timed=True)
    assert methods.get("linear", 0) >= 0.9 * trials
    ratios = _spread_ratios(err, cov)
    assert np.all((ratios > 0.88) & (ratios < 1.12)), ratios
    d2 = np.einsum("mi,mij,mj->m", err, np.linalg.inv(cov), err)
    half = 4.1 * math.sqrt(0.95 * 0.05 / trials)
    assert abs(float(np.mean(d2 <= CHI2_95_2DOF)) - 0.95) <= half
    err_i, cov_i, _ = _errors_and_covariances(trials, seed=17, timed=False)
    np.testing.assert_allclose(err_i, err)                 # the same estimates
    ratios_i = _spread_ratios(err_i, cov_i)
    assert not np.all((ratios_i > 0.88) & (ratios_i < 1.12)), ratios_i
