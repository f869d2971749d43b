"""``batch identify``: many logs, one model file each, and one summary row each.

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

import csv
import hashlib
import io
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Optional

from msmatool.errors import DataError, MsmaError, UsageError
from msmatool.workflows.executors import ExecutorError, ExecutorSpec, TaskFailure, open_executor
from msmatool.workflows.identify import IdentifyOptions, identify_request
from msmatool.workflows.inputs import LogSpec, make_folder, write_output
from msmatool.workflows.settings import bandwidth_choice, number_list, number_or_auto

SUMMARY_NAME = "summary.csv"
#: threads writing model files while the results come in
WRITERS = 4


# ----------------------------------------------------------------------------- manifest
def _integer(text: str, setting: str, minimum: int = 0) -> int:
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"'{text}' is not an integer", setting=setting) from None
    if value < minimum:
        raise UsageError(f"must be >= {minimum}, got {value}", setting=setting)
    return value


def _number(text: str, setting: str) -> float:
    value = number_or_auto(text, setting)
    if value == "auto":
        raise UsageError("must be a number, not auto", setting=setting)
    return value


def _boolean(text: str, setting: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("true", "yes", "1"):
        return True
    if lowered in ("false", "no", "0"):
        return False
    raise UsageError(f"must be true or false, got '{text}'", setting=setting)


def _choice(*values: str):
    def parse(text: str, setting: str) -> str:
        if text.strip().lower() not in values:
            raise UsageError(f"must be one of {', '.join(values)}, got '{text}'",
                             setting=setting)
        return text.strip().lower()
    return parse


def _auto(text: str, setting: str) -> bool:
    if text.strip().lower() != "auto":
        raise UsageError(f"must be auto, got '{text}'", setting=setting)
    return True


def _text(text: str, setting: str) -> str:
    return text.strip()


#: manifest column -> (IdentifyOptions or LogOptions field, parser); the columns are
#: identify's option names with underscores
MANIFEST_OPTIONS = {
    "play_order": ("play_order", _integer),
    "deadzone_order": ("deadzone_order", _integer),
    "play_thresholds": ("play_thresholds", number_list),
    "deadzone_thresholds": ("deadzone_thresholds", number_list),
    "input_offset": ("input_offset", number_or_auto),
    "warmup": ("warmup_s", lambda text, setting: number_or_auto(text, setting, minimum=0.0)),
    "refine": ("refine", _boolean),
    "thresholds": ("threshold_method", _choice("uniform", "quantile", "optimize")),
    "loss": ("loss", _choice("l2", "huber")),
    "seed": ("seed", _integer),
    "qp_modeler": ("qp_modeler", _choice("clarabel", "cvxpy")),
    "bandwidth_per_s": ("bandwidth_per_s", bandwidth_choice),
    "orders": ("orders_auto", _auto),
    "max_play_order": ("max_play_order", _integer),
    "max_deadzone_order": ("max_deadzone_order", _integer),
    "validate": ("validate", _text),
    "split": ("split", _number),
}
MANIFEST_LOG_OPTIONS = {
    "input": ("input_column", _text),
    "output": ("output_column", _text),
    "time": ("time_column", _text),
    "rate": ("rate_hz", _number),
    "nan": ("nan", _choice("error", "drop", "interpolate")),
    "resample": ("resample", _boolean),
    "input_unit": ("input_unit", _text),
    "output_unit": ("output_unit", _text),
}


#: the manifest columns of batch predict: the log's reading and the metrics' warm-up
PREDICT_COLUMNS = {"warmup", *MANIFEST_LOG_OPTIONS}


@dataclass(frozen=True)
class BatchItem:
    """One log of a batch: its name (the model file's stem), its path, its options.

    ``problem`` is the one-line reason it cannot run (a refused manifest value), if any.
    """

    name: str
    log: str
    options: IdentifyOptions
    problem: Optional[str] = None
    line: Optional[int] = None  # of its manifest, if it came from one


def batch_items(logs, manifest: Optional[str], options: IdentifyOptions,
                allowed: Optional[set] = None) -> list:
    """The items of a batch: the logs given (:func:`items_from_logs`) or a manifest's rows
    (:func:`items_from_manifest`, taking the option columns ``allowed``), not both.

    Raises
    ------
    UsageError
        Both, or several validation logs (a batch validates every log on one).
    """
    if isinstance(options.validate, tuple):
        raise UsageError("a batch validates every log on one log: give --validate once",
                         setting="validate")
    if manifest is not None and logs:
        raise UsageError("give the logs or --manifest, not both", setting="manifest")
    return (items_from_manifest(manifest, options, allowed) if manifest is not None
            else items_from_logs(logs or [], options))


def items_from_logs(logs, options: IdentifyOptions) -> list:
    """One item per log given on the command line, named by its file's stem."""
    if not logs:
        raise UsageError("give at least one log, or --manifest FILE.csv", setting="manifest")
    items = [BatchItem(_stem(log), log, options) for log in logs]
    _check_names(items, "two logs have the same file name '{name}'; give them names in a "
                        "--manifest (column name)", UsageError)
    return items


def items_from_models(models) -> list:
    """One item per model file (``batch simulate``), named by its file's stem."""
    items = [BatchItem(_stem(model), model, IdentifyOptions()) for model in models]
    _check_names(items, "two model files have the same file name '{name}'; rename one",
                 UsageError)
    return items


def items_from_manifest(path: str, options: IdentifyOptions,
                        allowed: Optional[set] = None) -> list:
    """One item per manifest row: the row's options over ``options`` (the command line's).

    ``allowed`` names the option columns this batch takes (None: every identify option;
    ``batch predict`` takes :data:`PREDICT_COLUMNS`).

    Raises
    ------
    DataError
        An unreadable manifest, no ``log`` column, an unknown column, duplicate names.
    """
    source = Path(path)
    if not source.is_file():
        raise DataError(f"{path}: no such manifest file" if not source.exists()
                        else f"{path}: is not a file")
    try:
        text = source.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read the manifest ({exc})") from None
    reader = csv.DictReader(io.StringIO(text))
    columns = [name.strip() for name in (reader.fieldnames or [])]
    if "log" not in columns:
        raise DataError(f"{path}: the manifest has no 'log' column (found: "
                        f"{', '.join(columns) or 'nothing'})")
    known = {"log", "name", *(allowed if allowed is not None
                              else (*MANIFEST_OPTIONS, *MANIFEST_LOG_OPTIONS))}
    unknown = [name for name in columns if name not in known]
    if unknown:
        raise DataError(f"{path}: unknown manifest column '{unknown[0]}' (the columns are log, "
                        f"name and the options: {', '.join(sorted(known - {'log', 'name'}))})")
    if len(set(columns)) != len(columns):
        raise DataError(f"{path}: a manifest column appears twice")
    folder = source.parent
    items = []
    for number, raw in enumerate(reader, start=2):  # line 1 is the header
        if None in raw:  # cells beyond the header's: which column would they be?
            raise DataError(f"{path}: line {number} has more cells than the header has "
                            "columns")
        row = {key.strip(): (value or "").strip() for key, value in raw.items()}
        if not row.get("log"):
            raise DataError(f"{path}: line {number} has no log")
        log = str(folder / row["log"]) if not Path(row["log"]).is_absolute() else row["log"]
        name = row.get("name") or _stem(log)
        try:
            items.append(BatchItem(name, log, _row_options(row, options, folder),
                                   line=number))
        except MsmaError as exc:
            setting = getattr(exc, "setting", None)
            where = f"column {_column_of(setting)}: " if setting else ""
            items.append(BatchItem(name, log, options, line=number,
                                   problem=f"manifest line {number}: {where}{exc}"))
    if not items:
        raise DataError(f"{path}: the manifest lists no log")
    _check_names(items, f"{path}: the name '{{name}}' appears twice; model files are named "
                        "by it", DataError, where=f"{path}: ")
    return items


def _row_options(row: dict, options: IdentifyOptions, folder: Path) -> IdentifyOptions:
    given, log_given = {}, {}
    for column, (name, parse) in MANIFEST_OPTIONS.items():
        if row.get(column):
            given[name] = parse(row[column], name)
    for column, (name, parse) in MANIFEST_LOG_OPTIONS.items():
        if row.get(column):
            log_given[name] = parse(row[column], name)
    if "validate" in given and not Path(given["validate"]).is_absolute():
        given["validate"] = str(folder / given["validate"])
    return replace(options, **given, log=replace(options.log, **log_given))


def _column_of(setting: str) -> str:
    for table in (MANIFEST_OPTIONS, MANIFEST_LOG_OPTIONS):
        for column, (name, _parse) in table.items():
            if name == setting:
                return column
    return setting


def _stem(log: str) -> str:
    return Path(log).stem or Path(log).name


def _check_names(items, message: str, error: type, where: str = "") -> None:
    """Refuse names that cannot name a model file, and the same name twice (``error``, with
    ``message``: a usage error for logs given on the command line, a data error for a
    manifest's)."""
    seen = set()
    for item in items:
        bad = (not item.name or item.name in (".", "..") or "/" in item.name
               or "\\" in item.name)
        if bad:
            raise error(f"{where}'{item.name}' cannot name a result file (give a plain name)")
        if item.name == Path(SUMMARY_NAME).stem:
            raise error(f"{where}'{item.name}' cannot name a result file: {SUMMARY_NAME} is "
                        "the batch's own (rename the log, or give it a name in a --manifest)")
        if item.name in seen:
            raise error(message.format(name=item.name))
        seen.add(item.name)


# ----------------------------------------------------------------------------- rows
@dataclass(frozen=True)
class BatchKind:
    """What one kind of batch makes of each log: its summary's own columns (before
    ``seconds``), the column naming the file it writes and that file's suffix, and whether
    ``--resume`` applies (then a ``resumed`` column follows ``status``)."""

    command: str
    metrics: tuple
    output_column: str
    suffix: str
    resumable: bool = False
    item_column: str = "log"  # what each row is of: a log, or a model (batch simulate)

    @property
    def columns(self) -> tuple:
        """The columns of its summary.csv (and the keys of a row's JSON), in order."""
        return ("name", self.item_column, f"{self.item_column}_sha256", "status",
                *(("resumed",) if self.resumable else ()), *self.metrics, "seconds",
                self.output_column, "warnings", "error")


IDENTIFY = BatchKind("identify", (
    "play_order", "deadzone_order", "bandwidth_per_s", "nrmse_percent",
    "max_error_percent_of_range", "validation_nrmse_percent", "validation_max_error_percent_of_range"), "model", ".json",
    resumable=True)
PREDICT = BatchKind("predict", (
    "nrmse_percent", "max_error_percent_of_range", "mean_error",
    "nrmse_without_mean_error_percent", "glitches"), "predictions", ".csv")
SIMULATE = BatchKind("simulate", (
    "rms_tracking_error", "max_abs_tracking_error", "saturation_fraction", "steady_state_band",
    "rms_room", "rms_heating", "rms_cooling"), "run", ".csv", item_column="model")
#: batch identify's summary columns
SUMMARY_COLUMNS = IDENTIFY.columns


@dataclass(frozen=True)
class BatchRow:
    """One log's line of the summary.

    Attributes
    ----------
    metrics : dict
        The kind's own columns (:attr:`BatchKind.metrics`); absent ones are empty cells.
    output : str, optional
        The file written for the log (model file, predictions).
    """

    name: str
    log: str
    log_sha256: Optional[str] = None
    status: str = "ok"
    resumed: bool = False
    metrics: dict = field(default_factory=dict)
    seconds: Optional[float] = None
    output: Optional[str] = None
    warnings: str = ""
    error: str = ""

    def to_dict(self, kind: "BatchKind" = IDENTIFY) -> dict:
        values = {"name": self.name, kind.item_column: self.log,
                  f"{kind.item_column}_sha256": self.log_sha256,
                  "status": self.status, "resumed": self.resumed, "seconds": self.seconds,
                  kind.output_column: self.output, "warnings": self.warnings,
                  "error": self.error}
        return {column: values[column] if column in values else self.metrics.get(column)
                for column in kind.columns}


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


@dataclass(frozen=True, eq=False)
class BatchOutcome:
    """Every log's row, in the order given; the summary file written."""

    kind: BatchKind
    rows: tuple
    summary_path: str
    executor: str
    seconds: float

    @property
    def failed(self) -> list:
        return [row for row in self.rows if row.status != "ok"]

    def to_dict(self) -> dict:
        return {"summary": self.summary_path, "logs": len(self.rows),
                "failed": len(self.failed),
                "rows": [row.to_dict(self.kind) for row in self.rows]}

    def summary(self) -> str:
        resumed = sum(row.resumed for row in self.rows)
        done = len(self.rows) - len(self.failed)
        verb = {"identify": "identified", "predict": "predicted",
                "simulate": "simulated"}[self.kind.command]
        what = "models" if self.kind.item_column == "model" else "logs"
        lines = [f"batch {self.kind.command}: {done} of {len(self.rows)} {what} {verb}"
                 + (f" ({resumed} already done, resumed)" if resumed else "")
                 + f" {self.executor} in {self.seconds:.1f} s; summary in "
                   f"{self.summary_path}"]
        lines += [f"  failed: {row.name}: {row.error}" for row in self.failed]
        return "\n".join(lines)


def summary_csv(rows, kind: BatchKind = IDENTIFY) -> str:
    """The rows as CSV text (empty cells for values a row does not have)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(kind.columns)
    for row in rows:
        writer.writerow([_cell(value) for value in row.to_dict(kind).values()])
    return buffer.getvalue()


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


# ----------------------------------------------------------------------------- the engine
def run_batch_identify(request: BatchRequest,
                       progress: Optional[Callable] = None) -> BatchOutcome:
    """Identify every item's log; write its model file and the summary.

    Parameters
    ----------
    progress : callable (stage, done, total, failed), optional
    """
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


def _run_batch(kind: BatchKind, items, out: Path, spec: ExecutorSpec, progress, prepare,
               worker, keep_output: bool = True) -> BatchOutcome:
    """Prepare every item (a finished row, or a request for a worker), run the requests on
    the executor, write each returned file and the summary."""
    started = time.perf_counter()
    if out.exists() and not out.is_dir():
        raise DataError(f"{out}: is a file, not a folder for the results")
    # the executor first: an unreachable cluster is refused before anything is written
    with open_executor(spec) as executor:
        make_folder(out)
        from msmatool.formats.atomic import check_writable

        check_writable(out / SUMMARY_NAME)
        _not_another_batch_s(out / SUMMARY_NAME, kind)
        rows: list = [None] * len(items)
        try:
            _run_items(kind, items, out, executor, progress, prepare, worker, rows,
                       keep_output)
        except (KeyboardInterrupt, ExecutorError):
            # what finished is on disk; the summary says what did not, then the interrupt (or
            # the lost cluster's error) goes on
            write_output(str(out / SUMMARY_NAME), summary_csv([
                row if row is not None else BatchRow(
                    item.name, item.log, status="interrupted",
                    error="interrupted before it finished: run again"
                          + (" with --resume" if kind is IDENTIFY else ""))
                for item, row in zip(items, rows)], kind))
            raise
        write_output(str(out / SUMMARY_NAME), summary_csv(rows, kind))
    return BatchOutcome(kind, tuple(rows), str(out / SUMMARY_NAME), spec.describe(),
                        time.perf_counter() - started)


def _not_another_batch_s(summary: Path, kind: BatchKind) -> None:
    """A DataError when ``summary`` is there and is the summary of another kind of batch (its
    header is that kind's): this batch would replace it. One of this kind's, or of no kind
    this msmatool knows (an older version's), is replaced as ever."""
    try:
        with open(summary, encoding="utf-8", errors="replace") as existing:
            header = existing.readline().strip()
    except FileNotFoundError:
        return
    except OSError as exc:
        raise DataError(f"{summary}: cannot be read ({exc.strerror or exc})") from None
    for other in (IDENTIFY, PREDICT, SIMULATE):
        if other.command != kind.command and header == ",".join(other.columns):
            raise DataError(f"{summary}: is the summary of a batch {other.command}, which this "
                            f"batch {kind.command} would replace: give another --out")


def _run_items(kind: BatchKind, items, out: Path, executor, progress, prepare, worker,
               rows: list, keep_output: bool) -> None:
    """Fill ``rows`` with every item's row, in order: prepared here, run by ``executor``,
    each file written as its result arrives."""
    report = progress or (lambda stage, done, total, failed=0: None)
    pending = []  # (row index, item, request): what a worker must do
    for index, item in enumerate(items):
        prepared = prepare(item)
        if not isinstance(prepared, BatchRow):
            prepared = _overwrites_an_input(item, prepared, out / f"{item.name}{kind.suffix}",
                                            keep_output) or prepared
        if isinstance(prepared, BatchRow):
            rows[index] = prepared
        else:
            pending.append((index, item, prepared))
    failed = sum(row.status != "ok" for row in rows if row is not None)
    done = len(items) - len(pending)
    stage = "models" if kind.item_column == "model" else "logs"
    report(stage, done, len(items), failed)

    # the logs' bytes are in flight only where they travel (to a cluster's workers)
    ship = not executor.sees_our_files
    shipped_bytes = _file_size(pending[0][1].log) if pending and ship else 0
    size = 1 if not executor.ships_tasks else chunk_size(len(pending), executor.workers,
                                                         shipped_bytes)
    chunks = [pending[start:start + size] for start in range(0, len(pending), size)]

    def tasks():
        for chunk in chunks:
            yield BatchChunk(worker, tuple(_task(index, item, resolved, keep_output, ship)
                                           for index, item, resolved in chunk))

    def write(index: int, row: BatchRow, path: Path, text: str) -> None:
        try:
            write_output(str(path), text)
            rows[index] = replace(row, output=str(path))
        except MsmaError as exc:
            rows[index] = replace(row, status="error", error=str(exc))

    def arrived(position: int, outcomes) -> None:
        nonlocal done, failed
        chunk = chunks[position]
        if isinstance(outcomes, TaskFailure):  # the chunk's worker failed: each log's row
            outcomes = [TaskOutcome(BatchRow(item.name, item.log, status="error",
                                             error=outcomes.message))
                        for _index, item, _resolved in chunk]
        for (index, item, _resolved), outcome in zip(chunk, outcomes):
            earlier = out / f"{item.name}{kind.suffix}"
            if outcome.row.status != "ok" and earlier.exists():
                outcome = replace(outcome, row=replace(outcome.row, error=(
                    f"{outcome.row.error} ({earlier} is left from an earlier run)")))
            if outcome.text is None:
                rows[index] = outcome.row
            else:  # the write records the row, with its file: a Ctrl-C before the write is
                # queued leaves the log "interrupted", never "ok" without its file
                writes.append(writer.submit(write, index, outcome.row,
                                            out / f"{item.name}{kind.suffix}", outcome.text))
            done += 1
            failed += outcome.row.status != "ok"
        report(stage, done, len(items), failed)

    if pending:
        from concurrent.futures import ThreadPoolExecutor

        # each file is written (and synced: it must survive a killed machine) on a thread
        # beside the next results, not in their way
        writes = []
        with ThreadPoolExecutor(max_workers=WRITERS, thread_name_prefix="msmatool-write") \
                as writer:
            # identify and predict ship their logs inside the tasks; simulate reads by path
            executor.run(run_chunk, tasks(), len(chunks), arrived, bulky=kind is not SIMULATE)
        for future in writes:
            future.result()


#: a task holds at most this many logs (a worker that dies loses no more than that)
MAX_CHUNK = 16
#: tasks per worker a batch is cut into at least (the last ones balance the load)
CHUNKS_PER_WORKER = 4
#: the logs' bytes in flight at once (shipped inside the tasks the executor's window holds)
IN_FLIGHT_BYTES = 256 * 2**20


def chunk_size(logs: int, workers: int, log_bytes: int) -> int:
    """How many logs go into one task: a task costs a round trip (a few ms on a cluster, as
    much as a small log's identification), so small logs travel in groups, at most
    :data:`MAX_CHUNK`, with at least :data:`CHUNKS_PER_WORKER` tasks per worker, and no more
    than :data:`IN_FLIGHT_BYTES` of logs in the executor's window."""
    from msmatool.workflows.executors import WINDOW_PER_WORKER

    size = min(MAX_CHUNK, logs // max(1, workers * CHUNKS_PER_WORKER))
    if log_bytes > 0:
        size = min(size, IN_FLIGHT_BYTES // (workers * WINDOW_PER_WORKER * log_bytes))
    return max(1, size)


def _file_size(path: str) -> int:
    try:
        return Path(path).stat().st_size
    except OSError:
        return 0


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


def _overwrites_an_input(item: BatchItem, resolved, target: Path,
                         keep_output: bool) -> Optional[BatchRow]:
    """The error row of an item whose result file would be one of its own inputs (a log,
    a validation log, a model file) or a configuration file, else None."""
    from msmatool.formats.atomic import same_file

    if not keep_output:
        return None
    inputs = [item.log]
    for name in ("validate", "log"):
        spec = getattr(resolved, name, None)
        if isinstance(spec, LogSpec):
            inputs.append(spec.source)
    model = getattr(resolved, "model", None)
    if isinstance(model, str):
        inputs.append(model)
    settings = getattr(resolved, "settings", None)
    inputs += list(getattr(settings, "config_paths", ()))
    plant = getattr(getattr(settings, "plant_spec", None), "source", None)
    if isinstance(plant, str) and plant != "synthetic":
        inputs.append(plant)
    for source in inputs:
        if source != "-" and same_file(source, target):
            return BatchRow(item.name, item.log, status="error", error=(
                f"{target}: the result would overwrite an input of this batch ({source}); "
                "give another --out"))
    return None


def _refused(item: BatchItem) -> Optional[BatchRow]:
    """The error row of an item whose manifest line was refused, else None."""
    if item.problem is not None:
        return BatchRow(item.name, item.log, status="error", error=item.problem)
    if item.log == "-":
        return BatchRow(item.name, item.log, status="error",
                        error="a batch reads files, not stdin")
    return None


def _missing(item: BatchItem, specs) -> Optional[BatchRow]:
    """The error row of an item one of whose logs is not a file here, else None."""
    for spec in specs:
        if spec is not None and not Path(spec.source).is_file():
            return BatchRow(item.name, item.log, status="error", error=(
                f"{spec.source}: no such file" if not Path(spec.source).exists()
                else f"{spec.source}: is not a file"))
    return None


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


def _file_sha256(path: str) -> str:
    with open(path, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()


def _task(index: int, item: BatchItem, resolved, keep_output: bool,
          ship: bool = True) -> BatchTask:
    """The task, with the log's (and a validation log's) bytes inside when ``ship`` (workers
    that cannot see this machine's files): read here, at submission, so that only a window of
    logs is in memory at once. Workers on this machine read the files themselves (through a
    local pool's pipe, a log's bytes would cost both ends more than reading it)."""
    def shipped(spec):
        return replace(spec, content=Path(spec.source).read_bytes())

    if not ship or not isinstance(getattr(resolved, "log", None), LogSpec):
        return BatchTask(index, item.name, item.log, resolved, keep_output)
    validate = getattr(resolved, "validate", None)
    try:
        shipped_request = replace(resolved, log=shipped(resolved.log))
        if validate is not None:
            shipped_request = replace(shipped_request, validate=shipped(validate))
    except OSError as exc:  # a row of its own, never a worker reading another file
        return BatchTask(index, item.name, item.log, resolved, keep_output,
                         problem=f"{exc.filename}: cannot read it ({exc.strerror})")
    return BatchTask(index, item.name, item.log, shipped_request, keep_output)
