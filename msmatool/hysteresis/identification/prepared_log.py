"""One log as an identification holds it: signals checked, then normalized; warm-up; rows.

:func:`checked_log` refuses what cannot be identified from (unequal lengths, samples not
finite, a time that does not increase) in one compiled pass (:func:`scan_log`); the
:class:`~msmatool.hysteresis.identification.prepared_problem.PreparedProblem` then sets each
log's normalized signals, warm-up and fitted rows.
"""

from __future__ import annotations

import numpy as np

from msmatool.errors import DataError
from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.lagged import predicted_through_lag, quasi_static_output


@kernel(nogil=True)
def scan_log(time, current, displacement):
    """One pass over a log: the first non-finite sample of each signal (-1 if none), the
    first sample whose time does not increase (-1 if none), and the current's min and max."""
    bad = np.full(3, -1, dtype=np.int64)
    not_increasing = -1
    low = np.inf
    high = -np.inf
    for k in range(time.shape[0]):
        if bad[0] < 0 and not np.isfinite(time[k]):
            bad[0] = k
        if bad[1] < 0 and not np.isfinite(current[k]):
            bad[1] = k
        if bad[2] < 0 and not np.isfinite(displacement[k]):
            bad[2] = k
        if not_increasing < 0 and k > 0 and not time[k] > time[k - 1]:
            not_increasing = k
        low = min(low, current[k])
        high = max(high, current[k])
    return bad, not_increasing, low, high


def log_name(index: int, count: int) -> str:
    """What the messages call log ``index`` of ``count``."""
    return "the log" if count == 1 else f"log {index + 1}"


class PreparedLog:
    """One log inside a prepared problem: its checked signals, then (set by the problem) its
    normalized signals, warm-up and fitted rows."""

    def __init__(self, name, time, current, displacement, current_min, current_max):
        self.name = name
        self.time, self.current, self.displacement = time, current, displacement
        #: what the metrics score: the displacement as measured (``displacement`` is what the
        #: model is fitted to, the quasi-static output when there is a lag)
        self.measured = displacement
        self.bandwidth_per_s = None
        self.n = current.size
        self.current_min, self.current_max = current_min, current_max
        self.normalized_input = self.normalized_output = None
        self.warmup = 0
        self.fine_rows = slice(0, self.n)

    @property
    def fitted_end(self) -> int:
        """The fitted rows end before this sample: through a lag the last sample has no
        successor to say where the lag was heading, so it is scored but not fitted."""
        return self.n if self.bandwidth_per_s is None else self.n - 1

    @property
    def fitted_input(self) -> np.ndarray:
        """The normalized input up to the last fitted row (the plays there need no more)."""
        if self.fitted_end == self.n:
            return self.normalized_input
        return self.normalized_input[:self.fitted_end]

    def through_lag(self, static_output: np.ndarray) -> np.ndarray:
        """The model's output over this log as the displacement it predicts: through the lag
        when there is one (restarted at the measured displacement where the scoring starts,
        after the warm-up), else unchanged."""
        if self.bandwidth_per_s is None:
            return static_output
        return predicted_through_lag(self.time, static_output, self.bandwidth_per_s,
                                     self.measured, self.warmup)

    def fit_to_quasi_static(self, bandwidth_per_s: float):
        """Fit the model to the lag's input from now on (the measured values kept); refuses a
        lag so slow against the sampling that its input is beyond double precision."""
        # the lag's input divides by 1 - exp(-lambda* dt): zero once lambda* dt underflows
        slowest = bandwidth_per_s * float(np.min(np.diff(self.time))) if self.n > 1 else 1.0
        quasi_static = (quasi_static_output(self.time, self.measured, bandwidth_per_s)
                        if slowest > 0.0 else None)
        if quasi_static is None or not np.all(np.isfinite(quasi_static)):
            prefix = "" if self.name == "the log" else f"{self.name}: "
            raise DataError(f"{prefix}lambda* = {bandwidth_per_s:.4g} 1/s is too slow for the "
                            "sampling: the quasi-static output the model would be fitted to "
                            "(the displacement divided by 1 - exp(-lambda* dt)) is beyond "
                            "double precision; no lag this slow can be identified")
        self.bandwidth_per_s = bandwidth_per_s
        self.displacement = quasi_static


def checked_log(time, current, displacement, name: str) -> PreparedLog:
    """A log's signals as contiguous float arrays, refused if empty, of unequal lengths, not
    finite or with time not increasing (``name`` prefixes the message for several logs)."""
    prefix = "" if name == "the log" else f"{name}: "
    time, current, displacement = (np.ascontiguousarray(np.asarray(signal, dtype=np.float64))
                                   for signal in (time, current, displacement))
    if not (time.shape == current.shape == displacement.shape) or current.ndim != 1:
        raise DataError(f"{prefix}time, current and displacement must be 1-D arrays of the "
                        "same length")
    if current.size == 0:
        raise DataError(f"{name} is empty")
    bad, not_increasing, current_min, current_max = scan_log(time, current, displacement)
    for signal_name, signal, index in zip(("time", "current", "displacement"),
                                          (time, current, displacement), bad):
        if index >= 0:
            raise DataError(f"{prefix}the {signal_name} is not finite at sample {index} "
                            f"({signal[index]})")
    if not_increasing >= 0:
        raise DataError(f"{prefix}time does not increase at sample {not_increasing}")
    return PreparedLog(name, time, current, displacement, float(current_min), float(current_max))


def median_step(logs) -> float:
    """The median sampling step of checked logs (:class:`PreparedLog`), s: the step a lag's time
    constant is counted in."""
    return float(np.median(np.concatenate([np.diff(log.time) for log in logs])))
