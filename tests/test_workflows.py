"""The workflow layer called as plain functions, without typer: the settings merge and its rule
for who is at fault, typed requests that pickle (so an executor can run them elsewhere), and
each command's workflow against the library calls it strings together."""

from __future__ import annotations

import multiprocessing
import pickle
from pathlib import Path
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import pytest

from msmatool.workflows.demo import demo_data_path
from msmatool.errors import ConfigError, DataError, UsageError
from msmatool.formats.config import identification_settings, load_config
from msmatool.formats.modelfile import read_model
from msmatool.hysteresis.identification import identify
from msmatool.workflows.compensate import CompensateRequest, run_compensate
from msmatool.workflows.control import ControlOptions, PlantSpec, control_settings
from msmatool.workflows.dynamics import DynamicsRequest, run_dynamics
from msmatool.workflows.export_c import ExportCRequest, run_export_c
from msmatool.workflows.identify import (
    IdentifyOptions, LogOptions, identify_request, run_identify,
)
from msmatool.workflows.inputs import LogSpec
from msmatool.workflows.predict import PredictRequest, run_predict
from msmatool.workflows.replay import ReplayRequest, run_replay
from msmatool.workflows.report import ReportRequest, run_report
from msmatool.workflows.settings import gain_overrides, number_list, number_or_auto, resolve
from msmatool.workflows.simulate import SimulateRequest, run_simulate
from msmatool.workflows.tune import run_tune, tune_request

OPENLOOP = str(demo_data_path("msma_openloop.csv"))
VALIDATION = str(demo_data_path("msma_validation.csv"))
STEPS = str(demo_data_path("msma_steps.csv"))
TRAJECTORY = str(demo_data_path("desired_trajectory.csv"))
SMALL = IdentifyOptions(play_order=2, deadzone_order=1)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("workflows")


@pytest.fixture(scope="module")
def identified(folder):
    request = identify_request(OPENLOOP, SMALL, output_path=str(folder / "model.json"))
    return request, run_identify(request)


# ----------------------------------------------------------------------------- the merge
def test_resolve_blames_the_file_first_then_the_first_bad_given_value():
    def build(values):
        if values["a"] < 0 or values["b"] < 0:
            raise ConfigError(f"negative: {values}")
        return dict(values)

    assert resolve(build, {"a": 1, "b": 2}, {"a": 5, "b": None}) == {"a": 5, "b": 2}
    with pytest.raises(ConfigError):  # the file's own value: exit 1
        resolve(build, {"a": -1, "b": 2}, {"a": 5})
    with pytest.raises(UsageError) as caught:  # a given value: exit 2, named
        resolve(build, {"a": 1, "b": 2}, {"a": 3, "b": -4})
    assert caught.value.setting == "b" and caught.value.exit_code == 2


def test_identify_request_merges_options_over_file_over_defaults(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text("[identify]\nplay_order = 3\ndeadzone_order = 2\nseed = 7\n")
    request = identify_request(OPENLOOP, IdentifyOptions(deadzone_order=1), str(config))
    assert (request.settings.play_order, request.settings.deadzone_order) == (3, 1)
    assert request.settings.seed == 7  # the file's
    assert request.settings.max_fit_samples == load_config(None)["identify"]["max_fit_samples"]
    assert request.log.columns == {"input": "current", "output": "displacement"}
    assert request.log.nan == "error" and request.log.resample is False  # [log] defaults


def test_identify_request_thresholds_decide_the_order():
    request = identify_request(OPENLOOP, IdentifyOptions(play_thresholds=(0.0, 0.5, 1.0)))
    assert request.settings.play_order == 2
    with pytest.raises(UsageError) as caught:
        identify_request(OPENLOOP, IdentifyOptions(play_order=4, play_thresholds=(0.0, 0.5)))
    assert caught.value.setting == "play_order"
    assert "disagrees with the 2 play thresholds given (N = 1)" in str(caught.value)


@pytest.mark.parametrize("options, setting", [
    (IdentifyOptions(play_order=-1), "play_order"),
    (IdentifyOptions(refine=False, loss="huber"), "loss"),
    (IdentifyOptions(validate=VALIDATION, split=0.5), "split"),
    (IdentifyOptions(split=1.0), "split"),
    (IdentifyOptions(orders_auto=True, play_order=3), "orders"),
    (IdentifyOptions(max_play_order=3), "orders"),
])
def test_identify_request_refuses_options_as_usage_errors(options, setting):
    with pytest.raises(UsageError) as caught:
        identify_request(OPENLOOP, options)
    assert caught.value.setting == setting


def test_conflicts_between_options_are_the_workflows_to_refuse():
    # what the command line's parser cannot see, refused with the setting to name (the CLI
    # maps it to the option) before any file is read: none of these paths exists
    from msmatool.workflows.batch import batch_items
    from msmatool.workflows.executors import ExecutorSpec
    from msmatool.workflows.openloop import check_open_loop_options
    from msmatool.workflows.replay import check_replay_options
    from msmatool.workflows.simulate import check_closed_loop_options

    none_given = dict.fromkeys(("input_column", "time_column", "rate"), False)
    calls = [
        (lambda: LogOptions(time_column="t", rate_hz=5.0).check(), "rate"),
        (lambda: LogOptions(input_column="4", output_column="4").check(), "output_column"),
        (lambda: identify_request("no.csv", SMALL, executor=ExecutorSpec("local", 2)), "jobs"),
        (lambda: batch_items(["no.csv"], "no-manifest.csv", SMALL), "manifest"),
        (lambda: batch_items(["no.csv"], None, IdentifyOptions(validate=("a", "b"))),
         "validate"),
        (lambda: check_open_loop_options({"scenario": False, "adapt": True}, None, None,
                                         "decaying-sine", none_given, None, None), "adapt"),
        (lambda: check_open_loop_options({}, "m.json", "synthetic", "decaying-sine",
                                         none_given, None, None), "plant"),
        (lambda: check_open_loop_options({}, None, None, "no.csv", none_given, 0.1, None),
         "dt_s"),
        (lambda: check_closed_loop_options(None, None, None, {"time_column": False}, None, None),
         "model"),
        (lambda: check_closed_loop_options("m.json", None, None, {"time_column": True}, "t",
                                           None),
         "time_column"),
        (lambda: check_closed_loop_options("m.json", "steps", "run.csv", {}, None, None),
         "reference"),
        (lambda: check_replay_options(False, None, None, 250.0, None), "bandwidth_per_s"),
    ]
    for call, setting in calls:
        with pytest.raises(UsageError) as caught:
            call()
        assert caught.value.setting == setting
    LogOptions(time_column="t").check()
    check_closed_loop_options("m.json", None, "run.csv", {"time_column": True}, "t", None)
    check_replay_options(True, None, None, 250.0, 0.1)
    assert identify_request(OPENLOOP, IdentifyOptions(orders_auto=True), executor=ExecutorSpec(
        "local", 2)).executor == ExecutorSpec("local", 2)


def test_identify_request_refuses_a_bad_file_as_a_config_error(tmp_path):
    config = tmp_path / "bad.toml"
    config.write_text("[identify]\nplay_order = -2\n")
    with pytest.raises(ConfigError) as caught:
        identify_request(OPENLOOP, IdentifyOptions(play_order=3), str(config))
    assert not isinstance(caught.value, UsageError)


def test_orders_auto_defaults_to_a_split_and_reads_the_bounds():
    request = identify_request(OPENLOOP, IdentifyOptions(orders_auto=True, max_play_order=2,
                                                         max_deadzone_order=1))
    assert request.split == 0.7
    assert request.orders.play_orders == (1, 2) and request.orders.deadzone_orders == (0, 1)


def test_option_texts():
    assert number_list("0, 0.5,1", "play_thresholds") == (0.0, 0.5, 1.0)
    assert number_or_auto(" Auto ", "warmup_s") == "auto"
    assert number_or_auto("2.5", "warmup_s", minimum=0.0) == 2.5
    for text, call in (("0,x", lambda t: number_list(t, "play_thresholds")),
                       ("-1", lambda t: number_or_auto(t, "warmup_s", minimum=0.0)),
                       ("nan", lambda t: number_or_auto(t, "input_offset"))):
        with pytest.raises(UsageError):
            call(text)
    assert gain_overrides(["alpha_per_s=120", " k_per_s = 3"]) == {"alpha_per_s": 120.0,
                                                                  "k_per_s": 3.0}
    with pytest.raises(UsageError, match="unknown gain 'alpha'"):
        gain_overrides(["alpha=1"])


def test_control_settings_rule(tmp_path):
    settings = control_settings(None, ControlOptions(scenario="sines", dt_s=2e-4,
                                                     gains={"k_per_s": 12.0}, record_every=5))
    assert settings.scenario.kind == "sines" and settings.gains.dt_s == 2e-4
    assert settings.gains.k_per_s == 12.0 and settings.run.record_every == 5
    with pytest.raises(UsageError) as caught:
        control_settings(None, ControlOptions(dt_s=0.0))
    assert caught.value.setting == "dt_s"
    with pytest.raises(UsageError) as caught:
        control_settings(None, ControlOptions(scenario="ramps"))
    assert caught.value.setting == "scenario"
    config = tmp_path / "c.toml"
    config.write_text("[simulate]\nrecord_every = 0\n")
    with pytest.raises(ConfigError) as caught:
        control_settings(str(config), ControlOptions(seed=3))
    assert not isinstance(caught.value, UsageError)


# ----------------------------------------------------------------------------- identify
def test_run_identify_is_the_library_identification(identified, folder):
    request, outcome = identified
    log = request.log.read()
    settings = identification_settings({**load_config(None)["identify"], "play_order": 2,
                                        "deadzone_order": 1})
    direct = identify(log.time, log.values["input"], log.values["output"], settings)
    # the same computation (to round-off: the solver's threads sum in any order)
    np.testing.assert_allclose(outcome.document.model.play.weights, direct.model.play.weights,
                               rtol=1e-12)
    assert outcome.output_path == str(folder / "model.json")
    written = read_model(outcome.output_path)
    assert written.fit["nrmse_percent"] == outcome.to_dict()["fit"]["nrmse_percent"]
    assert "identified N = 2, L = 1" in outcome.summary()


def _run_pickled(payload):
    return pickle.dumps(run_identify(pickle.loads(payload)).document.model.play.weights)


def test_a_request_runs_the_same_in_another_process(identified):
    request, outcome = identified
    request = replace(request, output_path=None)
    # a fresh interpreter, as on another machine (and no fork of this one's threads)
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        weights = pickle.loads(pool.submit(_run_pickled, pickle.dumps(request)).result())
    np.testing.assert_allclose(weights, outcome.document.model.play.weights, rtol=1e-12)


def test_run_identify_validates_on_a_second_log():
    request = identify_request(OPENLOOP, replace(SMALL, validate=VALIDATION))
    outcome = run_identify(request)
    assert outcome.validation.kind == "log" and outcome.validation.source == VALIDATION
    assert outcome.document.fit["validation"]["samples"] > 0


def test_validation_log_with_other_signals_is_refused(tmp_path):
    other = tmp_path / "other.csv"
    other.write_text("time,current,position\n0,0,0\n0.1,1,1\n0.2,0,0\n")
    request = identify_request(OPENLOOP, replace(SMALL, validate=str(other),
                                                 log=LogOptions(output_column="displacement")))
    with pytest.raises(DataError, match="no column 'displacement'"):
        run_identify(request)


# ----------------------------------------------------------------------------- the others
def test_predict_compensate_dynamics(identified, folder):
    _, outcome = identified
    document = outcome.document
    prediction = run_predict(PredictRequest(document, LogSpec(VALIDATION, {
        "input": "current", "output": "displacement"}), warmup_s=0.0,
        output_path=str(folder / "prediction.csv")))
    assert prediction.evaluation.fit.samples == 10000
    assert (folder / "prediction.csv").read_text().startswith(
        "time [s],input [A],measured [um],predicted [um],error [um]")
    compensation = run_compensate(CompensateRequest(
        document, LogSpec(TRAJECTORY, {"desired": None}), round_trip=True))
    assert compensation.max_round_trip_error < 1e-9 * 500
    assert compensation.output_path is None
    dynamics = run_dynamics(DynamicsRequest(document, LogSpec(STEPS, {
        "input": "current", "output": "displacement"})))
    assert dynamics.document.extra["dynamics"]["lambda"] == dynamics.fit.lambda_per_s


def test_simulate_replay_tune_export_report(identified, folder):
    _, outcome = identified
    document = outcome.document
    settings = control_settings(None, ControlOptions(PlantSpec("synthetic"), duration_s=1.0))
    run_path = str(folder / "run.csv")
    simulated = run_simulate(SimulateRequest(document, settings, output_path=run_path))
    assert simulated.run.settings["steps"] == 2000 and simulated.output_path == run_path
    replayed = run_replay(ReplayRequest(run_path, document, settings))
    assert replayed.metrics["max_abs_input_difference"] <= 1e-9
    closed = run_replay(ReplayRequest(run_path, document, settings, closed_loop=True))
    assert set(closed.metrics) == {"recorded", "simulated"}

    request = tune_request(document, settings, None, str(folder / "gains.toml"),
                           scenario="steps", budget=2)
    tuned = run_tune(request)
    assert tuned.result.cost <= tuned.result.default_cost
    assert "[controller]" in (folder / "gains.toml").read_text()

    exported = run_export_c(ExportCRequest(outcome.output_path, settings, True,
                                           str(folder / "c")))
    assert [path.rsplit("/", 1)[1] for path in exported.files] == ["msma_model.h",
                                                                   "msma_model.c"]
    page = run_report(ReportRequest((outcome.output_path, OPENLOOP, run_path), (-2.0, 2.0),
                                    output_format="md", output_path=str(folder / "r.md")))
    assert page.figure_count >= 2 and (folder / "r.md").read_text() == page.text


@pytest.mark.parametrize("package", ["hysteresis", "control", "formats", "codegen", "workflows",
                                     "report"])
def test_every_public_name_resolves(package):
    import importlib

    module = importlib.import_module(f"msmatool.{package}")
    assert module.__all__ and sorted(module.__all__) == sorted(set(module.__all__))
    for name in module.__all__:
        assert getattr(module, name) is not None, name
    with pytest.raises(AttributeError):
        getattr(module, "no_such_name")


# ----------------------------------------------------------------------------- the user's plant
@pytest.fixture(scope="module")
def with_dynamics(identified, folder):
    _, outcome = identified
    path = str(folder / "model_dynamics.json")
    run_dynamics(DynamicsRequest(outcome.output_path, LogSpec(STEPS, {
        "input": "current", "output": "displacement"}), output_path=path))
    return path


def test_the_default_plant_is_the_controllers_own_model(with_dynamics):
    settings = control_settings(None, ControlOptions(duration_s=4.0))
    outcome = run_simulate(SimulateRequest(with_dynamics, settings))
    assert "optimistic case" in outcome.notes[1] and with_dynamics in outcome.notes[0]
    document = read_model(with_dynamics)
    # the controller's limits are the plant's: the model's identified input range
    assert outcome.run.settings["controller"]["input_min"] == document.fit.input_range[0]
    assert outcome.run.settings["plant"]["bandwidth_per_s"] == document.extra["dynamics"]["lambda"]
    assert outcome.run.settings["plant"]["noise_rms"] == document.fit.noise_rms
    assert outcome.run.metrics["steady_state_band"] < 0.005 * np.ptp(document.fit.output_range)


def test_a_plant_needs_lambda_noise_and_limits(identified, folder, tmp_path):
    _, outcome = identified
    settings = control_settings(None, ControlOptions(duration_s=0.5))
    with pytest.raises(DataError, match="a plant needs lambda") as caught:
        run_simulate(SimulateRequest(outcome.output_path, settings))
    assert caught.value.remedy == "plant_bandwidth"
    document = read_model(outcome.output_path)
    old = tmp_path / "old.json"
    block = {k: v for k, v in document.fit.to_dict().items() if k != "noise_rms"}
    old.write_text(replace(document, fit=block).to_json())
    given = control_settings(None, ControlOptions(PlantSpec(bandwidth_per_s=300.0),
                                                  duration_s=0.5))
    with pytest.raises(DataError, match="has no noise_rms") as caught:
        run_simulate(SimulateRequest(str(old), given))
    assert caught.value.remedy == "plant_noise"
    noisy = control_settings(None, ControlOptions(PlantSpec(bandwidth_per_s=300.0,
                                                            noise_rms=0.1), duration_s=0.5))
    assert run_simulate(SimulateRequest(str(old), noisy)).run.settings["plant"]["noise_rms"] == 0.1
    with pytest.raises(UsageError, match="leave no room") as caught:
        PlantSpec(bandwidth_per_s=300.0, input_limits=(1.0, 1.0))
    assert caught.value.setting == "input_limits"
    with pytest.raises(UsageError, match="must be a finite number > 0"):
        PlantSpec(bandwidth_per_s=-3.0)


def test_units_must_agree(identified, tmp_path):
    _, outcome = identified
    document = read_model(outcome.output_path)
    volts = tmp_path / "volts.json"
    volts.write_text(replace(document, units={"input": "V", "output": "um"}).to_json())
    settings = control_settings(None, ControlOptions(PlantSpec("synthetic"), duration_s=0.5))
    with pytest.raises(DataError, match=r"the plant \(synthetic\) has its input in A but the "
                                        r"controller model .*volts.json in V"):
        run_simulate(SimulateRequest(str(volts), settings))


def test_levels_outside_the_plant_are_refused(with_dynamics, tmp_path):
    config = tmp_path / "far.toml"
    config.write_text("[scenario]\nlevels_um = [250.0, 9000.0]\n")
    settings = control_settings(str(config), ControlOptions(duration_s=0.5))
    with pytest.raises(ConfigError, match=r"scenario level 2 \(9000 um\) lies outside what "
                                          r"the plant \(.*\) reaches"):
        run_simulate(SimulateRequest(with_dynamics, settings))


def test_model_plant_step_is_the_model_through_first_order_dynamics(with_dynamics):
    from msmatool.control.model_plant import ModelPlant, model_plant_step

    document = read_model(with_dynamics)
    plant = ModelPlant(document.model, 400.0, 0.0, tuple(document.fit.input_range),
                       tuple(document.fit.output_range), units=document.units)
    dt = 5e-4
    kernel = plant.kernel(dt)
    current = 1.5 * np.sin(np.linspace(0, 6 * np.pi, 3000))
    static = document.model.predict(current)
    decay = np.exp(-400.0 * dt)
    expected, position = [], plant.initial_position(22.0)
    state = kernel.play_state0.copy()
    for k, value in enumerate(current):
        position = model_plant_step(state, position, value, 22.0, kernel.constants,
                                    kernel.play_thresholds, kernel.play_weights,
                                    kernel.deadzone_thresholds, kernel.deadzone_weights)
        expected.append(position)
    reference, position = [], plant.initial_position(22.0)
    for value in static:
        position = decay * position + (1 - decay) * value
        reference.append(position)
    np.testing.assert_allclose(expected, reference, rtol=0, atol=1e-9 * np.ptp(static))


def test_former_names_of_the_input_limits_still_read(tmp_path):
    config = tmp_path / "old_gains.toml"
    config.write_text("[controller]\ncurrent_min_a = -1.5\ncurrent_max_a = 1.5\n")
    settings = control_settings(str(config))
    assert (settings.gains.input_min, settings.gains.input_max) == (-1.5, 1.5)
    assert settings.limits_given
    assert gain_overrides(["current_max_a=1"]) == {"input_max": 1.0}
    assert not control_settings(None).limits_given


@pytest.mark.parametrize("scale, offset, message", [
    (1e-300, 0.0, "values this small or large cannot be normalized"),
    (1e-11, 1e6, "a range below the precision of its values"),
])
def test_logs_that_cannot_be_normalized_are_refused(tmp_path, scale, offset, message):
    import pandas as pd

    frame = pd.read_csv(OPENLOOP).iloc[:2000]
    frame.iloc[:, 2] = offset + scale * frame.iloc[:, 2]
    path = tmp_path / "scaled.csv"
    frame.to_csv(path, index=False)
    with pytest.raises(DataError, match=message):
        run_identify(identify_request(str(path), SMALL))


def test_a_desired_value_beyond_the_inverse_is_refused(identified, tmp_path):
    _, outcome = identified
    path = tmp_path / "far.csv"
    lines = Path(TRAJECTORY).read_text().splitlines()
    header, first = lines[0], lines[1].split(",")
    first[header.split(",").index(next(n for n in header.split(",") if "displacement" in n))] = "-1e308"
    path.write_text("\n".join([header, ",".join(first)] + lines[2:600]) + "\n")
    with pytest.raises(DataError, match="gives no finite input through the inverse model"):
        run_compensate(CompensateRequest(outcome.document, LogSpec(str(path), {"desired": None})))
