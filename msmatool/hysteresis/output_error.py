"""The refinement's machinery: residuals and Jacobians, losses, a bounded Levenberg–Marquardt.

The output-error refinement of docs/design.md §4 ((4.8)–(4.11)), all in the identification's
normalized units.

Two parameter layouts share one compiled residual/Jacobian kernel:

- :class:`SlopeLayout`, thresholds fixed: theta = [P_0..P_N, W'+_1..W'+_L, W'-_1..W'-_L, sigma],
  the play partial sums and the inverse dead-zone slopes (W'±_0 = w'_0 = 1) and the offset;
- :class:`JointLayout`, thresholds free too: theta followed by the threshold increments
  [r_1 - r_0, .., r_N - r_{N-1}, d'_1 - d'_0, .., d'_L - d'_{L-1}, d'_0 - d'_{-1}, ..,
  d'_{-L+1} - d'_{-L}], all positive, so a box on them keeps both orderings.

Every constraint of the model (slopes within [epsilon, 1/epsilon], thresholds ordered) is a box
on these coordinates, and every Levenberg–Marquardt step solves its box-constrained problem
exactly, so no iterate ever leaves the invertible set.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from msmatool.hysteresis._jit import kernel

from msmatool.hysteresis.operators import SampledSignal, play_bank_sensitivity_sampled
from msmatool.hysteresis.thresholds import threshold_increments, thresholds_from_increments

#: the refinement stops when an accepted step lowers the cost by less than this fraction
RELATIVE_COST_TOLERANCE = 1e-9
#: Huber's tuning constant: 95 % efficiency on Gaussian residuals
HUBER_CONSTANT = 1.345
#: median absolute deviation to the standard deviation of a Gaussian
_MAD_TO_SIGMA = 1.482602218505602


@kernel(nogil=True)
def _output_error_kernel(plays, target, partial, upper_slopes, lower_slopes, upper_breaks,
                         lower_breaks, upper_steps, lower_steps, sigma, want_jacobian,
                         play_derivatives, want_thresholds, jacobian, residuals):
    """One pass over the samples: residuals r = target - x_hat and, if asked, the rows of the
    Jacobian d x_hat / d theta (written into ``jacobian``). The knots are
    ``SlopeLayout.knots``' (its cumulative sums' additions, in their order).

    With ``want_thresholds`` the rows continue with d x_hat / d r_1..r_N (from
    ``play_derivatives``, dy_j/dr_j), then d x_hat / d d'_1..d'_L and d'_{-1}..d'_{-L}.
    Same model and slope Jacobian as ``SlopeLayout.predict_and_jacobian`` (the numpy reference
    the tests compare with), without its (n, L) temporaries.
    """
    n, n_play = plays.shape
    order = upper_slopes.shape[0] - 1
    size = n_play + 2 * order + 1
    upper_knots = np.zeros(order + 1)
    lower_knots = np.zeros(order + 1)
    for i in range(order):
        upper_product = upper_slopes[i] * upper_steps[i]
        lower_product = lower_slopes[i] * lower_steps[i]
        # (a cumulative sum starts from its first term, not from 0 + it: the same bits for -0)
        upper_knots[i + 1] = upper_product if i == 0 else upper_knots[i] + upper_product
        lower_knots[i + 1] = lower_product if i == 0 else lower_knots[i] + lower_product
    weights = np.empty(n_play)  # p_j = P_j - P_{j-1}, the same differences for every sample
    previous = 0.0
    for j in range(n_play):
        weights[j] = partial[j] - previous
        previous = partial[j]
    # the columns a row may leave unwritten: the dead-zone slopes' (and thresholds') beyond
    # its segment; the play and sigma columns are always written
    unwritten_from = size + n_play - 1 if want_thresholds else size
    for k in range(n):
        v = 0.0
        for j in range(n_play):
            v += weights[j] * plays[k, j]
        if v >= 0.0:
            segment = 0
            while segment < order and upper_knots[segment + 1] <= v:
                segment += 1
            slopes = upper_slopes
            offset = v - upper_knots[segment]
            prediction = upper_breaks[segment] + offset / slopes[segment] + sigma
            column0 = n_play
            steps = upper_steps
            threshold0 = size + n_play - 1
        else:
            segment = 0
            while segment < order and lower_knots[segment + 1] > v:
                segment += 1
            slopes = lower_slopes
            offset = v - lower_knots[segment]
            prediction = lower_breaks[segment] + offset / slopes[segment] + sigma
            column0 = n_play + order
            steps = lower_steps
            threshold0 = size + n_play - 1 + order
        slope = slopes[segment]
        residuals[k] = target[k] - prediction
        if not want_jacobian:
            continue
        for j in range(n_play, size - 1):
            jacobian[k, j] = 0.0
        for j in range(unwritten_from, jacobian.shape[1]):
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
        if not want_thresholds:
            continue
        for j in range(1, n_play):
            jacobian[k, size + j - 1] = weights[j] * play_derivatives[k, j] / slope
        # breakpoint m of this side: x_hat = d'_s + (v - knot_s) / W_s with
        # knot_s = sum_{i<=s} W_{i-1} (d'_i - d'_{i-1})
        for m in range(1, segment + 1):
            if m == segment:
                jacobian[k, threshold0 + m - 1] = 1.0 - slopes[m - 1] / slope
            else:
                jacobian[k, threshold0 + m - 1] = -(slopes[m - 1] - slopes[m]) / slope


class SlopeLayout:
    """The refinement's parameter vector with the thresholds fixed (normalized units).

    theta = [P_0..P_N, W'+_1..W'+_L, W'-_1..W'-_L, sigma]; W'±_0 = w'_0 = 1 is fixed.

    Parameters
    ----------
    play_order, deadzone_order : int
        N and L.
    deadzone_thresholds : (2L+1,) array
        Inverse dead-zone breakpoints d', ascending, the middle one 0 (normalized output).
    """

    def __init__(self, play_order: int, deadzone_order: int, deadzone_thresholds):
        self.n_play = play_order + 1
        self.order = deadzone_order
        self.size = self.n_play + 2 * deadzone_order + 1
        d = np.asarray(deadzone_thresholds, dtype=np.float64)
        self.deadzone_thresholds = d
        # the breakpoints outwards from 0 on each side, and their increments (np.diff's
        # subtraction; negative on the lower side). A layout is made at every cost evaluation
        # of the threshold search, so this is kept to a few array operations
        self.upper_breaks = np.ascontiguousarray(d[deadzone_order:])
        self.lower_breaks = d[deadzone_order::-1].copy()
        self.upper_steps = self.upper_breaks[1:] - self.upper_breaks[:-1]
        self.lower_steps = self.lower_breaks[1:] - self.lower_breaks[:-1]

    @property
    def names(self) -> list:
        """Names of theta's entries but sigma: P_i partial sums, W'±_i inverse dead-zone
        slopes."""
        return ([f"P_{j}" for j in range(self.n_play)]
                + [f"W'+_{i}" for i in range(1, self.order + 1)]
                + [f"W'-_{i}" for i in range(1, self.order + 1)])

    def bounds(self, epsilon):
        """The box [epsilon, 1/epsilon] on every slope; sigma is free."""
        lower = np.full(self.size, epsilon)
        upper = np.full(self.size, 1.0 / epsilon)
        lower[-1], upper[-1] = -np.inf, np.inf
        return lower, upper

    def split(self, theta):
        n_play, L = self.n_play, self.order
        partial = theta[:n_play]
        upper = np.empty(L + 1)
        lower = np.empty(L + 1)
        upper[0] = lower[0] = 1.0
        upper[1:] = theta[n_play : n_play + L]
        lower[1:] = theta[n_play + L : self.size - 1]
        return partial, upper, lower, theta[self.size - 1]

    def knots(self, slopes, steps):
        """v-domain images of the breakpoints on one side: k_0 = 0, k_i = k_{i-1} + W_{i-1} step."""
        knots = np.empty(slopes.size)
        knots[0] = 0.0
        (slopes[:-1] * steps).cumsum(out=knots[1:])
        return knots

    def residuals(self, plays, target, theta, want_jacobian=True, play_derivatives=None):
        """Residuals target - x_hat(theta) and, if asked, the Jacobian d x_hat / d theta.

        Parameters
        ----------
        plays : (n, N+1) C-contiguous array; target : (n,) array; theta : (size,) array
        play_derivatives : (n, N+1) array, optional
            dy_j/dr_j; when given, the Jacobian gains the N + 2L columns with respect to the
            thresholds r_1..r_N, d'_1..d'_L, d'_{-1}..d'_{-L} (in that order).

        Returns
        -------
        residuals : (n,) array
        jacobian : (n, size) or (n, size + N + 2L) array, or None
        """
        partial, upper, lower, sigma = self.split(theta)
        n = target.size
        with_thresholds = play_derivatives is not None
        columns = self.size + (self.n_play - 1 + 2 * self.order if with_thresholds else 0)
        jacobian = np.empty((n, columns)) if want_jacobian else np.empty((1, columns))
        derivatives = play_derivatives if with_thresholds else np.empty((1, self.n_play))
        residuals = np.empty(n)
        _output_error_kernel(
            plays, target, np.ascontiguousarray(partial), upper, lower,
            self.upper_breaks, self.lower_breaks, self.upper_steps, self.lower_steps,
            float(sigma), want_jacobian, derivatives, with_thresholds, jacobian, residuals,
        )
        return residuals, (jacobian if want_jacobian else None)

    def predict_and_jacobian(self, plays, theta, want_jacobian=True):
        """Normalized prediction x_hat(theta) and d x_hat / d theta, in plain numpy.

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
        relative = prediction - theta[self.size - 1]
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
        L, n_play = self.order, self.n_play
        play_weights = np.asarray(play_weights, dtype=np.float64)
        inverse_weights = np.asarray(inverse_weights, dtype=np.float64)
        # (written into one array: the threshold search makes a theta at every evaluation)
        theta = np.empty(self.size)
        play_weights.cumsum(out=theta[:n_play])
        theta[n_play : n_play + L] = inverse_weights[L:].cumsum()[1:]
        theta[n_play + L : n_play + 2 * L] = inverse_weights[L::-1].cumsum()[1:]
        theta[-1] = sigma
        return theta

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


class JointLayout:
    """Slopes, offset and thresholds together: SlopeLayout's theta, then the positive threshold
    increments (see the module docstring). The plays are recomputed from the input at every
    evaluation, on every sample, and compared on ``rows``.

    Parameters
    ----------
    play_order, deadzone_order : int
    normalized_input : (n_samples,) array
        (i - i_0) / max|i - i_0|.
    rows : slice
        The samples the residuals are taken on (after the warm-up, possibly strided).
    sampled : SampledSignal, optional
        ``normalized_input`` reduced to ``rows`` and its turning points, if already made (the
        plays then run on it: the same outputs, a fraction of the work on a long log).
    """

    def __init__(self, play_order, deadzone_order, normalized_input, rows, sampled=None):
        self.play_order = play_order
        self.order = deadzone_order
        self.input = np.ascontiguousarray(normalized_input, dtype=np.float64)
        self.rows = rows
        self.sampled = SampledSignal(self.input, rows) if sampled is None else sampled
        self.slope_size = play_order + 1 + 2 * deadzone_order + 1
        self.size = self.slope_size + play_order + 2 * deadzone_order

    def pack(self, theta, play_thresholds, deadzone_thresholds):
        """Joint vector from slopes theta and ordered thresholds (r_0 = 0, d'_0 = 0)."""
        return np.concatenate([
            theta, threshold_increments(play_thresholds, deadzone_thresholds, self.order)])

    def unpack(self, joint):
        """(theta, play thresholds, dead-zone thresholds) from a joint vector."""
        play_thresholds, deadzone_thresholds = thresholds_from_increments(
            joint[self.slope_size :], self.play_order, self.order)
        return joint[: self.slope_size].copy(), play_thresholds, deadzone_thresholds

    def bounds(self, epsilon, minimum_gap):
        """Slopes within [epsilon, 1/epsilon]; every threshold increment within
        [minimum_gap, 2] (the normalized input and output span [-1, 1])."""
        lower = np.full(self.size, minimum_gap)
        upper = np.full(self.size, 2.0)
        slopes = SlopeLayout(self.play_order, self.order, np.zeros(2 * self.order + 1))
        lower[: self.slope_size], upper[: self.slope_size] = slopes.bounds(epsilon)
        return lower, upper

    def residuals(self, target, joint, want_jacobian=True, cache: Optional[dict] = None):
        """Residuals on ``rows`` and, if asked, the Jacobian with respect to the joint vector.

        ``cache``, a dict the caller keeps, holds the last point's plays and sensitivities:
        the Levenberg–Marquardt step it accepts is evaluated again with its Jacobian, and the
        plays need not be run twice (the same numbers)."""
        return self._unpacked_residuals(target, self.unpack(joint), want_jacobian, cache)

    def _unpacked_residuals(self, target, unpacked, want_jacobian, cache):
        """:meth:`residuals` at a joint vector already unpacked (:meth:`unpack`)."""
        theta, play_thresholds, deadzone_thresholds = unpacked
        key = np.asarray(play_thresholds, dtype=np.float64).tobytes()
        if cache is not None and cache.get("key") == key:
            plays, derivatives = cache["plays"]
        else:
            plays, derivatives = play_bank_sensitivity_sampled(self.sampled, play_thresholds)
            if cache is not None:
                cache["key"], cache["plays"] = key, (plays, derivatives)
        derivatives = derivatives if want_jacobian else None
        slopes = SlopeLayout(self.play_order, self.order, deadzone_thresholds)
        residuals, jacobian = slopes.residuals(plays, target, theta, want_jacobian, derivatives)
        if not want_jacobian:
            return residuals, None
        _increments_jacobian_kernel(jacobian, self.slope_size, self.play_order, self.order)
        return residuals, jacobian


#: rows of a Jacobian that :func:`_increments_jacobian_kernel` sums together
_INCREMENT_ROWS = 64


@kernel(nogil=True)
def _increments_jacobian_kernel(jacobian, start, play_order, deadzone_order):
    """The threshold columns of a Jacobian (from column ``start``: r_1..r_N, d'_1..d'_L,
    d'_{-1}..d'_{-L}) turned, in place, into the columns of the threshold increments: each
    increment moves every threshold beyond it on its side, so each column gains the sum of the
    columns outwards of it, added from the outermost inwards (the additions of a reversed
    cumsum, in the same order), and the lower side's are negated."""
    n = jacobian.shape[0]
    lower_first = start + play_order + deadzone_order
    # a few rows at a time, column by column: a row's additions depend on each other, the
    # rows' do not (and the rows stay in the cache while their columns are summed)
    for begin in range(0, n, _INCREMENT_ROWS):
        end = min(begin + _INCREMENT_ROWS, n)
        for block in range(3):  # the plays, the upper side, the lower side
            first = start if block == 0 else start + play_order + (block - 1) * deadzone_order
            count = play_order if block == 0 else deadzone_order
            for column in range(first + count - 2, first - 1, -1):
                for k in range(begin, end):
                    jacobian[k, column] += jacobian[k, column + 1]
        for column in range(lower_first, lower_first + deadzone_order):
            for k in range(begin, end):
                jacobian[k, column] *= -1.0


@dataclass(frozen=True)
class Loss:
    """The refinement's loss on the residuals r_k: ``"l2"``, sum r_k^2, or ``"huber"``, with
    r_k^2 inside |r_k| <= ``threshold`` and 2 threshold |r_k| - threshold^2 outside (the same
    value and slope at the threshold, so both losses compare on one scale)."""

    kind: str = "l2"
    threshold: float = np.inf

    def __post_init__(self):
        if self.kind not in ("l2", "huber"):
            raise ValueError(f"loss must be l2 or huber, got {self.kind!r}")

    def cost(self, residuals) -> float:
        if self.kind == "l2" or not np.isfinite(self.threshold):
            return float(residuals @ residuals)
        magnitude = np.abs(residuals)
        inside = magnitude <= self.threshold
        return float(np.sum(np.where(inside, residuals**2,
                                     2.0 * self.threshold * magnitude - self.threshold**2)))

    def normal_equations(self, residuals, jacobian):
        """(cost, J^T W J, J^T W r) with W the loss's weights (1 inside, threshold/|r| outside:
        iteratively reweighted Gauss–Newton for Huber); the products are None without J."""
        cost = self.cost(residuals)
        if jacobian is None:
            return cost, None, None
        weights = self.row_weights(residuals)
        if weights is None:
            return cost, jacobian.T @ jacobian, jacobian.T @ residuals
        weighted = jacobian * weights[:, None]
        return cost, weighted.T @ jacobian, weighted.T @ residuals

    def row_weights(self, residuals) -> Optional[np.ndarray]:
        """W's diagonal at these residuals (1 inside the threshold, threshold/|r| outside), or
        None where every weight is 1 (l2)."""
        if self.kind == "l2" or not np.isfinite(self.threshold):
            return None
        return np.minimum(1.0, self.threshold / np.maximum(np.abs(residuals), 1e-300))


def robust_scale(residuals) -> float:
    """1.4826 median |r - median r|: the residuals' standard deviation, unmoved by outliers."""
    residuals = np.asarray(residuals, dtype=np.float64)
    return float(_MAD_TO_SIGMA * np.median(np.abs(residuals - np.median(residuals))))


def huber_loss(residuals) -> Loss:
    """Huber loss with its threshold at 1.345 robust scales of the given residuals."""
    scale = robust_scale(residuals)
    return Loss("huber", HUBER_CONSTANT * scale if scale > 0 else np.inf)


#: evaluate(theta, want_gram) -> (cost, J^T W J or None, J^T W r or None)
Objective = Callable[[np.ndarray, bool], tuple]


def gram_factor(gram):
    """R with R^T R = gram (gram symmetric PSD, possibly singular)."""
    eigenvalues, eigenvectors = np.linalg.eigh(0.5 * (gram + gram.T))
    return np.sqrt(np.clip(eigenvalues, 0.0, None))[:, None] * eigenvectors.T


def _box_step(damped, gradient, low, high):
    """The damped Gauss-Newton step (J^T J + mu D^2) d = J^T r, ``damped`` the matrix, when it
    lies inside the box [low, high] (then it is also the box-constrained minimizer); None when
    it does not."""
    try:
        step = np.linalg.solve(damped, gradient)
    except np.linalg.LinAlgError:
        return None
    if (step >= low).all() and (step <= high).all() and np.isfinite(step).all():
        return step
    return None


def box_qp(hessian, linear, lower, upper, start, max_iterations):
    """Minimize 1/2 z^T H z + c^T z subject to lower <= z <= upper (H symmetric positive
    semidefinite and c in its range, as for a least-squares problem) by a primal active-set
    method.

    Every step solves the free variables' Newton system (by a Cholesky factorization that
    takes no step along a direction of zero curvature: a PSD matrix's column is then zero, and
    c in the range makes that consistent), stops at the first bound it meets and holds it, and
    when the free variables are at their subspace minimum releases the held bound whose
    multiplier is most negative; it ends, in finitely many steps on a strictly convex
    problem, when the KKT conditions hold to round-off. The threshold search's QP
    (:class:`~msmatool.hysteresis.identification.qp_slope_box.SlopeBoxQP`) and the bounded
    Levenberg–Marquardt steps use it.

    Parameters
    ----------
    hessian : (n, n) array
    linear : (n,) array
    lower, upper : (n,) arrays
        Bounds, +-inf allowed.
    start : (n,) array
        Where the iteration starts (clipped to the box).
    max_iterations : int

    Returns
    -------
    (n,) array, or None when the iteration did not end in ``max_iterations`` steps.
    """
    z = np.clip(np.asarray(start, dtype=np.float64), lower, upper)
    return _box_qp_in_box(hessian, linear, lower, upper, z, max_iterations)


def _box_qp_in_box(hessian, linear, lower, upper, z, max_iterations):
    """:func:`box_qp` from a start ``z`` already in the box (a new array, updated in place):
    its callers here skip the clip."""
    iterations = _box_qp_kernel(np.ascontiguousarray(hessian, dtype=np.float64),
                                np.ascontiguousarray(linear, dtype=np.float64),
                                np.ascontiguousarray(lower, dtype=np.float64),
                                np.ascontiguousarray(upper, dtype=np.float64), z,
                                int(max_iterations))
    return z if iterations >= 0 else None


@kernel(inline="always")
def _gradient_into(hessian, linear, z, out):
    """out = H z + c, the QP's gradient at z."""
    for i in range(out.shape[0]):
        total = linear[i]
        for j in range(out.shape[0]):
            total += hessian[i, j] * z[j]
        out[i] = total


@kernel(inline="always")
def _free_newton_step_into(factor, gradient, index, m, solved, step):
    """step[:m] = the free variables' Newton step, L L^T s = -g_F with L = factor[:m, :m]
    (zero along the zeroed columns); ``solved`` is scratch."""
    for a in range(m):  # L y = -g_F
        total = -gradient[index[a]]
        for p in range(a):
            total -= factor[a, p] * solved[p]
        solved[a] = total / factor[a, a] if factor[a, a] > 0.0 else 0.0
    for a in range(m - 1, -1, -1):  # L^T s = y
        if factor[a, a] == 0.0:
            step[a] = 0.0
            continue
        total = solved[a]
        for p in range(a + 1, m):
            total -= factor[p, a] * step[p]
        step[a] = total / factor[a, a]


@kernel(inline="always")
def _first_bound(step, index, m, z, lower, upper):
    """(alpha, blocking): how far along ``step`` the free variables go before the first bound
    (at most 1), and the position in ``index`` of the variable that meets it (-1: none)."""
    alpha = 1.0
    blocking = -1
    for a in range(m):
        i = index[a]
        if step[a] < 0.0 and lower[i] > -np.inf:
            ratio = (lower[i] - z[i]) / step[a]
        elif step[a] > 0.0 and upper[i] < np.inf:
            ratio = (upper[i] - z[i]) / step[a]
        else:
            continue
        if ratio < alpha:
            alpha = max(ratio, 0.0)
            blocking = a
    return alpha, blocking


@kernel(nogil=True)
def _box_qp_kernel(hessian, linear, lower, upper, z, max_iterations):
    """The active-set iteration of :func:`box_qp` on ``z`` (feasible, updated in place).
    Returns the iterations used, or -1 if ``max_iterations`` did not suffice."""
    n = z.shape[0]
    held = np.zeros(n, dtype=np.int8)  # 0 free, -1 at the lower bound, +1 at the upper
    for i in range(n):
        if z[i] <= lower[i]:
            z[i] = lower[i]
            held[i] = -1
        elif z[i] >= upper[i]:
            z[i] = upper[i]
            held[i] = 1
    scale = 1e-300
    linear_scale = 0.0
    for i in range(n):
        scale = max(scale, abs(hessian[i, i]))
        linear_scale = max(linear_scale, abs(linear[i]))
    pivot_floor = 1e-13 * scale
    gradient = np.empty(n)
    factor = np.zeros((n, n))
    step = np.empty(n)
    solved = np.empty(n)
    index = np.empty(n, dtype=np.int64)
    for iteration in range(max_iterations):
        _gradient_into(hessian, linear, z, gradient)
        m = 0
        for i in range(n):
            if held[i] == 0:
                index[m] = i
                m += 1
        if m > 0:
            # Cholesky of the free variables' Hessian; a pivot at round-off is a direction the
            # data leave free (a PSD matrix's whole column is then zero): no step along it
            for a in range(m):
                for b in range(a + 1):
                    factor[a, b] = hessian[index[a], index[b]]
            for k in range(m):
                pivot = factor[k, k]
                for p in range(k):
                    pivot -= factor[k, p] * factor[k, p]
                if pivot <= pivot_floor:
                    for a in range(k, m):
                        factor[a, k] = 0.0
                    continue
                root = np.sqrt(pivot)
                factor[k, k] = root
                for a in range(k + 1, m):
                    total = factor[a, k]
                    for p in range(k):
                        total -= factor[a, p] * factor[k, p]
                    factor[a, k] = total / root
            _free_newton_step_into(factor, gradient, index, m, solved, step)
            alpha, blocking = _first_bound(step, index, m, z, lower, upper)
            for a in range(m):
                i = index[a]
                z[i] = min(max(z[i] + alpha * step[a], lower[i]), upper[i])
            if blocking >= 0:  # the Newton point lies outside the box: hold the bound met
                i = index[blocking]
                if step[blocking] < 0.0:
                    z[i] = lower[i]
                    held[i] = -1
                else:
                    z[i] = upper[i]
                    held[i] = 1
                continue
            _gradient_into(hessian, linear, z, gradient)
        # the free variables are at their subspace minimum: the held ones' multipliers
        largest = 0.0
        for i in range(n):
            largest = max(largest, abs(z[i]))
        tolerance = 1e-11 * (scale * largest + linear_scale)
        worst = -1
        for i in range(n):
            if held[i] == -1:
                violation = -gradient[i]
            elif held[i] == 1:
                violation = gradient[i]
            else:
                continue
            if violation > tolerance:
                tolerance = violation
                worst = i
        if worst < 0:
            return iteration + 1
        held[worst] = 0
    return -1


#: active-set iterations of a Levenberg–Marquardt step on the box before the damping is raised
_BOX_STEP_ITERATIONS = 200


def bounded_levenberg_marquardt(evaluate: Objective, theta0, lower, upper, max_iterations,
                                tolerance=RELATIVE_COST_TOLERANCE):
    """Minimize a least-squares-like cost inside the box [lower, upper].

    Each step solves min ||J d - r||^2 + mu ||D d||^2 with lower <= theta + d <= upper exactly:
    the unconstrained damped step where it lies in the box, else the box-constrained QP of
    parameter size on the Gram matrix (:func:`box_qp`), so no step leaves the box.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(theta, want_gram)`` -> (cost, J^T W J, J^T W r), the last two None when
        ``want_gram`` is False.
    theta0, lower, upper : (size,) arrays
    max_iterations : int

    Returns
    -------
    theta, iterations, converged
    """
    theta = np.clip(theta0, lower, upper)
    cost, gram, gradient = evaluate(theta, True)
    mu = 1e-3
    converged = False
    iteration = 0
    for iteration in range(1, max_iterations + 1):
        scale = np.sqrt(np.maximum(gram.diagonal(), 1e-30))
        damping = np.diag(scale**2)  # D^2
        low, high = lower - theta, upper - theta
        improved = False
        while mu < 1e12:
            damped = gram + mu * damping
            step = _box_step(damped, gradient, low, high)
            if step is None:
                # the damped step leaves the box: the box-constrained minimizer of
                # d^T (J^T J + mu D^2) d - 2 d^T J^T r, exactly (scipy.optimize's BVLS on the
                # Gram factor gave the same steps, at a quarter of a second to import)
                # (from d = 0, inside the box: theta is)
                step = _box_qp_in_box(damped, -gradient, low, high, np.zeros(theta.size),
                                      _BOX_STEP_ITERATIONS)
                if step is None:
                    mu *= 4.0
                    continue
            candidate = (theta + step).clip(lower, upper)
            new_cost, _, _ = evaluate(candidate, False)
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
        if reduction < tolerance or (np.abs(step) / (np.abs(theta) + 1e-8)).max() < 1e-12:
            cost = new_cost
            converged = True
            break
        cost, gram, gradient = evaluate(theta, True)
    return theta, iteration, converged


def _scaled(residuals, jacobian, row_scale):
    """Residuals and Jacobian rows times ``row_scale`` (a weighted least-squares problem with
    weights row_scale**2); unchanged without one."""
    if row_scale is None:
        return residuals, jacobian
    return residuals * row_scale, (None if jacobian is None else jacobian * row_scale[:, None])


def slope_objective(slopes: SlopeLayout, plays, target, loss: Loss,
                    row_scale: Optional[np.ndarray] = None) -> Objective:
    """The output-error objective over the slopes at fixed thresholds (each row's residual
    times ``row_scale`` when one is given)."""
    def evaluate(theta, want_gram=True):
        residuals, jacobian = slopes.residuals(plays, target, theta, want_gram)
        return loss.normal_equations(*_scaled(residuals, jacobian, row_scale))
    return evaluate


def joint_objective(joint: JointLayout, target, loss: Loss,
                    admissible: Callable = None,
                    row_scale: Optional[np.ndarray] = None) -> Objective:
    """The output-error objective over slopes and thresholds together.

    ``admissible(play_thresholds)``, when given, refuses candidates outside the box too: they
    cost infinity, so the Levenberg–Marquardt step that reaches one is rejected.
    """
    plays = {}  # the last point's plays, for its evaluation with the Jacobian

    def evaluate(theta, want_gram=True):
        unpacked = joint.unpack(theta)
        if admissible is not None and not admissible(unpacked[1]):
            return np.inf, None, None
        residuals, jacobian = joint._unpacked_residuals(target, unpacked, want_gram, plays)
        return loss.normal_equations(*_scaled(residuals, jacobian, row_scale))
    return evaluate
