"""The adaptive controller with a temperature family (msmatool/control/controller.py): the
estimates are the family at the measured temperature plus adaptive corrections; simulate,
replay and tune with a family model file, and the refusals.

The knots are identified once per module from the shipped logs at 22, 37 and 52 °C with one
dead zone (L = 0, so every knot shares the dead-zone threshold [0]) at the default, shared,
play thresholds, and joined with ``MPIMFamily.from_models``; runs are a few seconds long.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from msmatool.control.controller import ControllerGains, _controller_step_at
from msmatool.control.controller_arrays import controller_setup
from msmatool.control.controller_layout import (
    DEADZONE_FLOOR, N_OUTPUTS, PLAY_FLOOR, SIGMA, STEP_OUTPUTS,
)
from msmatool.control.controller_twin import reference_state, reference_step
from msmatool.control.model_plant import ModelPlant
from msmatool.control.synthetic_plant import PlantSettings
from msmatool.control.scenarios import Scenario
from msmatool.control.simulation import replay, simulate
from msmatool.workflows.demo import demo_data_path
from msmatool.errors import ModelError
from msmatool.formats.modelfile import ModelDocument, read_model
from msmatool.hysteresis.family import MPIMFamily

from .cli_helpers import assert_data_error, assert_ok, assert_usage_error
from .cli_helpers import read_output_csv
from .cli_helpers import invoke as invoke_cli

KNOTS_C = (22.0, 37.0, 52.0)
DT = 5e-4


def invoke(*args):
    """replay runs on the synthetic plant unless the test names one (the family file has no
    dynamics block for a plant of its own)."""
    if args and args[0] == "replay" and "--plant" not in args:
        args = (*args, "--plant", "synthetic")
    return invoke_cli(*args)


def short_sines(duration_s: float = 3.0, peak_c: float = 52.0) -> Scenario:
    """Scenario 2 squeezed into a few seconds: heating from 0.5 s to 1.5 s, cooling until 2.5 s."""
    return Scenario(kind="sines", duration_s=duration_s, offset=0.5, amplitudes=(0.16, 0.07),
                    frequencies_hz=(1.0, 3.7), phases_rad=(0.0, 0.5), room_temperature_c=22.0,
                    peak_temperature_c=peak_c, heating_start_s=0.5, heating_end_s=1.5,
                    cooling_end_s=2.5)


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("family_control")


@pytest.fixture(scope="module")
def knot_files(workdir):
    """`identify msma_{T}c.csv --deadzone-order 0` for T = 22, 37, 52."""
    paths = []
    for temperature in KNOTS_C:
        path = workdir / f"knot_{temperature:g}.json"
        result = invoke("identify", demo_data_path(f"msma_{temperature:g}c.csv"),
                        "--deadzone-order", 0, "-o", path, "-q")
        assert_ok(result)
        paths.append(path)
    return paths


@pytest.fixture(scope="module")
def knots(knot_files):
    return [read_model(str(path)) for path in knot_files]


@pytest.fixture(scope="module")
def family(knots):
    return MPIMFamily.from_models(KNOTS_C, [document.model for document in knots])


@pytest.fixture(scope="module")
def single(knots):
    """The model at 22 °C."""
    return knots[0].model


@pytest.fixture(scope="module")
def family_file(workdir, knots, family):
    """The family as a model file: the knots' fit block, with every knot's ranges and the
    largest noise."""
    fit = dict(knots[0].fit.to_dict())
    fit["output_range"] = [min(d.fit.output_range[0] for d in knots),
                           max(d.fit.output_range[1] for d in knots)]
    fit["noise_rms"] = max(d.fit.noise_rms for d in knots)
    path = workdir / "family.json"
    path.write_text(ModelDocument(family, dict(knots[0].units), fit).to_json())
    return path


@pytest.fixture(scope="module")
def cli_config(workdir):
    """Scenario 2 in 4 s (heating 1-2 s, cooling until 3 s)."""
    path = workdir / "sines.toml"
    path.write_text("[scenario]\nduration_s = 4.0\nheating_start_s = 1\nheating_end_s = 2\n"
                    "cooling_end_s = 3\n")
    return path


@pytest.fixture(scope="module")
def family_run(workdir, family_file, cli_config):
    """`simulate -m family.json --plant synthetic --scenario sines -c sines.toml -o run.csv`."""
    path = workdir / "family_run.csv"
    result = invoke("simulate", "-m", family_file, "--plant", "synthetic", "--scenario", "sines",
                    "-c", cli_config, "-o", path, "--json")
    assert_ok(result)
    return {"path": path, "result": result, "frame": read_output_csv(path)}


@pytest.fixture
def out(tmp_path) -> Path:
    folder = tmp_path / "out"
    folder.mkdir()
    return folder


def equal_knots(model) -> MPIMFamily:
    return MPIMFamily.from_models(KNOTS_C, [model, model, model])


# ----------------------------------------------------------------------------- the controller
@pytest.mark.parametrize("adapt", [True, False])
def test_a_family_whose_knots_are_one_model_runs_todays_single_model_run_exactly(single, adapt):
    scenario = short_sines()
    today = simulate(single, ControllerGains(), scenario, seed=3, adapt=adapt)
    with_family = simulate(equal_knots(single), ControllerGains(), scenario, seed=3,
                           adapt=adapt)
    assert set(with_family.columns) == set(today.columns) | {"temperature_measured"}
    for name, values in today.columns.items():
        np.testing.assert_array_equal(with_family.columns[name], values, err_msg=name)
    assert with_family.metrics == today.metrics


def test_a_single_model_setup_is_todays_and_a_family_of_one_model_has_its_constants(single):
    setup = controller_setup(single, ControllerGains())
    assert not setup.is_family and setup.knot_temperatures.size == 0
    family_setup = controller_setup(equal_knots(single), ControllerGains())
    assert family_setup.is_family
    np.testing.assert_array_equal(family_setup.constants, setup.constants)
    with pytest.raises(ModelError, match="starts at a temperature"):
        family_setup.initial_state(260.0)


def moving_temperature(k: int) -> float:
    """Across all three knots and outside them (held), with steps and ramps."""
    return 30.0 + 32.0 * np.sin(k / 170.0) + (6.0 if (k // 400) % 2 else 0.0)


@pytest.mark.parametrize("adapt", [True, False])
def test_compiled_step_and_reference_agree_to_1e_12_with_a_moving_temperature(family, adapt):
    """The compiled step holds the estimates and the family's values at the last temperature;
    the reference holds the corrections themselves: the same controller."""
    gains = ControllerGains(weights_rate=200.0)  # adaptation that visibly moves the weights
    setup = controller_setup(family, gains, adapt=adapt)
    scalars, p, w, h, anchor = setup.initial_state_at(262.0, moving_temperature(0))
    state = reference_state(setup, 262.0, moving_temperature(0))
    out = np.zeros(N_OUTPUTS)
    rng = np.random.default_rng(1)
    worst = 0.0
    for k in range(3000):
        reference = 290 + 90 * np.sin(k / 200) + 20 * np.sin(k / 13)
        measured = reference + 15 * np.sin(k / 31) + rng.normal()
        temperature = moving_temperature(k)
        _controller_step_at(scalars, p, w, h, anchor, setup.knot_temperatures,
                            setup.knot_table, setup.play_thresholds, setup.deadzone_thresholds,
                            setup.constants, reference, measured, temperature, out)
        expected = reference_step(state, setup, reference, measured, temperature)
        for index, key in enumerate(STEP_OUTPUTS):
            worst = max(worst, abs(out[index] - expected[key]) / max(1.0, abs(expected[key])))
        estimates = np.concatenate([scalars, p, w])
        expected_estimates = np.concatenate([state["scalars"], state["p"], state["w"]])
        worst = max(worst, np.max(np.abs(estimates - expected_estimates)
                                  / np.maximum(1, np.abs(estimates))))
        # the compiled state's corrections are the reference's (relative to the estimates)
        corrections = np.concatenate([p, w, [scalars[SIGMA]]]) - anchor
        scale = np.maximum(1, np.abs(np.concatenate([p, w, [scalars[SIGMA]]])))
        worst = max(worst, np.max(np.abs(corrections - state["corrections"]) / scale))
    assert worst <= 1e-12  # relative to max(1, |value|)
    if adapt:  # the adaptation did learn something the family does not hold
        assert np.max(np.abs(state["corrections"])) > 1e-3


def test_a_temperature_move_that_leaves_the_invertible_set_is_projected_before_use(single):
    """A correction learnt at one knot that would make the weights inadmissible at another:
    the estimates formed there are projected before the step uses them (both twins)."""
    from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition

    weak = MPIM(PrandtlIshlinskii(single.play.thresholds, 0.1 * single.play.weights,
                                  single.play.initial_state),
                Superposition(single.deadzone.thresholds, single.deadzone.weights),
                single.offset, single.input_offset)
    family = MPIMFamily.from_models((20.0, 50.0), [single, weak])
    setup = controller_setup(family, ControllerGains(), adapt=False)
    scalars, p, w, h, anchor = setup.initial_state_at(262.0, 20.0)
    state = reference_state(setup, 262.0, 20.0)
    learnt = -0.5 * single.play.weights  # a correction learnt at 20 C
    p += learnt
    state["corrections"][:p.size] = learnt
    state["p"][:] = p
    assert np.all(np.cumsum(p) > setup.constants[PLAY_FLOOR])  # admissible at 20 C
    assert np.any(np.cumsum(0.1 * single.play.weights + learnt) < 0)  # not at 50 C
    out = np.zeros(N_OUTPUTS)
    _controller_step_at(scalars, p, w, h, anchor, setup.knot_temperatures, setup.knot_table,
                        setup.play_thresholds, setup.deadzone_thresholds, setup.constants,
                        300.0, 262.0, 50.0, out)
    expected = reference_step(state, setup, 300.0, 262.0, 50.0)
    assert np.all(np.cumsum(p) >= setup.constants[PLAY_FLOOR] * (1 - 1e-12))
    assert np.isfinite(out[0]) and abs(out[0] - expected["current"]) <= 1e-12
    np.testing.assert_allclose(p, state["p"], rtol=1e-12, atol=1e-12)


def test_the_step_refuses_a_temperature_it_cannot_use(family, single):
    family_setup = controller_setup(family, ControllerGains())
    state = reference_state(family_setup, 260.0, 30.0)
    with pytest.raises(ModelError, match="needs the temperature"):
        reference_step(state, family_setup, 260.0, 260.0)
    single_setup = controller_setup(single, ControllerGains())
    with pytest.raises(ModelError, match="takes no temperature"):
        reference_step(reference_state(single_setup, 260.0), single_setup, 260.0, 260.0, 30.0)
    with pytest.raises(ModelError, match="must be finite"):
        family_setup.initial_state_at(260.0, float("nan"))


def test_with_adaptation_off_the_estimates_are_the_family_at_each_measured_temperature(family):
    """Replay (open loop) with the temperature stepping between, onto and beyond the knots."""
    n = 4000
    time = np.arange(n) * DT
    reference = 300 + 80 * np.sin(2 * np.pi * 1.3 * time)
    measured = reference + 3 * np.sin(2 * np.pi * 7 * time)
    levels = np.array([22.0, 45.0, 60.0, 10.0, 37.0, 29.5, 52.0, 22.0])
    temperature = levels[(np.arange(n) * levels.size) // n]
    run = replay(family, ControllerGains(), time, reference, measured, adapt=False,
                 temperature=temperature)
    np.testing.assert_array_equal(run.columns["temperature_measured"], temperature)
    p_columns = [name for name in run.columns if name.startswith("p_hat")]
    w_columns = [name for name in run.columns if name.startswith("w_hat")]
    for level in levels:
        k = int(np.flatnonzero(temperature == level)[-1])  # the last sample at this level
        model = family.at(level)
        np.testing.assert_allclose([run.columns[name][k] for name in p_columns],
                                   model.play.weights, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose([run.columns[name][k] for name in w_columns],
                                   model.deadzone.weights, rtol=1e-12, atol=1e-12)
        assert run.columns["sigma_hat"][k] == pytest.approx(model.offset, rel=1e-13)


def test_with_adaptation_a_temperature_step_moves_the_estimates_by_the_family_change(family):
    """The corrections learnt before a step survive it: the estimates jump by what the
    family changes (plus one step's adaptation)."""
    n = 3000
    time = np.arange(n) * DT
    reference = 300 + 80 * np.sin(2 * np.pi * 1.3 * time)
    measured = reference + 6 * np.sin(2 * np.pi * 7 * time)
    temperature = np.where(np.arange(n) < 2000, 22.0, 52.0)
    run = replay(family, ControllerGains(), time, reference, measured, temperature=temperature)
    sigma = run.columns["sigma_hat"]
    learnt = sigma[1999] - family.offsets[0]
    assert abs(learnt) > 0.05  # adaptation moved sigma_hat away from the family
    jump = sigma[2000] - sigma[1999]
    one_step = abs(sigma[1999] - sigma[1998])
    assert abs(jump - (family.offsets[2] - family.offsets[0])) <= 3 * one_step + 1e-9


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1),
       levels=st.lists(st.floats(-10.0, 90.0), min_size=2, max_size=8),
       wobble=st.floats(0.0, 5.0))
def test_the_family_controller_stays_bounded_with_random_temperature_signals(
        family, seed, levels, wobble):
    n = 3000
    rng = np.random.default_rng(seed)
    time = np.arange(n) * DT
    steps = np.repeat(levels, -(-n // len(levels)))[:n]
    temperature = steps + wobble * np.sin(2 * np.pi * rng.uniform(0.5, 20.0) * time)
    reference = 300 + 70 * np.sin(2 * np.pi * rng.uniform(0.5, 3.0) * time)
    run = simulate(family, ControllerGains(), Scenario(duration_s=n * DT), seed=seed,
                   reference=reference, temperature=temperature)
    current = run.columns["input"]
    assert np.all(np.isfinite(current)) and np.all(np.abs(current) <= 2.0)
    assert np.all(run.columns["lambda_hat"] >= ControllerGains().lambda_min_per_s)
    assert run.metrics["max_abs_tracking_error"] < 150.0
    setup = controller_setup(family, ControllerGains())
    partial = np.cumsum([run.columns[f"p_hat_{j}"] for j in range(family.play_weights.shape[1])],
                        axis=0)
    assert np.all(partial >= setup.constants[PLAY_FLOOR] * (1 - 1e-12))
    assert np.all(run.columns["w_hat_0"] >= setup.constants[DEADZONE_FLOOR] * (1 - 1e-12))


# ----------------------------------------------------------------------------- simulation
def test_the_controller_reads_the_true_temperature_plus_seeded_noise(family, single):
    scenario = short_sines()
    run = simulate(family, ControllerGains(), scenario, seed=5, temperature_noise_rms_c=0.2)
    again = simulate(family, ControllerGains(), scenario, seed=5, temperature_noise_rms_c=0.2)
    exact = simulate(family, ControllerGains(), scenario, seed=5, temperature_noise_rms_c=0.0)
    error = run.columns["temperature_measured"] - run.columns["temperature"]
    assert 0.19 < np.std(error) < 0.21 and abs(np.mean(error)) < 0.01
    np.testing.assert_array_equal(again.columns["temperature_measured"],
                                  run.columns["temperature_measured"])
    np.testing.assert_array_equal(exact.columns["temperature_measured"],
                                  exact.columns["temperature"])
    # the position noise is the same with or without the temperature's
    np.testing.assert_allclose(run.columns["position"] - run.columns["position_true"],
                               exact.columns["position"] - exact.columns["position_true"],
                               rtol=0, atol=1e-12)
    assert run.settings["temperature_noise_rms_c"] == 0.2
    # a single model reads no temperature: no column for it
    assert "temperature_measured" not in simulate(single, ControllerGains(), scenario).columns
    with pytest.raises(Exception, match="temperature sensor's noise rms must be a finite "
                                        "number >= 0"):
        simulate(family, ControllerGains(), scenario, temperature_noise_rms_c=-0.1)


def test_a_family_plant_outputs_the_family_at_the_true_temperature(family):
    plant = ModelPlant(family, bandwidth_per_s=1e9, noise_rms=0.0, input_limits=(-2.0, 2.0),
                       output_range=(130.0, 450.0))
    kernel = plant.loop_kernel(1.0)  # decay exp(-1e9): the position is the static output
    from msmatool.control.model_plant import family_plant_step

    rng = np.random.default_rng(2)
    current = np.clip(1.8 * np.sin(np.linspace(0, 12, 900)) + 0.1 * rng.normal(size=900),
                      -1.95, 1.95)  # inside the limits, where the plant clamps
    temperature = 37.0 + 25.0 * np.sin(np.linspace(0, 5, 900))
    state = kernel.play_state0.copy()
    scratch = np.zeros(kernel.scratch_size)
    position = plant.initial_position(float(temperature[0]))
    assert position == pytest.approx(family.predict(np.array([family.input_offset]),
                                                    temperature[0])[0], abs=1e-9)
    positions = []
    for i, t in zip(current, temperature):
        position = family_plant_step(state, position, i, t, kernel.constants,
                                     kernel.play_thresholds, kernel.deadzone_thresholds,
                                     kernel.knot_temperatures, kernel.knot_table, scratch)
        positions.append(position)
    np.testing.assert_allclose(positions, family.predict(current, temperature), rtol=1e-12,
                               atol=1e-9)
    with pytest.raises(ModelError, match="runs only in the controller's closed loop"):
        plant.kernel(1.0)
    assert "no assumed drift" in plant.describe()


def test_the_family_controller_on_the_family_plant_tracks(family):
    plant = ModelPlant(family, bandwidth_per_s=250.0, noise_rms=0.3, input_limits=(-2.0, 2.0),
                       output_range=(130.0, 450.0))
    run = simulate(family, ControllerGains(), short_sines(), plant)
    assert run.metrics["rms_tracking_error"] < 1.0
    fixed = simulate(family, ControllerGains(), short_sines(), plant, adapt=False)
    assert fixed.metrics["rms_heating"] < 1.0


def test_replay_refuses_a_temperature_that_does_not_fit(family, single):
    time = np.arange(10) * DT
    with pytest.raises(ModelError, match="needs the measured temperature"):
        replay(family, ControllerGains(), time, time, time)
    with pytest.raises(ModelError, match="takes no temperature"):
        replay(single, ControllerGains(), time, time, time, temperature=22.0)
    bad = np.full(10, 22.0)
    bad[6] = np.nan
    with pytest.raises(Exception, match=r"not finite at sample 6 \(t = 0.003 s\)"):
        replay(family, ControllerGains(), time, time, time, temperature=bad)


def test_tune_with_a_family(family):
    from msmatool.control.gain_search import TuneSettings, tune

    result = tune(family, ControllerGains(), [short_sines()], PlantSettings(),
                  TuneSettings(budget=3))
    assert result.cost <= result.default_cost and np.isfinite(result.cost)


# ----------------------------------------------------------------------------- the CLI
def test_simulate_with_a_family_records_the_measured_temperature(family_run, family_file):
    result, frame = family_run["result"], family_run["frame"]
    header = list(frame.columns)
    assert header[header.index("temperature") + 1] == "temperature_measured"
    assert json.loads(result.stdout)["output"] == str(family_run["path"])
    assert ("Note: the controller's model " + str(family_file) + " is a temperature family of 3 "
            "knots (22, 37, 52 °C): it follows the measured temperature (the true one + 0.2 °C "
            "rms noise)") in result.stderr.splitlines()
    assert frame["temperature"].max() == pytest.approx(52.0, abs=0.1)
    noise = frame["temperature_measured"] - frame["temperature"]
    assert 0.18 < noise.std() < 0.22
    # sigma_hat follows the family as the actuator heats
    hot = frame["time"].between(1.9, 2.0)
    assert frame["sigma_hat"][hot].mean() > frame["sigma_hat"][frame["time"] < 0.1].mean() + 20


def test_replay_of_a_family_run_reproduces_its_currents(family_run, family_file, out):
    path = out / "replayed.csv"
    result = invoke("replay", family_run["path"], "-m", family_file, "--temperature-column",
                    "temperature_measured", "-o", path, "--json")
    assert_ok(result)
    metrics = json.loads(result.stdout)["metrics"]
    assert metrics["max_abs_input_difference"] == 0.0
    assert "is a temperature family of 3 knots (22, 37, 52 °C): it follows the recorded " \
           "temperature" in result.stderr
    replayed = read_output_csv(path)
    np.testing.assert_array_equal(replayed["temperature_measured"],
                                  family_run["frame"]["temperature_measured"])


def test_replay_with_one_temperature_and_in_closed_loop(family_run, family_file, out):
    result = invoke("replay", family_run["path"], "-m", family_file, "--temperature", 30,
                    "--json")
    assert_ok(result)
    assert json.loads(result.stdout)["metrics"]["max_abs_input_difference"] > 0
    result = invoke("replay", family_run["path"], "-m", family_file, "--closed-loop",
                    "--plant", "synthetic", "--temperature-column", "temperature", "--json")
    assert_ok(result)
    simulated = json.loads(result.stdout)["metrics"]["simulated"]
    assert simulated["rms_tracking_error"] < 1.0


def test_replay_refusals(family_run, family_file, knot_files, out, tmp_path):
    run = family_run["path"]
    target = out / "never.csv"
    assert_data_error(
        invoke("replay", run, "-m", family_file, "-o", target),
        f"{family_file}: is a temperature family (3 knots at 22, 37, 52 °C); replaying it "
        "needs the measured temperature: a column of the run, or one temperature for all of "
        "it: give --temperature-column NAME or --temperature T")
    # a temperature the model cannot use, or given twice: predict's refusals (exit 2)
    for option, value in (("--temperature", 22), ("--temperature-column", "temperature_measured")):
        assert_usage_error(
            invoke("replay", run, "-m", knot_files[0], option, value, "-o", target),
            f"{knot_files[0]}: holds a single model, not a temperature family: a temperature "
            "applies to a family only")
    assert_usage_error(
        invoke("replay", run, "-m", family_file, "--temperature", 22, "--temperature-column",
               "temperature_measured", "-o", target),
        "a temperature and a temperature column were both given: give one")
    assert_usage_error(
        invoke("replay", run, "-m", family_file, "--temperature", "nan", "-o", target),
        "the temperature must be a finite number of °C, got nan")
    # a NaN in the temperature column is named by its line
    frame = family_run["frame"].copy()
    frame.loc[7, "temperature_measured"] = np.nan
    holed = tmp_path / "holed.csv"
    frame.to_csv(holed, index=False)
    line = assert_data_error(invoke("replay", holed, "-m", family_file, "--temperature-column",
                                    "temperature_measured", "-o", target))
    assert "temperature_measured" in line and "line 9" in line, line
    # a temperature column in another unit than °C: predict's message
    kelvin = tmp_path / "kelvin.csv"
    family_run["frame"].rename(columns={"temperature_measured": "temperature_measured [K]"}) \
        .to_csv(kelvin, index=False)
    assert_data_error(
        invoke("replay", kelvin, "-m", family_file, "--temperature-column",
               "temperature_measured", "-o", target),
        f"{kelvin}: the temperature column 'temperature_measured' is in K, but the family's "
        "knot temperatures are in °C")
    assert not target.exists()


def test_simulate_on_the_family_itself_and_open_loop_refused(family_file, cli_config, out):
    result = invoke("simulate", "-m", family_file, "--scenario", "sines", "-c", cli_config,
                    "--bandwidth-per-s", 250, "--json")
    assert_ok(result)
    assert "a temperature family of 3 knots (22 .. 52 °C): its own temperature dependence, " \
           "no assumed drift" in result.stderr
    assert json.loads(result.stdout)["metrics"]["rms_tracking_error"] < 1.0
    target = out / "log.csv"
    line = assert_data_error(invoke("simulate", "--open-loop", "-m", family_file,
                                    "--bandwidth-per-s", 250, "-o", target))
    assert line == (f"Error: {family_file}: a plant that is a temperature family runs only "
                    "in the controller's closed loop, not open loop (drive a single model, or "
                    "the synthetic actuator, open loop)")
    assert not target.exists()


def test_tune_with_a_family_file(family_file, out):
    target = out / "gains.toml"
    result = invoke("tune", "-m", family_file, "--plant", "synthetic", "-o", target,
                    "--scenario", "steps", "--budget", 2, "--json")
    assert_ok(result)
    assert "[controller]" in target.read_text()
    assert "is a temperature family of 3 knots" in result.stderr


def test_a_negative_temperature_noise_is_a_configuration_error(family_file, tmp_path, out):
    config = tmp_path / "bad.toml"
    config.write_text("[plant]\ntemperature_noise_rms_c = -1.0\n")
    assert_data_error(invoke("simulate", "-m", family_file, "--plant", "synthetic", "-c",
                             config, "-o", out / "run.csv"),
                      f"{config}: [plant] temperature_noise_rms_c must be a finite number >= 0 "
                      "(degrees C rms), got -1.0")


# ----------------------------------------------------------------------------- dynamics
def test_dynamics_of_a_family_takes_its_model_at_the_step_log_s_temperature(
        family_file, knot_files, tmp_path):
    steps = str(demo_data_path("msma_steps.csv"))
    out = tmp_path / "family_dynamics.json"
    result = invoke("dynamics", steps, "-m", family_file, "--temperature", "37", "-o", out,
                    "--json", "-q")
    assert_ok(result)
    of_family = json.loads(result.stdout)
    # the family at a knot is that knot's model: the same lambda* as from the knot's own file
    result = invoke("dynamics", steps, "-m", knot_files[1], "--json", "-q")
    assert_ok(result)
    assert of_family["lambda"] == pytest.approx(json.loads(result.stdout)["lambda"], rel=1e-12)
    written = read_model(str(out))
    assert written.is_family and written.extra["dynamics"]["lambda"] == of_family["lambda"]


def test_dynamics_of_a_family_needs_a_temperature(family_file, knot_files):
    steps = str(demo_data_path("msma_steps.csv"))
    result = invoke("dynamics", steps, "-m", family_file)
    line = assert_data_error(result)
    assert "dynamics needs the temperature of every sample" in line and "--temperature" in line
    result = invoke("dynamics", steps, "-m", knot_files[0], "--temperature", "22")
    assert_usage_error(result, "holds a single model, not a temperature family")


# ----------------------------------------------------------------------------- replay's plant
def _same_run(recorded, rerun, columns=("temperature", "input", "position", "position_true")):
    recorded, rerun = (read_output_csv(path) for path in (recorded, rerun))
    for column in columns:
        np.testing.assert_array_equal(rerun[column], recorded[column], err_msg=column)


def test_a_closed_loop_re_run_heats_the_plant_as_the_record_did(workdir, knot_files,
                                                                cli_config, out):
    """A single model's heated run: the re-run's plant follows the record's temperature (it
    stayed at the room temperature, 0.5 A and 1.6 um away from the record)."""
    recorded = workdir / "single_run.csv"
    assert_ok(invoke("simulate", "-m", knot_files[0], "--plant", "synthetic", "--scenario",
                     "sines", "-c", cli_config, "-o", recorded, "-q"))
    assert read_output_csv(recorded)["temperature"].max() > 50
    rerun = out / "rerun.csv"
    assert_ok(invoke("replay", recorded, "-m", knot_files[0], "--closed-loop", "-c",
                     cli_config, "-o", rerun, "-q"))
    _same_run(recorded, rerun)


def test_a_family_s_closed_loop_re_run_takes_the_record_s_temperature(family_run, family_file,
                                                                     cli_config, out):
    """No temperature option: the run's true temperature drives the re-run's plant, and the
    controller reads it with the sensor's noise, as in the record (the measured column, given
    as the plant's, added the noise twice)."""
    rerun = out / "rerun.csv"
    assert_ok(invoke("replay", family_run["path"], "-m", family_file, "--closed-loop", "-c",
                     cli_config, "-o", rerun, "-q"))
    _same_run(family_run["path"], rerun, ("temperature", "temperature_measured", "input",
                                          "position"))
