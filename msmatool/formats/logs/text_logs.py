"""Lab logs in: CSV, TSV, whitespace-separated .dat/.txt (sniffed, header optional) and MATLAB
.mat files, turned into 1-D signals with their units (docs/design.md §6).

Every problem is a :class:`~msmatool.errors.DataError` whose message names the file, and where
it applies the line and the column, so the CLI can print it as it is.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import BinaryIO, Optional

import numpy as np

from msmatool.errors import DataError

NAN_POLICIES = ("error", "drop", "interpolate")
#: relative spread of the sampling interval accepted as uniform (printed times are rounded)
UNIFORM_TOLERANCE = 1e-3
_SNIFF_BYTES = 65536

_UNIT_PATTERN = re.compile(r"^\s*(?P<name>.*?)\s*[\[(]\s*(?P<unit>[^\])]*?)\s*[\])]\s*$")


@dataclass(frozen=True, eq=False)
class Table:
    """A numeric table as read from a file: one column per signal.

    Attributes
    ----------
    source : str
        File name as the user gave it (``<stdin>`` for ``-``).
    names : tuple of str
        Column names without units (``"0"``, ``"1"``, ... for a headerless file).
    units : tuple of (str or None)
        Units parsed from ``name [unit]`` headers.
    columns : tuple of arrays
        The values of each column, float64 (NaN where a cell was empty or ``nan``).
    has_header : bool
    digest : str or Future of str
        SHA-256 of the bytes read, or its computation still running beside the work that
        follows (read :attr:`sha256`).
    line_numbers : callable or None
        Maps a 0-based data row to its 1-based line in the file (text tables only).
    """

    source: str
    names: tuple
    units: tuple
    columns: tuple
    has_header: bool
    digest: object
    line_numbers: Optional[object] = None

    @property
    def sha256(self) -> str:
        """SHA-256 of the bytes read (waits for the hash if it is still running)."""
        return _resolved(self.digest, self.source)

    @property
    def n_rows(self) -> int:
        return self.columns[0].size if self.columns else 0

    def where(self, row: int) -> str:
        """'line N' for a text table, 'row N' (1-based) otherwise."""
        if self.line_numbers is not None:
            return f"line {self.line_numbers(row)}"
        return f"row {row + 1}"

    def find(self, selector, role: str) -> int:
        """Index of the column chosen by name (case-insensitive, units ignored) or 0-based index."""
        text = str(selector).strip()
        lowered = [name.lower() for name in self.names]
        if text.lower() in lowered:
            return lowered.index(text.lower())
        if re.fullmatch(r"\d+", text):
            index = int(text)
            if index < len(self.names):
                return index
            raise DataError(
                f"{self.source}: no column {index} for the {role} "
                f"(the file has {len(self.names)} columns, numbered from 0)"
            )
        listing = ", ".join(self.names)
        hint = "" if self.has_header else "; the file has no header, so give a 0-based index"
        raise DataError(
            f"{self.source}: no column '{text}' for the {role} (columns: {listing}){hint}"
        )


@dataclass(frozen=True, eq=False)
class Signals:
    """Named, uniformly sampled 1-D signals taken from a table.

    Attributes
    ----------
    source : str
    digest : str or Future of str
        The table's SHA-256 (read :attr:`sha256`).
    time : (n_samples,) array, s
    values : dict role -> (n_samples,) array
    names, units : dict role -> str (unit may be None where the file gave none)
    warnings : tuple of str
        What was done to the data on the user's request (rows dropped, interpolated, resampled).
    """

    source: str
    digest: object
    time: np.ndarray
    values: dict
    names: dict
    units: dict
    warnings: tuple = ()

    @property
    def sha256(self) -> str:
        """SHA-256 of the log's bytes (waits for the hash if it is still running)."""
        return _resolved(self.digest, self.source)

    @property
    def sample_rate_hz(self) -> float:
        return float((self.time.size - 1) / (self.time[-1] - self.time[0]))


def _resolved(digest, source: str) -> str:
    if isinstance(digest, str):
        return digest
    try:
        return digest.result()
    except OSError as exc:  # the file went away or changed permissions after the parse
        raise DataError(f"{source}: could not be read again for its SHA-256 "
                        f"({exc.strerror or exc})") from None


#: hashes a log beside the parse and the work after it: pandas' parser and identify use the
#: cores first, the hash waits for a free one only when the provenance needs it
_HASHER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="msmatool-sha256")


def _new_hasher_after_fork() -> None:
    # a forked child (a local pool's worker) inherits the executor but not its thread: work
    # submitted to it there would wait for ever
    global _HASHER
    _HASHER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="msmatool-sha256")


os.register_at_fork(after_in_child=_new_hasher_after_fork)


def split_name_unit(header: str):
    """(name, unit) of a column header: ``displacement [um]`` or ``displacement (um)`` gives
    ("displacement", "um"), a header without a unit (name, None)."""
    match = _UNIT_PATTERN.match(header)
    if match and match.group("name"):
        return match.group("name").strip(), match.group("unit").strip() or None
    return header.strip(), None


#: what a unit written in a header may not hold, as messages say it (:func:`is_header_unit`)
HEADER_UNIT_REFUSES = "bracket, parenthesis, comma, semicolon, quote, '#' or control character"


def is_header_unit(unit: str) -> bool:
    """Whether ``unit`` can stand in a CSV header as ``name [unit]`` and read back as itself:
    no bracket, parenthesis, comma, semicolon (a run CSV's preamble separates its fields
    with it), quote, ``#`` or control character, no space at its ends."""
    return (bool(unit) and unit == unit.strip()
            and not any(character in '[](),;"#' or not character.isprintable()
                        for character in unit)
            and split_name_unit(f"x [{unit}]") == ("x", unit))


def _whitespace_names(fields):
    """Column names of a whitespace-separated header whose units stand apart
    (``time [s] current [A]``): each ``[unit]`` joins the name before it; None when no field
    is a unit of its own."""
    if not any(field.startswith("[") for field in fields[1:]):
        return None
    names = []
    for field in fields:
        if field.startswith("[") and names:
            names[-1] = f"{names[-1]} {field}"
        else:
            names.append(field)
    return names


def _check_unique(names, label: str) -> None:
    """Refuse a header that names two columns alike: which is meant cannot be told."""
    seen = set()
    for name in names:
        if name in seen:
            raise DataError(f"{label}: the header names two columns '{name}': rename one (a "
                            "column is chosen by its name)")
        seen.add(name)


def is_number(text: str) -> bool:
    """Whether ``text`` parses as a float (a header cell does not)."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_table(source: str, stdin: Optional[BinaryIO] = None,
               data: Optional[bytes] = None) -> Table:
    """Read a table from a path, or from ``stdin`` when ``source`` is ``-``.

    ``data``, when given, is the file's content already read (a log shipped to a worker on
    another machine): ``source`` then only names it (its suffix says its format).

    Raises
    ------
    DataError
        Missing, empty, binary or malformed file.
    """
    if data is not None:
        label, suffix, path = source, Path(source).suffix.lower(), None
        head = data[:_SNIFF_BYTES]

        def content() -> bytes:
            return data
    elif source == "-":
        if stdin is None:
            raise DataError("no standard input to read '-' from")
        data = stdin.read()
        label, suffix, path = "<stdin>", "", None
        head = data[:_SNIFF_BYTES]

        def content() -> bytes:
            return data
    else:
        path = Path(source)
        label = source
        if not path.exists():
            raise DataError(f"{label}: no such file")
        if path.is_dir():
            raise DataError(f"{label}: is a directory, not a log file")
        suffix = path.suffix.lower()
        with open(path, "rb") as stream:
            head = stream.read(_SNIFF_BYTES)

        def content() -> bytes:
            return path.read_bytes()
    if not head.strip() and not content().strip():
        raise DataError(f"{label}: the file is empty")
    hashed = path if path is not None else data  # the bytes as given, whatever they decode to
    if head[:2] in (b"\xff\xfe", b"\xfe\xff"):  # UTF-16 (a spreadsheet's "Unicode text")
        try:
            utf8 = content().decode("utf-16").encode("utf-8")
        except UnicodeDecodeError as exc:
            raise DataError(f"{label}: not a text table (broken UTF-16 at byte "
                            f"{exc.start})") from None
        head, path = utf8[:_SNIFF_BYTES], None

        def content() -> bytes:
            return utf8
    if suffix == ".mat" or head[:6] == b"MATLAB" or head[:8] == b"\x89HDF\r\n\x1a\n":
        table = _read_mat(content(), label)
    else:
        table = _read_text(head, content, label, path)
    # hashed after the parse (whose threads use every core), beside what the caller does next
    # (hashlib releases the GIL); the file is read again for it, from the page cache
    return replace(table, digest=_HASHER.submit(_sha256, hashed))


def _sha256(source) -> str:
    if isinstance(source, bytes):
        return hashlib.sha256(source).hexdigest()
    with open(source, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()


def _read_mat(data: bytes, label: str) -> Table:
    import scipy.io

    if data[:8] == b"\x89HDF\r\n\x1a\n" or b"MATLAB 7.3" in data[:128]:
        raise DataError(
            f"{label}: MATLAB v7.3 (HDF5) files are not supported; save with -v7 in MATLAB"
        )
    try:
        contents = scipy.io.loadmat(io.BytesIO(data), squeeze_me=True)
    except Exception as exc:  # scipy raises several unrelated types for corrupt files
        raise DataError(f"{label}: not a readable MATLAB .mat file ({exc})") from None
    names, columns = [], []
    for key, value in contents.items():
        if key.startswith("__"):
            continue
        array = np.asarray(value)
        if not np.issubdtype(array.dtype, np.number):
            continue
        if np.iscomplexobj(array):  # refuse, don't guess: the real part, or the magnitude?
            raise DataError(f"{label}: the variable '{key}' is complex; save its real part "
                            "(or magnitude) as a real variable")
        if array.ndim == 1:
            names.append(key)
            columns.append(array.astype(np.float64))
        elif array.ndim == 2:
            # a matrix of signals: one column per signal, named variable[column]
            matrix = array if array.shape[0] >= array.shape[1] else array.T
            for index in range(matrix.shape[1]):
                names.append(f"{key}[{index}]")
                columns.append(matrix[:, index].astype(np.float64))
    if not columns:
        raise DataError(f"{label}: the .mat file holds no numeric vector or matrix")
    lengths = {column.size for column in columns}
    if len(lengths) != 1:
        by_length = ", ".join(f"{n}={c.size}" for n, c in zip(names, columns))
        raise DataError(f"{label}: the .mat variables have different lengths ({by_length})")
    return Table(
        source=label,
        names=tuple(names),
        units=tuple([None] * len(names)),
        columns=tuple(columns),
        has_header=True,
        digest="",
    )


def _sniff_delimiter(line: str, head_text: str = "") -> str:
    """The delimiter of a text table by its first content line: a tab, a comma or a
    semicolon, else runs of whitespace. A tab-separated first line counts as whitespace too
    when a later line of ``head_text`` separates its cells by spaces alone and no line holds
    an empty cell between tabs (a .dat file written partly with tabs, partly with spaces:
    a real TSV never separates cells by spaces)."""
    for candidate in ("\t", ",", ";"):
        if candidate in line:
            if candidate == "\t" and _tabs_and_spaces_mixed(head_text):
                return r"\s+"
            return candidate
    return r"\s+"


def _tabs_and_spaces_mixed(head_text: str) -> bool:
    """Whether content lines of ``head_text`` (its last line left out: it may be cut) separate
    cells by spaces alone, none has an empty tab-separated cell, and none has a cell with a
    space inside (a header's ``time [s]`` beside tabs)."""
    spaces_alone = False
    for _, line in _content_lines("\n".join(head_text.splitlines()[:-1])):
        cells = line.strip(" ").split("\t")
        if len(cells) > 1:
            if any(cell.strip() == "" or " " in cell.strip() for cell in cells):
                return False
        elif re.search(r"\S\s+\S", line.strip()):
            spaces_alone = True
    return spaces_alone


def _content_lines(text: str):
    """(line number, line) of every line that is neither blank nor a # comment."""
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            yield number, line


def _read_text(head: bytes, content, label: str, path: Optional[Path]) -> Table:
    """Parse a text table from its first bytes (``head``, which decide delimiter and header) and
    the whole content (``content()``, read again only where needed: stdin, or to name a line in
    an error). A file of up to 64 MiB of plain numbers is parsed without pandas
    (:func:`_plain_table`); for the others, given a ``path``, pandas reads the file itself,
    which is faster."""
    zero = head.find(b"\x00")
    if zero >= 0:
        raise DataError(f"{label}: not a text table (binary data at byte {zero})")
    complete = len(head) < _SNIFF_BYTES
    try:
        head_text = head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if complete or exc.start < len(head) - 4:  # not a character cut at the boundary
            raise DataError(f"{label}: not a text table (not UTF-8 at byte {exc.start})") from None
        head_text = head[: exc.start].decode("utf-8")
    first = next(_content_lines(head_text), None)
    if first is None and not complete:
        first = next(_content_lines(content().decode("utf-8", errors="replace")), None)
    if first is None:
        raise DataError(f"{label}: the file is empty")
    first_number, first_line = first
    delimiter = _sniff_delimiter(first_line, head_text)
    fields = re.split(delimiter, first_line.strip())
    has_header = not all(is_number(field) for field in fields)
    header_line = first_number if has_header else None
    if has_header:
        names = fields
        if delimiter == r"\s+":
            names = _whitespace_names(fields) or fields
        _check_unique([split_name_unit(field)[0].lower() for field in names], label)

    def line_numbers(row: int) -> int:
        skip = 1 if has_header else 0
        text = content().decode("utf-8", errors="replace")
        for index, (number, _) in enumerate(_content_lines(text)):
            if index == row + skip:
                return number
        return -1

    merged = _whitespace_names(fields) if has_header and delimiter == r"\s+" else None
    skip_initial_space = delimiter != r"\s+" and (delimiter + " ") in head_text
    size = len(head) if complete else (path.stat().st_size if path is not None
                                       else len(content()))
    if size <= _PLAIN_PARSE_BYTES:
        plain = _plain_table(head if complete else content(), first_number,
                             (merged or fields) if has_header else None,
                             len(merged or fields), delimiter, skip_initial_space, label,
                             line_numbers)
        if plain is not None:
            return plain
    import pandas as pd

    try:
        # only the options this file needs: each one slows pandas' C parser down
        options = {"header": 0 if has_header else None}
        if merged is not None:  # "time [s] current [A]": the units are words of their own
            options.update(header=None, skiprows=first_number, names=merged)
        if delimiter != ",":
            options["sep"] = delimiter
        if b"#" in head:
            options["comment"] = "#"
        if skip_initial_space:
            options["skipinitialspace"] = True
        source = (lambda: io.BytesIO(content())) if path is None else (lambda: path)
        try:
            # all-numeric (the usual log): no type inference, the fastest parse
            frame = pd.read_csv(source(), dtype=np.float64, **options)
        except ValueError as exc:
            if isinstance(exc, (pd.errors.ParserError, UnicodeDecodeError)):
                raise
            # a non-numeric cell: parse again with inference, to name the cell below
            frame = pd.read_csv(source(), **options)
    except pd.errors.ParserError as exc:
        found = re.search(r"line (\d+)", str(exc))
        where = f" at line {found.group(1)}" if found else ""
        raise DataError(f"{label}: rows have different numbers of columns{where}") from None
    except pd.errors.EmptyDataError:
        raise DataError(f"{label}: the file is empty") from None
    except UnicodeDecodeError:
        # pandas counts from its own chunk: find the offset in the file
        try:
            content().decode("utf-8")
            where = ""
        except UnicodeDecodeError as exc:
            where = f" at byte {exc.start}"
        raise DataError(f"{label}: not a text table (not UTF-8{where})") from None
    if len(frame) == 0:
        if has_header:
            raise DataError(f"{label}: the file has a header (line {header_line}) but no data rows")
        raise DataError(f"{label}: the file has no data rows")

    if has_header:
        parsed = [split_name_unit(str(name)) for name in frame.columns]
        names = tuple(name for name, _ in parsed)
        units = tuple(unit for _, unit in parsed)
    else:
        names = tuple(str(index) for index in range(frame.shape[1]))
        units = tuple([None] * frame.shape[1])

    columns = []
    for index, name in enumerate(names):
        series = frame.iloc[:, index]
        if series.dtype.kind in "fiu":
            columns.append(series.to_numpy(dtype=np.float64))
            continue
        numeric = pd.to_numeric(series, errors="coerce")
        bad = numeric.isna() & series.notna()
        if bad.any():
            row = int(np.argmax(bad.to_numpy()))
            table = Table(label, names, units, (), has_header, "", line_numbers)
            raise DataError(
                f"{label}: {table.where(row)}, column '{name}': not a number: "
                f"{str(series.iloc[row])[:40]!r}"
            )
        columns.append(numeric.to_numpy(dtype=np.float64))
    return Table(
        source=label,
        names=names,
        units=units,
        columns=tuple(columns),
        has_header=has_header,
        digest="",
        line_numbers=line_numbers,
    )


#: text logs up to this size whose cells are all plain decimal numbers are parsed by a compiled
#: pass (formats/plain_numbers.py), without pandas: its import is a fifth of a fresh
#: ``identify``, more than parsing a million rows; larger logs are left to pandas, which reads
#: them in chunks (a 10-million-row log's bytes and its columns would not fit in the memory
#: its parse may use)
_PLAIN_PARSE_BYTES = 64 * 2**20
#: whitespace other than spaces and tabs: Python's split sees it, pandas' r"\s+" does not
_UNUSUAL_SPACE = re.compile(r"[^\S \t]")
#: line breaks of str.splitlines (which numbers the lines) that pandas does not break at
_OTHER_BREAKS = re.compile("[\x0b\x0c\x1c-\x1e\x85\u2028\u2029]|\r(?!\n)")


def _plain_table(raw: bytes, first_number: int, header: Optional[list], width: int,
                 delimiter: str, skip_initial_space: bool, label: str,
                 line_numbers) -> Optional[Table]:
    r"""The table of a log whose data rows hold plain decimal numbers only, all rows alike,
    parsed by :func:`msmatool.formats.plain_numbers.parse_plain_numbers`; None for anything
    else, which pandas then parses (and whose faults it names).

    Gives what pandas gives for such a file: the same names and units, and the same doubles
    (checked on 2.4 million values printed with %.17g, %.15g, %.6g, %.10f, %.3e and repr, and
    by a property test).

    Parameters
    ----------
    raw : bytes
        The whole file.
    first_number : int
        Line number (from 1) of the first line that is neither blank nor a comment: the
        header, or the first data row.
    header : list of str, optional
        The header's fields (None: no header).
    width : int
        Cells per row.
    delimiter : str
        ``"\t"``, ``","``, ``";"`` or ``r"\s+"``.
    skip_initial_space : bool
        Spaces after a delimiter are not part of a cell.
    """
    start = 0  # the data's first byte: after the blank lines and the header
    for _ in range(first_number - 1 + (header is not None)):
        newline = raw.find(b"\n", start)
        if newline < 0:
            return None
        start = newline + 1
    try:
        before = raw[:start].decode("utf-8")
    except UnicodeDecodeError:
        return None
    lines = before.replace("\r\n", "\n").split("\n")
    if raw.startswith(b"\xef\xbb\xbf") or _OTHER_BREAKS.search(before) \
            or any(line and not line.startswith("#") for line in lines[:first_number - 1]) \
            or any("#" in line for line in lines[first_number - 1:]):
        # a byte-order mark (pandas drops it); before the first row or header, anything but
        # blank lines and lines that start with # (a preamble, as a run CSV's: pandas skips
        # them as comments); a # in the header (the data's own are refused by the parser)
        return None
    if header is not None:
        line = lines[first_number - 1]
        if any(not field or '"' in field for field in header):
            return None  # pandas names an empty header cell itself, and unquotes quoted ones
        if delimiter == r"\s+" and _UNUSUAL_SPACE.search(line):
            return None  # whitespace pandas does not split at (a no-break space, ...)
        if delimiter != r"\s+" and line != line.strip():
            return None  # a leading or trailing delimiter (a tab) is a cell of its own
    from msmatool.formats.plain_numbers import parse_plain_numbers

    columns = parse_plain_numbers(raw, start, delimiter, skip_initial_space, width)
    if columns is None:
        return None
    if header is not None:
        parsed = [split_name_unit(name) for name in header]
        names = tuple(name for name, _ in parsed)
        units = tuple(unit for _, unit in parsed)
    else:
        names = tuple(str(index) for index in range(width))
        units = tuple([None] * width)
    return Table(source=label, names=names, units=units, columns=columns,
                 has_header=header is not None, digest="", line_numbers=line_numbers)


_SECONDS_PER = {None: 1.0, "s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6,
                "min": 60.0}


def _time_scale(table: Table, index: int) -> float:
    """Seconds per unit of the time column, from its header's unit."""
    unit = table.units[index]
    key = unit.lower() if unit else None
    if key not in _SECONDS_PER:
        raise DataError(
            f"{table.source}: column '{table.names[index]}': unknown time unit '{unit}' "
            f"(known: s, ms, us, min)"
        )
    return _SECONDS_PER[key]


def extract_signals(
    table: Table,
    selectors: dict,
    time: Optional[str] = None,
    rate_hz: Optional[float] = None,
    nan: str = "error",
    resample: bool = False,
    units: Optional[dict] = None,
) -> Signals:
    """Take uniformly sampled signals from a table.

    Parameters
    ----------
    table : Table
    selectors : dict role -> column name or 0-based index, e.g. ``{"current": "current"}``
    time : str, optional
        The time column (s); default the column named ``time`` if there is one.
    rate_hz : float, optional
        Sampling rate when the table has no time column.
    nan : {"error", "drop", "interpolate"}
        What to do with NaN or infinite cells in the chosen columns.
    resample : bool
        Interpolate onto a uniform grid instead of rejecting non-uniform sampling.
    units : dict role -> str, optional
        Units that override (or supply) the header's.

    Raises
    ------
    DataError
        With ``remedy`` ``"nan_policy"`` for a NaN or infinite cell in a signal column,
        ``"resample"`` for non-uniform sampling and ``"time_source"`` when the table has no
        time column and no rate is given.
    """
    if nan not in NAN_POLICIES:
        raise DataError(f"unknown NaN policy '{nan}' (choose from {', '.join(NAN_POLICIES)})")
    if rate_hz is not None and not (np.isfinite(rate_hz) and rate_hz > 0):
        raise DataError(f"the sampling rate must be > 0 Hz, got {rate_hz:g}")
    chosen, time_index = _choose_columns(table, selectors, time, rate_hz)
    checked = dict(chosen)
    if time_index is not None:
        checked["time"] = time_index
    # the table's own arrays (read-only use below; the interpolation copies before it writes)
    values = {role: table.columns[index] for role, index in checked.items()}
    bad_rows = _non_finite_rows(table, checked, values, nan)
    if time_index is not None:
        scale = _time_scale(table, time_index)
        column = values.pop("time")
        sample_time = column if scale == 1.0 else column * scale
        time_label = f"column '{table.names[time_index]}'"
    else:
        sample_time = np.arange(table.n_rows) / rate_hz
        time_label = f"time from the sampling rate {rate_hz:g} Hz"
    notes = []
    kept_rows = None  # table row of every kept sample once rows are dropped, for messages
    if bad_rows is not None:
        sample_time, values, kept_rows = _apply_nan_policy(
            table, sample_time, values, bad_rows, nan, notes)
    if sample_time.size < 2:
        raise DataError(f"{table.source}: at least two samples are needed, got {sample_time.size}")
    sample_time, values = _uniform_sampling(
        table, sample_time, values, _Where(table, time_label, kept_rows), resample, notes)
    given_units = units or {}
    _check_units(table, chosen, given_units)
    return Signals(
        source=table.source,
        digest=table.digest,
        time=sample_time,
        values=values,
        names={role: table.names[index] for role, index in chosen.items()},
        units={role: given_units.get(role) or table.units[index] for role, index in chosen.items()},
        warnings=tuple(notes),
    )


def _choose_columns(table: Table, selectors: dict, time: Optional[str],
                    rate_hz: Optional[float]):
    """(role -> column index, index of the time column or None when the rate makes the time)."""
    chosen = {role: table.find(selector, role) for role, selector in selectors.items()}
    time_index = None
    lowered = [name.lower() for name in table.names]
    if time is not None:
        time_index = table.find(time, "time")
        if rate_hz is not None:
            raise DataError(
                f"{table.source}: both a time column and a sampling rate were given")
    elif "time" in lowered:
        if rate_hz is not None:
            raise DataError(f"{table.source}: the log has a 'time' column and a sampling rate "
                            "was given too: the rate is for logs without one")
        time_index = lowered.index("time")
    if time_index is None and rate_hz is None:
        raise DataError(f"{table.source}: no 'time' column", remedy="time_source")
    for role, index in chosen.items():
        if index == time_index:
            raise DataError(f"{table.source}: column '{table.names[index]}' cannot be both "
                            f"the time and the {role}")
    roles = list(chosen)
    for position, role in enumerate(roles):
        for other in roles[position + 1:]:
            if chosen[role] == chosen[other]:
                raise DataError(f"{table.source}: column '{table.names[chosen[role]]}' cannot "
                                f"be both the {role} and the {other}")
    return chosen, time_index


def _non_finite_rows(table: Table, checked: dict, values: dict, nan: str):
    """Rows with a NaN or infinite value in any checked column (None if there is none).

    A non-finite time is always an error, a non-finite signal one unless the policy accepts it.
    """
    bad_rows, first = None, None  # first: (row, role, column index) of the earliest refusal
    for role, index in checked.items():
        finite = np.isfinite(values[role])
        if finite.all():
            continue
        bad = ~finite
        if nan == "error" or role == "time":
            row = int(np.argmax(bad))
            if first is None or row < first[0]:
                first = (row, role, index)
        bad_rows = bad if bad_rows is None else bad_rows | bad
    if first is not None:  # the one that comes first in the file
        row, role, index = first
        what = "empty or NaN" if np.isnan(values[role][row]) else "infinite"
        raise DataError(
            f"{table.source}: {table.where(row)}, column '{table.names[index]}': {what} value",
            remedy=None if role == "time" else "nan_policy",
        )
    return bad_rows


def _apply_nan_policy(table: Table, sample_time: np.ndarray, values: dict,
                      bad_rows: np.ndarray, nan: str, notes: list):
    """Drop or interpolate the ``bad_rows``: (time, values, kept table rows or None)."""
    count = int(bad_rows.sum())
    if nan == "drop":
        kept_rows = np.nonzero(~bad_rows)[0]
        values = {role: v[~bad_rows] for role, v in values.items()}
        notes.append(f"dropped {count} rows with NaN or infinite values")
        return sample_time[~bad_rows], values, kept_rows
    if (~bad_rows).sum() < 2:
        raise DataError(f"{table.source}: fewer than two finite rows to interpolate from")
    filled = {}
    for role, v in values.items():
        finite = np.isfinite(v)
        v = v.copy()
        v[~finite] = np.interp(sample_time[~finite], sample_time[finite], v[finite])
        filled[role] = v
    notes.append(f"interpolated {count} rows with NaN or infinite values")
    return sample_time, filled, None


@dataclass(frozen=True)
class _Where:
    """How a sample is named in a message: its table line or row, and the time it came from."""

    table: Table
    time_label: str
    kept_rows: Optional[np.ndarray]

    def __call__(self, sample: int) -> str:
        row = sample if self.kept_rows is None else int(self.kept_rows[sample])
        return f"{self.table.source}: {self.table.where(row)}, {self.time_label}"


def _uniform_sampling(table: Table, sample_time: np.ndarray, values: dict, where: _Where,
                      resample: bool, notes: list):
    """Check the time increases and is uniform; resample onto a uniform grid if asked to.

    Checked for a rate-made time too: dropped rows leave gaps in it.
    """
    steps = np.diff(sample_time)
    smallest, largest = float(steps.min()), float(steps.max())
    if smallest <= 0:
        sample = int(np.argmax(steps <= 0)) + 1
        raise DataError(
            f"{where(sample)}: time does not increase "
            f"({sample_time[sample - 1]:g} s, then {sample_time[sample]:g} s)"
        )
    mean_step = float(sample_time[-1] - sample_time[0]) / steps.size
    # max|step - mean| is reached at the smallest or the largest step (rounding is monotone)
    uniform = max(largest - mean_step, mean_step - smallest) <= 0.5 * UNIFORM_TOLERANCE * mean_step
    if uniform:
        return sample_time, values
    median = float(np.median(steps))
    deviation = np.abs(steps - median) > UNIFORM_TOLERANCE * median
    if not deviation.any():
        return sample_time, values
    if not resample:
        sample = int(np.argmax(deviation)) + 1
        after_drop = " after dropping rows" if where.kept_rows is not None else ""
        raise DataError(
            f"{where(sample)}: non-uniform sampling{after_drop} "
            f"(step {steps[sample - 1]:g} s, median {median:g} s)",
            remedy="resample",
        )
    # in Python floats: a span of 1e308 over a tiny step is infinitely many, not a warning
    grid_steps = (float(sample_time[-1]) - float(sample_time[0])) / median
    if not math.isfinite(grid_steps) or grid_steps + 1 > MAX_RESAMPLED * sample_time.size:
        made = ("infinitely many" if not math.isfinite(grid_steps) else
                f"{int(grid_steps) + 1:,}" if grid_steps < 1e12 else f"{grid_steps:.3g}")
        raise DataError(f"{table.source}: resampling {sample_time.size:,} samples at the median "
                        f"step {median:g} s would make {made}: the log's time has gaps far "
                        "larger than its steps (check the time column)")
    count = int(math.floor(grid_steps + 1e-9)) + 1
    grid = sample_time[0] + median * np.arange(count)
    values = {role: np.interp(grid, sample_time, v) for role, v in values.items()}
    notes.append(f"resampled {sample_time.size} samples onto {count} at a uniform {median:g} s")
    return grid, values


#: resampling may make at most this many times as many samples as the log has
MAX_RESAMPLED = 10


def _check_units(table: Table, chosen: dict, given_units: dict) -> None:
    """A unit given for a role must agree with the unit in its column's header, if any."""
    from msmatool.units import same_unit

    for role, index in chosen.items():
        header_unit, given = table.units[index], given_units.get(role)
        if given and header_unit and not same_unit(given, header_unit):
            raise DataError(
                f"{table.source}: column '{table.names[index]}' is in {header_unit} by its "
                f"header, but the {role} unit given is {given}")
        if header_unit and not is_header_unit(header_unit):
            # it would go into the model file, and every CSV written from it would break
            raise DataError(
                f"{table.source}: column '{table.names[index]}': its unit {header_unit!r} "
                f"cannot stand in the CSV headers msmatool writes (a {HEADER_UNIT_REFUSES}): "
                "rename it in the header")
