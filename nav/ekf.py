"""The navigation EKF: the thesis's 8 states (eqs. 3.17-3.24) grown to 13
(DIM_X), with GPS as a proper Kalman position update (or, selectably, the thesis's
fixed-weight blend, eqs. 3.25-3.27).

State (eq. 3.19 plus five, SI units, angles in radians, local ENU grid frame):

    [x, y, theta, theta', theta'', du, du', du'', b_e, b_n, dtheta, k_u, k_theta]

x, y: position (m, x East, y North of the run's LocalEnuFrame); theta: yaw (radians
counter-clockwise from grid East, nav.frames); theta', theta'': its rate and acceleration;
du: path length travelled since the last encoder update (m; what the encoders measure,
eq. 3.20), du', du'': path speed and acceleration. b_e, b_n are added to the thesis's
eight: the GPS receiver's slowly wandering error (first-order Gauss-Markov carrying
`gps.bias_variance_fraction` of each fix's variance, correlation time `gps.bias_tau_s`);
averaging such an error as if it were white makes the covariance dishonest. dtheta is
the heading change since the last encoder update, the twin of du: with it the encoders'
heading change is measured exactly, whatever the encoder rate (a turn-rate measurement
leaves the heading to random-walk with the process noise between steps). k_u, k_theta:
the encoders read (1 + k) times the true travel and heading change (mean slip on grass,
tyre wear, an effective track width that differs from the nominal one); random walks
learnt against GPS and compass. Systematic slip is what made the thesis give up its EKF
(sec. 3.7); modelled, it is estimated instead of silently biasing dead reckoning. With
`sigma_odometry_scale` 0 and the bias fraction 0 the filter is the thesis's 8 states
plus the dtheta bookkeeping twin.

Motion model: constant acceleration in heading and in path length driven by white jerk,
a small lateral (side-slip) diffusion, position moving along the chord at the mid-step
heading; predict_to sub-steps any gap (variable dt from the timestamps).

Measurements, and where each conversion happens:
- compass -> yaw, residual wrapped. The reading is magnetic until `declination_deg` (east
  positive) is added, then becomes a grid heading by subtracting the UTM grid convergence
  given to the filter (nav.geodesy.compass_to_grid_heading_deg, in compass_yaw_rad; the
  caller takes the convergence from LocalEnuFrame.convergence_deg).
- encoders (an OdometryStep) -> du and dtheta directly when the step starts where the
  last one ended, else the mean speed and turn rate (du', theta' at mid-step). The
  noise model is evaluated at the expected travel under the prior (not at the noisy
  measured one, which would weigh long-looking steps less and bias the speed low). Not
  gated (it drives the motion; stops and starts would look like outliers), but its
  Mahalanobis distance is still reported. Its turn and its path are tested on their own,
  though, with the noise model at the travel the wheels measured (not at the step's own
  covariance, which a short reading makes small): see the resets below.
- GPS (local x, y: LocalEnuFrame.to_local in update_gps_fix) -> x + b_e, y + b_n with the
  fix's own 1-sigma (gps_sigma_m: GST, else HDOP x UERE by fix quality, else default).

Every gated update computes the innovation y and S = H P H^T + R first, compares the
Mahalanobis distance sqrt(y^T S^-1 y) with the chi-square quantile (`gate_distance` has
the quantile in closed form for 1 and 2 dof), and only then updates: K = P H^T S^-1 and
the Joseph-form covariance (I - K H) P (I - K H)^T + K R K^T, as filterpy's
ExtendedKalmanFilter did before it was replaced by this direct numpy (the same equations
in the same order, without its per-call overhead: the filter runs at 50 Hz live and as
fast as possible in replay). Every call returns a GateDecision; nothing is logged here.
A run of GPS rejections cannot lock the filter out: after `gps_reset_after_s` of nothing
but rejections, or two consecutive fixes farther than `gps_reset_radius_m` from the
estimate, the position is reset to the fix with an inflated covariance (likewise the
heading after `compass_reset_after_s` of rejected compass readings, and its rates with it,
from the encoders). A run of rejections ends only after `reset_clear_accepts` accepts in a
row: a wrong state with a small variance is still accepted now and then by chance. A turn
rate far outside its covariance cannot lock the filter out either: when the encoders'
turns over the last `rate_reset_window_steps` steps are beyond `rate_reset_probability`
(their squared distances' chi-square sum, or the signed sums of their last 1, 2, 4, ..
steps: _EncoderResetWindow), the heading and its rates are re-seeded from the encoders (the
heading before the window plus their turns; the rate of the last step). Likewise the path
speed: beyond the quantile over `path_reset_window_steps` steps, the path speed is re-seeded
from the encoders' last step and the position replayed from the window's start along their
paths (_reset_path_from_encoders). Samples that are not
finite, duplicated, or older than the filter by more than `max_sample_lag_s` are rejected
and counted; slightly late ones are applied at the filter's time and counted as late. GPS
dropouts are coasted on odometry and compass, the covariance growing with the odometry
noise model and the process noise.

Stochastic cloning (Roumeliotis & Burdick 2002), for the joint covariance of the poses of
several views: `clone_pose()` freezes a copy of the pose (x, y, theta) with its covariance
and starts carrying the cross-covariance C = E[e_live e_clone^T] (DIM_X x 3) beside P. The
clone is held constant (its mean and own covariance never change), so the augmented state
[x_live, x_clone] evolves with F_aug = blockdiag(F, I) and every update has H_aug = [H, 0]:
predicting, C <- F C; updating with any gain K (Kalman or the thesis's fixed blend),
C <- (I - K H) C (the clone's error is independent of the new measurement's noise); a
reset or the du/dtheta restart re-defines states as independent of the past, so their rows
of C are zeroed, exactly as their rows of P. When a second clone is taken, its
cross-covariance with each earlier clone is the pose rows of that clone's C at that
instant: `clone_covariance(ids)` assembles the joint (3n x 3n) covariance of the clones
from those blocks, exact under the filter's model. Nothing of the live filter changes (x
and P are bit for bit those of a filter without clones). The GPS bias states need no clone
of their own: the shared bias is carried through C's b_e, b_n rows (the live bias's
correlation with each clone's position error) into later clones' positions.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
from numpy.typing import NDArray
from scipy.special import gammainccinv

from config.errors import InputError
from nav.frames import heading_deg_to_yaw_rad, wrap_angle_rad
from nav.geodesy import compass_to_grid_heading_deg
from nav.nav_config import EkfConfig, GpsNoiseConfig
from nav.odometry import OdometryStep
from nav.samples import CompassReading, GpsFix, PoseEstimate

X, Y, TH, THD, THDD, DU, DUD, DUDD, BE, BN, DTH, KS, KT = range(13)
DIM_X = 13
_POSE = [X, Y, TH]
# Quantisation floor of an encoder step's (d_center, d_theta) covariance (+-1 count).
_ODOMETRY_FLOOR = np.diag([1e-10, 1e-10])
_ODOMETRY_FLOOR.setflags(write=False)
_FLOOR_PATH = float(_ODOMETRY_FLOOR[0, 0])
_FLOOR_TURN = float(_ODOMETRY_FLOOR[1, 1])
# A sample is "the same one again" if its time matches the previous one of its sensor.
_DUPLICATE_TOL_S = 1e-9
_ALIGN_TOL_S = 1e-3
_MAX_SUBSTEPS = 200
# Encoder steps of at most this many counts on both wheels: the robot stands still.
_STANDSTILL_COUNTS = 1.0
# Steps over which the reset tests average the wheels' travel (_encoder_noise):
# 0.16 s at 50 Hz, the turn window's, about a motor time constant (GateConfig). The tests
# also take the mean over as many steps before the reset window (the lagged mean).
_TEST_TRAVEL_STEPS = 8


@dataclass(frozen=True)
class GateDecision:
    """The outcome of one measurement: accepted or not, why, and its distance.

    `mahalanobis` is the Mahalanobis distance sqrt(y^T S^-1 y) of the innovation (NaN when
    the sample was refused before the gate); `threshold` the gate's distance limit.
    reason: "accepted", "late" (accepted, applied at the filter time), "not_gated",
    "init", "reset", "gate", "non_finite", "duplicate", "out_of_order", "no_fix", "stale".
    """

    accepted: bool
    mahalanobis: float
    reason: str
    sensor: str = ""
    t_s: float = math.nan
    threshold: float = math.inf


@dataclass(frozen=True)
class PoseClone:
    """A frozen copy of the filter's pose (x, y, yaw with its 3x3 covariance) taken by
    NavFilter.clone_pose; `clone_id` names it in NavFilter.clone_covariance."""

    clone_id: int
    pose: PoseEstimate


def gps_sigma_m(fix: GpsFix, noise: GpsNoiseConfig) -> tuple[float, float] | None:
    """1-sigma (east, north) of a fix: GST sigma, else HDOP x UERE(quality), else default.

    None when the fix quality says there is no fix (quality 0).
    """
    if fix.quality == 0:
        return None
    floor = noise.min_sigma_m
    if fix.sigma_e_m is not None and fix.sigma_n_m is not None \
            and math.isfinite(fix.sigma_e_m) and math.isfinite(fix.sigma_n_m) \
            and fix.sigma_e_m > 0 and fix.sigma_n_m > 0:
        return max(fix.sigma_e_m, floor), max(fix.sigma_n_m, floor)
    uere = noise.uere_by_quality_m.get(int(fix.quality))
    if fix.hdop is not None and math.isfinite(fix.hdop) and fix.hdop > 0 and uere is not None:
        # HDOP scales a horizontal 1-sigma of UERE * HDOP; split equally over the axes.
        sigma = max(uere * fix.hdop / math.sqrt(2.0), floor)
        return sigma, sigma
    return noise.sigma_default_m, noise.sigma_default_m


def gate_distance(probability: float, dof: int) -> float:
    """The Mahalanobis distance within which a chi-square(dof) variable lies with
    `probability`: sqrt of the quantile, in closed form for the filter's 1 and 2 dof.

    1 dof: the quantile of |N(0, 1)|; 2 dof: the chi-square(2) CDF is 1 - exp(-q / 2);
    more (the encoders' turn window): scipy's inverse incomplete gamma.
    """
    if not 0.0 < probability < 1.0:
        raise InputError(f"gate probability must be in (0, 1) (got {probability})")
    if dof == 1:
        return NormalDist().inv_cdf(0.5 + 0.5 * probability)
    if dof == 2:
        return math.sqrt(-2.0 * math.log1p(-probability))
    if not (isinstance(dof, int) and dof >= 1):
        raise ValueError(f"gate_distance needs an integer dof >= 1 (got {dof})")
    # (scipy's inverse of the regularized upper incomplete gamma: Q(dof / 2, q / 2) = tail)
    return math.sqrt(2.0 * float(gammainccinv(0.5 * dof, 1.0 - probability)))


@dataclass(frozen=True, slots=True)
class _WindowStep:
    """One encoder step of the reset window (update_odometry): what a reset replays."""
    heading_rad: float  # theta - dtheta: the heading at the step's start
    var_heading: float
    turn_rad: float  # the encoders' turn and path, with a reset's noise (_encoder_noise)
    var_turn: float
    path_m: float
    var_path: float
    # The position at the step's start (the last encoder step's end): x, y and the
    # variances and covariances of (x, y, theta) there: xx, xy, yy, x-theta, y-theta.
    start: tuple[float, float, float, float, float, float, float]
    aligned: bool
    dt_s: float
    # The step's signed normalised innovations in the turn's and the path's tests: the
    # innovation over its standard deviation at the noise of the measured travel
    # (update_odometry), N(0, 1) and white for a consistent filter.
    turn_z: float
    path_z: float


def _reset_tests(n_steps: int, probability: float) -> tuple[float, tuple[int, ...], float]:
    """A channel's tests over its last `n_steps` steps, sharing the tail 1 - `probability`
    equally (Bonferroni): the chi-square sum of the n squared distances (n > 1; for one
    step it is the one-step signed test) and the signed sums of the last m steps for m =
    1, 2, 4, .. and n. Returns (the chi-square limit on the sum, the spans m, the limit on
    |sum z| / sqrt(m)); n = 0: no test (infinite limits)."""
    if n_steps == 0:
        return math.inf, (), math.inf
    spans = tuple(sorted({1 << k for k in range(n_steps.bit_length()) if 1 << k <= n_steps}
                         | {n_steps}))
    n_tests = len(spans) + (1 if n_steps > 1 else 0)
    accept = 1.0 - (1.0 - probability) / n_tests
    limit_d2 = gate_distance(accept, n_steps) ** 2 if n_steps > 1 else math.inf
    return limit_d2, spans, gate_distance(accept, 1)


class _EncoderResetWindow:
    """The last encoder steps and, per channel (turn, path), the tests of its last `n`
    steps' normalised innovations z (each at the noise of the travel the wheels measured):
    N(0, 1) and white for a consistent filter. Two forms (_reset_tests): the sum of the n
    squared distances against its chi-square quantile, which any excess passes, and the
    signed sums of the last 1, 2, 4, .., n steps against the normal quantile, the matched
    test of a bias: a wrong rate or speed makes every step's innovation of one sign, and
    its signed sum over m steps grows as m while the noise grows as sqrt(m), where the
    squared distances also sum m steps of noise (over the turn's 8 steps at 1e-9 the
    signed sum fires at a bias of 2.25 sigma a step, the chi-square sum at 2.59; over the
    path's 2 steps, 4.44 sigma a step where one step needs 6.11). The tests share the
    reset probability's tail (GateConfig.rate_reset_*, path_reset_window_steps). n = 0: no
    reset on that channel (infinite limits)."""

    def __init__(self, turn_steps: int, path_steps: int, probability: float) -> None:
        self.steps: deque[_WindowStep] = deque(maxlen=max(turn_steps, path_steps))
        self.n_steps = (turn_steps, path_steps)
        self._tests = tuple(_reset_tests(n, probability) for n in self.n_steps)
        # Each channel's z over its window (the steps' turn_z, path_z), newest last.
        self._z: tuple[deque[float], deque[float]] = (deque(maxlen=turn_steps),
                                                      deque(maxlen=path_steps))

    def push(self, step: _WindowStep) -> tuple[tuple[float, float], tuple[float, float]]:
        """Add a step; per channel (turn, path), the (distance, limit) of its test nearest
        its limit (farthest beyond it): sqrt of the squared distances' sum, or |sum z| /
        sqrt(m), both in sigmas."""
        self.steps.append(step)
        self._z[0].append(step.turn_z)
        self._z[1].append(step.path_z)
        return self._test(0), self._test(1)

    def _test(self, channel: int) -> tuple[float, float]:
        """A channel's (distance, limit) (push), its z summed from the newest step back."""
        limit_d2, spans, limit_z = self._tests[channel]
        if not spans:
            return 0.0, math.inf
        sum_z = sum_d2 = distance = 0.0
        count = 0
        for z in reversed(self._z[channel]):
            count += 1
            sum_z += z
            sum_d2 += z * z
            if count in spans:
                distance = max(distance, abs(sum_z) / math.sqrt(count))
        if sum_d2 > limit_d2 * (distance / limit_z) ** 2:
            return math.sqrt(sum_d2), math.sqrt(limit_d2)
        return distance, limit_z

    def last(self, channel: int) -> list[_WindowStep]:
        """The steps of a channel's window (0 turn, 1 path), oldest first."""
        n = self.n_steps[channel]
        return list(self.steps)[-n:] if n > 0 else []

    def clear(self) -> None:
        self.steps.clear()
        for z in self._z:
            z.clear()


def _as_true(reading: float, var_reading: float, gain: float, var_k: float
             ) -> tuple[float, float]:
    """An encoder reading of (1 + k) times the true travel, as the true travel: the reading
    over the gain, with the variance of the reading's noise and of the scale k."""
    true = reading / gain
    return true, (var_reading + true * true * var_k) / (gain * gain)


def _ca_block(q: float, dt: float) -> tuple[tuple[float, float, float], ...]:
    """Discrete process noise of a constant-acceleration chain driven by white jerk."""
    dt2 = dt * dt
    dt3 = dt2 * dt
    return ((q * (dt3 * dt2 / 20.0), q * (dt2 * dt2 / 8.0), q * (dt3 / 6.0)),
            (q * (dt2 * dt2 / 8.0), q * (dt3 / 3.0), q * (dt2 / 2.0)),
            (q * (dt3 / 6.0), q * (dt2 / 2.0), q * dt))


def fixed_gain_update(x: NDArray[np.float64], p: NDArray[np.float64], residual: NDArray,
                      h: NDArray[np.float64], gain: NDArray[np.float64],
                      r: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """x + K y with a fixed gain K and the Joseph covariance, valid for any gain.

    This is the thesis's blend (eqs. 3.25-3.27): est = psi * meas + (1 - psi) * filt is a
    Kalman-form update whose gain is psi on the blended states and zero elsewhere.
    """
    x_new = x + gain @ residual
    i_kh = np.eye(x.shape[0]) - gain @ h
    p_new = i_kh @ p @ i_kh.T + gain @ r @ gain.T
    return x_new, 0.5 * (p_new + p_new.T)


def _expected_abs(mean: float, var: float) -> float:
    """E|d| for d ~ N(mean, var) (the folded normal mean)."""
    if var <= 0.0:
        return abs(mean)
    sigma = math.sqrt(var)
    u = mean / sigma
    return (sigma * math.sqrt(2.0 / math.pi) * math.exp(-0.5 * u * u)
            + mean * math.erf(u / math.sqrt(2.0)))


_REAL = (int, float)


def _all_finite(values: tuple) -> bool:
    """Every value a finite int or float (numpy's float64 is a float)."""
    for v in values:
        if not (isinstance(v, _REAL) and math.isfinite(v)):
            return False
    return True


def _wrapped_residual_first(z: NDArray, hx: NDArray) -> NDArray:
    y = np.subtract(z, hx)
    y[0] = wrap_angle_rad(float(y[0]))
    return y


def motion_model(x: NDArray[np.float64], dt_s: float,
                 bias_phi: float = 1.0) -> NDArray[np.float64]:
    """The state after dt_s under the motion model (module docstring), yaw wrapped.

    Constant acceleration in heading and path length; position moves along the chord at
    the mid-step heading; the GPS bias decays by `bias_phi` = exp(-dt / tau).
    """
    return np.array(_motion(x.tolist(), dt_s, bias_phi)[0])


def _motion(v: list[float], dt_s: float, bias_phi: float
            ) -> tuple[list[float], tuple[float, ...], float, float]:
    """motion_model on the state as Python floats (numpy scalar indexing costs more than
    the arithmetic; the values are the same IEEE doubles either way), with what its
    Jacobian and the process noise reuse: (new state, F's entries at _F_AT, cos and sin
    of the mid-step heading). One predict sub-step evaluates them once for all three."""
    dt = dt_s
    s = v[DUD] * dt + 0.5 * v[DUDD] * dt * dt
    mid = v[TH] + 0.5 * v[THD] * dt
    c, sn = math.cos(mid), math.sin(mid)
    half_dt2 = 0.5 * dt * dt
    f_values = (-s * sn, s * c, -0.5 * dt * s * sn, 0.5 * dt * s * c,
                c * dt, sn * dt, dt, c * half_dt2, sn * half_dt2, half_dt2,
                dt, half_dt2, dt, dt, half_dt2, dt, bias_phi, bias_phi)
    out = list(v)
    turn = v[THD] * dt + 0.5 * v[THDD] * dt * dt
    out[X] += s * c
    out[Y] += s * sn
    out[TH] = wrap_angle_rad(v[TH] + turn)
    out[THD] += v[THDD] * dt
    out[DU] += s
    out[DTH] += turn
    out[DUD] += v[DUDD] * dt
    out[BE] *= bias_phi
    out[BN] *= bias_phi
    return out, f_values, c, sn


def _flat(pairs: list[tuple[int, int]]) -> NDArray[np.intp]:
    """Flat (row-major) indices of (row, column) pairs in a DIM_X x DIM_X matrix."""
    return np.array([i * DIM_X + j for i, j in pairs], dtype=np.intp)


_EYE = np.eye(DIM_X)
_EYE.setflags(write=False)
# The entries of F that differ from the identity, in the order motion_jacobian fills them.
_F_AT = _flat([(X, TH), (Y, TH), (X, THD), (Y, THD), (X, DUD), (Y, DUD), (DU, DUD),
               (X, DUDD), (Y, DUDD), (DU, DUDD), (TH, THD), (TH, THDD), (THD, THDD),
               (DTH, THD), (DTH, THDD), (DUD, DUDD), (BE, BE), (BN, BN)])


_HEAD = (TH, DTH, THD, THDD)
_PATH = (X, Y, DU, DUD, DUDD)
# The entries of the process noise Q that can be nonzero, in the order
# NavFilter._transition_parts lists their values.
_Q_AT = _flat([(a, b) for a in _HEAD for b in _HEAD] + [(a, b) for a in _PATH for b in _PATH]
              + [(KS, KS), (KT, KT), (BE, BE), (BN, BN)])


def motion_jacobian(x: NDArray[np.float64], dt_s: float,
                    bias_phi: float = 1.0) -> NDArray[np.float64]:
    """F = d motion_model / dx at x (hand-derived; tests check it by finite differences)."""
    f = _EYE.copy()
    f.flat[_F_AT] = _motion(x.tolist(), dt_s, bias_phi)[1]
    return f


def compass_model(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """What a compass measures (grid yaw, rad) and its Jacobian H (1 x DIM_X)."""
    h = np.zeros((1, DIM_X))
    h[0, TH] = 1.0
    return np.array([x[TH]]), h


def gps_model(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """What a GPS fix measures (local x + b_e, y + b_n, m) and its Jacobian H (2 x DIM_X)."""
    h = np.zeros((2, DIM_X))
    h[0, X] = h[1, Y] = 1.0
    h[0, BE] = h[1, BN] = 1.0
    return np.array([x[X] + x[BE], x[Y] + x[BN]]), h


def odometry_model(x: NDArray[np.float64], dt_s: float,
                   aligned: bool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """What an encoder step measures and its Jacobian H (2 x DIM_X).

    The encoders read (1 + k) times the true travel and turn. Aligned (the step starts
    where du and dtheta started counting): (1 + k_u) du and (1 + k_theta) dtheta (eq.
    3.20); else the mean path speed and turn rate over the step, (1 + k) times the
    mid-step du' and theta'.
    """
    v = x.tolist()
    gain_u, gain_t = 1.0 + v[KS], 1.0 + v[KT]
    h = np.zeros(2 * DIM_X)
    if aligned:
        true_u, true_t = v[DU], v[DTH]
        h[_H_ODO_ALIGNED] = (gain_u, true_u, gain_t, true_t)
    else:
        true_u = v[DUD] - 0.5 * dt_s * v[DUDD]
        true_t = v[THD] - 0.5 * dt_s * v[THDD]
        h[_H_ODO_RATES] = (gain_u, -0.5 * dt_s * gain_u, true_u,
                           gain_t, -0.5 * dt_s * gain_t, true_t)
    return np.array([gain_u * true_u, gain_t * true_t]), h.reshape(2, DIM_X)


# Where odometry_model's H (2 x DIM_X, flat) has its entries, in the order it lists them.
_H_ODO_ALIGNED = np.array([DU, KS, DIM_X + DTH, DIM_X + KT])
_H_ODO_RATES = np.array([DUD, DUDD, KS, DIM_X + THD, DIM_X + THDD, DIM_X + KT])


class NavFilter:
    """The thesis's 8-state EKF [x, y, theta, theta', theta'', du, du', du''] plus the GPS
    bias [b_e, b_n], the encoder heading change dtheta and the encoder scale errors
    [k_u, k_theta] (module docstring)."""

    def __init__(self, config: EkfConfig, initial: PoseEstimate | None = None,
                 convergence_deg: float = 0.0) -> None:
        """`initial`: a known start pose (its covariance, or the configured initial sigmas
        when it is all zero); None = position from the first GPS fix, heading unknown.
        `convergence_deg`: UTM grid convergence of the run's frame, for the compass."""
        if initial is not None and not all(
                math.isfinite(v) for v in (initial.t_s, initial.x_m, initial.y_m,
                                           initial.yaw_rad)):
            raise InputError(f"initial pose: t_s, x_m, y_m, yaw_rad must be finite "
                             f"(got {initial.t_s}, {initial.x_m}, {initial.y_m}, "
                             f"{initial.yaw_rad})")
        if not math.isfinite(convergence_deg):
            raise InputError(f"convergence_deg: must be finite (got {convergence_deg})")
        self.config = config
        self.convergence_deg = float(convergence_deg)
        x = np.zeros(DIM_X)
        p = np.zeros((DIM_X, DIM_X))
        sigma_turn = math.radians(config.initial_sigma_turn_rate_deg_s)
        p[THD, THD] = sigma_turn ** 2
        p[THDD, THDD] = math.radians(config.initial_sigma_turn_accel_deg_s2) ** 2
        p[DUD, DUD] = config.initial_sigma_speed_m_s ** 2
        p[DUDD, DUDD] = config.initial_sigma_accel_m_s2 ** 2
        if initial is None:
            self._t: float | None = None
            p[X, X] = p[Y, Y] = config.initial_sigma_position_m ** 2
            p[TH, TH] = math.radians(config.initial_sigma_heading_deg) ** 2
            self._have_position = False
        else:
            self._t = float(initial.t_s)
            x[X], x[Y] = initial.x_m, initial.y_m
            x[TH] = wrap_angle_rad(initial.yaw_rad)
            cov = np.asarray(initial.covariance, dtype=float)
            if cov.shape != (3, 3) or not np.all(np.isfinite(cov)) or np.all(cov == 0):
                cov = np.diag([config.initial_sigma_position_m ** 2] * 2
                              + [math.radians(config.initial_sigma_heading_deg) ** 2])
            p[np.ix_(_POSE, _POSE)] = cov
            self._have_position = True
        gps = config.gps
        self._bias_fraction = gps.bias_variance_fraction
        self._bias_tau_s = gps.bias_tau_s
        # Stationary bias variance per axis, from the latest fix's sigma (default at first).
        self._var_bias = [self._bias_fraction * gps.sigma_default_m ** 2] * 2
        p[BE, BE], p[BN, BN] = self._var_bias
        p[KS, KS] = p[KT, KT] = config.sigma_odometry_scale ** 2
        self._q_scale = (config.sigma_odometry_scale_drift_per_sqrt_s ** 2
                         if config.sigma_odometry_scale > 0 else 0.0)
        self._x = x
        self._p = p
        self._du_origin_t = self._t
        self._q_heading = config.process.sigma_heading_jerk_rad_s3 ** 2
        self._q_path = config.process.sigma_path_jerk_m_s3 ** 2
        self._q_lateral = config.process.sigma_lateral_m_per_sqrt_s ** 2
        self._var_compass = math.radians(config.sigma_compass_deg) ** 2
        prob = config.gate.probability
        self._gate_d = {m: gate_distance(prob, m) for m in (1, 2)}
        # The encoders' reset window (update_odometry): their turns and paths over the
        # last rate_reset_window_steps steps, tested as _EncoderResetWindow says.
        self._window = _EncoderResetWindow(config.gate.rate_reset_window_steps,
                                           config.gate.path_reset_window_steps,
                                           config.gate.rate_reset_probability)
        self._gate_enabled = config.gate.enabled
        # The wheels' measured |speeds| (left, right, turn) of the last steps, for the
        # reset tests' noise (_encoder_noise): the reset window's steps and the
        # _TEST_TRAVEL_STEPS before them; measurements, so a reset leaves them.
        self._lag_steps = max(max(self._window.n_steps), _TEST_TRAVEL_STEPS)
        self._wheel_speeds: deque[tuple[float, ...]] = deque(
            maxlen=self._lag_steps + _TEST_TRAVEL_STEPS)
        # The position at the last encoder step's end (_WindowStep.start): where a path
        # reset replays the encoders' travel from.
        self._step_start = self._position_now()
        self._last_t: dict[str, float] = {}
        self._counts: dict[str, Counter[str]] = {
            s: Counter() for s in ("predict", "compass", "odometry", "gps")}
        self._reject_since: dict[str, float | None] = {"gps": None, "compass": None}
        # Accepts in a row since the last rejection, per gated sensor: a run of rejections
        # ends only after gate.reset_clear_accepts of them (GateConfig).
        self._accepts_in_row: dict[str, int] = {"gps": 0, "compass": 0}
        # The encoders' latest turn rate (mid-step t_s, rad/s, variance), for a compass
        # reset's re-seeding of the rates.
        self._encoder_rate: tuple[float, float, float] | None = None
        self._gps_far_count = 0
        self._last_compass_yaw: tuple[float, float] | None = None  # (t_s, yaw) for the blend
        self.last_decision: GateDecision | None = None
        # Stochastic cloning (module docstring): the clones, the cross-covariance of the
        # live state with each live clone (DIM_X x 3 per clone, stacked in clone order; None
        # without clones, so the filter pays nothing), and each pair's 3x3 cross block.
        self._clones: dict[int, PoseClone] = {}
        self._clone_cols: list[int] = []
        self._cross: NDArray[np.float64] | None = None
        self._clone_pairs: dict[tuple[int, int], NDArray[np.float64]] = {}
        self._next_clone = 0

    # ----------------------------------------------------------------------- queries
    @property
    def t_s(self) -> float | None:
        """The filter's time (None before the first sample)."""
        return self._t

    @property
    def state(self) -> NDArray[np.float64]:
        return self._x.copy()

    @property
    def covariance(self) -> NDArray[np.float64]:
        return self._p.copy()

    def pose(self) -> PoseEstimate:
        """Position and yaw (grid frame) with their 3x3 covariance, at the filter's time."""
        x = self._x
        cov = self._p[:TH + 1, :TH + 1].copy()  # _POSE = [X, Y, TH], contiguous
        return PoseEstimate(t_s=self._t if self._t is not None else 0.0, x_m=x.item(X),
                            y_m=x.item(Y), yaw_rad=x.item(TH), covariance=cov)

    # ----------------------------------------------------------------------- cloning
    def clone_pose(self) -> PoseClone:
        """Clone the pose at the filter's time (module docstring: stochastic cloning)."""
        pose = self.pose()
        cid = self._next_clone
        self._next_clone += 1
        cols = self._p[:, :TH + 1]  # E[e_live e_pose^T] now: the pose columns of P
        if self._cross is not None:
            for k, other in enumerate(self._clone_cols):
                # cov(e_other, e_new) = cov(e_other, e_live pose) = C_other[pose rows]^T
                self._clone_pairs[(other, cid)] = self._cross[:TH + 1, 3 * k:3 * k + 3].T.copy()
            self._cross = np.hstack((self._cross, cols))
        else:
            self._cross = cols.copy()
        self._clone_cols.append(cid)
        clone = PoseClone(cid, pose)
        self._clones[cid] = clone
        return clone

    def drop_clone(self, clone_id: int) -> None:
        """Stop carrying a clone (its pairs with other clones go too)."""
        if clone_id not in self._clones:
            return
        del self._clones[clone_id]
        k = self._clone_cols.index(clone_id)
        del self._clone_cols[k]
        assert self._cross is not None
        self._cross = (np.delete(self._cross, np.s_[3 * k:3 * k + 3], axis=1)
                       if self._clone_cols else None)
        self._clone_pairs = {key: v for key, v in self._clone_pairs.items()
                             if clone_id not in key}

    @property
    def clones(self) -> tuple[PoseClone, ...]:
        """The clones carried, oldest first."""
        return tuple(self._clones[c] for c in self._clone_cols)

    def clone_covariance(self, clone_ids: list[int] | tuple[int, ...]) -> NDArray[np.float64]:
        """The joint covariance (3n x 3n, over each clone's x, y, yaw in order) of the
        clones `clone_ids`, cross terms included; KeyError for one not carried."""
        n = len(clone_ids)
        out = np.zeros((3 * n, 3 * n))
        for a, ca in enumerate(clone_ids):
            for b, cb in enumerate(clone_ids):
                if a == b:
                    block = np.asarray(self._clones[ca].pose.covariance)
                elif ca < cb:
                    block = self._clone_pairs[(ca, cb)]
                else:
                    block = self._clone_pairs[(cb, ca)].T
                out[3 * a:3 * a + 3, 3 * b:3 * b + 3] = block
        return 0.5 * (out + out.T)

    @property
    def stats(self) -> dict[str, dict[str, int]]:
        """Per sensor: accepted, rejected and resets, plus a count per reason (a snapshot)."""
        out: dict[str, dict[str, int]] = {}
        for sensor, counts in self._counts.items():
            row = {"accepted": 0, "rejected": 0, "resets": 0}
            row.update(counts)
            out[sensor] = row
        return out

    def reset_stats(self) -> None:
        for counts in self._counts.values():
            counts.clear()

    # ----------------------------------------------------------------------- predict
    def _transition_parts(self, dt: float) -> tuple[NDArray, list[float]]:
        """F for a step dt, and the nonzero entries of its process noise Q (at _Q_AT)."""
        _, f, values = self._sub_step(dt, math.exp(-dt / self._bias_tau_s))
        return f, values

    def _sub_step(self, dt: float, phi: float) -> tuple[list[float], NDArray, list[float]]:
        """One predict sub-step of dt from the current state (phi = exp(-dt / tau)): the
        new state (motion_model), F (motion_jacobian) and Q's nonzero entries (at _Q_AT),
        from one evaluation of the motion model's terms."""
        state, f_values, c, sn = _motion(self._x.tolist(), dt, phi)
        f = _EYE.copy()
        f.reshape(-1)[_F_AT] = np.fromiter(f_values, np.float64, _F_AT.size)
        # Heading noise moves theta and the heading change since the last encoder step
        # alike: Q = M qh M^T, M mapping the jerk chain's (angle, rate, accel) onto
        # (theta and dtheta, theta', theta''); M's entries are ones, so Q's are qh's.
        qh = _ca_block(self._q_heading, dt)
        h0, h1, h2 = qh
        # Path-length noise moves x, y along the heading and du with it: M's column for the
        # path is (cos, sin, 1) on (x, y, du); Q[a, b] = (w_a qu[i, j]) w_b.
        qu = _ca_block(self._q_path, dt)
        u00 = qu[0][0]
        cu0 = [c * v for v in qu[0]]
        su0 = [sn * v for v in qu[0]]
        ql = self._q_lateral * dt  # side-slip diffusion across the heading: (-sin, cos)
        lat_xx, lat_xy, lat_yx, lat_yy = (ql * (-sn * -sn), ql * (-sn * c), ql * (c * -sn),
                                          ql * (c * c))
        q_scale = self._q_scale * dt  # random-walk encoder scale errors
        if self._bias_fraction > 0.0:  # Gauss-Markov GPS bias
            q_be = (1.0 - phi * phi) * self._var_bias[0]
            q_bn = (1.0 - phi * phi) * self._var_bias[1]
        else:
            q_be = q_bn = 0.0
        values = [
            # heading block over (TH, DTH, THD, THDD), jerk-chain rows (0, 0, 1, 2)
            h0[0], h0[0], h0[1], h0[2], h0[0], h0[0], h0[1], h0[2],
            h1[0], h1[0], h1[1], h1[2], h2[0], h2[0], h2[1], h2[2],
            # path block over (X, Y, DU, DUD, DUDD), weights (c, sn, 1, 1, 1)
            cu0[0] * c + lat_xx, cu0[0] * sn + lat_xy, cu0[0], cu0[1], cu0[2],
            su0[0] * c + lat_yx, su0[0] * sn + lat_yy, su0[0], su0[1], su0[2],
            u00 * c, u00 * sn, u00, qu[0][1], qu[0][2],
            qu[1][0] * c, qu[1][0] * sn, qu[1][0], qu[1][1], qu[1][2],
            qu[2][0] * c, qu[2][0] * sn, qu[2][0], qu[2][1], qu[2][2],
            q_scale, q_scale, q_be, q_bn]
        return state, f, values

    def _transition(self, dt: float) -> tuple[NDArray, NDArray]:
        """Jacobian F of the motion model and its process noise Q for a step dt."""
        f, values = self._transition_parts(dt)
        q = np.zeros(DIM_X * DIM_X)
        q[_Q_AT] = values
        return f, q.reshape(DIM_X, DIM_X)

    def predict_to(self, t_s: float) -> None:
        """Propagate the state to time t_s (variable dt, sub-stepped); backwards is ignored."""
        counts = self._counts["predict"]
        if not (isinstance(t_s, _REAL) and math.isfinite(t_s)):
            counts["rejected"] += 1
            counts["non_finite"] += 1
            return
        if self._t is None:
            self._t = float(t_s)
            self._du_origin_t = self._t
            return
        dt_total = t_s - self._t
        if dt_total < 0.0:
            counts["rejected"] += 1
            counts["backwards"] += 1
            return
        if dt_total == 0.0:
            return
        # Sub-steps for the linearisation, capped so a long pause (a replay gap) stays cheap;
        # over such a gap the covariance is huge anyway.
        n = min(_MAX_SUBSTEPS, max(1, math.ceil(dt_total / self.config.max_predict_step_s
                                                - 1e-9)))
        dt = dt_total / n
        phi = math.exp(-dt / self._bias_tau_s)
        p = self._p
        cross = self._cross
        for _ in range(n):
            state, f, q_values = self._sub_step(dt, phi)
            self._x = np.fromiter(state, np.float64, DIM_X)
            p = f @ p @ f.T
            # + Q (its nonzero entries; a float64 array from the list at once: numpy's
            # conversion of a list costs more than the add). p, just made by matmul,
            # is C-contiguous, so reshape is a view of it.
            p.reshape(-1)[_Q_AT] += np.fromiter(q_values, np.float64, _Q_AT.size)
            if cross is not None:
                cross = f @ cross  # the clones are constant: F_aug = blockdiag(F, I)
        self._p = 0.5 * (p + p.T)
        self._cross = cross
        self._t = float(t_s)
        counts["accepted"] += 1

    # ----------------------------------------------------------------------- helpers
    def _refuse(self, sensor: str, reason: str, t_s: float) -> GateDecision:
        counts = self._counts[sensor]
        counts["rejected"] += 1
        counts[reason] += 1
        decision = GateDecision(False, math.nan, reason, sensor, t_s)
        self.last_decision = decision
        return decision

    def _admit(self, sensor: str, t_s: float, values: tuple[float, ...]) -> str | None:
        """Pre-gate checks; returns a refusal reason, or None (and predicts to t_s)."""
        if not _all_finite((t_s, *values)):
            return "non_finite"
        last = self._last_t.get(sensor)
        if last is not None and abs(t_s - last) <= _DUPLICATE_TOL_S:
            return "duplicate"
        if last is not None and t_s < last:
            return "out_of_order"
        if self._t is not None and t_s < self._t - self.config.max_sample_lag_s:
            return "out_of_order"
        self._last_t[sensor] = float(t_s)
        if self._t is None or t_s > self._t:
            self.predict_to(t_s)
        return None

    def _innovation(self, z: NDArray, hx: NDArray, h: NDArray, r: NDArray,
                    residual: Callable[[NDArray, NDArray], NDArray]
                    ) -> tuple[NDArray, float, NDArray, NDArray]:
        """Residual y, Mahalanobis distance sqrt(y^T S^-1 y), P H^T and S = H P H^T + R."""
        y = residual(z, hx)
        pht = self._p @ h.T
        s = h @ pht + r
        if y.shape[0] == 1:
            d2 = float(y[0] * y[0] / s[0, 0])
        else:  # 2x2: closed-form inverse, cheaper than a general solve at this size
            a, b, c, d = s.ravel().tolist()
            det = a * d - b * c
            y0, y1 = y.tolist()
            d2 = (d * y0 * y0 - (b + c) * y0 * y1 + a * y1 * y1) / det
        return y, math.sqrt(max(d2, 0.0)), pht, s

    def _kalman_update(self, y: NDArray, h: NDArray, r: NDArray, pht: NDArray,
                       s: NDArray) -> None:
        """The EKF update with the Joseph-form covariance, valid for any gain:
        K = P H^T S^-1, x += K y, P = (I - K H) P (I - K H)^T + K R K^T."""
        if s.shape[0] == 1:
            k = pht * (1.0 / s.item(0))
        else:  # 2x2 inverse in closed form
            a, b, c, d = s.ravel().tolist()
            det = a * d - b * c
            k = pht @ np.array([[d / det, -b / det], [-c / det, a / det]])
        x = self._x + k @ y
        x[TH] = wrap_angle_rad(x.item(TH))
        i_kh = _EYE - k @ h
        p = i_kh @ self._p @ i_kh.T + k @ r @ k.T
        self._x = x
        self._p = 0.5 * (p + p.T)
        if self._cross is not None:
            self._cross = i_kh @ self._cross

    def _accept(self, sensor: str, t_s: float, distance: float, threshold: float,
                reason: str = "accepted") -> GateDecision:
        counts = self._counts[sensor]
        counts["accepted"] += 1
        if reason != "accepted":
            counts[reason] += 1
        if self._t is not None and t_s < self._t and reason == "accepted":
            counts["late"] += 1
        if sensor in self._reject_since:
            if reason in ("reset", "init"):
                self._reject_since[sensor] = None
                self._accepts_in_row[sensor] = 0
            elif self._reject_since[sensor] is not None:
                # One accept inside a run of rejections does not end it (GateConfig).
                self._accepts_in_row[sensor] += 1
                if self._accepts_in_row[sensor] >= self.config.gate.reset_clear_accepts:
                    self._reject_since[sensor] = None
                    self._accepts_in_row[sensor] = 0
        decision = GateDecision(True, distance, reason, sensor, t_s, threshold)
        self.last_decision = decision
        return decision

    def _gate_reject(self, sensor: str, t_s: float, distance: float,
                     threshold: float) -> GateDecision:
        counts = self._counts[sensor]
        counts["rejected"] += 1
        counts["gate"] += 1
        if self._reject_since.get(sensor) is None:
            self._reject_since[sensor] = t_s
        self._accepts_in_row[sensor] = 0
        decision = GateDecision(False, distance, "gate", sensor, t_s, threshold)
        self.last_decision = decision
        return decision

    def _reset_states(self, index: list[int], values: list[float], variances: list[float]) -> None:
        x, p = self._x, self._p
        for i, value, var in zip(index, values, variances, strict=True):
            x[i] = value
            p[i, :] = 0.0
            p[:, i] = 0.0
            p[i, i] = var
            if self._cross is not None:
                self._cross[i, :] = 0.0  # reset: independent of the past, clones included
        x[TH] = wrap_angle_rad(x.item(TH))

    # ----------------------------------------------------------------------- compass
    def compass_yaw_rad(self, reading: CompassReading) -> float:
        """The grid yaw a compass reading stands for (declination added, convergence off)."""
        grid_deg = compass_to_grid_heading_deg(reading.heading_deg, self.config.declination_deg,
                                               self.convergence_deg, reading.is_true)
        return float(heading_deg_to_yaw_rad(grid_deg))

    def update_compass(self, reading: CompassReading) -> GateDecision:
        """A compass heading as a yaw measurement with a wrapped residual."""
        t = reading.t_s
        refusal = self._admit("compass", t, (reading.heading_deg,))
        if refusal is not None:
            return self._refuse("compass", refusal, t)
        yaw = self.compass_yaw_rad(reading)
        self._last_compass_yaw = (t, yaw)
        hx, h = compass_model(self._x)
        z = np.array([yaw])
        r = np.array([[self._var_compass]])
        y, distance, pht, s = self._innovation(z, hx, h, r, _wrapped_residual_first)
        threshold = self._gate_d[1]
        gate = self.config.gate
        if gate.enabled and distance > threshold:
            since = self._reject_since["compass"]
            if since is not None and t - since >= gate.compass_reset_after_s:
                inflated = self._var_compass * gate.reset_inflation ** 2
                self._reset_states([TH], [yaw], [inflated])
                # A heading held wrong this long may have been driven wrong by its rates:
                # they start again from the encoders too, or the heading runs off again.
                self._reseed_turn_rates(t)
                self._counts["compass"]["resets"] += 1
                return self._accept("compass", t, distance, threshold, "reset")
            return self._gate_reject("compass", t, distance, threshold)
        self._kalman_update(y, h, r, pht, s)
        return self._accept("compass", t, distance, threshold)

    # ----------------------------------------------------------------------- odometry
    def update_odometry(self, step: OdometryStep) -> GateDecision:
        """An encoder step: du and dtheta (or mean speed and turn rate); not gated."""
        t = step.t_s
        cov = np.asarray(step.covariance, dtype=float)
        cov_values = cov.ravel().tolist()
        values = (step.dt_s, step.d_center_m, step.d_theta_rad, *cov_values)
        refusal = self._admit("odometry", t, values)
        if refusal is None and not step.dt_s > 0.0:
            refusal = "non_finite"
        if refusal is not None:
            return self._refuse("odometry", refusal, t)
        if not self.config.odometry_in_update:
            self._restart_du(t)
            return self._accept("odometry", t, math.nan, math.inf, "not_gated")
        dt = step.dt_s
        aligned = (self._du_origin_t is not None
                   and abs(t - dt - self._du_origin_t) <= _ALIGN_TOL_S)
        hx, h = odometry_model(self._x, dt, aligned)
        # Aligned: du and dtheta accumulated over exactly this step are measured (3.20);
        # misaligned (a dropped reading): the mean speed and turn rate instead.
        z = np.array([step.d_center_m, step.d_theta_rad])
        if not aligned:
            z = z / dt
        scale = 1.0 if aligned else 1.0 / dt
        cov = self._odometry_noise(step, aligned)
        # Floor: a stationary step still has +-1 count of quantisation.
        r = (cov + _ODOMETRY_FLOOR) * (scale * scale)
        y, distance, pht, s = self._innovation(z, hx, h, r, np.subtract)
        # The turn's and the path's own tests, with the noise model at the travel the wheels
        # measured (_encoder_noise): at the travel the prior predicts, the noise of a rate far
        # outside its covariance grows with it and excuses it (a predicted 35 rad step read
        # as 0 is 2 sigma there; likewise a 200 m step), and the rate never comes back. The
        # squared distances of each channel's last steps are summed (_EncoderResetWindow).
        test_path, test_turn, var_path, var_turn = self._encoder_noise(step)
        path_z = y.item(0) / math.sqrt(s.item(0, 0) - r.item(0, 0) + test_path * scale * scale)
        turn_z = y.item(1) / math.sqrt(s.item(1, 1) - r.item(1, 1) + test_turn * scale * scale)
        p = self._p
        # What a reset replays: theta - dtheta (the heading at the last encoder step: the
        # two integrate the same turn, with the same process noise) and its variance; the
        # position at the last encoder step; the encoders' turn and path with the noise at
        # the wheels' mean travel (_encoder_noise).
        window = self._window
        (turn_distance, turn_limit), (path_distance, path_limit) = window.push(_WindowStep(
            self._x.item(TH) - self._x.item(DTH),
            p.item(TH, TH) + p.item(DTH, DTH) - 2.0 * p.item(TH, DTH),
            step.d_theta_rad, var_turn, step.d_center_m, var_path, self._step_start, aligned,
            dt, turn_z, path_z))
        turn_reset = self._gate_enabled and turn_distance > turn_limit
        path_reset = self._gate_enabled and path_distance > path_limit
        if turn_reset or path_reset:
            distance, threshold = ((turn_distance, turn_limit) if turn_reset
                                   else (path_distance, path_limit))
            # The channel that is not reset is an ordinary 1-dof update; the other re-seeds
            # its states from the encoders (_reset_path/turn_from_encoders).
            if not (turn_reset and path_reset):
                k = 1 if path_reset else 0
                self._kalman_update(y[k:k + 1], h[k:k + 1], r[k:k + 1, k:k + 1],
                                    pht[:, k:k + 1], s[k:k + 1, k:k + 1])
            if path_reset:
                self._reset_path_from_encoders(dt)
            if turn_reset:
                self._reset_turn_from_encoders(t, dt)
            else:
                self._note_encoder_rate(t, dt, step.d_theta_rad, var_turn)
            window.clear()
            self._restart_du(t)
            self._step_start = self._position_now()
            self._counts["odometry"]["resets"] += 1
            return self._accept("odometry", t, distance, threshold, "reset")
        self._kalman_update(y, h, r, pht, s)
        self._note_encoder_rate(t, dt, step.d_theta_rad, var_turn)
        self._restart_du(t)
        self._step_start = self._position_now()
        return self._accept("odometry", t, distance, self._gate_d[2], "not_gated")

    def _encoder_noise(self, step: OdometryStep) -> tuple[float, float, float, float]:
        """The path's and the turn's noise variances in their reset tests (update_odometry),
        then in a reset's covariance (_reset_*_from_encoders): the noise model at the travel
        the wheels measured, each wheel's (and the turn's, for the scrub) mean over the last
        _TEST_TRAVEL_STEPS steps; in the tests the largest of that, this step's and the
        lagged mean (over the _TEST_TRAVEL_STEPS steps before the reset window).

        Not at the travel the prior predicts: that excuses a runaway (a predicted 200 m step
        read as 0.01 m is ~2.6 sigma there), and a reset is made because the prior is wrong.
        Not at this step's reading alone either, which is what the step's own covariance is
        when it comes from the measured wheels (as EncoderOdometry's does): under the model a
        50 Hz step reads each wheel's travel only to ~55 % (slip's white equivalent,
        nav/odometry.py), so a reading that came out short claims a noise far below the true
        one. On good drives with such covariances single path steps read d2 up to 103
        against the 1-step limit 37.3 (/tmp/ekf10/normalizers.py), and the fast-turning
        drive's turns, 40-100 % noisy, read up to 2707 against 37.3 and reset 439 times in
        25 drives (/tmp/ekf11/turn_norm.py 2 300 325: the same innovations at the noise of
        the true travel read mean d2 0.997 and 8-step sums at most 35.0 against 58.3, so the
        filter was consistent and the normaliser was not). The mean over ~0.16 s reads the
        travel to ~20 %, and neither it nor the reading depends on the filter's state, so a
        runaway cannot excuse itself; in the tests the larger of the two keeps a robot that
        speeds up from being judged at its slower past. The lagged mean, because the window's
        mean is made of the readings under test: a run of short readings (a wheel's 55 %
        noise, a few steps in a row) shrinks the mean exactly where the innovations are
        large, so the 8-step sum is not chi-square(8) in its tail. On the fast-turning drive
        (seeds 400-424) the test without it reset 3 times in 25 drives (8-step sums to 67.3
        against 58.3, where the same innovations at the true travel's noise sum to at most
        37.4); the lagged mean is independent of every window the step is in, and with it
        the good drives' 8-step sums stay under 31.3 and their path steps under 18.0
        (seeds 300-324 and 400-424, five drive kinds, /tmp/ekf12/norms.py). The largest of
        the three: a larger noise only lowers a step's d2, so no step reads more than it
        did. The price is a test less sensitive at its margin (good drives' mean d2
        0.47-0.58 where a chi-square reads 1): with the squared distances' sums alone a 200
        deg/s turn fault reset 6 of 8 runaway drives, where the true travel's noise resets
        8; the window's signed sums win that back (_EncoderResetWindow, README).
        In a reset's covariance the mean
        alone, nearly unbiased: the turn reset's Monte Carlo NEES reads 1.83 either way
        (/tmp/ekf11/mc_mean.py 300), where the step's own covariance read 2.05 with the
        model's and 1.55 with the measured wheels' (band 1.72-2.31), and the speed reset's
        2.91 (/tmp/ekf11/mc_speed.py 300; 2.90 and 4.47 at the step's own; band 2.65-3.38).
        A step without a noise model: its own covariance for both."""
        if step.params is None:
            cov = np.asarray(step.covariance, dtype=float)
            var_path, var_turn = cov.item(0, 0) + _FLOOR_PATH, cov.item(1, 1) + _FLOOR_TURN
            return var_path, var_turn, var_path, var_turn
        half_track = 0.5 * step.params.track_width_m
        turn = step.d_theta_rad
        travel = (abs(step.d_center_m - half_track * turn),
                  abs(step.d_center_m + half_track * turn), abs(turn))
        dt = step.dt_s
        speeds = self._wheel_speeds
        speeds.append((travel[0] / dt, travel[1] / dt, travel[2] / dt))
        history = list(speeds)
        recent = history[-_TEST_TRAVEL_STEPS:]
        n_recent = len(recent)
        mean = [total * dt / n_recent for total in map(sum, zip(*recent, strict=True))]
        # The lagged mean: the steps before every reset window this step is in, so a run
        # of short readings inside a window cannot shrink the noise of all its steps.
        before = history[:-self._lag_steps]
        if before:
            n_before = len(before)
            lagged = map(sum, zip(*before, strict=True))
            at = [max(a, m, total * dt / n_before)
                  for a, m, total in zip(travel, mean, lagged, strict=True)]
        else:
            at = [max(a, m) for a, m in zip(travel, mean, strict=True)]
        test = step.covariance_at(*at)
        reset = step.covariance_at(*mean)
        return (test.item(0, 0) + _FLOOR_PATH, test.item(1, 1) + _FLOOR_TURN,
                reset.item(0, 0) + _FLOOR_PATH, reset.item(1, 1) + _FLOOR_TURN)

    def _note_encoder_rate(self, t_s: float, dt_s: float, turn_rad: float,
                           var_turn: float) -> None:
        """The encoders' latest turn rate, for a compass reset (_reseed_turn_rates): the
        mean rate over the step is the rate at mid-step."""
        gain_t = 1.0 + self._x.item(KT)
        self._encoder_rate = (t_s - 0.5 * dt_s, turn_rad / (dt_s * gain_t),
                              var_turn / (dt_s * gain_t) ** 2)

    def _position_now(self) -> tuple[float, float, float, float, float, float, float]:
        """x, y and the (x, y, theta) variances and covariances (_WindowStep.start)."""
        x, item = self._x, self._p.item
        return (x.item(X), x.item(Y), item(X, X), item(X, Y), item(Y, Y), item(X, TH),
                item(Y, TH))

    def _odometry_noise(self, step: OdometryStep, aligned: bool) -> NDArray[np.float64]:
        """The step's noise model evaluated at the expected |travel| under the prior.

        The model's variance grows with |distance|; evaluated at the noisy measured
        distance it would give long-looking steps less weight and bias the speed low, and
        evaluated at the predicted mean it would vanish when the filter thinks it is
        standing still. E|d| under the prior N(mu, sigma^2) does neither.
        """
        if step.params is None:
            return np.asarray(step.covariance, dtype=float)
        params = step.params
        count_m = math.pi * params.wheel_diameter_m / (params.counts_per_rev
                                                       * params.gear_ratio)
        if max(abs(step.d_left_m), abs(step.d_right_m)) <= _STANDSTILL_COUNTS * count_m:
            # Neither wheel moved (a count or less): the robot stands still, and slip,
            # scrub and wheel noise, which grow with the true travel, are nil. Evaluated at
            # the prior's E|d| instead, a standing robot's encoders would let the heading
            # random-walk by ~0.1 deg a step and the filter would never average its
            # compass (reported 0.55 deg after 10 s at rest against 0.3 deg actual).
            return step.covariance_at(abs(step.d_left_m), abs(step.d_right_m),
                                      abs(step.d_theta_rad))
        dt = step.dt_s
        half_track = 0.5 * step.params.track_width_m
        x, p = self._x, self._p
        # Centre travel c and heading change t of the step as a x_i + b x_j (scalar maths:
        # this runs at 50 Hz and small numpy calls cost more than the arithmetic).
        if aligned:
            ci, ca, cj, cb = DU, 1.0, DUD, 0.0
            ti, ta, tj, tb = DTH, 1.0, THD, 0.0
        else:
            ci, ca, cj, cb = DUD, dt, DUDD, -0.5 * dt * dt
            ti, ta, tj, tb = THD, dt, THDD, -0.5 * dt * dt

        item = p.item

        def cov(i: int, a: float, j: int, b: float, k: int, c: float, m: int, d: float) -> float:
            return (a * c * item(i, k) + a * d * item(i, m) + b * c * item(j, k)
                    + b * d * item(j, m))

        mean_c = ca * x.item(ci) + cb * x.item(cj)
        mean_t = ta * x.item(ti) + tb * x.item(tj)
        var_c = cov(ci, ca, cj, cb, ci, ca, cj, cb)
        var_t = cov(ti, ta, tj, tb, ti, ta, tj, tb)
        cov_ct = cov(ci, ca, cj, cb, ti, ta, tj, tb)
        h2 = half_track * half_track * var_t
        expected = (
            _expected_abs(mean_c - half_track * mean_t, var_c - 2 * half_track * cov_ct + h2),
            _expected_abs(mean_c + half_track * mean_t, var_c + 2 * half_track * cov_ct + h2),
            _expected_abs(mean_t, var_t))
        return step.covariance_at(*expected)

    def _restart_du(self, t_s: float) -> None:
        """du and dtheta count from this step on: zero them and their correlations (an exact
        re-definition of two bookkeeping states, not a loss of information)."""
        x, p = self._x, self._p
        x[DU] = x[DTH] = 0.0
        p[DU] = p[DTH] = 0.0  # basic indexing: cheaper than a fancy index at this size
        p[:, DU] = p[:, DTH] = 0.0
        if self._cross is not None:
            self._cross[DU] = self._cross[DTH] = 0.0
        self._du_origin_t = max(t_s, self._t if self._t is not None else t_s)

    def _reset_turn_from_encoders(self, t_s: float, dt_s: float) -> None:
        """Re-seed the heading chain from the encoders when the window of their turns is far
        beyond its covariance (update_odometry), as the GPS and compass resets re-seed theirs.

        theta' := the mean turn rate of the last step (ending at t_s, dt_s long), with
        reset_inflation^2 times its variance (the turn's, the scale k_theta's, and theta''
        over half the step: the mean rate is the mid-step one); theta'' := 0 with its
        initial variance. theta: the heading before the window plus the encoders' turns over
        it, with the variance of that start plus the inflated turn variances, and the
        covariance with theta' that the last turn gives both; the compass and GPS
        information of the window, taken in at the wrong rate, is given up. A misaligned
        step in the window leaves a gap the encoders did not measure, integrated at the
        wrong rate: theta then keeps its value with the initial (unknown) variance. The
        window starts again.
        """
        x, p, cfg = self._x, self._p, self.config
        inflation = cfg.gate.reset_inflation ** 2
        gain_t = 1.0 + x.item(KT)
        var_k = p.item(KT, KT)
        window = self._window.last(0)
        heading, var_heading = window[0].heading_rad, window[0].var_heading
        var_turn_last = 0.0
        for w in window:
            turn, var_turn_last = _as_true(w.turn_rad, w.var_turn, gain_t, var_k)
            heading += turn
            var_heading += inflation * var_turn_last
        aligned = all(w.aligned for w in window)
        if not aligned:
            heading = x.item(TH)
            var_heading = math.radians(cfg.initial_sigma_heading_deg) ** 2
        var_accel = math.radians(cfg.initial_sigma_turn_accel_deg_s2) ** 2
        rate, var_rate_measured, var_rate = self._rate_from_last_step(
            window[-1].turn_rad, gain_t, var_turn_last, dt_s, var_accel)
        self._reset_states([TH, THD, THDD], [heading, rate, 0.0],
                           [var_heading, var_rate, var_accel])
        if aligned:
            # theta carries the last step's turn noise that theta' is made of.
            p[TH, THD] = p[THD, TH] = inflation * var_turn_last / dt_s
        self._encoder_rate = (t_s - 0.5 * dt_s, rate, var_rate_measured)

    def _rate_from_last_step(self, reading: float, gain: float, var_true: float, dt_s: float,
                             var_accel: float) -> tuple[float, float, float]:
        """A rate re-seeded from the encoders' last step (turn or path, _reset_*_from_
        encoders): the step's mean rate, the variance of that measurement, and the reset's
        variance: reset_inflation^2 times it plus what the acceleration (its initial
        variance) changes over half the step, since the mean rate is the mid-step one."""
        rate = reading / (gain * dt_s)
        var_measured = var_true / (dt_s * dt_s)
        var_rate = (self.config.gate.reset_inflation ** 2 * var_measured
                    + var_accel * (0.5 * dt_s) ** 2)
        return rate, var_measured, var_rate

    def _reset_path_from_encoders(self, dt_s: float) -> None:
        """Re-seed the path chain from the encoders when the window of their paths is far
        beyond its covariance (update_odometry), as _reset_turn_from_encoders does the
        heading chain's.

        du' := the mean path speed of the last step, du'' := 0 (_rate_from_last_step). x, y:
        the position at the window's start plus the encoders' paths along the chord at each
        step's mid-step heading (the motion model's; the heading from the window's start plus
        the encoders' turns). Its covariance: the start's, plus reset_inflation^2 times each
        path's variance along its chord, plus the start heading's error swung through the
        whole replayed travel (with the start's position-heading covariance) and the side
        slip's diffusion across each chord (ProcessNoiseConfig); the covariance
        of the position with du' that the last path gives both. The GPS information of the
        window, taken in at the wrong speed, is given up. A misaligned step in the window
        leaves a gap the encoders did not measure, integrated at the wrong speed: x, y then
        keep their values with the initial (unknown) variance.
        """
        x, p, cfg = self._x, self._p, self.config
        inflation = cfg.gate.reset_inflation ** 2
        gain_u, gain_t = 1.0 + x.item(KS), 1.0 + x.item(KT)
        var_ku = p.item(KS, KS)
        window = self._window.last(1)
        first = window[0]
        pos_x, pos_y, var_xx, var_xy, var_yy, cov_xt, cov_yt = first.start
        heading = first.heading_rad
        swing_x = swing_y = 0.0  # d(x, y) / d(start heading)
        cos_last = sin_last = var_path_last = 0.0
        for w in window:
            turn = w.turn_rad / gain_t
            path, var_path_last = _as_true(w.path_m, w.var_path, gain_u, var_ku)
            mid = heading + 0.5 * turn
            cos_last, sin_last = math.cos(mid), math.sin(mid)
            pos_x += path * cos_last
            pos_y += path * sin_last
            swing_x -= path * sin_last
            swing_y += path * cos_last
            # Along the chord the path's noise; across it the motion model's side slip.
            var = inflation * var_path_last
            var_side = self._q_lateral * w.dt_s
            var_xx += var * cos_last * cos_last + var_side * sin_last * sin_last
            var_xy += (var - var_side) * cos_last * sin_last
            var_yy += var * sin_last * sin_last + var_side * cos_last * cos_last
            heading += turn
        var_h = first.var_heading
        var_xx += swing_x * (2.0 * cov_xt + swing_x * var_h)
        var_yy += swing_y * (2.0 * cov_yt + swing_y * var_h)
        var_xy += swing_x * cov_yt + swing_y * cov_xt + swing_x * swing_y * var_h
        aligned = all(w.aligned for w in window)
        if not aligned:
            pos_x, pos_y = x.item(X), x.item(Y)
            var_xx = var_yy = cfg.initial_sigma_position_m ** 2
            var_xy = 0.0
        var_accel = cfg.initial_sigma_accel_m_s2 ** 2
        speed, _, var_speed = self._rate_from_last_step(
            window[-1].path_m, gain_u, var_path_last, dt_s, var_accel)
        self._reset_states([X, Y, DUD, DUDD], [pos_x, pos_y, speed, 0.0],
                           [var_xx, var_yy, var_speed, var_accel])
        p[X, Y] = p[Y, X] = var_xy
        if aligned:
            # The position carries the last step's path noise that du' is made of.
            cov_speed = inflation * var_path_last / dt_s
            p[X, DUD] = p[DUD, X] = cov_speed * cos_last
            p[Y, DUD] = p[DUD, Y] = cov_speed * sin_last

    def _reseed_turn_rates(self, t_s: float) -> None:
        """theta', theta'' after a compass reset: the encoders' latest turn rate with
        reset_inflation^2 times its variance plus what theta'' (initial variance) can have
        changed it since; no encoder rate: 0 with the initial turn-rate variance, inflated.
        theta'' := 0 with its initial variance."""
        cfg = self.config
        inflation = cfg.gate.reset_inflation ** 2
        var_accel = math.radians(cfg.initial_sigma_turn_accel_deg_s2) ** 2
        if self._encoder_rate is not None:
            t_rate, rate, var = self._encoder_rate
            age_s = max(t_s - t_rate, 0.0)
            var_rate = inflation * var + var_accel * age_s * age_s
        else:
            rate = 0.0
            var_rate = inflation * math.radians(cfg.initial_sigma_turn_rate_deg_s) ** 2
        self._reset_states([THD, THDD], [rate, 0.0], [var_rate, var_accel])

    # ----------------------------------------------------------------------- GPS
    def update_gps_fix(self, fix: GpsFix,
                       to_local: Callable[[float, float], tuple[float, float]]) -> GateDecision:
        """A GpsFix through `to_local(lat, lon) -> (x, y)` (e.g. LocalEnuFrame.to_local)."""
        if not all(isinstance(v, int | float) and math.isfinite(v)
                   for v in (fix.t_s, fix.lat_deg, fix.lon_deg)):
            return self._refuse("gps", "non_finite", fix.t_s)
        sigmas = gps_sigma_m(fix, self.config.gps)
        if sigmas is None:
            return self._refuse("gps", "no_fix", fix.t_s)
        e, n = to_local(fix.lat_deg, fix.lon_deg)
        return self.update_gps(e, n, fix.t_s, sigmas[0], sigmas[1])

    def update_gps(self, fix_e_m: float, fix_n_m: float, t_s: float, sigma_e_m: float,
                   sigma_n_m: float) -> GateDecision:
        """A position fix in the local frame with its 1-sigma per axis (m)."""
        refusal = self._admit("gps", t_s, (fix_e_m, fix_n_m, sigma_e_m, sigma_n_m))
        if refusal is None and not (sigma_e_m > 0 and sigma_n_m > 0):
            refusal = "non_finite"
        if refusal is not None:
            return self._refuse("gps", refusal, t_s)
        gate = self.config.gate
        frac = self._bias_fraction
        self._var_bias = [frac * sigma_e_m ** 2, frac * sigma_n_m ** 2]
        # The white part of the fix's variance; the rest is the bias state's.
        r = np.diag([(1.0 - frac) * sigma_e_m ** 2, (1.0 - frac) * sigma_n_m ** 2])
        if not self._have_position:
            self._have_position = True
            self._reset_to_fix(fix_e_m, fix_n_m, sigma_e_m, sigma_n_m, 1.0)
            return self._accept("gps", t_s, math.nan, self._gate_d[2], "init")
        hx, h = gps_model(self._x)
        z = np.array([fix_e_m, fix_n_m])
        y, distance, pht, s = self._innovation(z, hx, h, r, np.subtract)
        threshold = self._gate_d[2]
        if gate.enabled and distance > threshold:
            far = math.hypot(fix_e_m - hx[0], fix_n_m - hx[1]) > gate.gps_reset_radius_m
            self._gps_far_count = self._gps_far_count + 1 if far else 0
            since = self._reject_since["gps"]
            if self._gps_far_count >= 2 or (since is not None
                                            and t_s - since >= gate.gps_reset_after_s):
                self._reset_to_fix(fix_e_m, fix_n_m, sigma_e_m, sigma_n_m,
                                   gate.reset_inflation ** 2)
                self._gps_far_count = 0
                self._counts["gps"]["resets"] += 1
                return self._accept("gps", t_s, distance, threshold, "reset")
            return self._gate_reject("gps", t_s, distance, threshold)
        self._gps_far_count = 0
        if self.config.gps_update == "blend":
            self._blend(z, hx, h, r, t_s)
        else:
            self._kalman_update(y, h, r, pht, s)
        return self._accept("gps", t_s, distance, threshold)

    def _reset_to_fix(self, fix_e_m: float, fix_n_m: float, sigma_e_m: float,
                      sigma_n_m: float, inflation: float) -> None:
        """Position := fix - bias, bias ~ its stationary law: x and b anti-correlated."""
        self._reset_states([X, Y, BE, BN], [fix_e_m, fix_n_m, 0.0, 0.0],
                           [inflation * sigma_e_m ** 2, inflation * sigma_n_m ** 2,
                            *self._var_bias])
        p = self._p
        p[X, BE] = p[BE, X] = -self._var_bias[0]
        p[Y, BN] = p[BN, Y] = -self._var_bias[1]

    def _blend(self, z: NDArray, hx: NDArray, h: NDArray, r: NDArray, t_s: float) -> None:
        """The thesis's correction step (eqs. 3.25-3.27) as a fixed-gain update."""
        blend = self.config.blend
        gain = np.zeros((DIM_X, 2))
        gain[X, 0] = gain[Y, 1] = blend.psi_pos
        # eqs. 3.25-3.26
        self._x, self._p = fixed_gain_update(self._x, self._p, z - hx, h, gain, r)
        self._cross_update(gain, h)
        last = self._last_compass_yaw
        if last is not None and t_s - last[0] <= blend.compass_max_age_s and blend.psi_head > 0:
            h_th = np.zeros((1, DIM_X))
            h_th[0, TH] = 1.0
            k_th = np.zeros((DIM_X, 1))
            k_th[TH, 0] = blend.psi_head
            y = np.array([wrap_angle_rad(last[1] - self._x[TH])])
            self._x, self._p = fixed_gain_update(self._x, self._p, y, h_th, k_th,
                                                 np.array([[self._var_compass]]))  # eq. 3.27
            self._cross_update(k_th, h_th)
        self._x[TH] = wrap_angle_rad(self._x.item(TH))

    def _cross_update(self, gain: NDArray[np.float64], h: NDArray[np.float64]) -> None:
        """The clones' cross-covariance after an update with gain K: C <- (I - K H) C."""
        if self._cross is not None:
            self._cross = (_EYE - gain @ h) @ self._cross
