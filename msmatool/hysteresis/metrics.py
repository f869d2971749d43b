"""Model-error metrics of DESIGN §4, shared by identify, predict, report and the tests."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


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


def fit_metrics(measured, predicted) -> FitMetrics:
    """Compare a prediction with the measurement.

    Parameters
    ----------
    measured, predicted : (n_samples,) arrays, output units

    Returns
    -------
    FitMetrics
    """
    measured = np.asarray(measured, dtype=np.float64)
    predicted = np.asarray(predicted, dtype=np.float64)
    if measured.shape != predicted.shape or measured.ndim != 1 or measured.size == 0:
        raise ValueError(
            f"measured {measured.shape} and predicted {predicted.shape} must be equal, "
            "non-empty 1-D arrays"
        )
    error = measured - predicted
    max_error = float(np.max(np.abs(error)))
    output_range = float(np.max(measured) - np.min(measured))
    peak = float(np.max(np.abs(measured)))
    rms = float(np.sqrt(np.mean(error**2)))
    spread = float(np.linalg.norm(measured - measured.mean()))

    def percent(numerator, denominator):
        return 100.0 * numerator / denominator if denominator > 0 else float("inf")

    return FitMetrics(
        samples=int(measured.size),
        max_error_percent_of_peak=percent(max_error, peak),
        max_error_percent_of_range=percent(max_error, output_range),
        rms_error=rms,
        nrmse_percent=percent(rms, output_range),
        fit_percent=float(100.0 * (1.0 - np.linalg.norm(error) / spread)) if spread > 0 else float("-inf"),
    )
