"""Evaluating a model on a log: warm-up handling and metrics (used by identify and predict)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from msmatool.errors import DataError
from msmatool.hysteresis.metrics import FitMetrics, fit_metrics
from msmatool.hysteresis.mpim import MPIM
from msmatool.hysteresis.operators import play_bank


def warmup_until_forgotten(centred_input, thresholds) -> Optional[int]:
    """First sample from which every play's output no longer depends on its initial state.

    The play is monotone in its state and every state lies in [x_0 - r, x_0 + r] after the first
    sample, so running the bank from both ends of that interval and finding where they meet
    bounds the effect of any initial state. Returns None when they never meet.
    """
    thresholds = np.asarray(thresholds, dtype=np.float64)
    centred_input = np.asarray(centred_input, dtype=np.float64)
    first = centred_input[0]
    low, _ = play_bank(centred_input, thresholds, first - thresholds)
    high, _ = play_bank(centred_input, thresholds, first + thresholds)
    met = np.all(low == high, axis=1)
    if not met.any():
        return None
    return int(np.argmax(met))


def resolve_warmup(time, centred_input, thresholds, warmup_s: Optional[float]):
    """Number of warm-up samples, and a warning (or None).

    ``warmup_s`` None means automatic (:func:`warmup_until_forgotten`); otherwise the samples
    with time - time[0] < warmup_s.
    """
    if warmup_s is None:
        warmup = warmup_until_forgotten(centred_input, thresholds)
        if warmup is None:
            return 0, (
                "the input never swings far enough for the widest play to forget its initial "
                "state; using every sample from the model's initial state"
            )
        return warmup, None
    elapsed = np.asarray(time, dtype=np.float64) - time[0]
    return int(np.searchsorted(elapsed, warmup_s * (1.0 - 1e-12))), None


@dataclass(frozen=True, eq=False)
class ModelEvaluation:
    """A model's prediction of a log and the metrics after the warm-up."""

    predicted: np.ndarray
    fit: FitMetrics
    warmup_samples: int
    warmup_s: float
    warning: Optional[str]


def evaluate_model(model: MPIM, time, current, displacement,
                   warmup_s: Optional[float] = None) -> ModelEvaluation:
    """Predict ``displacement`` from ``current`` and compare after the warm-up.

    Parameters
    ----------
    model : MPIM
    time, current, displacement : (n_samples,) arrays (s, input units, output units)
    warmup_s : float, optional
        Seconds excluded from the metrics; automatic when None.

    Raises
    ------
    DataError
        When no sample is left after the warm-up.
    """
    time = np.asarray(time, dtype=np.float64)
    displacement = np.asarray(displacement, dtype=np.float64)
    predicted = model.predict(current)
    warmup, warning = resolve_warmup(
        time, np.asarray(current) - model.input_offset, model.play.thresholds, warmup_s
    )
    if warmup >= time.size:
        raise DataError(f"no sample is left after the {warmup_s:g} s warm-up")
    return ModelEvaluation(
        predicted=predicted,
        fit=fit_metrics(displacement[warmup:], predicted[warmup:]),
        warmup_samples=warmup,
        warmup_s=float(time[warmup] - time[0]),
        warning=warning,
    )
