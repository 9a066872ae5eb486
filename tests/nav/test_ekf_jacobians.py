"""The EKF's hand-derived Jacobians against central finite differences of its model
functions, at random states (hypothesis), including yaw next to the +-pi wrap.

A wrong entry in F or H does not crash anything: the filter just becomes quietly
inconsistent, so each one is checked here against the function it linearises.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from nav.ekf import (
    DIM_X,
    TH,
    NavFilter,
    compass_model,
    gate_distance,
    gps_model,
    motion_jacobian,
    motion_model,
    odometry_model,
)
from nav.frames import wrap_angle_rad
from nav.nav_config import nav_config_from
from nav.samples import PoseEstimate

# Per state: (low, high) of a plausible value, in the state's units (nav/ekf.py docstring).
_RANGES = [(-500.0, 500.0), (-500.0, 500.0), (-math.pi, math.pi), (-2.0, 2.0), (-6.0, 6.0),
           (-1.0, 1.0), (-2.0, 2.0), (-4.0, 4.0), (-3.0, 3.0), (-3.0, 3.0), (-1.0, 1.0),
           (-0.3, 0.3), (-0.3, 0.3)]
assert len(_RANGES) == DIM_X

# Yaw anywhere, or within a few steps' turn of the wrap (either side).
_YAW = st.one_of(st.floats(-math.pi, math.pi, exclude_min=True),
                 st.floats(0.0, 0.05).map(lambda e: math.pi - e),
                 st.floats(0.0, 0.05).map(lambda e: -math.pi + e + 1e-12))


@st.composite
def states(draw: st.DrawFn) -> np.ndarray:
    x = np.array([draw(st.floats(lo, hi)) for lo, hi in _RANGES])
    x[TH] = draw(_YAW)
    return x


DT = st.floats(1e-3, 0.2)
PHI = st.floats(0.9, 1.0)
STEP = 1e-6


def _difference(out_plus: np.ndarray, out_minus: np.ndarray, wrapped: tuple[int, ...]):
    d = out_plus - out_minus
    for i in wrapped:  # an angle output: the difference across the wrap is small, not 2 pi
        d[i] = wrap_angle_rad(float(d[i]))
    return d


def central_jacobian(fn, x: np.ndarray, wrapped: tuple[int, ...] = ()) -> np.ndarray:
    out = np.asarray(fn(x))
    jac = np.zeros((out.shape[0], x.shape[0]))
    for j in range(x.shape[0]):
        e = np.zeros_like(x)
        e[j] = STEP
        jac[:, j] = _difference(np.asarray(fn(x + e)), np.asarray(fn(x - e)), wrapped) / (2 * STEP)
    return jac


def _assert_jacobian(analytic: np.ndarray, numeric: np.ndarray) -> None:
    # Central differences with h = 1e-6 are good to ~1e-8 here (states are O(1..500)).
    np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-6)


@settings(max_examples=150)
@given(states(), DT, PHI)
def test_transition_jacobian_matches_finite_differences(x, dt_s: float, phi: float) -> None:
    numeric = central_jacobian(lambda v: motion_model(v, dt_s, phi), x, wrapped=(TH,))
    _assert_jacobian(motion_jacobian(x, dt_s, phi), numeric)


@settings(max_examples=60)
@given(states())
def test_compass_jacobian_matches_finite_differences(x) -> None:
    numeric = central_jacobian(lambda v: compass_model(v)[0], x, wrapped=(0,))
    _assert_jacobian(compass_model(x)[1], numeric)


@settings(max_examples=60)
@given(states())
def test_gps_jacobian_matches_finite_differences(x) -> None:
    numeric = central_jacobian(lambda v: gps_model(v)[0], x)
    _assert_jacobian(gps_model(x)[1], numeric)


@settings(max_examples=100)
@given(states(), DT, st.booleans())
def test_odometry_jacobian_matches_finite_differences(x, dt_s: float, aligned: bool) -> None:
    numeric = central_jacobian(lambda v: odometry_model(v, dt_s, aligned)[0], x)
    _assert_jacobian(odometry_model(x, dt_s, aligned)[1], numeric)


def test_the_checks_can_fail() -> None:
    # A sign slip in one entry of F must be caught by the comparison above.
    x = np.array([lo + 0.3 * (hi - lo) for lo, hi in _RANGES])
    x[6] = 1.5  # moving, so the heading couples into x, y
    numeric = central_jacobian(lambda v: motion_model(v, 0.05), x, wrapped=(TH,))
    wrong = motion_jacobian(x, 0.05)
    wrong[0, TH] = -wrong[0, TH]
    with pytest.raises(AssertionError):
        _assert_jacobian(wrong, numeric)


def test_the_filter_predicts_with_these_models() -> None:
    # NavFilter's predict is motion_model and its F is motion_jacobian, so the checks
    # above are checks of the filter.
    config = nav_config_from({}).ekf
    f = NavFilter(config, PoseEstimate(0.0, 3.0, -2.0, math.pi - 0.01, np.diag([1.0, 1.0, 0.1])))
    f.predict_to(0.0)
    dt = 0.5 * config.max_predict_step_s
    phi = math.exp(-dt / config.gps.bias_tau_s)
    x0 = f.state
    np.testing.assert_array_equal(f._transition(dt)[0], motion_jacobian(x0, dt, phi))
    f.predict_to(dt)
    np.testing.assert_array_equal(f.state, motion_model(x0, dt, phi))


@pytest.mark.parametrize("probability", [0.6, 0.9, 0.99, 0.999, 0.99999, 1.0 - 1e-9])
@pytest.mark.parametrize("dof", [1, 2, 3, 8, 9, 40])
def test_gate_distance_is_the_chi_square_quantile(probability: float, dof: int) -> None:
    expected = math.sqrt(chi2.isf(1.0 - probability, dof))
    # 1 dof: NormalDist's inverse is good to ~3e-9 this far out in the tail
    rel = 1e-8 if dof == 1 and probability > 0.99999 else 1e-10
    assert gate_distance(probability, dof) == pytest.approx(expected, rel=rel)
