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
from msmatool.hysteresis.threads import search_workers, single_blas_thread
from msmatool.hysteresis.evaluate import evaluate_model, predicted_displacement, resolve_warmup
from msmatool.hysteresis.identification import ProgressCallback, identify_logs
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
    parts: tuple = ()

    def to_dict(self) -> dict:
        """The model file's ``fit.validation`` block: the fit block's metrics and where they
        come from (with several logs, each one's block in ``logs``)."""
        out = {"kind": self.kind, "source": self.source, "samples": self.fit.samples,
               "start_s": self.start_s}
        if self.split is not None:
            out["split"] = self.split
        out.update({k: v for k, v in self.fit.to_dict().items() if k != "samples"})
        out["mean_error"] = self.mean_error
        out["nrmse_without_mean_error_percent"] = self.nrmse_without_mean_error_percent
        if self.parts:
            out["logs"] = [part.to_dict() for part in self.parts]
        return out


def combined_validation(parts) -> Validation:
    """Several validation logs as one: the metrics over all their compared samples together
    (what ``--orders auto`` scores), each log's own in ``parts``.

    Parameters
    ----------
    parts : sequence of Validation, each with its ``predicted`` and the measured output in
        ``measured`` order: (Validation, measured (n,) array) pairs.
    """
    validations = [part for part, _ in parts]
    measured = np.concatenate([values[part.start_sample:] for part, values in parts])
    predicted = np.concatenate([part.predicted[part.start_sample:] for part, _ in parts])
    mean_error, without_mean = _offset_diagnostics(measured, predicted)
    warnings = [f"{part.source}: {part.warning}" for part in validations if part.warning]
    return Validation(kind="logs", source=", ".join(part.source for part in validations),
                      fit=fit_metrics(measured, predicted), start_s=validations[0].start_s,
                      mean_error=mean_error, nrmse_without_mean_error_percent=without_mean,
                      warning="; ".join(warnings) or None, parts=tuple(validations))


def _offset_diagnostics(measured, predicted):
    """(mean error, nrmse in % of range without it) of a comparison."""
    error = np.asarray(measured) - np.asarray(predicted)
    output_range = float(np.ptp(measured))
    # errors beyond 1e154 overflow when squared: the result is then not finite, and the
    # caller refuses it in one line (as it refuses the fit metrics), without numpy's warning
    with np.errstate(over="ignore", invalid="ignore"):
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
                   fraction: float, bandwidth_per_s: Optional[float] = None) -> Validation:
    """Metrics on the samples from ``cut`` on; the model runs from the log's start, so its
    play state is carried across the cut (the validation part needs no warm-up). With
    ``bandwidth_per_s`` its lag is restarted at the measured displacement before the cut (the
    lag's state is the displacement, which the split may use as any prediction does)."""
    displacement = np.asarray(displacement, dtype=np.float64)
    predicted = predicted_displacement(model, np.asarray(time, dtype=np.float64), current,
                                       bandwidth_per_s, measured=displacement, first_scored=cut)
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
                 warmup_s: Optional[float], bandwidth_per_s: Optional[float] = None
                 ) -> Validation:
    """Metrics on a second log after its warm-up (its initial state is unknown), the same
    evaluation as ``predict`` (through the lag the model was identified through, with
    ``bandwidth_per_s``)."""
    try:
        evaluation = evaluate_model(model, time, current, displacement, warmup_s=warmup_s,
                                    bandwidth_per_s=bandwidth_per_s)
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


def validate_family_log(family, time, current, displacement, temperature_c, source: str,
                        warmup_s: Optional[float], bandwidth_per_s: Optional[float] = None
                        ) -> Validation:
    """A temperature family's metrics on a second log at that log's own temperatures, after
    its warm-up (automatic: until the family's plays have forgotten their initial state).

    Parameters
    ----------
    family : MPIMFamily
    time, current, displacement, temperature_c : (n_samples,) arrays (s, input units,
        output units, °C)
    bandwidth_per_s : float, optional
        lambda* of the lag the family was identified through, 1/s.
    """
    time = np.asarray(time, dtype=np.float64)
    centred = np.asarray(current, dtype=np.float64) - family.input_offset
    start, warning = resolve_warmup(time, centred, family.play_thresholds, warmup_s)
    if start >= time.size:
        raise DataError(f"{source}: no sample remains after the {warmup_s:g} s warm-up")
    measured = np.asarray(displacement, dtype=np.float64)
    predicted = predicted_displacement(family, time, current, bandwidth_per_s, temperature_c,
                                       measured=measured, first_scored=start)
    mean_error, without_mean = _offset_diagnostics(measured[start:], predicted[start:])
    return Validation(kind="log", source=source,
                      fit=fit_metrics(measured[start:], predicted[start:]),
                      start_s=float(time[start] - time[0]), mean_error=mean_error,
                      nrmse_without_mean_error_percent=without_mean, predicted=predicted,
                      warning=warning, start_sample=start)


@dataclass(frozen=True, eq=False)
class SplitValidation:
    """:func:`validate_split` on one log as a picklable callable: validate(model) ->
    Validation on the samples from ``cut`` on (what ``--split`` and ``--orders auto`` use)."""

    time: np.ndarray
    current: np.ndarray
    displacement: np.ndarray
    cut: int
    source: str
    fraction: float
    bandwidth_per_s: Optional[float] = None

    def __call__(self, model: MPIM) -> Validation:
        return validate_split(model, self.time, self.current, self.displacement, self.cut,
                              self.source, self.fraction, self.bandwidth_per_s)

    def with_lag(self, bandwidth_per_s: Optional[float]) -> "SplitValidation":
        """The same validation of a model identified through a lag of this lambda*."""
        return replace(self, bandwidth_per_s=bandwidth_per_s)


@dataclass(frozen=True, eq=False)
class LogsValidation:
    """Several :class:`LogValidation` as one picklable callable: validate(model) -> their
    :func:`combined_validation`."""

    logs: tuple

    def __call__(self, model: MPIM) -> Validation:
        return combined_validation([(log(model), log.displacement) for log in self.logs])

    def with_lag(self, bandwidth_per_s: Optional[float]) -> "LogsValidation":
        """The same validation of a model identified through a lag of this lambda*."""
        return LogsValidation(tuple(log.with_lag(bandwidth_per_s) for log in self.logs))


@dataclass(frozen=True, eq=False)
class LogValidation:
    """:func:`validate_log` on a second log as a picklable callable: validate(model) ->
    Validation after that log's warm-up (``--validate LOG2``)."""

    time: np.ndarray
    current: np.ndarray
    displacement: np.ndarray
    source: str
    warmup_s: Optional[float]
    bandwidth_per_s: Optional[float] = None

    def __call__(self, model: MPIM) -> Validation:
        return validate_log(model, self.time, self.current, self.displacement, self.source,
                            self.warmup_s, self.bandwidth_per_s)

    def with_lag(self, bandwidth_per_s: Optional[float]) -> "LogValidation":
        """The same validation of a model identified through a lag of this lambda*."""
        return replace(self, bandwidth_per_s=bandwidth_per_s)


@dataclass(frozen=True)
class OrderCandidate:
    """One (N, L) tried by :func:`select_orders` and its score (lower is better).

    ``screened`` marks a candidate of ``--thresholds optimize`` rejected early: its numbers are
    those of its screening fit (uniform thresholds; ``parameters`` that fit's), whose score
    showed the optimized thresholds could not win (see :func:`select_orders`)."""

    play_order: int
    deadzone_order: int
    parameters: int
    fit_nrmse_percent: float
    validation_nrmse_percent: float
    score: float
    screened: bool = False

    def to_dict(self) -> dict:
        out = {"play_order": self.play_order, "deadzone_order": self.deadzone_order,
               "parameters": self.parameters, "fit_nrmse_percent": self.fit_nrmse_percent,
               "validation_nrmse_percent": self.validation_nrmse_percent, "score": self.score}
        if self.screened:
            out["screened"] = True
        return out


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
            if c.screened:
                mark = "  (screened: uniform thresholds, not optimized)"
            lines.append(f"{c.play_order:4d}{c.deadzone_order:4d}{c.parameters:8d} "
                         f"{c.fit_nrmse_percent:13.3f} {c.validation_nrmse_percent:19.3f} "
                         f"{c.score:11.4f}{mark}")
        lines += [f"{N:4d}{L:4d}  skipped: {reason}" for N, L, reason in self.skipped]
        return "\n".join(lines)


def order_score(validation_nrmse_percent: float, parameters: int, penalty: float) -> float:
    """validation nrmse (%) x (1 + penalty x parameters): each parameter must buy a relative
    improvement of ``penalty`` to be worth keeping."""
    return validation_nrmse_percent * (1.0 + penalty * parameters)


#: the early rejection's assumption (a heuristic, not a proven bound): optimizing a candidate's
#: thresholds leaves its validation nrmse at no less than this fraction of its screening fit's
#: (uniform thresholds, refined). Measured: at least 0.61 on the 84 candidates of the shared
#: piezo log and 0.73 on those of the demo log
SCREEN_IMPROVEMENT_BOUND = 0.5
#: how far the optimization of ``--thresholds optimize`` candidates runs ahead of its results:
#: the candidate at position p of the queue is decided (optimized or rejected, and its warm
#: start) on the results of positions before p - OPTIMIZE_LAG only, so that the decisions, and
#: the result, do not depend on the number of workers or on which finished first
OPTIMIZE_LAG = 4


@dataclass(frozen=True, eq=False)
class OrderJob:
    """What every candidate of one :func:`select_orders` call shares (picklable when
    ``validate`` is, as :class:`SplitValidation` and :class:`LogValidation` are).

    Attributes
    ----------
    fit_log : (time, current, displacement) arrays the models are identified on, or a list
        of such tuples (several logs fitted as one, :func:`identify_logs`)
    validate : callable
        validate(model) -> Validation.
    settings : IdentificationSettings
        Everything but the orders.
    """

    fit_log: object
    validate: Callable
    settings: object


@dataclass(frozen=True, eq=False)
class OrderTask:
    """One candidate fit: :func:`evaluate_order_candidate`'s argument.

    Attributes
    ----------
    job : OrderJob or int
        The shared data, or the key of a job registered in this process (worker processes
        forked from it find it there, and the validation callable need not be picklable).
    play_order, deadzone_order : int
    threshold_method : str
        ``uniform`` for the screening fit of an ``optimize`` search, else the settings' own.
    warm_start : (play thresholds, inverse dead-zone thresholds) or None
        A neighbouring order's optimized thresholds (log units), a further start of the
        threshold search.
    """

    job: object
    play_order: int
    deadzone_order: int
    threshold_method: str
    warm_start: Optional[tuple] = None


@dataclass(frozen=True, eq=False)
class OrderOutcome:
    """What :func:`evaluate_order_candidate` returns: the candidate's settings, its result and
    validation, or (result None) why it was skipped."""

    play_order: int
    deadzone_order: int
    settings: object
    result: object
    validation: Optional[Validation]
    reason: Optional[str] = None

    @property
    def parameters(self) -> int:
        return self.settings.parameter_count


#: the jobs of the select_orders calls running in this process, by key: a worker process forked
#: from it finds its job here (the validation callable need not be picklable)
_JOBS = {}
_job_keys = itertools.count()
_jobs_lock = threading.Lock()


def evaluate_order_candidate(task: OrderTask) -> OrderOutcome:
    """Identify and validate one (N, L): a plain function of a picklable task, for any pool.

    Orders with too few samples for their parameters come back with ``result`` None and the
    reason; any other error is the log's and propagates."""
    job = _JOBS[task.job] if isinstance(task.job, int) else task.job
    N, L = task.play_order, task.deadzone_order
    settings = replace(job.settings, play_order=N, deadzone_order=L, play_thresholds=None,
                       deadzone_thresholds=None, threshold_method=task.threshold_method)
    warm_starts = () if task.warm_start is None else (task.warm_start,)
    try:
        logs = job.fit_log if isinstance(job.fit_log, list) else [job.fit_log]
        result = identify_logs(logs, settings, warm_starts=warm_starts)
    except TooFewSamplesError as exc:  # not a candidate; any other error is the log's
        return OrderOutcome(N, L, settings, None, None, str(exc))
    return OrderOutcome(N, L, settings, result, job.validate(result.model))


def _warm_kernels():
    """Load the compiled kernels' cache (numba's first load costs a few tenths of a second)
    before worker processes are forked, so that each inherits them loaded."""
    from msmatool.hysteresis.identification.prepared_log import scan_log

    signal = np.zeros(2)
    scan_log(signal, signal, signal)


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
                  workers: Optional[int] = None, cluster=None) -> OrderSelection:
    """Identify a model for every (N, L) and keep the best by :func:`order_score`.

    The candidates are identified and validated side by side on ``workers`` processes forked
    from this one (threads where the platform does not fork), each by
    :func:`evaluate_order_candidate` on an :class:`OrderTask`, and ranked in candidate order
    (the lowest score, the first of equals), so the result does not depend on the number of
    workers.

    With ``threshold_method = "optimize"`` the search is staged:

    1. every candidate is first **screened**: fitted with uniform thresholds (the QP and the
       slope refinement, a few hundredths of a second) and validated. The QP alone would be
       cheaper still, but its validation error says little of the optimized model's at
       the larger orders (up to 30 times the optimized one on the shared piezo log);
    2. **early rejection**: a candidate's best achievable score is taken as
       order_score(SCREEN_IMPROVEMENT_BOUND x its screened validation nrmse, its parameters
       under optimize). This is a heuristic, not a proven bound: nothing bounds how much the
       thresholds' optimization can lower the validation error; SCREEN_IMPROVEMENT_BOUND = 0.5
       assumes it at most halves it, where the largest reduction measured on the shared
       piezo and the demo logs is 39 %. Candidates are optimized in increasing order of that
       bound while it is below the best optimized score known (the results of the candidates
       more than OPTIMIZE_LAG places ahead in that order); the rest are **screened** rows of
       the table (marked, with their screening fit's numbers) and cannot be chosen;
    3. **warm starts**: a candidate's threshold search also starts from the optimized
       thresholds of a neighbour (N, L-1), (N-1, L), (N, L+1) or (N+1, L), the first of these
       among the results known to it (as in 2.), adapted to its orders
       (:func:`~msmatool.hysteresis.thresholds.adapted_thresholds`); it starts from the best
       of those and the two placements.

    What is optimized and from which neighbour depends only on the candidates' numbers, never
    on which worker finished first.

    Parameters
    ----------
    fit_log : (time, current, displacement) arrays the models are identified on
    validate : callable
        validate(model) -> Validation on the held-out data; called in the workers (it need
        not be picklable: forked workers inherit it; :class:`SplitValidation` and
        :class:`LogValidation` are).
    settings : IdentificationSettings
        Everything but the orders (given thresholds are dropped: their count fixes the orders).
    play_orders, deadzone_orders : sequences of int
        The candidate N and L values.
    penalty : float, >= 0
        Relative cost of one parameter in the score.
    workers : int, optional
        Workers; default one per core (see :func:`~msmatool.hysteresis.threads.search_workers`);
        1 runs the candidates one after the other.
    cluster : optional
        Run the candidates elsewhere instead of on local processes: an object with
        ``workers`` (how many run at once), ``share(value)`` (a handle to ``value`` placed
        once where the tasks run) and ``submit(function, *args)`` (a future with
        ``result()`` and ``cancel()``), as :class:`msmatool.workflows.executors.DaskExecutor`
        has. ``validate`` must then be picklable.

    Raises
    ------
    ConfigError
        No candidate, a negative penalty, or a lag to search (``bandwidth_per_s = auto``).
    """
    pairs = [(int(N), int(L)) for N in play_orders for L in deadzone_orders]
    if not pairs:
        raise ConfigError("the order bounds leave no candidate (N, L) to try")
    if settings.bandwidth_per_s == "auto":
        raise ConfigError("the orders are chosen at one lag: search lambda* first "
                          "(identify_logs with bandwidth_per_s = auto), then give it, and "
                          "validate through it (validate.with_lag)")
    if not (np.isfinite(penalty) and penalty >= 0):
        raise ConfigError(f"the order penalty must be >= 0, got {penalty}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    report = progress or (lambda stage, done, total: None)
    if cluster is not None:
        shared = cluster.share(OrderJob(fit_log, validate, settings))
        submitter = _Submitter(lambda task: cluster.submit(evaluate_order_candidate_in, shared,
                                                           task), lambda: None)
        selection = _search(submitter, None, pairs, max(1, cluster.workers), settings, penalty,
                            report)
    else:
        threads = workers or search_workers(len(pairs))
        with _jobs_lock:
            key = next(_job_keys)
            _JOBS[key] = OrderJob(fit_log, validate, settings)
        try:
            with single_blas_thread(), _worker_pool(threads) as pool:
                selection = _search(_Submitter.of(pool), key, pairs, threads, settings,
                                    penalty, report)
        finally:
            with _jobs_lock:
                del _JOBS[key]
    report("orders", len(pairs), len(pairs))
    return selection


@dataclass(frozen=True)
class _Submitter:
    """Where the search's candidates go: ``submit(task)`` gives a future (``result()``,
    ``cancel()``); ``abort()`` stops whatever still runs after an error or an interrupt."""

    submit: Callable
    abort: Callable

    @classmethod
    def of(cls, pool) -> "_Submitter":
        def abort():
            # an interrupt can leave a process pool's queues half-written, and its shutdown
            # then waits for ever on workers that never get their stop message
            for process in list((getattr(pool, "_processes", None) or {}).values()):
                process.terminate()
        return cls(lambda task: pool.submit(evaluate_order_candidate, task), abort)


def _search(submitter: "_Submitter", job, pairs, workers, settings, penalty, report):
    """The selection of either search (staged for optimize), its tasks on ``submitter``."""
    if settings.threshold_method == "optimize":
        rows = _staged_search(submitter, job, pairs, workers, settings, penalty, report)
    else:
        tasks = [OrderTask(job, N, L, settings.threshold_method) for N, L in pairs]
        rows = ((_row(outcome, penalty), outcome) for outcome in _run_tasks(
            submitter, tasks, workers, lambda done: report("orders", done, len(pairs))))
    return _ranked(rows, penalty)


def evaluate_order_candidate_in(job: OrderJob, task: OrderTask) -> OrderOutcome:
    """:func:`evaluate_order_candidate` with the job given beside the task (on a cluster's
    worker, which has no registry of this process's jobs: the job is placed there once)."""
    return evaluate_order_candidate(replace(task, job=job))


def _run_tasks(submitter, tasks, workers, done=None):
    """The outcomes of ``tasks`` on ``submitter``, yielded in task order; at most two tasks
    per worker are in flight, so that few results are held. ``done(count)`` before each."""
    ahead = iter(tasks)
    pending = deque()

    def submit():
        task = next(ahead, None)
        if task is not None:
            pending.append(submitter.submit(task))

    for _ in range(2 * workers):
        submit()
    count = 0
    try:
        while pending:
            if done is not None:
                done(count)
            outcome = pending.popleft().result()
            submit()
            count += 1
            yield outcome
    except GeneratorExit:  # closed before the end: nothing more is wanted
        for future in pending:
            future.cancel()
        raise
    except BaseException:  # an error, or Ctrl-C: stop the workers, whatever they were doing
        for future in pending:
            future.cancel()
        submitter.abort()
        raise


@dataclass(frozen=True, eq=False)
class _Row:
    """One candidate's line in the ranking: its numbers, and the outcome when it can be chosen
    (only the best outcome is kept: they hold arrays)."""

    pair: tuple
    candidate: Optional[OrderCandidate]
    reason: Optional[str] = None


def _row(outcome: OrderOutcome, penalty: float, screened: bool = False) -> _Row:
    pair = (outcome.play_order, outcome.deadzone_order)
    if outcome.result is None:
        return _Row(pair, None, outcome.reason)
    nrmse = outcome.validation.fit.nrmse_percent
    return _Row(pair, OrderCandidate(
        play_order=outcome.play_order, deadzone_order=outcome.deadzone_order,
        parameters=outcome.parameters, fit_nrmse_percent=outcome.result.fit.nrmse_percent,
        validation_nrmse_percent=nrmse, score=order_score(nrmse, outcome.parameters, penalty),
        screened=screened))


def _ranked(rows, penalty) -> OrderSelection:
    """The selection from (row, outcome) pairs in candidate order (consumed one at a time:
    only the best outcome is held): the lowest score of the candidates that can be chosen,
    the first of equals."""
    candidates, skipped, best = [], [], None
    for row, outcome in rows:
        if row.candidate is None:
            skipped.append((*row.pair, row.reason))
            continue
        candidates.append(row.candidate)
        if row.candidate.screened:
            continue
        if best is None or row.candidate.score < candidates[best[0]].score:
            best = (len(candidates) - 1, outcome)
    if best is None:
        raise DataError(f"no candidate order fits this log: {skipped[0][2]}")
    chosen, outcome = best
    return OrderSelection(candidates=tuple(candidates), chosen=chosen, penalty=float(penalty),
                          result=outcome.result, validation=outcome.validation,
                          skipped=tuple(skipped))


def _staged_search(submitter, key, pairs, workers, settings, penalty, report):
    """``--thresholds optimize``: screen, reject early, optimize with warm starts (see
    :func:`select_orders`). Returns (row, outcome or None) in candidate order."""
    total = len(pairs)
    screened = [_row(outcome, penalty, screened=True) for outcome in _run_tasks(
        submitter, [OrderTask(key, N, L, "uniform") for N, L in pairs], workers,
        lambda done: report("screening orders", done, total))]
    report("screening orders", total, total)
    bounds = {}
    for index, row in enumerate(screened):
        if row.candidate is not None:
            N, L = row.pair
            parameters = replace(settings, play_order=N, deadzone_order=L, play_thresholds=None,
                                 deadzone_thresholds=None).parameter_count
            bounds[index] = order_score(
                SCREEN_IMPROVEMENT_BOUND * row.candidate.validation_nrmse_percent, parameters,
                penalty)
    queue = sorted(bounds, key=lambda index: (bounds[index], index))
    rows = [(row, None) for row in screened]  # screened rows, or skipped ones
    # position p of the queue is decided on the results of positions 0 .. p - OPTIMIZE_LAG - 1
    # only (known in queue order): optimized while its bound is below their best score,
    # warm-started from one of them. OPTIMIZE_LAG positions run ahead of what is known, and
    # none waits for the others to end
    thresholds = {}  # pair -> the optimized model's (play, inverse dead-zone) thresholds
    known_best = [np.inf]  # known_best[k]: the best score of positions < k
    best_index = None
    pending = deque()
    position, settled = 0, total - len(queue)
    while True:
        while position < len(queue) and len(pending) < 2 * workers and \
                len(known_best) - 1 >= position - OPTIMIZE_LAG:
            index = queue[position]
            decided_on = max(0, position - OPTIMIZE_LAG)  # positions known to this one
            if bounds[index] >= known_best[decided_on]:
                position = len(queue)  # the bounds ascend and the best only falls: the rest
                break                  # cannot win either
            sources = {pairs[queue[q]]: thresholds[pairs[queue[q]]] for q in range(decided_on)
                       if pairs[queue[q]] in thresholds}
            task = OrderTask(key, *pairs[index], "optimize",
                             warm_start=_neighbour_thresholds(pairs[index], sources))
            pending.append((index, submitter.submit(task)))
            position += 1
        if not pending:
            break
        index, future = pending.popleft()
        try:
            outcome = future.result()
        except BaseException:
            for _, other in pending:
                other.cancel()
            submitter.abort()
            raise
        row = _row(outcome, penalty)
        settled += 1
        report("orders", settled, total)
        score = np.inf
        if row.candidate is not None:
            model = outcome.result.model
            thresholds[pairs[index]] = (np.array(model.play.thresholds),
                                        np.array(model.deadzone.inverse().thresholds))
            score = row.candidate.score
        known_best.append(min(known_best[-1], score))
        keep = row.candidate is not None and (
            best_index is None or score < rows[best_index][0].candidate.score
            or (score == rows[best_index][0].candidate.score and index < best_index))
        if keep:
            if best_index is not None:  # only the best outcome is kept (they hold arrays)
                rows[best_index] = (rows[best_index][0], None)
            best_index = index
        rows[index] = (row, outcome if keep else None)
    return rows


def _neighbour_thresholds(pair, optimized):
    """The optimized thresholds of the first of (N, L-1), (N-1, L), (N, L+1), (N+1, L) that
    were optimized, or None."""
    N, L = pair
    for neighbour in ((N, L - 1), (N - 1, L), (N, L + 1), (N + 1, L)):
        if neighbour in optimized:
            return optimized[neighbour]
    return None
