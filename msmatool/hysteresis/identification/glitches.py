"""Sensor glitches: the samples whose residual lies beyond GLITCH_SCALES robust scales.

Found after the fit and reported in the fit block (sample, time, measured value, residual);
the fit keeps them (``loss = "huber"`` weighs them down).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from msmatool.hysteresis.metrics import residuals_beyond
from msmatool.hysteresis.output_error import robust_scale
from msmatool.warning_texts import warned

#: residuals beyond this many robust scales are reported as glitches
GLITCH_SCALES = 8.0
#: glitches listed by sample in the fit block (all are counted)
_GLITCHES_LISTED = 20


@dataclass(frozen=True)
class Glitches:
    """Samples whose residual (measured - predicted) exceeds ``GLITCH_SCALES`` robust scales.

    Attributes
    ----------
    robust_scale : float
        1.4826 MAD of the residuals after the warm-up, output units.
    threshold : float
        GLITCH_SCALES robust scales, output units.
    count : int
    samples : tuple of (sample, time_s, measured, residual)
        The first glitches, at most 20 (sample: 0-based index in the log).
    """

    robust_scale: float
    threshold: float
    count: int
    samples: tuple

    def to_dict(self) -> dict:
        return {
            "robust_scale": self.robust_scale, "threshold": self.threshold, "count": self.count,
            "samples": [{"sample": int(k), "time_s": float(t), "measured": float(x),
                         "residual": float(r)} for k, t, x, r in self.samples],
        }

    def message(self, units: str = "") -> Optional[str]:
        """One line naming the glitches, or None when there are none."""
        if self.count == 0:
            return None
        unit = f" {units}" if units else ""
        shown = ", ".join(f"t = {t:g} s (measured {x:.6g}, residual {r:+.3g})"
                          for _, t, x, r in self.samples[:5])
        more = f" and {self.count - 5} more" if self.count > 5 else ""
        return warned("glitches", f"{self.count} sample(s) lie beyond {GLITCH_SCALES:g} "
                      f"robust scales ({self.threshold:.3g}{unit}) of the model, sensor "
                      f"glitches? {shown}{more}")


#: the least robust scale of the residuals, as a fraction of the output's range
GLITCH_SCALE_FLOOR = 1e-9


def find_glitches(time, measured, predicted, start: int = 0,
                  scale_rows: Optional[slice] = None) -> Glitches:
    """The samples from ``start`` on whose residual (measured - predicted) lies more than
    GLITCH_SCALES robust scales from the residuals' median (the scale floored at
    GLITCH_SCALE_FLOOR of the output's range, so that round-off is never a glitch).

    Parameters
    ----------
    time, measured, predicted : (n,) arrays (s, output units)
    start : int
        The first sample compared (e.g. after the warm-up); sample indices refer to the arrays.
    scale_rows : slice, optional
        The samples the median and robust scale are estimated on (default all from
        ``start``): an evenly spaced subsample of a long log estimates them as well, at a
        fraction of the cost of the medians.
    """
    measured = np.asarray(measured, dtype=np.float64)
    predicted = np.asarray(predicted, dtype=np.float64)
    rows = slice(start, None) if scale_rows is None else scale_rows
    sample = measured[rows] - predicted[rows]
    # round-off is not a glitch: the scale is floored at a part in 1e9 of the output's range
    # (noise-free data from a known model leaves residuals of 1e-13 of it)
    floor = GLITCH_SCALE_FLOOR * float(np.ptp(measured[start:])) if measured.size > start else 0.0
    scale = max(robust_scale(sample), floor)
    centre = float(np.median(sample))
    threshold = GLITCH_SCALES * scale
    if scale == 0.0:
        count, listed = 0, np.zeros(0, dtype=np.int64)
    else:
        count, listed = residuals_beyond(measured, predicted, start, centre, threshold,
                                         _GLITCHES_LISTED)
    return Glitches(
        robust_scale=scale, threshold=threshold, count=count,
        samples=tuple((int(k), float(time[k]), float(measured[k]),
                       float(measured[k] - predicted[k])) for k in listed),
    )
