"""How good a model is on data it was not fitted to: a second log, or the rest of one log
after a cut; and the choice of the model orders N, L by that validation error.
"""

from __future__ import annotations

import itertools
import threading
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Callable, Optional

import numpy as np

from msmatool.errors import ConfigError, DataError, TooFewSamplesError
from msmatool.hysteresis.blas import search_workers, single_blas_thread
from msmatool.hysteresis.evaluate import evaluate_model
from msmatool.hysteresis.identify import ProgressCallback, identify
from msmatool.hysteresis.metrics import FitMetrics, fit_metrics
from msmatool.hysteresis.mpim import MPIM


#: the split used by ``--orders auto`` when no validation data is given
DEFAULT_ORDERS_SPLIT = 0.7


@dataclass(frozen=True)
class Validation:
    """A model's metrics on held-out samples.

    Attributes
    ----------
    kind : {"log", "split"}
        A second log, or the samples of the fitted log after the cut.
    source : str
        The log's name.
    fit : FitMetrics
    start_s : float
        Time (from the log's first sample) of the first sample compared: the warm-up of a
        second log, or the cut of a split.
    mean_error : float
        Mean of measured - predicted over the samples compared, output units: an offset
        between runs (sensor zero, slow drift) that no rate-independent model predicts, and
        that the adaptive controller's sigma_hat removes online.
    nrmse_without_mean_error_percent : float
        The nrmse once that mean is removed: the part of the error the hysteresis model owns.
    split : float or None
        The fraction fitted, for a split.
    predicted : (n_samples,) array
        The model's prediction of the whole log (output units).
    warning : str or None
        From the automatic warm-up of a second log (its widest play never forgets).
    start_sample : int
        Index of the first sample compared.
    """

    kind: str
    source: str
    fit: FitMetrics
    start_s: float
    mean_error: float
    nrmse_without_mean_error_percent: float
    split: Optional[float] = None
    predicted: np.ndarray = None
    warning: Optional[str] = None
    start_sample: int = 0

    def to_dict(self) -> dict:
        """The model file's ``fit.validation`` block: the fit block's metrics and where they
        come from."""
        out = {"kind": self.kind, "source": self.source, "samples": self.fit.samples,
               "start_s": self.start_s}
        if self.split is not None:
            out["split"] = self.split
        out.update({k: v for k, v in self.fit.to_dict().items() if k != "samples"})
        out["mean_error"] = self.mean_error
        out["nrmse_without_mean_error_percent"] = self.nrmse_without_mean_error_percent
        return out


def _offset_diagnostics(measured, predicted):
    """(mean error, nrmse in % of range without it) of a comparison."""
    error = np.asarray(measured) - np.asarray(predicted)
    output_range = float(np.ptp(measured))
    return float(error.mean()), float(100.0 * np.std(error) / output_range)


def split_sample(time, fraction: float) -> int:
    """Index of the first validation sample when the first ``fraction`` of a log is fitted
    (by time, so a log with gaps splits where a user expects).

    Raises
    ------
    ConfigError
        ``fraction`` outside (0, 1).
    DataError
        Either part would be empty.
    """
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not (
            0.0 < fraction < 1.0):
        raise ConfigError(f"the split must be a fraction in (0, 1), got {fraction!r}")
    time = np.asarray(time, dtype=np.float64)
    cut = int(np.searchsorted(time - time[0], fraction * (time[-1] - time[0])))
    if cut < 1 or cut >= time.size:
        raise DataError(f"a split at {fraction:g} leaves no sample on one side of the cut")
    return cut


def validate_split(model: MPIM, time, current, displacement, cut: int, source: str,
                   fraction: float) -> Validation:
    """Metrics on the samples from ``cut`` on; the model runs from the log's start, so its
    play state is carried across the cut (the validation part needs no warm-up)."""
    displacement = np.asarray(displacement, dtype=np.float64)
    predicted = model.predict(current)
    if np.ptp(displacement[cut:]) == 0.0:
        raise DataError(f"{source}: the measured output is constant after the cut: the "
                        "validation metrics relative to its range are undefined")
    mean_error, without_mean = _offset_diagnostics(displacement[cut:], predicted[cut:])
    return Validation(kind="split", source=source,
                      fit=fit_metrics(displacement[cut:], predicted[cut:]),
                      start_s=float(time[cut] - time[0]), mean_error=mean_error,
                      nrmse_without_mean_error_percent=without_mean,
                      split=float(fraction), predicted=predicted, start_sample=cut)


def validate_log(model: MPIM, time, current, displacement, source: str,
                 warmup_s: Optional[float]) -> Validation:
    """Metrics on a second log after its warm-up (its initial state is unknown), the same
    evaluation as ``predict``."""
    try:
        evaluation = evaluate_model(model, time, current, displacement, warmup_s=warmup_s)
    except DataError as exc:
        raise DataError(f"{source}: {exc}") from None
    compared = slice(evaluation.warmup_samples, None)
    mean_error, without_mean = _offset_diagnostics(np.asarray(displacement)[compared],
                                                   evaluation.predicted[compared])
    return Validation(kind="log", source=source, fit=evaluation.fit,
                      start_s=evaluation.warmup_s, mean_error=mean_error,
                      nrmse_without_mean_error_percent=without_mean,
                      predicted=evaluation.predicted, warning=evaluation.warning,
                      start_sample=evaluation.warmup_samples)


@dataclass(frozen=True)
class OrderCandidate:
    """One (N, L) tried by :func:`select_orders` and its score (lower is better)."""

    play_order: int
    deadzone_order: int
    parameters: int
    fit_nrmse_percent: float
    validation_nrmse_percent: float
    score: float

    def to_dict(self) -> dict:
        return {"play_order": self.play_order, "deadzone_order": self.deadzone_order,
                "parameters": self.parameters, "fit_nrmse_percent": self.fit_nrmse_percent,
                "validation_nrmse_percent": self.validation_nrmse_percent, "score": self.score}


@dataclass(frozen=True, eq=False)
class OrderSelection:
    """The candidates tried, in order, and the chosen one with its identification and
    validation.

    Attributes
    ----------
    candidates : tuple of OrderCandidate
    chosen : int
        Index into ``candidates``.
    penalty : float
    result : IdentificationResult
        Of the chosen orders.
    validation : Validation
    skipped : tuple of (N, L, reason)
        Orders with more parameters than the log has samples.
    """

    candidates: tuple
    chosen: int
    penalty: float
    result: object
    validation: Validation
    skipped: tuple = ()

    def to_dict(self) -> dict:
        chosen = self.candidates[self.chosen]
        return {"penalty_per_parameter": self.penalty,
                "chosen": {"play_order": chosen.play_order,
                           "deadzone_order": chosen.deadzone_order},
                "candidates": [c.to_dict() for c in self.candidates],
                "skipped": [{"play_order": N, "deadzone_order": L, "reason": reason}
                            for N, L, reason in self.skipped]}

    def table(self) -> str:
        """The candidates as a text table, the chosen one marked, then the skipped orders."""
        lines = ["   N   L  params   fit nrmse %  validation nrmse %       score"]
        for index, c in enumerate(self.candidates):
            mark = "  <- chosen" if index == self.chosen else ""
            lines.append(f"{c.play_order:4d}{c.deadzone_order:4d}{c.parameters:8d} "
                         f"{c.fit_nrmse_percent:13.3f} {c.validation_nrmse_percent:19.3f} "
                         f"{c.score:11.4f}{mark}")
        lines += [f"{N:4d}{L:4d}  skipped: {reason}" for N, L, reason in self.skipped]
        return "\n".join(lines)


def order_score(validation_nrmse_percent: float, parameters: int, penalty: float) -> float:
    """validation nrmse (%) x (1 + penalty x parameters): each parameter must buy a relative
    improvement of ``penalty`` to be worth keeping."""
    return validation_nrmse_percent * (1.0 + penalty * parameters)


#: the jobs of the select_orders calls running in this process, by key: a worker process forked
#: from it finds its job here (the validation callable need not be picklable)
_JOBS = {}
_job_keys = itertools.count()
_jobs_lock = threading.Lock()


def _order_candidate(key, pair):
    """Identify and validate one (N, L) of a :func:`select_orders` job: (settings, result,
    validation, None), or (settings, None, None, reason) for orders with too few samples."""
    fit_log, validate, settings = _JOBS[key]
    N, L = pair
    candidate_settings = replace(settings, play_order=N, deadzone_order=L,
                                 play_thresholds=None, deadzone_thresholds=None)
    try:
        result = identify(*fit_log, candidate_settings)
    except TooFewSamplesError as exc:  # not a candidate; any other error is the log's
        return candidate_settings, None, None, str(exc)
    return candidate_settings, result, validate(result.model), None


def _warm_kernels():
    """Load the compiled kernels' cache (numba's first load costs a few tenths of a second)
    before worker processes are forked, so that each inherits them loaded."""
    from msmatool.hysteresis.identify import _scan_log

    signal = np.zeros(2)
    _scan_log(signal, signal, signal)


def _worker_pool(workers: int):
    """Worker processes forked from this one where the platform forks (each candidate is
    independent, and processes do not share a GIL), else threads (the compiled kernels and
    Clarabel release the GIL)."""
    import multiprocessing  # only --orders auto needs it
    import signal
    from concurrent.futures import ProcessPoolExecutor

    if workers > 1 and "fork" in multiprocessing.get_all_start_methods():
        _warm_kernels()
        # Ctrl-C is the parent's to handle (it cancels what has not started and waits for
        # the candidates running); the workers would only print tracebacks
        return ProcessPoolExecutor(max_workers=workers,
                                   mp_context=multiprocessing.get_context("fork"),
                                   initializer=signal.signal,
                                   initargs=(signal.SIGINT, signal.SIG_IGN))
    return ThreadPoolExecutor(max_workers=workers)


def select_orders(fit_log, validate: Callable, settings, play_orders, deadzone_orders,
                  penalty: float, progress: Optional[ProgressCallback] = None,
                  workers: Optional[int] = None) -> OrderSelection:
    """Identify a model for every (N, L) and keep the best by :func:`order_score`.

    The candidates are identified and validated side by side on ``workers`` processes forked
    from this one (threads where the platform does not fork) and ranked in candidate order,
    so the result does not depend on the number of workers.

    Parameters
    ----------
    fit_log : (time, current, displacement) arrays the models are identified on
    validate : callable
        validate(model) -> Validation on the held-out data; called in the workers (it need
        not be picklable: forked workers inherit it).
    settings : IdentificationSettings
        Everything but the orders (given thresholds are dropped: their count fixes the orders).
    play_orders, deadzone_orders : sequences of int
        The candidate N and L values.
    penalty : float, >= 0
        Relative cost of one parameter in the score.
    workers : int, optional
        Workers; default one per core (see :func:`~msmatool.hysteresis.blas.search_workers`);
        1 runs the candidates one after the other.

    Raises
    ------
    ConfigError
        No candidate, or a negative penalty.
    """
    pairs = [(int(N), int(L)) for N in play_orders for L in deadzone_orders]
    if not pairs:
        raise ConfigError("the order bounds leave no candidate (N, L) to try")
    if not (np.isfinite(penalty) and penalty >= 0):
        raise ConfigError(f"the order penalty must be >= 0, got {penalty}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    report = progress or (lambda stage, done, total: None)
    candidates, skipped, best = [], [], None  # only the best result is kept (they hold arrays)
    threads = workers or search_workers(len(pairs))
    with _jobs_lock:
        key = next(_job_keys)
        _JOBS[key] = (fit_log, validate, settings)
    try:
        with single_blas_thread(), _worker_pool(threads) as pool:
            best = _rank_candidates(pool, key, pairs, threads, penalty, report, candidates,
                                    skipped)
    finally:
        with _jobs_lock:
            del _JOBS[key]
    report("orders", len(pairs), len(pairs))
    if best is None:
        raise DataError(f"no candidate order fits this log: {skipped[0][2]}")
    chosen, result, validation = best
    return OrderSelection(candidates=tuple(candidates), chosen=chosen, penalty=float(penalty),
                          result=result, validation=validation, skipped=tuple(skipped))


def _rank_candidates(pool, key, pairs, workers, penalty, report, candidates, skipped):
    """Run every candidate on ``pool`` and rank them in candidate order (appending to
    ``candidates`` and ``skipped``); returns (index, result, validation) of the best."""
    best = None
    # at most two candidates per worker are in flight, so that few results are held
    ahead = iter(pairs)
    pending = deque()

    def submit():
        pair = next(ahead, None)
        if pair is not None:
            pending.append((pair, pool.submit(_order_candidate, key, pair)))

    for _ in range(2 * workers):
        submit()
    index = 0
    try:
        while pending:
            report("orders", index, len(pairs))
            (N, L), future = pending.popleft()
            candidate_settings, result, validation, reason = future.result()
            submit()
            index += 1
            if result is None:
                skipped.append((N, L, reason))
                continue
            parameters = candidate_settings.parameter_count
            candidates.append(OrderCandidate(
                play_order=N, deadzone_order=L, parameters=parameters,
                fit_nrmse_percent=result.fit.nrmse_percent,
                validation_nrmse_percent=validation.fit.nrmse_percent,
                score=order_score(validation.fit.nrmse_percent, parameters, penalty)))
            if best is None or candidates[-1].score < candidates[best[0]].score:
                best = (len(candidates) - 1, result, validation)
    except BaseException:  # an error, or Ctrl-C: stop the workers, whatever they were doing
        for _, future in pending:
            future.cancel()
        # an interrupt can leave a process pool's queues half-written, and its shutdown then
        # waits for ever on workers that never get their stop message
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        raise
    return best
