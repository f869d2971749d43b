"""Open-loop drives of the plants (msmatool/control/open_loop_drive.py)."""

import re

import numpy as np
import pytest

from msmatool.control.open_loop_drive import decaying_sine, drive
from msmatool.control.model_plant import ModelPlant, TemperatureDrift
from msmatool.control.synthetic_plant import PlantSettings, SimulatedActuator
from msmatool.errors import ConfigError
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition


def test_the_synthetic_actuator_driven_open_loop_is_its_vectorized_open_loop():
    plant = SimulatedActuator(PlantSettings())
    time = np.arange(6000) / 500.0
    current = decaying_sine(time, plant.input_limits)
    assert current[0] == pytest.approx(0.0)
    for temperature in (22.0, 40.0 + 10.0 * np.sin(time)):
        run = drive(plant, time, current, temperature, seed=3)
        reference = plant.open_loop(time, current, temperature, seed=3)
        np.testing.assert_allclose(run.position, reference.position, rtol=0, atol=1e-9)
        np.testing.assert_allclose(run.measured, reference.measured, rtol=0, atol=1e-9)


def test_a_model_plant_follows_its_model_through_first_order_dynamics_and_its_drift():
    model = MPIM(PrandtlIshlinskii([0.0, 0.4, 0.9], [2.0, 0.8, 0.5]),
                 Superposition([-1.0, 0.0, 1.5], [0.1, 1.0, 0.2]), 10.0, 1.5)
    plant = ModelPlant(model, bandwidth_per_s=1e6, noise_rms=0.0, input_limits=(0.0, 3.0),
                       output_range=(5.0, 15.0),
                       drift=TemperatureDrift(0.01, -0.005, room_temperature_c=22.0))
    time = np.arange(3000) / 200.0
    current = decaying_sine(time, plant.input_limits, frequency_hz=0.7)
    assert current.min() >= 0.0 and current.max() <= 3.0
    room = drive(plant, time, current, 22.0)
    # lambda* dt = 5000: the position is the static model one sample later
    np.testing.assert_allclose(room.position[1:], model.predict(current)[:-1], atol=1e-9)
    hot = drive(plant, time, current, 42.0)
    static = model.predict(current)[:-1]
    expected = 10.0 + (1 - 0.005 * 20) * (static - 10.0) + 0.01 * 10.0 * 20
    np.testing.assert_allclose(hot.position[1:], expected, atol=1e-9)
    assert room.column_units({"input": "V", "output": "um"}) == {
        "time": "s", "current": "V", "displacement": "um", "temperature": "C"}
    assert list(room.columns()) == ["time", "current", "displacement", "temperature"]


def test_bad_drives_are_refused():
    plant = SimulatedActuator(PlantSettings())
    time = np.arange(10) / 100.0
    with pytest.raises(ConfigError, match="uniformly sampled"):
        drive(plant, time ** 2, np.zeros(10), 22.0)
    with pytest.raises(ConfigError, match="same length"):
        drive(plant, time, np.zeros(9), 22.0)
    with pytest.raises(ConfigError, match="temperature must be finite"):
        drive(plant, time, np.zeros(10), np.nan)
    with pytest.raises(ConfigError, match="LO < HI"):
        decaying_sine(time, (1.0, 1.0))


def test_the_open_loop_workflow_writes_a_log_identify_reads(tmp_path):
    from msmatool.workflows.control import ControlOptions, PlantSpec, control_settings
    from msmatool.workflows.identify import identify_request, run_identify
    from msmatool.workflows.openloop import OpenLoopRequest, run_open_loop

    settings = control_settings(None, ControlOptions(plant=PlantSpec("synthetic"),
                                                     duration_s=6.0))
    log = tmp_path / "hot.csv"
    outcome = run_open_loop(OpenLoopRequest(settings, temperature_c=41.0,
                                            output_path=str(log)))
    header = log.read_text().splitlines()[0]
    assert header == "time [s],current [A],displacement [um],temperature [C]"
    assert outcome.to_dict()["temperature_range_c"] == [41.0, 41.0]
    assert outcome.to_dict()["samples"] == int(round(6.0 / settings.gains.dt_s)) + 1
    identified = run_identify(identify_request(str(log)))
    assert identified.document.fit["nrmse_percent"] < 2.0
    # the user's own model as the plant, in its units
    model = tmp_path / "model.json"
    from dataclasses import replace

    run_identify(replace(identify_request(str(log)), output_path=str(model)))
    theirs = control_settings(None, ControlOptions(plant=PlantSpec(str(model),
                                                                   bandwidth_per_s=300.0),
                                                   duration_s=2.0))
    outcome = run_open_loop(OpenLoopRequest(theirs, temperature_c=22.0))
    assert outcome.units == {"input": "A", "output": "um"}
    assert "plant" in outcome.summary() and outcome.output_path is None
    from msmatool.errors import UsageError

    with pytest.raises(UsageError, match="name the plant"):
        run_open_loop(OpenLoopRequest(control_settings(None, ControlOptions())))


def test_simulate_open_loop_from_the_command_line(tmp_path):
    from typer.testing import CliRunner

    from msmatool.cli import app

    runner = CliRunner()
    log = tmp_path / "hot.csv"
    result = runner.invoke(app, ["simulate", "--open-loop", "--plant", "synthetic",
                                 "--temperature", "45", "--duration", "3", "--dt", "0.002",
                                 "-o", str(log), "--json"])
    assert result.exit_code == 0, result.output
    assert '"samples": 1501' in result.stdout and "open loop on plant synthetic" in result.stderr
    assert runner.invoke(app, ["identify", str(log), "-q"]).exit_code == 0
    # a file's input column as the excitation, on stdout
    excitation = tmp_path / "drive.csv"
    excitation.write_text("t,i\n" + "".join(f"{k * 0.01:g},{np.sin(k / 20):.6f}\n"
                                            for k in range(300)))
    result = runner.invoke(app, ["simulate", "--open-loop", "--plant", "synthetic",
                                 "--excitation", str(excitation), "--input-column", "i",
                                 "--time-column", "t", "-o", "-", "-q"])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0] == "time [s],current [A],displacement [um],temperature [C]"
    assert len(lines) == 301 and result.stderr == ""
    for arguments, flag, text in [
        (["--open-loop", "--plant", "synthetic", "--no-adapt"], "--no-adapt", "no controller"),
        (["--open-loop", "--plant", "synthetic", "--gain", "k_per_s=3"], "--gain",
         "no controller"),
        (["--plant", "synthetic", "--excitation", str(excitation)], "--excitation",
         "is for --open-loop"),
        (["--plant", "synthetic"], "--model", "the controller's model is required"),
        (["--open-loop"], "--plant", "name the plant"),
        (["--open-loop", "-m", str(log), "--plant", "synthetic"], "--plant",
         "give -m or --plant, not both"),
        (["--open-loop", "--plant", "synthetic", "--input-column", "i"], "--input-column",
         "is for an --excitation file"),
        (["--open-loop", "--plant", "synthetic", "--temperature", "-300"], "--temperature",
         "must be a finite temperature >= -273.15 °C"),
        (["--open-loop", "--plant", "synthetic", "--temperature", "500"], "--temperature",
         "the drift model means nothing there"),
        (["--open-loop", "--plant", "synthetic", "--dt", "100", "--duration", "1"], "--dt",
         "has fewer than 2 samples"),
    ]:
        result = runner.invoke(app, ["simulate", *arguments, "-o", str(tmp_path / "x.csv")])
        assert result.exit_code == 2, (arguments, result.output)
        assert flag in result.stderr and text in re.sub(r"[\s│]+", " ", result.stderr)
    assert not (tmp_path / "x.csv").exists()
