"""CSV tables out (results of predict, compensate, simulate and the demo; written gzipped or
as Parquet by :mod:`~msmatool.formats.table_outputs`).

The header names each column with its unit where it has one (``input [V]``,
:func:`header_row`), as msmatool's log reader parses them, so that an output read back as a
log is in the model's units.

Every value is written as ``%.{digits}g`` writes it (C's and Python's ``%g``: the value rounded
correctly to ``digits`` significant digits, trailing zeros dropped), by a compiled formatter
that writes the bytes of a block of rows in one pass and gives the same text to the byte.

How the formatter decides the digits: a finite value ``a`` with decimal exponent ``e`` is
scaled to ``q = a 10^(digits-1-e)`` (so that ``10^(digits-1) <= q < 10^digits``) in
double-double arithmetic (an exact product with a 106-bit power of ten): ``q`` is then known to
within 1e-14 however many digits (at most 17) are asked for, which decides the rounding of the
last digit, except within :data:`_TIE_MARGIN` of a half (an exact tie, which ``%g`` rounds to
even, or a value too close to one to tell); those few values, and the ones beyond
:data:`_SCALED_RANGE` (where the power of ten would leave the double range), are given their
digits by Python's own correctly rounded ``%e``. Most values need less: for at most
:data:`_FAST_DIGITS` digits, one product ``a * 10^p`` is within :data:`_PRODUCT_ERROR` of
``q``, which decides the rounding whenever the fraction is farther than that from a half (for
12 digits, all but about one value in a thousand); the others take the double-double product.

Long tables are formatted in blocks of :data:`CHUNK_ROWS` rows, so that writing one never holds
its whole text in memory (a 10-million-row prediction is about 600 MB of text), on a thread per
core (the kernels release the GIL) while the caller writes the blocks already done.
"""

from __future__ import annotations

import math
import os
import threading
from collections import deque
from fractions import Fraction
from typing import Callable, Iterator, Mapping, Optional

import numpy as np

from msmatool.errors import DataError
from msmatool.hysteresis._jit import kernel

#: rows formatted at a time (a block of 5 columns takes about 15 MB of work arrays)
CHUNK_ROWS = 65_536
#: blocks formatted ahead of the one being written, per thread (bounds the pipeline's memory)
_AHEAD = 2
#: formatting threads at most (beyond a few, the writes are what take the time)
_THREADS = 4
#: significant digits the formatter writes: 1 to 17 (17 round-trips every double)
MAX_DIGITS = 17

# value kinds of the decimal pass
_FINITE, _ZERO, _NAN, _INFINITE, _UNDECIDED = 0, 1, 2, 3, 4
#: values whose scaled fraction lies this close to a half are rounded by Python (the
#: double-double product is good to 1e-14 of a unit; exact ties must round half to even)
_TIE_MARGIN = 2.0 ** -30
#: the compiled digits are made for magnitudes in [1e-280, 1e280] (the powers of ten, their
#: Dekker splits and the partial products stay normal doubles); other values go to Python
_SCALED_RANGE = 280
#: bytes a value may take beyond its digits: sign, ``0.000`` (or ``.`` and an exponent
#: ``e-308``), and the comma or newline after it
_VALUE_EXTRA_BYTES = 8


#: 2^27 + 1: Dekker's split of a double into two halves of 26 bits, whose products are exact
_DEKKER_SPLIT = 134217729.0
_LOG10_OF_2 = 0.30102999566398120


def _powers_of_ten(lowest: int, highest: int):
    """10^p for p in [lowest, highest] as double-double: (hi, lo, hi's Dekker halves), hi the
    correctly rounded double, lo the correctly rounded remainder (|hi + lo - 10^p| <= 2^-106
    10^p), and hi = hi_a + hi_b with 26-bit halves."""
    high = np.empty(highest - lowest + 1)
    low = np.empty(highest - lowest + 1)
    for index, power in enumerate(range(lowest, highest + 1)):
        exact = Fraction(10) ** power
        high[index] = float(exact)
        low[index] = float(exact - Fraction(high[index]))
    scaled = _DEKKER_SPLIT * high
    high_a = scaled - (scaled - high)
    return high, low, high_a, high - high_a


# the exponent search may step a little beyond the range's ends
_LOWEST_POWER = -_SCALED_RANGE - 3
_HIGHEST_POWER = _SCALED_RANGE + MAX_DIGITS + 3
_POWERS = _powers_of_ten(_LOWEST_POWER, _HIGHEST_POWER)
_INTEGER_POWERS = np.array([10 ** k for k in range(MAX_DIGITS + 2)], dtype=np.int64)
#: "00", "01", ..., "99" as ASCII bytes: the writer makes two digits per division
_DIGIT_PAIRS = np.frombuffer("".join(f"{pair:02d}" for pair in range(100)).encode("ascii"),
                             dtype=np.uint8).copy()


#: the fast path's bound on the error of one product a * 10^p (both roundings), relative to it
_PRODUCT_ERROR = 2.0 ** -51
#: above this many digits, the one product's error may reach a unit: double-double only
_FAST_DIGITS = 15


@kernel(nogil=True, inline="always")
def _decide(a, bits, digits, powers_high, powers_low, powers_high_a, powers_high_b,
            lowest_power, integer_powers, tie_margin, scaled_range):
    """The ``digits``-digit decimal of a finite ``a`` > 0 (``bits`` its IEEE 754 bits):
    (mantissa, decimal exponent, decided), the mantissa an integer of exactly ``digits``
    digits, worth mantissa 10^(exponent - digits + 1); not decided (Python's ``%e`` must give
    the digits) near a tie or beyond ``scaled_range``."""
    smallest = integer_powers[digits - 1]
    past = integer_powers[digits]
    # floor(log10 a) or one less, from the binary exponent b: 2^b <= a < 2^(b+1)
    exponent = int(math.floor((((bits >> 52) & 2047) - 1023) * _LOG10_OF_2))
    if exponent < -scaled_range or exponent > scaled_range:
        return np.int64(0), 0, False
    if a >= powers_high[exponent + 1 - lowest_power]:
        exponent += 1
    if digits <= _FAST_DIGITS:
        # one product: within _PRODUCT_ERROR of it, so a fraction that far from a half, and a
        # product a unit inside the mantissa's range, round as the exact value does
        product = a * powers_high[digits - 1 - exponent - lowest_power]
        whole = math.floor(product)
        fraction = product - whole
        if smallest + 1 <= product < past - 1 and \
                abs(fraction - 0.5) > product * _PRODUCT_ERROR:
            return np.int64(whole) + np.int64(fraction > 0.5), exponent, True
    integer = np.int64(0)
    fraction = 0.0
    for _ in range(3):  # the estimate may miss by one next to a power of ten
        index = digits - 1 - exponent - lowest_power
        high = powers_high[index]
        # a * high exactly, as product + error (Dekker's two-product: no FMA needed)
        product = a * high
        scaled = _DEKKER_SPLIT * a
        a_high = scaled - (scaled - a)
        a_low = a - a_high
        high_a = powers_high_a[index]
        high_b = powers_high_b[index]
        error = (((a_high * high_a - product) + a_high * high_b) + a_low * high_a) \
            + a_low * high_b
        whole = math.floor(product)
        rest = (product - whole) + (error + a * powers_low[index])
        carry = math.floor(rest)
        fraction = rest - carry
        integer = np.int64(whole) + np.int64(carry)
        if integer < smallest:
            exponent -= 1
        elif integer >= past:
            exponent += 1
        else:
            if abs(fraction - 0.5) < tie_margin:
                return integer, exponent, False
            if fraction > 0.5:
                integer += 1
                if integer == past:
                    integer = smallest
                    exponent += 1
            return integer, exponent, True
    return integer, exponent, False


@kernel(nogil=True)
def _decimal_kernel(values, bits, digits, powers_high, powers_low, powers_high_a, powers_high_b,
                    lowest_power, integer_powers, tie_margin, scaled_range, mantissas,
                    exponents, kinds):
    """Each value's ``digits``-digit decimal (``bits``: the values' IEEE 754 bits, as int64):
    ``mantissas[k]`` (an integer of exactly ``digits`` digits) times
    10^(``exponents[k]`` - digits + 1), and its kind (0 finite,
    1 zero, 2 NaN, 3 infinite); the values this cannot decide are kind 4 (undecided).
    Returns how many there are."""
    undecided = 0
    for k in range(values.shape[0]):
        x = values[k]
        mantissas[k] = 0
        exponents[k] = 0
        if x != x:
            kinds[k] = 2
            continue
        a = abs(x)
        if a == np.inf:
            kinds[k] = 3
            continue
        if a == 0.0:
            kinds[k] = 1
            continue
        integer, exponent, decided = _decide(
            a, bits[k], digits, powers_high, powers_low, powers_high_a, powers_high_b,
            lowest_power, integer_powers, tie_margin, scaled_range)
        if not decided:
            kinds[k] = 4
            undecided += 1
            continue
        kinds[k] = 0
        mantissas[k] = integer
        exponents[k] = exponent
    return undecided


@kernel(nogil=True, inline="always")
def _write_value(negative, kind, mantissa, exponent, digits, pairs, text, out, position):
    """One value as ``%.{digits}g`` writes it (its ``kind``, mantissa and exponent as
    :func:`_decimal_kernel` gives them), into ``out`` from ``position``: the position after
    it. ``text`` is a work array of :data:`MAX_DIGITS` bytes."""
    if kind == 2:
        out[position] = 110  # nan
        out[position + 1] = 97
        out[position + 2] = 110
        return position + 3
    if negative:  # the sign bit (of -0 too)
        out[position] = 45  # -
        position += 1
    if kind == 3:
        out[position] = 105  # inf
        out[position + 1] = 110
        out[position + 2] = 102
        return position + 3
    if kind == 1:
        out[position] = 48  # 0
        return position + 1
    # the mantissa's digits, two per division (unsigned: half the time of a signed one), then
    # without the trailing zeros that %g drops
    rest = np.uint64(mantissa)
    place = digits
    while place >= 2:
        quotient = rest // np.uint64(100)
        pair = np.intp(2 * (rest - quotient * np.uint64(100)))
        text[place - 2] = pairs[pair]
        text[place - 1] = pairs[pair + 1]
        rest = quotient
        place -= 2
    if place == 1:
        text[0] = 48 + np.uint8(rest)
    count = digits
    while count > 1 and text[count - 1] == 48:
        count -= 1
    # fixed notation: every digit written, at a place computed without a branch (the digits
    # after ``count`` are zeros, which the length then leaves out)
    if 0 <= exponent < digits:
        whole = exponent + 1
        for place in range(digits):
            out[position + place + (place >= whole)] = text[place]
        out[position + whole] = 46  # .
        return position + (count + 1 if count > whole else whole)
    if -4 <= exponent < 0:
        for place in range(6):
            out[position + place] = 48
        out[position + 1] = 46  # 0.000
        shift = position + 1 - exponent
        for place in range(digits):
            out[shift + place] = text[place]
        return shift + count
    # exponent notation, at least two exponent digits
    out[position] = text[0]
    position += 1
    if count > 1:
        out[position] = 46
        position += 1
        for place in range(1, count):
            out[position] = text[place]
            position += 1
    out[position] = 101  # e
    out[position + 1] = 45 if exponent < 0 else 43
    position += 2
    magnitude = abs(exponent)
    if magnitude >= 100:
        out[position] = 48 + magnitude // 100
        position += 1
    out[position] = 48 + (magnitude // 10) % 10
    out[position + 1] = 48 + magnitude % 10
    return position + 2


@kernel(nogil=True)
def _write_kernel(bits, mantissas, exponents, kinds, columns, digits, pairs, out):
    """The CSV lines of the values (their IEEE 754 ``bits`` as int64, row-major, ``columns`` a
    row) as ``%.{digits}g`` bytes into ``out``; returns the number of bytes written."""
    text = np.empty(MAX_DIGITS, dtype=np.uint8)
    position = 0
    column = 0
    for k in range(bits.shape[0]):
        position = _write_value(bits[k] < 0, kinds[k], mantissas[k], exponents[k], digits,
                                pairs, text, out, position)
        column += 1
        if column == columns:
            out[position] = 10  # \n
            column = 0
        else:
            out[position] = 44  # ,
        position += 1
    return position


def _check_digits(digits) -> int:
    if isinstance(digits, bool) or not isinstance(digits, (int, np.integer)) or not (
            1 <= digits <= MAX_DIGITS):
        raise ValueError(f"digits must be an integer in [1, {MAX_DIGITS}], got {digits!r}")
    return int(digits)


def format_block(matrix: np.ndarray, digits: int) -> bytes:
    """``matrix`` (rows, columns) as CSV lines, every value as ``%.{digits}g`` writes it.

    Parameters
    ----------
    matrix : (rows, columns) float array
    digits : int
        Significant digits, 1 to :data:`MAX_DIGITS`.

    Returns
    -------
    bytes
        ASCII, a ``\\n`` after every row.
    """
    digits = _check_digits(digits)
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.ndim != 2:
        raise ValueError(f"a block of rows must be 2-D, got shape {matrix.shape}")
    rows, columns = matrix.shape
    if rows == 0 or columns == 0:
        return b"\n" * rows
    values = np.ascontiguousarray(matrix).ravel()
    bits = values.view(np.int64)
    mantissas, exponents, kinds, out = _work_arrays(values.size, digits)
    undecided = _decimal_kernel(values, bits, digits, *_POWERS, _LOWEST_POWER, _INTEGER_POWERS,
                                _TIE_MARGIN, _SCALED_RANGE, mantissas, exponents, kinds)
    if undecided:
        for k in np.flatnonzero(kinds == _UNDECIDED):
            # Python's %e: the same correctly rounded digits as %g (ties to even)
            significand, exponent = (f"%.{digits - 1}e" % abs(values[k])).split("e")
            mantissas[k] = int(significand.replace(".", ""))
            exponents[k] = int(exponent)
            kinds[k] = _FINITE
    size = _write_kernel(bits, mantissas, exponents, kinds, columns, digits, _DIGIT_PAIRS, out)
    return out[:size].tobytes()


#: each thread's work arrays, kept from block to block (fresh ones cost a page fault every
#: 4 KiB, a sixth of the formatting's time)
_WORK = threading.local()


def _work_arrays(values: int, digits: int):
    """(mantissas, exponents, kinds, out) for ``values`` values of ``digits`` digits: views of
    this thread's work arrays, grown when too small."""
    size = values * (digits + _VALUE_EXTRA_BYTES)
    work = getattr(_WORK, "arrays", None)
    if work is None or work[0].size < values or work[3].size < size:
        work = (np.empty(values, dtype=np.int64), np.empty(values, dtype=np.int64),
                np.empty(values, dtype=np.uint8), np.empty(size, dtype=np.uint8))
        _WORK.arrays = work
    return work[0][:values], work[1][:values], work[2][:values], work[3][:size]


def format_rows(matrix: np.ndarray, digits: int) -> str:
    """``matrix`` (rows, columns) as CSV lines, every value with ``digits`` significant digits
    (``%.{digits}g``, as ``numpy.savetxt`` writes them): :func:`format_block` as text."""
    return format_block(matrix, digits).decode("ascii")


def header_row(names, units: Optional[Mapping[str, Optional[str]]] = None) -> str:
    """A CSV header of these column names, each with its unit in brackets when ``units``
    gives one (``input [V]``), as msmatool's log reader reads them back.

    Raises
    ------
    DataError
        A unit that cannot stand in a header (:func:`~msmatool.formats.logs.is_header_unit`).
    """
    from msmatool.formats.logs import HEADER_UNIT_REFUSES, is_header_unit

    fields = []
    for name in names:
        unit = (units or {}).get(name)
        if unit is None:
            fields.append(name)
            continue
        if not is_header_unit(unit):
            raise DataError(f"the unit {unit!r} of column '{name}' cannot be written in a CSV "
                            f"header (a {HEADER_UNIT_REFUSES})")
        fields.append(f"{name} [{unit}]")
    return ",".join(fields) + "\n"


def csv_byte_chunks(columns: dict, digits: int = 12,
                    progress: Optional[Callable[[str, int, int], None]] = None,
                    units: Optional[Mapping[str, Optional[str]]] = None) -> Iterator[bytes]:
    """The CSV bytes of ``name -> (n,) array`` (every array the same length) as chunks: the
    header row (:func:`header_row`, with ``units``: name -> unit, where known), then
    :data:`CHUNK_ROWS` rows at a time.

    Floats are written with ``digits`` significant digits (``%.{digits}g``): 12 is more than
    a lab log holds; 17 round-trips every double exactly (run files, which replay must
    reproduce to 1e-9). ``progress("write", rows done, rows)`` follows the rows. Blocks are
    formatted ahead of the one the caller is writing, on a thread per core (at most
    :data:`_THREADS`).

    Raises
    ------
    ValueError
        Arrays of different lengths or not 1-D, or ``digits`` outside [1, 17].
    """
    digits = _check_digits(digits)
    names = list(columns)
    arrays = [np.asarray(columns[name], dtype=np.float64) for name in names]
    rows = arrays[0].size if arrays else 0
    if any(array.ndim != 1 or array.size != rows for array in arrays):
        raise ValueError("the columns of a table must be 1-D arrays of one length, got shapes "
                         + ", ".join(f"{name} {array.shape}" for name, array in zip(names, arrays)))
    yield header_row(names, units).encode("utf-8")
    if not arrays:
        return
    starts = range(0, rows, CHUNK_ROWS)

    def block(start: int) -> bytes:
        stop = min(start + CHUNK_ROWS, rows)
        matrix = getattr(_WORK, "matrix", None)
        if matrix is None or matrix.shape != (CHUNK_ROWS, len(arrays)):
            matrix = _WORK.matrix = np.empty((CHUNK_ROWS, len(arrays)))
        for column, array in enumerate(arrays):
            matrix[:stop - start, column] = array[start:stop]
        return format_block(matrix[:stop - start], digits)

    workers = min(os.cpu_count() or 1, _THREADS, len(starts))
    if workers < 2:
        texts = (block(start) for start in starts)
    else:
        texts = _formatted_ahead(block, starts, workers)
    try:
        for start, text in zip(starts, texts):
            if progress is not None:
                progress("write", start, rows)
            yield text
    finally:  # stopped early: the threads stop now, not when the generator is collected
        texts.close()
    if progress is not None:
        progress("write", rows, rows)


def _formatted_ahead(block: Callable[[int], bytes], starts, workers: int) -> Iterator[bytes]:
    """``block(start)`` for every start, in order, computed by ``workers`` threads a few
    blocks ahead of the consumer (the kernels release the GIL, so the consumer's writes and
    the formatting overlap)."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="csv") as pool:
        pending = deque()
        try:
            for start in starts:
                pending.append(pool.submit(block, start))
                if len(pending) >= workers * _AHEAD:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:  # the consumer stopped early (an error, Ctrl-C): drop what is queued
            for future in pending:
                future.cancel()


def csv_chunks(columns: dict, digits: int = 12,
               progress: Optional[Callable[[str, int, int], None]] = None,
               units: Optional[Mapping[str, Optional[str]]] = None) -> Iterator[str]:
    """:func:`csv_byte_chunks` as text (for stdout)."""
    for chunk in csv_byte_chunks(columns, digits, progress, units):
        yield chunk.decode("utf-8")


def csv_text(columns: dict, digits: int = 12,
             units: Optional[Mapping[str, Optional[str]]] = None) -> str:
    """The whole CSV text of :func:`csv_chunks` (for tables that fit in memory)."""
    return "".join(csv_chunks(columns, digits, units=units))
