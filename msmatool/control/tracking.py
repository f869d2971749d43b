"""Tracking metrics of a run, computed in this one place for the simulation, replay and report.

The tracking error is e_T = x − x_D (output units, µm in the paper): the position x (the true
position of a simulated run, else the measured one) minus the desired position x_D the
controller's reference model produced at that sample. Its metrics:

- ``rms_tracking_error`` and ``max_abs_tracking_error`` over the run
  (:func:`tracking_summary`, with the ``saturation_fraction``, the share of samples with the
  current at a limit: :func:`saturation_fraction`);
- ``steady_state_band``: max |e_T| over the steady-state samples (:func:`steady_state_band`),
  those of a steps scenario's settled windows or, for a recorded run, where the reference has
  been constant for a settle time (:func:`settled_mask`, on a reference
  :func:`is_step_reference` finds piecewise constant);
- ``rms_room``, ``rms_heating``, ``rms_cooling``: the rms of e_T in each temperature phase
  (:func:`phase_rms`), of a heating scenario or found in a run's temperature column
  (:func:`temperature_phases`).

:func:`tracking_metrics` puts these together for a run and its scenario.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Optional

import numpy as np

from msmatool.control.scenarios import Scenario
from msmatool.errors import ConfigError

__all__ = [
    "TemperaturePhases",
    "current_at_limits",
    "is_step_reference",
    "phase_rms",
    "root_mean_square",
    "samples_beyond_limits",
    "saturation_fraction",
    "settled_mask",
    "steady_state_band",
    "temperature_phases",
    "tracking_error",
    "tracking_metrics",
    "tracking_summary",
]

#: relative tolerance (of the current range) of "at a current limit"
LIMIT_TOLERANCE = 1e-9


def tracking_error(desired, position) -> np.ndarray:
    """The tracking error e_T = x − x_D.

    Parameters
    ----------
    desired : (n,) array
        x_D, output units.
    position : (n,) array
        x, output units.

    Returns
    -------
    (n,) float array
        Output units; ±inf where the two are further apart than double precision holds
        (positions near ±1.8e308), which the metrics pass on and the workflows refuse as
        non-finite.
    """
    with np.errstate(over="ignore"):  # inf, then refused by the callers (see above)
        return np.asarray(position, dtype=np.float64) - np.asarray(desired, dtype=np.float64)


#: largest magnitude whose square, summed over 1e8 samples, stays below 1.8e308
PLAIN_RMS_LIMIT = 1e150


def root_mean_square(values) -> float:
    """sqrt(mean(values**2)), computed so that it cannot overflow.

    For magnitudes between 1/:data:`PLAIN_RMS_LIMIT` and :data:`PLAIN_RMS_LIMIT` the squares
    (and their sum over any run's samples) neither overflow nor underflow and the plain formula
    is used; beyond, the values are divided by their largest magnitude before they are
    squared, so every finite input gives a finite result (squaring 1e200 directly would
    overflow, squaring 1e-200 would give 0).

    Parameters
    ----------
    values : (n,) array, n >= 1
        Any unit.

    Returns
    -------
    float
        The same unit; 0 for all zeros, inf (or NaN) when a value is.
    """
    values = np.asarray(values, dtype=np.float64)
    peak = float(np.max(np.abs(values)))
    if 1.0 / PLAIN_RMS_LIMIT < peak < PLAIN_RMS_LIMIT:
        return float(np.sqrt(np.mean(values**2)))
    if peak == 0.0 or not math.isfinite(peak):
        return peak
    scaled = values / peak
    return peak * math.sqrt(float(np.dot(scaled, scaled)) / scaled.size)


def tracking_summary(error, saturation_fraction: Optional[float]) -> dict:
    """The metrics every run has: rms and max |e_T|, and the share of saturated samples.

    Parameters
    ----------
    error : (n,) array
        e_T = x − x_D, output units (:func:`tracking_error`).
    saturation_fraction : float or None
        Share of the samples with the current at a limit, in [0, 1]; None where the limits
        are unknown.

    Returns
    -------
    dict
        ``rms_tracking_error`` and ``max_abs_tracking_error`` (output units) and
        ``saturation_fraction``, in this order.
    """
    error = np.asarray(error)
    return {
        "rms_tracking_error": root_mean_square(error),
        "max_abs_tracking_error": float(np.max(np.abs(error))),
        "saturation_fraction": (None if saturation_fraction is None
                                else float(saturation_fraction)),
    }


def steady_state_band(error, steady) -> Optional[float]:
    """max |e_T| over the steady-state samples.

    Parameters
    ----------
    error : (n,) array
        e_T, output units.
    steady : (n,) bool array
        The steady-state samples (:meth:`Scenario.steady_state_mask
        <msmatool.control.scenarios.Scenario.steady_state_mask>` or :func:`settled_mask`).

    Returns
    -------
    float or None
        Output units; None when no sample is steady.
    """
    steady = np.asarray(steady, dtype=bool)
    return float(np.max(np.abs(np.asarray(error)[steady]))) if steady.any() else None


def phase_rms(error, phase_masks: Mapping) -> dict:
    """The rms of e_T in each temperature phase.

    Parameters
    ----------
    error : (n,) array
        e_T, output units.
    phase_masks : mapping phase name -> (n,) bool array
        E.g. :meth:`Scenario.phase_masks <msmatool.control.scenarios.Scenario.phase_masks>`
        (``room``, ``heating``, ``cooling``).

    Returns
    -------
    dict
        ``rms_<phase>`` (output units) in the order of ``phase_masks``; None for a phase
        without samples.
    """
    error = np.asarray(error)
    return {f"rms_{phase}": (root_mean_square(error[mask]) if mask.any() else None)
            for phase, mask in phase_masks.items()}


def tracking_metrics(time, desired, position, scenario: Optional[Scenario],
                     saturation_fraction: Optional[float], steady_state: bool = True) -> dict:
    """Tracking metrics of a run, e_T = x − x_D.

    Parameters
    ----------
    time : (n,) array
        Sample times, s.
    desired : (n,) array
        x_D, output units.
    position : (n,) array
        x, output units (the true position of a simulated run).
    scenario : Scenario or None
        Its steady-state windows and temperature phases, where it has them.
    saturation_fraction : float or None
        Share of the samples with the current at a limit, in [0, 1]; None where the limits
        are unknown.
    steady_state : bool
        Compute the ``steady_state_band`` of a steps scenario (False when the run's reference
        is not the scenario's).

    Returns
    -------
    dict
        :func:`tracking_summary`'s three metrics; then ``steady_state_band`` for a steps
        scenario with ``steady_state`` (max |e_T| after each step has settled, None if no
        sample has); then ``rms_room``, ``rms_heating``, ``rms_cooling`` where the scenario
        heats (:func:`phase_rms`). Errors in output units.
    """
    error = tracking_error(desired, position)
    metrics = tracking_summary(error, saturation_fraction)
    if steady_state and scenario is not None and scenario.kind == "steps":
        metrics["steady_state_band"] = steady_state_band(error, scenario.steady_state_mask(time))
    if scenario is not None and scenario.has_temperature_phases:
        metrics.update(phase_rms(error, scenario.phase_masks(time)))
    return metrics


# --------------------------------------------------------------------------- current limits


def _limits(limits) -> tuple:
    low, high = (float(value) for value in limits)
    if not low < high:
        raise ConfigError(f"current limits must have low < high, got ({low}, {high})")
    return low, high


def current_at_limits(current, limits) -> np.ndarray:
    """Samples whose current is at (or beyond) a limit.

    Parameters
    ----------
    current : (n,) array
        Input units (A).
    limits : (low, high)
        The allowed current, input units; "at" within :data:`LIMIT_TOLERANCE` of high - low.

    Returns
    -------
    (n,) bool array
    """
    low, high = _limits(limits)
    current = np.asarray(current)
    tolerance = LIMIT_TOLERANCE * (high - low)
    return (current <= low + tolerance) | (current >= high - tolerance)


def saturation_fraction(current, limits) -> float:
    """Share of the samples whose current is at (or beyond) a limit (:func:`current_at_limits`).

    Parameters
    ----------
    current : (n,) array
        Input units.
    limits : (low, high)
        Input units.

    Returns
    -------
    float
        In [0, 1].
    """
    return float(np.mean(current_at_limits(current, limits)))


def samples_beyond_limits(current, limits) -> int:
    """How many samples' current exceeds the limits (by more than the tolerance of
    :func:`current_at_limits`): a controller keeps its current within them.

    Parameters
    ----------
    current : (n,) array
        Input units.
    limits : (low, high)
        Input units.

    Returns
    -------
    int
    """
    low, high = _limits(limits)
    current = np.asarray(current)
    tolerance = LIMIT_TOLERANCE * (high - low)
    return int(np.count_nonzero((current < low - tolerance) | (current > high + tolerance)))


# --------------------------------------------------------------------------- a recorded run


def is_step_reference(reference) -> bool:
    """True when the reference is piecewise constant: most samples equal the previous one.

    Parameters
    ----------
    reference : (n,) array
        Output units.

    Returns
    -------
    bool
    """
    reference = np.asarray(reference)
    if reference.size < 2:
        return False
    return bool(np.mean(reference[1:] == reference[:-1]) > 0.5)


def settled_mask(time, reference, settle_s: float = 1.0) -> np.ndarray:
    """Samples where the reference has been constant for at least ``settle_s``.

    The first level counts from the first sample.

    Parameters
    ----------
    time : (n,) array
        s.
    reference : (n,) array
        Output units.
    settle_s : float
        s.

    Returns
    -------
    (n,) bool array
    """
    time = np.asarray(time, dtype=np.float64)
    reference = np.asarray(reference)
    changes = np.flatnonzero(reference[1:] != reference[:-1]) + 1
    starts = np.concatenate([[0], changes])
    level = np.searchsorted(changes, np.arange(time.size), side="right")
    since = time - time[starts[level]]
    return since >= settle_s - 1e-9 * max(1.0, abs(settle_s))


@dataclass(frozen=True)
class TemperaturePhases:
    """The heating cycle of a run, found from its temperature column.

    Attributes
    ----------
    room_c : float
        The starting temperature, °C.
    peak_c : float
        °C.
    heating_start_s : float
        The last sample at the starting temperature before it rises, s.
    heating_end_s : float
        The first sample at the maximum temperature, s.
    cooling_end_s : float
        The first sample back at the starting temperature after the maximum, s (one step
        after the last sample where the record ends within its last step of it); the last
        sample of the record when the temperature does not get back to it
        (``cooling_end_reached`` False).
    cooling_end_reached : bool
    """

    room_c: float
    peak_c: float
    heating_start_s: float
    heating_end_s: float
    cooling_end_s: float
    cooling_end_reached: bool

    def instants(self) -> list:
        """(time in s, name) of the three instants, for the figures."""
        end = "cooling end" if self.cooling_end_reached else "end of record"
        return [(self.heating_start_s, "heating start"), (self.heating_end_s, "heating end"),
                (self.cooling_end_s, end)]

    def scenario(self, time) -> Scenario:
        """The phases as a :class:`~msmatool.control.scenarios.Scenario` (room before the
        heating start, heating until its end, cooling until the cooling end, which includes the
        last sample when the cooling end is the end of the record), for
        :func:`tracking_metrics`.

        Parameters
        ----------
        time : (n,) array
            The run's sample times, s (at least two).

        Returns
        -------
        Scenario
        """
        time = np.asarray(time)
        cooling_end = self.cooling_end_s
        if not self.cooling_end_reached:
            cooling_end = float(time[-1] + (time[-1] - time[-2]))
        return Scenario(kind="sines", duration_s=float(time[-1] - time[0]) or 1.0,
                        room_temperature_c=self.room_c, peak_temperature_c=self.peak_c,
                        heating_start_s=self.heating_start_s, heating_end_s=self.heating_end_s,
                        cooling_end_s=cooling_end)


def temperature_phases(time, temperature) -> Optional[TemperaturePhases]:
    """The heating start, heating end and cooling end of a run, or None if it is not heated.

    The tolerance on "at the starting temperature" is three times the noise (a robust estimate
    from the median absolute deviation of the second differences, which ramps leave at zero),
    so a noise-free record gives the exact instants and a noisy one is not fooled by its noise
    (and a floor of 1e-9 of the temperature's magnitude, for round-off). The run is
    heated when the maximum exceeds the start by more than ten tolerances. The heating start is
    the last sample within the tolerance of the start before the temperature first reaches half
    its rise; the heating end the first sample within the tolerance of the maximum; the cooling
    end the first sample back within the tolerance of the start after the temperature has come
    down through half its rise (or the sample after the last, where the last step down is at
    least what is left to the start), else the last sample.

    Parameters
    ----------
    time : (n,) array
        s.
    temperature : (n,) array
        °C.

    Returns
    -------
    TemperaturePhases or None
    """
    time = np.asarray(time, dtype=np.float64)
    temperature = np.asarray(temperature, dtype=np.float64)
    if temperature.size < 3:
        return None
    # second differences: zero on linear ramps, sqrt(6) sigma for white noise
    curvature = np.diff(temperature, 2)
    noise = 1.4826 * float(np.median(np.abs(curvature - np.median(curvature)))) / math.sqrt(6.0)
    start = float(temperature[0])
    peak = float(temperature.max())
    tolerance = max(3.0 * noise, 1e-9 * max(1.0, abs(start), abs(peak)))
    rise = peak - start
    if not rise > 10.0 * tolerance:
        return None
    half = start + 0.5 * rise
    first_half = int(np.argmax(temperature >= half))
    near_start = np.flatnonzero(temperature[:first_half] <= start + tolerance)
    heating_start = int(near_start[-1]) if near_start.size else 0
    heating_end = int(np.argmax(temperature >= peak - tolerance))
    after = temperature[heating_end:]
    down = np.flatnonzero(after <= half)
    reached = False
    cooling_end = time.size - 1
    cooling_end_s = None
    if down.size:
        back = np.flatnonzero(after[down[0]:] <= start + tolerance)
        if back.size:
            reached = True
            cooling_end = heating_end + int(down[0]) + int(back[0])
        elif temperature[-1] - start <= temperature[-2] - temperature[-1] + tolerance:
            # a record that ends one sample short of the start (a cooling ramp recorded one
            # step in k ends at 22.0025 °C): the next sample is back, that is the cooling end
            reached = True
            cooling_end_s = float(time[-1] + (time[-1] - time[-2]))
    return TemperaturePhases(
        room_c=start, peak_c=peak, heating_start_s=float(time[heating_start]),
        heating_end_s=float(time[heating_end]),
        cooling_end_s=float(time[cooling_end]) if cooling_end_s is None else cooling_end_s,
        cooling_end_reached=reached,
    )
