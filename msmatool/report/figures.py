"""The paper's figures, drawn with matplotlib (Agg backend, no pyplot state).

Each function here takes plain arrays, the units and the numbers to mark (warm-up, instants,
band, limits), and returns a :class:`matplotlib.figure.Figure`; :func:`render` turns one into
PNG bytes (and optionally SVG text). Choosing which figures a report holds, and the numbers
in their captions, is :mod:`msmatool.report.contents`' job.

Figures of "Adaptive Approximation-Based Control of Hysteretic Unconventional Actuators":

- :func:`model_fit_figure`: measured hysteresis loop against the MPIM's prediction, and the
  model error over time (the paper's model-error figure, "11.2 % model error");
- :func:`inverse_figure`: the inverse compensator's characteristic (current for a desired
  displacement, major and minor loops);
- :func:`step_tracking_figure`: scenario 1, steps, with the ±2 µm steady-state band;
- :func:`sine_tracking_figure`: scenario 2, sinusoids with heating and cooling;
- :func:`adaptation_figure`: the parameter estimates over time;
- :func:`current_figure`: the commanded current and its saturation limits.

And msmatool's own: :func:`orders_figure`, the validation error of every model order
``identify --orders auto`` tried; for a temperature family (docs/design.md §7),
:func:`family_parameters_figure`, the weights and the offset against temperature, and
:func:`family_loops_figure`, the major loop at every knot.
"""

from __future__ import annotations

import io
from typing import Optional, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.patches  # noqa: E402

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from msmatool.errors import DataError  # noqa: E402
from msmatool.hysteresis.evaluate import warmup_samples  # noqa: E402
from msmatool.units import input_quantity  # noqa: E402

#: resolution of the PNGs (pixels per inch)
DPI = 100
_WIDE = (9.0, 5.2)
_COLOURS = {
    "reference": "#9a9a9a",
    "desired": "#1f5fa8",
    "position": "#d1495b",
    "model": "#1f5fa8",
    "measured": "#222222",
    "error": "#2a7f3f",
    "band": "#f2b134",
    "limit": "#d1495b",
    "instant": "#6b4c9a",
    "temperature": "#e07b00",
}
_PRETTY_UNITS = {"um": "µm", "micron": "µm", "microns": "µm", "degC": "°C", "C": "°C"}


def unit_label(unit: Optional[str]) -> str:
    """A unit as shown on an axis (``um`` becomes ``µm``; no unit gives ``-``).

    Parameters
    ----------
    unit : str or None

    Returns
    -------
    str
    """
    if not unit:
        return "-"
    return _PRETTY_UNITS.get(unit, unit)


def band_text(band: float) -> str:
    """A band's half-width as captions and legends show it: 4 significant digits, without
    an exponent where ``%g`` gives none (0.2471, 12350, 2)."""
    return f"{float(f'{band:.4g}'):g}"


def render(figure: Figure, svg: bool = False) -> tuple:
    """Render a figure.

    PNGs carry no software or date metadata, so the same figure gives the same bytes.

    Parameters
    ----------
    figure : matplotlib.figure.Figure
    svg : bool
        Also render SVG text.

    Returns
    -------
    png : bytes
    svg_text : str or None
    """
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    png = buffer.getvalue()
    svg_text = None
    if svg:
        text = io.StringIO()
        with matplotlib.rc_context({"svg.hashsalt": "msmatool", "svg.fonttype": "path"}):
            figure.savefig(text, format="svg", metadata={"Date": None, "Creator": None})
        svg_text = text.getvalue()
    return png, svg_text


def _series(values, name: str, size: Optional[int] = None) -> np.ndarray:
    """A finite 1-D float array, of ``size`` samples when given, or a DataError naming it."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1 or array.size < 2:
        raise DataError(f"the {name} signal must be a 1-D array of at least two samples, "
                        f"got shape {array.shape}")
    if size is not None and array.size != size:
        raise DataError(f"the {name} signal has {array.size} samples, the time {size}")
    if not np.all(np.isfinite(array)):
        index = int(np.argmax(~np.isfinite(array)))
        raise DataError(f"the {name} signal is not finite at sample {index} ({array[index]})")
    peak = float(np.max(np.abs(array)))
    if peak > DRAWABLE:
        index = int(np.argmax(np.abs(array)))
        raise DataError(f"the {name} signal reaches {array[index]:.3g} at sample {index}: beyond "
                        f"{DRAWABLE:g} a figure's axis arithmetic overflows (check the units)")
    return array


#: the largest magnitude a figure draws (identify refuses logs beyond it too)
DRAWABLE = 1e100


def _new_figure(size=_WIDE) -> Figure:
    figure = Figure(figsize=size, dpi=DPI, layout="constrained")
    return figure


def _mark_instants(axis, instants: Sequence[tuple], label: bool = True):
    """Vertical dashed lines at (time, name) pairs; names written at the top of the axis."""
    for time_s, name in instants:
        axis.axvline(time_s, color=_COLOURS["instant"], linestyle="--", linewidth=1.0)
        if label:
            axis.annotate(name, xy=(time_s, 1.0), xycoords=("data", "axes fraction"),
                          xytext=(3, -3), textcoords="offset points", ha="left", va="top",
                          fontsize=8, color=_COLOURS["instant"],
                          bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.75,
                                "pad": 0.8})


def scored_error_limits(error, start: int) -> Optional[tuple]:
    """The model-error axis's limits when the warm-up's error leaves the scored samples' span
    (a warm-up spike would flatten the real error to a line), else None.

    Parameters
    ----------
    error : (n,) array
        x - x_hat, output units.
    start : int
        The first scored sample (the warm-up's length), 0 < start < n.

    Returns
    -------
    (low, high) or None
        The scored samples' span with 8 % of it as margin, and 0.
    """
    error = np.asarray(error, dtype=np.float64)
    low, high = float(np.min(error[start:])), float(np.max(error[start:]))
    margin = 0.08 * (high - low) or 0.08 * max(abs(low), 1e-12)
    warm = error[:start]
    if not (np.min(warm) < low - margin or np.max(warm) > high + margin):
        return None
    return min(low - margin, 0.0), max(high + margin, 0.0)


def model_fit_figure(time, current, measured, predicted, warmup_s: float, units: dict,
                     title: str) -> Figure:
    """Measured hysteresis loop against the model's prediction, and the error over time.

    Parameters
    ----------
    time : (n,) array, s
    current : (n,) array, input units
    measured, predicted : (n,) arrays, output units
    warmup_s : float
        Seconds from the start excluded from the metrics; drawn faint in the loop and shaded
        in the error panel, whose axis spans the scored samples' error (and 0).
    units : dict with "input" and "output"
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    time = _series(time, "time")
    n = time.size
    current = _series(current, "current", n)
    measured = _series(measured, "measured displacement", n)
    predicted = _series(predicted, "predicted displacement", n)
    inp, out = unit_label(units.get("input")), unit_label(units.get("output"))
    start = warmup_samples(time, warmup_s)

    figure = _new_figure()
    loop, error_axis = figure.subplots(1, 2, width_ratios=(1.0, 1.25))
    if start > 0:
        loop.plot(current[: start + 1], measured[: start + 1], color=_COLOURS["measured"],
                  linewidth=0.6, alpha=0.25)
    loop.plot(current[start:], measured[start:], color=_COLOURS["measured"], linewidth=0.8,
              label="measured")
    loop.plot(current[start:], predicted[start:], color=_COLOURS["model"], linewidth=0.8,
              linestyle="--", label="model")
    loop.set_xlabel(f"{input_quantity(units.get('input'))} [{inp}]")
    loop.set_ylabel(f"displacement [{out}]")
    loop.set_title("hysteresis loop", fontsize=10)
    loop.legend(loc="upper left", fontsize=8)
    loop.grid(True, alpha=0.3)

    error = measured - predicted
    error_axis.plot(time, error, color=_COLOURS["error"], linewidth=0.7)
    if 0 < start < n:
        limits = scored_error_limits(error, start)
        beyond = limits is not None
        if beyond:
            error_axis.set_ylim(*limits)
        error_axis.axvspan(time[0], time[start], color="#cccccc", alpha=0.5, linewidth=0,
                           label="warm-up (not in the metrics" + ("; leaves the axis)" if beyond
                                                                  else ")"))
        error_axis.legend(loc="upper right", fontsize=8)
    error_axis.axhline(0.0, color="#555555", linewidth=0.6)
    error_axis.set_xlabel("time [s]")
    error_axis.set_ylabel(f"model error $x - \\hat{{x}}$ [{out}]")
    error_axis.set_title("model error", fontsize=10)
    error_axis.grid(True, alpha=0.3)
    figure.suptitle(title, fontsize=11)
    return figure


def inverse_figure(desired, current, units: dict, title: str,
                   output_range: Optional[tuple] = None, current_limits: Optional[tuple] = None,
                   current_window: Optional[tuple] = None) -> Figure:
    """The inverse compensator's characteristic: current against desired displacement.

    Parameters
    ----------
    desired : (n,) array, output units
        The desired displacement trajectory (major loop, then minor loops).
    current : (n,) array, input units
        What the inverse model commands for it.
    units : dict with "input" and "output"
    title : str
    output_range : (low, high), optional
        The identified output range, drawn as dotted vertical lines.
    current_limits : (low, high), optional
        The allowed current, drawn as dashed horizontal lines.
    current_window : (low, high), optional
        Limits of the current axis (where the compensator asks for more, the curve leaves it).

    Returns
    -------
    matplotlib.figure.Figure
    """
    desired = _series(desired, "desired displacement")
    current = _series(current, "compensator current", desired.size)
    inp, out = unit_label(units.get("input")), unit_label(units.get("output"))
    figure = _new_figure((6.4, 5.0))
    axis = figure.subplots()
    axis.plot(desired, current, color=_COLOURS["model"], linewidth=1.0)
    axis.plot(desired[:1], current[:1], "o", color=_COLOURS["model"], markersize=4)
    if output_range is not None:
        for value in output_range:
            axis.axvline(value, color="#777777", linestyle=":", linewidth=0.8)
    if current_limits is not None:
        for value in current_limits:
            axis.axhline(value, color=_COLOURS["limit"], linestyle="--", linewidth=0.9)
    if current_window is not None:
        axis.set_ylim(*current_window)
    axis.set_xlabel(f"desired displacement [{out}]")
    axis.set_ylabel(f"{input_quantity(units.get('input'))} [{inp}]")
    axis.grid(True, alpha=0.3)
    figure.suptitle(title, fontsize=11)
    return figure


def step_tracking_figure(time, reference, desired, position, settled, band: Optional[float],
                         units: dict, title: str, position_label: str = "position x",
                         error_limit: Optional[float] = None) -> Figure:
    """Step tracking: reference, desired and position, and the error with the ± band.

    Parameters
    ----------
    time : (n,) array, s
    reference, desired, position : (n,) arrays, output units
    settled : (n,) bool array
        Samples in the steady-state windows (shaded in the error panel).
    band : float or None
        Half-width of the steady-state band (2 µm in the paper), output units; None: no band
        (the run's actuator is unknown).
    units : dict with "output"
    title : str
    position_label : str
    error_limit : float, optional
        Limit of the error axis (±); transients beyond it leave the axis.

    Returns
    -------
    matplotlib.figure.Figure
    """
    time = _series(time, "time")
    n = time.size
    reference = _series(reference, "reference", n)
    desired = _series(desired, "desired", n)
    position = _series(position, "position", n)
    settled = np.asarray(settled, dtype=bool)
    if settled.shape != (n,):
        raise DataError(f"the steady-state mask has shape {settled.shape}, expected ({n},)")
    out = unit_label(units.get("output"))
    figure = _new_figure((9.0, 6.0))
    tracking, error_axis = figure.subplots(2, 1, sharex=True, height_ratios=(1.4, 1.0))
    tracking.plot(time, reference, color=_COLOURS["reference"], linewidth=1.0,
                  drawstyle="steps-post", label="reference $r$")
    tracking.plot(time, desired, color=_COLOURS["desired"], linewidth=1.0,
                  label="desired $x_D$")
    tracking.plot(time, position, color=_COLOURS["position"], linewidth=0.8, linestyle="--",
                  label=position_label)
    tracking.set_ylabel(f"displacement [{out}]")
    tracking.legend(loc="best", fontsize=8)
    tracking.grid(True, alpha=0.3)

    error = position - desired
    error_axis.fill_between(time, 0, 1, where=settled, transform=error_axis.get_xaxis_transform(),
                            color="#cfe3f7", alpha=0.6, linewidth=0,
                            label="reference constant ≥ settle time")
    if band is not None:
        error_axis.axhspan(-band, band, color=_COLOURS["band"], alpha=0.25, linewidth=0,
                           label=f"±{band_text(band)} {out} band")
        error_axis.axhline(band, color=_COLOURS["band"], linewidth=0.8)
        error_axis.axhline(-band, color=_COLOURS["band"], linewidth=0.8)
    error_axis.plot(time, error, color=_COLOURS["error"], linewidth=0.7,
                    label="$e_T = x - x_D$")
    if error_limit is not None:
        error_axis.set_ylim(-error_limit, error_limit)
    error_axis.set_xlabel("time [s]")
    error_axis.set_ylabel(f"tracking error [{out}]")
    error_axis.legend(loc="upper right", fontsize=8)
    error_axis.grid(True, alpha=0.3)
    figure.suptitle(title, fontsize=11)
    return figure


def sine_tracking_figure(time, reference, desired, position, temperature, instants: Sequence,
                         zoom: tuple, units: dict, title: str,
                         position_label: str = "position x") -> Figure:
    """Sinusoid tracking under a heating/cooling cycle, with a zoom on the heating start.

    Parameters
    ----------
    time : (n,) array, s
    reference, desired, position : (n,) arrays, output units
    temperature : (n,) array, °C
    instants : sequence of (time_s, name)
        Heating start, heating end and cooling end, marked on every time axis.
    zoom : (start_s, end_s)
        The zoom window (a few seconds around the heating start).
    units : dict with "output"
    title : str
    position_label : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    time = _series(time, "time")
    n = time.size
    reference = _series(reference, "reference", n)
    desired = _series(desired, "desired", n)
    position = _series(position, "position", n)
    temperature = _series(temperature, "temperature", n)
    lo, hi = float(zoom[0]), float(zoom[1])
    inside = (time >= lo) & (time <= hi)
    if np.count_nonzero(inside) < 2:
        raise DataError(f"the zoom window {lo:g}..{hi:g} s holds fewer than two samples")
    out = unit_label(units.get("output"))
    error = position - desired

    figure = _new_figure((9.0, 8.0))
    grid = figure.add_gridspec(3, 2, height_ratios=(1.3, 0.9, 1.1))
    tracking = figure.add_subplot(grid[0, :])
    error_axis = figure.add_subplot(grid[1, :], sharex=tracking)
    zoom_tracking = figure.add_subplot(grid[2, 0])
    zoom_error = figure.add_subplot(grid[2, 1], sharex=zoom_tracking)

    tracking.plot(time, desired, color=_COLOURS["desired"], linewidth=0.8,
                  label="desired $x_D$")
    tracking.plot(time, position, color=_COLOURS["position"], linewidth=0.6, linestyle="--",
                  label=position_label)
    tracking.set_ylabel(f"displacement [{out}]")
    tracking.grid(True, alpha=0.3)
    heat = tracking.twinx()
    heat.plot(time, temperature, color=_COLOURS["temperature"], linewidth=1.0,
              label="temperature")
    heat.set_ylabel("temperature [°C]", color=_COLOURS["temperature"])
    heat.tick_params(axis="y", colors=_COLOURS["temperature"])
    lines = tracking.get_lines() + heat.get_lines()
    tracking.legend(lines, [line.get_label() for line in lines], loc="lower left",
                    bbox_to_anchor=(0.0, 1.0), fontsize=8, ncols=3, frameon=False)
    _mark_instants(tracking, instants)
    tracking.axvspan(lo, hi, color="#cccccc", alpha=0.4, linewidth=0)

    error_axis.plot(time, error, color=_COLOURS["error"], linewidth=0.6)
    error_axis.axhline(0.0, color="#555555", linewidth=0.6)
    _mark_instants(error_axis, instants, label=False)
    error_axis.set_xlabel("time [s]")
    error_axis.set_ylabel(f"$e_T = x - x_D$ [{out}]")
    error_axis.grid(True, alpha=0.3)

    zoom_instants = [(t, name) for t, name in instants if lo <= t <= hi]
    zoom_tracking.plot(time[inside], reference[inside], color=_COLOURS["reference"],
                       linewidth=1.0, label="reference $r$")
    zoom_tracking.plot(time[inside], desired[inside], color=_COLOURS["desired"], linewidth=1.0,
                       label="desired $x_D$")
    zoom_tracking.plot(time[inside], position[inside], color=_COLOURS["position"],
                       linewidth=0.8, linestyle="--", label=position_label)
    _mark_instants(zoom_tracking, zoom_instants)
    zoom_tracking.set_xlabel("time [s]")
    zoom_tracking.set_ylabel(f"displacement [{out}]")
    zoom_tracking.set_title(f"zoom {lo:g}–{hi:g} s", fontsize=9)
    zoom_tracking.legend(loc="best", fontsize=7)
    zoom_tracking.grid(True, alpha=0.3)
    zoom_error.plot(time[inside], error[inside], color=_COLOURS["error"], linewidth=0.8)
    zoom_error.axhline(0.0, color="#555555", linewidth=0.6)
    _mark_instants(zoom_error, zoom_instants)
    zoom_error.set_xlabel("time [s]")
    zoom_error.set_ylabel(f"$e_T$ [{out}]")
    zoom_error.set_title(f"zoom {lo:g}–{hi:g} s", fontsize=9)
    zoom_error.grid(True, alpha=0.3)
    figure.suptitle(title, fontsize=11)
    return figure


def estimate_panels(columns: dict, units: dict) -> list:
    """The panels of :func:`adaptation_figure` that ``columns`` has data for.

    Parameters
    ----------
    columns : dict name -> array
    units : dict with "input" and "output"

    Returns
    -------
    list of (y label, [(column name, legend label), ...])
    """
    inp, out = unit_label(units.get("input")), unit_label(units.get("output"))
    panels = []
    if "sigma_hat" in columns:
        panels.append((f"$\\hat{{\\sigma}}$ [{out}]", [("sigma_hat", r"$\hat{\sigma}$")]))
    if "lambda_hat" in columns:
        panels.append((r"$\hat{\lambda}$ [1/s]", [("lambda_hat", r"$\hat{\lambda}$")]))
    bounds = [(name, label) for name, label in (("b_L", r"$\hat{b}_L$"), ("b_U", r"$\hat{b}_U$"))
              if name in columns]
    if bounds:
        panels.append((f"$\\hat{{b}}$ [{out}/s]", bounds))
    for prefix, symbol, unit in (("p_hat_", "p", f"{out}/{inp}"), ("w_hat_", "w", "-")):
        names = sorted((name for name in columns if name.startswith(prefix)),
                       key=lambda name: _index(name, prefix))
        if names:
            panels.append((f"$\\hat{{{symbol}}}$ [{unit}]",
                           [(name, f"$\\hat{{{symbol}}}_{{{name[len(prefix):]}}}$")
                            for name in names]))
    return panels


def _index(name: str, prefix: str):
    try:
        return (0, int(name[len(prefix):]))
    except ValueError:
        return (1, name)


def adaptation_figure(time, columns: dict, units: dict, title: str,
                      instants: Sequence = ()) -> Figure:
    """The parameter estimates over time, one panel per group.

    Panels (those the run has columns for): σ̂; λ̂; b̂_L and b̂_U; the play weights p̂_j; the
    dead-zone weights ŵ_l.

    Parameters
    ----------
    time : (n,) array, s
    columns : dict name -> (n,) array
        The run's columns (``sigma_hat``, ``lambda_hat``, ``b_L``, ``b_U``, ``p_hat_*``,
        ``w_hat_*``; others are ignored).
    units : dict with "input" and "output"
    title : str
    instants : sequence of (time_s, name), optional
        Marked on every panel (heating and cooling instants).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    DataError
        The run has no parameter-estimate column.
    """
    time = _series(time, "time")
    panels = estimate_panels(columns, units)
    if not panels:
        raise DataError("the run has no parameter-estimate column (sigma_hat, lambda_hat, b_L, "
                        "b_U, p_hat_*, w_hat_*) to draw the adaptation figure")
    figure = _new_figure((9.0, 1.7 * len(panels) + 1.0))
    axes = figure.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    for axis, (ylabel, series) in zip(axes, panels):
        for name, label in series:
            axis.plot(time, _series(columns[name], name, time.size), linewidth=0.9, label=label)
        axis.set_ylabel(ylabel)
        axis.grid(True, alpha=0.3)
        if len(series) > 1:
            axis.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7,
                        ncols=1 if len(series) <= 7 else 2)
        axis.ticklabel_format(axis="y", useOffset=False)
        _mark_instants(axis, instants, label=axis is axes[0])
    axes[-1].set_xlabel("time [s]")
    figure.suptitle(title, fontsize=11)
    return figure


def current_figure(time, current, limits: Optional[tuple], units: dict, title: str,
                   instants: Sequence = ()) -> Figure:
    """The commanded current and its saturation limits.

    Parameters
    ----------
    time : (n,) array, s
    current : (n,) array, input units
    limits : (low, high) or None
        The allowed current (±2 A in the paper); None: not drawn (unknown).
    units : dict with "input"
    title : str
    instants : sequence of (time_s, name), optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    time = _series(time, "time")
    current = _series(current, "current", time.size)
    inp, quantity = unit_label(units.get("input")), input_quantity(units.get("input"))
    figure = _new_figure((9.0, 3.8))
    axis = figure.subplots()
    axis.plot(time, current, color=_COLOURS["desired"], linewidth=0.7, label=f"{quantity} i")
    if limits is not None:
        low, high = float(limits[0]), float(limits[1])
        axis.axhline(high, color=_COLOURS["limit"], linestyle="--", linewidth=1.0,
                     label=f"limits {low:g} / {high:g} {inp}")
        axis.axhline(low, color=_COLOURS["limit"], linestyle="--", linewidth=1.0)
        span = high - low
        axis.set_ylim(min(low, float(current.min())) - 0.08 * span,
                      max(high, float(current.max())) + 0.08 * span)
    _mark_instants(axis, instants)
    axis.set_xlabel("time [s]")
    axis.set_ylabel(f"{quantity} [{inp}]")
    axis.legend(loc="lower right", fontsize=8)
    axis.grid(True, alpha=0.3)
    figure.suptitle(title, fontsize=11)
    return figure


def orders_figure(candidates: Sequence[tuple], chosen: tuple, title: str) -> Figure:
    """The validation nrmse of every (N, L) ``--orders auto`` tried, as a grid, the chosen
    orders outlined.

    Parameters
    ----------
    candidates : sequence of (N, L, validation nrmse in % of the range)
        From ``fit.orders.candidates`` of a model file.
    chosen : (N, L)
    title : str
    """
    if not candidates:
        raise DataError("the orders figure needs at least one candidate")
    play = sorted({int(N) for N, _, _ in candidates})
    deadzone = sorted({int(L) for _, L, _ in candidates})
    grid = np.full((len(play), len(deadzone)), np.nan)
    for N, L, nrmse in candidates:
        grid[play.index(int(N)), deadzone.index(int(L))] = float(nrmse)
    figure = _new_figure((max(4.5, 1.0 + 0.75 * len(deadzone)), max(3.5, 1.2 + 0.42 * len(play))))
    axis = figure.add_subplot()
    image = axis.imshow(grid, origin="lower", aspect="auto", cmap="viridis_r")
    colour_bar = figure.colorbar(image, ax=axis)
    colour_bar.set_label("validation nrmse, % of range")
    low, high = np.nanmin(grid), np.nanmax(grid)
    for row in range(len(play)):
        for column in range(len(deadzone)):
            value = grid[row, column]
            if np.isfinite(value):
                dark = high > low and (value - low) / (high - low) > 0.5
                axis.text(column, row, f"{value:.2f}", ha="center", va="center", fontsize=7,
                          color="white" if dark else "black")
    if chosen[0] in play and chosen[1] in deadzone:
        axis.add_patch(matplotlib.patches.Rectangle(
            (deadzone.index(chosen[1]) - 0.5, play.index(chosen[0]) - 0.5), 1, 1, fill=False,
            edgecolor=_COLOURS["limit"], linewidth=2.5))
    axis.set_xticks(range(len(deadzone)), [str(v) for v in deadzone])
    axis.set_yticks(range(len(play)), [str(v) for v in play])
    axis.set_xlabel("L, dead zones per side")
    axis.set_ylabel("N, plays")
    axis.set_title(title)
    return figure


def _knot_colours(count: int) -> list:
    """One colour per knot temperature, from dark blue-violet (the lowest) to orange (the
    highest): plasma without its palest end, so every loop stands out on white."""
    from matplotlib import colormaps

    ramp = colormaps["plasma"]
    return [ramp(0.05 + 0.8 * (0.5 if count == 1 else index / (count - 1)))
            for index in range(count)]


def family_parameters_figure(temperatures, play_weights, deadzone_weights, offsets,
                             units: dict, title: str) -> Figure:
    """A temperature family's parameters against temperature: the play weights p_j, the
    dead-zone weights w_l and the offset σ, a marker at every knot and straight lines between
    (the family interpolates linearly; outside the knots it holds the nearest).

    Parameters
    ----------
    temperatures : (K,) array, °C
        The knot temperatures, strictly increasing.
    play_weights : (K, N+1) array
        Output units per input unit.
    deadzone_weights : (K, 2L+1) array
        Dimensionless, ordered w_{-L} … w_L.
    offsets : (K,) array, output units
    units : dict with "input" and "output"
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    temperatures = _series(temperatures, "knot temperature")
    knots = temperatures.size
    play_weights = np.asarray(play_weights, dtype=np.float64)
    deadzone_weights = np.asarray(deadzone_weights, dtype=np.float64)
    for name, array in (("play weights", play_weights), ("dead-zone weights", deadzone_weights)):
        if array.ndim != 2 or array.shape[0] != knots:
            raise DataError(f"the {name} must be one row per knot ({knots}), got shape "
                            f"{array.shape}")
    offsets = _series(offsets, "offset", knots)
    inp, out = unit_label(units.get("input")), unit_label(units.get("output"))
    figure = _new_figure((9.0, 7.6))
    play_axis, deadzone_axis, offset_axis = figure.subplots(3, 1, sharex=True)
    for j in range(play_weights.shape[1]):
        play_axis.plot(temperatures, play_weights[:, j], marker="o", markersize=4,
                       linewidth=1.0, label=f"$p_{{{j}}}$")
    play_axis.set_ylabel(f"play weight [{out}/{inp}]")
    order = deadzone_weights.shape[1] // 2
    for column in range(deadzone_weights.shape[1]):
        deadzone_axis.plot(temperatures, deadzone_weights[:, column], marker="s", markersize=4,
                           linewidth=1.0, label=f"$w_{{{column - order}}}$")
    deadzone_axis.set_ylabel("dead-zone weight [-]")
    offset_axis.plot(temperatures, offsets, marker="o", markersize=5, linewidth=1.2,
                     color=_COLOURS["model"], label="$\\sigma$")
    offset_axis.set_ylabel(f"offset $\\sigma$ [{out}]")
    offset_axis.set_xlabel("temperature [°C]")
    series = {play_axis: play_weights.shape[1], deadzone_axis: deadzone_weights.shape[1],
              offset_axis: 1}
    for axis, count in series.items():
        axis.grid(True, alpha=0.3)
        axis.ticklabel_format(axis="y", useOffset=False)
        for temperature in temperatures:
            axis.axvline(temperature, color="#bbbbbb", linestyle=":", linewidth=0.8)
        if count > 1:
            axis.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7,
                        ncols=1 if count <= 7 else 2)
    offset_axis.set_xticks(temperatures, [f"{value:g}" for value in temperatures])
    figure.suptitle(title, fontsize=11)
    return figure


def family_loops_figure(current, outputs, temperatures, units: dict, title: str,
                        start: int = 0) -> Figure:
    """The major loop (output against input over a full-range sweep) of a family at every
    knot, on one axis, coloured from the coolest knot to the warmest.

    Parameters
    ----------
    current : (n,) array, input units
        The sweep (a lead-in that sets the plays' state, then the major loop).
    outputs : (K, n) array, output units
        The model's output for it at each knot.
    temperatures : (K,) array, °C
    units : dict with "input" and "output"
    title : str
    start : int
        The first sample drawn (after the lead-in).

    Returns
    -------
    matplotlib.figure.Figure
    """
    current = _series(current, "sweep current")
    temperatures = _series(temperatures, "knot temperature")
    outputs = np.asarray(outputs, dtype=np.float64)
    if outputs.shape != (temperatures.size, current.size):
        raise DataError(f"the loops must be one row per knot ({temperatures.size}) of "
                        f"{current.size} samples, got shape {outputs.shape}")
    rows = [_series(row, f"output at {temperature:g} °C", current.size)
            for row, temperature in zip(outputs, temperatures)]
    inp, out = unit_label(units.get("input")), unit_label(units.get("output"))
    figure = _new_figure((6.8, 5.0))
    axis = figure.subplots()
    for row, temperature, colour in zip(rows, temperatures, _knot_colours(temperatures.size)):
        axis.plot(current[start:], row[start:], color=colour, linewidth=1.1,
                  label=f"{temperature:g} °C")
    axis.set_xlabel(f"{input_quantity(units.get('input'))} [{inp}]")
    axis.set_ylabel(f"displacement [{out}]")
    axis.legend(loc="upper left", fontsize=8, title="knot", title_fontsize=8)
    axis.grid(True, alpha=0.3)
    figure.suptitle(title, fontsize=11)
    return figure
