"""From a fitted candidate to what the caller gets: the result, or the record of a start.

The result is the model in the log's units with its metrics, glitches and warnings; a start
(the temperature family's) is not evaluated on the logs, only its fit's record is kept.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Optional

import numpy as np

from msmatool.errors import SolverError
from msmatool.hysteresis.identification.glitches import find_glitches
from msmatool.hysteresis.identification.result_types import (
    IdentificationResult, PerLogMetrics, ScreenedStart, ThresholdSearch,
)
from msmatool.hysteresis.metrics import fit_metrics
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition
from msmatool.warning_texts import warned


def identification_result(problem, fitted,
                          search: Optional[ThresholdSearch]) -> IdentificationResult:
    """The identification's result from its prepared problem and its fitted candidate: the
    model in the log's units, its metrics on every sample after the warm-up, the glitches and
    every warning."""
    settings, slopes, status = problem.settings, fitted.slopes, fitted.status
    theta, own_warnings = fitted_warnings(problem, fitted)
    warnings = problem.warnings + own_warnings + problem.lag_warnings()
    refinement = fitted.refinement
    play_weights, inverse_weights, sigma = slopes.to_weights(theta)
    # thresholds the user gave and nothing moved are kept exactly, not rescaled with
    # round-off
    kept = problem.method != "optimize"
    model_play_thresholds = (np.array(settings.play_thresholds)
                             if kept and settings.play_thresholds is not None
                             else fitted.play_thresholds * problem.input_scale)
    model_deadzone_thresholds = (np.array(settings.deadzone_thresholds)
                                 if kept and settings.deadzone_thresholds is not None
                                 else fitted.deadzone_thresholds * problem.output_scale)
    inverse_so = Superposition(model_deadzone_thresholds, inverse_weights)
    model = MPIM(
        play=PrandtlIshlinskii(model_play_thresholds,
                               play_weights * problem.output_scale / problem.input_scale),
        deadzone=inverse_so.inverse(),
        offset=problem.output_center + problem.output_scale * sigma,
        input_offset=problem.input_offset,
    )
    if not model.is_invertible():
        raise SolverError("identification produced a non-invertible model")
    offsets = (problem.output_center + problem.output_scale * (sigma + fitted.offset_shifts)
               + problem.aligned)
    per_log = []
    for log, offset in zip(problem.logs, offsets):
        log_model = replace(model, offset=float(offset)) if problem.per_log_offsets else model
        predicted = log.through_lag(log_model.predict(log.current))
        per_log.append(PerLogMetrics.of(log, predicted,
                                        float(offset) if problem.per_log_offsets else None))
    if len(problem.logs) == 1:
        log, only = problem.logs[0], per_log[0]
        glitches = find_glitches(log.time, log.measured, only.predicted,
                                 start=log.warmup,
                                 scale_rows=slice(log.warmup, log.n, problem.fit_stride))
        return IdentificationResult(
            model=model, fit=only.fit, predicted=only.predicted,
            warmup_samples=only.warmup_samples, warmup_s=only.warmup_s, solver="CLARABEL",
            status=status, refinement=refinement, settings=settings,
            warnings=tuple(warnings), threshold_search=search, glitches=glitches)
    fit, glitches = pooled_fit(problem.logs, per_log, problem.fit_stride)
    return IdentificationResult(
        model=model, fit=fit,
        predicted=np.concatenate([entry.predicted for entry in per_log]),
        warmup_samples=per_log[0].warmup_samples, warmup_s=per_log[0].warmup_s,
        solver="CLARABEL", status=status, refinement=refinement, settings=settings,
        warnings=tuple(warnings), threshold_search=search, glitches=glitches,
        logs=tuple(per_log))


def screened_start(problem, fitted, search: Optional[ThresholdSearch]) -> ScreenedStart:
    """The record of a fit kept as a start (not evaluated on the logs), from its prepared
    problem and its fitted candidate."""
    # (its slopes at their bound are not the model's: what is built on it checks its own)
    _, fit_warnings = fitted_warnings(problem, fitted, at_bound=False)
    return ScreenedStart(problem.settings, fitted.status, fitted.refinement, search,
                         tuple(problem.warnings + fit_warnings), tuple(problem.lag_warnings()))


def fitted_warnings(problem, fitted, at_bound: bool = True) -> tuple:
    """(theta with the slopes no sample reaches held, what the fit has to say about
    itself: the QP's status, refinements stopped early, slopes unreached or, with
    ``at_bound``, at their bound)."""
    settings, warnings = problem.settings, []
    slopes, theta, fine = fitted.slopes, fitted.theta, fitted.fine
    status, refinement = fitted.status, fitted.refinement
    lower, upper = slopes.bounds(settings.epsilon)
    if status != "optimal":
        warnings.append(warned("qp_status", f"the QP was solved only to status {status}"))
    if refinement is not None and not refinement.converged and problem.polish:
        warnings.append(warned(
            "refinement_stopped", f"the refinement stopped at max_iterations = "
            f"{settings.max_iterations} before converging"))
    if not fitted.joint_run[1]:
        warnings.append(warned(
            "refinement_stopped", f"the joint refinement of thresholds and weights stopped "
            f"at max_iterations = {settings.max_iterations} before converging"))
    theta, unreached = slopes.hold_unreached(fine.plays, theta)
    if unreached:
        breaks = ", ".join(f"{problem.output_scale * b:g}" for b in unreached)
        warnings.append(warned(
            "unreached_breakpoints", f"no sample reaches beyond the dead-zone breakpoint(s) "
            f"{breaks} (output units relative to the offset), so the slopes there copy their "
            "inner neighbour's"))
    bounded = at_bound_warning(slopes.names, theta[:-1], lower[:-1], upper[:-1],
                               settings.epsilon)
    if at_bound and bounded:
        warnings.append(bounded)
    return theta, warnings


def at_bound_warning(names, slopes, lower, upper, epsilon: float) -> Optional[str]:
    """The warning for the slopes (named ``names``) that sit at their bound [lower, upper],
    or None."""
    at_bound = np.isclose(slopes, lower, rtol=1e-6) | np.isclose(slopes, upper, rtol=1e-6)
    if not at_bound.any():
        return None
    listed = ", ".join(name for name, bound in zip(names, at_bound) if bound)
    return warned("slopes_at_bound", f"slope(s) {listed} sit at their bound (epsilon = "
                  f"{epsilon:g}, normalized), where the characteristic is nearly flat or steep "
                  "and the compensator's gain reaches 1/epsilon of the nominal")


def pooled_fit(logs, per_log, fit_stride: int) -> tuple:
    """(FitMetrics, Glitches) of several fitted logs: the metrics over all their samples after
    their warm-ups together, the glitches by sample of the logs one after the other (every
    ``fit_stride``-th row sets their scale, as in the fit)."""
    measured = np.concatenate([log.measured[log.warmup:] for log in logs])
    predicted = np.concatenate([entry.predicted[entry.warmup_samples:] for entry in per_log])
    times = np.concatenate([log.time[log.warmup:] for log in logs])
    glitches = find_glitches(times, measured, predicted, start=0,
                             scale_rows=slice(0, measured.size, fit_stride))
    return fit_metrics(measured, predicted), glitches
