"""Batches of logs on one process, a local pool and a Dask LocalCluster (issue 13's targets).

    python benchmarks/bench_batch.py [--logs 200] [--samples 8000] [--rounds 4] [--skip-dask]

Each comparison runs both sides ``--rounds`` times, alternately, and compares their best walls:
on a shared two-core machine one run's wall moves by 10-20 % from minute to minute.

The logs are open-loop runs of the simulated actuator (the demo's plant), each with its own
seed: a decaying sweep whose frequency, amplitude and sensor noise differ from log to log.
Printed, each beside its target:

- the local pool with 2 jobs against 1 job (in this process): throughput >= 1.7 x;
- a Dask LocalCluster of 2 worker processes against the local pool: within 15 % of its wall,
  with Dask's default settings and with the ones docs/batches.md recommends for a cluster
  (``DASK_CLUSTER_SETTINGS``: no statistical profiler, slower monitors);
- the per-task overhead: a no-op task's round trip through each executor, and the parent's
  own time per log (reading and shipping the log, writing the model file);
- from those, the projected wall time of 10,000 logs on 100 workers.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np

from msmatool.control.synthetic_plant import PlantSettings, SimulatedActuator
from msmatool.formats.tables import csv_text
from msmatool.workflows.batch import BatchRequest, items_from_logs, run_batch_identify
from msmatool.workflows.executors import (DASK_CLUSTER_SETTINGS, DaskExecutor, ExecutorSpec,
                                          open_executor)
from msmatool.workflows.identify import IdentifyOptions

RATE_HZ = 500.0


def write_logs(folder: Path, count: int, samples: int) -> list:
    """``count`` seeded open-loop logs of ``samples`` samples each."""
    plant = SimulatedActuator(PlantSettings())
    time_s = np.arange(samples) / RATE_HZ
    paths = []
    for seed in range(count):
        rng = np.random.default_rng(seed)
        frequency = rng.uniform(0.3, 0.8)
        amplitude = rng.uniform(1.5, 2.0)
        envelope = np.minimum(1.0, time_s / 2.0) * (0.6 + 0.4 * np.cos(
            2 * np.pi * time_s / time_s[-1]))
        current = amplitude * envelope * np.sin(2 * np.pi * frequency * time_s)
        record = plant.open_loop(time_s, current, seed=seed)
        path = folder / f"actuator{seed:04d}.csv"
        path.write_text(csv_text({"time [s]": time_s, "current [A]": record.current,
                                  "displacement [um]": record.measured}))
        paths.append(str(path))
    return paths


def run(logs, out: Path, spec: ExecutorSpec):
    items = items_from_logs(logs, IdentifyOptions())
    cpu = time.process_time()
    started = time.perf_counter()
    outcome = run_batch_identify(BatchRequest(tuple(items), None, str(out), spec))
    wall = time.perf_counter() - started
    if outcome.failed:
        raise SystemExit(f"{len(outcome.failed)} logs failed: {outcome.failed[0].error}")
    return wall, time.process_time() - cpu, outcome


def noop(task):
    return task


def round_trip_s(executor, tasks: int = 200) -> float:
    """Seconds per no-op task through ``executor`` (throughput of its round trips)."""
    executor.run(noop, range(8), 8)  # warm: workers started, functions pickled once
    started = time.perf_counter()
    executor.run(noop, range(tasks), tasks)
    return (time.perf_counter() - started) / tasks


def check(label: str, value: float, limit: float, unit: str = "", at_least=False) -> None:
    met = value >= limit if at_least else value <= limit
    print(f"  {label:58} {value:8.3g}{unit}  (target {'>=' if at_least else '<='} "
          f"{limit:g}{unit}: {'met' if met else 'NOT met'})")


def best_of(label: str, runs: list) -> float:
    """The best wall of ``runs`` (seconds), printed with the spread."""
    print(f"  {label}: best {min(runs):.2f} s of {len(runs)} ({', '.join(f'{r:.2f}' for r in runs)})")
    return min(runs)


def _workers_variable(cluster, name: str) -> str:
    """The environment variable ``name`` in the cluster's workers ('unset' where absent), as
    one value or the list of the workers' values."""
    from distributed import Client

    with Client(cluster.scheduler_address) as client:
        values = sorted({str(value) for value in client.run(os.getenv, name).values()})
    values = ["unset" if value == "None" else value for value in values]
    return values[0] if len(values) == 1 else ", ".join(values)


def dask_against_local(logs, folder: Path, rounds: int, settings: dict, label: str):
    """Dask LocalCluster against the local pool, ``rounds`` times each, alternately, with the
    cluster started under ``settings``: (best Dask wall, best local wall, the parent's CPU per
    log with Dask, a no-op round trip) in seconds."""
    import dask
    from distributed import LocalCluster

    # a nanny writes the variables it gives its workers into this process's environment and
    # leaves them there: without this, a cluster started after one with Dask's defaults would
    # hand its workers MALLOC_TRIM_THRESHOLD_ even where the settings leave it out
    started = time.perf_counter()
    with mock.patch.dict(os.environ), dask.config.set(settings), LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None) as cluster:
        trim = _workers_variable(cluster, "MALLOC_TRIM_THRESHOLD_")
        print(f"  LocalCluster of 2 workers, {label}: started in "
              f"{time.perf_counter() - started:.1f} s; the workers' MALLOC_TRIM_THRESHOLD_: "
              f"{trim}")
        spec = ExecutorSpec("dask", scheduler=cluster.scheduler_address)
        cold, _, _ = run(logs[:8], folder / "cold", spec)
        print(f"  dask, fresh workers' first 8 logs: {cold:.1f} s (each worker imports "
              "msmatool and loads its kernels once)")
        local_runs, dask_runs, dask_cpu = [], [], []
        for round_ in range(rounds):  # alternately: a slow minute of the machine hits both
            local_runs.append(run(logs, folder / f"local{round_}", ExecutorSpec(jobs=2))[0])
            wall, cpu, _ = run(logs, folder / f"dask{round_}", spec)
            dask_runs.append(wall)
            dask_cpu.append(cpu / len(logs))
        local_best = best_of("local pool, 2 jobs", local_runs)
        dask_best = best_of(f"dask, 2 workers ({label})", dask_runs)
        print(f"  the parent's CPU with Dask: {min(dask_cpu) * 1e3:.1f} ms per log (reading and "
              "shipping each log, writing its model; the in-process scheduler and nannies)")
        check(f"dask ({label}): wall over the local pool's", dask_best / local_best, 1.15, "x")
        with DaskExecutor(cluster.scheduler_address) as executor:
            trip = round_trip_s(executor)
        print(f"  dask no-op round trip: {trip * 1e3:.2f} ms per task")
    return dask_best, local_best, min(dask_cpu), trip


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=200)
    parser.add_argument("--samples", type=int, default=8000)
    parser.add_argument("--rounds", type=int, default=4,
                        help="runs of each executor, alternately; the best counts")
    parser.add_argument("--skip-dask", action="store_true")
    arguments = parser.parse_args()
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        logs = write_logs(folder, arguments.logs, arguments.samples)
        print(f"{len(logs)} logs of {arguments.samples} samples "
              f"({Path(logs[0]).stat().st_size / 1e3:.0f} kB each)")
        ones, twos = [], []
        for round_ in range(arguments.rounds):
            one, _, outcome = run(logs, folder / f"one{round_}", ExecutorSpec(jobs=1))
            ones.append(one)
            two, two_cpu, _ = run(logs, folder / f"two{round_}", ExecutorSpec(jobs=2))
            twos.append(two)
        per_log = np.median([row.seconds for row in outcome.rows])
        one, two = best_of("1 job (this process)", ones), best_of("local pool, 2 jobs", twos)
        print(f"  1 job: {one / len(logs) * 1e3:.0f} ms per log (identify alone: median "
              f"{per_log * 1e3:.0f} ms); the parent's CPU with 2 jobs "
              f"{two_cpu / len(logs) * 1e3:.1f} ms per log")
        check("local 2 jobs: throughput over 1 job", one / two, 1.7, "x", at_least=True)
        with open_executor(ExecutorSpec(jobs=2)) as pool:
            local_trip = round_trip_s(pool)
        print(f"  local pool no-op round trip: {local_trip * 1e3:.2f} ms per task")
        if arguments.skip_dask:
            return
        dask_against_local(logs, folder / "defaults", arguments.rounds, {}, "Dask's defaults")
        _, _, dask_cpu, dask_trip = dask_against_local(
            logs, folder / "recommended", arguments.rounds, DASK_CLUSTER_SETTINGS,
            "the recommended settings")
        # 10,000 logs on 100 workers: the workers share the identifications, while this process
        # reads, ships and writes every log itself, and every task costs a round trip
        from msmatool.workflows.batch import chunk_size

        logs_n, workers = 10_000, 100
        chunk = chunk_size(logs_n, workers, Path(logs[0]).stat().st_size)
        parent_s = dask_cpu + dask_trip / chunk
        compute = logs_n * per_log / workers
        serial = logs_n * parent_s
        print(f"projected: {logs_n} logs on {workers} workers ~ {max(compute, serial):.0f} s "
              f"(the workers' share {compute:.0f} s; this process {serial:.0f} s at "
              f"{parent_s * 1e3:.1f} ms a log: {dask_cpu * 1e3:.1f} ms of its CPU "
              f"and a {dask_trip * 1e3:.1f} ms round trip per task of {chunk} logs)")


if __name__ == "__main__":
    main()
