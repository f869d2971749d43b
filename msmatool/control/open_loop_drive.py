"""A plant driven open loop: the lab log an experiment on it would record.

Either plant (the synthetic actuator or a plant from a model file) runs through the same
compiled step as in the closed loop (:mod:`msmatool.control.synthetic_plant`,
:mod:`msmatool.control.model_plant`), zero-order held: the position recorded at sample k is the
one before the current of sample k acts, and the sensor adds seeded Gaussian noise of the
plant's rms. The temperature may be a constant or a profile;
the plant's own drift model says what it does to the loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from msmatool.control.model_plant import model_plant_step
from msmatool.control.plant import as_plant
from msmatool.control.plant_kernel import SYNTHETIC_PLANT
from msmatool.control.synthetic_plant import plant_step
from msmatool.errors import ConfigError
from msmatool.hysteresis._jit import kernel

#: the excitations built in (a file gives any other)
EXCITATIONS = ("decaying-sine",)


@dataclass(frozen=True, eq=False)
class OpenLoopRun:
    """What the plant did, sample by sample (all arrays (n,)).

    Attributes
    ----------
    time_s : s
    current : the drive after the plant's input limits, input units
    position : the true position, output units
    measured : the position plus sensor noise, output units
    temperature_c : °C
    """

    time_s: np.ndarray
    current: np.ndarray
    position: np.ndarray
    measured: np.ndarray
    temperature_c: np.ndarray

    def columns(self) -> dict:
        """The log's columns, as a lab would record them (:meth:`column_units` their units)."""
        return {"time": self.time_s, "current": self.current, "displacement": self.measured,
                "temperature": self.temperature_c}

    @staticmethod
    def column_units(units: dict) -> dict:
        """The unit of each of :meth:`columns`, for the header (``current [V]``): ``units``
        the actuator's "input" and "output"."""
        return {"time": "s", "current": units["input"], "displacement": units["output"],
                "temperature": "C"}


def decaying_sine(time_s, input_limits, frequency_hz: float = 0.5,
                  final_fraction: float = 0.1) -> np.ndarray:
    """A sine about the centre of the input range whose amplitude decays from 95 % of the
    half-range to ``final_fraction`` of that: nested minor loops inside a major one, the
    classic identification excitation.

    Parameters
    ----------
    time_s : (n,) array, s
    input_limits : (low, high), input units
    frequency_hz : float
    final_fraction : float in (0, 1]

    Returns
    -------
    (n,) array, input units
    """
    low, high = (float(value) for value in input_limits)
    if not (np.isfinite(low) and np.isfinite(high) and low < high):
        raise ConfigError(f"the input limits must be LO < HI, got {low:g}, {high:g}")
    time_s = np.asarray(time_s, dtype=np.float64)
    duration = max(float(time_s[-1] - time_s[0]), np.finfo(np.float64).tiny)
    centre, half = 0.5 * (low + high), 0.5 * (high - low)
    decay = np.log(1.0 / final_fraction) / duration
    envelope = 0.95 * np.exp(-decay * (time_s - time_s[0]))
    return centre + half * envelope * np.sin(2.0 * np.pi * frequency_hz * (time_s - time_s[0]))


def drive(plant, time_s, current, temperature_c, seed: int = 0) -> OpenLoopRun:
    """Drive ``plant`` open loop.

    Parameters
    ----------
    plant : SimulatedActuator, ModelPlant or PlantSettings
    time_s : (n,) array, s, uniformly sampled
    current : (n,) array, input units (saturated at the plant's limits)
    temperature_c : float or (n,) array, °C
    seed : int
        Of the sensor noise.

    Returns
    -------
    OpenLoopRun
    """
    plant = as_plant(plant)
    time_s = np.ascontiguousarray(time_s, dtype=np.float64)
    current = np.ascontiguousarray(current, dtype=np.float64)
    if time_s.ndim != 1 or time_s.size < 2 or current.shape != time_s.shape:
        raise ConfigError("an open-loop drive needs a time and a current of the same length "
                          "(at least 2 samples)")
    steps = np.diff(time_s)
    dt = float(np.median(steps))
    if not (dt > 0 and np.all(np.abs(steps - dt) <= 1e-6 * dt)):
        raise ConfigError("an open-loop drive needs uniformly sampled, increasing time")
    if not np.all(np.isfinite(current)):
        raise ConfigError("the drive current must be finite")
    temperature = np.ascontiguousarray(np.broadcast_to(
        np.asarray(temperature_c, dtype=np.float64), time_s.shape))
    if not np.all(np.isfinite(temperature)):
        raise ConfigError("the temperature must be finite")
    step = plant.kernel(dt)
    low, high = plant.input_limits
    applied = np.clip(current, low, high)
    position = np.empty(time_s.size)
    _drive_kernel(step.kind, step.play_state0.copy(), plant.initial_position(temperature[0]),
                  applied, temperature, step.constants, step.play_thresholds,
                  step.play_weights, step.deadzone_thresholds, step.deadzone_weights, position)
    noise = plant.noise_rms * np.random.default_rng(seed).standard_normal(time_s.size)
    return OpenLoopRun(time_s, applied, position, position + noise, temperature)


@kernel(nogil=True)
def _drive_kernel(kind, play_state, start, current, temperature, constants, thresholds,
                  weights, deadzone_thresholds, deadzone_weights, position):
    now = start
    for k in range(current.shape[0]):
        position[k] = now
        if kind == SYNTHETIC_PLANT:
            now = plant_step(play_state, now, current[k], temperature[k], constants,
                             thresholds, weights)
        else:
            now = model_plant_step(play_state, now, current[k], temperature[k], constants,
                                   thresholds, weights, deadzone_thresholds, deadzone_weights)
