"""Identification through the actuator's first-order lag (docs/design.md §4.11).

The plant msmatool simulates and controls (docs/design.md §5) is an MPIM followed by a
first-order lag,

    u_2 = Gamma[i] + sigma,        x_{k+1} = d_k x_k + (1 - d_k) u_2,k,   d_k = exp(-lambda* dt_k)

(the exact discretization for a zero-order-held u_2, dt_k = t_{k+1} - t_k). A log whose sensor
lags the command, or whose actuator does, shows that lag as extra hysteresis: a static MPIM
fitted to it widens its loops to imitate the delay, and the widening depends on how fast each
run was driven. Given lambda*, the lag is inverted exactly,

    u_2,k = (x_{k+1} - d_k x_k) / (1 - d_k)      (k < n - 1;  u_2,n-1 = x_n-1),

and the MPIM is identified on (i, u_2) by the usual QP and refinement: the model is then the
actuator's *quasi-static* characteristic, and the displacement it predicts is that
characteristic's output through the lag, restarted at the measured displacement where the
comparison starts (:func:`predicted_through_lag`), which is what every metric scores. The
inversion is a difference, so it amplifies the sensor noise by sqrt(1 + d^2) / (1 - d)
(:func:`noise_gain`); least squares stays unbiased under it.

lambda* may be given (e.g. from ``msmatool dynamics`` on a step log) or searched
(:func:`search_bandwidth`): a log-spaced grid over time constants from a third of a sample to
a hundred samples, then a golden-section search on log(lambda*) around the grid's best, each
candidate a whole identification scored by its output error on the measured displacement. The
lambda* found is the one that explains the log best together with the model's loops, a fit
parameter: where the model cannot take the actuator's hysteresis exactly, part of it goes into
the lag, and it may differ from the bandwidth a step response shows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from msmatool.errors import ConfigError
from msmatool.hysteresis._jit import kernel

#: the searched lambda* dt: from a time constant of 100 samples to one of a third of a sample
#: (d = 0.05: the lag is then nearly a one-sample delay)
SEARCH_LAMBDA_DT = (0.01, 3.0)
#: grid points of the search's first stage (log-spaced over SEARCH_LAMBDA_DT)
SEARCH_GRID_POINTS = 12
#: the golden-section stage stops when its bracket is narrower than this factor
SEARCH_RELATIVE_WIDTH = 1.002
_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)


def check_bandwidth(bandwidth_per_s, name: str = "bandwidth_per_s") -> float:
    """``bandwidth_per_s`` as a float, refused unless finite and > 0 (1/s)."""
    if isinstance(bandwidth_per_s, bool) or not isinstance(bandwidth_per_s, (int, float)) \
            or not math.isfinite(bandwidth_per_s) or not bandwidth_per_s > 0:
        raise ConfigError(f"{name} must be a finite number > 0 (1/s), got {bandwidth_per_s!r}")
    return float(bandwidth_per_s)


def quasi_static_output(time, displacement, bandwidth_per_s: float) -> np.ndarray:
    """u_2: the lag's input that gives ``displacement`` (the lag inverted exactly).

    Parameters
    ----------
    time : (n,) array, s, strictly increasing
    displacement : (n,) array, output units
    bandwidth_per_s : float
        lambda* > 0, 1/s.

    Returns
    -------
    (n,) array
        u_2,k = (x_{k+1} - d_k x_k) / (1 - d_k); the last sample, which has no successor, is
        taken at rest (u_2 = x).
    """
    time = np.ascontiguousarray(time, dtype=np.float64)
    displacement = np.ascontiguousarray(displacement, dtype=np.float64)
    out = np.empty(displacement.size)
    _quasi_static_into(time, displacement, float(bandwidth_per_s), out)
    return out


def through_lag(time, static_output, bandwidth_per_s: float,
                start: Optional[float] = None) -> np.ndarray:
    """x: ``static_output`` (u_2) through the first-order lag, zero-order held.

    Parameters
    ----------
    time : (n,) array, s, strictly increasing
    static_output : (n,) array, output units
    bandwidth_per_s : float
        lambda* > 0, 1/s.
    start : float, optional
        x_0; default u_2,0 (the actuator at rest at the first sample).

    Returns
    -------
    (n,) array
        x_0 = start, x_{k+1} = d_k x_k + (1 - d_k) u_2,k.
    """
    time = np.ascontiguousarray(time, dtype=np.float64)
    static_output = np.ascontiguousarray(static_output, dtype=np.float64)
    out = np.empty(static_output.size)
    if static_output.size:
        first = static_output[0] if start is None else float(start)
        _lag_into(time, static_output, float(bandwidth_per_s), first, out)
    return out


def predicted_through_lag(time, static_output, bandwidth_per_s: float, measured,
                          first_scored: int) -> np.ndarray:
    """The displacement a model identified through the lag predicts over a log whose samples
    from ``first_scored`` on are compared with ``measured``.

    The lag's state is the displacement itself. Over a warm-up the model's output is not yet
    the actuator's (its plays' initial state is unknown, and the input may leave the range the
    model was fitted on), and a lag run through it would carry that error past the warm-up; so
    the lag starts again at the first scored sample, from the displacement measured there
    (which that sample then matches: the metrics count one sample without error). Before it,
    the lag runs from rest at the first sample.

    Parameters
    ----------
    time, static_output, measured : (n,) arrays (s, output units, output units)
    bandwidth_per_s : float
        lambda*, 1/s.
    first_scored : int
        Index of the first sample compared (the warm-up's length), 0 <= first_scored <= n.
    """
    time = np.ascontiguousarray(time, dtype=np.float64)
    static_output = np.ascontiguousarray(static_output, dtype=np.float64)
    restart = int(first_scored)
    if not 0 <= restart < static_output.size:
        return through_lag(time, static_output, bandwidth_per_s)
    out = np.empty(static_output.size)
    # the lag is causal: from rest up to the restart, then from the measured displacement
    out[:restart] = through_lag(time[:restart], static_output[:restart], bandwidth_per_s)
    out[restart:] = through_lag(time[restart:], static_output[restart:], bandwidth_per_s,
                                start=float(np.asarray(measured)[restart]))
    return out


def noise_gain(dt_s: float, bandwidth_per_s: float) -> float:
    """How much :func:`quasi_static_output` amplifies white sensor noise (rms ratio)."""
    decay = math.exp(-bandwidth_per_s * dt_s)
    return math.sqrt(1.0 + decay * decay) / -math.expm1(-bandwidth_per_s * dt_s)


@kernel()
def _quasi_static_into(time, displacement, bandwidth, out):
    n = displacement.shape[0]
    for k in range(n - 1):
        step = time[k + 1] - time[k]
        decay = math.exp(-bandwidth * step)
        out[k] = (displacement[k + 1] - decay * displacement[k]) / -math.expm1(-bandwidth * step)
    if n > 0:
        out[n - 1] = displacement[n - 1]


@kernel()
def _lag_into(time, static_output, bandwidth, start, out):
    n = static_output.shape[0]
    out[0] = start
    for k in range(n - 1):
        step = time[k + 1] - time[k]
        decay = math.exp(-bandwidth * step)
        out[k + 1] = decay * out[k] - math.expm1(-bandwidth * step) * static_output[k]


@dataclass(frozen=True)
class BandwidthSearch:
    """How lambda* was chosen: every candidate tried and its output error.

    Attributes
    ----------
    bandwidths_per_s : tuple of float
        The candidates in the order they were tried, 1/s.
    rms_errors : tuple of float
        Each one's rms output error on the scored samples (after the warm-up), output units.
    chosen_per_s : float
        The candidate of the smallest error (the first tried of equals), 1/s.
    at_edge : bool
        Whether the chosen one is the smallest or largest of the grid (the best lag may lie
        outside the searched range).
    rms_error_without_lag : float or None
        The same identification's rms output error with no lag at all (output units; None
        when it was not run), what the lag is worth.
    """

    bandwidths_per_s: tuple
    rms_errors: tuple
    chosen_per_s: float
    at_edge: bool
    rms_error_without_lag: Optional[float] = None

    def to_dict(self) -> dict:
        out = {"method": "grid, then golden section on log(lambda)",
               "candidates": len(self.bandwidths_per_s),
               "bandwidths_per_s": list(self.bandwidths_per_s),
               "rms_errors": list(self.rms_errors), "at_edge": self.at_edge}
        if self.rms_error_without_lag is not None:
            out["rms_error_without_lag"] = self.rms_error_without_lag
        return out

    @property
    def chosen_rms_error(self) -> float:
        """The rms output error of the lambda* chosen, output units."""
        return min(self.rms_errors)


def search_bandwidth(score: Callable[[float], float], dt_s: float,
                     report: Optional[Callable] = None) -> BandwidthSearch:
    """Choose lambda* by the output error: a log-spaced grid, then golden sections.

    Parameters
    ----------
    score : callable
        score(lambda_per_s) -> the rms output error of the model identified through that lag
        (output units; a whole identification per call).
    dt_s : float
        The logs' sampling period (their median step), s: sets the searched range
        (:data:`SEARCH_LAMBDA_DT`).
    report : callable, optional
        report(stage, done, total), called once per candidate.

    Returns
    -------
    BandwidthSearch
    """
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ConfigError(f"the logs' sampling period must be > 0 s, got {dt_s!r}")
    low, high = (math.log(value / dt_s) for value in SEARCH_LAMBDA_DT)
    grid = [low + (high - low) * k / (SEARCH_GRID_POINTS - 1) for k in range(SEARCH_GRID_POINTS)]
    # golden sections from a bracket of two grid steps narrow it by 0.618 per candidate
    golden_steps = math.ceil(math.log(math.log(SEARCH_RELATIVE_WIDTH)
                                      / (2 * (grid[1] - grid[0]))) / math.log(_GOLDEN))
    # the first golden step tries both inner points, every later one a single new point
    total = SEARCH_GRID_POINTS + golden_steps + 1
    tried: dict = {}

    def at(log_bandwidth: float) -> float:
        if log_bandwidth not in tried:
            if report is not None:
                report("lag bandwidth", len(tried), total)
            tried[log_bandwidth] = float(score(math.exp(log_bandwidth)))
        return tried[log_bandwidth]

    errors = [at(point) for point in grid]
    best = int(np.argmin(errors))
    at_edge = best in (0, len(grid) - 1)
    if not at_edge:
        left, right = grid[best - 1], grid[best + 1]
        inner_left = right - _GOLDEN * (right - left)
        inner_right = left + _GOLDEN * (right - left)
        for _ in range(golden_steps):
            if at(inner_left) <= at(inner_right):
                right, inner_right = inner_right, inner_left
                inner_left = right - _GOLDEN * (right - left)
            else:
                left, inner_left = inner_left, inner_right
                inner_right = left + _GOLDEN * (right - left)
    if report is not None:
        report("lag bandwidth", total, total)
    chosen = min(tried, key=tried.__getitem__)  # the first tried of equals, as the caller keeps
    return BandwidthSearch(bandwidths_per_s=tuple(math.exp(point) for point in tried),
                           rms_errors=tuple(tried.values()), chosen_per_s=math.exp(chosen),
                           at_edge=at_edge)
