"""Identification of a temperature family from logs at several temperatures, as one problem.

The family is an :class:`~msmatool.hysteresis.family.MPIMFamily`.

1. **One QP over every log.** The logs are fitted together as for a single model
   (:func:`~msmatool.hysteresis.identification.identify_logs`: each log with its own warm-up
   and play states, the QP and the refinement summed over all of them). This places the shared
   thresholds (uniform, quantile or optimized) and gives the one model every knot starts
   from. That model is only a start: its refinement's starts are screened on the coarse rows
   and the best is kept unpolished, since step 2 polishes every knot on the fit rows anyway
   (polishing one model of every temperature first cost twice the family's own refinement
   and gave the same family).
2. **One refinement over all knots.** Every sample k has a temperature T_k, hence a knot a_k
   below it and a fraction θ_k towards the next (held at the ends), and the family's
   prediction there is the model with the interpolated parameters
   (:mod:`~msmatool.hysteresis.family_knots`),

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
a group of rows at a time (:class:`~msmatool.hysteresis.family_knots.KnotRows`): a row
touches at most two knots' blocks.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from msmatool.errors import ConfigError, DataError
from msmatool.hysteresis.family import MPIMFamily, knot_interpolation, knots_problem
from msmatool.hysteresis.family_knots import FamilyLayout, KnotRows
from msmatool.hysteresis.identification import (
    BANDWIDTH_AUTO, Glitches, IdentificationSettings, PerLogMetrics, ProgressCallback,
    ScreenedStart, at_bound_warning, bandwidth_search_warnings, fit_block, fit_with_problem,
    pooled_fit, rescale_huber, search_lag,
)
from msmatool.hysteresis.lagged import BandwidthSearch
from msmatool.hysteresis.metrics import FitMetrics
from msmatool.hysteresis.mpim import Superposition
from msmatool.hysteresis.output_error import Loss, bounded_levenberg_marquardt
from msmatool.hysteresis.threads import single_blas_thread
from msmatool.warning_texts import warned


@dataclass(frozen=True, eq=False)
class FamilyResult:
    """An identified family with its fit.

    Attributes
    ----------
    model : MPIMFamily
    fit : FitMetrics
        Over every log's samples after its warm-up.
    logs : tuple of PerLogMetrics
        Each log's fit (its prediction at its own temperatures).
    start : ScreenedStart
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
    start: ScreenedStart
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
    logs = list(logs)
    knots, temperatures = _checked_family_inputs(logs, temperatures_c, knots_c, settings,
                                                 smoothness)
    if settings.bandwidth_per_s == BANDWIDTH_AUTO:
        return _identify_family_searching_lag(logs, temperatures_c, knots_c, settings,
                                              smoothness, progress)
    with single_blas_thread():
        # one model fitted to every log, its slopes screened but not polished: the family's
        # refinement polishes every knot from it
        _, start, problem, fitted = fit_with_problem(logs, settings, report, polish=False)
        # what the start's fit says is named as such (its slopes and breakpoints are the
        # family's start, not the family); what the lag says is the family's too; each says
        # what it means and what to do (the family keeps the start's breakpoints)
        warnings = [f"the single model fitted to all the logs first (the family's start): "
                    f"{warning}" for warning in start.warnings] + list(start.lag_warnings)
        knot_samples, lower, fraction = _fitted_rows_at_knots(knots, temperatures, problem)
        # forward coordinates of the start, normalized
        play_weights, inverse_weights, sigma = fitted.slopes.to_weights(fitted.theta)
        forward = Superposition(fitted.deadzone_thresholds, inverse_weights).inverse()
        layout = FamilyLayout(settings.play_order, settings.deadzone_order,
                              forward.thresholds, knots)
        theta0 = layout.start(play_weights, forward.weights, sigma)
        rows = KnotRows.grouped(fitted.fine.plays, problem.fine_target, lower, fraction,
                                problem.fine_row_scale, knots.size)
        loss = fitted.loss if settings.refine else Loss("l2")
        report("family refinement", 0, 1)
        theta, iterations, converged = _refine_knots(layout, rows, theta0, loss, smoothness,
                                                     settings)
        report("family refinement", 1, 1)
    if not converged:
        warnings.append(warned("refinement_stopped", f"the family refinement stopped at "
                               f"max_iterations = {settings.max_iterations} before converging"))
    lower_bounds, upper_bounds = layout.bounds(settings.epsilon)
    slopes = np.isfinite(lower_bounds)  # every entry but the knots' offsets
    bounded = at_bound_warning(np.array(layout.names)[slopes], theta[slopes],
                               lower_bounds[slopes], upper_bounds[slopes], settings.epsilon)
    if bounded:
        warnings.append(bounded)
    family = _family_model(layout, theta, forward, fitted, problem, knots)
    per_log = []
    for log, values in zip(problem.logs, temperatures):
        per_log.append(PerLogMetrics.of(log, log.through_lag(family.predict(log.current,
                                                                            values))))
    fit, glitches = pooled_fit(problem.logs, per_log, problem.fit_stride)
    outside = sum(int(np.count_nonzero(family.outside(temperature)))
                  * (log.n if np.ndim(temperature) == 0 else 1)
                  for temperature, log in zip(temperatures, problem.logs))
    if outside:
        warnings.append(warned("outside_knots", f"{outside} sample(s) lie outside the knots "
                               f"{knots[0]:g} to {knots[-1]:g} °C, where the family is held "
                               "at the nearest knot"))
    return FamilyResult(
        model=family, fit=fit, logs=tuple(per_log),
        start=start, smoothness=float(smoothness), knot_samples=knot_samples,
        iterations=int(iterations), converged=bool(converged), settings=settings,
        warnings=tuple(warnings), glitches=glitches)


def _checked_family_inputs(logs, temperatures_c, knots_c, settings, smoothness) -> tuple:
    """(knots, each log's checked temperature): refuses knots that are not a family's, a
    temperature per log missing, a smoothness that is not a number >= 0, per-log offsets,
    and a knot no sample is near."""
    knots = _checked_knots(knots_c)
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
    return knots, temperatures


def _identify_family_searching_lag(logs, temperatures_c, knots_c, settings, smoothness,
                                   progress) -> FamilyResult:
    """:func:`identify_family` with lambda* searched, scored by whole family fits: one model
    of every temperature would choose the lag that best hides what it misses between them."""
    def fit(checked_logs, bandwidth_per_s):
        family = identify_family(checked_logs, temperatures_c, knots_c,
                                 replace(settings, bandwidth_per_s=bandwidth_per_s),
                                 smoothness)
        return family.fit.rms_error, family

    best, search = search_lag(logs, fit, progress)
    return replace(best, bandwidth_search=search,
                   warnings=best.warnings + bandwidth_search_warnings(search))


def _fitted_rows_at_knots(knots, temperatures, problem) -> tuple:
    """(each knot's share of the fitted rows, each fitted row's knot below, its fraction
    towards the next), the rows those of the prepared problem; refuses a knot no fitted
    sample is near."""
    counts = [len(range(log.n)[log.fine_rows]) for log in problem.logs]
    knot_samples = _knot_shares(
        knots, [temperature if np.ndim(temperature) == 0 else temperature[log.fine_rows]
                for temperature, log in zip(temperatures, problem.logs)],
        counts, "no fitted sample (after the warm-ups)")
    lower, fraction = (np.concatenate(parts) for parts in zip(*(
        _rows_interpolation(knots, temperature, log.fine_rows, count)
        for temperature, log, count in zip(temperatures, problem.logs, counts))))
    return knot_samples, lower, fraction


def _refine_knots(layout, rows, theta0, loss, smoothness, settings) -> tuple:
    """Every knot refined together from ``theta0`` under the smoothness penalty, and under
    Huber's loss again with the threshold re-estimated from the family's own residuals.
    Returns (theta, iterations, converged)."""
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
    return theta, iterations, converged


def _family_model(layout, theta, forward, fitted, problem, knots) -> MPIMFamily:
    """The refined knots as an MPIMFamily in the logs' units (the start's play thresholds and
    forward breakpoints, shared)."""
    scale_in, scale_out = problem.input_scale, problem.output_scale
    knot_models = layout.knot_weights(theta)
    return MPIMFamily(
        temperatures_c=knots,
        play_thresholds=fitted.play_thresholds * scale_in,
        play_weights=[p * scale_out / scale_in for p, _, _ in knot_models],
        deadzone_thresholds=forward.thresholds * scale_out,
        deadzone_weights=[w for _, w, _ in knot_models],
        offsets=[problem.output_center + scale_out * s for _, _, s in knot_models],
        input_offset=problem.input_offset,
    )
