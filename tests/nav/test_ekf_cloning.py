"""Stochastic cloning in the navigation EKF (nav.ekf.NavFilter.clone_pose): the joint
covariance of poses taken seconds apart, cross terms included, against Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav.ekf import NavFilter
from tests.nav.nav_scenario import drive
from tests.nav.test_ekf import (
    GPS_BIAS,
    NEES_FORMS,
    _band,
    _honest_start,
    _model_matched_drive,
    _nees_config,
    _run,
)


def test_clones_leave_the_live_filter_unchanged() -> None:
    # The clone is carried beside the filter, never in it: x and P bit for bit the same.
    scenario = drive(seed=41, duration_s=12.0, gps_bias_fraction=0.6)
    config = _nees_config(0.6)
    plain, cloned = NavFilter(config, _honest_start()), NavFilter(config, _honest_start())
    _run(plain, scenario)

    def clone_some(s, filt):
        if round(s.t_s, 6) in (2.0, 5.0, 9.0):
            filt.clone_pose()
        if round(s.t_s, 6) == 6.0:
            filt.drop_clone(filt.clones[0].clone_id)

    _run(cloned, scenario, on_sample=clone_some)
    assert np.array_equal(plain.state, cloned.state)
    assert np.array_equal(plain.covariance, cloned.covariance)
    assert [c.clone_id for c in cloned.clones] == [1, 2]


def test_two_clones_of_one_instant_are_the_same_pose() -> None:
    f = NavFilter(_nees_config(0.6), _honest_start())
    _run(f, drive(seed=42, duration_s=3.0, gps_bias_fraction=0.6))
    a, b = f.clone_pose(), f.clone_pose()
    joint = f.clone_covariance([a.clone_id, b.clone_id])
    pose = f.covariance[:3, :3]
    for block in (joint[:3, :3], joint[:3, 3:], joint[3:, :3], joint[3:, 3:]):
        np.testing.assert_allclose(block, pose, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(f.clone_covariance([b.clone_id, a.clone_id]),
                                  f.clone_covariance([a.clone_id, b.clone_id]))
    with pytest.raises(KeyError):
        f.clone_covariance([a.clone_id, 99])


CLONE_AT_S = (4.0, 12.0)


def _clone_runs(n_runs: int) -> dict[str, list[float]]:
    """Seeded model-matched drives (GPS 60 % Gauss-Markov bias, tau 60 s), poses cloned at
    4 s and 12 s; per run the NEES of the baseline (clone 2 - clone 1, 2 dof) under the
    filter's joint covariance and under the same covariance without cross terms, and the
    NEES of both poses together (6 dof)."""
    out: dict[str, list[float]] = {"baseline": [], "baseline_no_cross": [], "joint": []}
    for run in range(n_runs):
        scenario = _model_matched_drive(np.random.default_rng(700 + run), 5000 + run,
                                        CLONE_AT_S[-1], GPS_BIAS[0])
        errors: list[np.ndarray] = []
        ids: list[int] = []

        def clone(s, filt, errors=errors, ids=ids):
            if round(s.t_s, 6) in CLONE_AT_S:
                c = filt.clone_pose()
                p = c.pose
                errors.append(np.array([p.x_m - s.truth[0], p.y_m - s.truth[1],
                                        math.remainder(p.yaw_rad - s.truth[2], 2 * math.pi)]))
                ids.append(c.clone_id)

        f = NavFilter(_nees_config(GPS_BIAS[0]), _honest_start())
        _run(f, scenario, on_sample=clone)
        joint = f.clone_covariance(ids)
        e = np.concatenate(errors)
        out["joint"].append(float(e @ np.linalg.solve(joint, e)))
        d = np.array([[-1.0, 0, 0, 1, 0, 0], [0, -1.0, 0, 0, 1, 0]])
        base = d @ e
        for key, cov in (("baseline", joint),
                         ("baseline_no_cross", np.kron(np.eye(2), np.ones((3, 3))) * joint)):
            cb = d @ cov @ d.T
            out[key].append(float(base @ np.linalg.solve(cb, base)))
    return out


@pytest.mark.parametrize(("n_runs", "confidence"), NEES_FORMS)
def test_joint_covariance_of_two_clones_against_monte_carlo(n_runs: int,
                                                            confidence: float) -> None:
    # Two poses 8 s (~5 m of driving) apart under a GPS whose error is mostly a bias they
    # share: the baseline between them is known far better than either position. The
    # filter's joint covariance of the two clones holds the baseline's NEES and the joint
    # NEES inside their chi-square bands; dropping the cross terms (views as independent)
    # puts the baseline's NEES below the band (far too conservative).
    nees = _clone_runs(n_runs)
    low, high = _band(n_runs, 2, confidence)
    assert low <= np.mean(nees["baseline"]) <= high, (np.mean(nees["baseline"]), low, high)
    low6, high6 = _band(n_runs, 6, confidence)
    assert low6 <= np.mean(nees["joint"]) <= high6, (np.mean(nees["joint"]), low6, high6)
    assert np.mean(nees["baseline_no_cross"]) < low, np.mean(nees["baseline_no_cross"])
