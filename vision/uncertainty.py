"""Propagating input noise through a function: first order, sigma points, Monte Carlo.

Generic and pure: every routine takes a *batch* function ``f(X) -> Y`` mapping input rows
(M, n) to output rows (M, m) (a row of NaN marks an input where f has no answer), the
nominal input x (n,) and its covariance (n, n) or 1-sigma vector (n,).

- `linear_covariance`: the thesis's first-order propagation (eq. 6.1) with the partial
  derivatives taken by finite differences about the measured values (eqs. 6.4-6.5), but
  central rather than forward, with a step scaled to each input's own sigma (the thesis's
  Appendix A divides the heading derivative by the GPS step; not copied), and the full
  covariance J Sigma J^T rather than only the diagonal sum of squares.
- `unscented`: sigma-point propagation (van der Merwe's scaled unscented transform).
- `monte_carlo`: sampling with a caller-supplied numpy Generator (seeded by the caller).
- `calibrated_covariance`: from Monte Carlo deviations, a Gaussian-equivalent covariance
  whose `probability` ellipsoid holds that fraction of the samples (for skewed,
  heavy-tailed outputs, where the sample covariance is dominated by a few outliers).
- `error_ellipse`: the 95 % horizontal ellipse of a 2x2 (east, north) covariance.
- `mahalanobis_sq`, `nees`, `contains`, `containment_fraction`: consistency checks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nav.frames import bearing_deg

BatchFunction = Callable[[NDArray[np.float64]], NDArray[np.float64]]

# Chi-square quantiles (scipy.stats.chi2.ppf(0.95, dof)); fixed so no scipy import here.
CHI2_95_2DOF = 5.991464547107979
CHI2_95_3DOF = 7.814727903251179
_CHI2_95 = {1: 3.841458820694124, 2: CHI2_95_2DOF, 3: CHI2_95_3DOF}


def chi2_quantile(probability: float, dof: int) -> float:
    """The `probability` quantile of a chi-square with `dof` degrees of freedom."""
    if probability == 0.95 and dof in _CHI2_95:
        return _CHI2_95[dof]
    from scipy.stats import chi2  # only for non-default probabilities

    return float(chi2.ppf(probability, dof))


def _as_cov(cov_or_sigma: ArrayLike, n: int) -> NDArray[np.float64]:
    c = np.asarray(cov_or_sigma, dtype=float)
    if c.shape == (n,):
        if np.any(c < 0.0):
            raise ValueError("sigmas must be >= 0")
        return np.diag(c * c)
    if c.shape != (n, n):
        raise ValueError(f"covariance must be ({n},) sigmas or ({n}, {n}) (got {c.shape})")
    return c


def _call(f: BatchFunction, rows: NDArray[np.float64]) -> NDArray[np.float64]:
    y = np.asarray(f(rows), dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if y.shape[0] != rows.shape[0]:
        raise ValueError(f"f returned {y.shape[0]} rows for {rows.shape[0]} inputs")
    return y


# --------------------------------------------------------------------------------------
# First order (eqs. 6.1-6.5)
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LinearPropagation:
    value: NDArray[np.float64]       # f(x), (m,)
    jacobian: NDArray[np.float64]    # (m, n)
    covariance: NDArray[np.float64]  # J Sigma J^T, (m, m)


def central_difference_jacobian(f: BatchFunction, x: ArrayLike,
                                steps: ArrayLike) -> tuple[NDArray, NDArray]:
    """(f(x), J) with J[:, i] = (f(x + h_i e_i) - f(x - h_i e_i)) / (2 h_i).

    Eq. 6.4 in its central form: the error is O(h^2) instead of O(h). Inputs with a zero
    step get a zero column (they carry no noise, so their derivative is not needed). All
    2n + 1 evaluations go to `f` in one batch. Raises ValueError if f fails at any of
    them (a NaN output).
    """
    x0 = np.asarray(x, dtype=float).reshape(-1)
    h = np.asarray(steps, dtype=float).reshape(-1)
    if h.shape != x0.shape:
        raise ValueError(f"steps must have shape {x0.shape} (got {h.shape})")
    active = np.flatnonzero(h > 0.0)
    rows = np.repeat(x0[None, :], 1 + 2 * len(active), axis=0)
    for k, i in enumerate(active):
        rows[1 + 2 * k, i] += h[i]
        rows[2 + 2 * k, i] -= h[i]
    y = _call(f, rows)
    if not np.all(np.isfinite(y)):
        raise ValueError("f has no finite value at some finite-difference step")
    jac = np.zeros((y.shape[1], len(x0)))
    for k, i in enumerate(active):
        jac[:, i] = (y[1 + 2 * k] - y[2 + 2 * k]) / (2.0 * h[i])
    return y[0], jac


def linear_covariance(f: BatchFunction, x: ArrayLike, cov_x: ArrayLike,
                      step_scale: float = 0.1) -> LinearPropagation:
    """First-order propagation: cov_y = J Sigma_x J^T (eq. 6.1 generalised to the full
    covariance; the thesis's eq. 6.5 is its diagonal for independent inputs).

    The finite-difference step of input i is `step_scale` times its own sigma, so an
    input in metres and one in degrees each get a step of the right size.
    """
    x0 = np.asarray(x, dtype=float).reshape(-1)
    cov = _as_cov(cov_x, len(x0))
    steps = step_scale * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    value, jac = central_difference_jacobian(f, x0, steps)
    return LinearPropagation(value=value, jacobian=jac, covariance=jac @ cov @ jac.T)


# --------------------------------------------------------------------------------------
# Sigma points
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SigmaPoints:
    points: NDArray[np.float64]         # (2n + 1, n)
    weights_mean: NDArray[np.float64]   # (2n + 1,)
    weights_cov: NDArray[np.float64]    # (2n + 1,)


def sigma_points(x: ArrayLike, cov_x: ArrayLike, alpha: float = 1.0, beta: float = 2.0,
                 kappa: float = 0.0) -> SigmaPoints:
    """Van der Merwe's scaled sigma points: x and x +- sqrt(n + lambda) L_i, with
    L L^T = Sigma and lambda = alpha^2 (n + kappa) - n. Zero-variance inputs are fine
    (their points coincide with x)."""
    x0 = np.asarray(x, dtype=float).reshape(-1)
    n = len(x0)
    cov = _as_cov(cov_x, n)
    lam = alpha * alpha * (n + kappa) - n
    # Symmetric square root (eigen-decomposition): works for singular covariances.
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    root = (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T * math.sqrt(n + lam)
    pts = np.vstack((x0, x0 + root.T, x0 - root.T))
    wm = np.full(2 * n + 1, 0.5 / (n + lam))
    wc = wm.copy()
    wm[0] = lam / (n + lam)
    wc[0] = wm[0] + 1.0 - alpha * alpha + beta
    return SigmaPoints(points=pts, weights_mean=wm, weights_cov=wc)


@dataclass(frozen=True)
class UnscentedPropagation:
    mean: NDArray[np.float64]        # (m,)
    covariance: NDArray[np.float64]  # (m, m)
    valid: bool                      # False if f failed at any sigma point (mean/cov NaN)


def unscented(f: BatchFunction, x: ArrayLike, cov_x: ArrayLike, alpha: float = 1.0,
              beta: float = 2.0, kappa: float = 0.0) -> UnscentedPropagation:
    """Mean and covariance of f(x) by the unscented transform (2n + 1 evaluations)."""
    sp = sigma_points(x, cov_x, alpha, beta, kappa)
    y = _call(f, sp.points)
    if not np.all(np.isfinite(y)):
        nan = np.full(y.shape[1], np.nan)
        return UnscentedPropagation(nan, np.outer(nan, nan), valid=False)
    mean = sp.weights_mean @ y
    d = y - mean
    cov = (d * sp.weights_cov[:, None]).T @ d
    return UnscentedPropagation(mean=mean, covariance=cov, valid=True)


# --------------------------------------------------------------------------------------
# Monte Carlo
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MonteCarloPropagation:
    mean: NDArray[np.float64]        # (m,) over valid samples
    covariance: NDArray[np.float64]  # (m, m) sample covariance over valid samples
    samples: NDArray[np.float64]     # (M, m) outputs; NaN rows where f failed
    inputs: NDArray[np.float64]      # (M, n) the perturbed inputs
    valid: NDArray[np.bool_]         # (M,)

    @property
    def valid_fraction(self) -> float:
        return float(np.mean(self.valid))


def monte_carlo(f: BatchFunction, x: ArrayLike, cov_x: ArrayLike, rng: np.random.Generator,
                n_samples: int = 2000) -> MonteCarloPropagation:
    """Draw inputs ~ N(x, Sigma) with `rng` and push them through f in one batch."""
    x0 = np.asarray(x, dtype=float).reshape(-1)
    cov = _as_cov(cov_x, len(x0))
    diag = np.diag(cov)
    if np.count_nonzero(cov - np.diag(diag)) == 0:
        inputs = x0 + rng.standard_normal((n_samples, len(x0))) * np.sqrt(diag)
    else:
        inputs = rng.multivariate_normal(x0, cov, size=n_samples, method="eigh")
    y = _call(f, inputs)
    valid = np.all(np.isfinite(y), axis=1)
    good = y[valid]
    if len(good) >= 2:
        mean = good.mean(axis=0)
        covariance = np.atleast_2d(np.cov(good.T))
    else:
        mean = np.full(y.shape[1], np.nan)
        covariance = np.outer(mean, mean)
    return MonteCarloPropagation(mean=mean, covariance=covariance, samples=y, inputs=inputs,
                                 valid=valid)


def calibrated_covariance(deviations: ArrayLike, probability: float = 0.95,
                          trim: float = 0.9) -> tuple[NDArray[np.float64], float]:
    """A covariance whose `probability` ellipsoid (about zero) holds that fraction of the
    deviation rows (M, m); NaN rows count as outside. Returns (covariance, scale).

    The shape is the covariance of the inner `trim` fraction of the samples (robust to the
    long tail a near-singular triangulation has); the scale then makes the chi-square
    ellipsoid hold exactly `probability` of all samples. Raises ValueError when more than
    1 - probability of the samples are invalid: no bounded region holds that many.
    """
    d = np.asarray(deviations, dtype=float)
    if d.ndim == 1:
        d = d[:, None]
    m = d.shape[1]
    valid = np.all(np.isfinite(d), axis=1)
    if np.mean(valid) <= probability:
        raise ValueError(f"only {np.mean(valid):.1%} of the samples are valid; no bounded "
                         f"region holds {probability:.0%} of them")
    good = d[valid]
    shape = np.atleast_2d(good.T @ good / len(good))
    # The second moment about zero, then about zero again on the inner samples.
    d2 = mahalanobis_sq(good, shape)
    inner = good[d2 <= np.quantile(d2, trim)]
    if len(inner) > m:
        shape = np.atleast_2d(inner.T @ inner / len(inner))
    all_d2 = np.full(len(d), np.inf)
    all_d2[valid] = mahalanobis_sq(good, shape)
    q = float(np.quantile(all_d2, probability))
    scale = q / chi2_quantile(probability, m)
    return shape * scale, scale


# --------------------------------------------------------------------------------------
# Ellipses and consistency
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ErrorEllipse:
    semi_major_m: float
    semi_minor_m: float
    orientation_deg: float   # of the major axis, clockwise from north, in [0, 180)


def error_ellipse(cov_en: ArrayLike, probability: float = 0.95) -> ErrorEllipse:
    """The `probability` error ellipse of a 2x2 (east, north) covariance in m^2.

    Semi-axes sqrt(chi2_2(p) * eigenvalue) (5.991 for 95 %); orientation of the major axis
    in degrees clockwise from north, in [0, 180).
    """
    c = np.asarray(cov_en, dtype=float)
    if c.shape != (2, 2) or not np.all(np.isfinite(c)):
        raise ValueError(f"error_ellipse needs a finite 2x2 covariance (got {c.shape})")
    w, v = np.linalg.eigh(0.5 * (c + c.T))
    w = np.clip(w, 0.0, None)
    k = chi2_quantile(probability, 2)
    major = v[:, 1]
    orientation = float(bearing_deg(major[0], major[1])) % 180.0
    if w[1] - w[0] <= 1e-12 * max(w[1], 1e-300):
        orientation = 0.0    # a circle: no preferred axis
    return ErrorEllipse(semi_major_m=math.sqrt(k * w[1]), semi_minor_m=math.sqrt(k * w[0]),
                        orientation_deg=orientation)


def mahalanobis_sq(deviations: ArrayLike, cov: ArrayLike) -> NDArray[np.float64]:
    """d^T C^-1 d for each row d of `deviations` (M, m) (or one (m,) vector)."""
    d = np.atleast_2d(np.asarray(deviations, dtype=float))
    c = np.atleast_2d(np.asarray(cov, dtype=float))
    sol = np.linalg.solve(c, d.T)
    return np.einsum("ij,ji->i", d, sol)


def nees(errors: ArrayLike, covariances: ArrayLike) -> NDArray[np.float64]:
    """Normalised estimation error squared of K trials: errors (K, m) with one shared
    covariance (m, m) or one per trial (K, m, m). Its mean is m for a consistent filter."""
    e = np.atleast_2d(np.asarray(errors, dtype=float))
    c = np.asarray(covariances, dtype=float)
    if c.ndim == 2:
        return mahalanobis_sq(e, c)
    sol = np.linalg.solve(c, e[..., None])[..., 0]
    return np.einsum("ki,ki->k", e, sol)


def contains(errors: ArrayLike, covariances: ArrayLike,
             probability: float = 0.95) -> NDArray[np.bool_]:
    """Whether each error lies inside its covariance's `probability` ellipsoid."""
    e = np.atleast_2d(np.asarray(errors, dtype=float))
    return nees(e, covariances) <= chi2_quantile(probability, e.shape[1])


def containment_fraction(errors: ArrayLike, covariances: ArrayLike,
                         probability: float = 0.95) -> float:
    """Fraction of trials whose truth lies inside the `probability` ellipsoid."""
    return float(np.mean(contains(errors, covariances, probability)))


def ellipse_contains(ellipse: ErrorEllipse, d_en_m: ArrayLike) -> NDArray[np.bool_]:
    """Whether horizontal deviations (east, north) (M, 2) lie inside `ellipse` (about 0)."""
    d = np.atleast_2d(np.asarray(d_en_m, dtype=float))
    theta = math.radians(ellipse.orientation_deg)
    major = np.array([math.sin(theta), math.cos(theta)])   # clockwise from north
    minor = np.array([math.cos(theta), -math.sin(theta)])
    a = max(ellipse.semi_major_m, 1e-300)
    b = max(ellipse.semi_minor_m, 1e-300)
    return (d @ major / a) ** 2 + (d @ minor / b) ** 2 <= 1.0
