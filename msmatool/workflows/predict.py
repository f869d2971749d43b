"""``predict``: a model's prediction of a log, with the evaluation ``identify --validate`` makes.

A temperature family (docs/design.md §7) predicts along a temperature: one value for the whole
log, or a column of it. :func:`resolve_temperature` (shared with ``compensate``) decides it,
and refuses a family without one, a single model with one, and both at once.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from msmatool.errors import DataError, ModelError, UsageError
from msmatool.warning_texts import warned
from msmatool.workflows import text
from msmatool.workflows.inputs import (
    ColumnsCsv, LogSpec, check_output, check_units, load_model, model_column_units, model_name,
    output_size_warnings, require_finite, write_output,
)

#: the role of a log's temperature column (°C)
TEMPERATURE_ROLE = "temperature"
#: units a temperature column's header may state (all °C)
CELSIUS_UNITS = ("C", "degC", "°C")


def check_temperature_options(temperature_c: Optional[float],
                              temperature_column: Optional[str]) -> None:
    """A UsageError for a temperature and a temperature column given together, or a
    temperature that is not a finite number (°C)."""
    if temperature_c is not None and temperature_column is not None:
        raise UsageError("a temperature and a temperature column were both given: give one",
                         setting="temperature")
    if temperature_c is not None and (isinstance(temperature_c, bool)
                                      or not isinstance(temperature_c, numbers.Real)
                                      or not math.isfinite(temperature_c)):
        raise UsageError(f"the temperature must be a finite number of °C, got {temperature_c!r}",
                         setting="temperature")


def single_model_given_a_temperature(model_source: str,
                                     temperature_c: Optional[float]) -> UsageError:
    """The UsageError of a temperature (``temperature_c``, else a column) given with a single
    model (predict, compensate, replay)."""
    return UsageError(f"{model_source}: holds a single model, not a temperature family: a "
                      "temperature applies to a family only",
                      setting="temperature" if temperature_c is not None
                      else "temperature_column")


def require_celsius(signals) -> None:
    """A DataError when the temperature column of ``signals`` (role :data:`TEMPERATURE_ROLE`)
    states another unit than °C in its header (predict, compensate, replay)."""
    unit = signals.units.get(TEMPERATURE_ROLE)
    if unit and unit not in CELSIUS_UNITS:
        raise DataError(f"{signals.source}: the temperature column "
                        f"'{signals.names[TEMPERATURE_ROLE]}' is in {unit}, but the family's "
                        "knot temperatures are in °C")


def with_temperature_column(spec: LogSpec, temperature_column: Optional[str]) -> LogSpec:
    """The log read with its temperature column too (role :data:`TEMPERATURE_ROLE`), when one
    is named."""
    if temperature_column is None:
        return spec
    return replace(spec, columns={**dict(spec.columns), TEMPERATURE_ROLE: temperature_column})


@dataclass(frozen=True, eq=False)
class TemperatureUse:
    """The temperature a family is run at, sample by sample.

    Attributes
    ----------
    values : (n,) array, °C
        One per sample (a single temperature repeated).
    outside : int
        Samples outside the family's knots, where it is held at the nearest knot.
    warning : str or None
        Saying so, when ``outside`` > 0.
    description : str
        Where the temperature comes from, for a summary (``at 37 °C``, ``along the column
        'temperature' (22 to 52 °C)``).
    """

    values: np.ndarray
    outside: int
    warning: Optional[str]
    description: str


def resolve_temperature(document, model_source: str, command: str, signals, samples: int,
                        temperature_c: Optional[float],
                        temperature_column: Optional[str]) -> Optional[TemperatureUse]:
    """The temperature of every sample for a family; None for a single model.

    Parameters
    ----------
    document : ModelDocument
    model_source : str
        How messages name the model file.
    command : str
        ``"predict"`` or ``"compensate"``, for the messages.
    signals : msmatool.formats.logs.Signals
        The log (or trajectory), with the role :data:`TEMPERATURE_ROLE` when
        ``temperature_column`` is given (its NaN policy has applied to it).
    samples : int
        The log's samples.
    temperature_c : float, optional
        One temperature for every sample, °C.
    temperature_column : str, optional
        The column ``signals`` holds the temperature of.

    Raises
    ------
    UsageError
        A temperature for a single model.
    ModelError
        A family without a temperature.
    DataError
        A temperature column whose header gives another unit than °C.
    """
    given = temperature_c is not None or temperature_column is not None
    if not document.is_family:
        if given:
            raise single_model_given_a_temperature(model_source, temperature_c)
        return None
    from msmatool.formats.modelfile import knots_text

    family = document.model
    if not given:
        raise ModelError(f"{model_source}: is a temperature family ({knots_text(family)}); "
                         f"{command} needs the temperature of every sample, one in °C for all "
                         f"or a column of {signals.source}", remedy="temperature")
    low, high = float(family.temperatures_c[0]), float(family.temperatures_c[-1])
    if temperature_c is not None:
        values = np.full(samples, float(temperature_c))
        outside = samples if bool(family.outside(temperature_c)) else 0
        nearest = low if temperature_c < low else high
        warning = (warned("outside_knots", f"the temperature {temperature_c:g} °C is outside "
                          f"the family's knots ({low:g} to {high:g} °C), so the model is held "
                          f"at the {nearest:g} °C knot for all {samples} samples")
                   if outside else None)
        return TemperatureUse(values, outside, warning, f"at {temperature_c:g} °C")
    require_celsius(signals)
    values = np.asarray(signals.values[TEMPERATURE_ROLE], dtype=np.float64)
    beyond = family.outside(values)
    outside = int(np.count_nonzero(beyond))
    warning = None
    if outside:
        warning = warned("outside_knots", f"{outside} of {samples} samples of "
                         f"{signals.source} have a temperature outside the family's knots "
                         f"({low:g} to {high:g} °C; they reach {values[beyond].min():g} to "
                         f"{values[beyond].max():g} °C), where the model is held at the "
                         "nearest knot")
    description = (f"along the column '{signals.names[TEMPERATURE_ROLE]}' "
                   f"({values.min():g} to {values.max():g} °C)")
    return TemperatureUse(values, outside, warning, description)


def read_log_and_model(log: LogSpec, model, command: str, temperature_c: Optional[float],
                       temperature_column: Optional[str], output_path: Optional[str] = None):
    """A log (with its temperature column, if one is named), then the model in its units, then
    a family's temperature along it: (Signals, ModelDocument, TemperatureUse or None).

    The log is read first: the model and its evaluation bring numba and its compiled kernels,
    which would otherwise be resident under the parser's peak (a 10-million-row log: 0.84 GB
    at most resident instead of 1.01 GB), and a bad log is reported before a bad model.
    ``command`` names the command in the messages (see :func:`resolve_temperature`);
    ``output_path``, the file it writes, must not name a column of the log."""
    signals = with_temperature_column(log, temperature_column).read(output_path=output_path)
    document = load_model(model)
    signals = signals.with_default_units(model_column_units(document))
    for role in ("input", "output"):
        if role not in signals.units:  # a log without a measured displacement
            continue
        check_units(role, signals.units[role], document.units[role], signals.source)
    temperature = resolve_temperature(document, model_name(model), command, signals,
                                      signals.values["input"].size, temperature_c,
                                      temperature_column)
    return signals, document, temperature


@dataclass(frozen=True, eq=False)
class FamilyAlongTemperature:
    """A family run along one temperature signal, offering what
    :func:`~msmatool.hysteresis.evaluate.evaluate_model` asks of a model: ``predict(current)``
    (:meth:`MPIMFamily.predict <msmatool.hysteresis.family.MPIMFamily.predict>`, exact along
    the signal), ``input_offset`` and ``play.thresholds`` (shared by every knot).

    Attributes
    ----------
    family : MPIMFamily
    temperature_c : (n,) array, °C
    """

    family: object
    temperature_c: np.ndarray

    @property
    def input_offset(self) -> float:
        return self.family.input_offset

    @property
    def play(self):
        """The plays of the first knot: their thresholds and initial state are every knot's."""
        return self.family.knot(0).play

    def predict(self, current) -> np.ndarray:
        return self.family.predict(current, self.temperature_c)


@dataclass(frozen=True)
class PredictRequest:
    """Predict ``log`` with a model.

    Attributes
    ----------
    model : str or ModelDocument
        The model file (its path), or the document already read.
    log : LogSpec
    warmup_s : float, optional
        Seconds excluded from the metrics; None: until every play has forgotten its state.
    output_path : str, optional
        CSV to write: ``time [s],input [V],measured [um],predicted [um],error [um]`` in the
        model's units (:attr:`PredictOutcome.column_units`; a family's with
        ``temperature [C]`` after the input); without a measurement, ``time``, ``input`` and
        ``predicted`` only (no empty columns, which would not read back as a log).
    temperature_c : float, optional
        The temperature of the whole log, °C (a family only).
    temperature_column : str, optional
        The log's temperature column (°C), name or 0-based index (a family only).
    metrics_optional : bool
        Predict without metrics (:attr:`PredictOutcome.metrics_skipped` says why) a log that
        has no measured displacement (its role ``output`` in ``log.optional``, and the column
        absent) or a constant one; False: such a log is an error (batch predict).

    Raises
    ------
    UsageError
        Both a temperature and a temperature column, or a temperature that is not finite.
    """

    model: object  # a model file's path, or a ModelDocument
    log: LogSpec
    warmup_s: Optional[float] = None
    output_path: Optional[str] = None
    temperature_c: Optional[float] = None
    temperature_column: Optional[str] = None
    metrics_optional: bool = False

    def __post_init__(self):
        check_temperature_options(self.temperature_c, self.temperature_column)


@dataclass(frozen=True, eq=False)
class PredictOutcome(ColumnsCsv):
    """The evaluation (:class:`~msmatool.hysteresis.validation.Validation`), the glitches, the
    prediction's columns and what was written; without metrics (``evaluation`` and
    ``glitches`` None), ``metrics_skipped`` says why."""

    document: object
    source: str
    evaluation: object
    glitches: object
    columns: dict
    warnings: tuple
    output_path: Optional[str]
    temperature: Optional[TemperatureUse] = None
    metrics_skipped: Optional[str] = None
    log_columns: tuple = ()  # the log's LogColumns: its columns and their units

    def to_dict(self) -> dict:
        evaluation = self.evaluation
        if evaluation is None:
            result = {**text.columns_entries(self.log_columns), "warmup_s": None,
                      "metrics": None, "metrics_skipped": self.metrics_skipped,
                      "mean_error": None, "nrmse_without_mean_error_percent": None,
                      "glitches": None}
        else:
            result = {
                **text.columns_entries(self.log_columns),
                "warmup_s": evaluation.start_s, "metrics": evaluation.fit.to_dict(),
                "mean_error": evaluation.mean_error,
                "nrmse_without_mean_error_percent": evaluation.nrmse_without_mean_error_percent,
                "glitches": self.glitches.to_dict()}
        if self.temperature is not None:
            values = self.temperature.values
            result["temperature_c"] = {"min": float(values.min()), "max": float(values.max()),
                                       "samples_outside_knots": self.temperature.outside}
        return result

    @property
    def column_units(self) -> dict:
        """The unit of each column (the model's input and output units, s and °C)."""
        units = self.document.units
        return {"time": "s", "input": units["input"], "temperature": "C",
                "measured": units["output"], "predicted": units["output"],
                "error": units["output"]}

    def summary(self, model_name: str) -> str:
        from msmatool.formats.modelfile import quasi_static_lambda

        evaluation = self.evaluation
        bandwidth = quasi_static_lambda(self.document)
        lag = "" if bandwidth is None else f" through its lag (lambda* = {bandwidth:.4g} 1/s)"
        title = (f"{self.source} with {model_name}"
                 f"{'' if self.temperature is None else ' ' + self.temperature.description}{lag}")
        if evaluation is None:
            return "\n".join(text.columns_lines(self.log_columns) + [text.rows(
                title, [("samples", f"{self.columns['time'].size}"),
                        ("metrics", "none (see above)")])])
        return "\n".join(text.columns_lines(self.log_columns) + [text.metrics_lines(
            f"{title} (warm-up {evaluation.start_s:g} s)",
            evaluation.fit.to_dict(), self.document.units["output"],
            [text.mean_error_row(evaluation, self.document.units["output"])])])

    @property
    def notes(self) -> tuple:
        """Why no metrics were computed, for a log without a measurement (a constant one is
        a warning)."""
        if self.metrics_skipped is None or "measured" in self.columns:
            return ()
        return (self.metrics_skipped,)


def _why_no_metrics(request: PredictRequest, signals, measured, model) -> Optional[str]:
    """Why the log is predicted without metrics (None: with them): no measured displacement,
    or a constant one after the warm-up, when the request allows it."""
    from msmatool.hysteresis.evaluate import resolve_warmup

    if not request.metrics_optional:
        return None
    if measured is None:
        return (f"{signals.source} has no measured displacement (no column "
                f"'{request.log.columns['output']}'): the prediction is written without the "
                "measured and error columns, and no metrics were computed")
    current = np.asarray(signals.values["input"]) - model.input_offset
    start, _ = resolve_warmup(signals.time, current, model.play.thresholds, request.warmup_s)
    if start < measured.size and measured[start:].max() != measured[start:].min():
        return None
    return warned("measured_constant", f"the measured displacement (column "
                  f"'{signals.names['output']}') is constant after the warm-up, so no metrics "
                  "were computed (they are relative to its range)")


def run_predict(request: PredictRequest, progress=None) -> PredictOutcome:
    """The model's prediction of the log and its metrics after the warm-up (a family's along
    the request's temperature); without metrics where the request allows it
    (:attr:`PredictRequest.metrics_optional`).

    Raises
    ------
    UsageError
        A temperature for a single model.
    ModelError
        A family without a temperature.
    """
    from msmatool.formats.modelfile import quasi_static_lambda

    report = progress or (lambda stage, done, total: None)
    check_output(request.output_path, request.model, request.log.source)
    signals, document, temperature = read_log_and_model(
        request.log, request.model, "predict", request.temperature_c, request.temperature_column,
        request.output_path)
    current, measured = signals.values["input"], signals.values.get("output")
    report("model prediction", 0, 1)
    model = (document.model if temperature is None
             else FamilyAlongTemperature(document.model, temperature.values))
    warnings = list(signals.warnings)
    if temperature is not None and temperature.warning:
        warnings.append(temperature.warning)
    skipped = _why_no_metrics(request, signals, measured, model)
    columns = {"time": signals.time, "input": current}
    if temperature is not None:
        columns["temperature"] = temperature.values
    if skipped is None:
        evaluation, glitches = _evaluated(model, signals, document, request, warnings)
        columns.update({"measured": measured, "predicted": evaluation.predicted,
                        "error": measured - evaluation.predicted})
    else:
        from msmatool.hysteresis.evaluate import predicted_displacement

        evaluation = glitches = None
        # nothing scored, so no measured sample to restart a lag from: it runs from rest
        predicted = predicted_displacement(model, signals.time, current,
                                           quasi_static_lambda(document), measured=None,
                                           first_scored=current.size)
        if measured is None:
            columns["predicted"] = predicted
        else:  # constant: a warning (a planned input without a measurement is not one)
            warnings.append(skipped)
            columns.update({"measured": measured, "predicted": predicted,
                            "error": measured - predicted})
    outcome = PredictOutcome(document=document, source=signals.source, evaluation=evaluation,
                             glitches=glitches, columns=columns, warnings=tuple(warnings),
                             output_path=None, temperature=temperature, metrics_skipped=skipped,
                             log_columns=(signals.columns(),))
    if request.output_path is None:
        return outcome
    write_output(request.output_path, outcome.table(report))
    return replace(outcome, output_path=request.output_path,
                   warnings=outcome.warnings + output_size_warnings(request.output_path))


def _evaluated(model, signals, document, request: PredictRequest, warnings: list):
    """The evaluation of the model on the log and its glitches; their warnings appended to
    ``warnings``."""
    from msmatool.formats.modelfile import quasi_static_lambda
    from msmatool.hysteresis.identification import find_glitches
    from msmatool.hysteresis.validation import validate_log

    current, measured = signals.values["input"], signals.values["output"]
    evaluation = validate_log(model, signals.time, current, measured, signals.source,
                              warmup_s=request.warmup_s,
                              bandwidth_per_s=quasi_static_lambda(document))
    require_finite({**evaluation.fit.to_dict(), "mean_error": evaluation.mean_error},
                   f"{signals.source} with the model")
    if evaluation.warning:
        warnings.append(evaluation.warning)
    glitches = find_glitches(signals.time, measured, evaluation.predicted,
                             start=evaluation.start_sample)
    message = glitches.message(document.units.get("output", ""))
    if message:
        warnings.append(message)
    return evaluation, glitches
