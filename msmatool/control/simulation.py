"""Closed-loop simulation of the adaptive controller on the simulated actuator, and replay of a
recorded run through the controller equations (open loop).

Sample k: the sensor reads x_k (+ noise), the controller computes the current i_k, the plant
holds i_k over [t_k, t_{k+1}) and moves to x_{k+1}. Every quantity recorded at sample k is the
one the controller used or produced there (estimates before their update at k).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Optional

import numpy as np
from numba import njit

from msmatool.control.controller import (
    B_LOWER, B_UPPER, LAMBDA, SIGMA, ControllerGains, _controller_step,
    controller_setup,
)
from msmatool.control.plant import PlantSettings, SimulatedActuator, plant_constants, plant_step
from msmatool.control.scenarios import Scenario
from msmatool.errors import ConfigError, DataError, MsmaError
from msmatool.hysteresis.mpim import MPIM

# recorded columns before the weight estimates
BASE_COLUMNS = ("reference", "desired", "position", "position_true", "current", "u", "e_F",
                "sigma_hat", "lambda_hat", "b_L", "b_U", "temperature")
_CHUNK = 200_000
#: longest run (steps) simulated at once: its arrays then take a few GiB at most
MAX_STEPS = 50_000_000


class DivergenceError(MsmaError):
    """The loop produced a non-finite value."""


def weight_columns(play_order: int, deadzone_order: int):
    return ([f"p_hat_{j}" for j in range(play_order + 1)]
            + [f"w_hat_{l}" for l in range(-deadzone_order, deadzone_order + 1)])


@njit(cache=True)
def _record(rec, row, scalars, play_weights, deadzone_weights, reference, measured, true_position,
            out, temperature, desired):
    rec[row, 0] = reference
    rec[row, 1] = desired
    rec[row, 2] = measured
    rec[row, 3] = true_position
    rec[row, 4] = out[0]
    rec[row, 5] = out[1]
    rec[row, 6] = out[3]
    rec[row, 7] = scalars[3]
    rec[row, 8] = scalars[4]
    rec[row, 9] = scalars[5]
    rec[row, 10] = scalars[6]
    rec[row, 11] = temperature
    n_play = play_weights.shape[0]
    for j in range(n_play):
        rec[row, 12 + j] = play_weights[j]
    for l in range(deadzone_weights.shape[0]):
        rec[row, 12 + n_play + l] = deadzone_weights[l]


@njit(cache=True)
def _finite_state(scalars, play_weights, deadzone_weights, out):
    total = out[0] + out[1] + out[3]
    for value in scalars:
        total += value
    for value in play_weights:
        total += value
    for value in deadzone_weights:
        total += value
    return np.isfinite(total)


@njit(cache=True)
def _closed_loop_kernel(scalars, play_weights, deadzone_weights, play_state, play_thresholds,
                        deadzone_thresholds, constants, plant_state, plant_position,
                        plant_consts, plant_thresholds, plant_weights, reference, temperature,
                        noise, start, stop, record_every, rec, counters, tracking_error):
    """Run samples start..stop-1; returns the failing sample or -1, and the plant position."""
    out = np.zeros(6)
    saved = np.zeros(scalars.shape[0])
    saved_p = np.zeros(play_weights.shape[0])
    saved_w = np.zeros(deadzone_weights.shape[0])
    position = plant_position
    for k in range(start, stop):
        measured = position + noise[k]
        saved[:] = scalars
        saved_p[:] = play_weights
        saved_w[:] = deadzone_weights
        desired = scalars[0]
        _controller_step(scalars, play_weights, deadzone_weights, play_state, play_thresholds,
                         deadzone_thresholds, constants, reference[k], measured, out)
        if not _finite_state(scalars, play_weights, deadzone_weights, out):
            return k, position
        if out[1] != out[2]:
            counters[0] += 1
        tracking_error[k] = position - desired  # e_T on the true position, every step
        if k % record_every == 0:
            _record(rec, k // record_every, saved, saved_p, saved_w, reference[k], measured,
                    position, out, temperature[k], desired)
        position = plant_step(plant_state, position, out[0], temperature[k], plant_consts,
                              plant_thresholds, plant_weights)
        if not np.isfinite(position):
            return k, position
    return -1, position


@njit(cache=True)
def _open_loop_kernel(scalars, play_weights, deadzone_weights, play_state, play_thresholds,
                      deadzone_thresholds, constants, reference, measured, rec, counters):
    out = np.zeros(6)
    saved = np.zeros(scalars.shape[0])
    saved_p = np.zeros(play_weights.shape[0])
    saved_w = np.zeros(deadzone_weights.shape[0])
    for k in range(reference.shape[0]):
        saved[:] = scalars
        saved_p[:] = play_weights
        saved_w[:] = deadzone_weights
        desired = scalars[0]
        _controller_step(scalars, play_weights, deadzone_weights, play_state, play_thresholds,
                         deadzone_thresholds, constants, reference[k], measured[k], out)
        if not _finite_state(scalars, play_weights, deadzone_weights, out):
            return k
        if out[1] != out[2]:
            counters[0] += 1
        _record(rec, k, saved, saved_p, saved_w, reference[k], measured[k], np.nan, out,
                np.nan, desired)
    return -1


@dataclass(frozen=True, eq=False)
class RunResult:
    """A simulated or replayed run.

    Attributes
    ----------
    time : (n,) array, s
    columns : dict name -> (n,) array (BASE_COLUMNS and the weight estimates)
    metrics : dict
    settings : dict
        The resolved gains, scenario, plant and seed.
    """

    time: np.ndarray
    columns: dict
    metrics: dict
    settings: dict = field(default_factory=dict)

    def table(self) -> dict:
        """Every column, time first (for CSV output)."""
        return {"time": self.time, **self.columns}

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame(self.table())


def _one_line(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def _divergence_message(time_s, scalars, play_weights, deadzone_weights):
    return (
        f"the loop diverged at t = {time_s:.6g} s (sigma_hat = {scalars[SIGMA]:.6g}, "
        f"lambda_hat = {scalars[LAMBDA]:.6g}, b_L = {scalars[B_LOWER]:.6g}, "
        f"b_U = {scalars[B_UPPER]:.6g}, p_hat = {_one_line(play_weights)}, "
        f"w_hat = {_one_line(deadzone_weights)})"
    )


def simulate(
    model: MPIM,
    gains: ControllerGains,
    scenario: Scenario,
    plant_settings: PlantSettings = PlantSettings(),
    seed: int = 0,
    adapt: bool = True,
    lambda_initial_per_s: Optional[float] = None,
    reference: Optional[np.ndarray] = None,
    record_every: int = 1,
    progress: Optional[Callable[[str, int, int], None]] = None,
) -> RunResult:
    """Run the controller in closed loop on the simulated actuator.

    Parameters
    ----------
    model : MPIM
        The identified model: the controller's initial estimates and its fixed thresholds.
    gains : ControllerGains
    scenario : Scenario
        Reference (unless ``reference`` is given) and temperature profile.
    plant_settings : PlantSettings
    seed : int
        Seed of the sensor noise.
    adapt : bool
        False freezes every estimate at its initial value (the static-compensator baseline).
    lambda_initial_per_s : float, optional
        lambda_hat(0), e.g. from the model file's dynamics block.
    reference : (n,) array, optional
        A reference sampled at gains.dt_s instead of the scenario's.
    record_every : int
        Record one sample in this many.
    progress : callable, optional

    Raises
    ------
    DivergenceError
        A non-finite value appeared; the message names the time and the state.
    """
    report = progress or (lambda stage, done, total: None)
    if int(record_every) != record_every or record_every < 1:
        raise DataError(f"record_every must be an integer >= 1, got {record_every}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"the seed must be an integer >= 0, got {seed!r}")
    dt = gains.dt_s
    from_scenario = reference is None
    if from_scenario:
        n = int(round(scenario.duration_s / dt))
        if n > MAX_STEPS:
            raise DataError(f"{n} steps of {dt:g} s is more than the {MAX_STEPS:.0e} this "
                            "simulation runs at once: shorten the duration or raise dt")
        time = np.arange(n) * dt
        reference = scenario.reference(time)
    else:
        reference = np.ascontiguousarray(reference, dtype=np.float64)
        n = reference.size
        time = np.arange(n) * dt
    if n < 2:
        raise DataError(f"the run needs at least two samples, got {n}")
    if n > MAX_STEPS:
        raise DataError(f"{n} steps of {dt:g} s is more than the {MAX_STEPS:.0e} this simulation "
                        "runs at once: shorten the duration or raise dt")
    temperature = scenario.temperature(time)
    plant = SimulatedActuator(plant_settings)
    rng = np.random.default_rng(seed)
    noise = plant_settings.noise_rms_um * rng.standard_normal(n)

    setup = controller_setup(model, gains, adapt, lambda_initial_per_s)
    plant_state = np.zeros(plant.thresholds.size)
    # the actuator starts demagnetized at zero current; the controller's x_D(0) is its first
    # measured position
    position = float(plant.static_displacement(0.0, temperature[0]))
    scalars, play_weights, deadzone_weights, play_state = setup.initial_state(position + noise[0])
    n_rec = (n - 1) // record_every + 1
    rec = np.empty((n_rec, len(BASE_COLUMNS) + play_weights.size + deadzone_weights.size))
    counters = np.zeros(1, dtype=np.int64)
    tracking_error = np.empty(n)
    consts = plant_constants(plant, dt)
    for start in range(0, n, _CHUNK):
        report("simulate", start, n)
        stop = min(n, start + _CHUNK)
        failed, position = _closed_loop_kernel(
            scalars, play_weights, deadzone_weights, play_state, setup.play_thresholds,
            setup.deadzone_thresholds, setup.constants, plant_state, position, consts,
            plant.thresholds, plant.play_weights, reference, temperature, noise, start, stop,
            record_every, rec, counters, tracking_error)
        if failed >= 0:
            raise DivergenceError(_divergence_message(time[failed], scalars, play_weights,
                                                      deadzone_weights))
    report("simulate", n, n)
    names = list(BASE_COLUMNS) + weight_columns(model.play.order, model.deadzone.order)
    columns = {name: rec[:, index] for index, name in enumerate(names)}
    recorded_time = time[::record_every]
    # the metrics use every step, whatever is recorded
    metrics = tracking_metrics(time, np.zeros(n), tracking_error, scenario,
                               int(counters[0]) / n, steady_state=from_scenario)
    return RunResult(
        time=recorded_time,
        columns=columns,
        metrics=metrics,
        settings={"controller": gains.to_dict(), "scenario": scenario.to_dict(),
                  "plant": plant_settings.to_dict(), "seed": seed, "adapt": adapt,
                  "record_every": record_every, "steps": n},
    )


def replay(model: MPIM, gains: ControllerGains, time, reference, measured, adapt: bool = True,
           lambda_initial_per_s: Optional[float] = None) -> RunResult:
    """Feed a recorded run's reference and measured position through the controller (open loop).

    The sampling period is the run's own (``gains.dt_s`` is replaced by it).

    Raises
    ------
    DataError
        Fewer than two samples, or non-uniform time.
    DivergenceError
    """
    time = np.asarray(time, dtype=np.float64)
    reference = np.ascontiguousarray(reference, dtype=np.float64)
    measured = np.ascontiguousarray(measured, dtype=np.float64)
    if time.size < 2:
        raise DataError(f"the run needs at least two samples, got {time.size}")
    dt = float((time[-1] - time[0]) / (time.size - 1))
    gains = replace(gains, dt_s=dt)
    setup = controller_setup(model, gains, adapt, lambda_initial_per_s)
    scalars, play_weights, deadzone_weights, play_state = setup.initial_state(float(measured[0]))
    rec = np.empty((time.size, len(BASE_COLUMNS) + play_weights.size + deadzone_weights.size))
    counters = np.zeros(1, dtype=np.int64)
    failed = _open_loop_kernel(scalars, play_weights, deadzone_weights, play_state,
                               setup.play_thresholds, setup.deadzone_thresholds, setup.constants,
                               reference, measured, rec, counters)
    if failed >= 0:
        raise DivergenceError(_divergence_message(time[failed], scalars, play_weights,
                                                  deadzone_weights))
    names = list(BASE_COLUMNS) + weight_columns(model.play.order, model.deadzone.order)
    columns = {name: rec[:, index] for index, name in enumerate(names)
               if name not in ("position_true", "temperature")}
    error = measured - columns["desired"]
    metrics = {
        "rms_tracking_error": float(np.sqrt(np.mean(error**2))),
        "max_abs_tracking_error": float(np.max(np.abs(error))),
        "saturation_fraction": int(counters[0]) / time.size,
    }
    return RunResult(time=time, columns=columns, metrics=metrics,
                     settings={"controller": gains.to_dict(), "adapt": adapt})


def tracking_metrics(time, desired, position, scenario: Optional[Scenario],
                     saturation_fraction: float, steady_state: bool = True) -> dict:
    """Tracking metrics of a run (e_T = x - x_D, on the true position).

    ``steady_state_band`` (steps scenarios whose reference is used, ``steady_state``): max |e_T|
    after each step has settled;
    ``rms_room``, ``rms_heating``, ``rms_cooling`` where the scenario heats.
    """
    error = np.asarray(position) - np.asarray(desired)
    metrics = {
        "rms_tracking_error": float(np.sqrt(np.mean(error**2))),
        "max_abs_tracking_error": float(np.max(np.abs(error))),
        "saturation_fraction": float(saturation_fraction),
    }
    if steady_state and scenario is not None and scenario.kind == "steps":
        mask = scenario.steady_state_mask(time)
        metrics["steady_state_band"] = float(np.max(np.abs(error[mask]))) if mask.any() else None
    if scenario is not None and scenario.has_temperature_phases:
        for phase, mask in scenario.phase_masks(time).items():
            metrics[f"rms_{phase}"] = (float(np.sqrt(np.mean(error[mask] ** 2)))
                                       if mask.any() else None)
    return metrics
