"""vision/least_squares: the detector's Levenberg-Marquardt on problems with known answers."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.least_squares import levenberg_marquardt


def _decay(t: np.ndarray, y: np.ndarray):
    def evaluate(p: np.ndarray):
        m = p[0] * np.exp(-p[1] * t)
        jac = np.column_stack((np.exp(-p[1] * t), -p[0] * t * np.exp(-p[1] * t)))
        return m - y, jac, None
    return evaluate


@settings(max_examples=30, deadline=None)
@given(st.floats(0.5, 5.0), st.floats(0.1, 2.0), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))
def test_recovers_a_noiseless_exponential(amplitude: float, rate: float, da: float,
                                          dr: float) -> None:
    # from a start within 30 % (the detector's fits start from a first look)
    t = np.linspace(0.0, 4.0, 40)
    x0 = np.array([amplitude * (1.0 + da), rate * (1.0 + dr)])
    fit = levenberg_marquardt(_decay(t, amplitude * np.exp(-rate * t)), x0,
                              50, converged=lambda d: bool(np.max(np.abs(d)) < 1e-10),
                              lambda_min=1e-9)
    assert not fit.singular
    np.testing.assert_allclose(fit.x, [amplitude, rate], rtol=1e-6)
    assert fit.cost < 1e-12


def test_never_returns_a_point_worse_than_the_start() -> None:
    t = np.linspace(0.0, 4.0, 40)
    evaluate = _decay(t, 2.0 * np.exp(-0.5 * t))
    x0 = np.array([1.0, 1.0])
    cost0 = float(evaluate(x0)[0] @ evaluate(x0)[0])
    for iterations in range(4):
        fit = levenberg_marquardt(evaluate, x0, iterations, converged=lambda d: False,
                                  lambda_min=1e-9)
        assert fit.cost <= cost0
        np.testing.assert_array_equal(fit.residuals, evaluate(fit.x)[0])


def test_constraint_is_applied_before_evaluating() -> None:
    t = np.linspace(0.0, 4.0, 40)
    seen = []
    inner = _decay(t, 2.0 * np.exp(-0.5 * t))

    def evaluate(p: np.ndarray):
        seen.append(p.copy())
        return inner(p)

    def cap_rate(p: np.ndarray) -> np.ndarray:
        p[1] = min(p[1], 0.8)
        return p

    fit = levenberg_marquardt(evaluate, np.array([1.0, 0.8]), 20,
                              converged=lambda d: False, lambda_min=1e-9, constrain=cap_rate)
    assert all(p[1] <= 0.8 for p in seen[1:])
    assert fit.x[1] <= 0.8


def test_a_dead_problem_stays_where_it_started() -> None:
    # no parameter moves the residuals: every damped step is zero, none lowers the cost
    fit = levenberg_marquardt(lambda p: (np.ones(3), np.zeros((3, 2)), "kept"),
                              np.array([0.5, -2.0]), 5, converged=lambda d: False,
                              lambda_min=1e-9)
    np.testing.assert_array_equal(fit.x, [0.5, -2.0])
    assert fit.extra == "kept" and fit.cost == 3.0 and not fit.singular
