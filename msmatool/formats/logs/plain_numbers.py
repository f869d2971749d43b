"""A compiled parser for the body of a text log whose cells are all plain decimal numbers.

Most lab logs are exactly that: rows of numbers such as ``0.0125,-3.2e-05,41.2``. pandas
parses them well, but importing it costs a fresh process 0.2-0.45 s, more than parsing a
million rows takes. :func:`parse_plain_numbers` reads such a body in one compiled pass and
gives the doubles pandas gives; anything it does not know (an empty cell, NaN, text, a
comment, a ragged row) makes it decline, and pandas parses the file as before, with its own
handling and error messages.

Exactness: a cell of at most 15 significant digits is an integer m < 10^15 < 2^53 times 10^e;
for |e| <= 22 both m and 10^|e| are exact doubles, so one multiplication or division gives
the correctly rounded value (Clinger's fast path). The few other cells (tiny values near a
zero crossing, 17-digit prints) are parsed by Python's ``float``, which rounds correctly too;
when they are more than a sixteenth of the cells and more than 250,000, pandas is faster and
gets the file. Both are what pandas' converter gives (tests/test_logs_plain.py compares them
byte for byte).
"""

from __future__ import annotations

import mmap
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from msmatool.hysteresis._jit import kernel

#: why the kernel declined (0: it did not)
PARSED, NOT_PLAIN, RAGGED, NOT_EXACT = 0, 1, 2, 3
#: 10^0 .. 10^22: every one an exact double
_POWERS_OF_TEN = np.array([10.0**k for k in range(23)])
_MAX_DIGITS = 15
_SPACE, _TAB, _CR, _LF = 32, 9, 13, 10


@kernel(nogil=True, inline="always")
def _digits(data, i, mantissa, digits, exact):
    """The digits from ``data[i]`` on, the significant ones into ``mantissa`` (``digits`` of
    them, at most 15: beyond, the cell is not ``exact``): (the index after them, mantissa,
    digits, exact, how many digits there were)."""
    count = 0
    while i < data.size and 48 <= data[i] <= 57:
        d = int(data[i]) - 48  # int: a uint8 minus 48 would stay a uint8 without numba
        if digits > 0 or d != 0:
            if digits < _MAX_DIGITS:
                mantissa = mantissa * 10 + d
                digits += 1
            else:
                exact = False
        count += 1
        i += 1
    return i, mantissa, digits, exact, count


@kernel(nogil=True, inline="always")
def _after_blanks(data, i):
    """The index of the first byte from ``i`` on that is neither a space nor a tab."""
    while i < data.size and (data[i] == _SPACE or data[i] == _TAB):
        i += 1
    return i


# long function: one compiled pass; with its number scan in inlined helpers it parsed 5-10 % slower
@kernel(nogil=True, error_model="numpy")
def _parse_kernel(data, start, delimiter, skip_initial_space, width, powers, out, first_row,
                  row_end, pending):
    """Cells of ``data[start:]`` into ``out`` (width x rows: a row of ``out`` is a column of
    the table) from its column ``first_row`` on, before ``row_end``: (the row after the last
    one, status, cells left to ``pending``).

    ``delimiter`` is a byte, or 0 for runs of spaces and tabs; blank lines are skipped (in
    whitespace mode, lines of spaces too); ``\r`` may only end a line. A plain number this
    fast path cannot give exactly (more than 15 significant digits, or a decimal exponent
    beyond 22) is listed in ``pending`` (column, row, first byte, end) for Python's own
    correctly rounded parse; more of them than ``pending`` holds makes the kernel decline."""
    n = data.size
    i = start
    rows = first_row
    column = 0
    waiting = 0
    while i < n:
        c = data[i]
        # the start of a cell (or of a line)
        if column == 0:
            if delimiter == 0:
                i = _after_blanks(data, i)
                if i >= n:
                    break
                c = data[i]
            if c == _LF:
                i += 1
                continue  # a blank line
            if c == _CR:
                if i + 1 < n and data[i + 1] == _LF:
                    i += 2
                    continue
                return rows, NOT_PLAIN, waiting
        elif skip_initial_space:
            while i < n and data[i] == _SPACE:
                i += 1
            if i >= n:
                return rows, NOT_PLAIN, waiting
            c = data[i]
        if rows >= row_end:
            return rows, RAGGED, waiting
        # the number: [+-] digits [. digits] [(e|E) [+-] digits]
        first = i
        negative = False
        if c == 43 or c == 45:  # + -
            negative = c == 45
            i += 1
        i, mantissa, digits, exact, seen = _digits(data, i, 0, 0, True)
        exponent = 0
        if i < n and data[i] == 46:  # .
            i, mantissa, digits, exact, fraction = _digits(data, i + 1, mantissa, digits, exact)
            exponent -= fraction
            seen += fraction
        if seen == 0:
            return rows, NOT_PLAIN, waiting
        if i < n and (data[i] == 101 or data[i] == 69):  # e E
            i += 1
            sign = 1
            if i < n and (data[i] == 43 or data[i] == 45):
                sign = -1 if data[i] == 45 else 1
                i += 1
            written = 0
            value = 0
            while i < n and 48 <= data[i] <= 57:
                if value < 100000:
                    value = value * 10 + (int(data[i]) - 48)
                written += 1
                i += 1
            if written == 0:
                return rows, NOT_PLAIN, waiting
            exponent += sign * value
        number = 0.0
        if mantissa != 0 and exact and 0 <= exponent <= 22:
            number = float(mantissa) * powers[exponent]
        elif mantissa != 0 and exact and -22 <= exponent < 0:
            number = float(mantissa) / powers[-exponent]
        elif mantissa != 0:
            if waiting >= pending.shape[0]:
                return rows, NOT_EXACT, waiting
            pending[waiting, 0] = column
            pending[waiting, 1] = rows
            pending[waiting, 2] = first
            pending[waiting, 3] = i
            waiting += 1
        out[column, rows] = -number if negative else number
        column += 1
        # what ends the cell
        end = i
        if delimiter == 0:
            i = _after_blanks(data, i)
        if i >= n:
            break
        c = data[i]
        if delimiter == 0 and i == end and c != _LF and c != _CR:
            return rows, NOT_PLAIN, waiting  # "3-4", "1..2": no space ends the number
        if c == _CR:
            if i + 1 < n and data[i + 1] == _LF:
                i += 1
                c = _LF
            else:
                return rows, NOT_PLAIN, waiting
        if c == _LF:
            if column != width:
                return rows, RAGGED, waiting
            rows += 1
            column = 0
            i += 1
        elif delimiter != 0 and c == delimiter:
            if column == width:
                return rows, RAGGED, waiting
            i += 1
            if i >= n or data[i] == _LF or data[i] == _CR:
                return rows, NOT_PLAIN, waiting  # an empty last cell
        elif delimiter == 0:
            if column == width:
                return rows, RAGGED, waiting
        else:
            return rows, NOT_PLAIN, waiting
    if column != 0:
        if column != width:
            return rows, RAGGED, waiting
        rows += 1
    return rows, PARSED, waiting


#: cells per cell of the log that may be left to Python's parse before pandas is faster
_PENDING_SHARE = 1 / 16
#: cells that may be left to Python's parse however small the share: about 0.1 s of it, less
#: than importing pandas (a run CSV, whose 17-digit cells are all Python's, is read this way)
_PENDING_CELLS = 250_000


def parse_plain_numbers(data: bytes, start: int, delimiter: str, skip_initial_space: bool,
                        width: int):
    """The columns of the body ``data[start:]`` of a plain-number log, or None.

    Parameters
    ----------
    data : bytes
        The whole file (UTF-8 or ASCII).
    start : int
        Offset of the first data row (after the header, if any).
    delimiter : str
        ``","``, ``";"``, ``"\\t"``, or ``r"\\s+"`` (runs of spaces and tabs).
    skip_initial_space : bool
        Spaces after a delimiter are not part of the next cell.
    width : int
        Cells per row.

    Returns
    -------
    tuple of ``width`` contiguous (n_rows,) float64 arrays, or None when a cell is not a
    plain number this parser gives exactly, or the rows are ragged (or there are none).
    """
    buffer = np.frombuffer(data, dtype=np.uint8)
    code = 0 if delimiter == r"\s+" else ord(delimiter)
    capacity = data.count(b"\n", start) + 1
    out = np.empty((width, capacity))
    cells = capacity * width
    pending = np.empty((16 + min(cells, max(int(_PENDING_SHARE * cells), _PENDING_CELLS)), 4),
                       dtype=np.int64)
    rows, status, waiting = _parse_kernel(buffer, start, code, skip_initial_space, width,
                                          _POWERS_OF_TEN, out, 0, capacity, pending)
    if status != PARSED or rows == 0:
        return None
    for column, row, first, end in pending[:waiting].tolist():
        out[column, row] = float(data[first:end])  # correctly rounded, as pandas gives it
    return tuple(out[:, :rows])  # each a contiguous row of ``out``



#: bytes of a large file parsed at a time by :func:`parse_plain_file` (on a thread per core)
FILE_PIECE_BYTES = 16 * 2**20
#: threads of :func:`parse_plain_file` at most
_FILE_THREADS = 4


def _pending_limit(cells: int) -> int:
    """Cells that may be left to Python's parse in a body of ``cells`` cells."""
    return min(cells, max(int(_PENDING_SHARE * cells), _PENDING_CELLS))


def _piece_bounds(mapped, start: int) -> list:
    """(first byte, end) of each piece of ``mapped[start:]``: about :data:`FILE_PIECE_BYTES`
    of whole lines each (the last one maybe without its line break)."""
    bounds = []
    while start < len(mapped):
        end = mapped.find(b"\n", min(start + FILE_PIECE_BYTES, len(mapped)) - 1) + 1
        end = end or len(mapped)
        bounds.append((start, end))
        start = end
    return bounds


def parse_plain_file(path, start: int, delimiter: str, skip_initial_space: bool, width: int):
    """The columns of the body of a large plain-number log, from byte ``start`` of the file
    at ``path`` on, or None: :func:`parse_plain_numbers`' doubles and verdicts, parsed from
    the file mapped in memory (pages of the file, let go piece by piece: not the file's bytes
    read in beside the columns), in pieces of :data:`FILE_PIECE_BYTES` of whole lines on a
    thread per core, each into its rows of the columns.

    Returns
    -------
    tuple of ``width`` contiguous (n_rows,) float64 arrays, or None (as
    :func:`parse_plain_numbers`).
    """
    code = 0 if delimiter == r"\s+" else ord(delimiter)
    with open(path, "rb") as stream, mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) \
            as mapped:
        data = np.frombuffer(mapped, dtype=np.uint8)
        try:
            return _parse_mapped(mapped, data, start, code, skip_initial_space, width)
        finally:
            del data  # the mapping closes only when no array holds it


def _parse_mapped(mapped, data, start: int, code: int, skip_initial_space: bool, width: int):
    """:func:`parse_plain_file` of the mapped file (``data``: its bytes as an array)."""
    bounds = _piece_bounds(mapped, start)
    if not bounds:
        return None
    threads = max(1, min(os.cpu_count() or 1, _FILE_THREADS, len(bounds)))
    with ThreadPoolExecutor(threads, thread_name_prefix="msmatool-parse") as pool:
        # the rows of each piece at most: its line breaks (and the last line's)
        counts = list(pool.map(lambda bound: int(np.count_nonzero(
            data[bound[0]:bound[1]] == _LF)), bounds))
        counts[-1] += 1
        firsts = np.concatenate([[0], np.cumsum(counts)]).tolist()
        limit = _pending_limit(firsts[-1] * width)
        out = np.empty((width, firsts[-1]))

        def parse(index):
            first, end = bounds[index]
            pending = np.empty((16 + min(limit, counts[index] * width), 4), dtype=np.int64)
            row, status, waiting = _parse_kernel(
                data[first:end], 0, code, skip_initial_space, width, _POWERS_OF_TEN, out,
                firsts[index], firsts[index + 1], pending)
            return row, status, pending[:waiting]

        rows = waiting = 0
        for index, (row, status, pending) in enumerate(pool.map(parse, range(len(bounds)))):
            first, end = bounds[index]
            waiting += len(pending)
            if status != PARSED or waiting > limit:
                return None  # the pool's other pieces are parsed still, and dropped
            for column, at, cell, cell_end in pending.tolist():
                out[column, at] = float(mapped[first + cell:first + cell_end])
            if firsts[index] != rows:  # blank lines before: move the rows up to the others
                out[:, rows:rows + row - firsts[index]] = out[:, firsts[index]:row]
            rows += row - firsts[index]
            if hasattr(mapped, "madvise"):  # not on Windows
                page = first - first % mmap.PAGESIZE
                mapped.madvise(mmap.MADV_DONTNEED, page, end - page)  # its pages counted no more
    if rows == 0:
        return None
    return tuple(out[:, :rows])
