"""What every workflow reads: a lab log (which file, which columns, how to clean it), a model
file, and the checks that the units of the two agree."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Mapping, Optional

from msmatool.errors import DataError, UsageError

#: units of a log whose header and options give none
DEFAULT_UNITS = {"input": "A", "output": "um"}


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
        Units where the header has none.
    content : bytes, optional
        The file's bytes, already read (a log shipped to a worker that may not see the
        file); ``source`` then only names it.
    optional : tuple of str
        Roles the log may lack: a column of theirs that the log does not have is left out of
        the signals (``predict`` of a log without a measured displacement).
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

    def read(self):
        """The log's signals (:class:`~msmatool.formats.logs.Signals`)."""
        from msmatool.formats.logs import extract_signals

        table = read_table(self.source, self.content)
        columns = {role: selector for role, selector in self.columns.items()
                   if role not in self.optional or _has_column(table, selector, role)}
        return extract_signals(table, columns,
                               time=self.time,
                               rate_hz=self.rate_hz, nan=self.nan, resample=self.resample,
                               units=dict(self.units) or None)

    def with_source(self, source: str) -> "LogSpec":
        """The same columns and cleaning for another log (a validation log)."""
        return LogSpec(source, self.columns, self.time, self.rate_hz, self.nan, self.resample,
                       self.units)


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
        raise UsageError("a log's time is its --time column or the --rate, not both",
                         setting="rate")


def read_table(source: str, content: Optional[bytes] = None):
    """A table from a path, from stdin for ``-``, or from ``content`` (the file's bytes)."""
    from msmatool.formats.logs import read_table as read

    if content is not None:
        return read(source, data=content)
    if source != "-":
        return read(source)
    if sys.stdin is None or sys.stdin.closed:
        raise DataError("-: standard input is closed")
    return read(source, stdin=sys.stdin.buffer)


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


def write_output(path: Optional[str], text: str) -> Optional[str]:
    """Write ``text`` atomically to ``path`` (if any); the path written, or None."""
    if path is None:
        return None
    from msmatool.formats.atomic import write_atomic

    write_atomic(path, text)
    return path


class ColumnsCsv:
    """``csv()`` and ``csv_bytes()`` of an outcome that holds ``columns`` (name -> (n,) array)
    and ``column_units`` (name -> unit, for the header's ``name [unit]``: a CSV read back as
    a log then carries the model's units, not the defaults)."""

    def csv(self, progress=None):
        """The CSV text as chunks (:func:`~msmatool.formats.tables.csv_chunks`)."""
        from msmatool.formats.tables import csv_chunks

        return csv_chunks(self.columns, progress=progress, units=self.column_units)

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
