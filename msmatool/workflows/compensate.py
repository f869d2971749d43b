"""``compensate``: a desired displacement through the inverse model, the current to command.

A temperature family (docs/design.md §7) is inverted along a temperature, one value for the
whole trajectory or a column of the trajectory file, sample by sample and exactly
(:meth:`~msmatool.hysteresis.family.MPIMFamily.compensate`); the temperature is resolved as
``predict`` resolves it (:func:`~msmatool.workflows.predict.resolve_temperature`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from msmatool.errors import DataError
from msmatool.units import input_quantity
from msmatool.warning_texts import warned
from msmatool.workflows import text
from msmatool.workflows.inputs import (
    ColumnsCsv, LogSpec, check_output, check_units, load_model, model_column_units, model_name,
    output_size_warnings, read_table, refuse_column_as_output, write_output,
)
from msmatool.workflows.predict import (
    TEMPERATURE_ROLE, TemperatureUse, check_temperature_options, resolve_temperature,
)


@dataclass(frozen=True)
class CompensateRequest:
    """Compensate a desired trajectory with the inverse of the model file's model.

    Attributes
    ----------
    model : str or ModelDocument
        The model file (its path), or the document already read.
    trajectory : LogSpec
        With one role, ``desired``; its column None means ``displacement``, else ``desired``.
    round_trip : bool
        Add ``round_trip_error`` = model(compensator(desired)) - desired (for a model
        identified through a lag, the model's output through it from the first desired
        position).
    output_path : str, optional
    temperature_c : float, optional
        The temperature of the whole trajectory, °C (a family only).
    temperature_column : str, optional
        The trajectory file's temperature column (°C), name or 0-based index (a family only).

    Raises
    ------
    UsageError
        Both a temperature and a temperature column, or a temperature that is not finite.
    """

    model: object  # a model file's path, or a ModelDocument
    trajectory: LogSpec
    round_trip: bool = False
    output_path: Optional[str] = None
    temperature_c: Optional[float] = None
    temperature_column: Optional[str] = None

    def __post_init__(self):
        check_temperature_options(self.temperature_c, self.temperature_column)


@dataclass(frozen=True, eq=False)
class CompensateOutcome(ColumnsCsv):
    """The compensator's current for every desired sample.

    Attributes
    ----------
    document : ModelDocument
    columns : dict name -> (n,) array
        ``time``, ``desired``, (``temperature`` for a family), ``input``, and
        ``round_trip_error`` when asked.
    warnings : tuple of str
    output_path : str or None
        The CSV written.
    temperature : TemperatureUse or None
        A family's temperature.
    log_columns : tuple of LogColumns
        The trajectory's columns and their units.
    """

    document: object
    columns: dict
    warnings: tuple
    output_path: Optional[str]
    temperature: Optional[TemperatureUse] = None
    log_columns: tuple = ()

    @property
    def column_units(self) -> dict:
        """The unit of each column (the model's input and output units, s and °C)."""
        units = self.document.units
        return {"time": "s", "desired": units["output"], "temperature": "C",
                "input": units["input"], "round_trip_error": units["output"]}

    @property
    def max_round_trip_error(self) -> Optional[float]:
        errors = self.columns.get("round_trip_error")
        return None if errors is None else float(np.max(np.abs(errors)))

    def summary(self) -> str:
        from msmatool.formats.modelfile import quasi_static_lambda

        current, units = self.columns["input"], self.document.units
        message = f"compensated {current.size} samples"
        if self.temperature is not None:
            message += f" {self.temperature.description}"
        bandwidth = quasi_static_lambda(self.document)
        if bandwidth is not None:
            message += f" through the inverse of its lag (lambda* = {bandwidth:.4g} 1/s)"
        message += (f": {input_quantity(units['input'])} {current.min():.4g} .. "
                    f"{current.max():.4g} {units['input']}")
        if self.max_round_trip_error is not None:
            message += (f", max round-trip error {self.max_round_trip_error:.3g} "
                        f"{units['output']}")
        return "\n".join(text.columns_lines(self.log_columns) + [message])


def run_compensate(request: CompensateRequest, progress=None) -> CompensateOutcome:
    """The inverse model's input for every desired sample (CSV ``time [s],desired [um],
    input [A]`` in the model's units; a family's with ``temperature [C]`` before the input).

    Raises
    ------
    UsageError
        A temperature for a single model.
    ModelError
        A family without a temperature.
    DataError
        A desired sample with no finite input through the inverse.
    """
    from msmatool.formats.logs import extract_signals
    from msmatool.formats.modelfile import quasi_static_lambda
    from msmatool.hysteresis.evaluate import predicted_displacement
    from msmatool.hysteresis.lagged import quasi_static_output

    report = progress or (lambda stage, done, total: None)
    check_output(request.output_path, request.model, request.trajectory.source)
    # the trajectory before the model, as predict does (the model brings numba's compiled
    # kernels, which would otherwise be resident under the CSV parser's peak)
    spec = request.trajectory
    table = read_table(spec.source, decimal=spec.decimal)
    refuse_column_as_output(request.output_path, table)
    column = spec.columns.get("desired")
    if column is None:
        names = [name.lower() for name in table.names]
        column = "desired" if "displacement" not in names and "desired" in names else "displacement"
    selectors = {"desired": column}
    if request.temperature_column is not None:
        selectors[TEMPERATURE_ROLE] = request.temperature_column
    signals = extract_signals(table, selectors, time=spec.time, rate_hz=spec.rate_hz,
                              nan=spec.nan, resample=spec.resample,
                              units=dict(spec.units) or None)
    document = load_model(request.model)
    signals = signals.with_default_units(model_column_units(document, ("desired",)))
    check_units("output", signals.units["desired"], document.units["output"], signals.source)
    desired = signals.values["desired"]
    temperature = resolve_temperature(document, model_name(request.model), "compensate",
                                      signals, desired.size, request.temperature_c,
                                      request.temperature_column)
    report("inverse model", 0, 1)
    bandwidth = quasi_static_lambda(document)
    # a model identified through a lag: the lag is inverted too (a one-sample preview of the
    # trajectory), so that the lagged model follows the desired displacement from its start
    static_target = (desired if bandwidth is None
                     else quasi_static_output(signals.time, desired, bandwidth))
    if temperature is None:
        current = document.model.inverse().compensate(static_target)
    else:
        current, _ = document.model.compensate(static_target, temperature.values)
    if not np.all(np.isfinite(current)):
        row = int(np.argmax(~np.isfinite(current)))
        raise DataError(f"{signals.source}: sample {row}: the desired displacement "
                        f"{desired[row]:g} gives no finite input through the inverse model "
                        "(check its range and units)")
    columns = {"time": signals.time, "desired": desired}
    if temperature is not None:
        columns["temperature"] = temperature.values
    columns["input"] = current
    if request.round_trip:
        # the actuator starts at the first desired position
        predicted = predicted_displacement(
            document.model, signals.time, current, bandwidth,
            None if temperature is None else temperature.values, measured=desired,
            first_scored=0)
        columns["round_trip_error"] = predicted - desired
    warnings = list(signals.warnings)
    if temperature is not None and temperature.warning:
        warnings.append(temperature.warning)
    output_range = document.fit.output_range
    if output_range and (desired.min() < output_range[0] or desired.max() > output_range[1]):
        warnings.append(warned(
            "desired_outside_range", f"the desired displacement [{desired.min():g}, "
            f"{desired.max():g}] leaves the identified range [{output_range[0]:g}, "
            f"{output_range[1]:g}], where the model extrapolates"))
    input_range, unit = document.fit.input_range, document.units["input"]
    if input_range and (current.min() < input_range[0] or current.max() > input_range[1]):
        warnings.append(warned(
            "input_outside_range", f"the input it commands [{current.min():g}, "
            f"{current.max():g}] {unit} leaves the identified input range "
            f"[{input_range[0]:g}, {input_range[1]:g}] {unit}, beyond what the log drove the "
            "actuator with (and the limits a plant of this model takes)"))
    outcome = CompensateOutcome(document, columns, tuple(warnings), None, temperature,
                                (signals.columns(),))
    written = write_output(request.output_path, outcome.table(report))
    return replace(outcome, output_path=written,
                   warnings=outcome.warnings + output_size_warnings(written))
