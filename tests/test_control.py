"""The adaptive controller, the closed-loop simulation and the targets of issue 3."""

from importlib import resources

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from msmatool.control.controller import ControllerGains, _controller_step
from msmatool.control.controller_arrays import controller_setup
from msmatool.control.controller_layout import DEADZONE_FLOOR, PLAY_FLOOR, SIGMA
from msmatool.control.controller_twin import reference_step
from msmatool.control.synthetic_plant import (
    PlantSettings, SimulatedActuator, plant_constants, plant_step,
)
from msmatool.control.scenarios import Scenario
from msmatool.control.simulation import DivergenceError, replay, simulate
from msmatool.workflows.demo import demo_data_path
from msmatool.errors import ConfigError
from msmatool.formats.config import load_config, scenario_settings
from msmatool.formats.logs import extract_signals, read_table
from msmatool.hysteresis.identification import identify
from msmatool.hysteresis.operators import superposition


@pytest.fixture(scope="module")
def demo_model():
    """The model `identify` gives from the shipped demo log: identify -> simulate is the loop."""
    log = extract_signals(read_table(str(demo_data_path("msma_openloop.csv"))),
                          {"input": "current", "output": "displacement"})
    return identify(log.time, log.values["input"], log.values["output"]).model


@pytest.fixture(scope="module")
def demo_lambda(demo_model):
    """lambda* that `dynamics` finds on the shipped step-response log (the loop identify ->
    dynamics -> simulate)."""
    from msmatool.control.step_response import estimate_bandwidth

    log = extract_signals(read_table(str(demo_data_path("msma_steps.csv"))),
                          {"input": "current", "output": "displacement"})
    return estimate_bandwidth(demo_model, log.time, log.values["input"],
                              log.values["output"]).lambda_per_s


# the presets with the paper's MSMA values (configs/msma.toml): these tests run on the demo's
# synthetic actuator
MSMA = str(resources.files("msmatool.configs").joinpath("msma.toml"))


def steps():
    return scenario_settings(load_config(MSMA, "steps"))


def sines():
    return scenario_settings(load_config(MSMA, "sines"))


@pytest.mark.parametrize("adapt", [True, False])
def test_compiled_step_matches_the_python_reference(demo_model, adapt):
    setup = controller_setup(demo_model, ControllerGains(), adapt=adapt)
    scalars, p, w, h = setup.initial_state(260.0)
    state = {"scalars": scalars.copy(), "p": p.copy(), "w": w.copy(), "h": h.copy()}
    out = np.zeros(6)
    rng = np.random.default_rng(1)
    worst = 0.0
    for k in range(3000):
        reference = 290 + 90 * np.sin(k / 200) + 20 * np.sin(k / 13)
        measured = reference + 15 * np.sin(k / 31) + rng.normal()
        _controller_step(scalars, p, w, h, setup.play_thresholds, setup.deadzone_thresholds,
                         setup.constants, reference, measured, out)
        expected = reference_step(state, setup, reference, measured)
        for index, key in enumerate(("current", "u", "u_1", "e_F", "u_L", "u_U")):
            worst = max(worst, abs(out[index] - expected[key]) / max(1.0, abs(expected[key])))
        worst = max(worst, np.max(np.abs(scalars - state["scalars"]) / np.maximum(1, np.abs(scalars))),
                    np.max(np.abs(p - state["p"])), np.max(np.abs(w - state["w"])))
    assert worst <= 1e-9


def test_compensator_is_exact_for_the_estimates(demo_model):
    """After every step, the estimated model driven by the commanded current gives back u_1."""
    frozen = controller_setup(demo_model, ControllerGains(), adapt=False)
    scalars, p, w, h = frozen.initial_state(260.0)
    out = np.zeros(6)
    for k in range(2000):
        _controller_step(scalars, p, w, h, frozen.play_thresholds, frozen.deadzone_thresholds,
                         frozen.constants, 300 + 80 * np.sin(k / 40), 300 + 70 * np.sin(k / 33),
                         out)
        achieved = superposition(np.array([p @ h]), frozen.deadzone_thresholds, w)[0]
        assert abs(achieved + scalars[SIGMA] - out[2]) <= 1e-9 * 300


def test_plant_step_matches_the_open_loop_plant():
    plant = SimulatedActuator(PlantSettings(noise_rms_um=0.0))
    time = np.arange(4000) * 5e-4
    current = 2.2 * np.sin(2 * np.pi * time)
    temperature = 22 + 10 * np.sin(time)
    record = plant.open_loop(time, current, temperature_c=temperature)
    constants = plant_constants(plant, 5e-4)
    state = np.zeros(plant.thresholds.size)
    position = record.position[0]
    for k in range(time.size - 1):
        position = plant_step(state, position, current[k], temperature[k], constants,
                              plant.thresholds, plant.play_weights)
        assert position == pytest.approx(record.position[k + 1], abs=1e-9)


@pytest.mark.parametrize("with_dynamics", [True, False])
def test_scenario_1_holds_the_papers_band(demo_model, demo_lambda, with_dynamics):
    run = simulate(demo_model, ControllerGains(), steps(), PlantSettings(noise_rms_um=0.3),
                   lambda_initial_per_s=demo_lambda if with_dynamics else None)
    assert run.metrics["steady_state_band"] <= 2.0  # the paper's ±2 um
    assert run.metrics["saturation_fraction"] == 0.0


@pytest.mark.parametrize("with_dynamics", [True, False])
def test_scenario_2_adaptation_rejects_heating(demo_model, demo_lambda, with_dynamics):
    lam = demo_lambda if with_dynamics else None  # lambda_hat(0) identified, or the config's
    adaptive = simulate(demo_model, ControllerGains(), sines(), record_every=20,
                        lambda_initial_per_s=lam)
    frozen = simulate(demo_model, ControllerGains(), sines(), adapt=False, record_every=20,
                      lambda_initial_per_s=lam)
    a, f = adaptive.metrics, frozen.metrics
    assert a["rms_heating"] <= 1.5 * a["rms_room"]
    assert a["rms_heating"] <= 0.5 * f["rms_heating"]


def test_estimates_stay_bounded_and_the_compensator_invertible(demo_model):
    gains = ControllerGains()
    run = simulate(demo_model, gains, sines(), record_every=10)
    c = run.columns
    order_p = demo_model.play.order
    order_w = demo_model.deadzone.order
    p = np.column_stack([c[f"p_hat_{j}"] for j in range(order_p + 1)])
    w = np.column_stack([c[f"w_hat_{l}"] for l in range(-order_w, order_w + 1)])
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(w))
    floor_p = controller_setup(demo_model, gains).constants[PLAY_FLOOR]
    floor_w = controller_setup(demo_model, gains).constants[DEADZONE_FLOOR]
    assert floor_p <= demo_model.play.partial_sums.min()
    assert np.all(np.cumsum(p, axis=1) >= floor_p * (1 - 1e-12))
    assert np.all(np.cumsum(w[:, order_w:], axis=1) >= floor_w * (1 - 1e-12))
    assert np.all(np.cumsum(w[:, order_w::-1], axis=1) >= floor_w * (1 - 1e-12))
    assert np.all(c["lambda_hat"] >= gains.lambda_min_per_s)
    assert np.all(c["b_L"] >= 0) and np.all(c["b_U"] >= 0)
    # bounded: nothing wanders far from the identified model
    assert np.max(np.abs(c["sigma_hat"] - demo_model.offset)) < 100
    assert np.max(np.abs(p - demo_model.play.weights)) < 10 * np.max(np.abs(demo_model.play.weights))
    assert np.all(np.abs(c["input"]) <= 2.0)


def test_no_adapt_freezes_every_estimate(demo_model):
    run = simulate(demo_model, ControllerGains(), Scenario(duration_s=2.0), adapt=False)
    for name, values in run.columns.items():
        if name.startswith(("p_hat", "w_hat")) or name in ("sigma_hat", "lambda_hat", "b_L", "b_U"):
            assert np.all(values == values[0]), name


def test_replay_reproduces_the_simulated_currents(demo_model):
    gains = ControllerGains()
    run = simulate(demo_model, gains, Scenario(duration_s=3.0))
    again = replay(demo_model, gains, run.time, run.columns["reference"], run.columns["position"])
    assert np.max(np.abs(again.columns["input"] - run.columns["input"])) <= 1e-9


def test_divergence_is_reported_with_time_and_state(demo_model):
    gains = ControllerGains(beta_per_s=1e300, weights_rate=1e300)
    with pytest.raises(DivergenceError, match=r"the loop diverged at t = .* \(sigma_hat = "):
        simulate(demo_model, gains, Scenario(duration_s=1.0))


@pytest.mark.parametrize("kwargs, message", [
    (dict(alpha_per_s=0.0), "alpha_per_s must be > 0"),
    (dict(lambda_min_per_s=-1.0), "lambda_min_per_s must be > 0"),
    (dict(dt_s=0.0), "dt_s must be > 0"),
    (dict(dt_s=1e-2), "not small against 1/alpha"),
    (dict(input_min=2.0), "must be below input_max"),
    (dict(epsilon=1.5), "epsilon must be in \\(0, 1\\)"),
    (dict(gamma=-1.0), "gamma must be >= 0"),
])
def test_gains_are_validated(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        ControllerGains(**kwargs)


def test_scenarios_are_validated():
    with pytest.raises(ConfigError, match="unknown scenario 'ramps'"):
        Scenario(kind="ramps")
    with pytest.raises(ConfigError, match="unknown scenario 'ramps'"):
        load_config(None, "ramps")
    with pytest.raises(ConfigError, match="heating_start_s <= heating_end_s"):
        Scenario(heating_start_s=100.0, heating_end_s=50.0)


def test_scenario_profiles():
    scenario = sines()
    t = np.array([0.0, 79.0, 110.0, 140.0, 170.0, 199.0])
    temperature = scenario.temperature(t)
    assert temperature[0] == temperature[1] == scenario.room_temperature_c
    assert temperature[3] == pytest.approx(scenario.peak_temperature_c)
    assert temperature[2] > temperature[1] and temperature[4] < temperature[3]
    masks = scenario.phase_masks(t)
    assert masks["room"].tolist() == [True, True, False, False, False, False]
    assert masks["heating"].tolist() == [False, False, True, False, False, False]
    assert masks["cooling"].tolist() == [False, False, False, True, True, True]
    s = steps()
    np.testing.assert_array_equal(s.reference(np.array([0.0, 4.9, 5.0, 29.9])),
                                  [250.0, 250.0, 330.0, 230.0])
    np.testing.assert_array_equal(s.steady_state_mask(np.array([0.5, 1.5, 5.5, 6.5, 29.0])),
                                  [False, True, False, True, True])


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.5, 3.0), st.floats(10.0, 100.0))
def test_controller_stays_bounded_on_random_references(demo_model, seed, frequency, amplitude):
    rng = np.random.default_rng(seed)
    time = np.arange(4000) * 5e-4
    reference = 300 + amplitude * np.sin(2 * np.pi * frequency * time + rng.uniform(0, 6))
    run = simulate(demo_model, ControllerGains(), Scenario(duration_s=2.0), seed=seed,
                   reference=reference)
    assert np.all(np.isfinite(run.columns["input"]))
    assert np.all(np.abs(run.columns["input"]) <= 2.0)
    assert np.all(run.columns["lambda_hat"] >= ControllerGains().lambda_min_per_s)


def test_projection_agrees_with_the_reference_on_the_floor(demo_model):
    """Gains that pin many estimates to their floors: from the same state, both steps do the
    same (each step compared from the compiled step's state)."""
    gains = ControllerGains(weights_rate=5000.0, epsilon=0.5, beta_per_s=5.0)
    setup = controller_setup(demo_model, gains)
    scalars, p, w, h = setup.initial_state(260.0)
    out = np.zeros(6)
    floors = 0
    order = w.size // 2
    for k in range(4000):
        reference = 300 + 90 * np.sin(k / 150)
        measured = reference + 25 * np.sin(k / 17)
        state = {"scalars": scalars.copy(), "p": p.copy(), "w": w.copy(), "h": h.copy()}
        _controller_step(scalars, p, w, h, setup.play_thresholds, setup.deadzone_thresholds,
                         setup.constants, reference, measured, out)
        expected = reference_step(state, setup, reference, measured)
        assert out[0] == pytest.approx(expected["current"], abs=1e-9)
        np.testing.assert_allclose(p, state["p"], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(w, state["w"], rtol=1e-12, atol=1e-9)
        floors += int(np.any(np.isclose(np.cumsum(p), setup.constants[PLAY_FLOOR]))
                      or np.any(np.isclose(np.cumsum(w[order::-1]), setup.constants[DEADZONE_FLOOR])))
        # the projection keeps every partial sum and slope on or above its floor
        assert np.all(np.cumsum(p) >= setup.constants[PLAY_FLOOR] * (1 - 1e-12))
        assert np.all(np.cumsum(w[order:]) >= setup.constants[DEADZONE_FLOOR] * (1 - 1e-12))
        assert np.all(np.cumsum(w[order::-1]) >= setup.constants[DEADZONE_FLOOR] * (1 - 1e-12))
    assert floors > 100  # the floor was really reached
