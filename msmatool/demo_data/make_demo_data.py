"""Regenerate the synthetic demo logs in this folder (seeded, deterministic).

    python data/make_demo_data.py          # rewrites the CSV files beside this script

The actuator is msmatool's simulated MSMA-like plant (msmatool/control/synthetic_plant.py) with
its default settings: a 48-play continuum under a smooth asymmetric envelope, first-order
dynamics and 0.3 um rms sensor noise. It is not an MPIM, so identifying a model from these logs is a real fit.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from msmatool.control.open_loop_drive import drive
from msmatool.control.synthetic_plant import PlantSettings, SimulatedActuator
from msmatool.formats.tables import csv_text

RATE_HZ = 500.0
#: the temperatures of the open-loop logs at other temperatures, C
TEMPERATURES_C = (22, 37, 52, 45)
STEP_RATE_HZ = 2000.0  # fast enough to resolve the 4 ms time constant
HERE = Path(__file__).resolve().parent


def identification_current(time):
    """Decaying and re-growing 0.5 Hz sweep with a 2.3 Hz ripple: major and minor loops, ±2 A."""
    duration = time[-1] + 1.0 / RATE_HZ
    ramp_in = np.minimum(1.0, time / 2.0)
    envelope = ramp_in * (0.55 + 0.45 * np.cos(2 * np.pi * time / duration))
    return 1.8 * envelope * np.sin(2 * np.pi * 0.5 * time) + 0.2 * envelope * np.sin(
        2 * np.pi * 2.3 * time
    )


def validation_current(time, rng):
    """Triangle-like sweeps to random turning points in ±2 A (first-order reversal curves)."""
    turning = np.concatenate([[0.0], rng.uniform(-1.0, 1.0, 24) * np.linspace(1.0, 2.0, 24)[::-1]])
    knots = np.linspace(time[0], time[-1], turning.size)
    return np.interp(time, knots, turning)


def step_current(time):
    """Current steps between levels in ±2 A, one per second (for `msmatool dynamics`)."""
    levels = np.array([0.0, 1.2, -0.8, 0.5, 1.8, -1.5, 0.2, -0.3])
    return levels[np.minimum((time // 1.0).astype(int), levels.size - 1)]


def desired_displacement(time):
    """A sum of sinusoids inside the actuator's stroke, um."""
    return 290.0 + 90.0 * np.sin(2 * np.pi * 0.4 * time) + 35.0 * np.sin(2 * np.pi * 1.1 * time + 0.7)


def generate(folder: Path = HERE) -> dict:
    """Write the demo logs into ``folder``; returns {file name: CSV text}."""
    plant = SimulatedActuator(PlantSettings())
    rng = np.random.default_rng(20261214)
    files = {}

    time = np.arange(int(30 * RATE_HZ)) / RATE_HZ
    record = plant.open_loop(time, identification_current(time), seed=1)
    files["msma_openloop.csv"] = csv_text(
        {"time [s]": time, "current [A]": record.current, "displacement [um]": record.measured}
    )

    time = np.arange(int(20 * RATE_HZ)) / RATE_HZ
    record = plant.open_loop(time, validation_current(time, rng), seed=2)
    files["msma_validation.csv"] = csv_text(
        {"time [s]": time, "current [A]": record.current, "displacement [um]": record.measured}
    )

    time = np.arange(int(8 * STEP_RATE_HZ)) / STEP_RATE_HZ
    record = plant.open_loop(time, step_current(time), seed=4)
    files["msma_steps.csv"] = csv_text(
        {"time [s]": time, "current [A]": record.current, "displacement [um]": record.measured}
    )

    time = np.arange(int(10 * RATE_HZ)) / RATE_HZ
    files["desired_trajectory.csv"] = csv_text(
        {"time [s]": time, "displacement [um]": desired_displacement(time)}
    )

    # the same actuator held at other temperatures (its drift: the offset and the gain move
    # with the temperature, PlantSettings), driven with the identification sweep: what a lab
    # logs to identify a temperature-indexed family (three knots) and to validate it between
    # them (45 C)
    time = np.arange(int(30 * RATE_HZ)) / RATE_HZ
    for seed, temperature in enumerate(TEMPERATURES_C, start=11):
        run = drive(plant, time, identification_current(time), float(temperature), seed=seed)
        files[f"msma_{temperature}c.csv"] = csv_text(
            run.columns(), units=run.column_units({"input": "A", "output": "um"}))
    for name, text in files.items():
        (folder / name).write_text(text)
    return files


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE
    for name in generate(target):
        print(target / name)
