"""lambda* identification and gain tuning (issue 4)."""

import json
import tomllib

import numpy as np
import pytest
from typer.testing import CliRunner

from msmatool.cli import app
from msmatool.control.controller import ControllerGains
from msmatool.control.step_response import estimate_bandwidth
from msmatool.control.synthetic_plant import PlantSettings, SimulatedActuator
from msmatool.control.scenarios import Scenario
from msmatool.workflows.executors import LocalPoolExecutor
from msmatool.control.gain_search import TuneSettings, candidate_gains, tune
from msmatool.workflows.demo import demo_data_path
from msmatool.errors import ConfigError, DataError, SolverError
from msmatool.formats.modelfile import read_model

class _SyntheticPlantRunner(CliRunner):
    """simulate and tune here run on the demo's synthetic actuator (``--plant synthetic``)."""

    def invoke(self, app, args, **kwargs):
        if args and args[0] in ("simulate", "replay", "tune") and "--plant" not in args:
            args = [*args, "--plant", "synthetic"]
        return super().invoke(app, args, **kwargs)


runner = _SyntheticPlantRunner()


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("dyn") / "model.json"
    result = runner.invoke(app, ["identify", str(demo_data_path("msma_openloop.csv")), "-o",
                                 str(path), "-q"])
    assert result.exit_code == 0, result.stderr
    return path


def step_log(bandwidth, rate=2000.0, seconds=8.0, seed=5):
    plant = SimulatedActuator(PlantSettings(bandwidth_per_s=bandwidth))
    time = np.arange(int(seconds * rate)) / rate
    levels = np.array([0.0, 1.3, -0.7, 0.4, 1.9, -1.6, 0.1, -0.4])
    current = levels[np.minimum((time // 1.0).astype(int), levels.size - 1)]
    record = plant.open_loop(time, current, seed=seed)
    return time, record.current, record.measured


@pytest.mark.parametrize("bandwidth", [60.0, 250.0, 700.0])
def test_lambda_is_recovered_within_5_percent(model_path, bandwidth):
    model = read_model(str(model_path)).model
    fit = estimate_bandwidth(model, *step_log(bandwidth))
    assert fit.lambda_per_s == pytest.approx(bandwidth, rel=0.05)
    assert fit.rms_error < fit.rms_error_static


def test_unresolvable_dynamics_are_reported(model_path):
    model = read_model(str(model_path)).model
    # 20 Hz sampling cannot see a 4 ms time constant
    with pytest.raises(SolverError, match="sits on the edge of the search interval"):
        estimate_bandwidth(model, *step_log(250.0, rate=20.0, seconds=8.0))
    with pytest.raises(DataError, match="the current is constant"):
        t = np.arange(100) * 1e-3
        estimate_bandwidth(model, t, np.zeros(100), np.ones(100))


def test_dynamics_command_writes_the_block_that_simulate_uses(model_path, tmp_path):
    out = tmp_path / "model2.json"
    result = runner.invoke(app, ["dynamics", str(demo_data_path("msma_steps.csv")), "-m",
                                 str(model_path), "-o", str(out), "--json"])
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["lambda"] == pytest.approx(250.0, rel=0.05)  # the demo plant's lambda*
    document = json.loads(out.read_text())
    assert document["dynamics"]["lambda"] == summary["lambda"]
    assert document["dynamics"]["unit"] == "1/s"
    assert set(document["dynamics"]["fit"]) >= {"rms_error", "nrmse_percent", "samples"}
    # everything else of the model file is kept
    original = json.loads(model_path.read_text())
    for key in ("play", "deadzone", "inverse", "fit", "provenance", "offset", "input_offset"):
        assert document[key] == original[key]
    # simulate starts lambda_hat from it
    run = tmp_path / "run.csv"
    result = runner.invoke(app, ["simulate", "-m", str(out), "--duration", "0.5", "-o", str(run),
                                 "-q"])
    assert result.exit_code == 0, result.stderr
    first = run.read_text().splitlines()[2].split(",")  # after the model_sha256 line
    header = run.read_text().splitlines()[1].split(",")
    assert float(first[header.index("lambda_hat [1/s]")]) == pytest.approx(summary["lambda"])


def test_dynamics_bad_input(model_path, tmp_path):
    out = tmp_path / "m.json"
    constant = tmp_path / "flat.csv"
    constant.write_text("time,current,displacement\n" + "".join(
        f"{k * 0.001},0.5,{100 + k % 3}\n" for k in range(50)))
    result = runner.invoke(app, ["dynamics", str(constant), "-m", str(model_path), "-o", str(out)])
    assert result.exit_code == 1
    assert result.stderr.strip() == "Error: the current is constant: there is no step response to fit"
    assert not out.exists()


def short_scenarios():
    return [Scenario(duration_s=6.0, levels_um=(250.0, 330.0, 220.0), hold_s=2.0, settle_s=0.5),
            Scenario(kind="sines", duration_s=6.0, peak_temperature_c=40.0, heating_start_s=1.0,
                     heating_end_s=3.0, cooling_end_s=5.0)]


def test_tuning_is_deterministic_whatever_the_jobs_and_never_worse(model_path):
    model = read_model(str(model_path)).model
    gains = ControllerGains()
    one = tune(model, gains, short_scenarios(), PlantSettings(), TuneSettings(budget=6))
    with LocalPoolExecutor(2) as pool:
        two = tune(model, gains, short_scenarios(), PlantSettings(), TuneSettings(budget=6),
                   executor=pool)
    assert one.to_dict() == two.to_dict()
    assert one.candidates == two.candidates
    assert one.cost <= one.default_cost
    assert one.candidates[0][0] == {**gains.__dict__}
    other_seed = tune(model, gains, short_scenarios(), PlantSettings(),
                      TuneSettings(budget=6, seed=3))
    assert [c[0] for c in other_seed.candidates[1:]] != [c[0] for c in one.candidates[1:]]


def test_candidates_respect_the_constraints():
    gains = ControllerGains()
    settings = TuneSettings(budget=40, bounds={"alpha_per_s": (50.0, 1000.0), "k_per_s": (1, 10)})
    for candidate in candidate_gains(gains, settings):
        assert candidate.alpha_per_s * candidate.dt_s <= 0.1 + 1e-12
        assert 1 <= candidate.k_per_s <= 10 or candidate is gains
        ControllerGains(**candidate.__dict__)  # valid gains


@pytest.mark.parametrize("kwargs, message", [
    (dict(budget=0), "the tune budget must be in 1 .. 100000"),
    (dict(jobs=0), "tune jobs must be in 1 .. 256"),
    (dict(bounds={"alpha": (1, 2)}), "unknown gain 'alpha'"),
    (dict(bounds={"gamma": (0.0, 1.0)}), "finite, with 0 < low <= high"),
    (dict(bounds={"gamma": (1e-6, float("inf"))}), "finite, with 0 < low <= high"),
    (dict(bounds={"alpha_per_s": ("a", 2.0)}), "finite, with 0 < low <= high"),
])
def test_tune_settings_are_validated(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        TuneSettings(**kwargs)


def test_tune_command(model_path, tmp_path):
    config = tmp_path / "tune.toml"
    config.write_text("[scenario]\nduration_s = 4.0\nlevels_um = [250.0, 320.0]\nhold_s = 2.0\n"
                      "settle_s = 0.5\n[tune]\nscenarios = [\"steps\"]\n")
    gains_file = tmp_path / "gains.toml"
    result = runner.invoke(app, ["tune", "-m", str(model_path), "-c", str(config), "--budget", "4",
                                 "-o", str(gains_file), "--json"])
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert set(summary) == {"cost", "default_cost", "gains"}
    assert summary["cost"] <= summary["default_cost"]
    tuned = tomllib.loads(gains_file.read_text())["controller"]
    for name, value in summary["gains"].items():
        assert tuned[name] == value
    # simulate -c gains.toml accepts it
    result = runner.invoke(app, ["simulate", "-m", str(model_path), "-c", str(gains_file),
                                 "--duration", "0.5", "--json", "-q"])
    assert result.exit_code == 0, result.stderr


def test_tune_budget_below_one_is_refused(model_path, tmp_path):
    gains_file = tmp_path / "gains.toml"
    result = runner.invoke(app, ["tune", "-m", str(model_path), "--budget", "0", "-o",
                                 str(gains_file)])
    assert result.exit_code == 2  # an option's value: a usage error naming it
    assert "--budget" in result.stderr and "the tune budget must be in 1 .. 100000, got 0" in result.stderr
    assert result.stdout == "" and not gains_file.exists()


def test_report_command(model_path, tmp_path):
    run = tmp_path / "run.csv"
    result = runner.invoke(app, ["simulate", "-m", str(model_path), "--duration", "3", "-o",
                                 str(run), "-q"])
    assert result.exit_code == 0, result.stderr
    page = tmp_path / "report.html"
    figures = tmp_path / "figures"
    result = runner.invoke(app, ["report", str(model_path), str(demo_data_path("msma_openloop.csv")),
                                 str(run), "-o", str(page), "--figures", str(figures)])
    assert result.exit_code == 0, result.stderr
    text = page.read_text()
    assert text.startswith("<!DOCTYPE html>") or text.lstrip().lower().startswith("<!doctype html")
    assert "http://" not in text and "https://" not in text
    assert text.count("<img ") == len(list(figures.glob("*.png"))) >= 5
    result = runner.invoke(app, ["report", str(model_path), str(run), "--format", "json"])
    assert result.exit_code == 0, result.stderr
    document = json.loads(result.stdout)
    assert {table["key"] for table in document["tables"]} >= {"identification", "tracking"}
    result = runner.invoke(app, ["report", str(run), "--format", "md"])
    assert result.exit_code == 0, result.stderr
    assert "|" in result.stdout


@pytest.mark.parametrize("make_inputs, message", [
    (lambda tmp: [], "a report needs at least one model or run"),
    (lambda tmp: [str(demo_data_path("msma_openloop.csv"))],
     "a lab log must follow the model file it belongs to"),
])
def test_report_bad_input(tmp_path, make_inputs, message):
    page = tmp_path / "report.html"
    page.write_text("old")
    result = runner.invoke(app, ["report", *make_inputs(tmp_path), "-o", str(page)])
    assert result.exit_code == 1
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert page.read_text() == "old"


def test_report_run_without_the_needed_columns(tmp_path):
    bad = tmp_path / "run.csv"
    bad.write_text("time,reference,position\n0,1,1\n0.1,1,1.1\n0.2,1,1.05\n")
    page = tmp_path / "report.html"
    result = runner.invoke(app, ["report", str(bad), "-o", str(page)])
    assert result.exit_code == 1
    assert "no 'desired', 'current' column" in result.stderr or "no 'desired'" in result.stderr
    assert not page.exists()


def test_gain_flags_override_the_configuration(model_path, tmp_path):
    def metrics(*flags):
        result = runner.invoke(app, ["simulate", "-m", str(model_path), "--duration", "2",
                                     "--json", "-q", *flags])
        assert result.exit_code == 0, result.stderr
        return json.loads(result.stdout)["metrics"]

    config = tmp_path / "gains.toml"
    config.write_text("[controller]\nalpha_per_s = 120.0\nk_per_s = 40.0\n")
    from_file = metrics("-c", str(config))
    from_flags = metrics("--gain", "alpha_per_s=120", "--gain", "k_per_s=40")
    assert from_file == from_flags
    assert from_flags != metrics()
    # the flag wins over the file
    assert metrics("-c", str(config), "--gain", "alpha_per_s=150", "--gain", "k_per_s=30") == metrics()


def test_gain_flags_are_checked(model_path):
    result = runner.invoke(app, ["simulate", "-m", str(model_path), "--gain", "alpha=3"])
    assert result.exit_code == 2
    assert "unknown gain 'alpha'" in result.stderr
    result = runner.invoke(app, ["simulate", "-m", str(model_path), "--gain", "alpha_per_s=fast"])
    assert result.exit_code == 2
    result = runner.invoke(app, ["simulate", "-m", str(model_path), "--gain", "alpha_per_s=0"])
    assert result.exit_code == 2  # a refused value of an option, too
    assert "--gain" in result.stderr
    assert "controller alpha_per_s must be > 0, got 0.0" in result.stderr
