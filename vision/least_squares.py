"""Levenberg-Marquardt for the detector's small nonlinear fits (the crossing lines, the
disc's rim): a few steps of a damped Gauss-Newton solve with Marquardt's diagonal scaling,
the caller's model giving residuals and Jacobian from one evaluation."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

LAMBDA_START = 1e-3  # first damping
LAMBDA_DOWN = 3.0    # damping divided by this after a step that lowers the cost ...
LAMBDA_UP = 10.0     # ... and multiplied by this after one that does not
TRIES_PER_STEP = 4   # damped steps tried (damping raised each time) before giving up a step
DIAGONAL_FLOOR = 1e-12  # added to diag(J^T J) so that a dead parameter is still damped

# evaluate(x) -> (residuals r (N,), Jacobian dr/dx (N, P), anything the caller keeps)
Evaluate = Callable[[NDArray], tuple[NDArray, NDArray, Any]]


@dataclass(frozen=True)
class LMResult:
    x: NDArray           # the parameters at the lowest cost found
    residuals: NDArray   # r(x)
    jacobian: NDArray    # dr/dx at x
    extra: Any           # what evaluate returned beside them at x
    cost: float          # r . r
    singular: bool       # a damped normal matrix could not be solved (the fit stopped there)


def levenberg_marquardt(evaluate: Evaluate, x0: NDArray, iterations: int, *,
                        converged: Callable[[NDArray], bool], lambda_min: float,
                        constrain: Callable[[NDArray], NDArray] | None = None) -> LMResult:
    """Minimise r(x) . r(x) from x0 in at most `iterations` steps. A step solves
    (J^T J + lambda (diag(J^T J) + floor)) delta = -J^T r; it is taken if it lowers the cost
    (lambda / 3, not below lambda_min), else lambda x 10 and again, up to TRIES_PER_STEP
    times. Stops when no try lowers the cost, when `converged(delta)` holds for the step
    taken, or at a singular system. `constrain` maps a trial point into the feasible set
    (e.g. a clamped parameter) before it is evaluated."""
    x = x0
    r, jac, extra = evaluate(x)
    cost = float(r @ r)
    lam = LAMBDA_START
    for _ in range(iterations):
        jtj = jac.T @ jac
        grad = jac.T @ r
        delta = None
        for _ in range(TRIES_PER_STEP):
            try:
                step = -np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + DIAGONAL_FLOOR), grad)
            except np.linalg.LinAlgError:
                return LMResult(x, r, jac, extra, cost, singular=True)
            trial = x + step
            if constrain is not None:
                trial = constrain(trial)
            rn, jn, en = evaluate(trial)
            cn = float(rn @ rn)
            if cn < cost:
                x, r, jac, extra, cost = trial, rn, jn, en, cn
                lam = max(lam / LAMBDA_DOWN, lambda_min)
                delta = step
                break
            lam *= LAMBDA_UP
        if delta is None or converged(delta):
            break
    return LMResult(x, r, jac, extra, cost, singular=False)
