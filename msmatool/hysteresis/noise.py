"""How much of a fit's residual is sensor noise: what a plant built from the model adds back.

The residual e = x − x̂ of an identified model holds the model's error, which is slow (it
follows the input), and the sensor's noise, which is white. A first difference is a high-pass
filter that keeps the second and nearly removes the first: for white noise of rms s,
Δe_k = n_k − n_{k−1} has rms √2 s. A robust scale (the median absolute deviation) keeps the
occasional glitch or fast transient from inflating the estimate.
"""

from __future__ import annotations

import numpy as np

#: MAD → standard deviation for normally distributed values
_MAD_TO_SIGMA = 1.482602218505602


def sensor_noise_rms(measured, predicted) -> float:
    """The rms of the white part of ``measured − predicted`` (output units).

    Parameters
    ----------
    measured, predicted : (n,) arrays
        The log's output and the model's prediction over the samples the fit was scored on.

    Returns
    -------
    float
        1.4826 · median|Δe − median Δe| / √2; 0.0 for fewer than three samples.
    """
    residual = np.asarray(measured, dtype=np.float64) - np.asarray(predicted, dtype=np.float64)
    if residual.size < 3:
        return 0.0
    step = np.diff(residual)
    deviation = np.abs(step - np.median(step))
    return float(_MAD_TO_SIGMA * np.median(deviation) / np.sqrt(2.0))
