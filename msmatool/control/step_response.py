"""lambda* of the actuator's first-order lag P(s) = lambda* / (s + lambda*), from a step response.

Given the identified hysteresis model, a step-response log (current steps, displacement) is
explained as

    u_2 = Gamma_hat[i] + sigma_hat                      (the static hysteresis, from the model)
    y_{k+1} = a y_k + (1 - a) u_2,k,   a = exp(-lambda* dt),   y_0 = x_0
    x_hat = y + c

(the exact zero-order-hold discretization of the plant of docs/design.md §5, with c a constant offset
that absorbs the model's static offset error). lambda* minimizes the output error
sum (x - x_hat(lambda))^2, a one-dimensional bounded search on log(lambda); the offset has a
closed form for each lambda.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from msmatool.control.lag import first_order_lag
from msmatool.errors import DataError, SolverError
from msmatool.hysteresis.metrics import fit_metrics
from msmatool.hysteresis.mpim import MPIM


@dataclass(frozen=True)
class DynamicsFit:
    """The identified first-order constant and how well it explains the log.

    Attributes
    ----------
    lambda_per_s : float
        lambda*, 1/s.
    offset_um : float
        The constant c added to the model's static output.
    rms_error, nrmse_percent, fit_percent : float
        Output error of the dynamic model (output units, % of range, MATLAB fit).
    rms_error_static : float
        The same error without dynamics (x_hat = u_2 + c): what the dynamics explain.
    samples : int
    """

    lambda_per_s: float
    offset_um: float
    rms_error: float
    nrmse_percent: float
    fit_percent: float
    rms_error_static: float
    samples: int

    def to_dict(self) -> dict:
        return asdict(self)


#: largest |displacement| (and |model output|) a step log may reach: the output error's
#: squares, summed over up to 1e8 samples, stay below double precision's 1.8e308
_LARGEST_VALUE = 1e100


def _response(static, start, decay):
    """x_hat for x_0 = start driven by the zero-order-held static output."""
    return first_order_lag(static, decay, start)


def estimate_bandwidth(model: MPIM, time, current, displacement, warmup_s: float = 0.0,
                       bounds_per_s=None) -> DynamicsFit:
    """Fit lambda* of P(s) = lambda*/(s + lambda*) to a step-response log.

    Parameters
    ----------
    model : MPIM
        The identified hysteresis model (its prediction is the static part u_2).
    time, current, displacement : (n,) arrays (s, input units, output units), uniform time
    warmup_s : float
        Seconds at the start left out of the fit (the response is still simulated there).
    bounds_per_s : (float, float), optional
        Search interval; default from 0.01/duration to 0.5 pi/dt (well below Nyquist).

    Raises
    ------
    DataError
        Fewer than 10 samples, constant current (no step to learn from) or displacement (no
        response), a displacement or model output beyond :data:`_LARGEST_VALUE`.
    SolverError
        The search did not converge, or the optimum sits on a bound (the log cannot resolve
        lambda: too slow a sampling rate or too short a log).
    """
    time = np.asarray(time, dtype=np.float64)
    current = np.asarray(current, dtype=np.float64)
    displacement = np.asarray(displacement, dtype=np.float64)
    if time.size < 10:
        raise DataError(f"a step-response log needs at least 10 samples, got {time.size}")
    if current.max() == current.min():  # not np.ptp: its span may overflow
        raise DataError("the current is constant: there is no step response to fit")
    dt = float((time[-1] - time[0]) / (time.size - 1))
    duration = float(time[-1] - time[0])
    low, high = bounds_per_s if bounds_per_s is not None else (0.01 / duration, 0.5 * np.pi / dt)
    if not 0 < low < high:
        raise DataError(f"the lambda search interval [{low:g}, {high:g}] 1/s is empty")
    if not (np.isfinite(np.log(low)) and np.isfinite(np.log(high)) and high < 1e300):
        raise DataError(f"the log's sampling period ({dt:g} s over {duration:g} s) is beyond "
                        "what a lambda search can span: check the time column's unit")
    static = model.predict(current)
    rows = time - time[0] >= warmup_s
    if rows.sum() < 10:
        raise DataError(f"fewer than 10 samples remain after the {warmup_s:g} s warm-up")
    if displacement[rows].max() == displacement[rows].min():
        after = f" after the {warmup_s:g} s warm-up" if warmup_s > 0 else ""
        raise DataError(f"the displacement is constant{after}: there is no step response to "
                        "fit")
    # the cost sums squared output errors: bounded values keep every square finite
    for what, values in (("the displacement", displacement),
                         ("the model's output for the log's current", static)):
        peak = float(np.max(np.abs(values)))
        if not peak < _LARGEST_VALUE:
            raise DataError(f"{what} reaches {peak:.3g}: beyond {_LARGEST_VALUE:g} the squared "
                            "output error overflows double precision (check the units of the "
                            "log and of the model)")

    def residual(log_lambda):
        decay = np.exp(-np.exp(log_lambda) * dt)
        # the offset c enters linearly: x_hat = response(u_2) + c (the filter has unit gain)
        base = _response(static, displacement[0], decay)
        offset = float(np.mean((displacement - base)[rows]))
        return displacement - (base + offset), offset

    def cost(log_lambda):
        error, _ = residual(log_lambda)
        return float(np.mean(error[rows] ** 2))

    # a coarse grid first (the cost can have shallow local minima), then a bounded polish
    grid = np.linspace(np.log(low), np.log(high), 41)
    costs = [cost(g) for g in grid]
    best = int(np.argmin(costs))
    left, right = grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]
    result = minimize_scalar(cost, bounds=(left, right), method="bounded",
                             options={"xatol": 1e-6})
    if not result.success:
        raise SolverError(f"the lambda search did not converge: {result.message}")
    lam = float(np.exp(result.x))
    if lam <= low * 1.01 or lam >= high * 0.99:
        raise SolverError(
            f"lambda* = {lam:.4g} 1/s sits on the edge of the search interval "
            f"[{low:.4g}, {high:.4g}]: the log cannot resolve the dynamics (sample faster, or "
            "record longer steps)"
        )
    error, offset = residual(result.x)
    metrics = fit_metrics(displacement[rows], (displacement - error)[rows])
    static_error = displacement - static
    static_error -= np.mean(static_error[rows])
    return DynamicsFit(
        lambda_per_s=lam,
        offset_um=offset,
        rms_error=metrics.rms_error,
        nrmse_percent=metrics.nrmse_percent,
        fit_percent=metrics.fit_percent,
        rms_error_static=float(np.sqrt(np.mean(static_error[rows] ** 2))),
        samples=int(rows.sum()),
    )
