"""What the report finds in a run: its position, steps, heating cycle, adaptation and metrics.

Which position it tracks, whether its reference steps, its heating cycle, whether its
estimates adapt, and its tracking metrics (computed by :mod:`msmatool.control.tracking`, the
one place they are).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from msmatool.control.tracking import (
    TemperaturePhases, is_step_reference, samples_beyond_limits, saturation_fraction,
    settled_mask, steady_state_band, temperature_phases, tracking_error, tracking_metrics,
)
from msmatool.errors import ConfigError
from msmatool.report.entries import RunEntry, finite_signal

__all__ = ["ESTIMATE_COLUMNS", "RunAnalysis", "RunSettings", "analyse_run",
           "check_current_limits", "check_positive", "estimate_columns"]

#: the scalar estimate columns of a run; the weight estimates are ``p_hat_*`` and ``w_hat_*``
ESTIMATE_COLUMNS = ("sigma_hat", "lambda_hat", "b_L", "b_U")


def estimate_columns(columns: dict) -> list:
    """Names of a run's parameter-estimate columns (σ̂, λ̂, b̂_L, b̂_U, p̂_j, ŵ_l).

    Parameters
    ----------
    columns : dict name -> (n,) array

    Returns
    -------
    list of str
        In the order of ``columns``.
    """
    return [name for name in columns
            if name in ESTIMATE_COLUMNS or name.startswith(("p_hat_", "w_hat_"))]


def check_positive(name: str, value) -> float:
    """``value`` as a float, or a ConfigError naming the setting ``name`` unless it is a finite
    number > 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def check_current_limits(current_limits) -> tuple:
    """(low, high) as floats, input units.

    Raises
    ------
    ConfigError
        Not two numbers, not finite, or low >= high.
    """
    try:
        low, high = (float(value) for value in current_limits)
    except (TypeError, ValueError):
        raise ConfigError(f"current_limits must be two numbers (low, high), got "
                          f"{current_limits!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ConfigError(f"current_limits must be finite with low < high, got ({low}, {high})")
    return low, high


@dataclass(frozen=True)
class RunSettings:
    """What one run is judged against: its actuator's input limits, steady-state band and
    units, and whose they are (the captions say so).

    Attributes
    ----------
    current_limits : (low, high), optional
        Input units. None: unknown (the run's model is not among the report's inputs); the
        report then leaves the saturation analysis out for the run and says why.
    error_band : float, optional
        Half-width of the steady-state band, output units. None: unknown, no band drawn.
    units : dict role -> unit, optional
        ``input`` and ``output``; None: unknown (the axes show ``-``).
    source : str, optional
        Where the limits and band come from, as the captions state it (e.g. ``the identified
        input range of msma.json, the run's model``).
    unknown_reason : str, optional
        Why the limits are unknown, as the captions state it.
    """

    current_limits: Optional[tuple] = None
    error_band: Optional[float] = None
    units: Optional[dict] = None
    source: Optional[str] = None
    unknown_reason: Optional[str] = None

    def __post_init__(self):
        if self.current_limits is not None:
            object.__setattr__(self, "current_limits",
                               check_current_limits(self.current_limits))
        if self.error_band is not None:
            object.__setattr__(self, "error_band", check_positive("error_band",
                                                                  self.error_band))


@dataclass(frozen=True, eq=False)
class RunAnalysis:
    """What the report found in a run, and its tracking metrics.

    Attributes
    ----------
    position_column : str
        ``position_true`` when the run has it (finite), else ``position`` (the sensor's).
    error : (n,) array
        e_T = position - desired, output units.
    steps : bool
        The reference is piecewise constant.
    settled : (n,) bool array or None
        Steps: the samples where the reference has been constant for at least the settle time.
    phases : TemperaturePhases or None
        The heating cycle, when the temperature rises.
    fixed_estimates : bool or None
        True for the fixed compensator (the ``--no-adapt`` baseline): as the run records it
        (:attr:`RunEntry.adapted`), else when every estimate column is constant; None when
        the run has no estimate column.
    samples_beyond_limits : int or None
        Samples whose current exceeds the current limits (None: the limits are unknown).
    metrics : dict
        ``rms_tracking_error``, ``max_abs_tracking_error``, ``saturation_fraction`` (share of
        samples with the current at a limit; None when the limits are unknown),
        ``steady_state_band`` (steps: max |e_T| where
        settled, None if nowhere), ``rms_room``, ``rms_heating``, ``rms_cooling`` (heated runs).
    """

    position_column: str
    error: np.ndarray
    steps: bool
    settled: Optional[np.ndarray]
    phases: Optional[TemperaturePhases]
    fixed_estimates: Optional[bool]
    samples_beyond_limits: Optional[int]
    metrics: dict
    #: every estimate column is constant (None: no estimate column); a fixed family's move
    constant_estimates: Optional[bool] = None


def analyse_run(run: RunEntry, current_limits=(-2.0, 2.0), settle_s: float = 1.0) -> RunAnalysis:
    """Tracking metrics of a run from its columns.

    The rms and maximum error and the temperature phases are
    :func:`msmatool.control.tracking.tracking_metrics`'s, on the phases found from the
    temperature column (:func:`~msmatool.control.tracking.temperature_phases`); the
    steady-state band is max |e_T| where the reference has been constant for at least
    ``settle_s`` (:func:`~msmatool.control.tracking.settled_mask`); the saturation fraction is
    the share of samples whose current is at (or beyond) a limit
    (:func:`~msmatool.control.tracking.saturation_fraction`).

    Parameters
    ----------
    run : RunEntry
    current_limits : (low, high) or None
        The run's allowed current (±2 A in the paper), input units; None when they are
        unknown: no saturation fraction (None) and no samples beyond them (None).
    settle_s : float
        s.

    Returns
    -------
    RunAnalysis

    Raises
    ------
    DataError
        ``position_true`` or ``temperature`` has non-finite samples (all-NaN ``position_true``,
        as in a replayed run, counts as absent).
    ConfigError
        Bad current limits or settle time.
    """
    limits = None if current_limits is None else check_current_limits(current_limits)
    check_positive("settle_s", settle_s)
    columns = run.columns
    position_column = "position"
    if "position_true" in columns and not np.all(np.isnan(columns["position_true"])):
        finite_signal(columns["position_true"], f"run {run.name!r}: column 'position_true'")
        position_column = "position_true"
    position = columns[position_column]
    desired = columns["desired"]
    reference = columns["reference"]
    current = columns["input"]

    phases = None
    if "temperature" in columns and not np.all(np.isnan(columns["temperature"])):
        temperature = finite_signal(columns["temperature"],
                                    f"run {run.name!r}: column 'temperature'")
        phases = temperature_phases(run.time, temperature)
    scenario = phases.scenario(run.time) if phases is not None else None
    saturation = saturation_fraction(current, limits) if limits is not None else None
    metrics = tracking_metrics(run.time, desired, position, scenario, saturation,
                               steady_state=False)
    error = tracking_error(desired, position)
    steps = is_step_reference(reference)
    settled = None
    if steps:
        settled = settled_mask(run.time, reference, settle_s)
        metrics["steady_state_band"] = steady_state_band(error, settled)
    estimates = estimate_columns(columns)
    fixed = constant = None
    if estimates:
        constant = all(np.ptp(columns[name]) == 0 for name in estimates
                       if np.all(np.isfinite(columns[name])))
        fixed = constant if run.adapted is None else not run.adapted
    return RunAnalysis(position_column=position_column, error=error, steps=steps,
                       settled=settled, phases=phases, fixed_estimates=fixed,
                       samples_beyond_limits=None if limits is None
                       else samples_beyond_limits(current, limits),
                       metrics=metrics, constant_estimates=constant)
