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
    current_limits : (float, float), optional
        The controller's input limits, drawn on the current figures (input units); default
        the plant's identified input range.
    band_um : float, optional
        The steady-state band drawn on step tracking (output units); default ``band_fraction``
        of the plant's output range.
    band_fraction : float
    plant : str, optional
        The model file whose ranges are the plant's (``synthetic``: the demo's actuator);
        default the first model file given.
    log_columns : mapping role -> column, optional
        The lab logs' input and/or output columns (name or 0-based index); a role not given
        is ``current`` or ``displacement``.
    log_time : str, optional
        The lab logs' time column (default the one named ``time``).
    log_rate_hz : float, optional
        Their sampling rate, for logs without a time column (a headerless piezo log).
    output_format : {"html", "md", "json"}
    title : str
    output_path : str, optional
    figures_dir : str, optional
        Also write every figure as a PNG file there; a Markdown page written to a file links
        its figures, so they then go into ``figures`` beside it unless a folder is given.
    """

    inputs: tuple
    current_limits: Optional[tuple] = None
    output_format: str = "html"
    title: str = "msmatool report"
    output_path: Optional[str] = None
    figures_dir: Optional[str] = None
    band_um: Optional[float] = None
    band_fraction: float = 0.005
    plant: Optional[str] = None
    log_columns: Optional[dict] = None
    log_time: Optional[str] = None
    log_rate_hz: Optional[float] = None


@dataclass(frozen=True, eq=False)
class ReportOutcome:
    text: str  # the page in the asked format
    figure_count: int
    table_count: int
    figures_written: tuple
    output_path: Optional[str]
    figures_dir: Optional[str] = None  # where the figures were written (given or chosen)
    warnings: tuple = ()


#: the lab logs' columns when the request names none
DEFAULT_LOG_COLUMNS = {"input": "current", "output": "displacement"}


def report_entries(paths, log_columns: Optional[dict] = None, log_time: Optional[str] = None,
                   log_rate_hz: Optional[float] = None):
    """Models (each with the log that follows it, if any) and runs from the report's inputs;
    the logs read with ``log_columns``, ``log_time`` and ``log_rate_hz`` (:class:`ReportRequest`).

    Raises
    ------
    ModelError
        A log after a temperature family (a log is compared with a single model).
    DataError
        A log that follows no model, a run without time, an unreadable file.
    """
    from msmatool.formats.logs import extract_signals
    from msmatool.formats.modelfile import read_model, require_single
    from msmatool.report import ModelEntry, RunEntry
    from msmatool.workflows.inputs import read_table

    models, runs = [], []
    model_path = None
    for path in paths:
        if path.lower().endswith(".json"):
            models.append(ModelEntry(name=Path(path).name, document=read_model(path)))
            model_path = path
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
        require_single(models[-1].document, f"comparing a model with the lab log {path}",
                       model_path, remedy="the log after a single model's file")
        log = extract_signals(table, {**DEFAULT_LOG_COLUMNS, **(log_columns or {})},
                              time=log_time, rate_hz=log_rate_hz)
        previous = models[-1]
        models[-1] = ModelEntry(name=previous.name, document=previous.document, time=log.time,
                                current=log.values["input"], displacement=log.values["output"])
    return models, runs


def render(page, output_format: str, figures_link: Optional[str] = "figures") -> str:
    """The built report as text in one of :data:`FORMATS`; Markdown and JSON name the figures'
    files as ``<figures_link>/<key>.png`` (None: no files)."""
    if output_format == "html":
        return page.html()
    if output_format == "md":
        return page.markdown(figures_link)
    if output_format == "json":
        return json.dumps(page.to_dict(figures_link), indent=2, allow_nan=False) + "\n"
    raise ValueError(f"unknown report format {output_format!r}")


def figures_link(figures_dir: Optional[str], output_path: Optional[str]) -> Optional[str]:
    """The figures' folder as the page names it: relative to the page's own folder when it is
    written to a file, as given when it goes to stdout; None without a folder."""
    import os

    if figures_dir is None:
        return None
    if output_path is None:
        return Path(figures_dir).as_posix()
    return Path(os.path.relpath(Path(figures_dir).resolve(),
                                Path(output_path).resolve().parent)).as_posix()


def run_report(request: ReportRequest) -> ReportOutcome:
    """Build the report, write its figures (if asked) and the page (if a path is given)."""
    from msmatool.report import build_report
    from msmatool.workflows.inputs import check_output, make_folder, write_output

    check_output(request.output_path, *request.inputs, request.plant)
    figures = request.figures_dir
    warnings = ()
    if figures is None and request.output_format == "md":
        if request.output_path is not None:  # the page links them: beside it
            figures = str(Path(request.output_path).parent / "figures")
        else:
            warnings = ("a Markdown page on stdout shows its figures' captions only: give "
                        "--figures FOLDER to write the figures and link them",)
    if figures is not None and Path(figures).exists() and not Path(figures).is_dir():
        raise DataError(f"{figures}: exists and is not a folder")
    models, runs = report_entries(request.inputs, request.log_columns, request.log_time,
                                  request.log_rate_hz)
    limits, band = _plant_ranges(request, models)
    page = build_report(models, runs, title=request.title, current_limits=limits,
                        error_band=band)
    text = render(page, request.output_format, figures_link(figures, request.output_path))
    written = ()
    if figures is not None:
        make_folder(figures)
        written = tuple(str(path) for path in page.write_figures(figures))
    output = write_output(request.output_path, text)
    return ReportOutcome(text, len(page.figures), len(page.tables), written, output,
                         figures, warnings)


def _plant_ranges(request: ReportRequest, models) -> tuple:
    """The input limits and the steady-state band the figures draw: given, else the plant's
    (its identified input range; ``band_fraction`` of its output range)."""
    from msmatool.control.plant import SimulatedActuator
    from msmatool.workflows.inputs import load_model

    if request.plant == "synthetic":
        plant = SimulatedActuator()
        input_range, output_range = plant.input_limits, plant.output_range
    elif request.plant is not None:
        fit = load_model(request.plant).fit
        input_range, output_range = fit.input_range, fit.output_range
    elif models:
        input_range, output_range = models[0].document.fit.input_range, \
            models[0].document.fit.output_range
    else:  # runs alone: the demo actuator's +-2 A and +-2 um
        input_range, output_range = (-2.0, 2.0), None
    limits = request.current_limits or input_range or (-2.0, 2.0)
    if request.band_um is not None:
        band = request.band_um
    elif output_range is not None:
        band = request.band_fraction * (output_range[1] - output_range[0])
    else:
        band = 2.0
    return tuple(limits), band
