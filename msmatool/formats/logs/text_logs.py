"""Text logs (CSV, TSV, whitespace-separated .dat/.txt) read into a table: the delimiter
sniffed and the header told from the first content line, plain-number files parsed by the
compiled pass of :mod:`~msmatool.formats.logs.plain_numbers`, every other file by pandas, and
its faults named by file, line and column."""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from msmatool.errors import DataError
from msmatool.formats.logs.column_headers import (
    check_unique_names, is_header_row, is_number, split_name_unit, whitespace_names,
)
from msmatool.formats.logs.log_table import Table

#: the first bytes of a file, which decide its format, delimiter and header
SNIFF_BYTES = 65536


def _sniff_delimiter(line: str, head_text: str = "") -> str:
    """The delimiter of a text table by its first content line: a tab, a comma or a
    semicolon, else runs of whitespace; a semicolon before a comma where every comma is in a
    number written with a decimal comma (``0,0005;1,234``). A tab-separated first line counts
    as whitespace too
    when a later line of ``head_text`` separates its cells by spaces alone and no line holds
    an empty cell between tabs (a .dat file written partly with tabs, partly with spaces:
    a real TSV never separates cells by spaces)."""
    if ";" in line and "," in line and "\t" not in line and all(
            is_number(cell.replace(",", ".")) or "," not in cell for cell in line.split(";")):
        return ";"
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


@dataclass(frozen=True)
class _TextLayout:
    """How a text table is laid out, told from its first content line."""

    #: line number (from 1) of the first line that is neither blank nor a comment: the header,
    #: or the first data row
    first_number: int
    delimiter: str
    #: the first content line's cells
    fields: list
    has_header: bool
    #: a whitespace-separated header's names with their units joined (``time [s]``), or None
    merged: Optional[list]
    #: spaces after a delimiter are not part of a cell
    skip_initial_space: bool
    #: the decimal mark, "." or "," (``0,0005;1,234``)
    decimal: str = "."


def read_text_table(head: bytes, content, label: str, path: Optional[Path],
                    decimal: Optional[str] = None) -> Table:
    """Parse a text table from its first bytes (``head``, which decide delimiter and header) and
    the whole content (``content()``, read again only where needed: stdin, or to name a line in
    an error). A file of plain numbers is parsed without pandas (:func:`_plain_table`; beyond
    64 MiB, given its ``path``, read in pieces); for the others, given a ``path``, pandas reads
    the file itself, which is faster.

    ``decimal`` is the decimal mark, ``"."`` or ``","``; None: a comma when the cells are
    separated by semicolons or tabs and the first data row's numbers are written with decimal
    commas (:func:`_decimal_mark`), else a point."""
    head_text, complete = _head_text(head, label)
    layout = _text_layout(head_text, complete, content, label, decimal)
    line_numbers = _line_numbers(content, layout.has_header)
    size = len(head) if complete else (path.stat().st_size if path is not None
                                       else len(content()))
    if layout.decimal == "." and (size <= _PLAIN_PARSE_BYTES or path is not None):
        cells = layout.merged or layout.fields
        large = size > _PLAIN_PARSE_BYTES  # read from the file in pieces, not as one bytes
        plain = _plain_table(head if complete or large else content(), layout.first_number,
                             cells if layout.has_header else None, len(cells),
                             layout.delimiter, layout.skip_initial_space, label, line_numbers,
                             path if large else None)
        if plain is not None:
            return plain
    frame = _pandas_frame(head, content, label, path, layout)
    return _frame_table(frame, label, layout, line_numbers)


def _head_text(head: bytes, label: str):
    """(the first bytes decoded, whether they are the whole file); refuses binary data and
    bytes that are not UTF-8 (a character cut at the end of ``head`` is left out)."""
    zero = head.find(b"\x00")
    if zero >= 0:
        raise DataError(f"{label}: not a text table (binary data at byte {zero})")
    complete = len(head) < SNIFF_BYTES
    try:
        head_text = head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if complete or exc.start < len(head) - 4:  # not a character cut at the boundary
            raise DataError(f"{label}: not a text table (not UTF-8 at byte {exc.start})") from None
        head_text = head[: exc.start].decode("utf-8")
    return head_text, complete


def _text_layout(head_text: str, complete: bool, content, label: str,
                 decimal: Optional[str] = None) -> _TextLayout:
    """The delimiter, the decimal mark and the header, from the first line that is neither
    blank nor a comment (looked for in the whole file when the first bytes hold none)."""
    first = next(_content_lines(head_text), None)
    if first is None and not complete:
        first = next(_content_lines(content().decode("utf-8", errors="replace")), None)
    if first is None:
        raise DataError(f"{label}: the file is empty")
    first_number, first_line = first
    delimiter = _sniff_delimiter(first_line, head_text)
    fields = re.split(delimiter, first_line.strip())
    mark = _decimal_mark(decimal, delimiter, fields, head_text, label)
    has_header = is_header_row([field.replace(",", ".") for field in fields] if mark == ","
                               else fields)
    if has_header:
        names = fields
        if delimiter == r"\s+":
            names = whitespace_names(fields) or fields
        check_unique_names([split_name_unit(field)[0].lower() for field in names], label)
    merged = whitespace_names(fields) if has_header and delimiter == r"\s+" else None
    skip_initial_space = delimiter != r"\s+" and (delimiter + " ") in head_text
    return _TextLayout(first_number, delimiter, fields, has_header, merged, skip_initial_space,
                       mark)


#: a number written with a decimal comma (``-0,0005``, ``1,2e-3``)
_DECIMAL_COMMA = re.compile(r"[+-]?\d*,\d+(?:[eE][+-]?\d+)?|[+-]?\d+,(?:[eE][+-]?\d+)?")


def _decimal_mark(decimal: Optional[str], delimiter: str, fields: list, head_text: str,
                  label: str) -> str:
    """The decimal mark: ``decimal`` when given (a comma only where the cells are not
    separated by commas), else a comma when the cells are separated by semicolons or tabs and
    the first row of numbers (``fields``, or the line after a header) has a number with a
    decimal comma and none with a point."""
    if decimal is not None:
        if decimal not in (".", ","):
            raise DataError(f"the decimal mark is '.' or ',', got {decimal!r}")
        if decimal == "," and delimiter == ",":
            raise DataError(f"{label}: its cells are separated by commas, so a comma cannot "
                            "be its decimal mark too")
        return decimal
    if delimiter not in (";", "\t"):
        return "."
    rows = [fields]
    lines = _content_lines(head_text)
    next(lines, None)
    second = next(lines, None)
    if second is not None:
        rows.append(re.split(delimiter, second[1].strip()))
    for cells in rows:
        cells = [cell.strip() for cell in cells if cell.strip()]
        if cells and all(is_number(cell.replace(",", ".")) for cell in cells):
            commas = any(_DECIMAL_COMMA.fullmatch(cell) for cell in cells)
            points = any("." in cell for cell in cells)
            return "," if commas and not points else "."
    return "."


def _line_numbers(content, has_header: bool):
    """The map from a 0-based data row to its 1-based line in the file (read only when an
    error names a line)."""

    def line_numbers(row: int) -> int:
        skip = 1 if has_header else 0
        text = content().decode("utf-8", errors="replace")
        for index, (number, _) in enumerate(_content_lines(text)):
            if index == row + skip:
                return number
        return -1

    return line_numbers


def _pandas_frame(head: bytes, content, label: str, path: Optional[Path], layout: _TextLayout):
    """The file parsed by pandas (all-numeric first, the fastest parse), its faults as a
    DataError naming the file (and the line or byte where pandas says)."""
    import pandas as pd

    try:
        # only the options this file needs: each one slows pandas' C parser down
        options = {"header": 0 if layout.has_header else None}
        if layout.merged is not None:  # "time [s] current [A]": the units are words of their own
            options.update(header=None, skiprows=layout.first_number, names=layout.merged)
        if layout.delimiter != ",":
            options["sep"] = layout.delimiter
        if b"#" in head:
            options["comment"] = "#"
        if layout.skip_initial_space:
            options["skipinitialspace"] = True
        if layout.decimal != ".":
            options["decimal"] = layout.decimal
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
    return frame


def _frame_table(frame, label: str, layout: _TextLayout, line_numbers) -> Table:
    """The table of pandas' frame: names and units from its header, every column a float64
    array; a cell that is not a number is refused, naming its line and column."""
    import pandas as pd

    has_header = layout.has_header
    if len(frame) == 0:
        if has_header:
            raise DataError(f"{label}: the file has a header (line {layout.first_number}) but "
                            "no data rows")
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
        numeric = pd.to_numeric(series if layout.decimal == "." else  # "0,5" beside a bad cell
                                series.where(series.isna(), series.astype(str).str.replace(
                                    ",", ".", regex=False)), errors="coerce")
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
#: pass (plain_numbers.py) from their bytes, without pandas: its import is a fifth of a fresh
#: ``identify``, more than parsing a million rows; larger log files are parsed from the file
#: in pieces (a 10-million-row log's bytes and its columns would not fit in the memory its
#: parse may use), larger logs from stdin by pandas
_PLAIN_PARSE_BYTES = 64 * 2**20
#: whitespace other than spaces and tabs: Python's split sees it, pandas' r"\s+" does not
_UNUSUAL_SPACE = re.compile(r"[^\S \t]")
#: line breaks of str.splitlines (which numbers the lines) that pandas does not break at
_OTHER_BREAKS = re.compile("[\x0b\x0c\x1c-\x1e\x85\u2028\u2029]|\r(?!\n)")


def _plain_table(raw: bytes, first_number: int, header: Optional[list], width: int,
                 delimiter: str, skip_initial_space: bool, label: str,
                 line_numbers, path: Optional[Path] = None) -> Optional[Table]:
    r"""The table of a log whose data rows hold plain decimal numbers only, all rows alike,
    parsed by :func:`msmatool.formats.logs.plain_numbers.parse_plain_numbers`; None for anything
    else, which pandas then parses (and whose faults it names).

    Gives what pandas gives for such a file: the same names and units, and the same doubles
    (checked on 2.4 million values printed with %.17g, %.15g, %.6g, %.10f, %.3e and repr, and
    by a property test).

    Parameters
    ----------
    raw : bytes
        The whole file; given a ``path``, its first bytes (holding the header).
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
    path : Path, optional
        The file, read in pieces by
        :func:`~msmatool.formats.logs.plain_numbers.parse_plain_file` (None: ``raw`` is).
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
    from msmatool.formats.logs.plain_numbers import parse_plain_file, parse_plain_numbers

    if path is not None:
        columns = parse_plain_file(path, start, delimiter, skip_initial_space, width)
    else:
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
