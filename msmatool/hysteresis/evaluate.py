"""Evaluating a model on a log: warm-up handling and metrics (used by identify and predict)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from msmatool.errors import DataError
from msmatool.hysteresis.lagged import predicted_through_lag
from msmatool.hysteresis.metrics import FitMetrics, fit_metrics
from msmatool.hysteresis.mpim import MPIM
from msmatool.hysteresis.operators import forgetting_sample
from msmatool.warning_texts import warned


def resolve_warmup(time, centred_input, thresholds, warmup_s: Optional[float]):
    """Number of warm-up samples, and a warning (or None).

    ``warmup_s`` None means automatic: up to the sample from which every play has forgotten its
    initial state (:func:`~msmatool.hysteresis.operators.forgetting_sample`); otherwise the
    samples with time - time[0] < warmup_s.
    """
    if warmup_s is None:
        warmup = forgetting_sample(centred_input, thresholds)
        if warmup is None:
            return 0, warned(
                "warmup_never_forgets",
                "the input never swings far enough for the widest play to forget its initial "
                "state; using every sample from the model's initial state")
        return warmup, None
    return warmup_samples(time, warmup_s), None


def warmup_samples(time, warmup_s: float) -> int:
    """Number of samples with time - time[0] < warmup_s (printed times are rounded: a sample
    at warmup_s up to round-off counts as after it)."""
    elapsed = np.asarray(time, dtype=np.float64) - time[0]
    return int(np.searchsorted(elapsed, warmup_s * (1.0 - 1e-12)))


@dataclass(frozen=True, eq=False)
class ModelEvaluation:
    """A model's prediction of a log and the metrics after the warm-up."""

    predicted: np.ndarray
    fit: FitMetrics
    warmup_samples: int
    warmup_s: float
    warning: Optional[str]


def evaluate_model(model: MPIM, time, current, displacement,
                   warmup_s: Optional[float] = None,
                   bandwidth_per_s: Optional[float] = None) -> ModelEvaluation:
    """Predict ``displacement`` from ``current`` and compare after the warm-up.

    Parameters
    ----------
    model : MPIM
    time, current, displacement : (n_samples,) arrays (s, input units, output units)
    warmup_s : float, optional
        Seconds excluded from the metrics; automatic when None (until every play has forgotten
        its initial state, :func:`~msmatool.hysteresis.operators.forgetting_sample`).
    bandwidth_per_s : float, optional
        lambda* of the lag the model was identified through (1/s): the prediction is then the
        model's output through it, restarted at the measured displacement where the
        comparison starts (:func:`~msmatool.hysteresis.lagged.predicted_through_lag`).

    Raises
    ------
    DataError
        When no sample is left after the warm-up, or the measured output is constant there.
    """
    time = np.asarray(time, dtype=np.float64)
    displacement = np.asarray(displacement, dtype=np.float64)
    warmup, warning = resolve_warmup(
        time, np.asarray(current) - model.input_offset, model.play.thresholds, warmup_s
    )
    if warmup >= time.size:
        raise DataError(f"no sample is left after the {warmup_s:g} s warm-up")
    predicted = predicted_displacement(model, time, current, bandwidth_per_s,
                                       measured=displacement, first_scored=warmup)
    if np.ptp(displacement[warmup:]) == 0.0:
        raise DataError(
            "the measured output is constant after the warm-up: the error metrics relative to its "
            "range are undefined"
        )
    return ModelEvaluation(
        predicted=predicted,
        fit=fit_metrics(displacement[warmup:], predicted[warmup:]),
        warmup_samples=warmup,
        warmup_s=float(time[warmup] - time[0]),
        warning=warning,
    )


def predicted_displacement(model, time, current, bandwidth_per_s: Optional[float] = None,
                           temperature_c=None, measured=None, first_scored: int = 0
                           ) -> np.ndarray:
    """The displacement a model predicts for ``current``: its output, through the lag it was
    identified through when ``bandwidth_per_s`` is given, restarted at the measured
    displacement where the comparison starts
    (:func:`~msmatool.hysteresis.lagged.predicted_through_lag`).

    Parameters
    ----------
    model : MPIM or MPIMFamily
    time, current : (n_samples,) arrays, s and input units
    bandwidth_per_s : float, optional
        lambda*, 1/s.
    temperature_c : float or (n_samples,) array, optional
        A family's temperature (°C); None for a single model.
    measured : (n_samples,) array, optional
        The measured displacement (needed with ``bandwidth_per_s``, unless ``first_scored``
        is past the last sample: the lag then runs from rest throughout), output units.
    first_scored : int
        The first sample compared with it (the warm-up's length).
    """
    static = model.predict(current) if temperature_c is None else model.predict(
        current, temperature_c)
    if bandwidth_per_s is None:
        return static
    if measured is None and first_scored < static.size:
        raise ValueError("a prediction through the lag needs the measured displacement")
    return predicted_through_lag(time, static, bandwidth_per_s, measured, first_scored)
