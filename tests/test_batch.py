"""``batch identify`` and the executors, in one process or a local pool (no cluster here:
tests/test_distributed.py runs the Dask ones)."""

import hashlib
import csv
import json
import os
import signal
from pathlib import Path

import pytest
from typer.testing import CliRunner

from msmatool.cli import app
from tests.cli_helpers import flat
from msmatool.workflows.batch import (
    SUMMARY_COLUMNS, BatchRequest, items_from_logs, items_from_manifest, run_batch_identify,
)
from msmatool.workflows.executors import (
    ExecutorSpec, InProcessExecutor, LocalPoolExecutor, TaskFailure,
)
from msmatool.workflows.identify import IdentifyOptions

DATA = Path(__file__).resolve().parents[1] / "data"
runner = CliRunner()


def make_logs(folder: Path, count: int, rows: int = 3000) -> list:
    """``count`` different logs: windows of the demo log starting at different rows."""
    lines = (DATA / "msma_openloop.csv").read_text().splitlines()
    paths = []
    for index in range(count):
        start = 1 + 700 * index
        path = folder / f"log{index:02d}.csv"
        path.write_text("\n".join([lines[0]] + lines[start:start + rows]) + "\n")
        paths.append(str(path))
    return paths


def summary_rows(folder: Path) -> list:
    with open(folder / "summary.csv", newline="") as stream:
        return list(csv.DictReader(stream))


def model_without_date(path) -> dict:
    document = json.loads(Path(path).read_text())
    document["provenance"].pop("created")
    return document


def comparable(row: dict) -> dict:
    """A summary row without what differs between runs (time taken, where written)."""
    return {key: value for key, value in row.items() if key not in ("seconds", "model")}


# ----------------------------------------------------------------------------- executors
def _square(value):
    if value == 3:
        raise ValueError("three is refused")
    return value * value


def _die_once(marker):
    """Kills its worker the first time (the marker file does not exist yet)."""
    path = Path(marker)
    if not path.exists():
        path.write_text("died")
        os.kill(os.getpid(), signal.SIGKILL)
    return "survived"


def test_executors_return_results_in_task_order_and_failures_in_place():
    for executor in (InProcessExecutor(), LocalPoolExecutor(2)):
        arrived = []
        with executor:
            results = executor.run(_square, iter(range(7)), 7,
                                   lambda index, result: arrived.append(index))
        assert results[:3] == [0, 1, 4] and results[4:] == [16, 25, 36]
        assert results[3] == TaskFailure(3, "ValueError: three is refused")
        assert sorted(arrived) == list(range(7))


def test_a_local_worker_that_dies_has_its_task_run_again(tmp_path):
    with LocalPoolExecutor(2) as executor:
        results = executor.run(_die_once, [str(tmp_path / "marker")] * 3, 3)
    assert results == ["survived"] * 3


def _poison(value):
    """Kills its worker whenever it runs 3; the other values are squared."""
    if value == 3:
        os._exit(1)
    return value * value


def test_a_task_that_always_kills_its_worker_fails_alone():
    with LocalPoolExecutor(2) as executor:
        results = executor.run(_poison, iter(range(10)), 10)
        again = executor.run(_poison, iter(range(10, 14)), 4)  # the budget is per task
    failed = [index for index, result in enumerate(results) if isinstance(result, TaskFailure)]
    assert failed == [3] and "died each time it ran it" in results[3].message
    assert [result for k, result in enumerate(results) if k != 3] == [
        k * k for k in range(10) if k != 3]
    assert again == [k * k for k in range(10, 14)]


@pytest.mark.parametrize("spec, setting, text", [
    (dict(kind="slurm"), "executor", "must be one of local, dask"),
    (dict(jobs=0), "jobs", "must be an integer in 1 .. 256, got 0"),
    (dict(scheduler="tcp://127.0.0.1:8786"), "scheduler", "a scheduler address is for"),
    (dict(kind="dask"), "scheduler", "--executor dask needs --scheduler"),
    (dict(kind="dask", scheduler="127.0.0.1:8786"), "scheduler", "must be tcp://HOST:PORT"),
    (dict(kind="dask", scheduler="tcp://127.0.0.1:99999"), "scheduler",
     "must be tcp://HOST:PORT"),
    (dict(kind="dask", scheduler="tcp://127.0.0.1:8786", jobs=2), "jobs",
     "--jobs sizes the local pool"),
])
def test_bad_executor_settings_are_usage_errors(spec, setting, text):
    from msmatool.errors import UsageError

    with pytest.raises(UsageError, match=text.replace(".", r"\.")) as caught:
        ExecutorSpec(**spec)
    assert caught.value.setting == setting


@pytest.mark.parametrize("options, hint", [(["--jobs", "2"], "--jobs"),
                                           (["--executor", "dask", "--scheduler",
                                             "tcp://127.0.0.1:8786"], "--executor")])
def test_identify_takes_an_executor_only_for_an_order_search(tmp_path, options, hint):
    result = runner.invoke(app, ["identify", "data/msma_openloop.csv", "--thresholds",
                                 "optimize", "-o", str(tmp_path / "m.json"), *options])
    assert result.exit_code == 2
    assert result.stdout == ""
    assert (f"Invalid value for {hint}: where the work runs is for --orders auto's "
            "candidates (one fit's --thresholds optimize runs its searches on this machine's "
            "cores by itself; many logs: msmatool batch identify)") in flat(result.stderr)
    assert not (tmp_path / "m.json").exists()


# ----------------------------------------------------------------------------- batch
def test_batch_rows_and_models_equal_single_identifications(tmp_path):
    logs = make_logs(tmp_path, 3)
    (tmp_path / "broken.csv").write_text("time,current,displacement\n")
    out = tmp_path / "out"
    result = runner.invoke(app, ["batch", "identify", *logs, str(tmp_path / "broken.csv"),
                                 "-o", str(out), "--jobs", "2", "--play-order", "3",
                                 "--json"])
    assert result.exit_code == 1, result.output
    document = json.loads(result.stdout)
    assert document["logs"] == 4 and document["failed"] == 1
    rows = summary_rows(out)
    assert list(rows[0]) == list(SUMMARY_COLUMNS)
    assert [row["name"] for row in rows] == ["log00", "log01", "log02", "broken"]
    assert [row["status"] for row in rows] == ["ok", "ok", "ok", "error"]
    assert "no data rows" in rows[3]["error"] and rows[3]["model"] == ""
    assert "failed: broken:" in result.stderr
    for log, row in zip(logs, rows):
        single = tmp_path / f"single-{row['name']}.json"
        assert runner.invoke(app, ["identify", log, "--play-order", "3", "-q", "-o",
                                   str(single)]).exit_code == 0
        assert model_without_date(out / f"{row['name']}.json") == model_without_date(single)
        fit = json.loads(single.read_text())["fit"]
        assert float(row["nrmse_percent"]) == pytest.approx(fit["nrmse_percent"], rel=1e-5)
        assert row["play_order"] == "3" and row["deadzone_order"] == "3"
    assert not list(out.glob("broken*")) and not list(out.glob("*.tmp*"))


def test_results_do_not_depend_on_the_number_of_jobs(tmp_path):
    logs = make_logs(tmp_path, 3)
    rows = {}
    for jobs in (1, 2):
        out = tmp_path / f"out{jobs}"
        request = BatchRequest(tuple(items_from_logs(logs, IdentifyOptions())), None, str(out),
                               ExecutorSpec(jobs=jobs))
        outcome = run_batch_identify(request)
        assert not outcome.failed
        rows[jobs] = [comparable(row.to_dict()) for row in outcome.rows]
    assert rows[1] == rows[2]
    for name in ("log00", "log01", "log02"):
        assert (model_without_date(tmp_path / "out1" / f"{name}.json")
                == model_without_date(tmp_path / "out2" / f"{name}.json"))


def test_resume_redoes_only_what_is_missing_or_changed(tmp_path):
    logs = make_logs(tmp_path, 3)
    out = tmp_path / "out"
    base = ["batch", "identify", *logs, "-o", str(out), "--jobs", "1", "--play-order", "2"]
    assert runner.invoke(app, base).exit_code == 0
    (out / "log01.json").unlink()  # as an interrupted batch leaves it
    first_mtime = (out / "log00.json").stat().st_mtime_ns
    Path(logs[2]).write_text(Path(logs[2]).read_text().replace("\n0.01,", "\n0.010,", 1)
                             + "\n")  # same numbers, other bytes: a changed log
    result = runner.invoke(app, base + ["--resume"])
    assert result.exit_code == 0, result.output
    rows = summary_rows(out)
    assert [row["resumed"] for row in rows] == ["true", "false", "false"]
    assert (out / "log00.json").stat().st_mtime_ns == first_mtime
    assert "1 already done, resumed" in result.stderr
    # other settings: nothing is taken as done
    result = runner.invoke(app, base[:-1] + ["3", "--resume"])
    assert [row["resumed"] for row in summary_rows(out)] == ["false"] * 3


def test_manifest_gives_per_log_settings_names_and_error_rows(tmp_path):
    logs = make_logs(tmp_path, 3)
    (tmp_path / "logs.csv").write_text(
        "log,name,play_order,warmup,thresholds\n"
        f"{Path(logs[0]).name},first,2,,\n"
        f"{logs[1]},second,four,,\n"
        f"{Path(logs[2]).name},third,3,0.5,quantile\n")
    out = tmp_path / "out"
    result = runner.invoke(app, ["batch", "identify", "--manifest", str(tmp_path / "logs.csv"),
                                 "-o", str(out), "--jobs", "1", "--deadzone-order", "1"])
    assert result.exit_code == 1
    rows = summary_rows(out)
    assert [row["name"] for row in rows] == ["first", "second", "third"]
    assert [row["status"] for row in rows] == ["ok", "error", "ok"]
    assert rows[1]["error"] == "manifest line 3: column play_order: 'four' is not an integer"
    assert (rows[0]["play_order"], rows[2]["play_order"]) == ("2", "3")
    assert rows[0]["deadzone_order"] == rows[2]["deadzone_order"] == "1"
    third = json.loads((out / "third.json").read_text())["provenance"]["config"]["identify"]
    assert third["threshold_method"] == "quantile" and third["warmup_s"] == 0.5


@pytest.mark.parametrize("manifest, message", [
    ("name,play_order\na,2\n", "the manifest has no 'log' column (found: name, play_order)"),
    ("log,play_ordr\nx.csv,2\n", "unknown manifest column 'play_ordr'"),
    ("log,name\nx.csv,same\ny.csv,same\n", "the name 'same' appears twice"),
    ("log\n", "the manifest lists no log"),
    ("log,name\nx.csv,a,3\n", "line 2 has more cells than the header has columns"),
    ("log,name\nx.csv,../up\n", "'../up' cannot name a result file"),
    ("log\nsummary.csv\n", "'summary' cannot name a result file: summary.csv is the batch's"),
])
def test_bad_manifests_are_one_line_errors(tmp_path, manifest, message):
    (tmp_path / "m.csv").write_text(manifest)
    out = tmp_path / "out"
    result = runner.invoke(app, ["batch", "identify", "--manifest", str(tmp_path / "m.csv"),
                                 "-o", str(out)])
    assert result.exit_code == 1
    assert result.stdout == ""
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_bad_batch_invocations(tmp_path):
    logs = make_logs(tmp_path, 1)
    (tmp_path / "file").write_text("")
    cases = [
        (["-o", str(tmp_path / "file")], 1, "is a file, not a folder"),
        (["-o", str(tmp_path / "o"), "--jobs", "0"], 2, "must be an integer in 1 .. 256"),
        (["-o", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:1"], 2,
         "a scheduler address is for --executor dask"),
        (["-o", str(tmp_path / "o"), "--executor", "dask", "--scheduler", "nowhere"], 2,
         "must be tcp://HOST:PORT"),
        (["-o", str(tmp_path / "o"), "--manifest", str(tmp_path / "none.csv")], 2,
         "give the logs or --manifest, not both"),
    ]
    for extra, code, text in cases:
        result = runner.invoke(app, ["batch", "identify", *logs, *extra])
        assert result.exit_code == code, (extra, result.output)
        assert text in result.stderr.replace("\n", " ").replace("│", " ").replace("  ", " ")
        assert result.stdout == ""
    same_name = tmp_path / "sub"
    same_name.mkdir()
    (same_name / "log00.csv").write_text(Path(logs[0]).read_text())
    result = runner.invoke(app, ["batch", "identify", logs[0], str(same_name / "log00.csv"),
                                 "-o", str(tmp_path / "o")])
    assert result.exit_code == 2 and "two logs have the same file name 'log00'" in result.stderr
    assert not (tmp_path / "o").exists()


def test_an_unreachable_scheduler_is_refused_before_any_work(tmp_path):
    pytest.importorskip("distributed")
    import socket

    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    from msmatool.workflows import executors

    logs = make_logs(tmp_path, 1)
    original = executors.CONNECT_TIMEOUT_S
    executors.CONNECT_TIMEOUT_S = 1.0
    try:
        items = items_from_logs(logs, IdentifyOptions())
        request = BatchRequest(tuple(items), None, str(tmp_path / "out"),
                               ExecutorSpec("dask", scheduler=f"tcp://127.0.0.1:{port}"))
        with pytest.raises(executors.ExecutorError,
                           match=f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}"):
            run_batch_identify(request)
    finally:
        executors.CONNECT_TIMEOUT_S = original
    assert not (tmp_path / "out").exists()


def test_manifest_paths_are_relative_to_the_manifest(tmp_path):
    folder = tmp_path / "lab"
    folder.mkdir()
    logs = make_logs(folder, 1)
    (folder / "m.csv").write_text(f"log\n{Path(logs[0]).name}\n")
    items = items_from_manifest(str(folder / "m.csv"), IdentifyOptions())
    assert items[0].log == logs[0] and items[0].name == "log00"


def _interrupted_midway(command, stderr_path: Path, logs: int):
    """Run ``command`` (a batch of ``logs`` logs) in a session of its own and Ctrl-C it (SIGINT
    to its process group, as a terminal does) once it has taken in its first result; (exit
    code, stderr), or None when it had taken in all but one of them by then (a loaded machine
    can leave this process no time to look until the batch ends: that attempt says nothing).

    The group is frozen (SIGSTOP) before it is judged mid-way and thawed (SIGCONT) only after
    the SIGINT is sent, so the Ctrl-C reaches a batch known to have logs left: a batch that
    loses it finishes them and exits 0. The progress lines on stderr (a line per log taken
    in) say how far it is, whatever its model files' writes wait for (an fsync on a busy
    disk)."""
    import re
    import subprocess
    import time

    def taken_in() -> int:
        return max((int(count) for count in re.findall(rf"(\d+)/{logs} logs",
                                                        stderr_path.read_text())), default=0)

    with open(stderr_path, "w") as stderr_file:
        batch = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=stderr_file,
                                 start_new_session=True)
    midway = False
    try:
        deadline = time.monotonic() + 120
        while not taken_in():
            assert batch.poll() is None, stderr_path.read_text()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        os.killpg(batch.pid, signal.SIGSTOP)
        # until the batch's own process is stopped (or has exited): then it takes in no more
        state = os.waitid(os.P_PID, batch.pid, os.WSTOPPED | os.WEXITED | os.WNOWAIT)
        # the results are taken in one at a time: one more may be on its way in
        midway = state.si_code == os.CLD_STOPPED and taken_in() <= logs - 2
        if midway:
            os.killpg(batch.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        if state.si_code == os.CLD_STOPPED:
            os.killpg(batch.pid, signal.SIGCONT)
        batch.wait(timeout=120)
    finally:
        if batch.poll() is None:
            os.killpg(batch.pid, signal.SIGKILL)
            batch.wait()
    return (batch.returncode, stderr_path.read_text()) if midway else None


@pytest.mark.heavy
def test_ctrl_c_keeps_what_finished_and_resume_does_the_rest(tmp_path):
    import sys

    logs = make_logs(tmp_path, 6, rows=6000)
    for attempt in range(3):
        out = tmp_path / f"out{attempt}"
        command = [sys.executable, "-m", "msmatool", "batch", "identify", *logs, "-o",
                   str(out), "--jobs", "2", "--thresholds", "optimize"]
        interrupted = _interrupted_midway(command, tmp_path / f"stderr{attempt}.txt",
                                          len(logs))
        if interrupted is not None:
            break
    else:
        pytest.fail("in 3 attempts, the batch had always (nearly) finished when its first "
                    "result was seen")
    returncode, stderr = interrupted
    assert returncode == 130 and "Interrupted." in stderr, (returncode, stderr)
    rows = summary_rows(out)
    done = [row["name"] for row in rows if row["status"] == "ok"]
    assert done and len(done) < len(logs)
    assert {row["status"] for row in rows} == {"ok", "interrupted"}
    assert sorted(path.stem for path in out.glob("log*.json")) == sorted(done)
    assert not list(out.glob(".*tmp*")) and not list(out.glob("*.tmp"))
    result = runner.invoke(app, ["batch", "identify", *logs, "-o", str(out), "--jobs", "2",
                                 "--thresholds", "optimize", "--resume"])
    assert result.exit_code == 0, result.output
    rows = summary_rows(out)
    assert [row["resumed"] == "true" for row in rows] == [row["name"] in done for row in rows]
    assert all(row["status"] == "ok" for row in rows)


def test_batch_predict_gives_predict_s_metrics_and_files(tmp_path):
    model = tmp_path / "model.json"
    assert runner.invoke(app, ["identify", str(DATA / "msma_openloop.csv"), "-q", "-o",
                               str(model)]).exit_code == 0
    logs = make_logs(tmp_path, 2)
    (tmp_path / "empty.csv").write_text("")
    out = tmp_path / "out"
    result = runner.invoke(app, ["batch", "predict", str(model), *logs,
                                 str(tmp_path / "empty.csv"), "-o", str(out),
                                 "--predictions", "--jobs", "2", "--warmup", "0.5", "--json"])
    assert result.exit_code == 1, result.output
    rows = summary_rows(out)
    assert list(rows[0]) == ["name", "log", "log_sha256", "status", "nrmse_percent",
                             "max_error_percent_of_range", "mean_error",
                             "nrmse_without_mean_error_percent", "glitches", "seconds",
                             "predictions", "warnings", "error"]
    assert [row["status"] for row in rows] == ["ok", "ok", "error"]
    assert "the file is empty" in rows[2]["error"]
    for log, row in zip(logs, rows):
        single = runner.invoke(app, ["predict", str(model), log, "--warmup", "0.5", "--json"])
        metrics = json.loads(single.stdout)
        assert float(row["nrmse_percent"]) == pytest.approx(
            metrics["metrics"]["nrmse_percent"], rel=1e-5)
        assert float(row["mean_error"]) == pytest.approx(metrics["mean_error"], rel=1e-5,
                                                         abs=1e-9)
        csv_text = runner.invoke(app, ["predict", str(model), log, "--warmup", "0.5",
                                       "-q"]).stdout
        assert (out / f"{row['name']}.csv").read_text() == csv_text
        assert row["predictions"] == str(out / f"{row['name']}.csv")
        assert row["log_sha256"] == hashlib.sha256(Path(log).read_bytes()).hexdigest()
    assert json.loads(result.stdout)["failed"] == 1


def test_batch_predict_refuses_identify_columns_and_a_bad_model(tmp_path):
    logs = make_logs(tmp_path, 1)
    (tmp_path / "m.csv").write_text(f"log,play_order\n{logs[0]},3\n")
    (tmp_path / "model.json").write_text("{}")
    result = runner.invoke(app, ["batch", "predict", str(tmp_path / "model.json"), "--manifest",
                                 str(tmp_path / "m.csv"), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1 and "unknown manifest column 'play_order'" in result.stderr
    result = runner.invoke(app, ["batch", "predict", str(tmp_path / "model.json"), *logs,
                                 "-o", str(tmp_path / "out")])
    assert result.exit_code == 1 and result.stderr.startswith("Error: ")
    assert not (tmp_path / "out").exists()
    result = runner.invoke(app, ["batch", "identify", *logs, "-o", str(tmp_path / "o"),
                                 "--manifest", str(tmp_path / "m.csv")])
    assert result.exit_code == 2


def test_small_logs_travel_in_chunks_with_the_same_rows(tmp_path):
    from msmatool.workflows.batch import MAX_CHUNK, chunk_size

    assert chunk_size(200, 2, 283_000) == MAX_CHUNK
    assert chunk_size(10, 2, 283_000) == 1
    assert chunk_size(40, 2, 283_000) == 5
    assert chunk_size(10_000, 100, 50 * 2**20) == 1  # big logs: the bytes in flight bound it
    logs = make_logs(tmp_path, 20, rows=1200)
    rows = {}
    for jobs in (1, 2):
        request = BatchRequest(tuple(items_from_logs(logs, IdentifyOptions(play_order=2))),
                               None, str(tmp_path / f"out{jobs}"), ExecutorSpec(jobs=jobs))
        arrivals = []
        outcome = run_batch_identify(request, lambda stage, done, total, failed=0:
                                     arrivals.append(done))
        rows[jobs] = [comparable(row.to_dict()) for row in outcome.rows]
        assert arrivals[-1] == 20
    assert rows[1] == rows[2] and all(row["status"] == "ok" for row in rows[2])


# ----------------------------------------------------------------------------- fuzzed batches
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                 HealthCheck.too_slow])
@given(data=st.data())
def test_a_batch_of_mutated_logs_keeps_its_contract(tmp_path_factory, data):
    """Some logs of a batch mangled as the CLI fuzz test mangles them: every log has its row,
    a failed one a one-line error and no file, a good one its model file; the exit code is 1
    exactly when a row failed; no traceback, nothing on stdout, no temporary file left."""
    from tests.test_cli_fuzz import Source, mutated_csv

    folder = tmp_path_factory.mktemp("fuzzed")
    logs = make_logs(folder, 3, rows=1500)
    for index in data.draw(st.sets(st.integers(0, 2), min_size=1, max_size=2)):
        original = Path(logs[index]).read_bytes()
        Path(logs[index]).write_bytes(data.draw(mutated_csv(Source("log", original))))
    out = folder / "out"
    result = runner.invoke(app, ["batch", "identify", *logs, "-o", str(out), "--jobs", "1",
                                 "--play-order", "2", "--deadzone-order", "1", "-q"])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert result.stdout == ""
    rows = summary_rows(out)
    assert [row["name"] for row in rows] == ["log00", "log01", "log02"]
    failed = [row for row in rows if row["status"] != "ok"]
    assert result.exit_code == (1 if failed else 0)
    for row in rows:
        model = out / f"{row['name']}.json"
        if row["status"] == "ok":
            assert model.is_file() and row["model"] == str(model)
            assert "nan" not in row["nrmse_percent"] and float(row["nrmse_percent"]) >= 0
        else:
            assert not model.exists() and row["error"] and "\n" not in row["error"]
            assert "Traceback" not in row["error"] and len(row["error"]) <= 600
    assert not [path for path in out.iterdir() if path.name.endswith(".tmp")]


def test_batch_simulate_gives_simulate_s_metrics_and_runs(tmp_path):
    models = []
    for name, log in (("room", "msma_22c.csv"), ("hot", "msma_52c.csv")):
        path = tmp_path / f"{name}.json"
        assert runner.invoke(app, ["identify", str(DATA / log), "-q", "-o",
                                   str(path)]).exit_code == 0
        models.append(str(path))
    (tmp_path / "broken.json").write_text("{}")
    common = ["--plant", "synthetic", "-c", str(DATA.parent / "configs" / "msma.toml"),
              "--duration", "4"]
    out = tmp_path / "out"
    result = runner.invoke(app, ["batch", "simulate", *models, str(tmp_path / "broken.json"),
                                 "-o", str(out), "--runs", "--jobs", "2", *common])
    assert result.exit_code == 1, result.output
    assert "2 of 3 models simulated" in result.stderr
    rows = summary_rows(out)
    assert list(rows[0])[:4] == ["name", "model", "model_sha256", "status"]
    assert [row["status"] for row in rows] == ["ok", "ok", "error"]
    assert "not an msmatool model file" in rows[2]["error"]
    for model, row in zip(models, rows):
        single = tmp_path / f"single-{row['name']}.csv"
        alone = runner.invoke(app, ["simulate", "-m", model, *common, "-o", str(single),
                                    "--json", "-q"])
        metrics = json.loads(alone.stdout)["metrics"]
        assert float(row["rms_tracking_error"]) == pytest.approx(
            metrics["rms_tracking_error"], rel=1e-5)
        assert row["rms_heating"] == ""  # a steps run has no heating phase
        assert (out / f"{row['name']}.csv").read_text() == single.read_text()


def test_a_result_file_never_overwrites_an_input(tmp_path):
    model = tmp_path / "model.json"
    assert runner.invoke(app, ["identify", str(DATA / "msma_openloop.csv"), "-q", "-o",
                               str(model)]).exit_code == 0
    log = make_logs(tmp_path, 1)[0]
    before = Path(log).read_bytes()
    result = runner.invoke(app, ["batch", "predict", str(model), log, "-o", str(tmp_path),
                                 "--predictions", "-q"])
    assert result.exit_code == 1
    assert Path(log).read_bytes() == before
    row = summary_rows(tmp_path)[0]
    assert row["status"] == "error" and "would overwrite an input of this batch" in row["error"]


def _fails_on_the_second(task):
    from msmatool.workflows.batch import BatchRow, TaskOutcome

    if task.index == 1:
        raise TypeError("a bug in one log's work")
    return TaskOutcome(BatchRow(task.name, task.log))


def test_one_log_s_unexpected_error_is_its_own_row_in_a_chunk():
    from msmatool.workflows.batch import BatchChunk, BatchTask, run_chunk
    from msmatool.workflows.predict import PredictRequest
    from msmatool.workflows.inputs import LogSpec

    tasks = tuple(BatchTask(k, f"log{k}", f"log{k}.csv",
                            PredictRequest("m.json", LogSpec(f"log{k}.csv", {})))
                  for k in range(3))
    outcomes = run_chunk(BatchChunk(_fails_on_the_second, tasks))
    assert [outcome.row.status for outcome in outcomes] == ["ok", "error", "ok"]
    assert outcomes[1].row.error == "TypeError: a bug in one log's work"


def test_an_earlier_result_of_a_log_that_now_fails_is_named(tmp_path):
    log = make_logs(tmp_path, 1)[0]
    out = tmp_path / "out"
    assert runner.invoke(app, ["batch", "identify", log, "-o", str(out), "--jobs", "1",
                               "-q"]).exit_code == 0
    Path(log).write_text("time,current,displacement\n")
    assert runner.invoke(app, ["batch", "identify", log, "-o", str(out), "--jobs", "1",
                               "-q"]).exit_code == 1
    row = summary_rows(out)[0]
    assert row["status"] == "error" and "is left from an earlier run" in row["error"]


def test_progress_counts_every_log_and_every_failure(tmp_path, capsys):
    logs = make_logs(tmp_path, 3)
    (tmp_path / "broken.csv").write_text("time,current,displacement\n")
    calls = []
    request = BatchRequest(tuple(items_from_logs(logs + [str(tmp_path / "broken.csv")],
                                                 IdentifyOptions(play_order=2))),
                           None, str(tmp_path / "out"), ExecutorSpec(jobs=1))
    run_batch_identify(request, lambda *arguments: calls.append(arguments))
    assert calls[0] == ("logs", 0, 4, 0) and calls[-1] == ("logs", 4, 4, 1)
    assert [done for _, done, _, _ in calls] == [0, 1, 2, 3, 4]
    # off a terminal, a batch prints a line at each tenth of the way, with the failures
    from msmatool.progress import StderrProgress

    with StderrProgress("batch identify", quiet=False, tenths=True) as progress:
        for arguments in calls:
            progress(*arguments)
    assert capsys.readouterr().err.splitlines() == [
        "batch identify: logs", "batch identify: 1/4 logs", "batch identify: 2/4 logs",
        "batch identify: 3/4 logs", "batch identify: 4/4 logs, 1 failed"]


def test_the_batches_guide_gives_the_recommended_dask_settings_as_exports():
    import shlex

    from msmatool.workflows.executors import dask_cluster_environment

    guide = (Path(__file__).parents[1] / "docs" / "batches.md").read_text(encoding="utf-8")
    exports = dict(shlex.split(line)[1].split("=", 1)
                   for line in guide.splitlines() if line.startswith("export DASK_"))
    assert exports == dask_cluster_environment()


def test_a_batch_does_not_replace_another_kind_of_batch_s_summary(tmp_path):
    logs = make_logs(tmp_path, 2)
    out = tmp_path / "models"
    assert runner.invoke(app, ["batch", "identify", *logs, "-o", str(out),
                               "-q"]).exit_code == 0
    identified = (out / "summary.csv").read_text()
    models = sorted(str(path) for path in out.glob("log*.json"))
    result = runner.invoke(app, ["batch", "simulate", *models, "-o", str(out), "--plant",
                                 "synthetic", "--duration", "1", "-q"])
    assert result.exit_code == 1
    assert result.stderr == (f"Error: {out / 'summary.csv'}: is the summary of a batch "
                             "identify, which this batch simulate would replace: give another "
                             "-o\n")
    assert (out / "summary.csv").read_text() == identified
    assert sorted(path.name for path in out.iterdir()) == ["log00.json", "log01.json",
                                                           "summary.csv"]
    # a batch of the same kind replaces its own, as ever
    assert runner.invoke(app, ["batch", "identify", *logs, "-o", str(out),
                               "-q"]).exit_code == 0
