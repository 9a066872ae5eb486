"""The EKF's joint covariance of two view poses (nav.ekf stochastic cloning) against Monte
Carlo of the simulated robot, on the bench's closed-loop manoeuvre: stand 10 s, view 1,
drive the baseline sideways, turn back, stand 1 s, view 2 (tools/bench_accuracy._Rig)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

import tools.bench_accuracy as ba
from vision.uncertainty import CHI2_95_2DOF

_BASELINE = np.array([[-1.0, 0, 0, 1, 0, 0], [0, -1.0, 0, 0, 1, 0]])


def _baseline_nees(seed: int, distance_m: float = 20.07) -> tuple[float, float]:
    """NEES of the baseline (view 2 - view 1 position, 2 dof) under the filter's joint
    covariance of its two clones, and under the same without the cross terms."""
    rig = ba._Rig(distance_m, seed, "low", ("ekf",))
    f = rig.nav["ekf"].filter
    errors, ids = [], []
    for leg in (0, 1):
        if leg:
            rig.drive_to("ekf", ba.closed_baseline_m(distance_m), 0.0)
            rig.turn_to("ekf", 0.0)
        rig.wait(10.0 if leg == 0 else 1.0)
        rig.pose("ekf")
        c = f.clone_pose()
        t = rig.sim.truth
        errors.append(np.array([c.pose.x_m - t.x_m, c.pose.y_m - t.y_m]))
        ids.append(c.clone_id)
    joint = f.clone_covariance(ids)
    b = errors[1] - errors[0]
    out = []
    for cov in (joint, np.kron(np.eye(2), np.ones((3, 3))) * joint):
        cb = _BASELINE @ cov @ _BASELINE.T
        out.append(float(b @ np.linalg.solve(cb, b)))
    return out[0], out[1]


@pytest.mark.parametrize("n_runs", [10, pytest.param(40, marks=pytest.mark.slow)])
def test_baseline_covariance_of_the_views_against_the_simulated_robot(n_runs: int) -> None:
    # The simulated robot is not the filter's model (its slip, its lateral and speed
    # dynamics), so the checks use the 99.9 % chi-square band of the mean NEES: the
    # baseline's NEES inside it (measured 1.43 over the 40 runs, 2 ideal: slightly
    # conservative) and its 95 % region holding the truth at least as often as a 95 %
    # region may by chance; without the cross terms (views as independent) the NEES falls
    # below the band (0.17 over the 40 runs: the shared GPS bias makes the baseline far
    # better known than either position).
    nees = np.array([_baseline_nees(1000 + k) for k in range(n_runs)])
    low, high = chi2.ppf([0.0005, 0.9995], 2 * n_runs) / n_runs
    assert low <= nees[:, 0].mean() <= high, (nees[:, 0].mean(), low, high)
    inside = int(np.sum(nees[:, 0] <= CHI2_95_2DOF))
    assert inside >= n_runs - max(1, math.ceil(0.05 * n_runs + 3 * math.sqrt(0.0475 * n_runs)))
    assert nees[:, 1].mean() < low, nees[:, 1].mean()
