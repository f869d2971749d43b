"""Tracking metrics (msmatool.control.tracking): e_T = x − x_D, its rms and maximum, the
steady-state band, the rms per temperature phase, the saturation, and what the report detects
in a recorded run (step reference, settled samples, heating cycle)."""

import numpy as np
import pytest

from msmatool.control import simulation
from msmatool.control.controller import ControllerGains
from msmatool.control.scenarios import Scenario
from msmatool.control.tracking import (
    TemperaturePhases, current_at_limits, is_step_reference, phase_rms,
    samples_beyond_limits, saturation_fraction, settled_mask, steady_state_band,
    temperature_phases, tracking_error, tracking_metrics, tracking_summary,
)
from msmatool.errors import ConfigError, DataError
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition

DT = 5e-4


def moved_implementation(time, desired, position, scenario, saturation, steady_state=True):
    """tracking_metrics as it was in msmatool.control.simulation before it moved here: the
    results must stay identical to the bit, keys in the same order."""
    error = np.asarray(position) - np.asarray(desired)
    metrics = {
        "rms_tracking_error": float(np.sqrt(np.mean(error**2))),
        "max_abs_tracking_error": float(np.max(np.abs(error))),
        "saturation_fraction": float(saturation),
    }
    if steady_state and scenario is not None and scenario.kind == "steps":
        mask = scenario.steady_state_mask(time)
        metrics["steady_state_band"] = float(np.max(np.abs(error[mask]))) if mask.any() else None
    if scenario is not None and scenario.has_temperature_phases:
        for phase, mask in scenario.phase_masks(time).items():
            metrics[f"rms_{phase}"] = (float(np.sqrt(np.mean(error[mask] ** 2)))
                                       if mask.any() else None)
    return metrics


def run(scenario, seed=0):
    """A synthetic run of the scenario: x_D is the reference, x lags it with noise (µm)."""
    time = np.arange(int(round(scenario.duration_s / DT))) * DT
    desired = scenario.reference(time)
    rng = np.random.default_rng(seed)
    position = np.concatenate([[desired[0]], desired[:-1]]) + 0.3 * rng.standard_normal(time.size)
    return time, desired, position


STEPS = Scenario(kind="steps", duration_s=12.0, levels_um=(250.0, 330.0, 200.0), hold_s=4.0,
                 settle_s=1.0)
SINES = Scenario(kind="sines", duration_s=30.0, room_temperature_c=22.0,
                 peak_temperature_c=40.0, heating_start_s=8.0, heating_end_s=16.0,
                 cooling_end_s=24.0)
ROOM_SINES = Scenario(kind="sines", duration_s=5.0)


def test_tracking_error_is_position_minus_desired():
    np.testing.assert_array_equal(tracking_error([1.0, 2.0], [1.5, 1.0]), [0.5, -1.0])


@pytest.mark.parametrize("scenario", [STEPS, SINES, ROOM_SINES, None])
@pytest.mark.parametrize("steady_state", [True, False])
def test_tracking_metrics_are_those_of_before_the_move(scenario, steady_state):
    time, desired, position = run(scenario or STEPS)
    metrics = tracking_metrics(time, desired, position, scenario, 0.125, steady_state)
    expected = moved_implementation(time, desired, position, scenario, 0.125, steady_state)
    assert list(metrics.items()) == list(expected.items())


def test_tracking_metrics_by_hand():
    time, desired, position = run(SINES)
    error = position - desired
    metrics = tracking_metrics(time, desired, position, SINES, 0.0)
    assert list(metrics) == ["rms_tracking_error", "max_abs_tracking_error",
                             "saturation_fraction", "rms_room", "rms_heating", "rms_cooling"]
    assert metrics["rms_tracking_error"] == pytest.approx(np.sqrt(np.mean(error**2)))
    assert metrics["max_abs_tracking_error"] == np.max(np.abs(error))
    heating = (time >= 8.0) & (time < 16.0)
    assert metrics["rms_heating"] == pytest.approx(np.sqrt(np.mean(error[heating] ** 2)))

    time, desired, position = run(STEPS)
    error = position - desired
    metrics = tracking_metrics(time, desired, position, STEPS, 0.0)
    settled = np.mod(time, 4.0) >= 1.0
    assert metrics["steady_state_band"] == np.max(np.abs(error[settled]))
    # the band only where the scenario's reference is the run's
    assert "steady_state_band" not in tracking_metrics(time, desired, position, STEPS, 0.0,
                                                       steady_state=False)


def test_simulation_uses_this_module():
    assert simulation.tracking_metrics is tracking_metrics


def test_summary_band_and_phases_without_samples():
    summary = tracking_summary(np.array([3.0, -4.0]), 0.5)
    assert list(summary.items()) == [("rms_tracking_error", float(np.sqrt(12.5))),
                                     ("max_abs_tracking_error", 4.0),
                                     ("saturation_fraction", 0.5)]
    error = np.array([1.0, -2.0, 3.0])
    assert steady_state_band(error, [False, True, False]) == 2.0
    assert steady_state_band(error, [False, False, False]) is None
    masks = {"room": np.array([True, True, False]), "heating": np.array([False] * 3)}
    assert phase_rms(error, masks) == {"rms_room": float(np.sqrt(2.5)), "rms_heating": None}


def small_model():
    return MPIM(PrandtlIshlinskii([0.0, 0.5, 1.0], [40.0, 10.0, -5.0], [0.0, 0.0, 0.0]),
                Superposition([-30.0, 0.0, 25.0], [0.4, 1.0, -0.3]), offset=250.0,
                input_offset=0.0)


def test_replay_metrics_are_the_summary_of_the_measured_error():
    time = np.arange(4000) * DT
    reference = 250.0 + 20.0 * np.sin(2 * np.pi * time)
    measured = reference + 0.5 * np.cos(5 * time)
    replayed = simulation.replay(small_model(), ControllerGains(), time, reference, measured)
    desired = replayed.columns["desired"]
    expected = {
        "rms_tracking_error": float(np.sqrt(np.mean((measured - desired) ** 2))),
        "max_abs_tracking_error": float(np.max(np.abs(measured - desired))),
    }
    assert list(replayed.metrics) == ["rms_tracking_error", "max_abs_tracking_error",
                                      "saturation_fraction"]
    assert {k: replayed.metrics[k] for k in expected} == expected
    assert 0.0 <= replayed.metrics["saturation_fraction"] <= 1.0


def test_one_step_limit_for_both_references(monkeypatch):
    monkeypatch.setattr(simulation, "MAX_STEPS", 100)
    with pytest.raises(DataError, match=r"2000 steps of 0.0005 s is more than the 1e\+02"):
        simulation.simulate(small_model(), ControllerGains(),
                            Scenario(kind="sines", duration_s=1.0))
    with pytest.raises(DataError, match="101 steps of 0.0005 s is more than"):
        simulation.simulate(small_model(), ControllerGains(), ROOM_SINES,
                            reference=np.full(101, 250.0))
    simulation.check_steps(100, DT)


def test_saturation_at_and_beyond_the_limits():
    current = np.array([-2.0, -2.0 + 1e-10, -1.0, 0.0, 2.0 - 1e-12, 2.0, 2.5, -3.0])
    np.testing.assert_array_equal(current_at_limits(current, (-2.0, 2.0)),
                                  [True, True, False, False, True, True, True, True])
    assert saturation_fraction(current, (-2.0, 2.0)) == 6 / 8
    assert samples_beyond_limits(current, (-2.0, 2.0)) == 2
    with pytest.raises(ConfigError, match="low < high"):
        saturation_fraction(current, (2.0, -2.0))


def test_step_reference_and_settled_samples():
    time = np.arange(0, 30, 0.01)
    reference = np.where(time < 12, 1.0, 3.0)
    assert is_step_reference(reference) and not is_step_reference(np.sin(time))
    assert not is_step_reference(np.array([1.0]))
    settled = settled_mask(time, reference, 1.0)
    assert not settled[(time >= 12) & (time < 12.99)].any()
    assert settled[(time >= 1.0) & (time < 12)].all() and settled[time >= 13.0].all()
    assert not settled[time < 0.99].any()


def test_temperature_phases():
    time = np.arange(0, 30, 0.01)
    cycle = np.interp(time, [0, 10, 18, 25, 30], [22, 22, 40, 22, 22])
    phases = temperature_phases(time, cycle)
    assert (phases.heating_start_s, phases.heating_end_s, phases.cooling_end_s) == \
        pytest.approx((10, 18, 25), abs=1e-9)
    assert phases.cooling_end_reached and (phases.room_c, phases.peak_c) == (22.0, 40.0)
    assert [name for _, name in phases.instants()] == ["heating start", "heating end",
                                                       "cooling end"]
    noisy = temperature_phases(time, cycle + 0.02 * np.random.default_rng(4).standard_normal(
        time.size))
    assert noisy.heating_start_s == pytest.approx(10, abs=0.1)
    assert noisy.cooling_end_s == pytest.approx(25, abs=0.1)
    assert temperature_phases(time, np.full(time.size, 22.0)) is None
    assert temperature_phases(time[:2], cycle[:2]) is None

    # still warm at the end: the cooling phase ends with the record, its last sample included
    warm = np.interp(time, [0, 10, 18, 30], [22, 22, 40, 30])
    phases = temperature_phases(time, warm)
    assert not phases.cooling_end_reached and phases.cooling_end_s == time[-1]
    assert phases.instants()[-1][1] == "end of record"
    masks = phases.scenario(time).phase_masks(time)
    assert masks["cooling"][-1] and masks["room"].sum() + masks["heating"].sum() \
        + masks["cooling"].sum() == time.size


def test_a_record_one_step_short_of_the_cooling_end_is_back_at_room_temperature():
    # the demo's heating cycle recorded one step in ten: its last sample is 22.0025 °C, one
    # step of the ramp above 22 °C; the next sample would be back (issue 28, item 12)
    time = np.arange(40000) * 0.005
    cycle = np.interp(time, [0, 80, 140, 200], [22, 22, 52, 22])
    assert cycle[-1] == pytest.approx(22.0025, abs=1e-12)
    phases = temperature_phases(time, cycle)
    assert phases.cooling_end_reached
    assert phases.cooling_end_s == pytest.approx(200.0, abs=1e-9)
    assert phases.instants()[-1] == (phases.cooling_end_s, "cooling end")
    # every sample after the heating end is still in the cooling phase, as without it
    masks = phases.scenario(time).phase_masks(time)
    assert masks["cooling"][-1] and not masks["room"][time > 140].any()
    # two steps short is not back
    assert not temperature_phases(time[:-1], cycle[:-1]).cooling_end_reached


def test_phases_are_plain_data():
    phases = TemperaturePhases(22.0, 40.0, 10.0, 18.0, 25.0, True)
    scenario = phases.scenario(np.arange(0, 30, 0.5))
    assert (scenario.heating_start_s, scenario.heating_end_s, scenario.cooling_end_s) == \
        (10.0, 18.0, 25.0)
    assert scenario.has_temperature_phases
