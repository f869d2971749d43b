"""The controller's runs: closed loop on a simulated plant, and the replay of a recorded run.

A replay feeds a recorded run's reference and measured position through the controller
equations (open loop).

Sample k: the sensor reads x_k (+ noise), the controller computes the current i_k, the plant
holds i_k over [t_k, t_{k+1}) and moves to x_{k+1}. Every quantity recorded at sample k is the
one the controller used or produced there (estimates before their update at k).

The plant runs at the scenario's (true) temperature. A controller whose model is a temperature
family reads a temperature sensor too: the true temperature plus white Gaussian noise of
``temperature_noise_rms_c`` (drawn from the run's seed after the position noise, so that the
position noise is the same with or without it), recorded as ``temperature_measured`` beside
the true ``temperature``; a single model reads no temperature and its runs have no such column.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Optional

import numpy as np

from msmatool.control.controller import ControllerGains, _controller_step, _follow_family
from msmatool.control.controller_arrays import controller_setup
from msmatool.control.controller_layout import (
    B_LOWER, B_UPPER, LAMBDA, N_OUTPUTS, OUT_CURRENT, OUT_E_F, OUT_U, OUT_U_1, SIGMA, XD,
)
from msmatool.control.model_plant import family_plant_step, model_plant_step
from msmatool.control.plant import as_plant
from msmatool.control.plant_kernel import FAMILY_PLANT, SYNTHETIC_PLANT
from msmatool.control.synthetic_plant import PlantSettings, plant_step
from msmatool.control.scenarios import Scenario
from msmatool.control.tracking import tracking_metrics, tracking_summary
from msmatool.errors import ConfigError, DataError, ModelError, MsmaError
from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.family import MPIMFamily

# recorded columns before the weight estimates
BASE_COLUMNS = ("reference", "desired", "position", "position_true", "input", "u", "e_F",
                "sigma_hat", "lambda_hat", "b_L", "b_U", "temperature", "temperature_measured")
#: the columns only a family's controller records (a single model reads no temperature)
FAMILY_COLUMNS = ("temperature_measured",)
#: the rms of the temperature sensor's noise when none is given, °C (``[plant]
#: temperature_noise_rms_c``)
TEMPERATURE_NOISE_RMS_C = 0.2
_CHUNK = 200_000
#: longest run (steps) simulated at once: its arrays then take a few GiB at most
MAX_STEPS = 50_000_000
#: memory a run's arrays may take (the record, and the per-step time, reference, temperature,
#: noise, tracking error and measured temperature)
MAX_RUN_BYTES = 4 * 2**30
_PER_STEP_ARRAYS = 6


def check_memory(n: int, record_every: int, recorded_columns: int, dt_s: float) -> int:
    """Refuse a run whose arrays would take more than :data:`MAX_RUN_BYTES`; the estimate.

    Parameters
    ----------
    n : int
        Steps of the run.
    record_every : int
        One step in this many is recorded.
    recorded_columns : int
        Columns of the record.
    dt_s : float

    Raises
    ------
    DataError
        With the estimate and remedy ``run_size`` (record fewer steps, or shorten the run).
    """
    rows = (n - 1) // record_every + 1
    estimate = 8 * (rows * recorded_columns + _PER_STEP_ARRAYS * n)
    if estimate > MAX_RUN_BYTES:
        raise DataError(
            f"the run would take about {estimate / 2**30:.1f} GiB ({n} steps of {dt_s:g} s, "
            f"{rows} recorded rows of {recorded_columns} columns), more than the "
            f"{MAX_RUN_BYTES / 2**30:g} GiB a simulation may use", remedy="run_size")
    return estimate


def check_steps(n: int, dt_s: float):
    """Refuse a run longer than :data:`MAX_STEPS` steps (before its arrays are allocated).

    Parameters
    ----------
    n : int
        Steps of the run.
    dt_s : float
        Its sampling period, s (for the message).

    Raises
    ------
    DataError
        ``n`` > :data:`MAX_STEPS`.
    """
    if n > MAX_STEPS:
        raise DataError(f"{n} steps of {dt_s:g} s is more than the {MAX_STEPS:.0e} this "
                        "simulation runs at once: shorten the duration or raise dt")


class DivergenceError(MsmaError):
    """The loop produced a non-finite value."""


def weight_columns(play_order: int, deadzone_order: int):
    return ([f"p_hat_{j}" for j in range(play_order + 1)]
            + [f"w_hat_{l}" for l in range(-deadzone_order, deadzone_order + 1)])


#: former names of run columns, still read (old name -> name now): msmatool 0.1 wrote the
#: commanded input as ``current``
RUN_COLUMN_ALIASES = {"current": "input"}
#: the names a run CSV's input column may have, the current one first
RUN_INPUT_COLUMNS = ("input",) + tuple(old for old, new in RUN_COLUMN_ALIASES.items()
                                       if new == "input")


def run_column_units(input_unit: str, output_unit: str, names=()) -> dict:
    """The unit of each recorded column, for a run CSV's header: the actuator's input and
    output units, s, 1/s and °C; of the weight estimates among ``names`` (the run's columns),
    ``p_hat_*`` in output per input unit (the PIM's output is in the output unit, design §2)
    and ``w_hat_*`` in ``1`` (the superposition maps output units to output units)."""
    position = ("reference", "desired", "position", "position_true", "u", "e_F", "sigma_hat")
    units = {name: output_unit for name in position}
    units.update({"time": "s", "input": input_unit, "recorded_input": input_unit,
                  "input_difference": input_unit, "lambda_hat": "1/s",
                  "b_L": f"{output_unit}/s", "b_U": f"{output_unit}/s",
                  "temperature": "C", "temperature_measured": "C"})
    for name in names:
        if name.startswith("p_hat_"):
            units[name] = f"{output_unit}/{input_unit}"
        elif name.startswith("w_hat_"):
            units[name] = "1"
    return units


def model_orders(model) -> tuple:
    """(N, L) of an MPIM or an MPIMFamily."""
    if isinstance(model, MPIMFamily):
        return model.play_thresholds.size - 1, model.deadzone_thresholds.size // 2
    return model.play.order, model.deadzone.order


def recorded_names(model) -> list:
    """The record's columns for a controller with this model: BASE_COLUMNS, then the weight
    estimates."""
    return list(BASE_COLUMNS) + weight_columns(*model_orders(model))


# the record's layout: column of each quantity (module-level ints, constants to numba)
_COLUMN = {name: index for index, name in enumerate(BASE_COLUMNS)}
_REFERENCE = _COLUMN["reference"]
_POSITION = _COLUMN["position"]
_POSITION_TRUE = _COLUMN["position_true"]
_TEMPERATURE = _COLUMN["temperature"]
_TEMPERATURE_MEASURED = _COLUMN["temperature_measured"]
#: (column, slot of the step's output) and (column, slot of the controller's scalar state)
_OUTPUT_COLUMNS = ((_COLUMN["input"], OUT_CURRENT), (_COLUMN["u"], OUT_U),
                   (_COLUMN["e_F"], OUT_E_F))
_SCALAR_COLUMNS = ((_COLUMN["desired"], XD), (_COLUMN["sigma_hat"], SIGMA),
                   (_COLUMN["lambda_hat"], LAMBDA), (_COLUMN["b_L"], B_LOWER),
                   (_COLUMN["b_U"], B_UPPER))
_WEIGHTS = len(BASE_COLUMNS)  # the first weight-estimate column
if sorted([_REFERENCE, _POSITION, _POSITION_TRUE, _TEMPERATURE, _TEMPERATURE_MEASURED]
          + [column for column, _ in _OUTPUT_COLUMNS + _SCALAR_COLUMNS]) != list(range(_WEIGHTS)):
    raise RuntimeError("_record does not write every one of BASE_COLUMNS exactly once")


@kernel()
def _record(rec, row, scalars, play_weights, deadzone_weights, reference, measured, true_position,
            out, temperature, measured_temperature):
    """Row ``row`` of the record: BASE_COLUMNS (``desired`` is x_D of ``scalars``, the state
    before the step), then p_hat and w_hat."""
    rec[row, _REFERENCE] = reference
    rec[row, _POSITION] = measured
    rec[row, _POSITION_TRUE] = true_position
    rec[row, _TEMPERATURE] = temperature
    rec[row, _TEMPERATURE_MEASURED] = measured_temperature
    for column, slot in _OUTPUT_COLUMNS:
        rec[row, column] = out[slot]
    for column, slot in _SCALAR_COLUMNS:
        rec[row, column] = scalars[slot]
    n_play = play_weights.shape[0]
    for j in range(n_play):
        rec[row, _WEIGHTS + j] = play_weights[j]
    for l in range(deadzone_weights.shape[0]):
        rec[row, _WEIGHTS + n_play + l] = deadzone_weights[l]


@kernel()
def _copy_into(out, values):
    """``out[:] = values``, as a loop: numba >= 0.68 compiles a slice assignment from an array
    with a shape-mismatch message whose string formatting costs a first run ~9 s to compile."""
    for i in range(values.shape[0]):
        out[i] = values[i]


@kernel()
def _finite_state(scalars, play_weights, deadzone_weights, out):
    total = out[OUT_CURRENT] + out[OUT_U] + out[OUT_E_F]
    for value in scalars:
        total += value
    for value in play_weights:
        total += value
    for value in deadzone_weights:
        total += value
    return np.isfinite(total)


@kernel()
def _closed_loop_kernel(scalars, play_weights, deadzone_weights, play_state, anchor,
                        knot_temperatures, knot_table, play_thresholds, deadzone_thresholds,
                        constants, plant_kind, plant_state, plant_position, plant_consts,
                        plant_thresholds, plant_weights, plant_deadzone_thresholds,
                        plant_deadzone_weights, plant_knot_temperatures, plant_knot_table,
                        reference, temperature, measured_temperature, noise, start, stop,
                        record_every, rec, counters, tracking_error):
    """Run samples start..stop-1; returns the failing sample or -1, and the plant position.

    The controller steps at ``measured_temperature`` (a family's; a single model ignores
    it), the plant at the true ``temperature``."""
    out = np.zeros(N_OUTPUTS)
    saved = np.zeros(scalars.shape[0])
    saved_p = np.zeros(play_weights.shape[0])
    saved_w = np.zeros(deadzone_weights.shape[0])
    plant_scratch = np.zeros(max(1, plant_knot_table.shape[1]))
    position = plant_position
    for k in range(start, stop):
        measured = position + noise[k]
        if knot_temperatures.shape[0] > 0:  # _controller_step_at, in two parts
            _follow_family(scalars, play_weights, deadzone_weights, anchor,
                           knot_temperatures, knot_table, constants, measured_temperature[k])
        # recorded: the estimates this step uses (a family's at this temperature)
        _copy_into(saved, scalars)
        _copy_into(saved_p, play_weights)
        _copy_into(saved_w, deadzone_weights)
        desired = scalars[XD]
        _controller_step(scalars, play_weights, deadzone_weights, play_state, play_thresholds,
                         deadzone_thresholds, constants, reference[k], measured, out)
        if not _finite_state(scalars, play_weights, deadzone_weights, out):
            return k, position
        if out[OUT_U] != out[OUT_U_1]:
            counters[0] += 1
        tracking_error[k] = position - desired  # e_T on the true position, every step
        if k % record_every == 0:
            _record(rec, k // record_every, saved, saved_p, saved_w, reference[k], measured,
                    position, out, temperature[k], measured_temperature[k])
        if plant_kind == SYNTHETIC_PLANT:
            position = plant_step(plant_state, position, out[OUT_CURRENT], temperature[k],
                                  plant_consts, plant_thresholds, plant_weights)
        elif plant_kind == FAMILY_PLANT:
            position = family_plant_step(plant_state, position, out[OUT_CURRENT],
                                         temperature[k], plant_consts, plant_thresholds,
                                         plant_deadzone_thresholds, plant_knot_temperatures,
                                         plant_knot_table, plant_scratch)
        else:
            position = model_plant_step(plant_state, position, out[OUT_CURRENT], temperature[k],
                                        plant_consts, plant_thresholds, plant_weights,
                                        plant_deadzone_thresholds, plant_deadzone_weights)
        if not np.isfinite(position):
            return k, position
    return -1, position


@kernel()
def _open_loop_kernel(scalars, play_weights, deadzone_weights, play_state, anchor,
                      knot_temperatures, knot_table, play_thresholds, deadzone_thresholds,
                      constants, reference, measured, measured_temperature, rec, counters):
    out = np.zeros(N_OUTPUTS)
    saved = np.zeros(scalars.shape[0])
    saved_p = np.zeros(play_weights.shape[0])
    saved_w = np.zeros(deadzone_weights.shape[0])
    for k in range(reference.shape[0]):
        if knot_temperatures.shape[0] > 0:  # _controller_step_at, in two parts
            _follow_family(scalars, play_weights, deadzone_weights, anchor,
                           knot_temperatures, knot_table, constants, measured_temperature[k])
        _copy_into(saved, scalars)
        _copy_into(saved_p, play_weights)
        _copy_into(saved_w, deadzone_weights)
        _controller_step(scalars, play_weights, deadzone_weights, play_state, play_thresholds,
                         deadzone_thresholds, constants, reference[k], measured[k], out)
        if not _finite_state(scalars, play_weights, deadzone_weights, out):
            return k
        if out[OUT_U] != out[OUT_U_1]:
            counters[0] += 1
        _record(rec, k, saved, saved_p, saved_w, reference[k], measured[k], np.nan, out, np.nan,
                measured_temperature[k])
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


def _check_temperature_noise(rms_c) -> float:
    if (isinstance(rms_c, bool) or not isinstance(rms_c, (int, float, np.floating))
            or not np.isfinite(rms_c) or rms_c < 0):
        raise ConfigError(f"the temperature sensor's noise rms must be a finite number >= 0 "
                          f"°C, got {rms_c!r}")
    return float(rms_c)


def _columns(model, rec, drop=()) -> dict:
    """The record's columns by name; a single model's without the family's."""
    dropped = set(drop) | (set() if isinstance(model, MPIMFamily) else set(FAMILY_COLUMNS))
    return {name: rec[:, index] for index, name in enumerate(recorded_names(model))
            if name not in dropped}


def simulate(
    model,
    gains: ControllerGains,
    scenario: Scenario,
    plant=PlantSettings(),
    seed: int = 0,
    adapt: bool = True,
    lambda_initial_per_s: Optional[float] = None,
    reference: Optional[np.ndarray] = None,
    record_every: int = 1,
    progress: Optional[Callable[[str, int, int], None]] = None,
    temperature_noise_rms_c: float = TEMPERATURE_NOISE_RMS_C,
    temperature: Optional[np.ndarray] = None,
) -> RunResult:
    """Run the controller in closed loop on a simulated actuator.

    Parameters
    ----------
    model : MPIM or MPIMFamily
        The identified model: the controller's initial estimates and its fixed thresholds. A
        family makes the temperature-indexed controller
        (:mod:`msmatool.control.controller`), which reads the measured temperature.
    gains : ControllerGains
    scenario : Scenario
        Reference (unless ``reference`` is given) and temperature profile; levels given as
        fractions refer to the plant's output range.
    plant : PlantSettings, SimulatedActuator or ModelPlant
        The actuator: the synthetic demo plant (from its settings) or one built from a model
        (or a family) file.
    seed : int
        Seed of the sensor noise (position, then temperature).
    adapt : bool
        False freezes every estimate at its initial value (the static-compensator baseline;
        a family's estimates still follow the measured temperature).
    lambda_initial_per_s : float, optional
        lambda_hat(0), e.g. from the model file's dynamics block.
    reference : (n,) array, optional
        A reference sampled at gains.dt_s instead of the scenario's.
    record_every : int
        Record one sample in this many.
    progress : callable, optional
    temperature_noise_rms_c : float
        rms of the temperature sensor's white noise, °C (>= 0; a family's controller reads
        the true temperature plus it).
    temperature : (n,) array, optional
        The true temperature at each step, °C, instead of the scenario's (with ``reference``,
        of its length; e.g. a recorded run's).

    Raises
    ------
    DivergenceError
        A non-finite value appeared; the message names the time and the state.
    """
    report = progress or (lambda stage, done, total: None)
    plant = as_plant(plant)
    scenario = scenario.in_range(*plant.output_range)
    temperature_noise_rms_c = _check_run_options(record_every, seed, temperature_noise_rms_c)
    dt = gains.dt_s
    from_scenario = reference is None
    columns = len(recorded_names(model))
    time, reference = _time_and_reference(scenario, plant, dt, reference, record_every, columns)
    n = time.size
    temperature = _true_temperature(scenario, time, temperature)
    rng = np.random.default_rng(seed)
    noise = plant.noise_rms * rng.standard_normal(n)
    setup = controller_setup(model, gains, adapt, lambda_initial_per_s)
    if setup.is_family:
        # after the position noise, from the same generator: the position noise is the same
        measured_temperature = temperature + temperature_noise_rms_c * rng.standard_normal(n)
    else:
        measured_temperature = np.full(n, np.nan)  # a single model reads no temperature
    rec, switches, tracking_error = _run_closed_loop(
        setup, plant.loop_kernel(dt), plant.initial_position(float(temperature[0])), time,
        reference, temperature, measured_temperature, noise, record_every, columns, report)
    # the metrics use every step, whatever is recorded
    metrics = tracking_metrics(time, np.zeros(n), tracking_error, scenario, switches / n,
                               steady_state=from_scenario)
    settings = {"controller": gains.to_dict(), "scenario": scenario.to_dict(),
                "plant": plant.to_dict(), "seed": seed, "adapt": adapt,
                "record_every": record_every, "steps": n}
    if setup.is_family:
        settings["temperature_noise_rms_c"] = temperature_noise_rms_c
    return RunResult(time=time[::record_every], columns=_columns(model, rec), metrics=metrics,
                     settings=settings)


def _check_run_options(record_every, seed, temperature_noise_rms_c) -> float:
    """Refuse a bad ``record_every`` or seed; the temperature sensor's noise rms, checked."""
    if int(record_every) != record_every or record_every < 1:
        raise DataError(f"record_every must be an integer >= 1, got {record_every}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"the seed must be an integer >= 0, got {seed!r}")
    return _check_temperature_noise(temperature_noise_rms_c)


def _time_and_reference(scenario, plant, dt, reference, record_every, columns):
    """The run's time and reference: the scenario's (checked against what the plant reaches),
    or the given reference at ``dt``; the run's size refused first when too large."""
    if reference is None:
        n = int(round(scenario.duration_s / dt))
        check_steps(n, dt)
        check_memory(n, record_every, columns, dt)
        scenario.check_reachable(*plant.reachable_range(), plant.units["output"],
                                 f"the plant ({plant.name})")
        time = np.arange(n) * dt
        reference = scenario.reference(time)
    else:
        reference = np.ascontiguousarray(reference, dtype=np.float64)
        n = reference.size
        check_steps(n, dt)
        check_memory(n, record_every, columns, dt)
        time = np.arange(n) * dt
    if n < 2:
        raise DataError(f"the run needs at least two samples, got {n}")
    return time, reference


def _true_temperature(scenario, time, temperature):
    """The plant's temperature at each step: the scenario's, or the given one (checked)."""
    if temperature is None:
        return scenario.temperature(time)
    return _checked_temperature(temperature, time)


def _checked_temperature(temperature, time) -> np.ndarray:
    """A temperature of one value per step of ``time`` (n,), every value finite, in °C."""
    temperature = np.ascontiguousarray(temperature, dtype=np.float64)
    if temperature.shape != time.shape:
        raise DataError(f"the temperature has {temperature.size} samples but the run "
                        f"{time.size}")
    bad = np.flatnonzero(~np.isfinite(temperature))
    if bad.size:
        raise DataError(f"the temperature is not finite at sample {int(bad[0])} (t = "
                        f"{time[bad[0]]:g} s)")
    return temperature


def _run_closed_loop(setup, kernel, position, time, reference, temperature,
                     measured_temperature, noise, record_every, columns, report):
    """Run the compiled loop over the whole run, in chunks (for the progress report).

    The actuator starts at rest at ``position`` (the synthetic one demagnetized at zero
    current); the controller's x_D(0) is its first measured position.

    Returns
    -------
    rec : (rows, columns) array
        The record, one row per ``record_every`` steps.
    switches : int
        Steps where the saturation changed u (u != u_1).
    tracking_error : (n,) array
        e_T on the true position, every step.

    Raises
    ------
    DivergenceError
    """
    n = time.size
    plant_state = kernel.play_state0.copy()
    scalars, play_weights, deadzone_weights, play_state, anchor = setup.initial_state_at(
        position + noise[0], float(measured_temperature[0]))
    rec = np.empty(((n - 1) // record_every + 1, columns))
    counters = np.zeros(1, dtype=np.int64)
    tracking_error = np.empty(n)
    for start in range(0, n, _CHUNK):
        report("closed loop", start, n)
        stop = min(n, start + _CHUNK)
        failed, position = _closed_loop_kernel(
            scalars, play_weights, deadzone_weights, play_state, anchor,
            setup.knot_temperatures, setup.knot_table, setup.play_thresholds,
            setup.deadzone_thresholds, setup.constants, kernel.kind, plant_state, position,
            kernel.constants, kernel.play_thresholds, kernel.play_weights,
            kernel.deadzone_thresholds, kernel.deadzone_weights, kernel.knot_temperatures,
            kernel.knot_table, reference, temperature, measured_temperature, noise,
            start, stop, record_every, rec, counters, tracking_error)
        if failed >= 0:
            raise DivergenceError(_divergence_message(time[failed], scalars, play_weights,
                                                      deadzone_weights))
    report("closed loop", n, n)
    return rec, int(counters[0]), tracking_error


def replay(model, gains: ControllerGains, time, reference, measured, adapt: bool = True,
           lambda_initial_per_s: Optional[float] = None, temperature=None) -> RunResult:
    """Feed a recorded run's reference and measured position through the controller (open loop).

    The sampling period is the run's own (``gains.dt_s`` is replaced by it).

    Parameters
    ----------
    model : MPIM or MPIMFamily
    gains : ControllerGains
    time, reference, measured : (n,) arrays (s, output units)
    adapt : bool
    lambda_initial_per_s : float, optional
    temperature : float or (n,) array, optional
        The measured temperature, °C, one value or one per sample: required for a family,
        refused for a single model. Recorded as ``temperature_measured``.

    Raises
    ------
    DataError
        Fewer than two samples, or a temperature of the wrong length or not finite.
    ModelError
        A family without a temperature, or a single model with one.
    DivergenceError
    """
    time = np.asarray(time, dtype=np.float64)
    reference = np.ascontiguousarray(reference, dtype=np.float64)
    measured = np.ascontiguousarray(measured, dtype=np.float64)
    if time.size < 2:
        raise DataError(f"the run needs at least two samples, got {time.size}")
    family = isinstance(model, MPIMFamily)
    if family and temperature is None:
        raise ModelError("the controller's model is a temperature family: replaying it needs "
                         "the measured temperature")
    if not family and temperature is not None:
        raise ModelError("the controller's model is a single model, which takes no "
                         "temperature")
    if family:
        temperature = np.asarray(temperature, dtype=np.float64)
        if temperature.ndim == 0:
            temperature = np.full(time.shape, float(temperature))
        temperature = _checked_temperature(temperature, time)
    else:
        temperature = np.full(time.size, np.nan)
    dt = float((time[-1] - time[0]) / (time.size - 1))
    gains = replace(gains, dt_s=dt)
    setup = controller_setup(model, gains, adapt, lambda_initial_per_s)
    scalars, play_weights, deadzone_weights, play_state, anchor = setup.initial_state_at(
        float(measured[0]), float(temperature[0]))
    rec = np.empty((time.size, len(recorded_names(model))))
    counters = np.zeros(1, dtype=np.int64)
    failed = _open_loop_kernel(scalars, play_weights, deadzone_weights, play_state, anchor,
                               setup.knot_temperatures, setup.knot_table,
                               setup.play_thresholds, setup.deadzone_thresholds,
                               setup.constants, reference, measured, temperature, rec,
                               counters)
    if failed >= 0:
        raise DivergenceError(_divergence_message(time[failed], scalars, play_weights,
                                                  deadzone_weights))
    columns = _columns(model, rec, drop=("position_true", "temperature"))
    # e_T = x - x_D on the measured position (a recorded run has no other)
    metrics = tracking_summary(measured - columns["desired"], int(counters[0]) / time.size)
    return RunResult(time=time, columns=columns, metrics=metrics,
                     settings={"controller": gains.to_dict(), "adapt": adapt})
