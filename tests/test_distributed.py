"""The Dask executor with real components: a ``distributed.LocalCluster`` of two worker
processes, and a ``dask scheduler`` with two ``dask worker`` processes started as subprocesses,
one of which is killed mid-batch. Everything binds 127.0.0.1; every process started here is
stopped by its PID. Where dask is missing these tests skip, except under ``CI=true`` (the test
extra installs it), where they fail."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from msmatool.cli import app
from tests.test_batch import comparable, make_logs, model_without_date, summary_rows

pytestmark = pytest.mark.heavy
runner = CliRunner()


def _require_distributed():
    try:
        import distributed  # noqa: F401
    except ImportError:
        if os.environ.get("CI", "").strip().lower() in {"1", "true", "yes"}:
            pytest.fail("dask.distributed is not installed, and under CI=true the cluster "
                        "tests must run: pip install -e '.[test]'")
        pytest.skip("dask.distributed is not installed (pip install 'msmatool[distributed]')")


@pytest.fixture(scope="module")
def local_cluster():
    _require_distributed()
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None, scheduler_port=0)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


def _local_batch(logs, out: Path, *extra):
    result = runner.invoke(app, ["batch", "identify", *logs, "-o", str(out), "--jobs", "2",
                                 "-q", *extra])
    assert result.exit_code == 0, result.output
    return summary_rows(out)


def test_local_cluster_gives_the_local_batch_summary_and_models(tmp_path, local_cluster):
    logs = make_logs(tmp_path, 4, rows=2000)
    local = _local_batch(logs, tmp_path / "local", "--play-order", "3")
    result = runner.invoke(app, ["batch", "identify", *logs, "-o", str(tmp_path / "dask"),
                                 "--executor", "dask", "--scheduler", local_cluster,
                                 "--play-order", "3", "--json"])
    assert result.exit_code == 0, result.output
    assert f"on the Dask cluster at {local_cluster}" in result.stderr
    distributed = summary_rows(tmp_path / "dask")
    assert [comparable(row) for row in distributed] == [comparable(row) for row in local]
    for row in local:
        assert (model_without_date(tmp_path / "dask" / f"{row['name']}.json")
                == model_without_date(tmp_path / "local" / f"{row['name']}.json"))


def test_local_cluster_gives_the_local_tune_result(tmp_path, local_cluster):
    model = tmp_path / "model.json"
    assert runner.invoke(app, ["identify", str(Path(__file__).parents[1] / "data" /
                                               "msma_openloop.csv"), "-q", "-o",
                               str(model)]).exit_code == 0
    common = ["tune", "-m", str(model), "--plant", "synthetic", "--budget", "4",
              "--scenario", "steps", "-c", str(tmp_path / "short.toml"), "--json", "-q"]
    (tmp_path / "short.toml").write_text("[scenario]\nduration_s = 6.0\n")
    local = runner.invoke(app, common + ["-o", str(tmp_path / "local.toml"), "--jobs", "2"])
    assert local.exit_code == 0, local.output
    remote = runner.invoke(app, common + ["-o", str(tmp_path / "dask.toml"), "--executor",
                                          "dask", "--scheduler", local_cluster])
    assert remote.exit_code == 0, remote.output
    assert json.loads(remote.stdout) == json.loads(local.stdout)


@pytest.mark.parametrize("thresholds", ["uniform", "optimize"])
def test_local_cluster_gives_the_local_order_search(tmp_path, local_cluster, thresholds):
    log = make_logs(tmp_path, 1, rows=3000)[0]
    common = ["identify", log, "--orders", "auto", "--max-play-order", "3",
              "--max-deadzone-order", "1", "--thresholds", thresholds, "-q"]
    local = tmp_path / "local.json"
    assert runner.invoke(app, common + ["-o", str(local), "--jobs", "2"]).exit_code == 0
    remote = tmp_path / "dask.json"
    result = runner.invoke(app, common + ["-o", str(remote), "--executor", "dask",
                                          "--scheduler", local_cluster])
    assert result.exit_code == 0, result.output
    assert model_without_date(remote) == model_without_date(local)
    orders = json.loads(remote.read_text())["fit"]["orders"]["candidates"]
    assert len(orders) == 6


# ----------------------------------------------------------------------------- subprocesses
def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _wait_for_port(port: int, process, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise AssertionError(f"the scheduler exited with {process.returncode}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.2)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port} after {timeout_s:g} s")


def _stop(process) -> None:
    if process.poll() is None:
        os.kill(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.kill(process.pid, signal.SIGKILL)
            process.wait(timeout=15)


def _start_cluster(folder: Path, started: list, workers: int = 2):
    """A ``dask scheduler`` and ``workers`` ``dask worker --no-nanny`` processes on free
    127.0.0.1 ports (appended to ``started``, to be stopped by their PIDs), started with the
    recommended settings of docs/batches.md exported; returns the address, the scheduler and the
    workers."""
    from msmatool.workflows.executors import dask_cluster_environment

    environment = {**os.environ, **dask_cluster_environment()}
    dask = Path(sys.executable).with_name("dask")
    assert dask.is_file(), "the dask command is installed with distributed"
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs_dir = folder / "process-logs"
    logs_dir.mkdir(exist_ok=True)
    scheduler = subprocess.Popen(
        [str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=subprocess.DEVNULL, stderr=open(logs_dir / "scheduler.log", "w"), env=environment)
    started.append(scheduler)
    _wait_for_port(port, scheduler)
    processes = []
    for index in range(workers):
        worker = subprocess.Popen(
            [str(dask), "worker", address, "--nthreads", "1", "--no-nanny", "--host",
             "127.0.0.1", "--no-dashboard", "--name", f"worker{index}"],
            stdout=subprocess.DEVNULL, stderr=open(logs_dir / f"worker{index}.log", "w"),
            env=environment)
        started.append(worker)
        processes.append(worker)
    from distributed import Client

    with Client(address, timeout=30) as client:
        client.wait_for_workers(workers, timeout=60)
    return address, scheduler, processes


def _wait_for_a_model(out: Path, batch) -> None:
    deadline = time.monotonic() + 120
    while not list(out.glob("log*.json")):  # the first result is in: the batch runs
        assert batch.poll() is None, batch.communicate()
        assert time.monotonic() < deadline, "no model file after 120 s"
        time.sleep(0.05)


def test_cli_batch_on_a_cluster_survives_a_worker_killed_mid_batch(tmp_path):
    _require_distributed()
    logs = make_logs(tmp_path, 10, rows=4000)
    local = _local_batch(logs, tmp_path / "local", "--thresholds", "quantile")
    started = []
    try:
        address, _scheduler, workers = _start_cluster(tmp_path, started)
        out = tmp_path / "dask"
        batch = subprocess.Popen(
            [sys.executable, "-m", "msmatool", "batch", "identify", *logs, "-o", str(out),
             "--thresholds", "quantile", "--executor", "dask", "--scheduler", address, "-q"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        started.append(batch)
        _wait_for_a_model(out, batch)
        assert batch.poll() is None  # still running: the killed worker has tasks to lose
        os.kill(workers[0].pid, signal.SIGKILL)
        workers[0].wait(timeout=15)
        stdout, stderr = batch.communicate(timeout=240)
        assert batch.returncode == 0, stderr
        assert stdout == ""
        remote = summary_rows(out)
        assert [row["status"] for row in remote] == ["ok"] * len(logs)
        assert [comparable(row) for row in remote] == [comparable(row) for row in local]
        for row in local:
            assert (model_without_date(out / f"{row['name']}.json")
                    == model_without_date(tmp_path / "local" / f"{row['name']}.json"))
    finally:
        for process in reversed(started):
            _stop(process)


def test_local_cluster_batch_with_an_order_search_per_log(tmp_path, local_cluster):
    """Each log's --orders auto runs serially inside its worker (a nanny's worker may not
    fork a pool of its own), with the local batch's result."""
    logs = make_logs(tmp_path, 2, rows=2000)
    options = ["--orders", "auto", "--max-play-order", "2", "--max-deadzone-order", "1"]
    local = _local_batch(logs, tmp_path / "local", *options)
    result = runner.invoke(app, ["batch", "identify", *logs, "-o", str(tmp_path / "dask"),
                                 "--executor", "dask", "--scheduler", local_cluster, "-q",
                                 *options])
    assert result.exit_code == 0, result.output
    assert ([comparable(row) for row in summary_rows(tmp_path / "dask")]
            == [comparable(row) for row in local])


def test_cli_batch_whose_scheduler_dies_keeps_what_finished(tmp_path):
    """The scheduler SIGKILLed mid-batch: one Error line naming it, exit 1, the finished
    models written, the rest marked interrupted; --resume on a local pool then finishes."""
    _require_distributed()
    logs = make_logs(tmp_path, 10, rows=4000)
    started = []
    out = tmp_path / "dask"
    try:
        address, scheduler, _workers = _start_cluster(tmp_path, started, workers=1)
        batch = subprocess.Popen(
            [sys.executable, "-m", "msmatool", "batch", "identify", *logs, "-o", str(out),
             "--thresholds", "optimize", "--executor", "dask", "--scheduler", address, "-q"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        started.append(batch)
        _wait_for_a_model(out, batch)
        os.kill(scheduler.pid, signal.SIGKILL)
        scheduler.wait(timeout=15)
        stdout, stderr = batch.communicate(timeout=120)
    finally:
        for process in reversed(started):
            _stop(process)
    assert batch.returncode == 1 and stdout == ""
    assert stderr.strip().splitlines() == [
        f"Error: lost the Dask scheduler at {address} with tasks still running: what "
        "finished is kept (a batch: run it again with --resume)"]
    rows = summary_rows(out)
    statuses = {row["status"] for row in rows}
    assert "interrupted" in statuses and statuses <= {"ok", "interrupted"}
    result = runner.invoke(app, ["batch", "identify", *logs, "-o", str(out), "--jobs", "2",
                                 "--thresholds", "optimize", "--resume", "-q"])
    assert result.exit_code == 0, result.output
    rows = summary_rows(out)
    assert all(row["status"] == "ok" for row in rows)
    assert any(row["resumed"] == "true" for row in rows)


def _square_or_raise(value):
    if value == 2:
        raise ValueError("two is refused")
    return value * value


def test_bulky_tasks_go_straight_to_workers_with_the_same_results(local_cluster):
    from msmatool.workflows.executors import DaskExecutor, TaskFailure

    with DaskExecutor(local_cluster) as executor:
        through_scheduler = executor.run(_square_or_raise, iter(range(9)), 9)
        arrived = []
        direct = executor.run(_square_or_raise, iter(range(9)), 9,
                              lambda index, result: arrived.append(index), bulky=True)
    assert direct == through_scheduler
    assert isinstance(direct[2], TaskFailure) and direct[2].message == (
        "ValueError: two is refused")
    assert [result for k, result in enumerate(direct) if k != 2] == [
        k * k for k in range(9) if k != 2]
    assert sorted(arrived) == list(range(9))


def _kill_once_or_always(task):
    """Kills its Dask worker the first time a marker is missing (``once``) or every time
    (``always``); otherwise returns the task's number."""
    number, kind, marker = task
    if kind == "always" or (kind == "once" and not Path(marker).exists()):
        Path(marker).write_text("died")
        os.kill(os.getpid(), signal.SIGKILL)
    return number


def test_a_bulky_task_whose_worker_dies_runs_again_and_a_poison_task_fails_alone(tmp_path):
    """A bulky task's copy dies with its worker: the executor scatters it again to another
    (the nannies restart the killed workers); a task that kills every worker it runs on fails
    after the same number of deaths as on the local pool, the others are unaffected."""
    _require_distributed()
    from distributed import LocalCluster

    from msmatool.workflows.executors import POOL_RESTARTS, DaskExecutor, TaskFailure

    tasks = [(k, "once" if k == 1 else "always" if k == 4 else "", str(tmp_path / f"m{k}"))
             for k in range(7)]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, scheduler_port=0) as cluster, \
            DaskExecutor(cluster.scheduler_address) as executor:
        results = executor.run(_kill_once_or_always, iter(tasks), len(tasks), bulky=True)
    assert isinstance(results[4], TaskFailure)
    assert results[4].message == ("its Dask worker died each time it ran it (killed, or out "
                                  "of memory)")
    assert [result for k, result in enumerate(results) if k != 4] == [0, 1, 2, 3, 5, 6]
    assert POOL_RESTARTS == 2


def _nap(task):
    time.sleep(0.4)
    return task


def test_bulky_tasks_follow_their_copies_when_a_worker_retires(tmp_path):
    """A worker retired gracefully (scale-down, ``dask worker --lifetime``) hands its tasks'
    scattered copies on: the tasks placed on it must run elsewhere, not wait for it."""
    _require_distributed()
    import threading

    from distributed import Client, LocalCluster

    from msmatool.workflows.executors import DaskExecutor

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, scheduler_port=0) as cluster, \
            DaskExecutor(cluster.scheduler_address) as executor, \
            Client(cluster.scheduler_address) as admin:
        retired = threading.Event()
        outcome = {}

        def arrived(index, result):
            if not retired.is_set():
                retired.set()
                admin.retire_workers([sorted(admin.nthreads())[0]], close_workers=True)

        def work():
            outcome["results"] = executor.run(_nap, iter(range(10)), 10, arrived, bulky=True)

        runner_thread = threading.Thread(target=work, daemon=True)
        runner_thread.start()
        runner_thread.join(timeout=120)
        assert not runner_thread.is_alive(), "the batch waited for a retired worker"
    assert retired.is_set()
    assert outcome["results"] == list(range(10))


def test_the_recommended_dask_settings_read_from_the_environment_as_set_in_process():
    # what `dask worker` started under docs/batches.md's exports reads, against dask.config.set
    _require_distributed()
    from msmatool.workflows.executors import DASK_CLUSTER_SETTINGS, dask_cluster_environment

    probe = ("import json, dask, distributed\n"
             "from msmatool.workflows.executors import DASK_CLUSTER_SETTINGS as s\n"
             "print(json.dumps({k: dask.config.get(k) for k in s}))\n"
             "print(json.dumps(dask.config.get('distributed.nanny.pre-spawn-environ')))")
    environment = {name: value for name, value in os.environ.items()
                   if not name.startswith("DASK_")}
    read = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          env={**environment, **dask_cluster_environment()}, check=True)
    settings, spawn_environment = map(json.loads, read.stdout.splitlines())
    assert settings == DASK_CLUSTER_SETTINGS
    # the nanny's other variables (one BLAS thread per worker) stay as Dask sets them
    assert spawn_environment["MALLOC_TRIM_THRESHOLD_"] is None
    assert spawn_environment["OMP_NUM_THREADS"] == 1


def test_workers_started_under_the_readme_s_exports_have_no_malloc_trim_threshold(tmp_path):
    # a real `dask worker` with its nanny (the variable is the nanny's doing): one started
    # under docs/batches.md's exports, one under Dask's defaults, on one scheduler
    _require_distributed()
    from distributed import Client

    from msmatool.workflows.executors import dask_cluster_environment

    dask = Path(sys.executable).with_name("dask")
    defaults = {name: value for name, value in os.environ.items()
                if not name.startswith("DASK_") and name != "MALLOC_TRIM_THRESHOLD_"}
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    started = []
    try:
        scheduler = subprocess.Popen(
            [str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env=defaults)
        started.append(scheduler)
        _wait_for_port(port, scheduler)
        for name, environment in (("exports", {**defaults, **dask_cluster_environment()}),
                                  ("defaults", defaults)):
            started.append(subprocess.Popen(
                [str(dask), "worker", address, "--nthreads", "1", "--host", "127.0.0.1",
                 "--no-dashboard", "--name", name], stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, env=environment))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
            names = {address: info["name"]
                     for address, info in client.scheduler_info()["workers"].items()}
            seen = {names[worker]: value
                    for worker, value in client.run(os.getenv, "MALLOC_TRIM_THRESHOLD_").items()}
        assert seen == {"exports": None, "defaults": "65536"}
    finally:
        for process in reversed(started):
            _stop(process)
