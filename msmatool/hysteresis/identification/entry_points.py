"""The entry points of identification: identify() for one log, identify_logs() for several.

Both run :func:`fit_with_problem`, which prepares the problem
(:mod:`~msmatool.hysteresis.identification.prepared_problem`), runs the stages on it (the
QP, :mod:`~msmatool.hysteresis.identification.qp_weights`; the refinement and the
``optimize`` search, :mod:`~msmatool.hysteresis.identification.refinement`; lambda* searched
by whole fits, :mod:`~msmatool.hysteresis.identification.lag_search`) and makes the result
(:mod:`~msmatool.hysteresis.identification.fitted_result`), keeping the problem and the
fitted candidate for a fit built on them (the temperature family's).
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple, Optional

from msmatool.hysteresis.identification.fit_settings import (
    BANDWIDTH_AUTO, IdentificationSettings, ProgressCallback,
)
from msmatool.hysteresis.identification.fitted_result import (
    identification_result, screened_start,
)
from msmatool.hysteresis.identification.lag_search import bandwidth_search_warnings, search_lag
from msmatool.hysteresis.identification.prepared_problem import PreparedProblem
from msmatool.hysteresis.identification.refinement import (
    FittedCandidate, fit_candidate, search_and_refine,
)
from msmatool.hysteresis.identification.result_types import IdentificationResult, ScreenedStart
from msmatool.hysteresis.threads import single_blas_thread


def identify(
    time,
    current,
    displacement,
    settings: IdentificationSettings = IdentificationSettings(),
    progress: Optional[ProgressCallback] = None,
    warm_starts: tuple = (),
) -> IdentificationResult:
    """Identify an MPIM from a log.

    Parameters
    ----------
    time : (n_samples,) array, s, strictly increasing
    current : (n_samples,) array, input units (e.g. A)
    displacement : (n_samples,) array, output units (e.g. um)
    settings : IdentificationSettings
    progress : callable, optional
    warm_starts : tuple of (play thresholds, inverse dead-zone thresholds)
        Under ``optimize`` without given thresholds, further starts of the threshold search
        beside the two placements, in the log's units (input units; output units relative to
        the offset) and of any orders: each is adapted to N and L
        (:func:`~msmatool.hysteresis.thresholds.adapted_thresholds`) and the search starts
        from the best of them all. ``--orders auto`` passes a neighbouring order's optimized
        thresholds. The warm-up stays the placements' (the fitted samples do not depend on
        the warm starts). Ignored by the other methods.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    DataError
        Constant input or output, a falling output, or (TooFewSamplesError) fewer samples
        after the warm-up than parameters.
    SolverError
        The QP failed or was infeasible.
    """
    return identify_logs([(time, current, displacement)], settings, progress, warm_starts)


def identify_logs(
    logs,
    settings: IdentificationSettings = IdentificationSettings(),
    progress: Optional[ProgressCallback] = None,
    warm_starts: tuple = (),
) -> IdentificationResult:
    """Identify one MPIM from several logs of the same actuator at once.

    Every log keeps its own warm-up and its own initial play state (the plays start from the
    zero state at each log's start and never run across the gap between two logs); the QP
    and the refinement sum over all the logs' fitted rows, each log counting by its samples
    or equally (``settings.log_weighting``), with one offset or one per log
    (``settings.offsets``). One log gives exactly :func:`identify`'s result.

    Parameters
    ----------
    logs : sequence of (time, current, displacement)
        Each a tuple of (n_j,) arrays, s, input units, output units (the same units in all).
    settings, progress, warm_starts
        As for :func:`identify`.

    Returns
    -------
    IdentificationResult
        With ``logs`` listing each log's fit when there are several.
    """
    with single_blas_thread():  # small matrices: BLAS threads cost more than they give
        return fit_with_problem(logs, settings, progress, warm_starts).result


class FitWithProblem(NamedTuple):
    """:func:`fit_with_problem`'s outcome: the result (None for a start, ``polish`` False), or
    the start's record (None otherwise), and what a fit built on it needs (the prepared
    problem, in normalized units, and the fitted candidate)."""

    result: Optional[IdentificationResult]
    start: Optional[ScreenedStart]
    problem: PreparedProblem
    fitted: FittedCandidate


def fit_with_problem(logs, settings: IdentificationSettings,
                     progress: Optional[ProgressCallback], warm_starts: tuple = (),
                     polish: bool = True) -> FitWithProblem:
    """:func:`identify_logs`, keeping the prepared problem and the fitted candidate (the
    temperature family's refinement starts from them, :mod:`msmatool.hysteresis.family_fit`).

    ``polish`` False fits a start for a refinement that follows on the fit rows: the
    refinement's starts are screened on the coarse rows and the best is kept as it is (no
    polish to convergence, no re-estimated Huber threshold), and the model is not evaluated
    on the logs (``result`` None, ``start`` its record). Under ``optimize`` the candidates
    are still polished: they are ranked by their refined fit. A start is fitted at a given
    lag (or none): the lag is searched by whole fits of what is built on it
    (:func:`search_lag`)."""
    if settings.bandwidth_per_s == BANDWIDTH_AUTO:
        if not polish:
            raise ValueError("a start is fitted at a given lag: search the lag by whole fits "
                             "of what is built on it (search_lag)")
        return _fit_searching_bandwidth(list(logs), settings, progress, warm_starts)
    report = progress or (lambda stage, done, total: None)
    problem = PreparedProblem(list(logs), settings, report, warm_starts,
                              polish or settings.threshold_method == "optimize")
    search = None
    if settings.threshold_method == "optimize":
        fitted, search = search_and_refine(problem)
    else:
        fitted = fit_candidate(problem, *problem.starts[0], report)
    if not polish:
        return FitWithProblem(None, screened_start(problem, fitted, search), problem, fitted)
    return FitWithProblem(identification_result(problem, fitted, search), None, problem,
                          fitted)


def _fit_searching_bandwidth(logs, settings, progress, warm_starts) -> FitWithProblem:
    """:func:`fit_with_problem` with lambda* searched (:func:`search_lag`): the best
    candidate's fit, with the search."""
    def fit(checked_logs, bandwidth_per_s):
        fitted = fit_with_problem(checked_logs,
                                  replace(settings, bandwidth_per_s=bandwidth_per_s), None,
                                  warm_starts)
        return fitted.result.fit.rms_error, fitted

    best, search = search_lag(logs, fit, progress)
    result = replace(best.result, bandwidth_search=search,
                     warnings=best.result.warnings + bandwidth_search_warnings(search))
    return FitWithProblem(result, None, best.problem, best.fitted)
