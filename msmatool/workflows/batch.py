"""The batches' requests and entry points: ``batch identify``, ``batch predict`` and ``batch simulate``.

``batch identify`` makes many logs one model file each, and one summary row each.

The logs come from the command line or from a manifest (a CSV with a ``log`` column, an
optional ``name`` column and any identify option as a column, for per-log settings). This
process reads each log's bytes, resolves its request and ships both to a worker (so a worker
needs no view of this machine's files); the worker identifies and returns the model file's
text, which this process writes atomically into the output folder as results arrive. So an
interrupted batch leaves only whole model files behind, and ``--resume`` skips every log
whose model file carries the fingerprint its request would have
(:func:`~msmatool.workflows.identify.request_fingerprint`).

One bad log (unreadable, a refused value in its manifest row, a failed fit) is a row with
status ``error`` and its one-line message; the others finish.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Optional

from msmatool.errors import MsmaError, UsageError
from msmatool.workflows.batch_engine import (  # noqa: F401 - re-exported
    CHUNKS_PER_WORKER, IN_FLIGHT_BYTES, MAX_CHUNK, WRITERS, chunk_size, _missing, _refused,
    _run_batch,
)
from msmatool.workflows.batch_items import (  # noqa: F401 - re-exported
    MANIFEST_LOG_OPTIONS, MANIFEST_OPTIONS, PREDICT_COLUMNS, BatchItem, batch_items,
    items_from_logs, items_from_manifest, items_from_models,
)
from msmatool.workflows.batch_summary import (  # noqa: F401 - re-exported
    IDENTIFY, PREDICT, SIMULATE, SUMMARY_COLUMNS, SUMMARY_NAME, BatchKind, BatchOutcome,
    BatchRow, summary_csv,
)
from msmatool.workflows.batch_tasks import (  # noqa: F401 - re-exported
    BatchChunk, BatchTask, TaskOutcome, _file_sha256, _identified_row, identify_task,
    predict_task, run_chunk, simulate_task,
)
from msmatool.workflows.executors import ExecutorSpec
from msmatool.workflows.identify import identify_request
from msmatool.workflows.inputs import LogSpec, refuse_index_as_folder

# ----------------------------------------------------------------------------- requests
@dataclass(frozen=True)
class BatchRequest:
    """A batch identification, resolved.

    Attributes
    ----------
    items : tuple of BatchItem
    config_path : str, optional
        The ``-c`` file every log's request merges.
    out_dir : str
        Folder of the model files and ``summary.csv``.
    executor : ExecutorSpec
    resume : bool
        Skip the logs whose model file is already there with the same fingerprint.
    """

    items: tuple
    config_path: Optional[str]
    out_dir: str
    executor: ExecutorSpec = field(default_factory=ExecutorSpec)
    resume: bool = False


@dataclass(frozen=True)
class BatchPredictRequest:
    """One model's predictions of many logs, resolved.

    Attributes
    ----------
    model : str
        The model file.
    items : tuple of BatchItem
        Their options are :class:`~msmatool.workflows.identify.IdentifyOptions`, of which
        only the log's columns and cleaning and the warm-up count.
    out_dir : str
        Folder of ``summary.csv`` (and of ``NAME.csv`` with ``predictions``).
    executor : ExecutorSpec
    predictions : bool
        Write every log's predict CSV (time, input, measured, predicted, error, each with
        its unit).
    """

    model: str
    items: tuple
    out_dir: str
    executor: ExecutorSpec = field(default_factory=ExecutorSpec)
    predictions: bool = False


@dataclass(frozen=True)
class BatchSimulateRequest:
    """The controller simulated with each of many models, resolved.

    Attributes
    ----------
    models : tuple of BatchItem
        One per model file (its path in ``log``).
    settings : ControlSettings
        Gains, scenario, run options and plant, the same for every model (without
        ``--plant`` each model is its own plant).
    out_dir : str
    adapt : bool
    executor : ExecutorSpec
    runs : bool
        Write each model's run CSV.
    """

    models: tuple
    settings: object
    out_dir: str
    adapt: bool = True
    executor: ExecutorSpec = field(default_factory=ExecutorSpec)
    runs: bool = False

# ----------------------------------------------------------------------------- the engine
def run_batch_identify(request: BatchRequest,
                       progress: Optional[Callable] = None) -> BatchOutcome:
    """Identify every item's log; write its model file and the summary.

    Parameters
    ----------
    progress : callable (stage, done, total, failed), optional
    """
    refuse_index_as_folder(request.out_dir)
    out = Path(request.out_dir)
    return _run_batch(IDENTIFY, request.items, out, request.executor, progress,
                      lambda item: _prepare_identify(item, request, out), identify_task)


def run_batch_predict(request: BatchPredictRequest,
                      progress: Optional[Callable] = None) -> BatchOutcome:
    """Predict every item's log with the model; write the summary (and the predictions).

    Raises
    ------
    DataError, ModelError
        An unreadable model file (before any log is read).
    """
    from msmatool.workflows.inputs import load_model

    from msmatool.formats.modelfile import require_single

    document = load_model(request.model)  # once, here: a bad model fails the batch
    # every log would need its temperature: a family is refused once, before any work
    require_single(document, "batch predict", str(request.model),
                   "a single model, or predict each log with its temperature")
    refuse_index_as_folder(request.out_dir)
    out = Path(request.out_dir)

    def prepare(item: BatchItem):
        from msmatool.workflows.predict import PredictRequest

        failed = _refused(item)
        if failed is not None:
            return failed
        spec = item.options.log.spec(item.log, {"nan": "error", "resample": False})
        warmup = item.options.warmup_s
        if warmup == "auto":
            warmup = None
        return _missing(item, (spec,)) or PredictRequest(document, spec, warmup)

    return _run_batch(PREDICT, request.items, out, request.executor, progress, prepare,
                      predict_task, keep_output=request.predictions)


def run_batch_simulate(request: BatchSimulateRequest,
                       progress: Optional[Callable] = None) -> BatchOutcome:
    """Simulate the controller with every model; write the summary (and the runs).

    A model that cannot be read, whose plant cannot be built or whose loop diverges is its
    row's error. The workers read the model files (and a ``--plant`` file) by their paths, so
    that each run CSV records its model file's SHA-256: a cluster's workers need them at the
    same paths (a shared file system).
    """
    from msmatool.workflows.simulate import SimulateRequest

    def prepare(item: BatchItem):
        failed = _refused(item) or _missing(item, (LogSpec(item.log, {}),))
        if failed is not None:
            return failed
        return SimulateRequest(item.log, request.settings, adapt=request.adapt)

    return _run_batch(SIMULATE, request.models, Path(request.out_dir), request.executor,
                      progress, prepare, simulate_task, keep_output=request.runs)

def _prepare_identify(item: BatchItem, request: BatchRequest, out: Path):
    """The item's resolved request, or its finished row (an error, or a resumed model)."""
    failed = _refused(item)
    if failed is not None:
        return failed
    try:
        # the batch runs the logs side by side: each log's order search runs serially in its
        # worker (a pool of its own would oversubscribe the cores, and a Dask worker process
        # may not fork)
        resolved = replace(identify_request(item.log, item.options, request.config_path),
                           executor=ExecutorSpec(jobs=1))
        if resolved.validate is not None and resolved.validate.source == "-":
            raise UsageError("a batch reads files, not stdin", setting="validate")
    except MsmaError as exc:
        where = "" if item.line is None else f"manifest line {item.line}: "
        return BatchRow(item.name, item.log, status="error", error=f"{where}{exc}")
    failed = _missing(item, (resolved.log, resolved.validate))
    if failed is not None:
        return failed
    if request.resume:
        resumed = _resumed(item, resolved, out / f"{item.name}{IDENTIFY.suffix}")
        if resumed is not None:
            return resumed
    return resolved


def _resumed(item: BatchItem, resolved, path: Path) -> Optional[BatchRow]:
    """The row of a model file already written for this very request, else None."""
    from msmatool.formats.modelfile import read_model
    from msmatool.workflows.identify import request_fingerprint

    if not path.is_file():
        return None
    try:
        document = read_model(str(path))
        log_sha = _file_sha256(item.log)
        validation_sha = (None if resolved.validate is None
                          else _file_sha256(resolved.validate.source))
    except (MsmaError, OSError):
        return None  # unreadable: identified again, and overwritten
    if document.provenance.get("request_sha256") != request_fingerprint(resolved, log_sha,
                                                                         validation_sha):
        return None
    return _identified_row(item.name, item.log, document, resumed=True, output=str(path))
