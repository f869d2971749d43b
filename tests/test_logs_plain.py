"""Logs of plain numbers are parsed without pandas (``formats/logs/text_logs._plain_table``): the
table must be exactly what pandas gives, and anything else must be left to pandas."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import msmatool.formats.logs as logs
from msmatool.formats.logs import plain_numbers, text_logs
from msmatool.errors import DataError

FORMATS = ("%.17g", "%.15g", "%.6g", "%.10f", "%.3e", "%d", "repr")
DELIMITERS = (",", ", ", "\t", ";", " ", "   ")


def _cell(value: float, fmt: str) -> str:
    if fmt == "repr":
        return repr(value)
    if fmt == "%d":
        return "%d" % round(value)
    return fmt % value


def _read_both(data: bytes, monkeypatch):
    """(the table or error read as msmatool reads it, the same by pandas alone, whether the
    plain-number path gave the first)."""
    taken = []
    plain = text_logs._plain_table

    def spy(*args, **kwargs):
        table = plain(*args, **kwargs)
        taken.append(table is not None)
        return table

    def read():
        try:
            table = logs.read_table("log.csv", data=data)
        except DataError as exc:
            return str(exc)
        return (table.names, table.units, table.has_header,
                [column.tobytes() for column in table.columns],
                [column.flags["C_CONTIGUOUS"] for column in table.columns])

    with monkeypatch.context() as patch:
        patch.setattr(text_logs, "_plain_table", spy)
        ours = read()
    with monkeypatch.context() as patch:
        patch.setattr(text_logs, "_PLAIN_PARSE_BYTES", -1)
        theirs = read()
    return ours, theirs, bool(taken and taken[0])


@st.composite
def plain_logs(draw):
    """A log as labs write them: numbers in one of several formats, one of several
    delimiters, with or without a header (units in brackets), blank lines, CRLF."""
    width = draw(st.integers(1, 4))
    rows = draw(st.integers(1, 30))
    fmt = draw(st.sampled_from(FORMATS))
    delimiter = draw(st.sampled_from(DELIMITERS))
    values = draw(st.lists(st.floats(-1e6, 1e6, allow_nan=False) | st.floats(-1e-3, 1e-3),
                           min_size=rows * width, max_size=rows * width))
    lines = [delimiter.join(_cell(values[r * width + c], fmt) for c in range(width))
             for r in range(rows)]
    header = draw(st.sampled_from(["none", "names", "units"]))
    if header != "none":
        names = [f"signal{c}" + (f" [{'s A um V'.split()[c]}]" if header == "units" else "")
                 for c in range(width)]
        lines.insert(0, delimiter.join(names))
    if draw(st.booleans()):
        lines.insert(draw(st.integers(1, len(lines))), "")
    text = draw(st.sampled_from(["\n", "\r\n"])).join(lines)
    if draw(st.booleans()):
        text = "\n" * draw(st.integers(1, 2)) + text + "\n"
    if draw(st.booleans()):  # a preamble of comment lines, as msmatool's run CSVs have
        text = "# msmatool run\n#\n# model_sha256,abc\n" + text
    # the compiled parser takes numbers of up to 15 significant digits and decimal exponents
    # up to 22 (exact by construction); the others are pandas' to parse
    exact = fmt in ("%.15g", "%.6g", "%.3e", "%d") and all(
        value == 0 or 1e-6 <= abs(value) <= 1e6 for value in values)
    return text.encode(), exact


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(log=plain_logs())
def test_plain_logs_read_as_pandas_reads_them(log, monkeypatch):
    data, exact = log
    ours, theirs, taken = _read_both(data, monkeypatch)
    assert ours == theirs
    if exact and not isinstance(ours, str):
        assert taken  # a plain log of exact numbers takes the compiled path


#: logs the compiled parser leaves to pandas (or must parse as pandas does)
OTHER_LOGS = [
    "a,b\n1,2\n3,\n",  # an empty cell: NaN to pandas
    "a,b\n1,nan\n3,4\n",
    "a,b\n1,NA\n3,4\n",
    "a,b\n1,inf\n3,4\n",
    "a,b\n1,2 # note\n3,4\n",
    "# comment\na,b\n1,2\n",
    " # comment\na,b\n1,2\n",
    "# comment\na,b # c\n1,2\n",
    "# comment\na,b\n1,2\n# between\n3,4\n",
    "# comment\n\n#\r\na,b\n1,2\n",
    "# comment\n1 2\n3 4 # end\n",
    "#a,b\n1,2\n",
    "a,b\n1,2,3\n4,5,6\n",  # one field more than the header: pandas' index column
    "a,b\n1,2\n3\n",
    '"a","b"\n1,2\n',
    ",b\n1,2\n",
    "a;b\n1,5;2\n",  # a decimal comma
    "a,b\n1_0,2\n",
    "a,b\n1e,2\n",
    "a,b\n 1,2\n",
    "a,b\r1,2\r3,4\r",  # old Mac line ends
    "a\tb\n1 2\t3\n",
    "1 2\n3 4\n   \n5 6\n",
    "a,b\n",
    "a,b\n1.0000000000000001,2\n",  # 17 significant digits
    "a,b\n1e-30,2\n",
    "a,b\n-0,2\n",
    "a,b\n1,2,\n",
    "a,b\n1,2\n3,4",  # no final line end
    "a,b\n\n\n1,2\n\n3,4\n\n",
    "1\t2\n3\t4\n",
    "1 2\t 3\n4 5 6\n",
    "time [s] current [A]\n0 1\n1 2\n",
    "a;b\n1;2\n3;4\n",
    "a, b\n1, 2\n3,4\n",
    "a,b\n+1.,.5\n1E3,-2e+2\n",
    "a,b\n1,2\r\n3,4\r\n",
    # found by review: cells run together, a byte-order mark, headers pandas splits otherwise
    "1 2\n3-4\n",
    "1 2\n3.5.5\n",
    "1 2\n1..2\n",
    "1 2\n3+4\n",
    "a b\n1e5-3\n",
    "\ufefftime,current\n1,2\n",
    "\ufeff1,2\n3,4\n",
    "\ta\n1\n",
    "a\t\n1\n",
    "a\tb\t\n1\t2\n",
    "a\xa0b\n1 2\n",
    "a \u2009 b\n1 2\n",
]


@pytest.mark.parametrize("text", OTHER_LOGS)
def test_other_logs_are_left_to_pandas_with_the_same_result(text, monkeypatch):
    ours, theirs, _ = _read_both(text.encode(), monkeypatch)
    assert ours == theirs


def _read_large_file(data: bytes, folder, piece_bytes: int, monkeypatch):
    """(the table or error read from a file as a log over 64 MiB is, in pieces of
    ``piece_bytes``, the same by pandas, whether the pieces gave the first)."""
    path = folder / "log.csv"
    path.write_bytes(data)
    taken = []
    in_pieces = plain_numbers.parse_plain_file

    def spy(*args):
        columns = in_pieces(*args)
        taken.append(columns is not None)
        return columns

    def read(**source):
        try:
            table = logs.read_table(**source)
        except DataError as exc:
            return str(exc).replace(str(path), "log.csv")
        return (table.names, table.units, table.has_header,
                [column.tobytes() for column in table.columns],
                [column.flags["C_CONTIGUOUS"] for column in table.columns])

    with monkeypatch.context() as patch:
        patch.setattr(text_logs, "_PLAIN_PARSE_BYTES", 0)  # every file is "large"
        patch.setattr(plain_numbers, "FILE_PIECE_BYTES", piece_bytes)
        patch.setattr(plain_numbers, "parse_plain_file", spy)
        ours = read(source=str(path))
    with monkeypatch.context() as patch:
        patch.setattr(text_logs, "_PLAIN_PARSE_BYTES", -1)  # bytes, not a file: pandas
        theirs = read(source="log.csv", data=data)
    return ours, theirs, taken == [True]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(log=plain_logs(), piece_bytes=st.integers(1, 120))
def test_a_large_plain_log_file_is_parsed_in_pieces_as_pandas_reads_it(
        log, piece_bytes, monkeypatch, tmp_path_factory):
    # over 64 MiB a log file used to go to pandas (3 s of a 10-million-row predict)
    data, exact = log
    ours, theirs, taken = _read_large_file(data, tmp_path_factory.mktemp("large"),
                                           piece_bytes, monkeypatch)
    assert ours == theirs
    if exact and not isinstance(ours, str):
        assert taken


@pytest.mark.parametrize("text", OTHER_LOGS)
def test_a_large_log_file_of_other_cells_reads_as_pandas_reads_it(text, monkeypatch, tmp_path):
    ours, theirs, _ = _read_large_file(text.encode(), tmp_path, 8, monkeypatch)
    assert ours == theirs


@pytest.mark.parametrize("text, error", [
    # a fault pieces after the first: pandas names it, as for a file under 64 MiB
    ("a,b\n1,2\n3,4\n5,6\n7,8\n9,10\n11,x\n13,14\n",
     "log.csv: line 7, column 'b': not a number: 'x'"),
    ("a,b\n1,2\n3,4\n5,6\n7,8\n9,10\n11,12,13\n",
     "log.csv: rows have different numbers of columns at line 7"),
])
def test_a_large_log_file_with_a_fault_is_left_to_pandas(text, error, monkeypatch, tmp_path):
    ours, theirs, taken = _read_large_file(text.encode(), tmp_path, 8, monkeypatch)
    assert ours == theirs == error
    assert not taken


def test_a_large_log_file_with_blank_lines_and_17_digit_cells_reads_as_pandas(monkeypatch,
                                                                               tmp_path):
    rng = np.random.default_rng(7)
    lines = [",".join("%.17g" % value for value in row) if k % 7 else ""
             for k, row in enumerate(rng.standard_normal((3000, 3)) * 100)]
    data = ("# a preamble\ntime,reference,position\n" + "\n".join(lines)).encode()
    for piece_bytes in (1, 1000, 2**20):  # every line a piece; pieces of lines; one piece
        ours, theirs, taken = _read_large_file(data, tmp_path, piece_bytes, monkeypatch)
        assert taken and ours == theirs
        assert len(ours[3][0]) == 8 * (3000 - 3000 // 7 - 1)


def test_a_small_log_is_read_and_identified_without_importing_pandas(tmp_path):
    log = tmp_path / "log.csv"
    t = np.arange(3000) / 500.0
    current = 2.0 * np.sin(2 * np.pi * 0.5 * t) * np.minimum(1.0, t)
    log.write_text("time [s],current [A],displacement [um]\n" + "".join(
        f"{a:.6g},{b:.6g},{40 * np.tanh(b) + 0.3 * np.sign(np.sin(6 * a)):.6g}\n"
        for a, b in zip(t, current)))
    code = ("import sys\nfrom msmatool.cli import app\n"
            f"sys.argv = ['msmatool', 'identify', {str(log)!r}, '-o', "
            f"{str(tmp_path / 'm.json')!r}, '-q']\n"
            "try:\n    app(prog_name='msmatool')\nexcept SystemExit as exc:\n"
            "    assert not exc.code, exc.code\n"
            "print(sorted(m for m in ('pandas', 'cvxpy', 'scipy.sparse', 'scipy.stats', "
            "'scipy.optimize', 'pydantic') "
            "if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
    assert (tmp_path / "m.json").exists()


def test_a_short_run_csv_of_17_digit_cells_is_read_without_pandas(monkeypatch):
    # every cell is Python's to parse (17 significant digits), which for a short log is less
    # than importing pandas; a long one goes to pandas
    rng = np.random.default_rng(5)

    def log(rows):
        values = rng.standard_normal((rows, 3)) * 100
        body = "\n".join(",".join("%.17g" % value for value in row) for row in values)
        return f"# model_sha256: {'0' * 64}\ntime,reference,position\n{body}\n".encode()

    ours, theirs, taken = _read_both(log(2000), monkeypatch)
    assert taken and ours == theirs
    ours, theirs, taken = _read_both(log(200_000), monkeypatch)
    assert not taken and ours == theirs


def test_the_parser_gives_the_same_numbers_with_numba_s_jit_disabled():
    # NUMBA_DISABLE_JIT=1 runs the kernel as Python, where a byte minus 48 stayed a uint8 and
    # the mantissas wrapped: every cell of more than two digits came out wrong
    text = ("0.0125,-3.2e-05,41.2\n123456.789012345,-0.000000001,7e22\n"
            "99999999999999.9,1e-22,-42\n")
    script = (
        "import json, sys\n"
        "from msmatool.formats.logs.plain_numbers import parse_plain_numbers\n"
        "data = sys.stdin.buffer.read()\n"
        "print(json.dumps([column.tolist() for column in parse_plain_numbers(data, 0, ',', "
        "False, 3)]))\n")
    seen = []
    for disabled in ("0", "1"):
        done = subprocess.run([sys.executable, "-c", script], input=text.encode(),
                              capture_output=True, env={**os.environ,
                                                        "NUMBA_DISABLE_JIT": disabled})
        assert done.returncode == 0, done.stderr.decode()
        seen.append(done.stdout)
    expected = np.array([[float(cell) for cell in line.split(",")]
                         for line in text.splitlines()]).T.tolist()
    assert [json.loads(output) for output in seen] == [expected, expected]


def test_a_dat_written_partly_with_tabs_partly_with_spaces_is_whitespace_separated(tmp_path):
    rows = [(0.01 * k, 2.0 * k - 1.5, -100.0 + 3.0 * k) for k in range(12)]
    mixed = tmp_path / "mixed.dat"  # tabs, with every fourth line rewritten with spaces
    mixed.write_text("".join(
        (" " if k % 4 == 3 else "\t").join(f"{value:.6f}" for value in row) + "\n"
        for k, row in enumerate(rows)))
    table = logs.read_table(str(mixed))
    assert table.n_rows == 12 and len(table.columns) == 3
    np.testing.assert_array_equal(np.column_stack(table.columns), np.array(rows).round(6))


@pytest.mark.parametrize("text, cells", [
    # an empty cell between tabs: a TSV, whose empty cell the NaN policy sees
    ("a\tb\n1\t2\n3\t\n4\t6\n", [[1.0, 3.0, 4.0], [2.0, None, 6.0]]),
    # names with spaces in a tab-separated header: a TSV
    ("time [s]\tcurrent [A]\n0\t1\n1\t2\n", [[0.0, 1.0], [1.0, 2.0]]),
])
def test_tab_separated_tables_stay_tab_separated(tmp_path, text, cells):
    path = tmp_path / "table.tsv"
    path.write_text(text)
    table = logs.read_table(str(path))
    assert len(table.columns) == 2
    first = table.columns[0]
    assert first.dtype.kind in "fO"
    assert table.n_rows == len(cells[0])
