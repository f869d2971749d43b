"""Model-error metrics of docs/design.md §4, shared by identify, predict, report and the tests."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from msmatool.hysteresis._jit import kernel, readonly


@dataclass(frozen=True)
class FitMetrics:
    """How well a predicted signal matches a measured one (both in output units).

    Attributes
    ----------
    samples : int
        Number of samples compared (after any warm-up).
    max_error_percent_of_peak : float
        100 max|x - x_hat| / max|x| (the paper's "percent model error").
    max_error_percent_of_range : float
        100 max|x - x_hat| / (max x - min x), independent of the output's offset.
    rms_error : float
        Root-mean-square error, output units.
    nrmse_percent : float
        100 rms / (max x - min x).
    fit_percent : float
        100 (1 - ||x - x_hat|| / ||x - mean x||), MATLAB ``compare``'s convention.
    """

    samples: int
    max_error_percent_of_peak: float
    max_error_percent_of_range: float
    rms_error: float
    nrmse_percent: float
    fit_percent: float

    def to_dict(self) -> dict:
        return asdict(self)


@kernel(nogil=True)
def _summary_kernel(measured, predicted):
    """max|e|, sum e^2, min x, max x, max|x| in one pass, then sum (x - mean x)^2 (a second
    pass: no cancellation however large the offset)."""
    n = measured.shape[0]
    max_error = 0.0
    error_squares = 0.0
    low = measured[0]
    high = measured[0]
    peak = 0.0
    total = 0.0
    for k in range(n):
        x = measured[k]
        e = x - predicted[k]
        if abs(e) > max_error:
            max_error = abs(e)
        error_squares += e * e
        low = min(low, x)
        high = max(high, x)
        peak = max(peak, abs(x))
        total += x
    mean = total / n
    spread_squares = 0.0
    for k in range(n):
        d = measured[k] - mean
        spread_squares += d * d
    return max_error, error_squares, low, high, peak, spread_squares


@kernel(nogil=True)
def _beyond_kernel(measured, predicted, start, centre, threshold, listed):
    count = 0
    for k in range(start, measured.shape[0]):
        if abs(measured[k] - predicted[k] - centre) > threshold:
            if count < listed.shape[0]:
                listed[count] = k
            count += 1
    return count


def residuals_beyond(measured, predicted, start: int, centre: float, threshold: float,
                     limit: int):
    """Samples k >= start with |measured_k - predicted_k - centre| > threshold.

    Returns
    -------
    count : int
    first : (min(count, limit),) int array, the first such samples
    """
    measured = np.ascontiguousarray(measured, dtype=np.float64)
    predicted = np.ascontiguousarray(predicted, dtype=np.float64)
    listed = np.empty(limit, dtype=np.int64)
    count = _beyond_kernel(measured, predicted, int(start), float(centre), float(threshold),
                           listed)
    return int(count), listed[: min(count, limit)]


def fit_metrics(measured, predicted) -> FitMetrics:
    """Compare a prediction with the measurement.

    Parameters
    ----------
    measured, predicted : (n_samples,) arrays, output units

    Returns
    -------
    FitMetrics
    """
    measured = np.ascontiguousarray(measured, dtype=np.float64)
    predicted = np.ascontiguousarray(predicted, dtype=np.float64)
    if measured.shape != predicted.shape or measured.ndim != 1 or measured.size == 0:
        raise ValueError(
            f"measured {measured.shape} and predicted {predicted.shape} must be equal, "
            "non-empty 1-D arrays"
        )
    max_error, error_squares, low, high, peak, spread_squares = _summary_kernel(
        readonly(measured), readonly(predicted))
    output_range = high - low
    rms = float(np.sqrt(error_squares / measured.size))
    spread = float(np.sqrt(spread_squares))
    error_norm = float(np.sqrt(error_squares))

    def percent(numerator, denominator):
        return 100.0 * numerator / denominator if denominator > 0 else float("inf")

    return FitMetrics(
        samples=int(measured.size),
        max_error_percent_of_peak=percent(max_error, peak),
        max_error_percent_of_range=percent(max_error, output_range),
        rms_error=rms,
        nrmse_percent=percent(rms, output_range),
        fit_percent=float(100.0 * (1.0 - error_norm / spread)) if spread > 0 else float("-inf"),
    )
