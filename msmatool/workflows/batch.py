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
from msmatool.workflows.executors import ExecutorSpec, TaskFailure, open_executor
from msmatool.workflows.identify import IdentifyOptions, identify_request
from msmatool.workflows.inputs import make_folder, write_output
from msmatool.workflows.settings import number_list, number_or_auto

SUMMARY_NAME = "summary.csv"
#: threads writing model files while the results come in
WRITERS = 4
#: the columns of summary.csv (and the keys of a row's JSON), in order
SUMMARY_COLUMNS = (
    "name", "log", "log_sha256", "status", "resumed", "play_order", "deadzone_order",
    "nrmse_percent", "max_error_percent_of_range", "validation_nrmse_percent",
    "validation_max_error_percent_of_range", "seconds", "model", "warnings", "error",
)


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


@dataclass(frozen=True)
class BatchItem:
    """One log of a batch: its name (the model file's stem), its path, its options.

    ``problem`` is the one-line reason it cannot run (a refused manifest value), if any.
    """

    name: str
    log: str
    options: IdentifyOptions
    problem: Optional[str] = None


def items_from_logs(logs, options: IdentifyOptions) -> list:
    """One item per log given on the command line, named by its file's stem."""
    if not logs:
        raise UsageError("give at least one log, or --manifest FILE.csv", setting="manifest")
    items = [BatchItem(_stem(log), log, options) for log in logs]
    _check_names(items, "two logs have the same file name '{name}'; give them names in a "
                        "--manifest (column name)", UsageError)
    return items


def items_from_manifest(path: str, options: IdentifyOptions) -> list:
    """One item per manifest row: the row's options over ``options`` (the command line's).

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
    known = {"log", "name", *MANIFEST_OPTIONS, *MANIFEST_LOG_OPTIONS}
    unknown = [name for name in columns if name not in known]
    if unknown:
        raise DataError(f"{path}: unknown manifest column '{unknown[0]}' (the columns are log, "
                        f"name and identify's options: {', '.join(sorted(known - {'log', 'name'}))})")
    if len(set(columns)) != len(columns):
        raise DataError(f"{path}: a manifest column appears twice")
    folder = source.parent
    items = []
    for number, raw in enumerate(reader, start=2):  # line 1 is the header
        row = {key.strip(): (value or "").strip() for key, value in raw.items()
               if key is not None}
        if not row.get("log"):
            raise DataError(f"{path}: line {number} has no log")
        log = str(folder / row["log"]) if not Path(row["log"]).is_absolute() else row["log"]
        name = row.get("name") or _stem(log)
        try:
            items.append(BatchItem(name, log, _row_options(row, options, folder)))
        except MsmaError as exc:
            setting = getattr(exc, "setting", None)
            where = f"column {_column_of(setting)}: " if setting else ""
            items.append(BatchItem(name, log, options,
                                   problem=f"manifest line {number}: {where}{exc}"))
    if not items:
        raise DataError(f"{path}: the manifest lists no log")
    _check_names(items, f"{path}: the name '{{name}}' appears twice; model files are named "
                        "by it", DataError)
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


def _check_names(items, message: str, error: type) -> None:
    """Refuse names that cannot name a model file, and the same name twice (``error``, with
    ``message``: a usage error for logs given on the command line, a data error for a
    manifest's)."""
    seen = set()
    for item in items:
        bad = (not item.name or item.name in (".", "..") or "/" in item.name
               or "\\" in item.name)
        if bad:
            raise DataError(f"'{item.name}' cannot name a model file (give a plain name)")
        if item.name in seen or f"{item.name}.json" == SUMMARY_NAME:
            raise error(message.format(name=item.name))
        seen.add(item.name)


# ----------------------------------------------------------------------------- rows
@dataclass(frozen=True)
class BatchRow:
    """One log's line of the summary (see :data:`SUMMARY_COLUMNS`)."""

    name: str
    log: str
    log_sha256: Optional[str] = None
    status: str = "ok"
    resumed: bool = False
    play_order: Optional[int] = None
    deadzone_order: Optional[int] = None
    nrmse_percent: Optional[float] = None
    max_error_percent_of_range: Optional[float] = None
    validation_nrmse_percent: Optional[float] = None
    validation_max_error_percent_of_range: Optional[float] = None
    seconds: Optional[float] = None
    model: Optional[str] = None
    warnings: str = ""
    error: str = ""

    def to_dict(self) -> dict:
        return {name: getattr(self, name) for name in SUMMARY_COLUMNS}


def _row_of(name: str, log: str, document, **extra) -> BatchRow:
    fit = document.fit
    validation = fit.get("validation")
    return BatchRow(
        name=name, log=log, log_sha256=document.provenance.get("input_sha256"),
        play_order=document.model.play.order, deadzone_order=document.model.deadzone.order,
        nrmse_percent=fit["nrmse_percent"],
        max_error_percent_of_range=fit["max_error_percent_of_range"],
        validation_nrmse_percent=None if validation is None else validation["nrmse_percent"],
        validation_max_error_percent_of_range=(
            None if validation is None else validation["max_error_percent_of_range"]),
        **extra)


@dataclass(frozen=True)
class IdentifyTask:
    """What a worker needs for one log: the request with the log's bytes inside it."""

    index: int
    name: str
    log: str
    request: object  # IdentifyRequest


@dataclass(frozen=True)
class TaskOutcome:
    """What a worker sends back: the row, and the model file's text when it succeeded."""

    row: BatchRow
    model_json: Optional[str] = None


def identify_task(task: IdentifyTask) -> TaskOutcome:
    """Identify one log (runs in a worker). Every failure becomes the row's error."""
    from msmatool.workflows.identify import run_identify

    started = time.perf_counter()
    try:
        outcome = run_identify(task.request)
    except MsmaError as exc:
        return TaskOutcome(BatchRow(task.name, task.log, _sha256(task.request.log.content),
                                    status="error", error=str(exc),
                                    seconds=time.perf_counter() - started))
    except (ArithmeticError, ValueError, MemoryError) as exc:
        return TaskOutcome(BatchRow(task.name, task.log, _sha256(task.request.log.content),
                                    status="error", error=f"{type(exc).__name__}: {exc}",
                                    seconds=time.perf_counter() - started))
    row = _row_of(task.name, task.log, outcome.document,
                  seconds=time.perf_counter() - started, warnings=" | ".join(outcome.warnings))
    return TaskOutcome(row, outcome.document.to_json())


def _sha256(content: Optional[bytes]) -> Optional[str]:
    return None if content is None else hashlib.sha256(content).hexdigest()


# ----------------------------------------------------------------------------- the batch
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


@dataclass(frozen=True, eq=False)
class BatchOutcome:
    """Every log's row, in the order given; the summary file written."""

    rows: tuple
    summary_path: str
    executor: str
    seconds: float

    @property
    def failed(self) -> list:
        return [row for row in self.rows if row.status != "ok"]

    def to_dict(self) -> dict:
        return {"summary": self.summary_path, "logs": len(self.rows),
                "failed": len(self.failed), "rows": [row.to_dict() for row in self.rows]}

    def summary(self) -> str:
        resumed = sum(row.resumed for row in self.rows)
        done = len(self.rows) - len(self.failed)
        lines = [f"batch identify: {done} of {len(self.rows)} logs identified"
                 + (f" ({resumed} already done, resumed)" if resumed else "")
                 + f" {self.executor} in {self.seconds:.1f} s; summary in "
                   f"{self.summary_path}"]
        lines += [f"  failed: {row.name}: {row.error}" for row in self.failed]
        return "\n".join(lines)


def summary_csv(rows) -> str:
    """The rows as CSV text (empty cells for values a row does not have)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(SUMMARY_COLUMNS)
    for row in rows:
        values = row.to_dict()
        writer.writerow(["" if values[name] is None else
                         (f"{values[name]:.6g}" if isinstance(values[name], float)
                          else str(values[name]).lower() if isinstance(values[name], bool)
                          else values[name]) for name in SUMMARY_COLUMNS])
    return buffer.getvalue()


def run_batch_identify(request: BatchRequest,
                       progress: Optional[Callable] = None) -> BatchOutcome:
    """Identify every item's log; write its model file and the summary.

    Parameters
    ----------
    progress : callable (stage, done, total, failed), optional
    """
    started = time.perf_counter()
    out = Path(request.out_dir)
    if out.exists() and not out.is_dir():
        raise DataError(f"{request.out_dir}: is a file, not a folder for the model files")
    # the executor first: an unreachable cluster is refused before anything is written
    with open_executor(request.executor) as executor:
        make_folder(out)
        from msmatool.formats.atomic import check_writable

        check_writable(out / SUMMARY_NAME)
        rows: list = [None] * len(request.items)
        try:
            _identify_all(request, out, executor, progress, rows)
        except KeyboardInterrupt:
            # what finished is on disk; the summary says what did not, then Ctrl-C goes on
            write_output(str(out / SUMMARY_NAME), summary_csv([
                row if row is not None else BatchRow(
                    item.name, item.log, status="interrupted",
                    error="interrupted before it finished: run again with --resume")
                for item, row in zip(request.items, rows)]))
            raise
        write_output(str(out / SUMMARY_NAME), summary_csv(rows))
    return BatchOutcome(tuple(rows), str(out / SUMMARY_NAME), request.executor.describe(),
                        time.perf_counter() - started)


def _identify_all(request: BatchRequest, out: Path, executor, progress, rows: list) -> None:
    """Fill ``rows`` with every item's row, in order: resolved and resumed here, identified
    by ``executor``, each model file written as its result arrives."""
    report = progress or (lambda stage, done, total, failed=0: None)
    pending = []  # (row index, item, request): what a worker must do
    for index, item in enumerate(request.items):
        row = _prepare(item, request, out)
        if isinstance(row, BatchRow):
            rows[index] = row
        else:
            pending.append((index, item, row))
    failed = sum(row.status != "ok" for row in rows if row is not None)
    done = len(request.items) - len(pending)
    report("logs", done, len(request.items), failed)

    def tasks():
        for index, item, resolved in pending:
            yield _task(index, item, resolved)

    def write(index: int, row: BatchRow, path: Path, text: str) -> None:
        try:
            write_output(str(path), text)
            rows[index] = replace(row, model=str(path))
        except MsmaError as exc:
            rows[index] = replace(row, status="error", error=str(exc))

    def arrived(position: int, outcome) -> None:
        nonlocal done, failed
        index, item, _resolved = pending[position]
        if isinstance(outcome, TaskFailure):
            outcome = TaskOutcome(BatchRow(item.name, item.log, status="error",
                                           error=outcome.message))
        rows[index] = outcome.row
        if outcome.model_json is not None:
            writes.append(writer.submit(write, index, outcome.row, out / f"{item.name}.json",
                                        outcome.model_json))
        done += 1
        failed += outcome.row.status != "ok"
        report("logs", done, len(request.items), failed)

    if pending:
        from concurrent.futures import ThreadPoolExecutor

        # each model file is written (and synced: it must survive a killed machine) on a
        # thread beside the next results, not in their way
        writes = []
        with ThreadPoolExecutor(max_workers=WRITERS, thread_name_prefix="msmatool-write") \
                as writer:
            executor.run(identify_task, tasks(), len(pending), arrived)
        for future in writes:
            future.result()


def _prepare(item: BatchItem, request: BatchRequest, out: Path):
    """The item's resolved request, or its finished row (an error, or a resumed model)."""
    if item.problem is not None:
        return BatchRow(item.name, item.log, status="error", error=item.problem)
    try:
        resolved = identify_request(item.log, item.options, request.config_path)
        if item.log == "-" or resolved.validate is not None and resolved.validate.source == "-":
            raise UsageError("a batch reads files, not stdin", setting="log")
    except MsmaError as exc:
        return BatchRow(item.name, item.log, status="error", error=str(exc))
    for spec in (resolved.log, resolved.validate):
        if spec is not None and not Path(spec.source).is_file():
            return BatchRow(item.name, item.log, status="error", error=(
                f"{spec.source}: no such file" if not Path(spec.source).exists()
                else f"{spec.source}: is not a file"))
    if request.resume:
        resumed = _resumed(item, resolved, out / f"{item.name}.json")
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
    return _row_of(item.name, item.log, document, resumed=True, model=str(path))


def _file_sha256(path: str) -> str:
    with open(path, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()


def _task(index: int, item: BatchItem, resolved) -> IdentifyTask:
    """The task with the log's (and the validation log's) bytes inside: read here, at
    submission, so that only a window of logs is in memory at once."""
    def shipped(spec):
        try:
            return replace(spec, content=Path(spec.source).read_bytes())
        except OSError:
            return spec  # unreadable here: the worker's own read names the problem

    request = replace(resolved, log=shipped(resolved.log),
                      validate=None if resolved.validate is None else shipped(resolved.validate))
    return IdentifyTask(index, item.name, item.log, request)

