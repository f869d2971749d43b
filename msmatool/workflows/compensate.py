"""``compensate``: a desired displacement through the inverse model, the current to command."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from msmatool.errors import DataError

from msmatool.workflows.inputs import (
    LogSpec, check_output, check_units, load_model, read_table, write_output,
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
        Add ``round_trip_error`` = model(compensator(desired)) - desired.
    output_path : str, optional
    """

    model: object  # a model file's path, or a ModelDocument
    trajectory: LogSpec
    round_trip: bool = False
    output_path: Optional[str] = None


@dataclass(frozen=True, eq=False)
class CompensateOutcome:
    document: object
    columns: dict
    warnings: tuple
    output_path: Optional[str]

    def csv(self, progress=None):
        """The CSV text as chunks (:func:`~msmatool.formats.tables.csv_chunks`)."""
        from msmatool.formats.tables import csv_chunks

        return csv_chunks(self.columns, progress=progress)

    def csv_bytes(self, progress=None):
        """The CSV as chunks of bytes, for a file
        (:func:`~msmatool.formats.tables.csv_byte_chunks`: no text to encode again)."""
        from msmatool.formats.tables import csv_byte_chunks

        return csv_byte_chunks(self.columns, progress=progress)

    @property
    def max_round_trip_error(self) -> Optional[float]:
        errors = self.columns.get("round_trip_error")
        return None if errors is None else float(np.max(np.abs(errors)))

    def summary(self) -> str:
        current, units = self.columns["input"], self.document.units
        message = (f"compensated {current.size} samples: current {current.min():.4g} .. "
                   f"{current.max():.4g} {units['input']}")
        if self.max_round_trip_error is not None:
            message += (f", max round-trip error {self.max_round_trip_error:.3g} "
                        f"{units['output']}")
        return message


def run_compensate(request: CompensateRequest, progress=None) -> CompensateOutcome:
    """The inverse model's current for every desired sample (CSV ``time,desired,current``)."""
    from msmatool.formats.logs import extract_signals

    report = progress or (lambda stage, done, total: None)
    check_output(request.output_path, request.model, request.trajectory.source)
    # the trajectory before the model, as predict does (the model brings numba's compiled
    # kernels, which would otherwise be resident under the CSV parser's peak)
    spec = request.trajectory
    table = read_table(spec.source)
    column = spec.columns.get("desired")
    if column is None:
        names = [name.lower() for name in table.names]
        column = "desired" if "displacement" not in names and "desired" in names else "displacement"
    signals = extract_signals(table, {"desired": column}, time=spec.time, rate_hz=spec.rate_hz,
                              nan=spec.nan, resample=spec.resample)
    document = load_model(request.model)
    check_units("output", signals.units["desired"], document.units["output"], signals.source)
    desired = signals.values["desired"]
    report("compensate", 0, 1)
    current = document.model.inverse().compensate(desired)
    if not np.all(np.isfinite(current)):
        row = int(np.argmax(~np.isfinite(current)))
        raise DataError(f"{signals.source}: sample {row}: the desired displacement "
                        f"{desired[row]:g} gives no finite input through the inverse model "
                        "(check its range and units)")
    columns = {"time": signals.time, "desired": desired, "input": current}
    if request.round_trip:
        columns["round_trip_error"] = document.model.predict(current) - desired
    warnings = list(signals.warnings)
    output_range = document.fit.output_range
    if output_range and (desired.min() < output_range[0] or desired.max() > output_range[1]):
        warnings.append(f"the desired displacement [{desired.min():g}, {desired.max():g}] leaves "
                        f"the identified range [{output_range[0]:g}, {output_range[1]:g}]: the "
                        "model extrapolates there")
    outcome = CompensateOutcome(document, columns, tuple(warnings), None)
    written = write_output(request.output_path, outcome.csv_bytes(report))
    return CompensateOutcome(document, columns, tuple(warnings), written)
