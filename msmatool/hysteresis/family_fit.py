"""Identification of a temperature family (:class:`~msmatool.hysteresis.family.MPIMFamily`)
from logs at several temperatures, as one problem.

1. **One QP over every log.** The logs are fitted together as for a single model
   (:func:`~msmatool.hysteresis.identify.identify_logs`: each log with its own warm-up and
   play states, the QP and the refinement summed over all of them). This places the shared
   thresholds (uniform, quantile or optimized) and gives the one model every knot starts
   from. That model is only a start: its refinement's starts are screened on the coarse rows
   and the best is kept unpolished, since step 2 polishes every knot on the fit rows anyway
   (polishing one model of every temperature first cost twice the family's own refinement
   and gave the same family).
2. **One refinement over all knots.** Every sample k has a temperature T_k, hence a knot a_k
   below it and a fraction θ_k towards the next (held at the ends), and the family's
   prediction there is the model with the interpolated parameters,

       x̂_k = D_{w(T_k)}(p(T_k)ᵀ h_k) + σ(T_k),   q(T_k) = (1 - θ_k) q_{a_k} + θ_k q_{a_k + 1},

   for the knot parameters q_j = [P_0..P_N, W+_1..W+_L, W-_1..W-_L, σ] (play partial sums,
   forward dead-zone slopes with W±_0 = 1, offset) in the identification's normalized units.
   The forward dead-zone breakpoints d are shared by every knot (the start's), so the
   interpolation of the weights is the interpolation of the slopes and the family is an
   MPIMFamily. All knots are refined together by the bounded Levenberg–Marquardt of
   :mod:`~msmatool.hysteresis.output_error`, the box ε <= P_i, W±_i <= 1/ε at every knot
   keeping every knot (hence every interpolated model) invertible, with the penalty

       λ n Σ_{interior knots j} Σ_i (Δ²q_{j,i})²,
       Δ²q_j = (q_{j+1} - q_j) / h_j - (q_j - q_{j-1}) / h_{j-1}

   on the slopes' second divided differences over the knot temperatures normalized to the
   knots' span (h_j = (T_{j+1} - T_j) / (T_K - T_1)), n the fitted rows: ``smoothness`` λ
   compares with the mean squared normalized residual, and a knot with sparse data borrows
   from its neighbours as it grows. Under ``loss = huber`` the threshold is then re-estimated
   from the family's own residuals (the start's came from one model's, widened by every
   temperature's misfit) and the knots refined again, as for one model.

The normal equations are summed from each row's gradient at its interpolated parameters,
a group of rows at a time (:class:`KnotRows`): a row touches at most two knots' blocks.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np

from msmatool.errors import ConfigError, DataError
from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.family import MPIMFamily, knot_interpolation, knots_problem
from msmatool.hysteresis.identify import (
    BANDWIDTH_AUTO, Glitches, IdentificationSettings, LogFit, ProgressCallback, StartFit,
    at_bound_warning, bandwidth_search_warnings, fit_block, fit_logs, pooled_fit,
    rescale_huber, search_lag,
)
from msmatool.hysteresis.lagged import BandwidthSearch
from msmatool.hysteresis.metrics import FitMetrics
from msmatool.hysteresis.mpim import Superposition
from msmatool.hysteresis.output_error import Loss, bounded_levenberg_marquardt
from msmatool.hysteresis.blas import single_blas_thread


@kernel(nogil=True)
def _family_residual_kernel(plays, target, lower, fraction, theta, n_play, order, upper_d,
                            lower_d, want_gradients, gradients, residuals):
    """Residuals target - x̂ of the family at every row and, if asked, each row's d x̂ / d q at
    its interpolated parameters q(T_k) (theta: the K knots' parameter vectors one after the
    other, see the module docstring; the row's Jacobian is (1 - θ_k) and θ_k times it at its
    two knots)."""
    n = plays.shape[0]
    size = n_play + 2 * order + 1
    effective = np.empty(size)
    blended_a, blended_t = -1, 0.0
    for k in range(n):
        a = lower[k]
        t = fraction[k]
        if a != blended_a or t != blended_t:  # rows at one temperature share q(T)
            for i in range(size):
                effective[i] = (1.0 - t) * theta[a * size + i] + t * theta[(a + 1) * size + i]
            blended_a, blended_t = a, t
        v = 0.0
        previous = 0.0
        for j in range(n_play):
            v += (effective[j] - previous) * plays[k, j]
            previous = effective[j]
        if want_gradients:
            for i in range(size):
                gradients[k, i] = 0.0
        if v >= 0.0:
            breaks = upper_d
            column0 = n_play
        else:
            breaks = lower_d
            column0 = n_play + order
        # the piece v lies on: the last breakpoint passed outwards from 0
        segment = 0
        if v >= 0.0:
            while segment < order and breaks[segment + 1] <= v:
                segment += 1
        else:
            while segment < order and breaks[segment + 1] > v:
                segment += 1
        value = 0.0
        for m in range(segment):
            slope_m = 1.0 if m == 0 else effective[column0 + m - 1]
            value += slope_m * (breaks[m + 1] - breaks[m])
            if m > 0 and want_gradients:
                gradients[k, column0 + m - 1] = breaks[m + 1] - breaks[m]
        slope = 1.0 if segment == 0 else effective[column0 + segment - 1]
        value += slope * (v - breaks[segment])
        residuals[k] = target[k] - (value + effective[size - 1])
        if not want_gradients:
            continue
        if segment > 0:
            gradients[k, column0 + segment - 1] = v - breaks[segment]
        for j in range(n_play):
            following = plays[k, j + 1] if j + 1 < n_play else 0.0
            gradients[k, j] = slope * (plays[k, j] - following)
        gradients[k, size - 1] = 1.0


@dataclass(frozen=True, eq=False)
class FamilyLayout:
    """The family refinement's parameters: K knot vectors of [P_0..P_N, W+_1..W+_L,
    W-_1..W-_L, σ] (normalized units), the forward dead-zone breakpoints shared.

    Attributes
    ----------
    play_order, deadzone_order : int
    deadzone_thresholds : (2L+1,) array
        Forward breakpoints d in the (normalized) play-output domain, ascending, d_0 = 0.
    knots_c : (K,) array
        Knot temperatures, °C.
    """

    play_order: int
    deadzone_order: int
    deadzone_thresholds: np.ndarray
    knots_c: np.ndarray
    upper_breaks: np.ndarray = field(init=False)
    lower_breaks: np.ndarray = field(init=False)

    def __post_init__(self):
        d = np.asarray(self.deadzone_thresholds, dtype=np.float64)
        L = self.deadzone_order
        object.__setattr__(self, "upper_breaks", np.ascontiguousarray(d[L:]))
        object.__setattr__(self, "lower_breaks", np.ascontiguousarray(d[: L + 1][::-1]))

    @property
    def names(self) -> list:
        """Names of theta's entries, knot by knot: P_i partial sums, W±_i forward dead-zone
        slopes and the offset σ, each with its knot's temperature."""
        own = ([f"P_{j}" for j in range(self.play_order + 1)]
               + [f"W+_{i}" for i in range(1, self.deadzone_order + 1)]
               + [f"W-_{i}" for i in range(1, self.deadzone_order + 1)] + ["sigma"])
        return [f"{name} at {knot:g} °C" for knot in self.knots_c for name in own]

    @property
    def knot_size(self) -> int:
        return self.play_order + 1 + 2 * self.deadzone_order + 1

    @property
    def size(self) -> int:
        return self.knot_size * self.knots_c.size

    def bounds(self, epsilon: float):
        """Every slope of every knot within [epsilon, 1/epsilon]; the offsets free."""
        lower = np.full(self.knot_size, epsilon)
        upper = np.full(self.knot_size, 1.0 / epsilon)
        lower[-1], upper[-1] = -np.inf, np.inf
        return np.tile(lower, self.knots_c.size), np.tile(upper, self.knots_c.size)

    def residuals(self, rows: "KnotRows", theta, want_gradients=True):
        """Residuals target - x̂ on ``rows`` and, if asked, each row's (knot size,) gradient
        d x̂ / d q at its interpolated parameters (see :class:`KnotRows`)."""
        n = rows.target.size
        gradients = np.empty((n if want_gradients else 1, self.knot_size))
        residuals = np.empty(n)
        _family_residual_kernel(rows.plays, rows.target, rows.lower, rows.fraction,
                                np.ascontiguousarray(theta), self.play_order + 1,
                                self.deadzone_order, self.upper_breaks, self.lower_breaks,
                                want_gradients, gradients, residuals)
        return residuals, (gradients if want_gradients else None)

    def smoothing_matrix(self) -> np.ndarray:
        """D with (D theta) the slopes' second divided differences at the interior knots over
        the normalized knot temperatures (no row for the offsets; empty for K = 2)."""
        knots, size = self.knots_c, self.knot_size
        steps = np.diff(knots) / (knots[-1] - knots[0])
        rows = []
        for j in range(1, knots.size - 1):
            for i in range(size - 1):
                row = np.zeros(self.size)
                row[(j + 1) * size + i] += 1.0 / steps[j]
                row[j * size + i] -= 1.0 / steps[j] + 1.0 / steps[j - 1]
                row[(j - 1) * size + i] += 1.0 / steps[j - 1]
                rows.append(row)
        return np.array(rows).reshape(len(rows), self.size)

    def start(self, play_weights, forward_weights, sigma) -> np.ndarray:
        """theta with every knot at one model (normalized play weights p, forward dead-zone
        weights w with w_0 = 1, offset)."""
        L = self.deadzone_order
        upper = np.cumsum(forward_weights[L:])[1:]
        lower = np.cumsum(forward_weights[: L + 1][::-1])[1:]
        knot = np.concatenate([np.cumsum(play_weights), upper, lower, [sigma]])
        return np.tile(knot, self.knots_c.size)

    def knot_weights(self, theta):
        """Per knot: (play weights p, forward dead-zone weights w ordered -L..L, sigma)."""
        n_play, L, size = self.play_order + 1, self.deadzone_order, self.knot_size
        out = []
        for j in range(self.knots_c.size):
            q = theta[j * size : (j + 1) * size]
            weights = np.empty(2 * L + 1)
            weights[L] = 1.0
            weights[L + 1 :] = np.diff(np.concatenate([[1.0], q[n_play : n_play + L]]))
            weights[:L][::-1] = np.diff(np.concatenate([[1.0], q[n_play + L : size - 1]]))
            out.append((np.diff(q[:n_play], prepend=0.0), weights, float(q[-1])))
        return out


@dataclass(frozen=True, eq=False)
class KnotRows:
    """The refinement's rows, grouped by the knots they weigh on.

    A row at θ_k = 0 or 1 lies on one knot j; its Jacobian is its gradient g_k at knot j and
    zero elsewhere, so it adds g_k g_kᵀ to one (knot size)² block of JᵀWJ. A row strictly
    between knots a and a + 1 adds (1 - θ)² g gᵀ, θ (1 - θ) g gᵀ and θ² g gᵀ to the blocks
    (a, a), (a, a + 1) and (a + 1, a + 1). The rows are sorted so that each group (every row
    on knot j; every row strictly inside interval a) is one contiguous slice, and the normal
    equations are summed a group at a time from the (n, knot size) gradients instead of the
    dense (n, K knot size) Jacobian. The order of the rows does not change the fit.

    Attributes
    ----------
    plays : (n, N+1) array
        The play outputs at the rows (normalized units).
    target : (n,) array
    lower : (n,) int array
        Each row's knot below (a <= K - 2).
    fraction : (n,) array
        θ in [0, 1].
    row_scale : (n,) array or None
        Each row's weight's square root (None: all 1).
    knots : int
        K.
    groups : tuple of (start, end, knot, between)
        The slices: ``between`` False for the rows on knot ``knot``, True for the rows
        strictly between knots ``knot`` and ``knot + 1``.
    """

    plays: np.ndarray
    target: np.ndarray
    lower: np.ndarray
    fraction: np.ndarray
    row_scale: Optional[np.ndarray]
    knots: int
    groups: tuple

    @classmethod
    def grouped(cls, plays, target, lower, fraction, row_scale, knots: int) -> "KnotRows":
        """The rows (each of the arrays in one row order) sorted into their groups."""
        on_knot = np.where(fraction == 0.0, lower, np.where(fraction == 1.0, lower + 1, -1))
        key = np.where(on_knot >= 0, on_knot, knots + lower)
        order = np.argsort(key, kind="stable")
        key = key[order]
        groups = []
        for value in np.unique(key):
            start, end = np.searchsorted(key, [value, value + 1])
            between = bool(value >= knots)
            groups.append((int(start), int(end), int(value - knots if between else value),
                           between))

        def sorted_rows(values):
            return None if values is None else np.ascontiguousarray(values[order])

        return cls(sorted_rows(plays), sorted_rows(target), sorted_rows(lower),
                   sorted_rows(fraction), sorted_rows(row_scale), knots, tuple(groups))

    def weighted(self, residuals) -> np.ndarray:
        """The residuals times each row's ``row_scale``."""
        return residuals if self.row_scale is None else residuals * self.row_scale

    def normal_equations(self, loss: Loss, residuals, gradients, knot_size: int):
        """(cost, JᵀWJ, JᵀWr) of the weighted residuals (each times ``row_scale``), W the
        loss's weights; the products None without ``gradients``."""
        scaled = self.weighted(residuals)
        cost = loss.cost(scaled)
        if gradients is None:
            return cost, None, None
        weights = loss.row_weights(scaled)
        if self.row_scale is not None:
            squared = self.row_scale**2
            weights = squared if weights is None else weights * squared
        size = knot_size * self.knots
        gram = np.zeros((size, size))
        gradient = np.zeros(size)
        for start, end, knot, between in self.groups:
            rows = gradients[start:end]
            rows_w = rows if weights is None else rows * weights[start:end, None]
            r = residuals[start:end]
            here = slice(knot * knot_size, (knot + 1) * knot_size)
            if not between:
                gram[here, here] += rows_w.T @ rows
                gradient[here] += rows_w.T @ r
                continue
            following = slice((knot + 1) * knot_size, (knot + 2) * knot_size)
            theta = self.fraction[start:end, None]
            near, far = rows * (1.0 - theta), rows * theta
            near_w, far_w = rows_w * (1.0 - theta), rows_w * theta
            gram[here, here] += near_w.T @ near
            cross = near_w.T @ far
            gram[here, following] += cross
            gram[following, here] += cross.T
            gram[following, following] += far_w.T @ far
            gradient[here] += near_w.T @ r
            gradient[following] += far_w.T @ r
        return cost, gram, gradient


@dataclass(frozen=True, eq=False)
class FamilyResult:
    """An identified family with its fit.

    Attributes
    ----------
    model : MPIMFamily
    fit : FitMetrics
        Over every log's samples after its warm-up.
    logs : tuple of LogFit
        Each log's fit (its prediction at its own temperatures).
    start : StartFit
        What the fit of one model to all the logs did (the thresholds' and the start's
        source).
    smoothness : float
    knot_samples : (K,) array
        Each knot's share of the fitted rows (sum of the interpolation weights).
    iterations : int
    converged : bool
    settings : IdentificationSettings
        With lambda* the one chosen when it was searched.
    warnings : tuple of str
    glitches : Glitches or None
    bandwidth_search : BandwidthSearch or None
        How lambda* was chosen, when ``bandwidth_per_s`` was "auto": by whole family fits.
    """

    model: MPIMFamily
    fit: FitMetrics
    logs: tuple
    start: StartFit
    smoothness: float
    knot_samples: np.ndarray
    iterations: int
    converged: bool
    settings: IdentificationSettings
    warnings: tuple = ()
    glitches: Optional[Glitches] = None
    bandwidth_search: Optional[BandwidthSearch] = None

    @property
    def warmup_s(self) -> float:
        return self.logs[0].warmup_s

    @property
    def refinement(self):
        """The start's refinement (its starts screened; the family refines the knots)."""
        return self.start.refinement

    @property
    def status(self) -> str:
        return self.start.status

    @property
    def threshold_search(self):
        return self.start.threshold_search

    def fit_dict(self) -> dict:
        """The model file's ``fit`` block."""
        out = fit_block(self.fit, self.warmup_s)
        out["solver"] = "CLARABEL"
        out["status"] = self.start.status
        out["thresholds"] = self.settings.threshold_placement
        if self.settings.refine:
            out["loss"] = self.settings.loss
        if self.start.threshold_search is not None:
            out["threshold_search"] = self.start.threshold_search.to_dict()
        if self.glitches is not None:
            out["glitches"] = self.glitches.to_dict()
        out["family"] = {
            "smoothness": self.smoothness, "iterations": self.iterations,
            "converged": self.converged,
            "knot_samples": [float(value) for value in self.knot_samples],
        }
        out["log_weighting"] = self.settings.log_weighting
        out["logs"] = [entry.to_dict() for entry in self.logs]
        return out


def _checked_knots(knots_c) -> np.ndarray:
    problem = knots_problem(knots_c)
    if problem is not None:
        raise ConfigError(problem)
    return np.asarray(knots_c, dtype=np.float64)


def _checked_temperatures(temperatures, logs) -> list:
    """Each log's temperature, checked: a float where it is one value along the log (given
    so, or a column that does not change), else the (n,) array."""
    out = []
    for index, (temperature, log) in enumerate(zip(temperatures, logs)):
        values = np.asarray(temperature, dtype=np.float64)
        n = np.asarray(log[1]).size
        if values.ndim == 0:
            values = np.full(n, float(values))
        if values.shape != (n,):
            raise DataError(f"log {index + 1}: {values.size} temperatures for {n} samples")
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise DataError(f"log {index + 1}: the temperature is not finite at sample "
                            f"{int(bad[0])} ({values[bad[0]]})")
        constant = n > 0 and bool(np.all(values == values[0]))
        out.append(float(values[0]) if constant else values)
    return out


def _rows_interpolation(knots, temperature, rows: slice, count: int):
    """The knot below and the fraction towards the next at the ``count`` ``rows`` of a log
    whose temperature is ``temperature`` (a float, or one per sample)."""
    if np.ndim(temperature) == 0:
        lower, fraction = knot_interpolation(knots, temperature)
        return np.full(count, lower[0]), np.full(count, fraction[0])
    return knot_interpolation(knots, temperature[rows])


def _knot_shares(knots, temperatures, counts, nothing: str) -> np.ndarray:
    """Each knot's share of the samples (the sum of their interpolation weights), the logs'
    temperatures given as by :func:`_checked_temperatures` with ``counts`` samples each;
    refuses a knot with less than half a sample's weight."""
    shares = np.zeros(knots.size)
    for temperature, count in zip(temperatures, counts):
        lower, fraction = knot_interpolation(knots, temperature)
        weight = float(count) if np.ndim(temperature) == 0 else 1.0
        shares += (np.bincount(lower, weights=weight * (1.0 - fraction), minlength=knots.size)
                   + np.bincount(lower + 1, weights=weight * fraction, minlength=knots.size))
    empty = np.flatnonzero(shares < 0.5)
    if empty.size:
        seen = [temperature for temperature, count in zip(temperatures, counts) if count]
        if not seen:
            raise DataError(f"{nothing} at all: the logs are empty")
        low = min(float(np.min(temperature)) for temperature in seen)
        high = max(float(np.max(temperature)) for temperature in seen)
        raise DataError(f"{nothing} lies near the knot at {knots[empty[0]]:g} °C (the logs' "
                        f"temperatures run from {low:g} to {high:g} °C): choose knots where "
                        "there is data")
    return shares


def identify_family(
    logs,
    temperatures_c,
    knots_c,
    settings: IdentificationSettings = IdentificationSettings(),
    smoothness: float = 0.0,
    progress: Optional[ProgressCallback] = None,
) -> FamilyResult:
    """Identify a temperature family from logs (module docstring).

    Parameters
    ----------
    logs : sequence of (time, current, displacement)
        (n_j,) arrays each: s, input units, output units.
    temperatures_c : sequence of float or (n_j,) arrays
        Each log's temperature, °C: one value, or one per sample.
    knots_c : (K,) array
        Knot temperatures, °C, strictly increasing, K >= 2.
    settings : IdentificationSettings
        As for one model (``offsets`` must be shared: a family's offset moves with the
        knots).
    smoothness : float
        λ >= 0 of the penalty on the slopes' second differences across knots.
    progress : callable, optional

    Raises
    ------
    ConfigError
        Fewer than two knots, knots not increasing, λ < 0, or per-log offsets.
    DataError
        A temperature count or value that does not fit its log, a knot no sample is near.
    """
    report = progress or (lambda stage, done, total: None)
    knots = _checked_knots(knots_c)
    logs = list(logs)
    if len(temperatures_c) != len(logs):
        raise DataError(f"{len(temperatures_c)} temperatures for {len(logs)} logs: give one "
                        "per log")
    if isinstance(smoothness, bool) or not isinstance(smoothness, (int, float)) \
            or not np.isfinite(smoothness) or smoothness < 0:
        raise ConfigError(f"smoothness must be a number >= 0, got {smoothness!r}")
    if settings.offsets != "shared":
        raise ConfigError("a family's offset moves with the temperature: per-log offsets "
                          "(offsets = per-log) do not apply to it")
    temperatures = _checked_temperatures(temperatures_c, logs)
    _knot_shares(knots, temperatures, [np.asarray(log[1]).size for log in logs], "no sample")
    if settings.bandwidth_per_s == BANDWIDTH_AUTO:
        # scored by whole family fits: one model of every temperature would choose the lag
        # that best hides what it misses between them
        def fit(checked_logs, bandwidth_per_s):
            family = identify_family(checked_logs, temperatures_c, knots_c,
                                     replace(settings, bandwidth_per_s=bandwidth_per_s),
                                     smoothness)
            return family.fit.rms_error, family

        best, search = search_lag(logs, fit, progress)
        return replace(best, bandwidth_search=search,
                       warnings=best.warnings + bandwidth_search_warnings(search))
    with single_blas_thread():
        # one model fitted to every log, its slopes screened but not polished: the family's
        # refinement polishes every knot from it
        _, start, problem, fitted = fit_logs(logs, settings, report, polish=False)
        # what the start's fit says is named as such (its slopes and breakpoints are the
        # family's start, not the family); what the lag says is the family's too
        warnings = [f"the single model fitted to all the logs first (the family's start): "
                    f"{warning}" for warning in start.warnings] + list(start.lag_warnings)

        counts = [len(range(log.n)[log.fine_rows]) for log in problem.logs]
        knot_samples = _knot_shares(
            knots, [temperature if np.ndim(temperature) == 0 else temperature[log.fine_rows]
                    for temperature, log in zip(temperatures, problem.logs)],
            counts, "no fitted sample (after the warm-ups)")
        lower, fraction = (np.concatenate(parts) for parts in zip(*(
            _rows_interpolation(knots, temperature, log.fine_rows, count)
            for temperature, log, count in zip(temperatures, problem.logs, counts))))

        # forward coordinates of the start, normalized
        play_weights, inverse_weights, sigma = fitted.slopes.to_weights(fitted.theta)
        forward = Superposition(fitted.deadzone_thresholds, inverse_weights).inverse()
        layout = FamilyLayout(settings.play_order, settings.deadzone_order,
                              forward.thresholds, knots)
        theta0 = layout.start(play_weights, forward.weights, sigma)
        rows = KnotRows.grouped(fitted.fine.plays, problem.fine_target, lower, fraction,
                                problem.fine_row_scale, knots.size)
        loss = fitted.loss if settings.refine else Loss("l2")
        penalty = layout.smoothing_matrix()
        weight = float(smoothness) * rows.target.size
        penalty_gram = weight * (penalty.T @ penalty) if penalty.size else None

        def objective(loss):
            def evaluate(theta, want_gram=True):
                residuals, gradients = layout.residuals(rows, theta, want_gram)
                cost, gram, gradient = rows.normal_equations(loss, residuals, gradients,
                                                             layout.knot_size)
                if penalty_gram is not None:
                    cost += float(theta @ penalty_gram @ theta)
                    if gram is not None:
                        gram = gram + penalty_gram
                        gradient = gradient - penalty_gram @ theta
                return cost, gram, gradient
            return evaluate

        def weighted_residuals(theta):
            return rows.weighted(layout.residuals(rows, theta, False)[0])

        report("family refinement", 0, 1)
        lower_bounds, upper_bounds = layout.bounds(settings.epsilon)
        theta, iterations, converged = bounded_levenberg_marquardt(
            objective(loss), theta0, lower_bounds, upper_bounds, settings.max_iterations)
        if loss.kind == "huber":
            # the start's threshold came from one model's residuals over every temperature,
            # widened by what the family fits: re-estimated from the family's own
            theta, loss, more, rescaled_converged = rescale_huber(
                weighted_residuals, objective, theta, lower_bounds, upper_bounds, loss,
                settings.max_iterations)
            iterations += more
            if rescaled_converged is not None:
                converged = rescaled_converged
        report("family refinement", 1, 1)
    if not converged:
        warnings.append(f"the family refinement stopped at max_iterations = "
                        f"{settings.max_iterations} before converging")
    slopes = np.isfinite(lower_bounds)  # every entry but the knots' offsets
    bounded = at_bound_warning(np.array(layout.names)[slopes], theta[slopes],
                               lower_bounds[slopes], upper_bounds[slopes], settings.epsilon)
    if bounded:
        warnings.append(bounded)

    scale_in, scale_out = problem.input_scale, problem.output_scale
    knot_models = layout.knot_weights(theta)
    family = MPIMFamily(
        temperatures_c=knots,
        play_thresholds=fitted.play_thresholds * scale_in,
        play_weights=[p * scale_out / scale_in for p, _, _ in knot_models],
        deadzone_thresholds=forward.thresholds * scale_out,
        deadzone_weights=[w for _, w, _ in knot_models],
        offsets=[problem.output_center + scale_out * s for _, _, s in knot_models],
        input_offset=problem.input_offset,
    )
    per_log = []
    for log, values in zip(problem.logs, temperatures):
        per_log.append(LogFit.of(log, log.through_lag(family.predict(log.current, values))))
    fit, glitches = pooled_fit(problem.logs, per_log, problem.fit_stride)
    outside = sum(int(np.count_nonzero(family.outside(temperature)))
                  * (log.n if np.ndim(temperature) == 0 else 1)
                  for temperature, log in zip(temperatures, problem.logs))
    if outside:
        warnings.append(f"{outside} sample(s) lie outside the knots {knots[0]:g} to "
                        f"{knots[-1]:g} °C: the family is held at the nearest knot there")
    return FamilyResult(
        model=family, fit=fit, logs=tuple(per_log),
        start=start, smoothness=float(smoothness), knot_samples=knot_samples,
        iterations=int(iterations), converged=bool(converged), settings=settings,
        warnings=tuple(warnings), glitches=glitches)
