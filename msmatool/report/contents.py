"""Which figures and tables a report of these models and runs holds, and their captions.

The figures are drawn by :mod:`.figures`, each with a caption stating its numbers; what a
report holds is decided from the data.

- every model: the inverse compensator's characteristic; with a log, also the measured loop
  against the model's prediction and the model error (the paper's model-error figure); with a
  ``fit.orders`` block, the validation error of every model order tried;
- every temperature family (docs/design.md §7): its play weights, dead-zone weights and offset
  against temperature, and its major loop at every knot on one axis (a family is not compared
  with a log);
- every run whose reference is piecewise constant (most samples equal the previous one): step
  tracking with the ± band (scenario 1);
- every run whose temperature rises: sinusoid tracking with the heating start, heating end and
  cooling end marked, and a zoom on the heating start (scenario 2);
- every run with estimate columns: the parameter adaptation; every run: the commanded current
  and the saturation limits.

Tables: the identification metrics of every model (its typed fit block,
:class:`~msmatool.formats.modelfile.FitBlock`), the tracking metrics of every run
(:func:`~msmatool.report.analysis.analyse_run`), and, when a run with frozen estimates
(``--no-adapt``) shares its reference with an adaptive one, the adaptive against the fixed
compensator.
"""

from __future__ import annotations

import math
import re
from typing import Optional, Sequence

import numpy as np

from msmatool.errors import DataError
from msmatool.formats.modelfile import OrdersBlock, quasi_static_lambda
from msmatool.hysteresis.evaluate import evaluate_model
from msmatool.report import figures as draw
from msmatool.report.analysis import (
    RunAnalysis, RunSettings, analyse_run, check_current_limits, check_positive,
)
from msmatool.report.entries import ModelEntry, RunEntry
from msmatool.units import input_quantity
from msmatool.report.page import Figure, Report, Table

__all__ = ["DEFAULT_UNITS", "FIT_METRICS", "build_report"]

#: identification metrics of a model file's fit block, in table order
FIT_METRICS = ("samples", "nrmse_percent", "max_error_percent_of_range",
               "max_error_percent_of_peak", "rms_error", "fit_percent")
#: units of a run when the report has no model
DEFAULT_UNITS = {"input": "A", "output": "um"}
_ZOOM_HALF_WIDTH_S = 2.5


def _g(value, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}g}"


class _Keys:
    """Unique, file-name-safe key stems for entry names."""

    def __init__(self):
        self.used = set()

    def stem(self, name: str) -> str:
        base = re.sub(r"\.(csv|tsv|txt|dat|json|mat|parquet|h5|hdf5|tdms|xlsx)(\.gz)?$", "",
                      str(name), flags=re.IGNORECASE)
        base = re.sub(r"[^A-Za-z0-9_-]+", "_", base).strip("_-") or "entry"
        stem, number = base, 2
        while stem in self.used:
            stem, number = f"{base}-{number}", number + 1
        self.used.add(stem)
        return stem


def _rendered(key: str, caption: str, figure, svg: bool) -> Figure:
    png, svg_text = draw.render(figure, svg)
    return Figure(key=key, caption=caption, png=png, svg=svg_text)


def _inverse_trajectory(low: float, high: float, samples_per_span: int = 400) -> tuple:
    """Desired displacement for the inverse characteristic: a lead-in (high, then low) that
    wipes the compensator's memory, then the major loop low -> high -> low and three minor
    loops. Returns (trajectory, index of the first plotted sample)."""
    span = high - low
    lead = [low + 0.5 * span, high, low]
    loops = [low, high, low,
             low + 0.55 * span, low + 0.25 * span, low + 0.55 * span,
             low + 0.85 * span, low + 0.6 * span, low + 0.85 * span,
             low + 0.3 * span, low + 0.5 * span, low + 0.3 * span]
    points = lead + loops[1:]
    pieces = []
    for a, b in zip(points[:-1], points[1:]):
        count = max(2, int(round(samples_per_span * abs(b - a) / span)))
        pieces.append(np.linspace(a, b, count, endpoint=False))
    pieces.append(np.array([points[-1]]))
    lead_samples = sum(piece.size for piece in pieces[: len(lead) - 1])
    return np.concatenate(pieces), lead_samples


def _output_range(entry: ModelEntry) -> tuple:
    """(low, high, where they come from) of the inverse characteristic's sweep."""
    block = entry.document.fit.output_range
    if block is not None and block[0] < block[1]:
        return float(block[0]), float(block[1]), "the identified output range"
    if entry.has_log and np.ptp(entry.displacement) > 0:
        return (float(entry.displacement.min()), float(entry.displacement.max()),
                "the log's displacement range")
    raise DataError(f"model {entry.name!r}: the inverse characteristic needs the output range "
                    "(the model file's fit.output_range, or a log), and there is neither")


def _log_evaluation(entry: ModelEntry):
    """The model on the entry's log, after the model file's warm-up (none if it gives none)
    and through its lag: (evaluation, warm-up in s, whether the file gives it)."""
    document = entry.document
    warmup_given = document.fit.warmup_s is not None  # finite and >= 0: the fit block checks
    warmup_s = float(document.fit.warmup_s) if warmup_given else 0.0
    try:
        evaluation = evaluate_model(document.model, entry.time, entry.current,
                                    entry.displacement, warmup_s=warmup_s,
                                    bandwidth_per_s=quasi_static_lambda(document))
    except DataError as exc:
        raise DataError(f"model {entry.name!r}: {exc}") from None
    return evaluation, warmup_s, warmup_given


def _log_text(entry: ModelEntry) -> str:
    """Which log a model is shown on, for its captions: `` on LOG (its identification
    log)`` and the like; empty where the entry names none."""
    if entry.log_name is None:
        return ""
    known = entry.log_is_identification_log
    which = ("" if known is None else " (its identification log)" if known
             else " (not its identification log)")
    return f" on {entry.log_name}{which}"


def _fit_figure(entry: ModelEntry, stem: str, svg: bool) -> Figure:
    """The measured loop against the prediction and the model error, on the entry's log."""
    document = entry.document
    units = document.units
    out = draw.unit_label(units.get("output"))
    bandwidth = quasi_static_lambda(document)
    evaluation, warmup_s, warmup_given = _log_evaluation(entry)
    fit = evaluation.fit
    through = ("" if bandwidth is None else
               f" through the first-order lag it was identified with (λ* = {_g(bandwidth, 4)} "
               f"1/s)")
    warmup_text = (f"after the model file's {warmup_s:g} s warm-up" if warmup_given
                   else "with no warm-up (the model file gives none)")
    scored = evaluation.warmup_samples
    spike = ""
    error = entry.displacement - evaluation.predicted
    if 0 < scored < entry.time.size and draw.scored_error_limits(error, scored) is not None:
        spike = (f" The error axis spans the scored samples; the warm-up (shaded) reaches "
                 f"max |x − x̂| = {_g(float(np.max(np.abs(error[:scored]))))} {out}, beyond "
                 "it.")
    caption = (
        f"Model {entry.name}{_log_text(entry)}: measured hysteresis loop (displacement against "
        f"{input_quantity(units.get('input'))}) and the "
        f"MPIM's prediction{through} (left), model error x − x̂ over time (right). On the "
        f"{fit.samples} samples {warmup_text}: percent model error "
        f"100·max|x − x̂|/max|x| = "
        f"{_g(fit.max_error_percent_of_peak)} %, nrmse {_g(fit.nrmse_percent)} % of the "
        f"range (max error {_g(fit.max_error_percent_of_range)} % of the range, rms "
        f"{_g(fit.rms_error)} {out}).{spike}"
    )
    figure = draw.model_fit_figure(entry.time, entry.current, entry.displacement,
                                   evaluation.predicted, evaluation.warmup_s, units,
                                   f"Model {entry.name}{_log_text(entry)}: measured and predicted")
    return _rendered(f"fit-{stem}", caption, figure, svg)


def _inverse_figure(entry: ModelEntry, stem: str, current_limits: Optional[tuple],
                    svg: bool) -> Figure:
    """The inverse compensator's characteristic over the output range, with the limits (when
    they are known)."""
    document = entry.document
    units = document.units
    inp, out = draw.unit_label(units.get("input")), draw.unit_label(units.get("output"))
    low, high, source = _output_range(entry)
    desired, first = _inverse_trajectory(low, high)
    current = document.model.inverse().compensate(desired)
    desired, current = desired[first:], current[first:]
    quantity = input_quantity(units.get("input"))
    limits_text = ("the limits are unknown (the model file has no identified input range)"
                   if current_limits is None else
                   f"the limits are {current_limits[0]:g} / {current_limits[1]:g} {inp} "
                   f"(dashed)")
    caption = (
        f"Model {entry.name}: the inverse compensator's characteristic, the {quantity} it "
        f"commands "
        f"for a desired displacement sweeping the major loop of {source} ({_g(low, 4)}…"
        f"{_g(high, 4)} {out}, dotted) and then three minor loops (the dot marks the start); "
        f"the {quantity} spans {_g(float(current.min()))}…{_g(float(current.max()))} {inp}, "
        f"{limits_text}."
    )
    i_low, i_high = current_limits if current_limits is not None else (-math.inf, math.inf)
    below, above = desired[current < i_low], desired[current > i_high]
    if below.size or above.size:
        parts = []
        if below.size:
            parts.append(f"below {i_low:g} {inp} for desired displacements from "
                         f"{_g(float(below.min()), 4)} to {_g(float(below.max()), 4)} {out}")
        if above.size:
            parts.append(f"above {i_high:g} {inp} for desired displacements from "
                         f"{_g(float(above.min()), 4)} to {_g(float(above.max()), 4)} {out}")
        caption += (f" It asks for a {quantity} {' and '.join(parts)}: the model reaches "
                    f"these displacements only with a {quantity} beyond the limits.")
    input_range = document.fit.input_range
    windows = [tuple(float(v) for v in edges) for edges in (current_limits, input_range)
               if edges is not None]
    clipped = False
    if windows:
        window = [min(edges[0] for edges in windows), max(edges[1] for edges in windows)]
        pad = 0.15 * (window[1] - window[0])
        window = (window[0] - pad, window[1] + pad)
        clipped = current.min() < window[0] or current.max() > window[1]
    if clipped:
        caption += (f" The {quantity} axis is cut at {window[0]:.3g}…{window[1]:.3g} {inp} (the "
                    f"limits and the identified input range).")
    figure = draw.inverse_figure(desired, current, units,
                                 f"Model {entry.name}: inverse compensator", (low, high),
                                 current_limits, window if clipped else None)
    return _rendered(f"inverse-{stem}", caption, figure, svg)


def _orders_cells(entry: ModelEntry, orders: OrdersBlock) -> tuple:
    """((N, L, validation nrmse) of every candidate, (N, L) chosen, penalty) of an orders
    block, or a DataError naming what it lacks."""
    lacking = []
    chosen = orders.chosen
    if chosen is None or chosen.play_order is None or chosen.deadzone_order is None:
        lacking.append("chosen.play_order and chosen.deadzone_order")
    if orders.penalty_per_parameter is None:
        lacking.append("penalty_per_parameter")
    for index, candidate in enumerate(orders.candidates):
        if None in (candidate.play_order, candidate.deadzone_order,
                    candidate.validation_nrmse_percent):
            lacking.append(f"candidates[{index}] play_order, deadzone_order and "
                           f"validation_nrmse_percent")
    if lacking:
        raise DataError(f"model {entry.name!r}: the model file's fit.orders block is "
                        f"malformed (it lacks {'; '.join(lacking)})")
    cells = tuple((c.play_order, c.deadzone_order, float(c.validation_nrmse_percent))
                  for c in orders.candidates)
    return cells, (chosen.play_order, chosen.deadzone_order), float(orders.penalty_per_parameter)


def _orders_figure(entry: ModelEntry, stem: str, orders: OrdersBlock, svg: bool) -> Figure:
    """The validation error of every model order ``--orders auto`` tried."""
    cells, chosen, penalty = _orders_cells(entry, orders)
    figure = draw.orders_figure(cells, chosen, f"Model {entry.name}: model orders tried")
    validation = entry.document.fit.validation
    source = (validation.source if validation is not None and validation.source is not None
              else "held-out data")
    caption = (
        f"Model {entry.name}: validation nrmse of every model order identify --orders auto "
        f"tried ({len(cells)} candidates, validated on "
        f"{source}); the outlined N = {chosen[0]}, "
        f"L = {chosen[1]} has the lowest score, validation nrmse × (1 + {penalty:g} × "
        f"parameters)."
    )
    return _rendered(f"orders-{stem}", caption, figure, svg)


def _input_sweep(low: float, high: float, samples_per_span: int = 400) -> tuple:
    """A current for the major loop: a lead-in from the centre to ``high`` and down to
    ``low`` (which leaves every play of a sweep as wide as the range on its lower branch),
    then ``low`` -> ``high`` -> ``low``. Returns (current, index of the first plotted
    sample)."""
    centre = 0.5 * (low + high)
    points = (centre, high, low, high, low)
    pieces = []
    for a, b in zip(points[:-1], points[1:]):
        count = max(2, int(round(samples_per_span * abs(b - a) / (high - low))))
        pieces.append(np.linspace(a, b, count, endpoint=False))
    pieces.append(np.array([points[-1]]))
    return np.concatenate(pieces), pieces[0].size + pieces[1].size


def _family_parameters_figure(entry: ModelEntry, stem: str, svg: bool) -> Figure:
    """A family's play weights, dead-zone weights and offset against temperature."""
    family = entry.document.model
    units = entry.document.units
    out = draw.unit_label(units.get("output"))
    temperatures = family.temperatures_c
    knots = ", ".join(f"{value:g}" for value in temperatures)
    offsets = family.offsets
    caption = (
        f"Model {entry.name}: a temperature family of {family.knots} knots ({knots} °C). Its "
        f"play weights p_0…p_{family.play_thresholds.size - 1} (top), dead-zone weights "
        f"(middle) and offset σ (bottom) at each knot (markers), interpolated linearly between "
        f"them (lines) and held at the nearest knot outside {temperatures[0]:g}…"
        f"{temperatures[-1]:g} °C. The offset goes from {_g(float(offsets[0]), 4)} {out} at "
        f"{temperatures[0]:g} °C to {_g(float(offsets[-1]), 4)} {out} at "
        f"{temperatures[-1]:g} °C."
    )
    figure = draw.family_parameters_figure(temperatures, family.play_weights,
                                           family.deadzone_weights, offsets, units,
                                           f"Model {entry.name}: parameters against "
                                           "temperature")
    return _rendered(f"family-{stem}", caption, figure, svg)


def _family_loops_figure(entry: ModelEntry, stem: str, current_limits: Optional[tuple],
                         svg: bool) -> Figure:
    """A family's major loop at every knot, on one axis."""
    document = entry.document
    family = document.model
    inp, out = draw.unit_label(document.units.get("input")), \
        draw.unit_label(document.units.get("output"))
    input_range = document.fit.input_range
    if input_range is not None and input_range[0] < input_range[1]:
        low, high = float(input_range[0]), float(input_range[1])
        source = "the identified input range"
    elif current_limits is not None:
        low, high = float(current_limits[0]), float(current_limits[1])
        source = "the current limits (the model file gives no input range)"
    else:
        raise DataError(f"model {entry.name!r}: the loops at the knots need the identified "
                        "input range (the model file's fit.input_range) or current limits, "
                        "and there is neither")
    current, first = _input_sweep(low, high)
    outputs = np.array([family.knot(k).predict(current) for k in range(family.knots)])
    drawn = outputs[:, first:]
    spans = "; ".join(f"{temperature:g} °C: {_g(float(row.min()), 4)}…{_g(float(row.max()), 4)}"
                      for temperature, row in zip(family.temperatures_c, drawn))
    caption = (
        f"Model {entry.name}: the major loop (displacement against "
        f"{input_quantity(document.units.get('input'))}) at each of the "
        f"{family.knots} knot temperatures, over {source} ({_g(low, 4)}…{_g(high, 4)} {inp}, "
        f"after a lead-in that sets every play on its lower branch). Output range {spans} "
        f"{out}."
    )
    figure = draw.family_loops_figure(current, outputs, family.temperatures_c, document.units,
                                      f"Model {entry.name}: loops at the knots", first)
    return _rendered(f"family-loops-{stem}", caption, figure, svg)


def _model_figures(entry: ModelEntry, stem: str, current_limits: Optional[tuple],
                   svg: bool) -> list:
    """The figures of a model: its fit (with a log), its inverse, its orders (when tried); of a
    temperature family, its parameters against temperature and its loops at the knots."""
    if entry.document.is_family:
        if entry.has_log:
            raise DataError(f"model {entry.name!r}: is a temperature family; comparing a model "
                            "with a log needs a single model")
        result = [_family_parameters_figure(entry, stem, svg),
                  _family_loops_figure(entry, stem, current_limits, svg)]
    else:
        result = [_fit_figure(entry, stem, svg)] if entry.has_log else []
        result.append(_inverse_figure(entry, stem, current_limits, svg))
    orders = entry.document.fit.orders
    if orders is not None and orders.candidates:
        result.append(_orders_figure(entry, stem, orders, svg))
    return result


def _unit_text(units: dict, role: str) -> str:
    """A run's unit as its captions name it (``(unit unknown)`` when the report does not know
    the run's actuator)."""
    unit = units.get(role)
    return draw.unit_label(unit) if unit else "(unit unknown)"


def _position_text(analysis: RunAnalysis) -> tuple:
    if analysis.position_column == "position_true":
        return "position x (true)", "the true position"
    return "position x (measured)", "the measured position"


def _steps_figure(run: RunEntry, analysis: RunAnalysis, stem: str, units: dict,
                  band: Optional[float], settle_s: float, svg: bool,
                  unknown: Optional[str] = None) -> Figure:
    """Step tracking with the ± band (when it is known), the error axis limited around it."""
    columns = run.columns
    out = _unit_text(units, "output")
    label, description = _position_text(analysis)
    steady = analysis.metrics.get("steady_state_band")
    error_max = float(np.max(np.abs(analysis.error)))
    if band is not None:
        limit = max(4.0 * band, 1.25 * steady) if steady is not None else 4.0 * band
    else:
        limit = 4.0 * steady if steady is not None and steady > 0 else error_max
    clipped = error_max > limit
    if steady is None:
        verdict = (f"there is no window where the reference has been constant for "
                   f"{settle_s:g} s, so no steady-state error")
    elif band is None:
        verdict = f"steady-state error max|e_T| = {_g(steady)} {out}"
    else:
        inside = "inside" if steady <= band else "outside"
        verdict = (f"steady-state error max|e_T| = {_g(steady)} {out}, {inside} the "
                   f"±{draw.band_text(band)} {out} band")
    with_band = f" with the ±{draw.band_text(band)} {out} band" if band is not None else ""
    caption = (
        f"Run {run.name}: step tracking, reference r, desired x_D and {description} (top); "
        f"tracking error e_T = x − x_D{with_band} (bottom; shaded where "
        f"the reference has been constant for at least {settle_s:g} s): {verdict}."
    )
    if band is None:
        caption += (" No band is drawn: band unknown, give its model file"
                    + (f" ({unknown})." if unknown else "."))
    if clipped:
        caption += (f" The error axis is limited to ±{limit:.3g} {out}; the transients after "
                    f"the steps (max |e_T| = {_g(error_max)} {out}) leave it.")
    figure = draw.step_tracking_figure(run.time, columns["reference"], columns["desired"],
                                       columns[analysis.position_column], analysis.settled,
                                       band, units, f"Run {run.name}: step tracking", label,
                                       limit if clipped else None)
    return _rendered(f"steps-{stem}", caption, figure, svg)


def _sines_figure(run: RunEntry, analysis: RunAnalysis, stem: str, units: dict,
                  svg: bool) -> Figure:
    """Sinusoid tracking through the heating cycle, with a zoom on the heating start."""
    columns = run.columns
    out = _unit_text(units, "output")
    label, description = _position_text(analysis)
    metrics = analysis.metrics
    phases = analysis.phases
    t0, t_end = float(run.time[0]), float(run.time[-1])
    zoom = (max(t0, phases.heating_start_s - _ZOOM_HALF_WIDTH_S),
            min(t_end, phases.heating_start_s + _ZOOM_HALF_WIDTH_S))
    ending = (f"cooling ends at {phases.cooling_end_s:.6g} s" if phases.cooling_end_reached
              else f"the temperature is not back to {phases.room_c:.4g} °C by the end of the "
                   f"record ({float(columns['temperature'][-1]):.4g} °C at "
                   f"{phases.cooling_end_s:.6g} s), which ends the cooling phase")
    caption = (
        f"Run {run.name}: sinusoid tracking through a heating cycle, desired x_D, "
        f"{description} and the temperature (top), e_T = x − x_D (middle), zoom on "
        f"{zoom[0]:.4g}–{zoom[1]:.4g} s around the heating start (bottom). From the "
        f"temperature column: heating starts at {phases.heating_start_s:.6g} s, ends at "
        f"{phases.heating_end_s:.6g} s ({phases.peak_c:.4g} °C), {ending} (dashed lines). "
        f"rms e_T room / heating / cooling: {_g(metrics.get('rms_room'))} / "
        f"{_g(metrics.get('rms_heating'))} / {_g(metrics.get('rms_cooling'))} {out}."
    )
    figure = draw.sine_tracking_figure(run.time, columns["reference"], columns["desired"],
                                       columns[analysis.position_column],
                                       columns["temperature"], phases.instants(), zoom, units,
                                       f"Run {run.name}: sinusoid tracking", label)
    return _rendered(f"sines-{stem}", caption, figure, svg)


def _adaptation_figure(run: RunEntry, analysis: RunAnalysis, stem: str, units: dict,
                       instants: list, svg: bool) -> Figure:
    """The parameter estimates over time."""
    columns = run.columns
    panels = draw.estimate_panels(columns, units)
    groups = ", ".join(_PANEL_NAMES[name] for name in _panel_keys(columns))
    if not analysis.fixed_estimates:
        what, note = "parameter adaptation", ""
    elif analysis.constant_estimates:
        what, note = "parameter estimates", (" Every estimate is constant: the fixed "
                                             "compensator (no adaptation).")
    else:
        what, note = "parameter estimates", (
            " The fixed compensator (no adaptation): the estimates move only with the "
            "measured temperature, as the temperature family's values there.")
    marks = " Dashed lines: the heating and cooling instants." if instants else ""
    caption = (f"Run {run.name}: {what} over time, {groups} "
               f"({len(panels)} panels).{note}{marks}")
    figure = draw.adaptation_figure(run.time, columns, units,
                                    f"Run {run.name}: parameter estimates", instants)
    return _rendered(f"adaptation-{stem}", caption, figure, svg)


def _current_figure(run: RunEntry, analysis: RunAnalysis, stem: str, settings: RunSettings,
                    instants: list, svg: bool) -> Figure:
    """The commanded current with the saturation limits (when they are known)."""
    units, limits = dict(settings.units or {}), settings.current_limits
    quantity = input_quantity(units.get("input"))
    if limits is None:
        caption = (f"Run {run.name}: commanded {quantity} i. "
                   f"{_limits_unknown(settings.unknown_reason)}; no saturation analysis for "
                   f"this run.")
    else:
        low, high = limits
        share = 100.0 * analysis.metrics["saturation_fraction"]
        whose = f"; {settings.source}" if settings.source is not None else ""
        caption = (f"Run {run.name}: commanded {quantity} i with the saturation limits "
                   f"{low:g} / {high:g} {_unit_text(units, 'input')} (dashed{whose}); the "
                   f"{quantity} is at "
                   f"a limit for {_g(share)} % of the samples.")
        if analysis.samples_beyond_limits:
            caption += (f" {analysis.samples_beyond_limits} samples exceed the limits: are "
                        f"they the run's?")
    figure = draw.current_figure(run.time, run.columns["input"], limits, units,
                                 f"Run {run.name}: commanded {quantity}", instants)
    return _rendered(f"current-{stem}", caption, figure, svg)


def _limits_unknown(reason: Optional[str]) -> str:
    """The captions' note on a run whose actuator the report does not know."""
    return (f"Limits unknown: give its model file ({reason})" if reason
            else "Limits unknown: give its model file")


def _run_figures(run: RunEntry, analysis: RunAnalysis, stem: str, settings: RunSettings,
                 settle_s: float, svg: bool) -> list:
    """The figures of a run, judged by its actuator's ``settings``: steps (step reference),
    sines (heated), adaptation (estimate columns), current (always)."""
    units = dict(settings.units or {})
    instants = analysis.phases.instants() if analysis.phases is not None else []
    result = []
    if analysis.steps:
        result.append(_steps_figure(run, analysis, stem, units, settings.error_band, settle_s,
                                    svg, settings.unknown_reason))
    if analysis.phases is not None:
        result.append(_sines_figure(run, analysis, stem, units, svg))
    if analysis.fixed_estimates is not None:
        result.append(_adaptation_figure(run, analysis, stem, units, instants, svg))
    result.append(_current_figure(run, analysis, stem, settings, instants, svg))
    return result


_PANEL_NAMES = {"sigma_hat": "the offset σ̂", "lambda_hat": "λ̂",
                "bounds": "the bound estimates b̂_L, b̂_U", "p_hat_": "the play weights p̂_j",
                "w_hat_": "the dead-zone weights ŵ_l"}


def _panel_keys(columns: dict) -> list:
    keys = [name for name in ("sigma_hat", "lambda_hat") if name in columns]
    if "b_L" in columns or "b_U" in columns:
        keys.append("bounds")
    keys += [prefix for prefix in ("p_hat_", "w_hat_")
             if any(name.startswith(prefix) for name in columns)]
    return keys


def _fit_metrics(block) -> tuple:
    """The :data:`FIT_METRICS` of a fit or validation block, in table order (None where
    absent)."""
    return (block.samples, block.nrmse_percent, block.max_error_percent_of_range,
            block.max_error_percent_of_peak, block.rms_error, block.fit_percent)


def _log_label(log: dict) -> str:
    """The name of one log of a several-log fit or validation (its file's name)."""
    source = log.get("source") or log.get("name") or "log"
    return str(source).replace("\\", "/").rsplit("/", 1)[-1]


def _logged_metrics(log: dict) -> tuple:
    """:func:`_fit_metrics` of one log's entry (a plain dict of the model file)."""
    return tuple(log.get(key) for key in FIT_METRICS)


def _identification_table(models: Sequence[ModelEntry]) -> Table:
    header = ("model", "data") + FIT_METRICS
    rows = []
    units = []
    for entry in models:
        fit = entry.document.fit
        metrics = _fit_metrics(fit)
        missing = [key for key, value in zip(FIT_METRICS, metrics) if value is None]
        if missing:
            raise DataError(f"model {entry.name!r}: the model file's fit block has no "
                            f"{', '.join(missing)} (the identification table needs them)")
        rows.append((entry.name, "identification") + metrics)
        # a model (or family) from several logs, validated on several: every log's own row
        for log in fit.extra.get("logs") or ():
            rows.append((entry.name, f"identification: {_log_label(log)}")
                        + _logged_metrics(log))
        if fit.validation is not None:
            rows.append((entry.name, "validation") + _fit_metrics(fit.validation))
            for log in fit.validation.extra.get("logs") or ():
                rows.append((entry.name, f"validation: {_log_label(log)}")
                            + _logged_metrics(log))
        if entry.log_name is not None and entry.log_is_identification_log is not True:
            # the named log the report shows it on, unless it is the one the fit block scores
            rows.append((entry.name, f"log: {entry.log_name}")
                        + _fit_metrics(_log_evaluation(entry)[0].fit))
        unit = draw.unit_label(entry.document.units.get("output"))
        if unit not in units:
            units.append(unit)
    caption = (f"Identification metrics from each model file's fit block: percentages of the "
               f"measured range or peak (max_error_percent_of_peak is the paper's percent model "
               f"error), rms_error in {' / '.join(units)}, samples after the warm-up.")
    if any(row[1].startswith("log: ") for row in rows):
        caption += (" A row 'log: NAME' scores the model on the log the report shows it on "
                    "(after its file's warm-up), where that is not known to be the log it was "
                    "identified from.")
    lagged = [f"{entry.name} (λ* = {_g(bandwidth, 4)} 1/s)" for entry in models
              for bandwidth in (quasi_static_lambda(entry.document),) if bandwidth is not None]
    if lagged:
        caption += (" Identified through a first-order lag, and scored through it: "
                    + ", ".join(lagged) + ".")
    return Table("identification", caption, header, tuple(rows))




_TRACKING_HEADER = ("run", "samples", "duration_s", "position", "rms_tracking_error",
                    "max_abs_tracking_error", "steady_state_band", "rms_room", "rms_heating",
                    "rms_cooling", "saturation_fraction", "estimates")


def _tracking_table(runs, analyses, settings, settle_s) -> Table:
    rows = []
    for run, analysis in zip(runs, analyses):
        m = analysis.metrics
        estimates = (None if analysis.fixed_estimates is None
                     else "fixed" if analysis.fixed_estimates else "adaptive")
        rows.append((run.name, int(run.time.size), float(run.time[-1] - run.time[0]),
                     analysis.position_column, m["rms_tracking_error"],
                     m["max_abs_tracking_error"], m.get("steady_state_band"), m.get("rms_room"),
                     m.get("rms_heating"), m.get("rms_cooling"), m["saturation_fraction"],
                     estimates))
    outs = [_unit_text(s.units or {}, "output") for s in settings]
    if len(set(outs)) == 1:
        out = outs[0]
    else:
        out = "each run's output unit (" + ", ".join(
            f"{run.name}: {unit}" for run, unit in zip(runs, outs)) + ")"
    judged = [None if s.current_limits is None else
              (s.current_limits, _unit_text(s.units or {}, "input"))
              for s in settings]
    quantities = {input_quantity((s.units or {}).get("input")) for s in settings}
    quantity = quantities.pop() if len(quantities) == 1 else "input"
    if len(set(judged)) == 1 and judged[0] is not None:
        (low, high), inp = judged[0]
        saturation = (f"saturation_fraction = share of samples with the {quantity} at {low:g} "
                      f"or {high:g} {inp}")
    else:
        parts = []
        for run, entry in zip(runs, judged):
            if entry is None:
                parts.append(f"{run.name}: limits unknown, give its model file")
            else:
                (low, high), inp = entry
                parts.append(f"{run.name}: {low:g} / {high:g} {inp}")
        saturation = (f"saturation_fraction = share of samples with the {quantity} at a limit "
                      f"of the run's own actuator ({'; '.join(parts)}"
                      + ("; – where unknown)" if None in judged else ")"))
    caption = (f"Tracking metrics of each run, on e_T = position − desired in {out} (the true "
               f"position where the run has it): steady_state_band = max|e_T| where the "
               f"reference has been constant for at least {settle_s:g} s (step runs), rms per "
               f"temperature phase found from the temperature column (heated runs), "
               f"{saturation}.")
    return Table("tracking", caption, _TRACKING_HEADER, tuple(rows))


def _same_reference(a: RunEntry, b: RunEntry) -> bool:
    if a.time.size != b.time.size:
        return False
    scale = max(1.0, float(np.max(np.abs(a.columns["reference"]))))
    return bool(np.allclose(a.time, b.time, rtol=0, atol=1e-9 * max(1.0, abs(a.time[-1])))
                and np.allclose(a.columns["reference"], b.columns["reference"], rtol=0,
                                atol=1e-9 * scale))


def _comparison_table(runs, analyses, units) -> Optional[Table]:
    rows = []
    for adaptive, a in zip(runs, analyses):
        if a.fixed_estimates is not False:
            continue
        for fixed, f in zip(runs, analyses):
            if f.fixed_estimates is not True or not _same_reference(adaptive, fixed):
                continue
            if None not in (adaptive.model_sha256, fixed.model_sha256) \
                    and adaptive.model_sha256 != fixed.model_sha256:
                continue  # another controller model: not this one's baseline
            for metric in ("rms_tracking_error", "rms_room", "rms_heating", "rms_cooling",
                           "steady_state_band"):
                mine, theirs = a.metrics.get(metric), f.metrics.get(metric)
                if mine is None or theirs is None:
                    continue
                ratio = mine / theirs if theirs > 0 else None
                rows.append((adaptive.name, fixed.name, metric, mine, theirs, ratio))
    if not rows:
        return None
    caption = (f"Adaptive against fixed compensator (--no-adapt) on the same reference, with "
               f"the same controller model where the runs record it: errors in "
               f"{draw.unit_label(units.get('output'))}, ratio = adaptive / fixed (below 1: "
               f"adaptation helps).")
    return Table("adaptive_vs_fixed", caption,
                 ("adaptive_run", "fixed_run", "metric", "adaptive", "fixed", "ratio"),
                 tuple(rows))


def build_report(models: Sequence[ModelEntry], runs: Sequence[RunEntry],
                 title: str = "msmatool report", current_limits=(-2.0, 2.0),
                 error_band: float = 2.0, settle_s: float = 1.0, svg: bool = False,
                 model_limits: Optional[Sequence] = None,
                 run_settings: Optional[Sequence[RunSettings]] = None) -> Report:
    """Build the report of identified models and runs.

    Parameters
    ----------
    models : sequence of ModelEntry
    runs : sequence of RunEntry
    title : str
    current_limits : (low, high)
        The runs' allowed current (±2 A in the paper), input units: drawn in the current
        figures and used for the saturation fraction.
    error_band : float
        Half-width of the steady-state band of the step figures, output units (2 µm in the
        paper).
    settle_s : float
        A step run's steady-state windows: where the reference has been constant this long.
    svg : bool
        Also render every figure as SVG (``Figure.svg``; written by :meth:`Report.write_figures`).
    model_limits : sequence of (low, high) or None, optional
        One per model: its own input limits, drawn on its figures (None in it: unknown);
        without it every model gets ``current_limits``.
    run_settings : sequence of RunSettings, optional
        One per run: the limits, band and units of the run's own actuator (unknown ones leave
        its saturation analysis and band out, and the captions say so); without it every run
        gets ``current_limits``, ``error_band`` and the first model's units.

    Returns
    -------
    Report

    Raises
    ------
    DataError
        No model and no run; an entry lacks what one of its figures or tables needs.
    ConfigError
        Bad current limits, band or settle time.
    """
    models, runs = tuple(models), tuple(runs)
    if not models and not runs:
        raise DataError("a report needs at least one model or run")
    for index, entry in enumerate(models):
        if not isinstance(entry, ModelEntry):
            raise DataError(f"models[{index}] is a {type(entry).__name__}, not a ModelEntry")
    for index, entry in enumerate(runs):
        if not isinstance(entry, RunEntry):
            raise DataError(f"runs[{index}] is a {type(entry).__name__}, not a RunEntry")
    limits = check_current_limits(current_limits)
    error_band = check_positive("error_band", error_band)
    settle_s = check_positive("settle_s", settle_s)
    if model_limits is None:
        model_limits = [limits] * len(models)
    else:
        model_limits = [None if value is None else check_current_limits(value)
                        for value in model_limits]
        if len(model_limits) != len(models):
            raise DataError(f"model_limits has {len(model_limits)} entries for "
                            f"{len(models)} models")
    units = dict(models[0].document.units) if models else dict(DEFAULT_UNITS)
    if run_settings is None:
        run_settings = [RunSettings(limits, error_band, units)] * len(runs)
    else:
        run_settings = list(run_settings)
        if len(run_settings) != len(runs):
            raise DataError(f"run_settings has {len(run_settings)} entries for "
                            f"{len(runs)} runs")
        for index, entry in enumerate(run_settings):
            if not isinstance(entry, RunSettings):
                raise DataError(f"run_settings[{index}] is a {type(entry).__name__}, not "
                                "RunSettings")

    figures, tables = [], []
    model_keys, run_keys = _Keys(), _Keys()
    for entry, own in zip(models, model_limits):
        figures += _model_figures(entry, model_keys.stem(entry.name), own, svg)
    if models:
        tables.append(_identification_table(models))

    analyses = []
    for run, settings in zip(runs, run_settings):
        analysis = analyse_run(run, settings.current_limits, settle_s)
        analyses.append(analysis)
        figures += _run_figures(run, analysis, run_keys.stem(run.name), settings, settle_s,
                                svg)
    if runs:
        tables.append(_tracking_table(runs, analyses, run_settings, settle_s))
        comparison = _comparison_table(runs, analyses, dict(run_settings[0].units or {}))
        if comparison is not None:
            tables.append(comparison)
    return Report(title=str(title), figures=tuple(figures), tables=tuple(tables))
