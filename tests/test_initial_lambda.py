"""The controller's lambda_hat(0) (issue 28, item 9): the configuration's lambda_initial_per_s
when a ``-c`` file (or ``--gain``) sets it, else the plant's given lambda*, else the model
file's dynamics block, else 200 1/s; in simulate, tune, replay, export-c and batch simulate
(the demo's runs are checked in tests/test_report.py)."""

from __future__ import annotations

import re
import tomllib

import pytest

from msmatool.workflows.demo import demo_data_path

from .cli_helpers import assert_ok, assert_usage_error, invoke, read_output_csv

OPENLOOP = demo_data_path("msma_openloop.csv")
STEPS = demo_data_path("msma_steps.csv")
SHORT = ("--duration", "0.3", "-q")


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A small model without a dynamics block, and the same with the step log's lambda*."""
    folder = tmp_path_factory.mktemp("lambda0")
    plain, lagged = folder / "plain.json", folder / "lagged.json"
    assert_ok(invoke("identify", OPENLOOP, "-o", plain, "-q", "--play-order", 2,
                     "--deadzone-order", 1))
    assert_ok(invoke("dynamics", STEPS, "-m", plain, "-o", lagged, "-q"))
    dynamics = __import__("json").loads(lagged.read_text())["dynamics"]["lambda"]
    pinned = folder / "pinned.toml"
    pinned.write_text("[controller]\nlambda_initial_per_s = 150.0\n")
    return {"plain": plain, "lagged": lagged, "dynamics": dynamics, "pinned": pinned,
            "folder": folder}


def first_lambda(path) -> float:
    return float(read_output_csv(path)["lambda_hat"].iloc[0])


def simulated_lambda(tmp_path, *arguments) -> float:
    path = tmp_path / "run.csv"
    result = invoke("simulate", *arguments, *SHORT, "-o", path)
    assert_ok(result)
    assert result.stdout == "" and result.stderr == ""
    return first_lambda(path)


@pytest.mark.parametrize("arguments, expected", [
    # no source: the default
    (["-m", "{plain}", "--plant", "synthetic"], 200.0),
    # the plant's given lambda*, where the model has none, and over the model's
    (["-m", "{plain}", "--bandwidth-per-s", "300"], 300.0),
    (["-m", "{lagged}", "--bandwidth-per-s", "300"], 300.0),
    # the model file's dynamics block (also for the synthetic plant)
    (["-m", "{lagged}"], "{dynamics}"),
    (["-m", "{lagged}", "--plant", "synthetic"], "{dynamics}"),
    # a -c file that sets it wins over both, and so does --gain
    (["-m", "{lagged}", "--bandwidth-per-s", "300", "-c", "{pinned}"], 150.0),
    (["-m", "{plain}", "--bandwidth-per-s", "300", "--gain", "lambda_initial_per_s=120"], 120.0),
])
def test_simulate_starts_from_each_source_in_turn(models, tmp_path, arguments, expected):
    arguments = [argument.format(**models) for argument in arguments]
    expected = models["dynamics"] if expected == "{dynamics}" else expected
    assert simulated_lambda(tmp_path, *arguments) == expected


def test_a_given_lambda_below_the_floor_is_a_usage_error(models, tmp_path):
    result = invoke("simulate", "-m", models["plain"], "--bandwidth-per-s", "5", *SHORT,
                    "-o", tmp_path / "never.csv")
    assert_usage_error(result, "--bandwidth-per-s", "lambda_hat(0) = 5 1/s (the plant's given "
                       "lambda*) is below the controller's lambda_min_per_s = 10 1/s")
    assert not (tmp_path / "never.csv").exists()


def test_tune_writes_the_lambda_it_started_from_and_simulate_takes_it(models, tmp_path):
    gains, short = tmp_path / "gains.toml", tmp_path / "short.toml"
    short.write_text("[scenario]\nduration_s = 0.3\n")
    assert_ok(invoke("tune", "-m", models["plain"], "--bandwidth-per-s", "300", "--budget", "2",
                     "--scenario", "steps", "-c", short, "-o", gains, "-q"))
    assert tomllib.loads(gains.read_text())["controller"]["lambda_initial_per_s"] == 300.0
    # the gains file pins it: the C controller and a run with these gains start there too
    assert simulated_lambda(tmp_path, "-m", models["plain"], "--bandwidth-per-s", "250",
                            "-c", gains) == 300.0
    assert_ok(invoke("export-c", models["lagged"], "-c", gains, "-o", tmp_path / "c", "-q"))
    assert c_initial_lambda(tmp_path / "c") == 300.0


def c_initial_lambda(folder) -> float:
    text = (folder / "msma_model.c").read_text()
    return float(re.search(r"c->lambda = ([^;]+);", text).group(1))


@pytest.mark.parametrize("arguments, expected", [
    (["{plain}"], 200.0),
    (["{lagged}"], "{dynamics}"),
    (["{lagged}", "-c", "{pinned}"], 150.0),
])
def test_export_c_starts_the_c_controller_from_each_source(models, tmp_path, arguments,
                                                             expected):
    arguments = [argument.format(**models) for argument in arguments]
    expected = models["dynamics"] if expected == "{dynamics}" else expected
    assert_ok(invoke("export-c", *arguments, "-o", tmp_path / "c", "-q"))
    assert c_initial_lambda(tmp_path / "c") == expected


@pytest.fixture(scope="module")
def run_at_300(models):
    """A run whose controller started from the plant's given lambda* = 300 1/s."""
    path = models["folder"] / "run300.csv"
    assert_ok(invoke("simulate", "-m", models["plain"], "--bandwidth-per-s", "300", *SHORT,
                     "-o", path))
    assert first_lambda(path) == 300.0
    return path


def test_replay_starts_from_the_recorded_lambda(models, run_at_300, tmp_path):
    # the model has no dynamics block: the record's first lambda_hat is the controller's start
    result = invoke("replay", run_at_300, "-m", models["plain"], "--json", "-o",
                    tmp_path / "replayed.csv")
    assert_ok(result)
    assert __import__("json").loads(result.stdout)["metrics"]["max_abs_input_difference"] == 0
    assert first_lambda(tmp_path / "replayed.csv") == 300.0
    # a -c file that sets it still wins
    assert_ok(invoke("replay", run_at_300, "-m", models["plain"], "-c", models["pinned"], "-q",
                     "-o", tmp_path / "pinned.csv"))
    assert first_lambda(tmp_path / "pinned.csv") == 150.0


def test_replay_closed_loop_takes_the_given_lambda(models, run_at_300, tmp_path):
    for arguments, expected in ((["--bandwidth-per-s", "250"], 250.0),
                                (["--bandwidth-per-s", "250", "-c", models["pinned"]], 150.0)):
        path = tmp_path / "rerun.csv"
        assert_ok(invoke("replay", run_at_300, "-m", models["lagged"], "--closed-loop",
                         *arguments, "-q", "-o", path))
        assert first_lambda(path) == expected


def test_batch_simulate_takes_the_given_lambda(models, tmp_path):
    out = tmp_path / "batch"
    assert_ok(invoke("batch", "simulate", models["plain"], models["lagged"], "--out", out,
                     "--runs", "--bandwidth-per-s", "300", "--jobs", "1", "--duration", "0.3",
                     "-q"))
    runs = sorted(path for path in out.iterdir() if path.name.startswith(("plain", "lagged")))
    assert len(runs) == 2
    for path in runs:
        assert first_lambda(path) == 300.0, path.name
