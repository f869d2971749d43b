"""Tests of msmatool.formats.tables: the compiled CSV formatter writes every value exactly as
``%.{digits}g`` does (Python's correctly rounded formatting), the CSV reads back to what was
printed, and the threaded pipeline of long tables gives the same bytes as one block."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from msmatool.formats import tables
from msmatool.formats.tables import (
    MAX_DIGITS, csv_byte_chunks, csv_chunks, csv_text, format_block, format_rows,
)


def percent_g(matrix: np.ndarray, digits: int) -> bytes:
    """The reference: Python's own ``%.{digits}g`` of every value, as CSV lines."""
    return b"".join((",".join(f"%.{digits}g" % value for value in row) + "\n").encode("ascii")
                    for row in np.asarray(matrix, dtype=np.float64).tolist())


def _ties_and_boundaries(rng: np.random.Generator, size: int) -> np.ndarray:
    """Values that test the rounding of the last digit: exact decimal ties (dyadic values
    whose 13th significant digit is a final 5), values a unit away from the next power of ten,
    powers of ten and their neighbours in binary."""
    twelve = rng.integers(10**11, 10**12, size).astype(np.float64)
    ties = np.concatenate([
        twelve + 0.5,                       # 123456789012.5: a tie at 12 digits
        (twelve + 0.5) / 1024.0,            # still exact in binary, a tie at every scale
        np.array([0.25, 0.75, 1.5, 2.5, 0.125, 0.375, 1e15 + 0.5, 2.0**53 + 2.0]),
    ])
    powers = 10.0 ** np.arange(-310, 309)
    near = np.concatenate([powers, np.nextafter(powers, 0.0), np.nextafter(powers, np.inf)])
    nines = np.array([9.9999999999995, 99999999999.95, 999999999999.5, 9.99999999999949e-5,
                      9.9999999999995e-5, 0.000999999999999951, 9.9999999999995e279,
                      9.9999999999995e280, 1e280, 1e281, 1e-280, 1e-281])
    return np.concatenate([ties, near, nines, -ties, -nines])


def _specials() -> np.ndarray:
    return np.array([0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 5e-324, -5e-324, 1e-310,
                     2.2250738585072014e-308, 1.7976931348623157e308, -1.7976931348623157e308,
                     1e-4, 1e-5, 0.1, 1 / 3, 2 / 3, 100.0, 1e22, 1e23, 123456789012345678.0])


@pytest.mark.parametrize("digits", range(1, MAX_DIGITS + 1))
def test_every_value_is_written_as_percent_g_writes_it(digits):
    rng = np.random.default_rng(digits)
    random_bits = rng.integers(0, 2**64, 30_000, dtype=np.uint64).view(np.float64)
    decades = rng.standard_normal(30_000) * 10.0 ** rng.integers(-25, 25, 30_000)
    for values in (random_bits, decades, _ties_and_boundaries(rng, 3_000), _specials()):
        matrix = values[: values.size // 3 * 3].reshape(-1, 3)
        assert format_block(matrix, digits) == percent_g(matrix, digits)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
                min_size=1, max_size=12),
       st.integers(1, MAX_DIGITS))
def test_any_double_matches_percent_g(values, digits):
    row = np.array([values])
    assert format_block(row, digits) == percent_g(row, digits)


def test_ties_round_half_to_even_as_printf_does():
    matrix = np.array([[0.25, 0.75, 123456789012.5, 123456789013.5, -2.5]])
    assert format_block(matrix[:, :2], 1) == b"0.2,0.8\n"
    assert format_block(matrix[:, 2:], 12) == b"123456789012,123456789014,-2.5\n"


def test_the_notation_follows_percent_g():
    matrix = np.array([[0.0001, 0.00001, 1e11, 1e12, 123456789012345.0, -0.0, np.nan,
                        -np.inf, 1e100, 1.5e-100]])
    assert format_block(matrix, 12) == (
        b"0.0001,1e-05,100000000000,1e+12,1.23456789012e+14,-0,nan,-inf,1e+100,1.5e-100\n")


def _columns(rows: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {"time": np.arange(rows) * 1e-3,
            "current": np.cumsum(rng.normal(scale=0.01, size=rows)),
            "displacement": 300.0 + 50.0 * rng.standard_normal(rows),
            "error": 1e-7 * rng.standard_normal(rows)}


@pytest.mark.parametrize("digits", [12, 17])
def test_the_csv_reads_back_to_what_was_printed(tmp_path, digits):
    """Through msmatool's own log reader: 17 digits give back every double exactly; 12 digits
    give back the value rounded to 12 significant digits (within half a unit of the 12th
    digit of the original)."""
    from msmatool.formats.logs import read_table

    columns = _columns(5_000)
    path = tmp_path / "table.csv"
    path.write_text(csv_text(columns, digits=digits))
    back = read_table(str(path))
    assert back.names == tuple(columns)
    for read, values in zip(back.columns, columns.values()):
        printed = np.array([float(f"%.{digits}g" % value) for value in values])
        np.testing.assert_array_equal(read, printed)
        if digits == 17:
            np.testing.assert_array_equal(read, values)
        else:
            np.testing.assert_allclose(read, values, rtol=5e-12, atol=0.0)


def test_a_long_table_is_formatted_ahead_by_threads_to_the_same_bytes(monkeypatch):
    """Many blocks (a small CHUNK_ROWS) go through the threaded pipeline: the bytes are one
    block's, the progress follows the rows, and the text chunks are the byte chunks."""
    monkeypatch.setattr(tables, "CHUNK_ROWS", 1_000)
    columns = _columns(23_456, seed=1)
    seen = []
    chunks = list(csv_byte_chunks(columns, progress=lambda *report: seen.append(report)))
    assert len(chunks) == 1 + 24
    matrix = np.column_stack(list(columns.values()))
    assert b"".join(chunks) == b"time,current,displacement,error\n" + percent_g(matrix, 12)
    assert seen == [("write", start, 23_456) for start in range(0, 23_456, 1_000)] + [
        ("write", 23_456, 23_456)]
    assert [chunk.encode("ascii") for chunk in csv_chunks(columns)] == chunks
    assert format_rows(matrix, 12) == percent_g(matrix, 12).decode("ascii")


def test_stopping_early_leaves_no_thread_running(monkeypatch):
    import threading

    monkeypatch.setattr(tables, "CHUNK_ROWS", 500)
    before = threading.active_count()
    chunks = csv_byte_chunks(_columns(20_000))
    next(chunks), next(chunks), next(chunks)
    chunks.close()  # a consumer that failed part-way (a full disk, Ctrl-C)
    assert threading.active_count() == before


def test_an_empty_table_is_its_header():
    assert csv_text({"time": np.zeros(0), "input": np.zeros(0)}) == "time,input\n"
    assert csv_text({}) == "\n"


def test_bad_tables_and_digits_are_refused():
    with pytest.raises(ValueError, match="one length"):
        csv_text({"time": np.zeros(3), "input": np.zeros(4)})
    with pytest.raises(ValueError, match="1-D"):
        csv_text({"time": np.zeros((3, 2))})
    for digits in (0, 18, 2.5, True):
        with pytest.raises(ValueError, match="digits"):
            format_block(np.zeros((1, 1)), digits)
