"""The report: the paper's figures and the metric tables of identified models and runs, as one
self-contained HTML page, as Markdown (figures as files) or as JSON-ready data.

This layer reads model documents (:class:`~msmatool.formats.modelfile.ModelDocument`), lab
logs and run columns (a run CSV's columns, or a
:class:`~msmatool.control.simulation.RunResult`); it never reads the command line. Which
figures a report holds is decided from the data:

- every model: the inverse compensator's characteristic; with a log, also the measured loop
  against the model's prediction and the model error (the paper's model-error figure);
- every run whose reference is piecewise constant (most samples equal the previous one): step
  tracking with the ± band (scenario 1);
- every run whose temperature rises: sinusoid tracking with the heating start, heating end and
  cooling end marked, and a zoom on the heating start (scenario 2);
- every run with estimate columns: the parameter adaptation; every run: the commanded current
  and the saturation limits.

Tables: the identification metrics of every model (its ``fit`` block), the tracking metrics of
every run (:func:`analyse_run`), and, when a run with frozen estimates (``--no-adapt``) shares
its reference with an adaptive one, the adaptive against the fixed compensator.
"""

from __future__ import annotations

import base64
import html as html_escape
import math
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from msmatool import __version__
from msmatool.control.scenarios import Scenario
from msmatool.control.simulation import RunResult, tracking_metrics
from msmatool.errors import ConfigError, DataError
from msmatool.formats.atomic import write_atomic
from msmatool.formats.modelfile import ModelDocument
from msmatool.hysteresis.evaluate import evaluate_model
from msmatool.report import figures as draw

#: columns every run needs (besides its time)
REQUIRED_RUN_COLUMNS = ("reference", "desired", "position", "current")
#: the scalar estimate columns of a run; the weight estimates are ``p_hat_*`` and ``w_hat_*``
ESTIMATE_COLUMNS = ("sigma_hat", "lambda_hat", "b_L", "b_U")
#: identification metrics of a model file's ``fit`` block, in table order
FIT_METRICS = ("samples", "nrmse_percent", "max_error_percent_of_range",
               "max_error_percent_of_peak", "rms_error", "fit_percent")
#: units of a run when the report has no model
DEFAULT_UNITS = {"input": "A", "output": "um"}
_ZOOM_HALF_WIDTH_S = 2.5
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- inputs


def _signal(values, what: str, size: Optional[int] = None) -> np.ndarray:
    """A read-only finite 1-D float64 copy of ``values``, or a DataError naming ``what``."""
    try:
        array = np.array(values, dtype=np.float64, copy=True)
    except (TypeError, ValueError):
        raise DataError(f"{what} is not numeric") from None
    if array.ndim != 1:
        raise DataError(f"{what} must be 1-D, got shape {array.shape}")
    if size is not None and array.size != size:
        raise DataError(f"{what} has {array.size} samples, the time {size}")
    if not np.all(np.isfinite(array)):
        index = int(np.argmax(~np.isfinite(array)))
        raise DataError(f"{what} is not finite at sample {index} ({array[index]})")
    array.setflags(write=False)
    return array


def _time(values, what: str) -> np.ndarray:
    time = _signal(values, what)
    if time.size < 2:
        raise DataError(f"{what} needs at least two samples, got {time.size}")
    steps = np.diff(time)
    if np.any(steps <= 0):
        index = int(np.argmax(steps <= 0)) + 1
        raise DataError(f"{what} is not strictly increasing at sample {index} "
                        f"({time[index - 1]} then {time[index]})")
    return time


@dataclass(frozen=True, eq=False)
class ModelEntry:
    """An identified model, optionally with a log to compare it against.

    Attributes
    ----------
    name : str
        How the report names it (e.g. the model file's name).
    document : ModelDocument
    time, current, displacement : (n,) arrays, optional
        The log (s, input units, output units): all three or none.

    Raises
    ------
    DataError
        Only part of the log is given, or it is not three finite signals of one length with a
        strictly increasing time.
    """

    name: str
    document: ModelDocument
    time: Optional[np.ndarray] = None
    current: Optional[np.ndarray] = None
    displacement: Optional[np.ndarray] = None

    def __post_init__(self):
        if not isinstance(self.document, ModelDocument):
            raise DataError(f"model {self.name!r}: document must be a ModelDocument, got "
                            f"{type(self.document).__name__}")
        log = {"time": self.time, "current": self.current, "displacement": self.displacement}
        given = [key for key, value in log.items() if value is not None]
        if given and len(given) != 3:
            missing = [key for key in log if key not in given]
            raise DataError(f"model {self.name!r}: a log needs time, current and displacement "
                            f"together; {', '.join(missing)} missing")
        if given:
            time = _time(self.time, f"model {self.name!r}: the log's time")
            object.__setattr__(self, "time", time)
            for key in ("current", "displacement"):
                object.__setattr__(self, key, _signal(
                    log[key], f"model {self.name!r}: the log's {key}", time.size))

    @property
    def has_log(self) -> bool:
        """True when the entry carries a log."""
        return self.time is not None


@dataclass(frozen=True, eq=False)
class RunEntry:
    """A simulated or recorded run: a run CSV as columns.

    Attributes
    ----------
    name : str
    time : (n,) array, s
    columns : dict name -> (n,) array
        At least ``reference``, ``desired``, ``position`` and ``current``; the report also uses
        ``position_true``, ``temperature``, ``sigma_hat``, ``lambda_hat``, ``b_L``, ``b_U``,
        ``p_hat_*`` and ``w_hat_*`` where present
        (:data:`msmatool.control.simulation.BASE_COLUMNS`).

    Raises
    ------
    DataError
        A required column is missing or not finite, a column is not numeric or not as long as
        the time, or the time is not strictly increasing.
    """

    name: str
    time: np.ndarray
    columns: dict

    def __post_init__(self):
        time = _time(self.time, f"run {self.name!r}: time")
        try:
            names = list(self.columns)
        except TypeError:
            raise DataError(f"run {self.name!r}: columns must map names to arrays") from None
        missing = [name for name in REQUIRED_RUN_COLUMNS if name not in names]
        if missing:
            present = ", ".join(map(str, names)) or "none"
            raise DataError(
                f"run {self.name!r}: no {', '.join(repr(m) for m in missing)} column (a run "
                f"needs {', '.join(REQUIRED_RUN_COLUMNS)}; it has {present})"
            )
        columns = {}
        for name in names:
            values = np.array(self.columns[name], copy=True)
            what = f"run {self.name!r}: column {name!r}"
            if values.dtype.kind not in "biuf":
                raise DataError(f"{what} is not numeric")
            values = values.astype(np.float64)
            if values.shape != time.shape:
                raise DataError(f"{what} has shape {values.shape}, the time ({time.size},)")
            if name in REQUIRED_RUN_COLUMNS:
                values = _signal(values, what)
            values.setflags(write=False)
            columns[str(name)] = values
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "columns", columns)

    @classmethod
    def from_table(cls, name: str, table) -> "RunEntry":
        """A run from a table holding a ``time`` column and the run's columns.

        Parameters
        ----------
        name : str
        table : mapping name -> array, or a pandas DataFrame
            E.g. ``pandas.read_csv("run.csv")``.

        Returns
        -------
        RunEntry
        """
        names = [str(column) for column in table]
        if "time" not in names:
            raise DataError(f"run {name!r}: no 'time' column (it has {', '.join(names) or 'none'})")
        columns = {str(column): np.asarray(table[column]) for column in table}
        time = columns.pop("time")
        return cls(name=name, time=time, columns=columns)

    @classmethod
    def from_result(cls, name: str, result: RunResult) -> "RunEntry":
        """A run from :func:`msmatool.control.simulation.simulate` or ``replay``."""
        return cls(name=name, time=result.time, columns=dict(result.columns))


# --------------------------------------------------------------------------- analysis


@dataclass(frozen=True)
class TemperaturePhases:
    """The heating cycle of a run, found from its temperature column.

    Attributes
    ----------
    room_c : float
        The starting temperature.
    peak_c : float
    heating_start_s : float
        The last sample at the starting temperature before it rises.
    heating_end_s : float
        The first sample at the maximum temperature.
    cooling_end_s : float
        The first sample back at the starting temperature after the maximum; the last sample
        of the record when the temperature does not get back to it (``cooling_end_reached``
        False).
    cooling_end_reached : bool
    """

    room_c: float
    peak_c: float
    heating_start_s: float
    heating_end_s: float
    cooling_end_s: float
    cooling_end_reached: bool

    def instants(self) -> list:
        """(time, name) of the instants, for the figures."""
        end = "cooling end" if self.cooling_end_reached else "end of record"
        return [(self.heating_start_s, "heating start"), (self.heating_end_s, "heating end"),
                (self.cooling_end_s, end)]

    def scenario(self, time) -> Scenario:
        """The phases as a :class:`~msmatool.control.scenarios.Scenario` (room before the
        heating start, heating until its end, cooling until the cooling end, which includes the
        last sample when the cooling end is the end of the record), for
        :func:`~msmatool.control.simulation.tracking_metrics`."""
        time = np.asarray(time)
        cooling_end = self.cooling_end_s
        if not self.cooling_end_reached:
            cooling_end = float(time[-1] + (time[-1] - time[-2]))
        return Scenario(kind="sines", duration_s=float(time[-1] - time[0]) or 1.0,
                        room_temperature_c=self.room_c, peak_temperature_c=self.peak_c,
                        heating_start_s=self.heating_start_s, heating_end_s=self.heating_end_s,
                        cooling_end_s=cooling_end)


def is_step_reference(reference) -> bool:
    """True when the reference is piecewise constant: most samples equal the previous one.

    Parameters
    ----------
    reference : (n,) array

    Returns
    -------
    bool
    """
    reference = np.asarray(reference)
    if reference.size < 2:
        return False
    return bool(np.mean(reference[1:] == reference[:-1]) > 0.5)


def settled_mask(time, reference, settle_s: float = 1.0) -> np.ndarray:
    """Samples where the reference has been constant for at least ``settle_s``.

    The first level counts from the first sample.

    Parameters
    ----------
    time : (n,) array, s
    reference : (n,) array
    settle_s : float

    Returns
    -------
    (n,) bool array
    """
    time = np.asarray(time, dtype=np.float64)
    reference = np.asarray(reference)
    changes = np.flatnonzero(reference[1:] != reference[:-1]) + 1
    starts = np.concatenate([[0], changes])
    level = np.searchsorted(changes, np.arange(time.size), side="right")
    since = time - time[starts[level]]
    return since >= settle_s - 1e-9 * max(1.0, abs(settle_s))


def temperature_phases(time, temperature) -> Optional[TemperaturePhases]:
    """The heating start, heating end and cooling end of a run, or None if it is not heated.

    The tolerance on "at the starting temperature" is three times the noise (a robust estimate
    from the median absolute deviation of the second differences, which ramps leave at zero),
    so a noise-free record gives the exact instants and a noisy one is not fooled by its noise
    (and a floor of 1e-9 of the temperature's magnitude, for round-off). The run is
    heated when the maximum exceeds the start by more than ten tolerances. The heating start is
    the last sample within the tolerance of the start before the temperature first reaches half
    its rise; the heating end the first sample within the tolerance of the maximum; the cooling
    end the first sample back within the tolerance of the start after the temperature has come
    down through half its rise, else the last sample.

    Parameters
    ----------
    time : (n,) array, s
    temperature : (n,) array, °C

    Returns
    -------
    TemperaturePhases or None
    """
    time = np.asarray(time, dtype=np.float64)
    temperature = np.asarray(temperature, dtype=np.float64)
    if temperature.size < 3:
        return None
    # second differences: zero on linear ramps, sqrt(6) sigma for white noise
    curvature = np.diff(temperature, 2)
    noise = 1.4826 * float(np.median(np.abs(curvature - np.median(curvature)))) / math.sqrt(6.0)
    start = float(temperature[0])
    peak = float(temperature.max())
    tolerance = max(3.0 * noise, 1e-9 * max(1.0, abs(start), abs(peak)))
    rise = peak - start
    if not rise > 10.0 * tolerance:
        return None
    half = start + 0.5 * rise
    first_half = int(np.argmax(temperature >= half))
    near_start = np.flatnonzero(temperature[:first_half] <= start + tolerance)
    heating_start = int(near_start[-1]) if near_start.size else 0
    heating_end = int(np.argmax(temperature >= peak - tolerance))
    after = temperature[heating_end:]
    down = np.flatnonzero(after <= half)
    reached = False
    cooling_end = time.size - 1
    if down.size:
        back = np.flatnonzero(after[down[0]:] <= start + tolerance)
        if back.size:
            reached = True
            cooling_end = heating_end + int(down[0]) + int(back[0])
    return TemperaturePhases(
        room_c=start, peak_c=peak, heating_start_s=float(time[heating_start]),
        heating_end_s=float(time[heating_end]), cooling_end_s=float(time[cooling_end]),
        cooling_end_reached=reached,
    )


def estimate_columns(columns: dict) -> list:
    """Names of a run's parameter-estimate columns (σ̂, λ̂, b̂_L, b̂_U, p̂_j, ŵ_l)."""
    return [name for name in columns
            if name in ESTIMATE_COLUMNS or name.startswith(("p_hat_", "w_hat_"))]


@dataclass(frozen=True, eq=False)
class RunAnalysis:
    """What the report found in a run, and its tracking metrics.

    Attributes
    ----------
    position_column : str
        ``position_true`` when the run has it (finite), else ``position`` (the sensor's).
    error : (n,) array
        e_T = position - desired, output units.
    steps : bool
        The reference is piecewise constant.
    settled : (n,) bool array or None
        Steps: the samples where the reference has been constant for at least the settle time.
    phases : TemperaturePhases or None
        The heating cycle, when the temperature rises.
    fixed_estimates : bool or None
        True when every estimate column is constant (the ``--no-adapt`` baseline), None when
        the run has no estimate column.
    samples_beyond_limits : int
        Samples whose current exceeds the current limits.
    metrics : dict
        ``rms_tracking_error``, ``max_abs_tracking_error``, ``saturation_fraction`` (share of
        samples with the current at a limit), ``steady_state_band`` (steps: max |e_T| where
        settled, None if nowhere), ``rms_room``, ``rms_heating``, ``rms_cooling`` (heated runs).
    """

    position_column: str
    error: np.ndarray
    steps: bool
    settled: Optional[np.ndarray]
    phases: Optional[TemperaturePhases]
    fixed_estimates: Optional[bool]
    samples_beyond_limits: int
    metrics: dict


def analyse_run(run: RunEntry, current_limits=(-2.0, 2.0), settle_s: float = 1.0) -> RunAnalysis:
    """Tracking metrics of a run from its columns (the one place the report computes them).

    The rms and maximum error and the temperature phases are
    :func:`msmatool.control.simulation.tracking_metrics`'s, on the phases found from the
    temperature column (:func:`temperature_phases`); the steady-state band is max |e_T| where
    the reference has been constant for at least ``settle_s`` (:func:`settled_mask`); the
    saturation fraction is the share of samples whose current is at (or beyond) a limit.

    Parameters
    ----------
    run : RunEntry
    current_limits : (low, high)
        The run's allowed current (±2 A in the paper), input units.
    settle_s : float

    Returns
    -------
    RunAnalysis

    Raises
    ------
    DataError
        ``position_true`` or ``temperature`` has non-finite samples (all-NaN ``position_true``,
        as in a replayed run, counts as absent).
    """
    low, high = _limits(current_limits)
    _positive("settle_s", settle_s)
    columns = run.columns
    position_column = "position"
    if "position_true" in columns and not np.all(np.isnan(columns["position_true"])):
        _signal(columns["position_true"], f"run {run.name!r}: column 'position_true'")
        position_column = "position_true"
    position = columns[position_column]
    desired = columns["desired"]
    reference = columns["reference"]
    current = columns["current"]

    phases = None
    if "temperature" in columns and not np.all(np.isnan(columns["temperature"])):
        temperature = _signal(columns["temperature"], f"run {run.name!r}: column 'temperature'")
        phases = temperature_phases(run.time, temperature)
    tolerance = 1e-9 * (high - low)
    at_limit = (current <= low + tolerance) | (current >= high - tolerance)
    beyond = int(np.count_nonzero((current < low - tolerance) | (current > high + tolerance)))
    scenario = phases.scenario(run.time) if phases is not None else None
    metrics = tracking_metrics(run.time, desired, position, scenario,
                               float(np.mean(at_limit)), steady_state=False)
    error = np.asarray(position - desired)
    steps = is_step_reference(reference)
    settled = None
    if steps:
        settled = settled_mask(run.time, reference, settle_s)
        metrics["steady_state_band"] = (float(np.max(np.abs(error[settled])))
                                        if settled.any() else None)
    estimates = estimate_columns(columns)
    fixed = None
    if estimates:
        fixed = all(np.ptp(columns[name]) == 0 for name in estimates
                    if np.all(np.isfinite(columns[name])))
    return RunAnalysis(position_column=position_column, error=error, steps=steps,
                       settled=settled, phases=phases, fixed_estimates=fixed,
                       samples_beyond_limits=beyond, metrics=metrics)


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _limits(current_limits) -> tuple:
    try:
        low, high = (float(value) for value in current_limits)
    except (TypeError, ValueError):
        raise ConfigError(f"current_limits must be two numbers (low, high), got "
                          f"{current_limits!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ConfigError(f"current_limits must be finite with low < high, got ({low}, {high})")
    return low, high


# --------------------------------------------------------------------------- the report


def _cell(value):
    """A JSON-ready table cell: numpy scalars become Python numbers, non-finite floats None."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    raise ValueError(f"a table cell must be a number, a string or None, got {value!r}")


@dataclass(frozen=True)
class Figure:
    """A rendered figure of a report.

    Attributes
    ----------
    key : str
        Unique in the report; the file name stem of :meth:`Report.write_figures`.
    caption : str
    png : bytes
    svg : str or None
    """

    key: str
    caption: str
    png: bytes
    svg: Optional[str] = None

    def __post_init__(self):
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", self.key) or self.key.startswith("."):
            raise ValueError(f"figure key {self.key!r} must be a plain file name stem")
        if not bytes(self.png).startswith(_PNG_SIGNATURE):
            raise ValueError(f"figure {self.key!r}: png is not PNG data")

    @property
    def size(self) -> tuple:
        """(width, height) in pixels, from the PNG header."""
        return struct.unpack(">II", self.png[16:24])


@dataclass(frozen=True)
class Table:
    """A table of a report.

    Attributes
    ----------
    key : str
    caption : str
    header : tuple of str
    rows : tuple of tuples
        One cell per header entry: a number, a string or None (not applicable).
    """

    key: str
    caption: str
    header: tuple
    rows: tuple

    def __post_init__(self):
        header = tuple(str(name) for name in self.header)
        rows = tuple(tuple(_cell(value) for value in row) for row in self.rows)
        for index, row in enumerate(rows):
            if len(row) != len(header):
                raise ValueError(f"table {self.key!r}: row {index} has {len(row)} cells, the "
                                 f"header {len(header)}")
        object.__setattr__(self, "header", header)
        object.__setattr__(self, "rows", rows)

    def records(self) -> list:
        """The rows as dicts header -> cell."""
        return [dict(zip(self.header, row)) for row in self.rows]

    def numeric_columns(self) -> tuple:
        """For each column, True when it holds a number (its cells are aligned right)."""
        return tuple(any(isinstance(row[i], (int, float)) and not isinstance(row[i], bool)
                         for row in self.rows) for i in range(len(self.header)))


def _format(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif;
       color: #1d1d1f; margin: 0; background: #fafafa; line-height: 1.45; }
main { max-width: 1120px; margin: 0 auto; padding: 1.5rem 1.2rem 3rem; background: #fff; }
h1 { font-size: 1.6rem; margin: 0 0 .2rem; }
h2 { font-size: 1.25rem; margin-top: 2rem; border-bottom: 1px solid #ddd; padding-bottom: .2rem; }
p.meta { color: #666; margin-top: 0; font-size: .9rem; }
nav ul { columns: 2; font-size: .9rem; list-style: none; padding-left: 0; }
nav li { margin-bottom: .25rem; break-inside: avoid; }
div.table { overflow-x: auto; margin: 1rem 0 1.6rem; }
table { border-collapse: collapse; font-size: .8rem; }
caption { caption-side: top; text-align: left; font-weight: 600; padding-bottom: .4rem; }
th, td { border: 1px solid #d5d5d5; padding: .25rem .45rem; text-align: right; }
td { white-space: nowrap; }
th { background: #f0f3f7; vertical-align: bottom; }
th.text, td.text { text-align: left; }
figure { margin: 1.2rem 0 2rem; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: .9rem; color: #333; margin-top: .3rem; }
"""


@dataclass(frozen=True)
class Report:
    """Figures and tables, ready to be written as HTML, Markdown or JSON.

    Attributes
    ----------
    title : str
    figures : tuple of Figure
    tables : tuple of Table
    """

    title: str
    figures: tuple = ()
    tables: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "figures", tuple(self.figures))
        object.__setattr__(self, "tables", tuple(self.tables))
        for kind, items in (("figure", self.figures), ("table", self.tables)):
            keys = [item.key for item in items]
            duplicates = sorted({key for key in keys if keys.count(key) > 1})
            if duplicates:
                raise ValueError(f"duplicate {kind} key(s): {', '.join(duplicates)}")

    def figure(self, key: str) -> Figure:
        """The figure of that key (KeyError if there is none)."""
        for figure in self.figures:
            if figure.key == key:
                return figure
        raise KeyError(key)

    def table(self, key: str) -> Table:
        """The table of that key (KeyError if there is none)."""
        for table in self.tables:
            if table.key == key:
                return table
        raise KeyError(key)

    def html(self) -> str:
        """One self-contained HTML page.

        Figures are embedded as base64 PNGs (``<img src="data:image/png;base64,...">``), the
        tables are ``<table>`` elements, the style is inline; the page refers to no external
        resource (no font, script, style sheet or link).

        Returns
        -------
        str
        """
        escape = html_escape.escape
        parts = [
            "<!DOCTYPE html>",
            '<html lang="en">',
            "<head>",
            '<meta charset="utf-8">',
            '<meta name="viewport" content="width=device-width, initial-scale=1">',
            f"<title>{escape(self.title)}</title>",
            f"<style>{_CSS}</style>",
            "</head>",
            "<body>",
            "<main>",
            f"<h1>{escape(self.title)}</h1>",
            f'<p class="meta">msmatool {escape(__version__)} · {len(self.tables)} table(s) · '
            f"{len(self.figures)} figure(s)</p>",
        ]
        contents = [(f"table-{t.key}", f"Table {i}. {t.caption}")
                    for i, t in enumerate(self.tables, 1)]
        contents += [(f"figure-{f.key}", f"Figure {i}. {f.caption}")
                     for i, f in enumerate(self.figures, 1)]
        if contents:
            parts.append("<nav><ul>")
            parts += [f'<li><a href="#{escape(anchor)}">{escape(_short(text))}</a></li>'
                      for anchor, text in contents]
            parts.append("</ul></nav>")
        if self.tables:
            parts.append("<h2>Tables</h2>")
        for number, table in enumerate(self.tables, 1):
            parts.append(f'<div class="table"><table id="table-{escape(table.key)}">')
            parts.append(f"<caption>Table {number}. {escape(table.caption)}</caption>")
            classes = ["" if numeric else ' class="text"' for numeric in table.numeric_columns()]
            # headers may wrap after their underscores only
            parts.append("<thead><tr>" + "".join(
                f"<th{c}>{escape(h).replace('_', '_<wbr>')}</th>"
                for c, h in zip(classes, table.header)) + "</tr></thead>")
            parts.append("<tbody>")
            for row in table.rows:
                parts.append("<tr>" + "".join(f"<td{c}>{escape(_format(v))}</td>"
                                              for c, v in zip(classes, row)) + "</tr>")
            parts.append("</tbody></table></div>")
        if self.figures:
            parts.append("<h2>Figures</h2>")
        for number, figure in enumerate(self.figures, 1):
            width, height = figure.size
            data = base64.b64encode(figure.png).decode("ascii")
            parts.append(f'<figure id="figure-{escape(figure.key)}">')
            parts.append(f'<img src="data:image/png;base64,{data}" width="{width}" '
                         f'height="{height}" alt="{escape(figure.key)}">')
            parts.append(f"<figcaption>Figure {number}. {escape(figure.caption)}</figcaption>")
            parts.append("</figure>")
        parts += ["</main>", "</body>", "</html>", ""]
        return "\n".join(parts)

    def markdown(self) -> str:
        """The report as Markdown: the tables as Markdown tables, the figures as images
        ``figures/<key>.png``.

        The PNG files are not inside the text: :meth:`write_figures` writes them, so write
        the Markdown beside a ``figures`` folder filled by ``report.write_figures(folder /
        "figures")``.

        Returns
        -------
        str
        """
        lines = [f"# {self.title}", "", f"msmatool {__version__}", ""]
        if self.tables:
            lines += ["## Tables", ""]
        for number, table in enumerate(self.tables, 1):
            lines += [f"**Table {number}.** {_markdown_text(table.caption)}", ""]
            lines.append("| " + " | ".join(_markdown_cell(h) for h in table.header) + " |")
            lines.append("|" + "|".join("---:" if numeric else "---"
                                        for numeric in table.numeric_columns()) + "|")
            for row in table.rows:
                lines.append("| " + " | ".join(_markdown_cell(_format(v)) for v in row) + " |")
            lines.append("")
        if self.figures:
            lines += ["## Figures", ""]
        for number, figure in enumerate(self.figures, 1):
            lines += [f"![{figure.key}](figures/{figure.key}.png)", "",
                      f"**Figure {number}.** {_markdown_text(figure.caption)}", ""]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-ready: the title, the tables (rows as dicts), the figures' keys and captions.

        Returns
        -------
        dict
        """
        return {
            "title": self.title,
            "msmatool": __version__,
            "tables": [{"key": t.key, "caption": t.caption, "columns": list(t.header),
                        "rows": t.records()} for t in self.tables],
            "figures": [{"key": f.key, "caption": f.caption, "file": f"figures/{f.key}.png"}
                        for f in self.figures],
        }

    def write_figures(self, folder) -> list:
        """Write ``<key>.png`` (and ``<key>.svg`` when the figure has SVG) for each figure into
        an existing folder, each atomically.

        Parameters
        ----------
        folder : str or Path

        Returns
        -------
        list of Path
            The files written, in figure order.

        Raises
        ------
        DataError
            The folder does not exist or is not a folder, or a file cannot be written.
        """
        folder = Path(folder)
        if not folder.is_dir():
            raise DataError(f"{folder}: no such folder (write_figures writes into an existing one)")
        written = []
        for figure in self.figures:
            path = folder / f"{figure.key}.png"
            write_atomic(path, figure.png)
            written.append(path)
            if figure.svg is not None:
                path = folder / f"{figure.key}.svg"
                write_atomic(path, figure.svg)
                written.append(path)
        return written


def _short(text: str, limit: int = 90) -> str:
    return text if len(text) <= limit else text[: limit - 1].rstrip() + "…"


def _markdown_text(text: str) -> str:
    return re.sub(r"([\\`*_\[\]<>|])", r"\\\1", text)


def _markdown_cell(text: str) -> str:
    return _markdown_text(str(text)).replace("\n", " ")


# --------------------------------------------------------------------------- building


def _g(value, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}g}"


class _Keys:
    """Unique, file-name-safe key stems for entry names."""

    def __init__(self):
        self.used = set()

    def stem(self, name: str) -> str:
        base = re.sub(r"\.(csv|tsv|txt|dat|json|mat)$", "", str(name), flags=re.IGNORECASE)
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
    block = entry.document.fit.get("output_range") if isinstance(entry.document.fit, dict) else None
    if (isinstance(block, (list, tuple)) and len(block) == 2
            and all(isinstance(v, (int, float)) and math.isfinite(v) for v in block)
            and block[0] < block[1]):
        return float(block[0]), float(block[1]), "the identified output range"
    if entry.has_log and np.ptp(entry.displacement) > 0:
        return (float(entry.displacement.min()), float(entry.displacement.max()),
                "the log's displacement range")
    raise DataError(f"model {entry.name!r}: the inverse characteristic needs the output range "
                    "(the model file's fit.output_range, or a log), and there is neither")


def _model_figures(entry: ModelEntry, stem: str, current_limits: tuple, svg: bool) -> list:
    document = entry.document
    units = document.units
    inp, out = draw.unit_label(units.get("input")), draw.unit_label(units.get("output"))
    result = []
    if entry.has_log:
        warmup = document.fit.get("warmup_s") if isinstance(document.fit, dict) else None
        warmup_given = isinstance(warmup, (int, float)) and not isinstance(warmup, bool) \
            and math.isfinite(warmup) and warmup >= 0
        warmup_s = float(warmup) if warmup_given else 0.0
        try:
            evaluation = evaluate_model(document.model, entry.time, entry.current,
                                        entry.displacement, warmup_s=warmup_s)
        except DataError as exc:
            raise DataError(f"model {entry.name!r}: {exc}") from None
        fit = evaluation.fit
        warmup_text = (f"after the model file's {warmup_s:g} s warm-up" if warmup_given
                       else "with no warm-up (the model file gives none)")
        caption = (
            f"Model {entry.name}: measured hysteresis loop (displacement against current) and the "
            f"MPIM's prediction (left), model error x − x̂ over time (right). On the "
            f"{fit.samples} samples {warmup_text}: percent model error "
            f"100·max|x − x̂|/max|x| = "
            f"{_g(fit.max_error_percent_of_peak)} %, nrmse {_g(fit.nrmse_percent)} % of the "
            f"range (max error {_g(fit.max_error_percent_of_range)} % of the range, rms "
            f"{_g(fit.rms_error)} {out})."
        )
        figure = draw.model_fit_figure(entry.time, entry.current, entry.displacement,
                                       evaluation.predicted, evaluation.warmup_s, units,
                                       f"Model {entry.name}: measured and predicted")
        result.append(_rendered(f"fit-{stem}", caption, figure, svg))

    low, high, source = _output_range(entry)
    desired, first = _inverse_trajectory(low, high)
    current = document.model.inverse().compensate(desired)
    desired, current = desired[first:], current[first:]
    i_low, i_high = current_limits
    caption = (
        f"Model {entry.name}: the inverse compensator's characteristic, the current it commands "
        f"for a desired displacement sweeping the major loop of {source} ({_g(low, 4)}…"
        f"{_g(high, 4)} {out}, dotted) and then three minor loops (the dot marks the start); "
        f"the current spans {_g(float(current.min()))}…{_g(float(current.max()))} {inp}, "
        f"the limits are {i_low:g} / {i_high:g} {inp} (dashed)."
    )
    below, above = desired[current < i_low], desired[current > i_high]
    if below.size or above.size:
        parts = []
        if below.size:
            parts.append(f"below {i_low:g} {inp} for desired displacements from "
                         f"{_g(float(below.min()), 4)} to {_g(float(below.max()), 4)} {out}")
        if above.size:
            parts.append(f"above {i_high:g} {inp} for desired displacements from "
                         f"{_g(float(above.min()), 4)} to {_g(float(above.max()), 4)} {out}")
        caption += (f" It asks for currents {' and '.join(parts)}: the model reaches these "
                    f"displacements only with a current beyond the limits.")
    window = [i_low, i_high]
    input_range = document.fit.get("input_range") if isinstance(document.fit, dict) else None
    if isinstance(input_range, (list, tuple)) and len(input_range) == 2:
        window = [min(window[0], float(input_range[0])), max(window[1], float(input_range[1]))]
    pad = 0.15 * (window[1] - window[0])
    window = (window[0] - pad, window[1] + pad)
    clipped = current.min() < window[0] or current.max() > window[1]
    if clipped:
        caption += (f" The current axis is cut at {window[0]:.3g}…{window[1]:.3g} {inp} (the "
                    f"limits and the identified input range).")
    figure = draw.inverse_figure(desired, current, units,
                                 f"Model {entry.name}: inverse compensator", (low, high),
                                 current_limits, window if clipped else None)
    result.append(_rendered(f"inverse-{stem}", caption, figure, svg))
    orders = document.fit.get("orders") if isinstance(document.fit, dict) else None
    if isinstance(orders, dict) and orders.get("candidates"):
        result.append(_orders_figure(entry, stem, orders, svg))
    return result


def _orders_figure(entry: ModelEntry, stem: str, orders: dict, svg: bool) -> Figure:
    try:
        chosen = (int(orders["chosen"]["play_order"]), int(orders["chosen"]["deadzone_order"]))
        penalty = float(orders["penalty_per_parameter"])
        figure = draw.orders_figure(orders["candidates"], chosen,
                                    f"Model {entry.name}: model orders tried")
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"model {entry.name!r}: the model file's fit.orders block is "
                        f"malformed ({exc!r})") from None
    validation = entry.document.fit.get("validation") or {}
    caption = (
        f"Model {entry.name}: validation nrmse of every model order identify --orders auto "
        f"tried ({len(orders['candidates'])} candidates, validated on "
        f"{validation.get('source', 'held-out data')}); the outlined N = {chosen[0]}, "
        f"L = {chosen[1]} has the lowest score, validation nrmse × (1 + {penalty:g} × "
        f"parameters)."
    )
    return _rendered(f"orders-{stem}", caption, figure, svg)


def _position_text(analysis: RunAnalysis) -> tuple:
    if analysis.position_column == "position_true":
        return "position x (true)", "the true position"
    return "position x (measured)", "the measured position"


def _run_figures(run: RunEntry, analysis: RunAnalysis, stem: str, units: dict,
                 limits: tuple, band: float, settle_s: float, svg: bool) -> list:
    columns = run.columns
    inp, out = draw.unit_label(units.get("input")), draw.unit_label(units.get("output"))
    position = columns[analysis.position_column]
    label, description = _position_text(analysis)
    metrics = analysis.metrics
    instants = analysis.phases.instants() if analysis.phases is not None else []
    result = []

    if analysis.steps:
        steady = metrics.get("steady_state_band")
        error_max = float(np.max(np.abs(analysis.error)))
        limit = max(4.0 * band, 1.25 * steady) if steady is not None else 4.0 * band
        clipped = error_max > limit
        if steady is None:
            verdict = (f"there is no window where the reference has been constant for "
                       f"{settle_s:g} s, so no steady-state error")
        else:
            inside = "inside" if steady <= band else "outside"
            verdict = (f"steady-state error max|e_T| = {_g(steady)} {out}, {inside} the "
                       f"±{band:g} {out} band")
        caption = (
            f"Run {run.name}: step tracking, reference r, desired x_D and {description} (top); "
            f"tracking error e_T = x − x_D with the ±{band:g} {out} band (bottom; shaded where "
            f"the reference has been constant for at least {settle_s:g} s): {verdict}."
        )
        if clipped:
            caption += (f" The error axis is limited to ±{limit:.3g} {out}; the transients after "
                        f"the steps (max |e_T| = {_g(error_max)} {out}) leave it.")
        figure = draw.step_tracking_figure(run.time, columns["reference"], columns["desired"],
                                           position, analysis.settled, band, units,
                                           f"Run {run.name}: step tracking", label,
                                           limit if clipped else None)
        result.append(_rendered(f"steps-{stem}", caption, figure, svg))

    if analysis.phases is not None:
        phases = analysis.phases
        t0, t_end = float(run.time[0]), float(run.time[-1])
        zoom = (max(t0, phases.heating_start_s - _ZOOM_HALF_WIDTH_S),
                min(t_end, phases.heating_start_s + _ZOOM_HALF_WIDTH_S))
        ending = (f"cooling ends at {phases.cooling_end_s:.6g} s" if phases.cooling_end_reached
                  else f"the temperature is not back to {phases.room_c:.4g} °C by the end of the "
                       f"record ({phases.cooling_end_s:.6g} s), which ends the cooling phase")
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
                                           position, columns["temperature"], instants, zoom,
                                           units, f"Run {run.name}: sinusoid tracking", label)
        result.append(_rendered(f"sines-{stem}", caption, figure, svg))

    if analysis.fixed_estimates is not None:
        panels = draw.estimate_panels(columns, units)
        groups = ", ".join(_PANEL_NAMES[name] for name in _panel_keys(columns))
        note = (" Every estimate is constant: the fixed compensator (no adaptation)."
                if analysis.fixed_estimates else "")
        marks = " Dashed lines: the heating and cooling instants." if instants else ""
        caption = (f"Run {run.name}: parameter adaptation over time, {groups} "
                   f"({len(panels)} panels).{note}{marks}")
        figure = draw.adaptation_figure(run.time, columns, units,
                                        f"Run {run.name}: parameter estimates", instants)
        result.append(_rendered(f"adaptation-{stem}", caption, figure, svg))

    low, high = limits
    share = 100.0 * metrics["saturation_fraction"]
    caption = (f"Run {run.name}: commanded current i with the saturation limits {low:g} / "
               f"{high:g} {inp} (dashed); the current is at a limit for {_g(share)} % of the "
               f"samples.")
    if analysis.samples_beyond_limits:
        caption += (f" {analysis.samples_beyond_limits} samples exceed the limits: are they "
                    f"the run's?")
    figure = draw.current_figure(run.time, columns["current"], limits, units,
                                 f"Run {run.name}: commanded current", instants)
    result.append(_rendered(f"current-{stem}", caption, figure, svg))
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


def _identification_table(models: Sequence[ModelEntry]) -> Table:
    header = ("model", "data") + FIT_METRICS
    rows = []
    units = []
    for entry in models:
        fit = entry.document.fit if isinstance(entry.document.fit, dict) else {}
        missing = [key for key in FIT_METRICS if key not in fit]
        if missing:
            raise DataError(f"model {entry.name!r}: the model file's fit block has no "
                            f"{', '.join(missing)} (the identification table needs them)")
        rows.append((entry.name, "identification") + tuple(fit[key] for key in FIT_METRICS))
        validation = fit.get("validation")
        if isinstance(validation, dict):
            rows.append((entry.name, "validation")
                        + tuple(validation.get(key) for key in FIT_METRICS))
        unit = draw.unit_label(entry.document.units.get("output"))
        if unit not in units:
            units.append(unit)
    caption = (f"Identification metrics from each model file's fit block: percentages of the "
               f"measured range or peak (max_error_percent_of_peak is the paper's percent model "
               f"error), rms_error in {' / '.join(units)}, samples after the warm-up.")
    return Table("identification", caption, header, tuple(rows))


_TRACKING_HEADER = ("run", "samples", "duration_s", "position", "rms_tracking_error",
                    "max_abs_tracking_error", "steady_state_band", "rms_room", "rms_heating",
                    "rms_cooling", "saturation_fraction", "estimates")


def _tracking_table(runs, analyses, units, limits, settle_s) -> Table:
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
    out = draw.unit_label(units.get("output"))
    caption = (f"Tracking metrics of each run, on e_T = position − desired in {out} (the true "
               f"position where the run has it): steady_state_band = max|e_T| where the "
               f"reference has been constant for at least {settle_s:g} s (step runs), rms per "
               f"temperature phase found from the temperature column (heated runs), "
               f"saturation_fraction = share of samples with the current at {limits[0]:g} or "
               f"{limits[1]:g} {draw.unit_label(units.get('input'))}.")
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
            for metric in ("rms_tracking_error", "rms_room", "rms_heating", "rms_cooling",
                           "steady_state_band"):
                mine, theirs = a.metrics.get(metric), f.metrics.get(metric)
                if mine is None or theirs is None:
                    continue
                ratio = mine / theirs if theirs > 0 else None
                rows.append((adaptive.name, fixed.name, metric, mine, theirs, ratio))
    if not rows:
        return None
    caption = (f"Adaptive against fixed compensator on the same reference (the fixed run's "
               f"estimates are constant, as with --no-adapt): errors in "
               f"{draw.unit_label(units.get('output'))}, ratio = adaptive / fixed (below 1: "
               f"adaptation helps).")
    return Table("adaptive_vs_fixed", caption,
                 ("adaptive_run", "fixed_run", "metric", "adaptive", "fixed", "ratio"),
                 tuple(rows))


def build_report(models: Sequence[ModelEntry], runs: Sequence[RunEntry],
                 title: str = "msmatool report", current_limits=(-2.0, 2.0),
                 error_band: float = 2.0, settle_s: float = 1.0, svg: bool = False) -> Report:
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
    limits = _limits(current_limits)
    error_band, settle_s = _positive("error_band", error_band), _positive("settle_s", settle_s)

    figures, tables = [], []
    model_keys, run_keys = _Keys(), _Keys()
    for entry in models:
        figures += _model_figures(entry, model_keys.stem(entry.name), limits, svg)
    if models:
        tables.append(_identification_table(models))

    units = dict(models[0].document.units) if models else dict(DEFAULT_UNITS)
    analyses = []
    for run in runs:
        analysis = analyse_run(run, limits, settle_s)
        analyses.append(analysis)
        figures += _run_figures(run, analysis, run_keys.stem(run.name), units, limits,
                                error_band, settle_s, svg)
    if runs:
        tables.append(_tracking_table(runs, analyses, units, limits, settle_s))
        comparison = _comparison_table(runs, analyses, units)
        if comparison is not None:
            tables.append(comparison)
    return Report(title=str(title), figures=tuple(figures), tables=tuple(tables))
