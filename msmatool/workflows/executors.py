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
#: tries to hand a bulky task to a Dask worker before the cluster counts as unusable
PLACE_ATTEMPTS = 10
#: seconds to reach a Dask scheduler (and for it to have a worker) before giving up
CONNECT_TIMEOUT_S = 10.0
_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")

#: Dask settings recommended for the scheduler and workers of a cluster that runs msmatool
#: (docs/batches.md, "Pointing msmatool at a cluster"). A task is tens of milliseconds of compiled code
#: on one core per worker; Dask's defaults sample each worker's stack every 10 ms (its
#: statistical profiler, which takes the GIL from the task), read every process's memory
#: every 100 ms and its system counters every 500 ms. On a machine with no core to spare
#: that is CPU taken from the tasks: idle, a 2-worker LocalCluster used 0.17 of a core with
#: the defaults and 0.05 with these.
#:
#: A nanny also starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536``, to hand freed memory
#: back to the system early. Setting any of glibc's malloc thresholds freezes the size above
#: which an allocation is a fresh ``mmap`` at 128 KiB, so every large numpy temporary of an
#: identification (a log's play outputs, its Gram blocks) is mapped, faulted in page by page
#: and unmapped again: about 800 more page faults per 8,000-sample log, and the same batch ran
#: 10-20 % slower in one process (2.45-2.64 s against 2.92-2.96 s for 100 logs). The setting
#: is removed here (None: the nanny does not set the variable), which leaves glibc's own
#: adaptive threshold; a worker then keeps more freed memory for re-use. A nanny writes the
#: variables it sets into its own process's environment and leaves them there, so a process
#: that ran a nanny with the defaults passes them on to every later one. In a program, import
#: ``distributed`` before ``dask.config.set(DASK_CLUSTER_SETTINGS)``: Dask restores its
#: configuration on leaving the block by removing what was not there on entering it.
DASK_CLUSTER_SETTINGS = {
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
}


def dask_cluster_environment() -> dict:
    """:data:`DASK_CLUSTER_SETTINGS` as the environment variables ``dask scheduler`` and
    ``dask worker`` read (``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``, …).

    Dask lowercases a variable's name into its key, so a setting under an upper-case name (an
    environment variable a nanny passes on) is given as its parent's value, a Python dict
    literal that Dask merges into its defaults."""
    def variable(parts) -> str:
        return "DASK_" + "__".join(part.upper().replace("-", "_") for part in parts)

    environment, nested = {}, {}
    for key, value in DASK_CLUSTER_SETTINGS.items():
        *parents, leaf = key.split(".")
        if leaf == leaf.lower():
            environment[variable([*parents, leaf])] = str(value)
        else:
            nested.setdefault(variable(parents), {})[leaf] = value
    environment.update({name: repr(values) for name, values in nested.items()})
    return environment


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
        from msmatool.hysteresis.threads import available_cores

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
    #: whether the tasks run where this process's files are (a log can go by its path)
    sees_our_files: bool = True

    def run(self, function: Callable, tasks: Iterable, total: int,
            on_result: Optional[Callable[[int, object], None]] = None,
            bulky: bool = False) -> list:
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
        bulky : bool
            The tasks carry megabytes (a batch's logs): a cluster receives each straight on
            the worker that runs it, not through its scheduler (see :class:`DaskExecutor`).

        Returns
        -------
        list
            ``total`` entries: each task's return value, or a :class:`TaskFailure`.
        """
        results = [None] * total
        for index, result in self._completed(function, enumerate(tasks), total, bulky):
            results[index] = result
            if on_result is not None:
                on_result(index, result)
        return results

    def _completed(self, function, indexed_tasks, total, bulky) -> Iterator[tuple]:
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

    def _completed(self, function, indexed_tasks, total, bulky):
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
    re-created in a forked child (``formats/logs/log_files.py``).
    """

    def __init__(self, jobs: int):
        self.workers = jobs

    def _pool(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        return ProcessPoolExecutor(max_workers=self.workers,
                                   mp_context=multiprocessing.get_context(method))

    def _completed(self, function, indexed_tasks, total, bulky):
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

    sees_our_files = False  # workers on other machines: a batch sends its logs' bytes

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
        #: bulky tasks go straight to their worker until one cannot be reached that way
        self._direct = True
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

    def _completed(self, function, indexed_tasks, total, bulky):
        from distributed import as_completed

        window = max(1, self.workers * WINDOW_PER_WORKER)
        in_flight = {}  # future key -> (index, task, its scattered copy or None, worker)
        alone = set()  # keys of bulky tasks running by themselves on their worker
        suspects = []  # (index, task): bulky tasks lost with a worker, to run alone next
        deaths = {}  # index -> times its worker died while it ran alone there
        tries = {}  # index -> times a bulky task was submitted (its key's suffix)
        held = []  # the next task, taken but not placed yet
        stream = as_completed(loop=self.client.loop)
        self._runs += 1
        run = self._runs  # keys unique to this run: an earlier run's may not be released yet

        def submit(index, task, by_itself=False) -> bool:
            key = f"{self._batch}-{run}-{index}"
            if not bulky:
                future = self.client.submit(function, task, key=key, pure=False)
                in_flight[future.key] = (index, task, None, None)
            else:
                # megabytes of logs through the scheduler cost this process about 9 ms of CPU
                # per MB (it receives and forwards them); sent straight to the worker with the
                # fewest tasks, they cost a tenth of that
                placed = self._place(task, in_flight, alone, idle_only=by_itself)
                if placed is None:
                    return False
                worker, copy = placed
                tries[index] = tries.get(index, 0) + 1
                # the worker is a preference: a worker retired gracefully hands its copy on,
                # and the task must be free to follow it
                future = self.client.submit(function, copy, pure=False, workers=[worker],
                                            allow_other_workers=True,
                                            key=f"{key}-{tries[index]}")
                in_flight[future.key] = (index, task, copy, worker)
                if by_itself:
                    alone.add(future.key)
            stream.add(future)
            return True

        def fill() -> None:
            # after a death the lost tasks run alone, each on an idle worker, so that only a
            # task that kills its worker by itself is charged with it (as on the local pool)
            while suspects and submit(*suspects[0], by_itself=True):
                suspects.pop(0)
            while not suspects and len(in_flight) < window:
                item = held.pop() if held else next(indexed_tasks, None)
                if item is None:
                    return
                if not submit(*item):  # every worker runs a lost task alone: wait
                    held.append(item)
                    return

        try:
            yield from self._collect(stream, in_flight, alone, suspects, deaths, held, fill)
        finally:  # an error, a lost scheduler or a consumer that stopped: nothing left behind
            for future in list(stream.futures):
                future.release()
            for _index, _task, copy, _worker in in_flight.values():
                if copy is not None:
                    copy.release()

    def _collect(self, stream, in_flight, alone, suspects, deaths, held, fill):
        """The results of :meth:`_completed`'s tasks as they finish (its loop)."""
        fill()
        for future in stream:
            index, task, copy, _worker = in_flight.pop(future.key)
            ran_alone = future.key in alone
            alone.discard(future.key)
            finished, value = _outcome_of(future)
            future.release()
            if copy is not None:
                copy.release()
            if finished:
                yield index, value
            elif value is not None:
                # an exception in the task, or a task that killed every worker it ran on
                yield index, _failure(index, value)
            elif copy is not None and self.client.status == "running":
                # the worker holding the task's copy (or its result) died: the scheduler cannot
                # run a task again from a scattered input, so it cancelled it; run it again
                # elsewhere, as Dask would have
                deaths[index] = deaths.get(index, 0) + ran_alone
                if deaths[index] > POOL_RESTARTS:
                    yield index, TaskFailure(index, "its Dask worker died each time it ran it "
                                                    "(killed, or out of memory)")
                else:
                    suspects.append((index, task))
            else:  # cancelled: the scheduler is gone (or dropped the task)
                raise self.lost()
            fill()
            while (suspects or held) and not in_flight:  # every worker is gone: wait
                self._place_wait()
                fill()

    def _place(self, task, in_flight, alone, idle_only=False) -> Optional[tuple]:
        """(worker, the task's copy scattered to it): the current worker with the fewest tasks
        in flight per thread, none of them running alone (``idle_only``: a worker with no
        task at all; None when there is none)."""
        from collections import Counter

        for attempt in range(PLACE_ATTEMPTS):
            try:
                threads = self.client.nthreads()  # asks the scheduler: fails if it is gone
            except Exception:  # noqa: BLE001 - whatever the comm raised, the scheduler is lost
                raise self.lost() from None
            load = Counter(worker for *_, worker in in_flight.values())
            busy_alone = {in_flight[key][3] for key in alone}
            free = sorted(worker for worker in threads if worker not in busy_alone
                          and (load[worker] == 0 or not idle_only))
            if not free:
                if idle_only or threads:
                    return None
                self._place_wait()  # every worker died at once: wait for one to come back
                continue
            worker = min(free, key=lambda name: load[name] / threads[name])
            try:
                [copy] = self.client.scatter([task], workers=[worker], direct=self._direct,
                                             hash=False)
                return worker, copy
            except Exception:  # noqa: BLE001 - the worker left between the question and the
                # scatter (its comm closed, refused or timed out): ask again
                if self.client.status != "running":
                    raise self.lost() from None
                try:
                    still_there = worker in self.client.nthreads()
                except Exception:  # noqa: BLE001 - the scheduler went too
                    raise self.lost() from None
                if still_there and self._direct:
                    # a worker this process cannot reach itself (behind a gateway, a tunnel,
                    # a container's network): send the logs through the scheduler from now on
                    self._direct = False
                    continue
                time.sleep(0.2 * (attempt + 1))
        raise ExecutorError(f"no worker of the Dask cluster at {self.address} could take a "
                            f"task in {PLACE_ATTEMPTS} attempts (are they dying?)")

    def _place_wait(self) -> None:
        """Wait for the cluster to have a worker again (nannies restart the dead ones)."""
        try:
            self.client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError):
            raise ExecutorError(f"the Dask cluster at {self.address} has no worker left "
                                f"after {CONNECT_TIMEOUT_S:g} s") from None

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


def _outcome_of(future) -> tuple:
    """(True, the result) of a finished Dask future; (False, the exception) of one whose task
    raised; (False, None) of one cancelled, or whose result was lost with its worker before
    it arrived (asking such a future raises instead of answering)."""
    try:
        if future.status == "finished":
            return True, future.result()
        if future.status == "error":
            return False, future.exception()
    except Exception:  # noqa: BLE001 - FutureCancelledError, CancelledError: nothing came
        pass
    return False, None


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
