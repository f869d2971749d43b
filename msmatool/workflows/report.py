"""``report``: the paper's figures and the metric tables of models, their logs and runs."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from msmatool.errors import DataError
from msmatool.warning_texts import warned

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
        The controller's input limits, drawn on the current figures (input units), for every
        model and run; default each one's own actuator's: the plant's identified input range
        when ``plant`` is given, else a model's own and a run's model's (the model file whose
        SHA-256 the run CSV's ``# model_sha256:`` line records, among the inputs). A run whose
        model is not among them gets no saturation analysis (its captions say why).
    band_um : float, optional
        The steady-state band drawn on step tracking (output units); default ``band_fraction``
        of the output range of the run's actuator (as for the limits).
    band_fraction : float
    plant : str, optional
        The model file whose ranges are the plant's (``synthetic``: the demo's actuator), for
        every model and run; its units must be every model's. Default: each one's own.
    log_columns : mapping role -> column, optional
        The lab logs' input and/or output columns (name or 0-based index); a role not given
        is ``current`` or ``displacement``.
    log_time : str, optional
        The lab logs' time column (default the one named ``time``).
    log_rate_hz : float, optional
        Their sampling rate, for logs without a time column (a headerless piezo log).
    log_nan : {"error", "drop", "interpolate"}
    log_resample : bool
        The lab logs' NaN policy and resampling, as identify reads a log.
    log_units : mapping role -> unit, optional
        The lab logs' input and output units where their headers give none.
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
    log_nan: str = "error"
    log_resample: bool = False
    log_units: Optional[dict] = None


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
        A log that follows no model, a log in other units than its model, a run without
        time, an unreadable file.
    """
    models, runs, _, _ = _read_entries(paths, log_columns, log_time, log_rate_hz)
    return models, runs


def _read_entries(paths, log_columns: Optional[dict] = None, log_time: Optional[str] = None,
                  log_rate_hz: Optional[float] = None, *, nan: str = "error",
                  resample: bool = False, units: Optional[dict] = None,
                  output_path: Optional[str] = None):
    """:func:`report_entries`, and the model files' paths and what each run's CSV records
    of its actuator (:class:`_Recorded`): (models, runs, model paths, records)."""
    from msmatool.formats.logs import extract_signals
    from msmatool.formats.modelfile import read_model, require_single
    from msmatool.report import ModelEntry, RunEntry
    from msmatool.workflows.inputs import check_units, refuse_column_as_output
    from msmatool.workflows.replay import _read_run
    from msmatool.workflows.simulate import read_run_preamble

    models, runs, model_paths, records = [], [], [], []
    model_path = None
    for path in paths:
        if path.lower().endswith(".json"):
            models.append(ModelEntry(name=Path(path).name, document=read_model(path)))
            model_paths.append(path)
            model_path = path
            continue
        table, head = _read_run(path)
        lowered = [name.lower() for name in table.names]
        if "reference" in lowered and "position" in lowered:
            columns = dict(zip(table.names, table.columns))
            if "time" not in columns:
                raise DataError(f"{path}: a run needs a 'time' column")
            preamble = read_run_preamble(head, path)
            runs.append(RunEntry(name=Path(path).name, time=columns.pop("time"), columns=columns,
                                 adapted=preamble.adapt, model_sha256=preamble.model_sha256))
            records.append(_Recorded.of(table, preamble))
            continue
        if not models or models[-1].has_log:
            raise DataError(f"{path}: a lab log must follow the model file it belongs to")
        require_single(models[-1].document, f"comparing a model with the lab log {path}",
                       model_path, remedy="the log after a single model's file")
        refuse_column_as_output(output_path, table)
        log = extract_signals(table, {**DEFAULT_LOG_COLUMNS, **(log_columns or {})},
                              time=log_time, rate_hz=log_rate_hz, nan=nan, resample=resample,
                              units=units or None)
        for role in ("input", "output"):  # predict's check, and its message
            check_units(role, log.units[role], models[-1].document.units[role], log.source)
        previous = models[-1]
        models[-1] = ModelEntry(name=previous.name, document=previous.document, time=log.time,
                                current=log.values["input"], displacement=log.values["output"],
                                log_name=Path(path).name, log_sha256=log.sha256)
    return models, runs, model_paths, records


@dataclass(frozen=True)
class _Recorded:
    """What a run CSV records of its actuator: its model's SHA-256 (the preamble's
    ``model_sha256``, None without one), its controller's input limits (None where not
    recorded) and the units of its header (None where it has none)."""

    source: str
    sha256: Optional[str]
    input_limits: Optional[tuple]
    units: Optional[dict]

    @classmethod
    def of(cls, table, preamble) -> "_Recorded":
        from msmatool.control.simulation import RUN_INPUT_COLUMNS
        from msmatool.units import same_unit

        lowered = [name.lower() for name in table.names]
        units = {}
        for role, names in (("input", RUN_INPUT_COLUMNS), ("output", ("position",))):
            for name in names:
                if name in lowered and table.units[lowered.index(name)]:
                    units[role] = table.units[lowered.index(name)]
                    break
        if preamble.input_limits is not None and units.get("input") is not None \
                and not same_unit(units["input"], preamble.input_unit):
            raise DataError(f"{table.source}: its preamble's input limits are in "
                            f"{preamble.input_unit} but its input column in {units['input']}")
        return cls(table.source, preamble.model_sha256, preamble.input_limits, units or None)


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
    try:
        return Path(os.path.relpath(Path(figures_dir).resolve(),
                                    Path(output_path).resolve().parent)).as_posix()
    except ValueError:  # Windows: another drive has no relative path
        return Path(figures_dir).resolve().as_posix()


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
            warnings = (warned("markdown_figures",
                               "a Markdown page on stdout shows its figures' captions only"),)
    if figures is not None and Path(figures).exists() and not Path(figures).is_dir():
        raise DataError(f"{figures}: exists and is not a folder")
    if request.output_path is not None:  # before any figure is written
        from msmatool.formats.atomic import check_writable

        check_writable(request.output_path)
        if figures is not None and Path(figures).resolve() == Path(request.output_path).resolve():
            raise DataError(f"{request.output_path}: is both the page and its figures' folder: "
                            "give --figures another folder")
    models, runs, model_paths, records = _read_entries(
        request.inputs, request.log_columns, request.log_time, request.log_rate_hz,
        nan=request.log_nan, resample=request.log_resample, units=request.log_units,
        output_path=request.output_path)
    model_limits, run_settings = _actuators(request, models, model_paths, records)
    page = build_report(models, runs, title=request.title, model_limits=model_limits,
                        run_settings=run_settings)
    text = render(page, request.output_format, figures_link(figures, request.output_path))
    written = ()
    if figures is not None:
        make_folder(figures)
        written = tuple(str(path) for path in page.write_figures(figures))
    output = write_output(request.output_path, text)
    return ReportOutcome(text, len(page.figures), len(page.tables), written, output,
                         figures, warnings)


def _band(request: ReportRequest, output_range) -> Optional[float]:
    """The steady-state band: given, else ``band_fraction`` of the output range (None
    without one)."""
    if request.band_um is not None:
        return request.band_um
    if output_range is None or not output_range[1] > output_range[0]:
        return None
    return request.band_fraction * (float(output_range[1]) - float(output_range[0]))


def _plant(request: ReportRequest, models, model_paths) -> tuple:
    """The plant ``request.plant`` names, checked against every model's units (the check and
    the message of simulate and tune: :func:`msmatool.workflows.control.resolve_plant`):
    (input limits or None, output range or None, units, whose limits they are)."""
    from msmatool.control.synthetic_plant import SimulatedActuator
    from msmatool.workflows.control import require_plant_units
    from msmatool.workflows.inputs import load_model

    if request.plant == "synthetic":
        plant = SimulatedActuator()
        found = (tuple(plant.input_limits), tuple(plant.output_range), dict(plant.units),
                 "the synthetic plant's")
    else:
        document = load_model(request.plant)
        input_range = document.fit.input_range
        found = (None if input_range is None else tuple(input_range), document.fit.output_range,
                 dict(document.units), f"the identified input range of the plant {request.plant}")
    for entry, path in zip(models, model_paths):  # simulate's and tune's check and message
        require_plant_units(request.plant, found[2], entry.document, path)
    return found  # (input range, output range, units, whose limits they are)


def _actuators(request: ReportRequest, models, model_paths, records) -> tuple:
    """Each model's input limits, and each run's :class:`~msmatool.report.RunSettings`: the
    limits given, else those of the plant named, else (for a run) those its CSV recorded,
    else its model's identified input range (the model whose SHA-256 the run records, when
    it is among the inputs). A run whose model is not given keeps its header's units and has
    no band; without recorded limits either, its limits are unknown."""
    from msmatool.report.analysis import RunSettings, check_current_limits
    from msmatool.workflows.inputs import check_units, model_sha256
    from msmatool.workflows.simulate import is_sha256

    given = (None if request.current_limits is None
             else check_current_limits(request.current_limits))

    def limits_of(input_range):
        if given is not None:
            return given
        return None if input_range is None else tuple(float(v) for v in input_range)

    def judged(input_range, output_range, units, source, unknown_reason):
        """A run's settings from its actuator's ranges: the limits given override its own;
        ``unknown_reason`` says why the limits (or the band) are unknown where they are."""
        limits, band = limits_of(input_range), _band(request, output_range)
        reason = unknown_reason if limits is None or band is None else None
        if limits is None:
            return RunSettings(None, band, units, unknown_reason=reason)
        return RunSettings(limits, band, units,
                           "the limits given" if given is not None else source, reason)

    if request.plant is not None:
        input_range, output_range, units, source = _plant(request, models, model_paths)
        for record in records:  # a run in other units is not this plant's either
            for role, unit in (record.units or {}).items():
                check_units(role, unit, units[role], record.source,
                            f"the {role} of the plant {request.plant}")
        settings = judged(input_range, output_range, units, source,
                          f"the plant {request.plant} has no identified input range")
        return [limits_of(input_range) for _ in models], [settings] * len(records)

    model_limits = [limits_of(entry.document.fit.input_range) for entry in models]
    by_sha256 = {}
    for entry, path in zip(models, model_paths):
        by_sha256.setdefault(model_sha256(path), entry)
    run_settings = []
    recorded_source = "the limits the run recorded"
    for record in records:
        recorded = record.sha256
        entry = by_sha256.get(recorded) if recorded is not None else None
        if entry is not None:
            fit = entry.document.fit
            if record.input_limits is not None:  # its controller's, as the run recorded them
                run_settings.append(judged(
                    record.input_limits, fit.output_range, dict(entry.document.units),
                    recorded_source, f"its model {entry.name} has no identified output range"))
                continue
            run_settings.append(judged(
                fit.input_range, fit.output_range, dict(entry.document.units),
                f"the identified input range of {entry.name}, the run's model",
                f"its model {entry.name} has no identified input range"))
            continue
        if recorded is None:
            reason = "the run records no model SHA-256"
        elif not is_sha256(recorded):
            reason = "the run's model_sha256 line holds no SHA-256"
        else:
            reason = (f"the run's model, SHA-256 {recorded[:12]}…, is not among the report's "
                      "inputs")
        # its model is not given: no band, but the limits it may have recorded
        run_settings.append(judged(record.input_limits, None, record.units, recorded_source,
                                   reason))
    return model_limits, run_settings
