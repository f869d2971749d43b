"""How a batch runs: prepares its items, cuts them into chunks for the executor, writes the results.

Each returned file is written atomically as it arrives, so an interrupted batch leaves only
whole files behind, and the summary says which items did not finish.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Optional

from msmatool.errors import DataError, MsmaError
from msmatool.workflows.batch_items import BatchItem
from msmatool.workflows.batch_summary import (
    IDENTIFY, PREDICT, SIMULATE, SUMMARY_NAME, BatchKind, BatchOutcome, BatchRow, summary_csv,
)
from msmatool.workflows.batch_tasks import BatchChunk, BatchTask, TaskOutcome, run_chunk
from msmatool.workflows.executors import ExecutorError, ExecutorSpec, TaskFailure, open_executor
from msmatool.workflows.inputs import LogSpec, make_folder, write_output

#: threads writing model files while the results come in
WRITERS = 4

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
                            f"batch {kind.command} would replace: give another -o")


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
                "give another -o"))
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
