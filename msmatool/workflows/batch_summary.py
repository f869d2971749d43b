"""What a batch reports: the kinds of batch, each log's summary row, the outcome and summary.csv.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from typing import Optional

SUMMARY_NAME = "summary.csv"

# ----------------------------------------------------------------------------- rows
@dataclass(frozen=True)
class BatchKind:
    """What one kind of batch makes of each log: its summary's own columns (before
    ``seconds``), the column naming the file it writes and that file's suffix, and whether
    ``--resume`` applies (then a ``resumed`` column follows ``status``)."""

    command: str
    metrics: tuple
    output_column: str
    suffix: str
    resumable: bool = False
    item_column: str = "log"  # what each row is of: a log, or a model (batch simulate)

    @property
    def columns(self) -> tuple:
        """The columns of its summary.csv (and the keys of a row's JSON), in order."""
        return ("name", self.item_column, f"{self.item_column}_sha256", "status",
                *(("resumed",) if self.resumable else ()), *self.metrics, "seconds",
                self.output_column, "warnings", "error")


IDENTIFY = BatchKind("identify", (
    "play_order", "deadzone_order", "bandwidth_per_s", "nrmse_percent",
    "max_error_percent_of_range", "validation_nrmse_percent", "validation_max_error_percent_of_range"), "model", ".json",
    resumable=True)
PREDICT = BatchKind("predict", (
    "nrmse_percent", "max_error_percent_of_range", "mean_error",
    "nrmse_without_mean_error_percent", "glitches"), "predictions", ".csv")
SIMULATE = BatchKind("simulate", (
    "rms_tracking_error", "max_abs_tracking_error", "saturation_fraction", "steady_state_band",
    "rms_room", "rms_heating", "rms_cooling"), "run", ".csv", item_column="model")
#: batch identify's summary columns
SUMMARY_COLUMNS = IDENTIFY.columns


@dataclass(frozen=True)
class BatchRow:
    """One log's line of the summary.

    Attributes
    ----------
    metrics : dict
        The kind's own columns (:attr:`BatchKind.metrics`); absent ones are empty cells.
    output : str, optional
        The file written for the log (model file, predictions).
    """

    name: str
    log: str
    log_sha256: Optional[str] = None
    status: str = "ok"
    resumed: bool = False
    metrics: dict = field(default_factory=dict)
    seconds: Optional[float] = None
    output: Optional[str] = None
    warnings: str = ""
    error: str = ""

    def to_dict(self, kind: "BatchKind" = IDENTIFY) -> dict:
        values = {"name": self.name, kind.item_column: self.log,
                  f"{kind.item_column}_sha256": self.log_sha256,
                  "status": self.status, "resumed": self.resumed, "seconds": self.seconds,
                  kind.output_column: self.output, "warnings": self.warnings,
                  "error": self.error}
        return {column: values[column] if column in values else self.metrics.get(column)
                for column in kind.columns}

@dataclass(frozen=True, eq=False)
class BatchOutcome:
    """Every log's row, in the order given; the summary file written."""

    kind: BatchKind
    rows: tuple
    summary_path: str
    executor: str
    seconds: float

    @property
    def failed(self) -> list:
        return [row for row in self.rows if row.status != "ok"]

    def to_dict(self) -> dict:
        return {"summary": self.summary_path, "logs": len(self.rows),
                "failed": len(self.failed),
                "rows": [row.to_dict(self.kind) for row in self.rows]}

    def summary(self) -> str:
        resumed = sum(row.resumed for row in self.rows)
        done = len(self.rows) - len(self.failed)
        verb = {"identify": "identified", "predict": "predicted",
                "simulate": "simulated"}[self.kind.command]
        what = "models" if self.kind.item_column == "model" else "logs"
        lines = [f"batch {self.kind.command}: {done} of {len(self.rows)} {what} {verb}"
                 + (f" ({resumed} already done, resumed)" if resumed else "")
                 + f" {self.executor} in {self.seconds:.1f} s; summary in "
                   f"{self.summary_path}"]
        lines += [f"  failed: {row.name}: {row.error}" for row in self.failed]
        return "\n".join(lines)


def summary_csv(rows, kind: BatchKind = IDENTIFY) -> str:
    """The rows as CSV text (empty cells for values a row does not have)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(kind.columns)
    for row in rows:
        writer.writerow([_cell(value) for value in row.to_dict(kind).values()])
    return buffer.getvalue()


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
