"""The shipped demo logs are what data/make_demo_data.py makes, and they are a real fit."""

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from msmatool.control.synthetic_plant import PlantSettings, SimulatedActuator
from msmatool.workflows.demo import DEMO_FILES, demo_data_path

SCRIPT = Path(__file__).resolve().parents[1] / "data" / "make_demo_data.py"


@pytest.mark.skipif(not SCRIPT.is_file(), reason="data/make_demo_data.py not in this checkout")
def test_script_regenerates_the_shipped_logs(tmp_path):
    spec = importlib.util.spec_from_file_location("make_demo_data", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.generate(tmp_path)
    for name in DEMO_FILES:
        shipped = pd.read_csv(demo_data_path(name))
        fresh = pd.read_csv(tmp_path / name)
        assert list(shipped.columns) == list(fresh.columns)
        np.testing.assert_allclose(fresh.to_numpy(), shipped.to_numpy(), rtol=1e-9, atol=1e-9)


def test_demo_logs_look_like_an_msma_actuator():
    log = pd.read_csv(demo_data_path("msma_openloop.csv"))
    assert list(log.columns) == ["time [s]", "current [A]", "displacement [um]"]
    assert log["current [A]"].abs().max() <= 2.0
    assert 200 < np.ptp(log["displacement [um]"]) < 500


def test_plant_is_smooth_monotone_and_seeded():
    plant = SimulatedActuator(PlantSettings(noise_rms_um=0.0))
    time = np.arange(4000) * 1e-3
    current = np.linspace(-2, 2, 4000)
    record = plant.open_loop(time, current)
    steps = np.diff(record.position)
    assert np.all(steps >= 0)  # increasing current, increasing displacement
    # smooth: no staircase, the largest step is a small multiple of the mean one
    assert steps.max() < 5 * steps.mean()
    noisy = SimulatedActuator(PlantSettings(noise_rms_um=0.3))
    a = noisy.open_loop(time, current, seed=7).measured
    b = noisy.open_loop(time, current, seed=7).measured
    np.testing.assert_array_equal(a, b)
    assert np.std(a - record.position) == pytest.approx(0.3, rel=0.1)


def test_heating_raises_the_offset():
    plant = SimulatedActuator(PlantSettings(noise_rms_um=0.0))
    time = np.arange(100) * 1e-3
    cold = plant.open_loop(time, np.zeros(100), temperature_c=22.0).position
    hot = plant.open_loop(time, np.zeros(100), temperature_c=60.0).position
    assert np.all(hot > cold)


PIEZO_FILES = ("Model_Vi_Do.dat", "Test_Vi_Do_Di.dat", "LICENSE", "README.md")


def shipped_piezo(name: str) -> Path:
    from importlib import resources

    return Path(str(resources.files("msmatool.demo_data").joinpath("piezo-aye-ang", name)))


def test_the_piezo_logs_ship_with_their_licence_and_provenance():
    # the README's walk-through runs on data/piezo-aye-ang (issue 28, item 14)
    for name in PIEZO_FILES:
        assert shipped_piezo(name).is_file(), name
    licence = shipped_piezo("LICENSE").read_text()
    assert licence.startswith("MIT License") and "Copyright (c) 2019 Yan Naing Aye" in licence
    readme = shipped_piezo("README.md").read_text()
    assert "yan9a/DiscreteBacklashOperator" in readme and "MIT" in readme
    rows = np.loadtxt(shipped_piezo("Model_Vi_Do.dat"))
    assert rows.shape == (8027, 7)
    assert np.loadtxt(shipped_piezo("Test_Vi_Do_Di.dat")).shape == (14155, 11)
    root = Path(__file__).resolve().parents[1]
    walk_through = (root / "README.md").read_text()
    assert "P=data/piezo-aye-ang;" in walk_through and "../shared" not in walk_through
    assert (root / "data" / "piezo-aye-ang" / "Model_Vi_Do.dat").is_file()


def test_the_shipped_piezo_logs_are_the_shared_ones(piezo_dir):
    # skipped where ../shared/data is absent; byte for byte where it is there
    for name in ("Model_Vi_Do.dat", "Test_Vi_Do_Di.dat", "LICENSE"):
        assert shipped_piezo(name).read_bytes() == (piezo_dir / name).read_bytes(), name
