"""``report``: the paper's figures and the metric tables of models, their logs and runs."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from msmatool.errors import DataError

FORMATS = ("html", "md", "json")


@dataclass(frozen=True)
class ReportRequest:
    """A report of the given files.

    Attributes
    ----------
    inputs : tuple of str
        Model files (``.json``); after a model, the lab log it is compared with; run CSVs
        (columns ``reference`` and ``position``).
    current_limits : (float, float)
        The controller's input limits, drawn on the current figures (input units).
    output_format : {"html", "md", "json"}
    title : str
    output_path : str, optional
    figures_dir : str, optional
        Also write every figure as a PNG file there.
    """

    inputs: tuple
    current_limits: tuple
    output_format: str = "html"
    title: str = "msmatool report"
    output_path: Optional[str] = None
    figures_dir: Optional[str] = None


@dataclass(frozen=True, eq=False)
class ReportOutcome:
    text: str  # the page in the asked format
    figure_count: int
    table_count: int
    figures_written: tuple
    output_path: Optional[str]


def report_entries(paths):
    """Models (each with the log that follows it, if any) and runs from the report's inputs."""
    from msmatool.formats.logs import extract_signals
    from msmatool.formats.modelfile import read_model
    from msmatool.report import ModelEntry, RunEntry
    from msmatool.workflows.inputs import read_table

    models, runs = [], []
    for path in paths:
        if path.lower().endswith(".json"):
            models.append(ModelEntry(name=Path(path).name, document=read_model(path)))
            continue
        table = read_table(path)
        lowered = [name.lower() for name in table.names]
        if "reference" in lowered and "position" in lowered:
            columns = dict(zip(table.names, table.columns))
            if "time" not in columns:
                raise DataError(f"{path}: a run needs a 'time' column")
            runs.append(RunEntry(name=Path(path).name, time=columns.pop("time"), columns=columns))
            continue
        if not models or models[-1].has_log:
            raise DataError(f"{path}: a lab log must follow the model file it belongs to")
        log = extract_signals(table, {"input": "current", "output": "displacement"})
        previous = models[-1]
        models[-1] = ModelEntry(name=previous.name, document=previous.document, time=log.time,
                                current=log.values["input"], displacement=log.values["output"])
    return models, runs


def render(page, output_format: str) -> str:
    """The built report as text in one of :data:`FORMATS`."""
    if output_format == "html":
        return page.html()
    if output_format == "md":
        return page.markdown()
    if output_format == "json":
        return json.dumps(page.to_dict(), indent=2, allow_nan=False) + "\n"
    raise ValueError(f"unknown report format {output_format!r}")


def run_report(request: ReportRequest) -> ReportOutcome:
    """Build the report, write its figures (if asked) and the page (if a path is given)."""
    from msmatool.report import build_report
    from msmatool.workflows.inputs import check_output, write_output

    check_output(request.output_path)
    figures = request.figures_dir
    if figures is not None and Path(figures).exists() and not Path(figures).is_dir():
        raise DataError(f"{figures}: exists and is not a folder")
    models, runs = report_entries(request.inputs)
    page = build_report(models, runs, title=request.title, current_limits=request.current_limits)
    text = render(page, request.output_format)
    written = ()
    if figures is not None:
        Path(figures).mkdir(parents=True, exist_ok=True)
        written = tuple(str(path) for path in page.write_figures(figures))
    output = write_output(request.output_path, text)
    return ReportOutcome(text, len(page.figures), len(page.tables), written, output)
