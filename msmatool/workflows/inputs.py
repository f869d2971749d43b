"""What every workflow reads: a lab log (which file, which columns, how to clean it), a model
file, and the checks that the units of the two agree."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Mapping, Optional

from msmatool.errors import DataError, UsageError

#: units of a log whose header, names and options give none (its time's: s)
DEFAULT_UNITS = {"input": "A", "output": "um"}


def default_column_units() -> dict:
    """:data:`DEFAULT_UNITS` as the column units a log's reading falls back to
    (:class:`~msmatool.formats.logs.ColumnUnit`, source ``default``)."""
    from msmatool.formats.logs import ColumnUnit

    return {role: ColumnUnit(unit, "default") for role, unit in DEFAULT_UNITS.items()}


def model_column_units(document, roles=("input", "output")) -> dict:
    """A model's units as the column units of a log read with it: ``roles`` (a log's roles:
    "input", "output", "desired", "reference") map to the model's input, else output unit."""
    from msmatool.formats.logs import ColumnUnit

    return {role: ColumnUnit(document.units["input" if role == "input" else "output"],
                             "model") for role in roles}


@dataclass(frozen=True)
class LogSpec:
    """A log to read and how: picklable, so it can be read in another process.

    Attributes
    ----------
    source : str
        Path, or ``-`` for stdin.
    columns : mapping role -> selector
        Column name (case-insensitive) or 0-based index of each signal, e.g.
        ``{"input": "current", "output": "displacement"}``.
    time : str, optional
        Time column (s); default the column named ``time``.
    rate_hz : float, optional
        Sampling rate for a log without a time column, Hz.
    nan : {"error", "drop", "interpolate"}
    resample : bool
        Interpolate non-uniform sampling onto a uniform grid.
    units : mapping role -> unit, optional
        Units given for the roles (``"time"`` too, default s): a column whose header or name
        gives none is in it; one that gives another is an error.
    content : bytes, optional
        The file's bytes, already read (a log shipped to a worker that may not see the
        file); ``source`` then only names it.
    optional : tuple of str
        Roles the log may lack: a column of theirs that the log does not have is left out of
        the signals (``predict`` of a log without a measured displacement).
    decimal : {".", ","}, optional
        A text log's decimal mark; None: told from the file.
    """

    source: str
    columns: Mapping[str, str]
    time: Optional[str] = None
    rate_hz: Optional[float] = None
    nan: str = "error"
    resample: bool = False
    units: Mapping[str, Optional[str]] = field(default_factory=dict)
    content: Optional[bytes] = field(default=None, repr=False, compare=False)
    optional: tuple = ()
    decimal: Optional[str] = None

    def __post_init__(self):
        import math

        from msmatool.formats.logs import HEADER_UNIT_REFUSES, is_header_unit

        rate = self.rate_hz
        if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float))
                                 or not math.isfinite(rate) or rate <= 0):
            raise UsageError(f"the sampling rate must be a finite number > 0 Hz, got {rate!r}",
                             setting="rate")
        for role, unit in self.units.items():
            if unit is not None and not unit.strip():
                # an empty unit would read as none given, and the default (A, um) would apply
                raise UsageError(f"the {role} unit must be a unit's name, e.g. V or um, got "
                                 f"{unit!r}", setting=f"{role}_unit")
            if unit is not None and not is_header_unit(unit):
                # msmatool writes its CSV headers as "name [unit]": they must read back
                raise UsageError(f"the {role} unit {unit!r} cannot stand in a CSV header: a "
                                 f"unit has no {HEADER_UNIT_REFUSES}", setting=f"{role}_unit")
        self._check_time_unit()

    def _check_time_unit(self) -> None:
        from msmatool.formats.logs import time_unit_key

        unit = self.units.get("time")
        if unit is None:
            return
        try:
            time_unit_key(unit)
        except DataError as exc:
            raise UsageError(str(exc), setting="time_unit") from None
        if self.rate_hz is not None:
            raise UsageError("a time unit is a time column's, but this log's time comes from "
                             "the sampling rate", setting="time_unit")

    def read(self, defaults: Optional[Mapping] = None, output_path: Optional[str] = None):
        """The log's signals (:class:`~msmatool.formats.logs.Signals`); ``defaults`` (role ->
        ColumnUnit) are the units of the roles nothing else gives one. A UsageError when
        ``output_path``, the file the command writes, names one of its columns
        (:func:`refuse_column_as_output`)."""
        from msmatool.formats.logs import extract_signals

        table = read_table(self.source, self.content, self.decimal)
        refuse_column_as_output(output_path, table)
        columns = {role: selector for role, selector in self.columns.items()
                   if role not in self.optional or _has_column(table, selector, role)}
        return extract_signals(table, columns,
                               time=self.time,
                               rate_hz=self.rate_hz, nan=self.nan, resample=self.resample,
                               units=dict(self.units) or None,
                               defaults=dict(defaults) if defaults else None)

    def with_source(self, source: str) -> "LogSpec":
        """The same columns and cleaning for another log (a validation log)."""
        return LogSpec(source, self.columns, self.time, self.rate_hz, self.nan, self.resample,
                       self.units, decimal=self.decimal)


def _has_column(table, selector, role: str) -> bool:
    """Whether ``table`` has the column ``selector`` names."""
    try:
        table.find(selector, role)
    except DataError:
        return False
    return True


def check_time_source(time: Optional[str], rate_hz: Optional[float]) -> None:
    """Refuse a time column and a sampling rate given together: a log's time is one of them."""
    if time is not None and rate_hz is not None:
        raise UsageError("a log's time is its --time-column or the --rate, not both",
                         setting="rate")


def refuse_column_as_output(path: Optional[str], table) -> None:
    """A UsageError when the file to write, ``path``, is a column of the log: one of its
    header's names (case-insensitive, as columns are chosen), or a bare 0-based index of one
    of its columns. ``--output`` used to name the displacement column (``identify log.csv
    --output 4`` meant column 4), and now names the file to write."""
    if path is None:
        return
    text = str(path).strip()
    if text.isdigit() and int(text) < len(table.names):
        what = f"{text} is column {text} of {table.source}"
    elif text.lower() in (name.lower() for name in table.names):
        what = f"'{text}' is a column of {table.source}"
    else:
        return
    raise UsageError(f"{what}: --output is now the file to write; name the displacement "
                     "column with --output-column (see CHANGELOG.md), or give ./" + text +
                     " to write a file of that name", setting="output")


def refuse_index_as_folder(path: str) -> None:
    """A UsageError when a batch's folder to write is a bare number that is no folder yet: a
    0-based column index, as the old ``--output 4`` gave one (a batch reads its logs in its
    workers, so their header names are not checked here)."""
    from pathlib import Path

    text = str(path).strip()
    if text.isdigit() and not Path(text).is_dir():
        raise UsageError(f"{text} looks like a column index: --output is now the folder to "
                         "write; name the displacement column with --output-column (see "
                         f"CHANGELOG.md), or give ./{text} for a folder of that name",
                         setting="output")


def read_table(source: str, content: Optional[bytes] = None, decimal: Optional[str] = None):
    """A table from a path, from stdin for ``-``, or from ``content`` (the file's bytes);
    ``decimal`` a text table's decimal mark (None: told from the file)."""
    from msmatool.formats.logs import read_table as read

    if content is not None:
        return read(source, data=content, decimal=decimal)
    if source != "-":
        return read(source, decimal=decimal)
    if sys.stdin is None or sys.stdin.closed:
        raise DataError("-: standard input is closed")
    return read(source, stdin=sys.stdin.buffer, decimal=decimal)


def make_folder(path) -> None:
    """Create an output folder (and its parents); a one-line error where that fails."""
    from pathlib import Path

    try:
        Path(path).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"{path}: cannot create the folder ({exc.strerror})") from None


def check_units(kind: str, found: Optional[str], expected: Optional[str], source: str,
                reference: Optional[str] = None) -> None:
    """A DataError when a signal's unit differs from the one it must have."""
    from msmatool.units import same_unit

    if found and expected and not same_unit(found, expected):
        reference = reference or f"the model's {kind}"
        raise DataError(f"{source}: the {kind} is in {found} but {reference} is in {expected}")


def model_lambda(document) -> Optional[float]:
    """lambda* from a model file's dynamics block, or None without one
    (:func:`~msmatool.formats.modelfile.dynamics_lambda`, imported when asked for)."""
    from msmatool.formats.modelfile import dynamics_lambda

    return dynamics_lambda(document)


def check_output(path: Optional[str], *inputs) -> None:
    """Fail before the work, not after it, when an output file cannot be written there or
    would overwrite one of the command's inputs (paths, ``-`` and documents are skipped)."""
    if path is None:
        return
    from msmatool.formats.atomic import check_writable, same_file

    for source in inputs:
        if isinstance(source, str) and source != "-" and same_file(source, path):
            raise DataError(f"{path}: is also an input of this command ({source}); write the "
                            "result to another file")
    check_writable(path)
    from msmatool.formats.table_outputs import table_format

    if table_format(path) == "parquet":  # its library missing: say so now, not after the work
        from msmatool.formats.logs.optional_libraries import optional_library

        optional_library("pyarrow", "pyarrow", "writing a Parquet file", path)


def write_output(path: Optional[str], text) -> Optional[str]:
    """Write ``text`` atomically to ``path`` (if any); the path written, or None.

    ``text`` is a str or bytes (or chunks of them), or a
    :class:`~msmatool.formats.table_outputs.TableOutput`, written in the format of the path's
    suffix (``.csv``, ``.csv.gz``, ``.parquet``); a text for a ``.gz`` path is compressed."""
    if path is None:
        return None
    from msmatool.formats.atomic import write_atomic
    from msmatool.formats.table_outputs import TableOutput, gzip_chunks, table_bytes, table_format

    if isinstance(text, TableOutput):
        text = table_bytes(path, text)
    elif table_format(path) == "parquet":
        raise DataError(f"{path}: what this command writes is not a table: a Parquet file "
                        "cannot hold it")
    elif table_format(path) == "csv.gz":
        text = gzip_chunks([text] if isinstance(text, (str, bytes)) else text)
    write_atomic(path, text)
    return path


def output_size_warnings(path: Optional[str]) -> tuple:
    """The warning of a plain CSV written over 50 MB
    (:func:`~msmatool.formats.table_outputs.large_csv_warning`)."""
    from msmatool.formats.table_outputs import large_csv_warning

    return large_csv_warning(path)


class ColumnsCsv:
    """``csv()`` and ``csv_bytes()`` of an outcome that holds ``columns`` (name -> (n,) array)
    and ``column_units`` (name -> unit, for the header's ``name [unit]``: a CSV read back as
    a log then carries the model's units, not the defaults)."""

    def csv(self, progress=None):
        """The CSV text as chunks (:func:`~msmatool.formats.tables.csv_chunks`)."""
        from msmatool.formats.tables import csv_chunks

        return csv_chunks(self.columns, progress=progress, units=self.column_units)

    def table(self, progress=None):
        """The table to write, in the format of the output's suffix
        (:class:`~msmatool.formats.table_outputs.TableOutput`)."""
        from msmatool.formats.table_outputs import TableOutput

        return TableOutput(self.columns, self.column_units or {}, progress=progress)

    def csv_bytes(self, progress=None):
        """The CSV as chunks of bytes, for a file
        (:func:`~msmatool.formats.tables.csv_byte_chunks`: no text to encode again)."""
        from msmatool.formats.tables import csv_byte_chunks

        return csv_byte_chunks(self.columns, progress=progress, units=self.column_units)


def load_model(model):
    """A ModelDocument from a model file's path, or the document itself when given one."""
    from msmatool.formats.modelfile import ModelDocument, read_model

    return model if isinstance(model, ModelDocument) else read_model(model)


def model_sha256(model) -> str:
    """SHA-256 of the model file's bytes (of its JSON, for a document not read from a file)."""
    import hashlib
    from pathlib import Path

    if isinstance(model, str):
        return hashlib.sha256(Path(model).read_bytes()).hexdigest()
    return hashlib.sha256(model.to_json().encode("utf-8")).hexdigest()


def model_name(model) -> str:
    """How messages name a model: its path, or ``the model`` for a document."""
    return model if isinstance(model, str) else "the model"


def require_finite(values, what: str) -> None:
    """A DataError when a result that is about to be reported is NaN or infinite.

    Parameters
    ----------
    values : mapping name -> number (or None), e.g. a metrics dict or a fit block
    what : str
        Whose results they are (for the message).
    """
    import math

    bad = [name for name, value in dict(values).items()
           if isinstance(value, float) and not math.isfinite(value)]
    if bad:
        raise DataError(f"{what}: {', '.join(bad)} not finite: the values cannot be represented "
                        "in double precision once normalized (rescale the log)")
