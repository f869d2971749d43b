"""Identification of an MPIM from a current/displacement log, DESIGN §4.

Three stages:

1. thresholds fixed a priori: play thresholds r_j = j/(N+1) max|i - i_0| and the inverse
   dead-zone breakpoints d'_{±l} = ±l/(L+1) max|x - sigma_0| (output units, relative to sigma),
   unless the user gives them;
2. Kuhnen's linear-in-the-parameters error e_k = p^T H[i]_k - w'^T S'(x_k - sigma) - c solved as
   a convex QP (cvxpy + Clarabel) on its Gram matrix, with w'_0 = 1 and the invertibility
   constraints P_i >= eps, W'±_i >= eps as linear inequalities; sigma is re-centred from c and the
   QP repeated a few times;
3. an output-error refinement: minimize sum_k (x_k - Gamma[i]_k - sigma)^2 over the play slopes
   P_i, the inverse dead-zone slopes W'±_i and sigma (the breakpoints d' stay where they were
   put), by a bounded Levenberg–Marquardt whose every step is a box-constrained least-squares
   problem on the Gram matrix, so the invertibility constraints hold at every iterate. Several
   seeded starts; the best is kept.

All work is done in normalized units (centred input / max|i - i_0|, output relative to sigma_0 /
max|x - sigma_0|), which keeps the QP and the refinement well conditioned whatever the units.
"""

from __future__ import annotations

import functools
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Callable, Optional

import numpy as np
from numba import njit
from scipy.optimize import lsq_linear

from msmatool.errors import ConfigError, DataError, SolverError
from msmatool.hysteresis.evaluate import resolve_warmup
from msmatool.hysteresis.metrics import FitMetrics, fit_metrics
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition
from msmatool.hysteresis.operators import deadzone_features, play_bank

#: progress(stage, completed, total): called by long computations; the CLI draws it on stderr.
ProgressCallback = Callable[[str, int, int], None]

_QP_RECENTRING_PASSES = 2
_MULTISTART_MAX_ROWS = 5_000
#: the refinement stops when an accepted step lowers the cost by less than this fraction
_RELATIVE_COST_TOLERANCE = 1e-9
#: iterations every start gets before only the best one goes on
_SCREEN_ITERATIONS = 6


@dataclass(frozen=True)
class IdentificationSettings:
    """Settings of :func:`identify` (what the user chooses, never what is learned).

    Attributes
    ----------
    play_order : int
        N, plays besides the identity play (N + 1 weights).
    deadzone_order : int
        L, dead zones on each side (2L + 1 weights).
    play_thresholds : tuple of float, optional
        r_0 = 0 < r_1 < ... < r_N in input units; default r_j = j/(N+1) max|i - i_0|.
    deadzone_thresholds : tuple of float, optional
        Inverse dead-zone breakpoints d' in output units relative to sigma, ascending, 2L + 1
        values with the middle one 0; default ±l/(L+1) max|x - sigma_0|.
    input_offset : float, optional
        i_0 in input units; default the centre of the input's range.
    warmup_s : float, optional
        Seconds at the start excluded from the fit and metrics; default: until every play has
        forgotten its unknown initial state (the states from the two extreme initial conditions
        have met).
    refine : bool
        Run the output-error refinement after the QP.
    refine_starts : int
        Number of starts of the refinement (the QP solution is always one of them).
    epsilon : float
        Floor on every slope (P_i, W'±_i) in normalized units, and 1/epsilon the ceiling, so the
        model and its inverse have slopes within [epsilon, 1/epsilon] of the nominal gain.
    max_iterations : int
        Levenberg–Marquardt iterations per start.
    max_fit_samples : int
        Longer logs are fitted on this many evenly spaced samples after the warm-up (the play
        states are still computed on every sample, and the metrics use every sample); 0 fits
        on all of them. The QP and the starts use at most 5,000 of those.
    seed : int
        Seed of the random perturbations that make the extra starts.
    """

    play_order: int = 5
    deadzone_order: int = 3
    play_thresholds: Optional[tuple] = None
    deadzone_thresholds: Optional[tuple] = None
    input_offset: Optional[float] = None
    warmup_s: Optional[float] = None
    refine: bool = True
    refine_starts: int = 4
    epsilon: float = 1e-3
    max_iterations: int = 200
    max_fit_samples: int = 25_000
    seed: int = 0

    def __post_init__(self):
        for name, order in (("play_thresholds", "play_order"),
                            ("deadzone_thresholds", "deadzone_order")):
            values = getattr(self, name)
            if values is None:
                continue
            if not isinstance(values, (tuple, list)):
                raise ConfigError(f"{name} must be a list of numbers, got {values!r}")
            object.__setattr__(self, name, tuple(values))
            count = len(values) - 1 if name == "play_thresholds" else len(values) // 2
            object.__setattr__(self, order, count)
        self.validate()
        for name in ("play_thresholds", "deadzone_thresholds"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))

    def validate(self):
        def integer(name, minimum):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
                raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")

        def numbers(name, values):
            if not isinstance(values, (tuple, list)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in values
            ):
                raise ConfigError(f"{name} must be a list of numbers, got {values!r}")
            return np.array(values, dtype=np.float64)

        integer("play_order", 0)
        integer("deadzone_order", 0)
        integer("refine_starts", 1)
        integer("max_iterations", 1)
        integer("max_fit_samples", 0)
        integer("seed", 0)
        if self.play_thresholds is not None:
            r = numbers("play_thresholds", self.play_thresholds)
            if r.size == 0 or r[0] != 0.0 or np.any(np.diff(r) <= 0) or not np.all(np.isfinite(r)):
                raise ConfigError(
                    "play thresholds must start at 0 and increase strictly, got "
                    + ",".join(f"{v:g}" for v in r)
                )
        if self.deadzone_thresholds is not None:
            d = numbers("deadzone_thresholds", self.deadzone_thresholds)
            if (
                d.size % 2 != 1
                or d[d.size // 2] != 0.0
                or np.any(np.diff(d) <= 0)
                or not np.all(np.isfinite(d))
            ):
                raise ConfigError(
                    "dead-zone thresholds must be 2L+1 strictly increasing values with 0 in the "
                    "middle, got " + ",".join(f"{v:g}" for v in d)
                )
        for name in ("epsilon", "warmup_s", "input_offset"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise ConfigError(f"{name} must be a number, got {value!r}")
        if not 0.0 < self.epsilon < 1.0:
            raise ConfigError(f"epsilon must be in (0, 1), got {self.epsilon}")
        if not isinstance(self.refine, bool):
            raise ConfigError(f"refine must be true or false, got {self.refine!r}")
        if self.warmup_s is not None and not (np.isfinite(self.warmup_s) and self.warmup_s >= 0):
            raise ConfigError(f"warmup must be >= 0 seconds, got {self.warmup_s}")
        if self.input_offset is not None and not np.isfinite(self.input_offset):
            raise ConfigError(f"input_offset must be finite, got {self.input_offset}")

    @property
    def parameter_count(self) -> int:
        """Weights and offset fitted: (N+1) + 2L + 1 (w'_0 is fixed by normalization)."""
        return self.play_order + 1 + 2 * self.deadzone_order + 1

    def to_dict(self) -> dict:
        out = asdict(self)
        for key in ("play_thresholds", "deadzone_thresholds"):
            if out[key] is not None:
                out[key] = list(out[key])
        return out


@dataclass(frozen=True)
class RefinementReport:
    """What the output-error refinement did: starts tried, samples it was polished on,
    iterations, and the normalized rms error before and after."""

    starts: int
    samples: int
    iterations: int
    initial_rms: float
    final_rms: float
    converged: bool
    kept_qp_solution: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class IdentificationResult:
    """An identified model with its fit.

    Attributes
    ----------
    model : MPIM
    fit : FitMetrics
        Metrics on the samples after the warm-up.
    predicted : (n_samples,) array
        The model's prediction over the whole log (output units).
    warmup_samples : int
    warmup_s : float
    solver, status : str
        The QP solver and its final status.
    refinement : RefinementReport or None
    settings : IdentificationSettings
    warnings : tuple of str
    """

    model: MPIM
    fit: FitMetrics
    predicted: np.ndarray
    warmup_samples: int
    warmup_s: float
    solver: str
    status: str
    refinement: Optional[RefinementReport]
    settings: IdentificationSettings
    warnings: tuple = field(default=())

    def fit_dict(self) -> dict:
        """The model file's ``fit`` block."""
        out = {"samples": self.fit.samples, "warmup_s": self.warmup_s}
        out.update({k: v for k, v in self.fit.to_dict().items() if k != "samples"})
        out["solver"] = self.solver
        out["status"] = self.status
        if self.refinement is not None:
            out["refinement"] = self.refinement.to_dict()
        return out


def default_play_thresholds(order: int, max_abs_centred_input: float) -> np.ndarray:
    """r_j = j/(N+1) max|i - i_0|, j = 0..N (DESIGN §4)."""
    return np.arange(order + 1) / (order + 1) * max_abs_centred_input


def default_deadzone_thresholds(order: int, max_abs_output: float) -> np.ndarray:
    """d'_{±l} = ±l/(L+1) max|x - sigma|, l = 0..L, ascending."""
    positive = np.arange(1, order + 1) / (order + 1) * max_abs_output
    return np.concatenate([-positive[::-1], [0.0], positive])


@njit(cache=True, nogil=True)
def _output_error_kernel(plays, target, partial, upper_slopes, lower_slopes, upper_knots,
                         lower_knots, upper_breaks, lower_breaks, upper_steps, lower_steps,
                         sigma, want_jacobian, jacobian, residuals):
    """One pass over the samples: residuals r = target - x_hat, their sum of squares, and, if
    asked, the rows of the Jacobian d x_hat / d theta (written into ``jacobian``).

    Same model and Jacobian as ``_Slopes.predict_and_jacobian`` (the numpy reference the tests
    compare with), without its (n, L) temporaries.
    """
    n, n_play = plays.shape
    order = upper_slopes.shape[0] - 1
    size = n_play + 2 * order + 1
    cost = 0.0
    for k in range(n):
        v = 0.0
        previous = 0.0
        for j in range(n_play):
            v += (partial[j] - previous) * plays[k, j]
            previous = partial[j]
        if v >= 0.0:
            segment = 0
            while segment < order and upper_knots[segment + 1] <= v:
                segment += 1
            slope = upper_slopes[segment]
            offset = v - upper_knots[segment]
            prediction = upper_breaks[segment] + offset / slope + sigma
            column0 = n_play
            steps = upper_steps
        else:
            segment = 0
            while segment < order and lower_knots[segment + 1] > v:
                segment += 1
            slope = lower_slopes[segment]
            offset = v - lower_knots[segment]
            prediction = lower_breaks[segment] + offset / slope + sigma
            column0 = n_play + order
            steps = lower_steps
        residual = target[k] - prediction
        residuals[k] = residual
        cost += residual * residual
        if not want_jacobian:
            continue
        for j in range(size):
            jacobian[k, j] = 0.0
        for j in range(n_play):
            following = plays[k, j + 1] if j + 1 < n_play else 0.0
            jacobian[k, j] = (plays[k, j] - following) / slope
        for m in range(1, segment + 1):
            if m == segment:
                jacobian[k, column0 + m - 1] = -offset / (slope * slope)
            else:
                jacobian[k, column0 + m - 1] = -steps[m] / slope
        jacobian[k, size - 1] = 1.0
    return cost


class _Slopes:
    """Layout of the refinement's parameter vector theta (normalized units).

    theta = [P_0..P_N, W'+_1..W'+_L, W'-_1..W'-_L, sigma]; W'±_0 = w'_0 = 1 is fixed.
    """

    def __init__(self, play_order: int, deadzone_order: int, deadzone_thresholds):
        self.n_play = play_order + 1
        self.order = deadzone_order
        self.size = self.n_play + 2 * deadzone_order + 1
        d = np.asarray(deadzone_thresholds)
        # breakpoint increments walking outwards from 0 on each side (negative on the lower side)
        self.upper_steps = np.diff(d[deadzone_order:])
        self.lower_steps = np.diff(d[: deadzone_order + 1][::-1])
        self.upper_breaks = d[deadzone_order:]
        self.lower_breaks = d[: deadzone_order + 1][::-1]
        #: names of theta's entries but sigma: P_i partial sums, W'±_i inverse dead-zone slopes
        self.names = ([f"P_{j}" for j in range(self.n_play)]
                      + [f"W'+_{i}" for i in range(1, deadzone_order + 1)]
                      + [f"W'-_{i}" for i in range(1, deadzone_order + 1)])

    def split(self, theta):
        partial = theta[: self.n_play]
        upper = np.concatenate([[1.0], theta[self.n_play : self.n_play + self.order]])
        lower = np.concatenate([[1.0], theta[self.n_play + self.order : self.size - 1]])
        return partial, upper, lower, theta[-1]

    def knots(self, slopes, steps):
        """v-domain images of the breakpoints on one side: k_0 = 0, k_i = k_{i-1} + W_{i-1} step."""
        return np.concatenate([[0.0], np.cumsum(slopes[:-1] * steps)])

    def normal_equations(self, plays, target, theta, want_gram=True):
        """(cost, J^T J, J^T r) of the output error at theta: a compiled pass for the residuals
        and Jacobian rows, BLAS for the products (``None, None`` for them without want_gram).

        Parameters
        ----------
        plays : (n, N+1) C-contiguous array; target : (n,) array; theta : (size,) array
        """
        partial, upper, lower, sigma = self.split(theta)
        n = target.size
        jacobian = np.empty((n, self.size)) if want_gram else np.empty((1, self.size))
        residuals = np.empty(n)
        cost = _output_error_kernel(
            plays, target, np.ascontiguousarray(partial), upper, lower,
            self.knots(upper, self.upper_steps), self.knots(lower, self.lower_steps),
            self.upper_breaks, self.lower_breaks, self.upper_steps, self.lower_steps,
            float(sigma), want_gram, jacobian, residuals,
        )
        if not want_gram:
            return cost, None, None
        return cost, jacobian.T @ jacobian, jacobian.T @ residuals

    def predict_and_jacobian(self, plays, theta, want_jacobian=True):
        """Normalized prediction x_hat(theta) and d x_hat / d theta.

        Parameters
        ----------
        plays : (n, N+1) array of normalized play outputs.
        theta : (size,) array.
        """
        partial, upper, lower, sigma = self.split(theta)
        weights = np.diff(partial, prepend=0.0)
        v = plays @ weights
        prediction = np.empty_like(v)
        n = v.size
        jac = np.zeros((n, self.size)) if want_jacobian else None
        segment_slope = np.empty_like(v)
        for side, slopes, steps, breaks, column0, is_upper in (
            (v >= 0, upper, self.upper_steps, self.upper_breaks, self.n_play, True),
            (v < 0, lower, self.lower_steps, self.lower_breaks, self.n_play + self.order, False),
        ):
            knots = self.knots(slopes, steps)
            vs = v[side]
            if vs.size == 0:
                continue
            if is_upper:
                segment = np.searchsorted(knots[1:], vs, side="right")
            else:  # knots descend on the lower side
                segment = np.searchsorted(-knots[1:], -vs, side="left")
            slope = slopes[segment]
            offset_from_knot = vs - knots[segment]
            prediction[side] = breaks[segment] + offset_from_knot / slope
            segment_slope[side] = slope
            if want_jacobian:
                rows = np.nonzero(side)[0]
                for m in range(1, self.order + 1):
                    column = np.where(
                        segment == m,
                        -offset_from_knot / slope**2,
                        np.where(segment > m, -steps[m] / slope if m < steps.size else 0.0, 0.0),
                    )
                    jac[rows, column0 + m - 1] = column
        prediction += sigma
        if want_jacobian:
            differences = plays - np.concatenate([plays[:, 1:], np.zeros((n, 1))], axis=1)
            jac[:, : self.n_play] = differences / segment_slope[:, None]
            jac[:, -1] = 1.0
        return prediction, jac

    def hold_unreached(self, plays, theta):
        """Give every dead-zone segment that no sample reaches its inner neighbour's slope.

        Such slopes have no data (zero Jacobian columns), so any value fits equally well; copying
        the neighbour extrapolates the characteristic smoothly instead of leaving an arbitrary
        value. Returns (theta, breakpoints beyond which nothing was reached).
        """
        prediction, _ = self.predict_and_jacobian(plays, theta, want_jacobian=False)
        relative = prediction - theta[-1]
        held = theta.copy()
        unreached = []
        for column0, breaks, beyond in (
            (self.n_play, self.upper_breaks, lambda b: relative.max() <= b),
            (self.n_play + self.order, self.lower_breaks, lambda b: relative.min() >= b),
        ):
            for m in range(1, self.order + 1):
                if beyond(breaks[m]):
                    if not unreached or unreached[-1] != breaks[m]:
                        unreached.append(float(breaks[m]))
                    inner = 1.0 if m == 1 else held[column0 + m - 2]
                    held[column0 + m - 1] = inner
        return held, unreached

    def from_lip(self, play_weights, inverse_weights, sigma):
        """theta from the QP's (p, w') with w'_0 = 1."""
        L = self.order
        upper = np.cumsum(inverse_weights[L:])[1:]
        lower = np.cumsum(inverse_weights[: L + 1][::-1])[1:]
        return np.concatenate([np.cumsum(play_weights), upper, lower, [sigma]])

    def to_weights(self, theta):
        """(p, w') from theta, w' ordered -L..L."""
        partial, upper, lower, sigma = self.split(theta)
        play_weights = np.diff(partial, prepend=0.0)
        L = self.order
        inverse_weights = np.empty(2 * L + 1)
        inverse_weights[L] = 1.0
        inverse_weights[L + 1 :] = np.diff(upper)
        inverse_weights[:L][::-1] = np.diff(lower)
        return play_weights, inverse_weights, sigma


def _gram_factor(gram):
    """R with R^T R = gram (gram symmetric PSD, possibly singular)."""
    eigenvalues, eigenvectors = np.linalg.eigh(0.5 * (gram + gram.T))
    return np.sqrt(np.clip(eigenvalues, 0.0, None))[:, None] * eigenvectors.T


@functools.lru_cache(maxsize=16)
def _linear_in_parameters_qp(play_order, deadzone_order, epsilon):
    """The QP for these orders, built once per process (its data enter only as a parameter)."""
    return _LinearInParametersQP(play_order, deadzone_order, epsilon)


class _LinearInParametersQP:
    """Kuhnen's error model as a cvxpy problem built once and re-solved with new Gram factors."""

    def __init__(self, play_order, deadzone_order, epsilon):
        import cvxpy as cp

        self.cp = cp
        self._lock = threading.Lock()
        n_play = play_order + 1
        L = deadzone_order
        size = n_play + 2 * L + 1 + 1
        self.n_play, self.order, self.size = n_play, L, size
        self.theta = cp.Variable(size)
        self.factor = cp.Parameter((size, size))
        p = self.theta[:n_play]
        w = self.theta[n_play : n_play + 2 * L + 1]
        lower_triangle = np.tril(np.ones((n_play, n_play)))
        slopes_up = np.tril(np.ones((L + 1, L + 1)))
        constraints = [
            lower_triangle @ p >= epsilon,
            lower_triangle @ p <= 1.0 / epsilon,
            w[L] == 1.0,
        ]
        if L > 0:
            upper = slopes_up @ w[L:]
            lower = slopes_up @ w[L::-1]
            constraints += [upper >= epsilon, upper <= 1 / epsilon]
            constraints += [lower >= epsilon, lower <= 1 / epsilon]
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(self.factor @ self.theta)), constraints)

    def solve(self, gram):
        cp = self.cp
        with self._lock:  # one problem object is shared by every caller in the process
            self.factor.value = _gram_factor(gram)
            try:
                self.problem.solve(solver=cp.CLARABEL)
            except cp.error.SolverError as exc:
                raise SolverError(f"the identification QP failed in Clarabel: {exc}") from None
            status = self.problem.status
            value = self.theta.value
            if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or value is None:
                raise SolverError(
                    f"the identification QP was not solved (Clarabel status: {status})"
                )
            value = np.array(value)
        theta = value
        play_weights = theta[: self.n_play]
        inverse_weights = theta[self.n_play : self.n_play + 2 * self.order + 1].copy()
        inverse_weights[self.order] = 1.0
        return play_weights, inverse_weights, float(theta[-1]), status


def _box_step(gram, gradient, scale, mu, low, high):
    """The damped Gauss-Newton step (J^T J + mu D^2) d = J^T r when it lies inside the box
    [low, high] (then it is also the box-constrained minimizer); None when it does not."""
    try:
        step = np.linalg.solve(gram + mu * np.diag(scale**2), gradient)
    except np.linalg.LinAlgError:
        return None
    if np.all(step >= low) and np.all(step <= high) and np.all(np.isfinite(step)):
        return step
    return None


def _bounded_levenberg_marquardt(slopes, plays, target, theta0, lower, upper, max_iterations,
                                 tolerance=_RELATIVE_COST_TOLERANCE):
    """Minimize ||target - x_hat(theta)||^2 inside the box [lower, upper].

    Each step solves min ||J d - r||^2 + mu ||D d||^2 with lower <= theta + d <= upper exactly:
    the unconstrained damped step where it lies in the box, else a bounded least-squares
    problem of parameter size on the Gram factor (BVLS), so no step leaves the invertibility set.

    Returns theta, iterations, converged.
    """
    theta = np.clip(theta0, lower, upper)
    cost, gram, gradient = slopes.normal_equations(plays, target, theta)
    mu = 1e-3
    converged = False
    iteration = 0
    for iteration in range(1, max_iterations + 1):
        scale = np.sqrt(np.maximum(np.diag(gram), 1e-30))
        factor = rhs = None
        improved = False
        while mu < 1e12:
            step = _box_step(gram, gradient, scale, mu, lower - theta, upper - theta)
            if step is None:
                if factor is None:
                    factor = _gram_factor(gram)
                    # c with factor^T c = gradient (least-squares solution on the range)
                    rhs = np.linalg.lstsq(factor.T, gradient, rcond=None)[0]
                system = np.vstack([factor, np.sqrt(mu) * np.diag(scale)])
                step = lsq_linear(
                    system,
                    np.concatenate([rhs, np.zeros(theta.size)]),
                    bounds=(lower - theta, upper - theta),
                    method="bvls",
                ).x
            candidate = theta + step
            new_cost, _, _ = slopes.normal_equations(plays, target, candidate, want_gram=False)
            if new_cost < cost:
                improved = True
                break
            mu *= 4.0
        if not improved:
            converged = True
            break
        reduction = (cost - new_cost) / max(cost, 1e-300)
        theta = candidate
        mu = max(mu / 3.0, 1e-12)
        if reduction < tolerance or np.max(np.abs(step) / (np.abs(theta) + 1e-8)) < 1e-12:
            cost = new_cost
            converged = True
            break
        cost, gram, gradient = slopes.normal_equations(plays, target, theta)
    return theta, iteration, converged


def identify(
    time,
    current,
    displacement,
    settings: IdentificationSettings = IdentificationSettings(),
    progress: Optional[ProgressCallback] = None,
) -> IdentificationResult:
    """Identify an MPIM from a log.

    Parameters
    ----------
    time : (n_samples,) array, s, strictly increasing
    current : (n_samples,) array, input units (e.g. A)
    displacement : (n_samples,) array, output units (e.g. um)
    settings : IdentificationSettings
    progress : callable, optional

    Returns
    -------
    IdentificationResult

    Raises
    ------
    DataError
        Constant input or output, or fewer samples after the warm-up than parameters.
    SolverError
        The QP failed or was infeasible.
    """
    report = progress or (lambda stage, done, total: None)
    time = np.asarray(time, dtype=np.float64)
    current = np.asarray(current, dtype=np.float64)
    displacement = np.asarray(displacement, dtype=np.float64)
    n = current.size
    if not (time.shape == current.shape == displacement.shape) or current.ndim != 1:
        raise DataError("time, current and displacement must be 1-D arrays of the same length")
    warnings = []
    if n == 0:
        raise DataError("the log is empty")
    for name, signal in (("time", time), ("current", current), ("displacement", displacement)):
        if not np.all(np.isfinite(signal)):
            index = int(np.argmax(~np.isfinite(signal)))
            raise DataError(f"the {name} is not finite at sample {index} ({signal[index]})")
    if n > 1 and np.any(np.diff(time) <= 0):
        index = int(np.argmax(np.diff(time) <= 0)) + 1
        raise DataError(f"time does not increase at sample {index}")

    input_offset = (
        0.5 * (current.max() + current.min())
        if settings.input_offset is None
        else settings.input_offset
    )
    if not current.min() <= input_offset <= current.max():
        raise ConfigError(
            f"the input offset {input_offset:g} lies outside the input's range "
            f"[{current.min():g}, {current.max():g}]"
        )
    centred = current - input_offset
    input_scale = float(np.max(np.abs(centred)))
    if np.ptp(current) == 0.0 or input_scale == 0.0:
        raise DataError("the input is constant: there is no hysteresis to identify")

    if settings.play_thresholds is None:
        play_thresholds = default_play_thresholds(settings.play_order, input_scale)
    else:
        play_thresholds = np.array(settings.play_thresholds)
    scaled_thresholds = play_thresholds / input_scale
    normalized_input = centred / input_scale

    warmup, warning = resolve_warmup(time, normalized_input, scaled_thresholds, settings.warmup_s)
    if warning:
        warnings.append(warning)
    fit_rows = slice(warmup, n)
    n_fit = n - warmup
    if n_fit < settings.parameter_count + 1:
        raise DataError(
            f"only {n_fit} samples remain after the {time[min(warmup, n - 1)] - time[0]:g} s "
            f"warm-up, fewer than the {settings.parameter_count + 1} needed for "
            f"{settings.parameter_count} parameters"
        )
    measured = displacement[fit_rows]
    if np.ptp(measured) == 0.0:
        raise DataError("the output is constant after the warm-up: there is nothing to fit")

    output_center = 0.5 * (measured.max() + measured.min())
    output_scale = 0.5 * float(np.ptp(measured))
    if settings.deadzone_thresholds is None:
        inverse_thresholds = default_deadzone_thresholds(settings.deadzone_order, output_scale)
    else:
        inverse_thresholds = np.array(settings.deadzone_thresholds)
    scaled_inverse_thresholds = inverse_thresholds / output_scale
    normalized_output = (displacement - output_center) / output_scale

    report("play operators", 0, 1)
    plays_all, _ = play_bank(normalized_input, scaled_thresholds)
    fit_stride = 1 if settings.max_fit_samples == 0 else max(
        1, int(np.ceil(n_fit / settings.max_fit_samples)))
    fine = (np.ascontiguousarray(plays_all[warmup::fit_stride]),
            np.ascontiguousarray(normalized_output[warmup::fit_stride]))
    coarse_stride = max(1, int(np.ceil(fine[1].size / _MULTISTART_MAX_ROWS)))
    coarse = (np.ascontiguousarray(fine[0][::coarse_stride]), fine[1][::coarse_stride].copy())
    # on the fit subsample: the sign of a correlation needs no million samples
    sampled_input = centred[warmup::fit_stride]
    if np.ptp(sampled_input) > 0:
        correlation = float(np.corrcoef(sampled_input, fine[1])[0, 1])
        if correlation < 0:
            raise DataError(
                f"the output falls as the input rises (correlation {correlation:.2f}), but an "
                "MPIM is increasing: is the sensor's sign flipped? Negate the output column"
            )

    # --- stage 2: linear-in-the-parameters QP, sigma re-centred from its constant term
    qp = _linear_in_parameters_qp(settings.play_order, settings.deadzone_order, settings.epsilon)
    sigma = 0.0
    qp_plays, qp_target = coarse
    ones = np.ones((qp_target.size, 1))
    for recentring in range(_QP_RECENTRING_PASSES):
        report("QP", recentring, _QP_RECENTRING_PASSES)
        features = deadzone_features(qp_target - sigma, scaled_inverse_thresholds)
        regressors = np.hstack([qp_plays, -features, -ones])
        gram = regressors.T @ regressors / qp_target.size
        play_weights, inverse_weights, constant, status = qp.solve(gram)
        sigma -= constant
    report("QP", _QP_RECENTRING_PASSES, _QP_RECENTRING_PASSES)

    slopes = _Slopes(settings.play_order, settings.deadzone_order, scaled_inverse_thresholds)
    theta = slopes.from_lip(play_weights, inverse_weights, sigma)
    lower = np.full(slopes.size, settings.epsilon)
    upper = np.full(slopes.size, 1.0 / settings.epsilon)
    lower[-1], upper[-1] = -np.inf, np.inf
    theta = np.clip(theta, lower, upper)
    if status != "optimal":
        warnings.append(f"the QP was solved only to status {status}")
    theta, _ = slopes.hold_unreached(coarse[0], theta)

    refinement = None
    if settings.refine:
        theta, refinement = _refine(
            slopes, coarse, fine, theta, lower, upper, settings, report
        )
        if not refinement.converged:
            warnings.append(
                f"the refinement stopped at max_iterations = {settings.max_iterations} before "
                "converging"
            )
    theta, unreached = slopes.hold_unreached(fine[0], theta)
    if unreached:
        breaks = ", ".join(f"{output_scale * b:g}" for b in unreached)
        warnings.append(
            f"no sample reaches beyond the dead-zone breakpoint(s) {breaks} (output units "
            "relative to the offset): the slopes there copy their inner neighbour's"
        )
    at_bound = np.isclose(theta[:-1], lower[:-1], rtol=1e-6) | np.isclose(
        theta[:-1], upper[:-1], rtol=1e-6)
    if at_bound.any():
        names = ", ".join(name for name, bound in zip(slopes.names, at_bound) if bound)
        warnings.append(
            f"slope(s) {names} sit at their bound (epsilon = {settings.epsilon:g}, normalized): "
            "the characteristic is nearly flat or steep there, and the compensator's gain reaches "
            "1/epsilon of the nominal"
        )

    play_weights, inverse_weights, sigma = slopes.to_weights(theta)
    inverse_so = Superposition(scaled_inverse_thresholds * output_scale, inverse_weights)
    model = MPIM(
        play=PrandtlIshlinskii(play_thresholds, play_weights * output_scale / input_scale),
        deadzone=inverse_so.inverse(),
        offset=output_center + output_scale * sigma,
        input_offset=input_offset,
    )
    if not model.is_invertible():
        raise SolverError("identification produced a non-invertible model")
    predicted = model.predict(current)
    return IdentificationResult(
        model=model,
        fit=fit_metrics(measured, predicted[fit_rows]),
        predicted=predicted,
        warmup_samples=warmup,
        warmup_s=float(time[warmup] - time[0]) if warmup < n else 0.0,
        solver="CLARABEL",
        status=status,
        refinement=refinement,
        settings=settings,
        warnings=tuple(warnings),
    )


def _refine(slopes, coarse, fine, theta_qp, lower, upper, settings, report):
    """Multi-start output-error refinement; returns (theta, RefinementReport).

    ``coarse`` and ``fine`` are (plays, target) pairs: the starts run on the coarse rows, the
    best is polished on the fine rows (the same arrays when the log is short).
    """
    rng = np.random.default_rng(settings.seed)
    starts = [theta_qp]
    linear = theta_qp.copy()
    linear[slopes.n_play : -1] = 1.0
    starts.append(linear)
    while len(starts) < settings.refine_starts:
        perturbed = theta_qp.copy()
        perturbed[:-1] *= np.exp(rng.normal(scale=0.5, size=theta_qp.size - 1))
        starts.append(perturbed)
    starts = starts[: settings.refine_starts]

    def rms(theta, rows):
        cost, _, _ = slopes.normal_equations(rows[0], rows[1], theta, want_gram=False)
        return float(np.sqrt(cost / rows[1].size))

    polish = fine[1].size != coarse[1].size
    initial_rms = rms(theta_qp, fine)
    total = len(starts) + (1 if polish else 0)

    def screen(start):
        theta, iterations, converged = _bounded_levenberg_marquardt(
            slopes, coarse[0], coarse[1], start, lower, upper,
            min(_SCREEN_ITERATIONS, settings.max_iterations), _RELATIVE_COST_TOLERANCE,
        )
        return rms(theta, coarse), theta, iterations, converged

    # every start is screened for a few iterations on the coarse rows (two at a time: their
    # kernels release the GIL), and only the best goes on to convergence: on the fit rows when
    # the log is long, else on the same rows. The best is chosen in start order, so the result
    # does not depend on which thread finishes first.
    report("refinement", 0, total)
    with ThreadPoolExecutor(max_workers=2) as pool:
        outcomes = []
        for index, outcome in enumerate(pool.map(screen, starts), start=1):
            outcomes.append(outcome)
            report("refinement", index, total)
    best = min(range(len(outcomes)), key=lambda index: outcomes[index][0])
    _, theta, iterations, converged = outcomes[best]
    if not converged:
        rows = fine if polish else coarse
        if polish:
            report("refinement", len(starts), total)
        theta, more, converged = _bounded_levenberg_marquardt(
            slopes, rows[0], rows[1], theta, lower, upper, settings.max_iterations - iterations
            if not polish else settings.max_iterations
        )
        iterations += more
    elif polish:
        report("refinement", len(starts), total)
        theta, more, converged = _bounded_levenberg_marquardt(
            slopes, fine[0], fine[1], theta, lower, upper, settings.max_iterations
        )
        iterations += more
    report("refinement", total, total)
    final_rms = rms(theta, fine)
    kept_qp = final_rms > initial_rms
    if kept_qp:
        theta, final_rms, iterations = theta_qp, initial_rms, 0
    return theta, RefinementReport(
        starts=len(starts),
        samples=int(fine[1].size),
        iterations=iterations,
        initial_rms=initial_rms,
        final_rms=final_rms,
        converged=converged,
        kept_qp_solution=kept_qp,
    )
