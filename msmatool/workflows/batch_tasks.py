"""What a batch's workers run: one log's identify, predict or simulate task, and a chunk of them.

Everything here is top-level, so that the tasks pickle to a local pool's or a cluster's
workers.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, replace
from typing import Callable, Optional

from msmatool.errors import MsmaError
from msmatool.workflows.batch_summary import BatchRow

def _identified_row(name: str, log: str, document, **extra) -> BatchRow:
    from msmatool.formats.modelfile import quasi_static_lambda

    fit = document.fit
    validation = fit.get("validation")
    metrics = {"play_order": document.model.play.order,
               "deadzone_order": document.model.deadzone.order,
               "bandwidth_per_s": quasi_static_lambda(document),
               "nrmse_percent": fit["nrmse_percent"],
               "max_error_percent_of_range": fit["max_error_percent_of_range"]}
    if validation is not None:
        metrics["validation_nrmse_percent"] = validation["nrmse_percent"]
        metrics["validation_max_error_percent_of_range"] = validation[
            "max_error_percent_of_range"]
    return BatchRow(name=name, log=log, log_sha256=document.provenance.get("input_sha256"),
                    metrics=metrics, **extra)


@dataclass(frozen=True)
class BatchTask:
    """What a worker needs for one log: the request, with the log's bytes inside it."""

    index: int
    name: str
    log: str
    request: object  # IdentifyRequest, PredictRequest or SimulateRequest
    keep_output: bool = True
    problem: Optional[str] = None  # why it cannot run (its log unreadable when shipped)


@dataclass(frozen=True)
class TaskOutcome:
    """What a worker sends back: the row, and the text of the log's file when there is one."""

    row: BatchRow
    text: Optional[str] = None


def _failed_row(task: BatchTask, message: str) -> TaskOutcome:
    log = getattr(task.request, "log", None)
    return TaskOutcome(BatchRow(task.name, task.log,
                                None if log is None else _sha256(log.content),
                                status="error", error=message))


def identify_task(task: BatchTask) -> TaskOutcome:
    """Identify one log (runs in a worker, through :func:`run_chunk`, which makes a failure
    the row's error and times it)."""
    from msmatool.workflows.identify import run_identify

    outcome = run_identify(task.request)
    row = _identified_row(task.name, task.log, outcome.document,
                          warnings=" | ".join(outcome.warnings))
    return TaskOutcome(row, outcome.document.to_json())


def predict_task(task: BatchTask) -> TaskOutcome:
    """Predict one log with the request's model (as :func:`identify_task`); the predictions'
    CSV comes back when the task keeps its output (the parent writes it)."""
    from msmatool.workflows.predict import run_predict

    outcome = run_predict(task.request)
    text = "".join(outcome.csv()) if task.keep_output else None
    evaluation = outcome.evaluation
    metrics = {"nrmse_percent": evaluation.fit.nrmse_percent,
               "max_error_percent_of_range": evaluation.fit.max_error_percent_of_range,
               "mean_error": evaluation.mean_error,
               "nrmse_without_mean_error_percent": evaluation.nrmse_without_mean_error_percent,
               "glitches": outcome.glitches.count}
    log = task.request.log  # its bytes when shipped, else the file the worker read
    log_sha256 = _sha256(log.content) if log.content is not None else _file_sha256(log.source)
    return TaskOutcome(BatchRow(task.name, task.log, log_sha256,
                                metrics=metrics, warnings=" | ".join(outcome.warnings)), text)


def simulate_task(task: BatchTask) -> TaskOutcome:
    """Simulate the closed loop with one model (as :func:`identify_task`); the run CSV comes
    back when the task keeps its output."""
    from msmatool.workflows.simulate import run_simulate

    outcome = run_simulate(task.request)
    text = outcome.csv() if task.keep_output else None
    return TaskOutcome(BatchRow(task.name, task.log, outcome.model_sha256,
                                metrics=dict(outcome.run.metrics),
                                warnings=" | ".join(outcome.warnings + outcome.notes[1:])), text)


def _sha256(content: Optional[bytes]) -> Optional[str]:
    return None if content is None else hashlib.sha256(content).hexdigest()

@dataclass(frozen=True)
class BatchChunk:
    """Consecutive logs one task carries, and the per-log worker function to run on each."""

    worker: Callable
    tasks: tuple


def run_chunk(chunk: BatchChunk) -> list:
    """Every log of the chunk through its worker function (runs in a worker): their
    TaskOutcomes, in order, each row timed. A library error is the row's one-line error; an
    unexpected exception (a bug, a numba error) is too, with its type; either way the
    chunk-mates are not affected."""
    outcomes = []
    for task in chunk.tasks:
        started = time.perf_counter()
        if task.problem is not None:
            outcome = _failed_row(task, task.problem)
        else:
            try:
                outcome = chunk.worker(task)
            except MsmaError as exc:
                outcome = _failed_row(task, str(exc))
            except Exception as exc:  # noqa: BLE001 - one log's failure is its row only
                outcome = _failed_row(task, f"{type(exc).__name__}: {exc}")
        row = replace(outcome.row, seconds=time.perf_counter() - started)
        outcomes.append(replace(outcome, row=row))
    return outcomes

def _file_sha256(path: str) -> str:
    with open(path, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()
