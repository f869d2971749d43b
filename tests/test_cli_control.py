"""CLI tests of ``simulate`` and ``replay`` (docs/design.md §5–§6) through typer's CliRunner.

Results (JSON, CSV) on stdout, summaries and errors on stderr, exit codes 0 / 1 (data or
runtime error) / 2 (usage error), atomic output files that a failing run never writes nor
clobbers. The installed typer keeps stdout and stderr apart, so every test asserts on
``result.stdout`` and ``result.stderr`` separately.

One model is identified from the shipped demo log per module and one short steps run (3 s at
the default dt = 5e-4 s) is simulated from it; the other runs are short too, so the whole file
stays fast.
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from msmatool.workflows.demo import demo_data_path

from .cli_helpers import assert_data_error, assert_ok, assert_usage_error
from .cli_helpers import read_output_csv
from .cli_helpers import invoke as invoke_cli


def invoke(*args, **kwargs):
    """These tests run the controller on the demo's synthetic actuator (``--plant synthetic``);
    tests/test_workflows.py and tests/test_cli_plant.py run it on plants from model files."""
    if args and args[0] in ("simulate", "replay", "tune") and "--plant" not in args:
        args = (*args, "--plant", "synthetic")
    return invoke_cli(*args, **kwargs)


OPENLOOP = demo_data_path("msma_openloop.csv")
DT = 5e-4  # the default controller step
DURATION = 3.0
ROWS = int(round(DURATION / DT))
BASE_HEADER = ("time [s],reference [um],desired [um],position [um],position_true [um],"
               "input [A],u [um],e_F [um],sigma_hat [um],lambda_hat [1/s],b_L [um/s],"
               "b_U [um/s],temperature [C]")
ESTIMATES = ("sigma_hat", "lambda_hat", "b_L", "b_U")
METRIC_KEYS = {"rms_tracking_error", "max_abs_tracking_error", "saturation_fraction"}
SENTINEL = b"an existing file that a failing run must not touch\n"


def listing(folder: Path) -> dict:
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


def weight_names(document) -> list:
    n = len(document["play"]["weights"]) - 1
    l = (len(document["deadzone"]["weights"]) - 1) // 2
    return [f"p_hat_{j}" for j in range(n + 1)] + [f"w_hat_{i}" for i in range(-l, l + 1)]


def simulate_csv(model, path, *flags):
    """`simulate -m MODEL -o PATH -q FLAGS` (3 s of steps unless FLAGS say otherwise)."""
    if "--duration" not in flags and "--reference" not in flags:
        flags = ("--duration", DURATION) + tuple(flags)
    result = invoke("simulate", "-m", model["path"], "-o", path, "-q", *flags)
    assert_ok(result)
    assert result.stdout == "" and result.stderr == ""
    return read_output_csv(path)


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("cli_control")


@pytest.fixture(scope="module")
def model(workdir):
    """`identify OPENLOOP -o model.json -q`, run once for the module."""
    path = workdir / "model.json"
    result = invoke("identify", OPENLOOP, "-o", path, "-q")
    assert_ok(result)
    return {"path": path, "document": json.loads(path.read_text())}


@pytest.fixture(scope="module")
def steps_run(workdir, model):
    """`simulate -m model.json -o run.csv --json --duration 3` (steps, seed 0)."""
    path = workdir / "run.csv"
    result = invoke("simulate", "-m", model["path"], "-o", path, "--json", "--duration", DURATION)
    assert_ok(result)
    return {"path": path, "result": result, "frame": read_output_csv(path),
            "text": path.read_text()}


@pytest.fixture(scope="module")
def sines_config(workdir):
    path = workdir / "sines.toml"
    path.write_text("[scenario]\nheating_start_s = 1\nheating_end_s = 3\ncooling_end_s = 5\n"
                    "peak_temperature_c = 40\n")
    return path


@pytest.fixture(scope="module")
def reference_file(workdir):
    """2 s at 100 Hz: a sine in `reference`, a ramp in `ramp`."""
    time = np.arange(200) * 0.01
    frame = pd.DataFrame({"time": time, "reference": 280 + 60 * np.sin(2 * np.pi * time),
                          "ramp": 240 + 40 * time})
    path = workdir / "reference.csv"
    frame.to_csv(path, index=False)
    return {"path": path, "frame": frame}


@pytest.fixture
def out(tmp_path) -> Path:
    """An empty folder for a test's output files."""
    folder = tmp_path / "out"
    folder.mkdir()
    return folder


# ----------------------------------------------------------------------------- simulate
class TestSimulate:
    def test_json_is_one_document_on_stdout(self, steps_run):
        summary = json.loads(steps_run["result"].stdout)  # exactly one JSON document
        assert set(summary) == {"metrics", "output"}
        assert summary["output"] == str(steps_run["path"])
        metrics = summary["metrics"]
        assert METRIC_KEYS | {"steady_state_band"} <= set(metrics)
        for key in METRIC_KEYS | {"steady_state_band"}:
            assert isinstance(metrics[key], float) and np.isfinite(metrics[key]), key
        assert 0 <= metrics["saturation_fraction"] <= 1
        assert 0 < metrics["rms_tracking_error"] <= metrics["max_abs_tracking_error"]
        # a steps scenario has no temperature phases
        assert not {"rms_room", "rms_heating", "rms_cooling"} & set(metrics)

    def test_summary_on_stderr(self, steps_run):
        stderr = steps_run["result"].stderr
        assert f"adaptive controller, steps, {ROWS} steps of 0.0005 s" in stderr
        for key in METRIC_KEYS | {"steady_state_band"}:
            assert key in stderr
        assert "{" not in stderr
        assert "Traceback" not in stderr

    def test_csv_header(self, steps_run, model):
        header = steps_run["text"].splitlines()[1]  # after "# model_sha256: ..."
        assert header == ",".join([BASE_HEADER] + [
            f"{name} [{'um/A' if name.startswith('p_hat_') else '1'}]"
            for name in weight_names(model["document"])])
        # N = 5, L = 3: p_hat_0..p_hat_5 in um/A, w_hat_-3..w_hat_3 dimensionless
        assert header.endswith(",p_hat_0 [um/A],p_hat_1 [um/A],p_hat_2 [um/A],p_hat_3 [um/A],"
                               "p_hat_4 [um/A],p_hat_5 [um/A],w_hat_-3 [1],w_hat_-2 [1],"
                               "w_hat_-1 [1],w_hat_0 [1],w_hat_1 [1],w_hat_2 [1],w_hat_3 [1]")

    def test_csv_rows_and_time(self, steps_run):
        frame = steps_run["frame"]
        assert len(frame) == ROWS
        assert frame["time"].iloc[0] == 0.0
        assert np.allclose(np.diff(frame["time"]), DT, rtol=0, atol=1e-12)
        assert np.isfinite(frame.to_numpy()).all()

    def test_run_starts_at_the_identified_model(self, steps_run, model):
        first = steps_run["frame"].iloc[0]
        document = model["document"]
        assert first["sigma_hat"] == pytest.approx(document["offset"], rel=1e-12)
        names = weight_names(document)
        expected = document["play"]["weights"] + document["deadzone"]["weights"]
        assert [first[name] for name in names] == pytest.approx(expected, rel=1e-12)
        assert first["temperature"] == 22.0
        # steps: the reference is the first level
        # the first level of scenario 1: 40 % of the way up the synthetic actuator's range
        from msmatool.control.synthetic_plant import SimulatedActuator

        low, high = SimulatedActuator().output_range
        assert first["reference"] == pytest.approx(low + 0.40 * (high - low), rel=1e-12)

    def test_metrics_match_the_csv(self, steps_run):
        frame = steps_run["frame"]
        metrics = json.loads(steps_run["result"].stdout)["metrics"]
        error = frame["position_true"] - frame["desired"]
        assert metrics["rms_tracking_error"] == pytest.approx(np.sqrt(np.mean(error**2)))
        assert metrics["max_abs_tracking_error"] == pytest.approx(np.max(np.abs(error)))

    def test_csv_on_stdout(self, model, steps_run):
        result = invoke("simulate", "-m", model["path"], "-o", "-", "--duration", DURATION)
        assert_ok(result)
        assert result.stdout.splitlines()[0] == steps_run["text"].splitlines()[0]
        frame = read_output_csv(io.StringIO(result.stdout))
        pd.testing.assert_frame_equal(frame, steps_run["frame"])
        assert "adaptive controller, steps" in result.stderr
        assert not (Path.cwd() / "-").exists()

    def test_json_without_output_file(self, model):
        result = invoke("simulate", "-m", model["path"], "--json", "-q", "--duration", 0.5)
        assert_ok(result)
        summary = json.loads(result.stdout)
        assert summary["output"] is None
        assert METRIC_KEYS <= set(summary["metrics"])
        assert result.stderr == ""

    def test_sines_has_room_phase(self, model):
        result = invoke("simulate", "-m", model["path"], "--scenario", "sines", "--duration", 5,
                        "--json", "-q")
        assert_ok(result)
        metrics = json.loads(result.stdout)["metrics"]
        assert METRIC_KEYS <= set(metrics)
        assert "steady_state_band" not in metrics
        assert isinstance(metrics["rms_room"], float) and metrics["rms_room"] > 0
        # 5 s all at room temperature (the preset heats from 80 s): the whole run is the room phase
        assert metrics["rms_room"] == pytest.approx(metrics["rms_tracking_error"])

    def test_sines_with_heating_and_cooling(self, model, sines_config, out):
        result = invoke("simulate", "-m", model["path"], "--scenario", "sines", "-c", sines_config,
                        "--duration", 5, "--json", "-q", "-o", out / "sines.csv")
        assert_ok(result)
        metrics = json.loads(result.stdout)["metrics"]
        for key in ("rms_room", "rms_heating", "rms_cooling"):
            assert isinstance(metrics[key], float) and np.isfinite(metrics[key]) and metrics[key] > 0
        frame = read_output_csv(out / "sines.csv")
        assert len(frame) == int(round(5 / DT))
        temperature = frame.set_index("time")["temperature"]
        assert temperature.iloc[0] == 22.0
        assert temperature.max() == pytest.approx(40.0, abs=0.02)
        assert temperature.idxmax() == pytest.approx(3.0, abs=2 * DT)
        # sum of sinusoids around 300 um, not steps
        assert frame["reference"].nunique() > 1000

    def test_no_adapt_freezes_every_estimate(self, model, out):
        frame = simulate_csv(model, out / "fixed.csv", "--no-adapt")
        assert len(frame) == ROWS
        for name in ESTIMATES + tuple(weight_names(model["document"])):
            assert frame[name].nunique() == 1, name
        document = model["document"]
        assert frame["sigma_hat"].iloc[0] == pytest.approx(document["offset"], rel=1e-12)

    def test_adaptive_run_changes_the_estimates(self, steps_run, model):
        frame = steps_run["frame"]
        for name in ("sigma_hat", "lambda_hat", "b_U"):
            assert frame[name].nunique() > 1, name
        names = weight_names(model["document"])
        assert any(frame[name].nunique() > 1 for name in names if name.startswith("p_hat"))
        assert any(frame[name].nunique() > 1 for name in names if name.startswith("w_hat"))

    def test_no_adapt_summary(self, model):
        result = invoke("simulate", "-m", model["path"], "--no-adapt", "--duration", 0.5)
        assert_ok(result)
        assert "fixed compensator controller, steps" in result.stderr
        assert result.stdout == ""

    def test_same_seed_same_csv(self, model, steps_run, out):
        simulate_csv(model, out / "seed0.csv", "--seed", 0)
        # seed 0 is the default
        assert (out / "seed0.csv").read_bytes() == steps_run["path"].read_bytes()
        simulate_csv(model, out / "seed7a.csv", "--seed", 7)
        simulate_csv(model, out / "seed7b.csv", "--seed", 7)
        assert (out / "seed7a.csv").read_bytes() == (out / "seed7b.csv").read_bytes()

    def test_different_seeds_different_noise(self, model, steps_run, out):
        other = simulate_csv(model, out / "seed1.csv", "--seed", 1)
        base = steps_run["frame"]
        assert (other["position"] != base["position"]).mean() > 0.99
        # the reference does not depend on the seed
        assert other["reference"].equals(base["reference"])

    def test_record_every(self, model, steps_run, out):
        frame = simulate_csv(model, out / "every10.csv", "--record-every", 10)
        assert len(frame) == ROWS // 10
        assert np.allclose(np.diff(frame["time"]), 10 * DT, rtol=0, atol=1e-12)
        # the same run, recorded one step in ten
        full = steps_run["frame"].iloc[::10].reset_index(drop=True)
        np.testing.assert_allclose(frame.to_numpy(), full.to_numpy(), rtol=1e-12, atol=1e-12)

    def test_record_every_summary_counts_the_steps_simulated(self, model, out):
        # 3.0005 s = 6001 steps, recorded 601 rows
        result = invoke("simulate", "-m", model["path"], "--duration", 3.0005,
                        "--record-every", 10, "-o", out / "every10.csv")
        assert_ok(result)
        assert len(read_output_csv(out / "every10.csv")) == 601
        assert "6001 steps of 0.0005 s" in result.stderr

    def test_reference_file(self, model, reference_file, out):
        frame = simulate_csv(model, out / "ref.csv", "--reference", reference_file["path"])
        given = reference_file["frame"]
        # the file's span (0 .. 1.99 s) on the controller's grid
        assert len(frame) == int(round(1.99 / DT)) + 1
        assert frame["time"].iloc[-1] == pytest.approx(1.99)
        expected = np.interp(frame["time"], given["time"], given["reference"])
        np.testing.assert_allclose(frame["reference"], expected, rtol=0, atol=1e-9)
        # the file's samples themselves are on the grid
        on_grid = frame.iloc[::20].reset_index(drop=True)
        np.testing.assert_allclose(on_grid["reference"], given["reference"], rtol=0, atol=1e-9)

    def test_reference_file_json_and_summary(self, model, reference_file):
        result = invoke("simulate", "-m", model["path"], "--reference", reference_file["path"],
                        "--json")
        assert_ok(result)
        metrics = json.loads(result.stdout)["metrics"]
        assert METRIC_KEYS <= set(metrics)
        # not the steps scenario's reference: no steady-state band
        assert "steady_state_band" not in metrics
        assert f"adaptive controller, {reference_file['path']}, 3981 steps" in result.stderr

    def test_reference_column(self, model, reference_file, out):
        frame = simulate_csv(model, out / "ramp.csv", "--reference", reference_file["path"],
                             "--reference-column", "ramp")
        given = reference_file["frame"]
        expected = np.interp(frame["time"], given["time"], given["ramp"])
        np.testing.assert_allclose(frame["reference"], expected, rtol=0, atol=1e-9)

    def test_reference_file_with_duration(self, model, reference_file, out):
        frame = simulate_csv(model, out / "ref1s.csv", "--reference", reference_file["path"],
                             "--duration", 1)
        assert len(frame) == int(round(1 / DT))
        assert frame["time"].iloc[-1] < 1.0

    def test_a_headerless_reference_file_takes_a_rate(self, model, reference_file, out,
                                                      tmp_path):
        bare = tmp_path / "bare.dat"
        frame = reference_file["frame"]
        bare.write_text("".join(f"{value!r}\t0\n" for value in frame["reference"]))
        result = invoke("simulate", "-m", model["path"], "--reference", bare, "--reference-column",
                        0, "--rate", 100, "-o", out / "bare.csv", "-q")
        assert_ok(result)
        run = read_output_csv(out / "bare.csv")
        expected = np.interp(run["time"], frame["time"], frame["reference"])
        np.testing.assert_allclose(run["reference"], expected, rtol=0, atol=1e-9)
        # without a reference file, the rate is the open loop's excitation's
        assert_usage_error(invoke("simulate", "-m", model["path"], "--rate", 100), "--rate",
                           "is for --open-loop or a --reference file")

    def test_a_reference_the_plant_cannot_reach_is_run_with_a_warning(self, model, out,
                                                                      tmp_path):
        # a lab's own measured trajectory leaves its model's reach by noise: a warning, with
        # the share of steps, not a refusal
        far = tmp_path / "far.csv"
        pd.DataFrame({"time": [0.0, 0.5, 1.0], "reference": [280.0, 5000.0, 280.0]}).to_csv(
            far, index=False)
        result = invoke("simulate", "-m", model["path"], "--reference", far, "-o", out / "x.csv",
                        "-q")
        assert_ok(result)
        warning = result.stderr.splitlines()[0]
        assert warning.startswith(f"Warning: {far}: the reference (280 .. 5000 um) leaves what "
                                  "synthetic reaches (134.6 .. 461.9 um) at ")
        assert warning.endswith(" % of its steps, where it cannot be tracked: the tracking "
                                "error there is the plant's limit, not the controller's; keep "
                                "the reference within the plant's reach")
        assert (out / "x.csv").exists()

    def test_missing_reference_column(self, model, reference_file, out):
        result = invoke("simulate", "-m", model["path"], "--reference", reference_file["path"],
                        "--reference-column", "nope", "-o", out / "x.csv")
        line = assert_data_error(result)
        assert "'nope'" in line
        assert listing(out) == {}

    def test_config_overrides_a_controller_gain_and_dt(self, model, out, tmp_path):
        config = tmp_path / "controller.toml"
        config.write_text("[controller]\nlambda_initial_per_s = 300.0\ndt_s = 2e-4\n")
        frame = simulate_csv(model, out / "c.csv", "-c", config)
        assert frame["lambda_hat"].iloc[0] == 300.0
        assert len(frame) == int(round(DURATION / 2e-4))
        assert np.allclose(np.diff(frame["time"]), 2e-4, rtol=0, atol=1e-12)

    def test_gain_from_config_changes_the_run(self, model, steps_run, out, tmp_path):
        config = tmp_path / "k.toml"
        config.write_text("[controller]\nk_per_s = 10\n")
        frame = simulate_csv(model, out / "k.csv", "-c", config)
        assert len(frame) == ROWS
        assert not np.allclose(frame["input"], steps_run["frame"]["input"])

    def test_dt_flag(self, model, out):
        frame = simulate_csv(model, out / "dt.csv", "--dt", 6e-4)
        assert len(frame) == int(round(DURATION / 6e-4))
        assert np.allclose(np.diff(frame["time"]), 6e-4, rtol=0, atol=1e-12)

    def test_dt_flag_overrides_the_config_file(self, model, out, tmp_path):
        config = tmp_path / "dt.toml"
        config.write_text("[controller]\ndt_s = 2e-4\nlambda_initial_per_s = 300.0\n")
        frame = simulate_csv(model, out / "dt.csv", "-c", config, "--dt", 6e-4)
        assert len(frame) == int(round(DURATION / 6e-4))
        assert frame["lambda_hat"].iloc[0] == 300.0  # the rest of the file still applies


# ----------------------------------------------------------------------------- replay
class TestReplay:
    def test_replay_reproduces_the_current(self, model, steps_run, out):
        result = invoke("replay", steps_run["path"], "-m", model["path"], "--json",
                        "-o", out / "replay.csv")
        assert_ok(result)
        summary = json.loads(result.stdout)
        assert set(summary) == {"metrics", "output"}
        assert summary["output"] == str(out / "replay.csv")
        metrics = summary["metrics"]
        assert METRIC_KEYS | {"max_abs_input_difference"} <= set(metrics)
        assert metrics["max_abs_input_difference"] <= 1e-9
        assert f"replayed {steps_run['path']}" in result.stderr
        assert "max_abs_input_difference" in result.stderr
        assert "{" not in result.stderr

    def test_replay_csv(self, model, steps_run, out):
        result = invoke("replay", steps_run["path"], "-m", model["path"], "-q",
                        "-o", out / "replay.csv")
        assert_ok(result)
        assert result.stdout == "" and result.stderr == ""
        frame = read_output_csv(out / "replay.csv")
        run = steps_run["frame"]
        assert len(frame) == len(run)
        assert {"time", "reference", "desired", "position", "input", "u", "e_F",
                "recorded_input", "input_difference", *ESTIMATES} <= set(frame.columns)
        assert set(weight_names(model["document"])) <= set(frame.columns)
        np.testing.assert_array_equal(frame["recorded_input"], run["input"])
        assert np.max(np.abs(frame["input_difference"])) <= 1e-9
        np.testing.assert_allclose(frame["input"], run["input"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(frame["sigma_hat"], run["sigma_hat"], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(frame["desired"], run["desired"], rtol=1e-12, atol=1e-9)

    def test_replay_without_a_current_column(self, model, steps_run, out):
        path = out / "no_current.csv"
        steps_run["frame"].drop(columns=["input"]).to_csv(path, index=False)
        result = invoke("replay", path, "-m", model["path"], "--json", "-o", out / "replay.csv")
        assert_ok(result)
        metrics = json.loads(result.stdout)["metrics"]
        assert METRIC_KEYS <= set(metrics)
        assert "max_abs_input_difference" not in metrics
        assert "max_abs_input_difference" not in result.stderr
        frame = read_output_csv(out / "replay.csv")
        assert "input" in frame.columns
        assert not {"recorded_input", "input_difference"} & set(frame.columns)
        np.testing.assert_allclose(frame["input"], steps_run["frame"]["input"],
                                   rtol=0, atol=1e-9)

    def test_replay_from_stdin(self, model, steps_run):
        file_result = invoke("replay", steps_run["path"], "-m", model["path"], "--json", "-q")
        assert_ok(file_result)
        result = invoke("replay", "-", "-m", model["path"], "--json", input=steps_run["text"])
        assert_ok(result)
        summary = json.loads(result.stdout)
        assert summary["output"] is None
        assert summary["metrics"] == json.loads(file_result.stdout)["metrics"]
        assert summary["metrics"]["max_abs_input_difference"] <= 1e-9
        assert "replayed <stdin>" in result.stderr

    def test_closed_loop(self, model, steps_run, out):
        result = invoke("replay", steps_run["path"], "-m", model["path"], "--closed-loop",
                        "--json", "-o", out / "closed.csv")
        assert_ok(result)
        summary = json.loads(result.stdout)
        assert set(summary) == {"metrics", "output"}
        assert summary["output"] == str(out / "closed.csv")
        assert set(summary["metrics"]) == {"recorded", "simulated"}
        recorded, simulated = summary["metrics"]["recorded"], summary["metrics"]["simulated"]
        assert {"rms_tracking_error", "max_abs_tracking_error"} <= set(recorded)
        assert METRIC_KEYS <= set(simulated)
        for value in list(recorded.values()) + list(simulated.values()):
            assert np.isfinite(value)
        # the record was made by the same simulated actuator, seed and gains: the re-run
        # tracks as the record did
        assert simulated["rms_tracking_error"] == pytest.approx(recorded["rms_tracking_error"],
                                                                rel=1e-6)
        frame = read_output_csv(out / "closed.csv")
        assert len(frame) == len(steps_run["frame"])
        assert frame.columns.tolist() == steps_run["frame"].columns.tolist()
        assert "recorded run" in result.stderr
        assert "re-run on the simulated actuator" in result.stderr

    def test_json_with_csv_on_stdout_is_a_usage_error(self, model, steps_run):
        result = invoke("replay", steps_run["path"], "-m", model["path"], "--json", "-o", "-")
        assert_usage_error(result, "--json", "would both write to stdout")

    def test_csv_on_stdout(self, model, steps_run):
        result = invoke("replay", steps_run["path"], "-m", model["path"], "-o", "-", "-q")
        assert_ok(result)
        frame = read_output_csv(io.StringIO(result.stdout))
        assert len(frame) == ROWS
        assert np.max(np.abs(frame["input_difference"])) <= 1e-9
        assert result.stderr == ""


# ----------------------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def bad_files(workdir, model, steps_run):
    folder = workdir / "bad"
    folder.mkdir()
    document = dict(model["document"], schema="msmatool.mpim/3")
    (folder / "schema.json").write_text(json.dumps(document))
    (folder / "one_sample.csv").write_text("time,reference\n0,250\n")
    configs = {
        "alpha0.toml": "[controller]\nalpha_per_s = 0\n",
        "lambda_min.toml": "[controller]\nlambda_min_per_s = -1\n",
        "unknown.toml": "[controller]\nalpha = 150.0\n",
        "dt_large.toml": "[controller]\ndt_s = 1e-3\n",  # dt alpha = 0.15 > 0.1
        "negative_seed.toml": "[simulate]\nseed = -3\n",
    }
    for name, text in configs.items():
        (folder / name).write_text(text)
    run = steps_run["frame"].iloc[:200]
    run.drop(columns=["reference"]).to_csv(folder / "no_reference.csv", index=False)
    run.drop(columns=["position"]).to_csv(folder / "no_position.csv", index=False)
    return folder


BAD_INPUTS = [
    # id, arguments ({model}, {run}, {bad} are filled in), what the one error line says
    ("wrong-schema", ["simulate", "-m", "{bad}/schema.json"],
     "unsupported schema 'msmatool.mpim/3'"),
    ("one-sample-reference", ["simulate", "-m", "{model}", "--reference", "{bad}/one_sample.csv"],
     "at least two samples"),
    ("alpha-zero", ["simulate", "-m", "{model}", "-c", "{bad}/alpha0.toml"],
     "alpha0.toml: [controller] alpha_per_s must be > 0, got 0"),
    ("lambda-min-negative", ["simulate", "-m", "{model}", "-c", "{bad}/lambda_min.toml"],
     "lambda_min.toml: [controller] lambda_min_per_s must be > 0, got -1"),
    ("unknown-controller-key", ["simulate", "-m", "{model}", "-c", "{bad}/unknown.toml"],
     "unknown key 'alpha' in [controller]"),
    ("dt-too-large-for-alpha", ["simulate", "-m", "{model}", "-c", "{bad}/dt_large.toml"],
     "need dt alpha <= 0.1"),
    ("replay-without-reference", ["replay", "{bad}/no_reference.csv", "-m", "{model}"],
     "no column 'reference'"),
    ("replay-without-position", ["replay", "{bad}/no_position.csv", "-m", "{model}"],
     "no column 'position'"),
    ("replay-wrong-schema", ["replay", "{run}", "-m", "{bad}/schema.json"],
     "unsupported schema 'msmatool.mpim/3'"),
    ("replay-alpha-zero", ["replay", "{run}", "-m", "{model}", "-c", "{bad}/alpha0.toml"],
     "alpha0.toml: [controller] alpha_per_s must be > 0, got 0"),
    ("missing-model", ["simulate", "-m", "{bad}/nope.json"], "no such model file"),
]


@pytest.mark.parametrize("text, message", [
    ("[plant]\nbandwidth_per_s = -1.0", "[plant] bandwidth_per_s must be > 0, got -1.0"),
    ("[scenario]\nduration_s = -5.0", "[scenario] duration_s must be > 0, got -5.0"),
    ("[simulate]\nseed = -1", "[simulate] the seed must be an integer >= 0, got -1"),
])
def test_a_refused_config_value_names_its_file_and_section(text, message, model, tmp_path,
                                                           out):
    config = tmp_path / "bad.toml"
    config.write_text(text + "\n")
    assert_data_error(invoke("simulate", "-m", model, "-c", config, "-o", out / "run.csv"),
                      f"{config}: {message}")
    assert listing(out) == {}


# a refused option value is a usage error (exit 2) naming the option; the same value from a
# -c file is a data error (above)
BAD_OPTION_VALUES = [
    ("unknown-scenario", ["simulate", "-m", "{model}", "--scenario", "ramps"], "--scenario",
     "unknown scenario 'ramps' (choose from steps, sines)"),
    ("dt-zero", ["simulate", "-m", "{model}", "--dt", "0"], "--dt",
     "controller dt_s must be > 0, got 0.0"),
    ("dt-negative", ["simulate", "-m", "{model}", "--dt", "-1"], "--dt",
     "controller dt_s must be > 0, got -1.0"),
    ("record-every-zero", ["simulate", "-m", "{model}", "--record-every", "0"],
     "--record-every", "record_every must be an integer >= 1"),
    ("gain-nan", ["simulate", "-m", "{model}", "--gain", "alpha_per_s=nan"], "--gain",
     "controller alpha_per_s must be a finite number"),
    ("replay-gain-zero", ["replay", "{run}", "-m", "{model}", "--gain", "alpha_per_s=0"],
     "--gain", "controller alpha_per_s must be > 0"),
]


@pytest.mark.parametrize("arguments, option, message", [case[1:] for case in BAD_OPTION_VALUES],
                         ids=[case[0] for case in BAD_OPTION_VALUES])
def test_bad_option_value_is_a_usage_error(arguments, option, message, model, steps_run,
                                           bad_files, out):
    (out / "kept.csv").write_bytes(SENTINEL)
    args = _fill(arguments, model, steps_run, bad_files)
    result = invoke(*args, "-o", out / "kept.csv")
    assert_usage_error(result, option, message)
    assert listing(out) == {"kept.csv": SENTINEL}


def _fill(arguments, model, steps_run, bad_files):
    values = {"model": model["path"], "run": steps_run["path"], "bad": bad_files}
    return [a.format(**values) for a in arguments]


@pytest.mark.parametrize("arguments, message", [case[1:] for case in BAD_INPUTS],
                         ids=[case[0] for case in BAD_INPUTS])
def test_bad_input_writes_nothing(arguments, message, model, steps_run, bad_files, out):
    args = _fill(arguments, model, steps_run, bad_files)
    if args[0] == "simulate":
        args += ["--duration", "0.5"]
    result = invoke(*args, "-o", out / "new.csv", "--json")
    line = assert_data_error(result)
    assert message in line, line
    assert listing(out) == {}  # no output file, no temporary file left behind


@pytest.mark.parametrize("arguments, message", [case[1:] for case in BAD_INPUTS],
                         ids=[case[0] for case in BAD_INPUTS])
def test_bad_input_leaves_an_existing_file_untouched(arguments, message, model, steps_run,
                                                     bad_files, out):
    (out / "kept.csv").write_bytes(SENTINEL)
    args = _fill(arguments, model, steps_run, bad_files)
    if args[0] == "simulate":
        args += ["--duration", "0.5"]
    result = invoke(*args, "-o", out / "kept.csv")
    line = assert_data_error(result)
    assert message in line, line
    assert listing(out) == {"kept.csv": SENTINEL}


def test_simulate_json_with_csv_on_stdout_is_a_usage_error(model):
    result = invoke("simulate", "-m", model["path"], "--json", "-o", "-")
    assert_usage_error(result, "--json", "would both write to stdout")


def test_missing_output_folder_fails_before_the_run(model, out):
    target = out / "nowhere" / "run.csv"
    result = invoke("simulate", "-m", model["path"], "-o", target, "--duration", 0.5)
    assert_data_error(result, f"{target}: the folder {target.parent} does not exist")


@pytest.mark.parametrize("flags", [["--seed", "-1"], ["-c", "{bad}/negative_seed.toml"]],
                         ids=["flag", "config"])
def test_negative_seed(flags, model, steps_run, bad_files, out):
    args = _fill(["simulate", "-m", "{model}", "--duration", "0.5", *flags], model, steps_run,
                 bad_files)
    result = invoke(*args, "-o", out / "run.csv")
    if flags[0] == "--seed":  # an option's value: a usage error
        assert_usage_error(result, "--seed", "the seed must be an integer >= 0, got -1")
    else:  # the configuration file's: a data error
        assert "seed" in assert_data_error(result)
    assert listing(out) == {}


# ----------------------------------------------------------------------------- divergence
@pytest.fixture(scope="module")
def divergent_config(workdir):
    path = workdir / "divergent.toml"
    # absurd adaptation rates: the estimates overflow within a few steps
    path.write_text("[controller]\nbeta_per_s = 1e300\nweights_rate = 1e300\n")
    return path


class TestDivergence:
    def test_simulate_diverges_cleanly(self, model, divergent_config, out):
        result = invoke("simulate", "-m", model["path"], "-c", divergent_config, "--duration",
                        DURATION, "-o", out / "run.csv", "--json", "-q")
        assert result.exit_code == 1, (result.stdout, result.stderr, repr(result.exception))
        assert isinstance(result.exception, SystemExit), repr(result.exception)
        assert "Traceback" not in result.stderr
        assert result.stdout == ""
        assert result.stderr.startswith("Error: the loop diverged at t = ")
        assert re.match(r"Error: the loop diverged at t = [0-9.e+-]+ s \(sigma_hat = ",
                        result.stderr)
        assert "lambda_hat = " in result.stderr
        assert result.stderr.count("Error: ") == 1
        assert listing(out) == {}

    def test_divergence_leaves_an_existing_file_untouched(self, model, divergent_config, out):
        (out / "run.csv").write_bytes(SENTINEL)
        result = invoke("simulate", "-m", model["path"], "-c", divergent_config, "--duration",
                        DURATION, "-o", out / "run.csv", "-q")
        assert result.exit_code == 1
        assert result.stderr.startswith("Error: the loop diverged at t = ")
        assert listing(out) == {"run.csv": SENTINEL}

    def test_simulate_divergence_is_one_line(self, model, divergent_config, out):
        result = invoke("simulate", "-m", model["path"], "-c", divergent_config, "--duration",
                        DURATION, "-o", out / "run.csv", "-q")
        line = assert_data_error(result)
        assert line.startswith("Error: the loop diverged at t = ")
        assert "sigma_hat = " in line and "lambda_hat = " in line

    def test_replay_diverges_cleanly(self, model, steps_run, divergent_config, out):
        result = invoke("replay", steps_run["path"], "-m", model["path"], "-c", divergent_config,
                        "-o", out / "replay.csv", "--json", "-q")
        assert result.exit_code == 1, (result.stdout, result.stderr, repr(result.exception))
        assert isinstance(result.exception, SystemExit)
        assert "Traceback" not in result.stderr
        assert result.stdout == ""
        assert result.stderr.startswith("Error: the loop diverged at t = ")
        assert "sigma_hat = " in result.stderr and "lambda_hat = " in result.stderr
        assert listing(out) == {}


def test_a_run_csv_with_the_former_current_column_still_replays(model, steps_run, out):
    """Run CSVs of msmatool 0.1 named the commanded input ``current``."""
    path = out / "old_run.csv"
    steps_run["frame"].rename(columns={"input": "current"}).to_csv(path, index=False)
    result = invoke("replay", path, "-m", model["path"], "--json")
    assert_ok(result)
    assert json.loads(result.stdout)["metrics"]["max_abs_input_difference"] <= 1e-9
