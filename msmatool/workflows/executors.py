"""Where independent tasks run: in this process, on a local process pool, or on a Dask cluster.

Every parallel use case (``batch``, ``tune``'s candidates, ``identify --orders auto``'s
candidates) hands an :class:`Executor` a top-level function and picklable tasks, and gets the
results back **in task order**, whatever the executor and the number of workers: a task's
result depends only on the task (the tasks carry their own seeds), so the outcome is the same
on one core, two cores or a hundred workers.

Tasks are submitted through a bounded window (a few per worker), so that a batch of ten
thousand logs never holds ten thousand logs in memory or in the scheduler at once.

Faults
------
* A task that raises is a :class:`TaskFailure` in its place, never a lost result: the caller
  decides whether that is an error row (``batch``) or an error (``tune``).
* A local worker process that dies takes its pool with it; the tasks in flight are run again
  on a fresh pool, one at a time, so that a task that kills its worker by itself is found:
  it fails after :data:`POOL_RESTARTS` more deaths, and the others are not charged.
* A Dask worker that dies has its tasks rescheduled by the scheduler on the other workers.
* An unreachable scheduler is an :class:`ExecutorError` naming the address, raised before any
  task is submitted.
"""

from __future__ import annotations

import logging
import os
import re
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator, Optional

from msmatool.errors import MsmaError, UsageError

EXECUTORS = ("local", "dask")
#: the largest local pool (a typo like --jobs 2000 would fork a machine to death)
MAX_JOBS = 256
#: times a task that kills its worker on its own is run again before it counts as failed
POOL_RESTARTS = 2
#: tasks in flight per worker: enough to keep a worker busy across a round trip
WINDOW_PER_WORKER = 2
#: seconds to reach a Dask scheduler (and for it to have a worker) before giving up
CONNECT_TIMEOUT_S = 10.0
_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


class ExecutorError(MsmaError):
    """The executor cannot run tasks at all (no scheduler, no worker, another version)."""


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised instead of returning: its place in the results."""

    index: int
    message: str


@dataclass(frozen=True)
class ExecutorSpec:
    """Where to run: what the user chose, checked, picklable.

    Attributes
    ----------
    kind : {"local", "dask"}
    jobs : int, optional
        Local worker processes (None: the machine's core count; 1: in this process).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running ``dask.distributed`` scheduler (kind "dask").
    """

    kind: str = "local"
    jobs: Optional[int] = None
    scheduler: Optional[str] = None

    def __post_init__(self):
        if self.kind not in EXECUTORS:
            raise UsageError(f"must be one of {', '.join(EXECUTORS)}, got {self.kind!r}",
                             setting="executor")
        if self.jobs is not None and (isinstance(self.jobs, bool) or not isinstance(self.jobs, int)
                                      or not 1 <= self.jobs <= MAX_JOBS):
            raise UsageError(f"must be an integer in 1 .. {MAX_JOBS}, got {self.jobs!r}",
                             setting="jobs")
        if self.kind == "local" and self.scheduler is not None:
            raise UsageError("a scheduler address is for --executor dask", setting="scheduler")
        if self.kind == "dask":
            if self.scheduler is None:
                raise UsageError("--executor dask needs --scheduler tcp://HOST:PORT",
                                 setting="scheduler")
            match = _ADDRESS.match(self.scheduler)
            if match is None or not 0 < int(match.group(3)) < 65536:
                raise UsageError(f"must be tcp://HOST:PORT (or tls://), got "
                                 f"{self.scheduler!r}", setting="scheduler")
            if self.jobs is not None:
                raise UsageError("--jobs sizes the local pool; a Dask cluster's workers are "
                                 "its own (start more with dask worker)", setting="jobs")

    @property
    def local_jobs(self) -> int:
        """The local pool's size (the core count when not given)."""
        from msmatool.hysteresis.blas import available_cores

        return self.jobs if self.jobs is not None else available_cores()

    def describe(self) -> str:
        if self.kind == "dask":
            return f"on the Dask cluster at {self.scheduler}"
        jobs = self.local_jobs
        return "in this process" if jobs == 1 else f"on {jobs} local processes"


class Executor:
    """Runs ``function(task)`` for every task; see the module docstring.

    Use as a context manager (:func:`open_executor`); :meth:`run` may be called many times.
    """

    workers: int = 1
    #: whether a task travels to another process (then grouping small tasks pays)
    ships_tasks: bool = True

    def run(self, function: Callable, tasks: Iterable, total: int,
            on_result: Optional[Callable[[int, object], None]] = None) -> list:
        """The results of ``function`` over ``tasks``, in task order.

        Parameters
        ----------
        function : top-level (picklable) callable of one task
        tasks : iterable of picklable tasks
            Consumed lazily, a window at a time.
        total : int
            How many tasks ``tasks`` yields.
        on_result : callable (index, result), optional
            Called in this process as each result arrives (in completion order), e.g. to
            write it or to advance a progress bar.

        Returns
        -------
        list
            ``total`` entries: each task's return value, or a :class:`TaskFailure`.
        """
        results = [None] * total
        for index, result in self._completed(function, enumerate(tasks), total):
            results[index] = result
            if on_result is not None:
                on_result(index, result)
        return results

    def _completed(self, function, indexed_tasks, total) -> Iterator[tuple]:
        raise NotImplementedError  # every executor below implements it

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _failure(index: int, exc: BaseException) -> TaskFailure:
    return TaskFailure(index, f"{type(exc).__name__}: {_first_line(exc)}".rstrip(": "))


class InProcessExecutor(Executor):
    """The tasks one after another in this process (``--jobs 1``): no start-up, no pickling."""

    ships_tasks = False

    def _completed(self, function, indexed_tasks, total):
        for index, task in indexed_tasks:
            try:
                yield index, function(task)
            except (KeyboardInterrupt, MemoryError):
                raise
            except Exception as exc:  # a task's failure is its result, as on a pool
                yield index, _failure(index, exc)


class LocalPoolExecutor(Executor):
    """A pool of ``jobs`` worker processes.

    The workers are forked from this process where the platform can (Linux), so they start
    with its modules imported: a fork server or spawned interpreters would first import numpy,
    scipy and msmatool again, about a second before the first task, which is a large share of
    a batch of short identifications. What this process's threads hold does not reach them:
    the workers never print (the progress bar's lock), and the log reader's hashing thread is
    re-created in a forked child (``formats/logs.py``).
    """

    def __init__(self, jobs: int):
        self.workers = jobs

    def _pool(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        return ProcessPoolExecutor(max_workers=self.workers,
                                   mp_context=multiprocessing.get_context(method))

    def _completed(self, function, indexed_tasks, total):
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        window = max(1, self.workers * WINDOW_PER_WORKER)
        pending = {}  # future -> (index, task)
        suspects = []  # (index, task) in flight when a worker died: re-run one at a time
        attempts = {}  # index -> times its run broke the pool
        pool = self._pool()
        try:
            while True:
                # after a death, the suspects run alone, one by one, so that only a task that
                # kills its worker by itself is charged with it (and the others go on)
                while suspects and not pending:
                    item = suspects.pop(0)
                    pending[pool.submit(function, item[1])] = item
                while not suspects and len(pending) < window:
                    item = next(indexed_tasks, None)
                    if item is None:
                        break
                    pending[pool.submit(function, item[1])] = item
                if not pending:
                    return
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                broken = []
                for future in done:
                    index, task = pending.pop(future)
                    try:
                        yield index, future.result()
                    except BrokenProcessPool:
                        broken.append((index, task))
                    except Exception as exc:
                        yield index, _failure(index, exc)
                if broken:
                    # every task still pending on the broken pool is lost with it
                    lost = broken + list(pending.values())
                    pending.clear()
                    pool.shutdown(wait=True, cancel_futures=True)
                    pool = self._pool()
                    alone = len(lost) == 1
                    for index, task in lost:
                        if alone:  # it ran by itself: its own run killed the worker
                            attempts[index] = attempts.get(index, 0) + 1
                        if attempts.get(index, 0) > POOL_RESTARTS:
                            yield index, TaskFailure(index, "its worker process died each "
                                                            "time it ran it (killed, or out "
                                                            "of memory)")
                        else:
                            suspects.append((index, task))
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """The tasks on a running ``dask.distributed`` scheduler's workers."""

    def __init__(self, address: str, timeout_s: Optional[float] = None):
        timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
        try:
            from distributed import Client
        except ImportError:
            raise ExecutorError("--executor dask needs dask and distributed: pip install "
                                "'msmatool[distributed]'") from None
        self.address = address
        try:
            self.client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(f"cannot reach the Dask scheduler at {address} ("
                                f"{_first_line(exc) or type(exc).__name__})") from None
        try:
            self.client.wait_for_workers(1, timeout=timeout_s)
        except (OSError, TimeoutError):
            self.client.close()
            raise ExecutorError(f"the Dask scheduler at {address} has no worker after "
                                f"{timeout_s:g} s: start one with dask worker {address}") \
                from None
        self._check_workers()
        self.workers = max(1, sum(self.client.nthreads().values()))
        self._batch = f"msmatool-{os.getpid()}-{time.time_ns()}"
        self._runs = 0
        # distributed logs a lost connection as multi-line ERROR records on stderr; the lost
        # scheduler is reported once, as this module's one-line error
        self._levels = {name: logging.getLogger(name).level
                        for name in ["distributed", *logging.root.manager.loggerDict]
                        if name == "distributed" or name.startswith("distributed.")}
        for name in self._levels:
            logging.getLogger(name).setLevel(logging.CRITICAL)

    def _check_workers(self):
        from msmatool import __version__

        try:
            versions = self.client.run(worker_version)
        except Exception as exc:
            self.client.close()
            raise ExecutorError(f"the workers of {self.address} cannot run msmatool "
                                f"({_first_line(exc)}): install it on every worker") from None
        wrong = {worker: version for worker, version in versions.items()
                 if version != __version__}
        if wrong:
            self.client.close()
            worker, version = next(iter(wrong.items()))
            raise ExecutorError(f"worker {worker} of {self.address} runs msmatool {version}, "
                                f"this is {__version__}: install the same version everywhere")

    def share(self, value):
        """A handle to ``value`` placed once on every worker (pass it to :meth:`submit`)."""
        return self.client.scatter(value, broadcast=True)

    def submit(self, function, *args):
        """``function(*args)`` on a worker (shared handles resolved there): a future."""
        return self.client.submit(function, *args, pure=False)

    def _completed(self, function, indexed_tasks, total):
        from distributed import as_completed

        window = max(1, self.workers * WINDOW_PER_WORKER)
        index_of = {}
        stream = as_completed(loop=self.client.loop)
        self._runs += 1
        run = self._runs  # keys unique to this run: an earlier run's may not be released yet

        def submit() -> bool:
            item = next(indexed_tasks, None)
            if item is None:
                return False
            index, task = item
            future = self.client.submit(function, task, key=f"{self._batch}-{run}-{index}",
                                        pure=False)
            index_of[future.key] = index
            stream.add(future)
            return True

        in_flight = 0
        while in_flight < window and submit():
            in_flight += 1
        for future in stream:
            index = index_of.pop(future.key)
            if future.status == "finished":
                yield index, future.result()
            elif future.status == "error" and future.exception() is not None:
                # an exception in the task, or a task that killed every worker it ran on
                yield index, _failure(index, future.exception())
            else:  # cancelled: the scheduler is gone (or dropped the task)
                raise self.lost()
            future.release()
            submit()

    def lost(self) -> ExecutorError:
        """The error of a run whose scheduler went away with tasks in flight."""
        return ExecutorError(f"lost the Dask scheduler at {self.address} with tasks still "
                             "running: what finished is kept (a batch: run it again with "
                             "--resume)")

    def failure_of(self, exc: BaseException) -> Optional[ExecutorError]:
        """The ExecutorError an exception from a cluster future stands for, or None when it is
        the task's own (a connection closed, a cancelled future, a task that killed every
        worker it ran on)."""
        names = {type(exc).__name__ for exc in (exc, exc.__cause__) if exc is not None}
        if names & {"FutureCancelledError", "CancelledError", "CommClosedError"}:
            return self.lost()
        if "KilledWorker" in names:
            return ExecutorError(f"a task killed every Dask worker it ran on at "
                                 f"{self.address} ({_first_line(exc)})")
        return None

    def __exit__(self, *exc):
        try:
            self.client.close()
        finally:
            for name, level in self._levels.items():
                logging.getLogger(name).setLevel(level)
        return False


def worker_version() -> str:
    """msmatool's version where this runs (asked of every Dask worker before a batch)."""
    from msmatool import __version__

    return __version__


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else ""


def open_executor(spec: ExecutorSpec) -> Executor:
    """The executor ``spec`` names (a context manager: close it when done)."""
    if spec.kind == "dask":
        return DaskExecutor(spec.scheduler)
    jobs = spec.local_jobs
    return InProcessExecutor() if jobs == 1 else LocalPoolExecutor(jobs)
