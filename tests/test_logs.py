"""Tests of msmatool.formats.logs: reading lab logs (CSV, TSV, .dat, .mat, stdin) into tables and
uniformly sampled signals, and the exact message of every way a log can be unusable.

All files are made in pytest's tmp_path; the shipped demo log is read once to check the real
format end to end.
"""

from __future__ import annotations

import hashlib
import io
import os
import re

import numpy as np
import pytest
import scipy.io

from msmatool.workflows.demo import demo_data_path
from msmatool.errors import DataError, MsmaError, UsageError
from msmatool.formats.logs import Signals, Table, extract_signals, read_table
from msmatool.warning_texts import warned

ROLES = {"input": "current", "output": "displacement"}


def write(folder, name, content) -> str:
    """Write ``content`` (str or bytes) to folder/name and return the path as a string."""
    path = folder / name
    path.write_bytes(content.encode("utf-8") if isinstance(content, str) else content)
    return str(path)


def message(excinfo) -> str:
    return str(excinfo.value)


def remedy(excinfo):
    """The setting the error names as the fix (the CLI appends the hint of its option)."""
    return excinfo.value.remedy


def uniform_csv(n=10, step=0.1, bad=None, header="time,current,displacement"):
    """A CSV of n rows, time k*step, current k, displacement 10k; ``bad`` = {row: (col, text)}."""
    bad = bad or {}
    lines = [header]
    for k in range(n):
        cells = [f"{k * step:g}", f"{k:g}", f"{10 * k:g}"]
        if k in bad:
            column, text = bad[k]
            cells[column] = text
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


# ============================================================================ reading good files
class TestCsv:
    TEXT = (
        "time [s],current [A],displacement [um]\n"
        "0,0,1\n"
        "0.1,0.5,2\n"
        "0.2,1.0,3\n"
        "0.3,0.5,2.5\n"
    )

    def test_header_with_units_in_brackets(self, tmp_path):
        path = write(tmp_path, "log.csv", self.TEXT)
        table = read_table(path)
        assert isinstance(table, Table)
        assert table.source == path
        assert table.has_header
        assert table.names == ("time", "current", "displacement")
        assert table.units == ("s", "A", "um")
        assert table.n_rows == 4
        np.testing.assert_array_equal(table.columns[1], [0, 0.5, 1.0, 0.5])
        assert all(column.dtype == np.float64 for column in table.columns)
        assert table.sha256 == hashlib.sha256(self.TEXT.encode()).hexdigest()

    def test_extract_signals(self, tmp_path):
        signals = extract_signals(read_table(write(tmp_path, "log.csv", self.TEXT)), ROLES)
        assert isinstance(signals, Signals)
        np.testing.assert_allclose(signals.time, [0, 0.1, 0.2, 0.3])
        np.testing.assert_array_equal(signals.values["input"], [0, 0.5, 1.0, 0.5])
        np.testing.assert_array_equal(signals.values["output"], [1, 2, 3, 2.5])
        assert set(signals.values) == {"input", "output"}
        assert signals.names == {"input": "current", "output": "displacement"}
        assert signals.units == {"input": "A", "output": "um"}
        assert signals.sample_rate_hz == pytest.approx(10.0)
        assert signals.warnings == ()

    def test_column_names_are_case_insensitive_and_ignore_units(self, tmp_path):
        table = read_table(write(tmp_path, "log.csv", self.TEXT))
        signals = extract_signals(table, {"input": "CURRENT", "output": "Displacement"})
        assert signals.names == {"input": "current", "output": "displacement"}

    def test_columns_chosen_by_index_on_a_header_file(self, tmp_path):
        table = read_table(write(tmp_path, "log.csv", self.TEXT))
        signals = extract_signals(table, {"input": "2", "output": 1})
        np.testing.assert_array_equal(signals.values["input"], [1, 2, 3, 2.5])
        assert signals.names == {"input": "displacement", "output": "current"}

    def test_units_in_parentheses(self, tmp_path):
        text = self.TEXT.replace("[s]", "(s)").replace("[A]", "(A)").replace("[um]", "(um)")
        table = read_table(write(tmp_path, "log.csv", text))
        assert table.names == ("time", "current", "displacement")
        assert table.units == ("s", "A", "um")

    def test_given_units_fill_only_what_the_header_leaves_out(self, tmp_path):
        table = read_table(write(tmp_path, "log.csv", self.TEXT))
        signals = extract_signals(table, ROLES, units={"input": "A", "output": None})
        assert signals.units == {"input": "A", "output": "um"}
        with pytest.raises(UsageError) as error:  # a usage error (exit 2) since issue 28
            extract_signals(table, ROLES, units={"input": "mA", "output": None})
        assert str(error.value) == (f"{table.source}: column 'current' is in A by its header, "
                                    "but the input unit given is mA")
        bare = read_table(write(tmp_path, "bare.csv", "time,current,displacement\n0,0,1\n"
                                                      "0.1,0.5,2\n"))
        assert extract_signals(bare, ROLES, units={"input": "mA"}).units == {"input": "mA",
                                                                             "output": None}

    def test_header_without_units(self, tmp_path):
        text = "time,current,displacement\n0,0,1\n0.1,0.5,2\n"
        table = read_table(write(tmp_path, "log.csv", text))
        assert table.names == ("time", "current", "displacement")
        assert table.units == (None, None, None)

    def test_comments_blank_lines_and_crlf(self, tmp_path):
        text = "# recorded 2024\r\n\r\ntime [s],current [A],displacement [um]\r\n0,0,1\r\n\r\n0.1,0.5,2\r\n"
        signals = extract_signals(read_table(write(tmp_path, "log.csv", text)), ROLES)
        np.testing.assert_allclose(signals.time, [0, 0.1])
        np.testing.assert_array_equal(signals.values["output"], [1, 2])
        assert signals.units == {"input": "A", "output": "um"}

    def test_spaces_around_separators(self, tmp_path):
        text = "time [s] , current [A] , displacement [um]\n0, 0, 1\n0.1, 0.5, 2\n0.2, 1.0, 3\n"
        table = read_table(write(tmp_path, "log.csv", text))
        assert table.names == ("time", "current", "displacement")
        assert table.units == ("s", "A", "um")
        np.testing.assert_array_equal(table.columns[2], [1, 2, 3])

    def test_semicolon_separated(self, tmp_path):
        text = "time;current;displacement\n0;0;1\n0.1;0.5;2\n"
        signals = extract_signals(read_table(write(tmp_path, "log.csv", text)), ROLES)
        np.testing.assert_array_equal(signals.values["input"], [0, 0.5])


def test_tsv(tmp_path):
    text = "time [s]\tcurrent [A]\tdisplacement [um]\n0\t0\t1\n0.002\t0.5\t2\n0.004\t1\t3\n"
    table = read_table(write(tmp_path, "log.tsv", text))
    assert table.names == ("time", "current", "displacement")
    assert table.units == ("s", "A", "um")
    signals = extract_signals(table, ROLES)
    np.testing.assert_allclose(signals.time, [0, 0.002, 0.004])
    np.testing.assert_array_equal(signals.values["input"], [0, 0.5, 1])
    assert signals.sample_rate_hz == pytest.approx(500.0)


class TestHeaderlessDat:
    TEXT = "  0.0   1.5  -123.0  7\n  0.5   1.6  -122.5  7\n\n  1.0   1.7  -122.0  7\n  1.5   1.8  -121.5  7\n"

    def test_columns_numbered_from_zero(self, tmp_path):
        table = read_table(write(tmp_path, "run.dat", self.TEXT))
        assert not table.has_header
        assert table.names == ("0", "1", "2", "3")
        assert table.units == (None, None, None, None)
        assert table.n_rows == 4
        np.testing.assert_array_equal(table.columns[2], [-123.0, -122.5, -122.0, -121.5])

    def test_selected_by_index_with_rate(self, tmp_path):
        table = read_table(write(tmp_path, "run.dat", self.TEXT))
        signals = extract_signals(table, {"input": "1", "output": 2}, rate_hz=200.0)
        np.testing.assert_allclose(signals.time, np.arange(4) / 200.0)
        np.testing.assert_array_equal(signals.values["input"], [1.5, 1.6, 1.7, 1.8])
        np.testing.assert_array_equal(signals.values["output"], [-123.0, -122.5, -122.0, -121.5])
        assert signals.names == {"input": "1", "output": "2"}
        assert signals.units == {"input": None, "output": None}
        assert signals.sample_rate_hz == pytest.approx(200.0)

    def test_time_column_by_index(self, tmp_path):
        table = read_table(write(tmp_path, "run.dat", self.TEXT))
        signals = extract_signals(table, {"input": "1", "output": "2"}, time="0")
        np.testing.assert_allclose(signals.time, [0, 0.5, 1.0, 1.5])

    def test_units_supplied(self, tmp_path):
        table = read_table(write(tmp_path, "run.dat", self.TEXT))
        signals = extract_signals(table, {"input": "1", "output": "2"}, rate_hz=200,
                                  units={"input": "V", "output": "um"})
        assert signals.units == {"input": "V", "output": "um"}

    def test_tab_separated_txt(self, tmp_path):
        text = "0\t1.5\t-123\n0.005\t1.6\t-122\n0.01\t1.7\t-121\n"
        table = read_table(write(tmp_path, "run.txt", text))
        assert table.names == ("0", "1", "2")
        signals = extract_signals(table, {"input": "1", "output": "2"}, time="0")
        assert signals.sample_rate_hz == pytest.approx(200.0)


class TestMat:
    def save(self, tmp_path, name="log.mat", **variables):
        path = tmp_path / name
        scipy.io.savemat(str(path), variables)
        return str(path)

    def test_variables_chosen_by_name(self, tmp_path):
        path = self.save(
            tmp_path,
            t=np.arange(5) * 0.01,
            i_cmd=np.linspace(0, 1, 5),
            x_meas=np.linspace(2, 3, 5),
            note="not numeric",
        )
        table = read_table(path)
        assert set(table.names) == {"t", "i_cmd", "x_meas"}
        assert table.units == (None, None, None)
        signals = extract_signals(table, {"input": "i_cmd", "output": "x_meas"}, time="t")
        np.testing.assert_allclose(signals.time, np.arange(5) * 0.01)
        np.testing.assert_allclose(signals.values["input"], np.linspace(0, 1, 5))
        np.testing.assert_allclose(signals.values["output"], np.linspace(2, 3, 5))
        assert signals.names == {"input": "i_cmd", "output": "x_meas"}
        with open(path, "rb") as stream:
            assert signals.sha256 == hashlib.sha256(stream.read()).hexdigest()

    def test_time_variable_found_by_name_or_rate(self, tmp_path):
        path = self.save(tmp_path, time=np.arange(4) * 0.5, current=np.arange(4.0),
                         displacement=np.arange(4.0) ** 2)
        signals = extract_signals(read_table(path), ROLES)
        np.testing.assert_allclose(signals.time, [0, 0.5, 1.0, 1.5])
        path = self.save(tmp_path, "norate.mat", current=np.arange(4.0),
                         displacement=np.arange(4.0) ** 2)
        signals = extract_signals(read_table(path), ROLES, rate_hz=4.0)
        np.testing.assert_allclose(signals.time, [0, 0.25, 0.5, 0.75])

    def test_matrix_variable_gives_one_column_per_signal(self, tmp_path):
        data = np.column_stack([np.arange(6) * 0.1, np.arange(6.0), 10 * np.arange(6.0)])
        table = read_table(self.save(tmp_path, data=data))
        assert table.names == ("data[0]", "data[1]", "data[2]")
        signals = extract_signals(table, {"input": "data[1]", "output": "data[2]"}, time="data[0]")
        np.testing.assert_allclose(signals.values["output"], 10 * np.arange(6.0))

    def test_from_stdin(self, tmp_path):
        path = self.save(tmp_path, current=np.arange(4.0), displacement=np.arange(4.0) ** 2)
        with open(path, "rb") as stream:
            data = stream.read()
        table = read_table("-", stdin=io.BytesIO(data))
        assert table.source == "<stdin>"
        assert set(table.names) == {"current", "displacement"}

    def test_variables_of_different_lengths(self, tmp_path):
        path = self.save(tmp_path, a=np.arange(5.0), b=np.arange(4.0))
        with pytest.raises(DataError) as excinfo:
            read_table(path)
        assert message(excinfo) == f"{path}: the .mat variables have different lengths (a=5, b=4)"

    def test_no_numeric_variable(self, tmp_path):
        path = self.save(tmp_path, name="hello")
        with pytest.raises(DataError) as excinfo:
            read_table(path)
        assert message(excinfo) == f"{path}: the .mat file holds no numeric vector or matrix"

    def test_corrupt_mat(self, tmp_path):
        path = write(tmp_path, "broken.mat", "this is not a mat file\n1,2,3\n")
        with pytest.raises(DataError) as excinfo:
            read_table(path)
        assert message(excinfo).startswith(f"{path}: not a readable MATLAB .mat file (")

    def test_hdf5_v73_refused(self, tmp_path):
        path = write(tmp_path, "v73.mat", b"\x89HDF\r\n\x1a\n" + bytes(100))
        with pytest.raises(DataError) as excinfo:
            read_table(path)
        assert message(excinfo) == (
            f"{path}: MATLAB v7.3 (HDF5) files are not supported; save with -v7 in MATLAB"
        )


class TestStdin:
    TEXT = b"time [s],current [A],displacement [um]\n0,0,1\n0.1,0.5,2\n0.2,1,3\n"

    def test_binary_stream(self):
        table = read_table("-", stdin=io.BytesIO(self.TEXT))
        assert table.source == "<stdin>"
        assert table.names == ("time", "current", "displacement")
        assert table.units == ("s", "A", "um")
        assert table.sha256 == hashlib.sha256(self.TEXT).hexdigest()
        signals = extract_signals(table, ROLES)
        assert signals.source == "<stdin>"
        np.testing.assert_array_equal(signals.values["output"], [1, 2, 3])

    def test_errors_name_stdin(self):
        stream = io.BytesIO(b"time,current,displacement\n0,0,1\n0.1,oops,2\n")
        with pytest.raises(DataError) as excinfo:
            read_table("-", stdin=stream)
        assert message(excinfo) == "<stdin>: line 3, column 'current': not a number: 'oops'"

    def test_empty_stdin(self):
        with pytest.raises(DataError) as excinfo:
            read_table("-", stdin=io.BytesIO(b""))
        assert message(excinfo) == "<stdin>: the file is empty"

    def test_no_stdin(self):
        with pytest.raises(DataError) as excinfo:
            read_table("-")
        assert message(excinfo) == "no standard input to read '-' from"


def test_file_and_stdin_give_the_same_table():
    path = demo_data_path("msma_openloop.csv")
    from_file = read_table(str(path))
    from_stdin = read_table("-", stdin=io.BytesIO(path.read_bytes()))
    assert from_file.names == from_stdin.names and from_file.units == from_stdin.units
    assert from_file.sha256 == from_stdin.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    for a, b in zip(from_file.columns, from_stdin.columns):
        np.testing.assert_array_equal(a, b)


def test_shipped_demo_log():
    path = str(demo_data_path("msma_openloop.csv"))
    table = read_table(path)
    assert table.names == ("time", "current", "displacement")
    assert table.units == ("s", "A", "um")
    signals = extract_signals(table, ROLES)
    assert signals.time.size == 15000
    assert signals.sample_rate_hz == pytest.approx(500.0)
    assert signals.units == {"input": "A", "output": "um"}


# ============================================================================ bad files
def test_error_is_a_data_error_with_exit_code_1(tmp_path):
    with pytest.raises(DataError) as excinfo:
        read_table(str(tmp_path / "nope.csv"))
    assert isinstance(excinfo.value, MsmaError)
    assert excinfo.value.exit_code == 1


def test_missing_file(tmp_path):
    path = str(tmp_path / "nope.csv")
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: no such file"


def test_directory(tmp_path):
    with pytest.raises(DataError) as excinfo:
        read_table(str(tmp_path))
    assert message(excinfo) == f"{tmp_path}: is a directory, not a log file"


@pytest.mark.parametrize("content", [b"", b"\n\n   \n", b"# only a comment\n\n# another\n"],
                         ids=["zero-bytes", "blank-lines", "comments-only"])
def test_empty_file(tmp_path, content):
    path = write(tmp_path, "empty.csv", content)
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: the file is empty"


def test_header_only(tmp_path):
    path = write(tmp_path, "header.csv", "time [s],current [A],displacement [um]\n")
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: the file has a header (line 1) but no data rows"


def test_header_only_after_comments_names_its_line(tmp_path):
    path = write(tmp_path, "header.csv", "# lab 3\n\ntime,current,displacement\n\n")
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: the file has a header (line 3) but no data rows"


def test_non_numeric_cell_names_file_line_and_column(tmp_path):
    # line 1 comment, 2 header, 3 data, 4 blank, 5 the bad row
    text = "# comment\ntime [s],current [A],displacement [um]\n0,0,1\n\n0.1,abc,2\n0.2,1.0,3\n"
    path = write(tmp_path, "log.csv", text)
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: line 5, column 'current': not a number: 'abc'"


def test_non_numeric_cell_in_last_column(tmp_path):
    text = "# c\n\ntime,current,displacement\n0,0,1\n\n0.1,0.5,2\n0.2,1.0,12..5\n"
    path = write(tmp_path, "log.csv", text)
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: line 7, column 'displacement': not a number: '12..5'"


def test_non_numeric_cell_in_headerless_file(tmp_path):
    path = write(tmp_path, "run.dat", "0 1 2\n0.1 x 3\n0.2 1.7 4\n")
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: line 2, column '1': not a number: 'x'"


def test_ragged_rows(tmp_path):
    text = "# c\n\ntime,current,displacement\n0,0,1\n\n0.1,0.5,2,7\n0.2,1.0,3\n"
    path = write(tmp_path, "log.csv", text)
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: rows have different numbers of columns at line 6"


def test_binary_garbage(tmp_path):
    path = write(tmp_path, "log.csv", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x01")
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: not a text table (binary data at byte 8)"


def test_not_utf8(tmp_path):
    path = write(tmp_path, "log.csv", b"time,current,displacement\n0,0,1\n0.1,\xff,2222\n0.2,1,1\n")
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: not a text table (not UTF-8 at byte 36)"


def _big_log_with_bad_byte():
    header = b"time,current,displacement\n"
    body = "".join(f"{k * 0.002:.3f},{k % 7},{k % 11}\n" for k in range(20000)).encode()
    return header + body[:150000] + b"\xff" + body[150001:]


@pytest.mark.parametrize("content", [
    _big_log_with_bad_byte(),
    b"time,current,displacement\n0,0,1\n0.1,\xff,2\n",
], ids=["past-the-sniffing-head", "near-the-end-of-a-small-file"])
def test_not_utf8_offset_is_the_offset_in_the_file(tmp_path, content):
    path = write(tmp_path, "log.csv", content)
    offset = content.index(b"\xff")
    with pytest.raises(DataError) as excinfo:
        read_table(path)
    assert message(excinfo) == f"{path}: not a text table (not UTF-8 at byte {offset})"


class TestNan:
    def table(self, tmp_path, text):
        return read_table(write(tmp_path, "log.csv", text))

    @pytest.mark.parametrize("cell", ["nan", "NaN", ""], ids=["nan", "NaN", "empty"])
    def test_error_by_default(self, tmp_path, cell):
        table = self.table(tmp_path, uniform_csv(bad={3: (1, cell)}))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES)
        assert message(excinfo) == f"{table.source}: line 5, column 'current': empty or NaN value"
        assert remedy(excinfo) == "nan_policy"

    def test_error_line_counts_comments_and_blank_lines(self, tmp_path):
        text = "# c\n\ntime,current,displacement\n0,0,1\n\n0.1,nan,2\n0.2,1.0,3\n"
        table = self.table(tmp_path, text)
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES)
        assert message(excinfo) == f"{table.source}: line 6, column 'current': empty or NaN value"
        assert remedy(excinfo) == "nan_policy"

    def test_nan_in_an_unused_column_is_ignored(self, tmp_path):
        text = "time,current,displacement,temperature\n0,0,1,nan\n0.1,1,2,20\n0.2,2,3,nan\n"
        signals = extract_signals(self.table(tmp_path, text), ROLES)
        assert signals.time.size == 3
        assert signals.warnings == ()

    def test_drop_trailing_row(self, tmp_path):
        table = self.table(tmp_path, uniform_csv(bad={9: (2, "nan")}))
        signals = extract_signals(table, ROLES, nan="drop")
        np.testing.assert_allclose(signals.time, np.arange(9) * 0.1)
        np.testing.assert_array_equal(signals.values["input"], np.arange(9))
        np.testing.assert_array_equal(signals.values["output"], 10 * np.arange(9))
        assert signals.warnings == (warned("nan_dropped",
                                           "dropped 1 rows with NaN or infinite values"),)

    def test_drop_leading_rows(self, tmp_path):
        table = self.table(tmp_path, uniform_csv(bad={0: (1, ""), 1: (2, "nan")}))
        signals = extract_signals(table, ROLES, nan="drop")
        np.testing.assert_allclose(signals.time, np.arange(2, 10) * 0.1)
        np.testing.assert_array_equal(signals.values["input"], np.arange(2, 10))
        assert signals.warnings == (warned("nan_dropped",
                                           "dropped 2 rows with NaN or infinite values"),)

    def test_drop_in_the_middle_then_resample(self, tmp_path):
        table = self.table(tmp_path, uniform_csv(bad={4: (1, "nan")}))
        signals = extract_signals(table, ROLES, nan="drop", resample=True)
        np.testing.assert_allclose(signals.time, np.arange(10) * 0.1)
        # the dropped row is re-created by linear interpolation of its neighbours
        np.testing.assert_allclose(signals.values["input"], np.arange(10))
        np.testing.assert_allclose(signals.values["output"], 10 * np.arange(10))
        assert signals.warnings[0] == warned("nan_dropped",
                                             "dropped 1 rows with NaN or infinite values")
        assert signals.warnings[1] == warned("resampled",
                                             "resampled 9 samples onto 10 at a uniform 0.1 s")

    def test_drop_in_the_middle_without_resample_names_the_right_line(self, tmp_path):
        # rows 0..9 on lines 2..11; row 4 (line 6) has a NaN and is dropped, so the time jumps
        # from 0.3 s (line 5) to 0.5 s (line 7)
        table = self.table(tmp_path, uniform_csv(bad={4: (1, "nan")}))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES, nan="drop")
        assert message(excinfo) == (
            f"{table.source}: line 7, column 'time': non-uniform sampling after dropping rows "
            "(step 0.2 s, median 0.1 s)"
        )
        assert remedy(excinfo) == "resample"

    def test_drop_with_rate_keeps_uniform_sampling(self, tmp_path):
        text = "".join(f"{'nan' if k == 4 else k} {k}\n" for k in range(10))
        table = read_table(write(tmp_path, "run.dat", text))
        try:
            signals = extract_signals(table, {"input": "0", "output": "1"}, rate_hz=10.0,
                                      nan="drop")
        except DataError as exc:
            assert "non-uniform sampling" in str(exc)
        else:
            steps = np.diff(signals.time)
            np.testing.assert_allclose(steps, steps[0], rtol=1e-9)

    def test_drop_with_rate_names_the_rate_made_time(self, tmp_path):
        # rows 0..9 on lines 1..10; row 4 (line 5) is dropped, so the rate-made time jumps
        # from 0.3 s (line 4) to 0.5 s (line 6)
        text = "".join(f"{'nan' if k == 4 else k} {k}\n" for k in range(10))
        table = read_table(write(tmp_path, "run.dat", text))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, {"input": "0", "output": "1"}, rate_hz=10.0, nan="drop")
        assert message(excinfo) == (
            f"{table.source}: line 6, time from the sampling rate 10 Hz: non-uniform sampling "
            "after dropping rows (step 0.2 s, median 0.1 s)"
        )
        assert remedy(excinfo) == "resample"

    def test_interpolate(self, tmp_path):
        table = self.table(tmp_path, uniform_csv(bad={4: (1, "nan"), 6: (2, "")}))
        signals = extract_signals(table, ROLES, nan="interpolate")
        np.testing.assert_allclose(signals.time, np.arange(10) * 0.1)
        np.testing.assert_allclose(signals.values["input"], np.arange(10))
        np.testing.assert_allclose(signals.values["output"], 10 * np.arange(10))
        assert signals.warnings == (warned("nan_interpolated",
                                           "interpolated 2 rows with NaN or infinite values"),)

    def test_interpolate_does_not_modify_the_table(self, tmp_path):
        table = self.table(tmp_path, uniform_csv(bad={4: (1, "nan")}))
        extract_signals(table, ROLES, nan="interpolate")
        assert np.isnan(table.columns[1][4])

    def test_interpolate_needs_two_finite_rows(self, tmp_path):
        text = "time,current,displacement\n0,nan,1\n0.1,nan,2\n0.2,1,3\n"
        table = self.table(tmp_path, text)
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES, nan="interpolate")
        assert message(excinfo) == f"{table.source}: fewer than two finite rows to interpolate from"

    @pytest.mark.parametrize("policy", ["drop", "interpolate"])
    def test_nan_time_is_always_an_error(self, tmp_path, policy):
        table = self.table(tmp_path, uniform_csv(bad={2: (0, "nan")}))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES, nan=policy)
        assert message(excinfo) == f"{table.source}: line 4, column 'time': empty or NaN value"
        assert remedy(excinfo) is None

    def test_the_first_bad_cell_in_the_file_is_named_whatever_its_column(self, tmp_path):
        # a NaN displacement on line 4 comes before an infinite current on line 8
        table = self.table(tmp_path, uniform_csv(bad={2: (2, "nan"), 6: (1, "inf")}))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES)
        assert message(excinfo) == (f"{table.source}: line 4, column 'displacement': empty or "
                                    "NaN value")

    def test_unknown_policy(self, tmp_path):
        table = self.table(tmp_path, uniform_csv())
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES, nan="zero")
        assert message(excinfo) == "unknown NaN policy 'zero' (choose from error, drop, interpolate)"


class TestInf:
    @pytest.mark.parametrize("cell", ["inf", "-inf", "Infinity"])
    def test_error(self, tmp_path, cell):
        table = read_table(write(tmp_path, "log.csv", uniform_csv(bad={1: (2, cell)})))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES)
        assert message(excinfo) == f"{table.source}: line 3, column 'displacement': infinite value"
        assert remedy(excinfo) == "nan_policy"

    def test_interpolated_on_request(self, tmp_path):
        table = read_table(write(tmp_path, "log.csv", uniform_csv(bad={1: (2, "inf")})))
        signals = extract_signals(table, ROLES, nan="interpolate")
        np.testing.assert_allclose(signals.values["output"], 10 * np.arange(10))

    def test_infinite_time(self, tmp_path):
        table = read_table(write(tmp_path, "log.csv", uniform_csv(bad={3: (0, "inf")})))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES, nan="drop")
        assert message(excinfo) == f"{table.source}: line 5, column 'time': infinite value"
        assert remedy(excinfo) is None


class TestTime:
    @pytest.mark.parametrize("value, shown", [("0.2", "0.2"), ("0.15", "0.15")])
    def test_non_increasing(self, tmp_path, value, shown):
        # row 3 (line 5) repeats or goes back from 0.2 s
        table = read_table(write(tmp_path, "log.csv", uniform_csv(bad={3: (0, value)})))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES)
        assert message(excinfo) == (
            f"{table.source}: line 5, column 'time': time does not increase "
            f"(0.2 s, then {shown} s)"
        )

    def test_non_increasing_names_the_time_column_as_written(self, tmp_path):
        text = "Time [s],current,displacement\n0,0,0\n0.1,1,1\n0.1,2,2\n"
        table = read_table(write(tmp_path, "log.csv", text))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES)
        assert message(excinfo) == (
            f"{table.source}: line 4, column 'Time': time does not increase (0.1 s, then 0.1 s)"
        )

    def test_non_uniform(self, tmp_path):
        # the step from line 5 (0.2 s) to line 6 (0.35 s) is 0.15 s against a median of 0.1 s
        text = "time,current,displacement\n0,0,0\n0.1,1,1\n0.2,2,4\n0.35,3.5,12.25\n0.4,4,16\n0.5,5,25\n0.6,6,36\n"
        table = read_table(write(tmp_path, "log.csv", text))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES)
        assert message(excinfo) == (
            f"{table.source}: line 5, column 'time': non-uniform sampling (step 0.15 s, "
            "median 0.1 s)"
        )
        assert remedy(excinfo) == "resample"

    def test_non_uniform_resampled(self, tmp_path):
        times = np.array([0, 0.1, 0.2, 0.35, 0.4, 0.5, 0.6])
        current = times ** 2
        displacement = np.sin(times)
        rows = "".join(f"{t:g},{i:.17g},{x:.17g}\n" for t, i, x in zip(times, current, displacement))
        table = read_table(write(tmp_path, "log.csv", "time,current,displacement\n" + rows))
        signals = extract_signals(table, ROLES, resample=True)
        grid = np.arange(7) * 0.1
        np.testing.assert_allclose(signals.time, grid, atol=1e-12)
        np.testing.assert_allclose(signals.values["input"], np.interp(grid, times, current))
        np.testing.assert_allclose(signals.values["output"], np.interp(grid, times, displacement))
        steps = np.diff(signals.time)
        np.testing.assert_allclose(steps, 0.1, rtol=1e-9)
        assert signals.warnings == (warned("resampled",
                                           "resampled 7 samples onto 7 at a uniform 0.1 s"),)

    def test_rounding_jitter_is_accepted_as_uniform(self, tmp_path):
        # printed times rounded to 1e-7 of a 0.002 s step are well inside the tolerance
        times = np.round(np.arange(50) * 0.002 + 1e-8 * np.sin(np.arange(50)), 9)
        rows = "".join(f"{t:.10f},{k},{k}\n" for k, t in enumerate(times))
        table = read_table(write(tmp_path, "log.csv", "time,current,displacement\n" + rows))
        signals = extract_signals(table, ROLES)
        assert signals.warnings == ()
        assert signals.sample_rate_hz == pytest.approx(500.0, rel=1e-6)

    def test_time_unit_other_than_seconds_is_not_misread(self, tmp_path):
        text = "time [ms],current [A],displacement [um]\n0,0,1\n2,0.5,2\n4,1.0,3\n"
        table = read_table(write(tmp_path, "log.csv", text))
        try:
            signals = extract_signals(table, ROLES)
        except DataError as exc:
            assert "ms" in str(exc)
        else:
            assert signals.sample_rate_hz == pytest.approx(500.0)

    def test_single_row(self, tmp_path):
        table = read_table(write(tmp_path, "log.csv", "time,current,displacement\n0,0,1\n"))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES)
        assert message(excinfo) == f"{table.source}: at least two samples are needed, got 1"


class TestColumns:
    TEXT = "time [s],current [A],displacement [um]\n0,0,1\n0.1,0.5,2\n0.2,1.0,3\n"
    DAT = "0 1.5 2\n0.5 1.6 3\n1.0 1.7 4\n"

    def test_unknown_column_name(self, tmp_path):
        table = read_table(write(tmp_path, "log.csv", self.TEXT))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, {"input": "voltage", "output": "displacement"})
        assert message(excinfo) == (
            f"{table.source}: no column 'voltage' for the input "
            "(columns: time, current, displacement)"
        )

    def test_unknown_time_column(self, tmp_path):
        table = read_table(write(tmp_path, "log.csv", self.TEXT))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES, time="t")
        assert message(excinfo) == (
            f"{table.source}: no column 't' for the time (columns: time, current, displacement)"
        )

    def test_column_index_out_of_range(self, tmp_path):
        table = read_table(write(tmp_path, "run.dat", self.DAT))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, {"input": "0", "output": "5"}, rate_hz=10)
        assert message(excinfo) == (
            f"{table.source}: no column 5 for the output (the file has 3 columns, numbered from 0)"
        )

    def test_headerless_file_without_an_index(self, tmp_path):
        # what the CLI asks for when --input-column is not given
        table = read_table(write(tmp_path, "run.dat", self.DAT))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, {"input": "current", "output": "2"}, rate_hz=10)
        assert message(excinfo) == (
            f"{table.source}: no column 'current' for the input (columns: 0, 1, 2); "
            "the file has no header, so give a 0-based index"
        )

    def test_no_time_column_and_no_rate_headerless(self, tmp_path):
        table = read_table(write(tmp_path, "run.dat", self.DAT))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, {"input": "1", "output": "2"})
        assert message(excinfo) == f"{table.source}: no 'time' column"
        assert remedy(excinfo) == "time_source"

    def test_no_time_column_and_no_rate_with_header(self, tmp_path):
        text = "current,displacement\n0,1\n1,2\n"
        table = read_table(write(tmp_path, "log.csv", text))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES)
        assert message(excinfo) == f"{table.source}: no 'time' column"
        assert remedy(excinfo) == "time_source"

    def test_a_rate_for_a_log_with_a_time_column_is_refused(self, tmp_path):
        # refuse, don't guess (issue 15): which of the two times is the user's?
        table = read_table(write(tmp_path, "log.csv", self.TEXT))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES, rate_hz=20.0)
        assert message(excinfo) == (f"{table.source}: the log has a 'time' column and a "
                                    "sampling rate was given too: the rate is for logs without one")

    def test_duplicated_and_shared_columns_are_refused(self, tmp_path):
        with pytest.raises(DataError, match="the header names two columns 'current'"):
            read_table(write(tmp_path, "dup.csv", "time,current,Current [A]\n0,0,1\n0.1,1,2\n"))
        table = read_table(write(tmp_path, "same.csv", self.TEXT))
        with pytest.raises(DataError, match="cannot be both the input and the output"):
            extract_signals(table, {"input": "current", "output": "current"})

    def test_time_column_and_rate_together(self, tmp_path):
        table = read_table(write(tmp_path, "log.csv", self.TEXT))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, ROLES, time="time", rate_hz=10)
        assert message(excinfo) == (
            f"{table.source}: both a time column and a sampling rate were given"
        )
        assert remedy(excinfo) is None

    @pytest.mark.parametrize("rate, shown", [(0.0, "0"), (-5.0, "-5"), (float("nan"), "nan")])
    def test_bad_rate(self, tmp_path, rate, shown):
        table = read_table(write(tmp_path, "run.dat", self.DAT))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, {"input": "1", "output": "2"}, rate_hz=rate)
        assert message(excinfo) == f"the sampling rate must be > 0 Hz, got {shown}"

    def test_column_both_time_and_signal(self, tmp_path):
        table = read_table(write(tmp_path, "log.csv", self.TEXT))
        with pytest.raises(DataError) as excinfo:
            extract_signals(table, {"input": "time", "output": "displacement"})
        assert message(excinfo) == (
            f"{table.source}: column 'time' cannot be both the time and the input"
        )


def test_messages_are_single_lines(tmp_path):
    """The CLI prints each message as one line: none may contain a newline."""
    cases = [
        (uniform_csv(bad={2: (1, "abc")}), {}),
        (uniform_csv(bad={2: (1, "nan")}), {}),
        (uniform_csv(bad={2: (0, "0.1")}), {}),
        (uniform_csv(), {"time": "nope"}),
    ]
    for index, (text, options) in enumerate(cases):
        path = write(tmp_path, f"case{index}.csv", text)
        with pytest.raises(DataError) as excinfo:
            extract_signals(read_table(path), ROLES, **options)
        assert "\n" not in message(excinfo)
        assert re.match(re.escape(path) + ": ", message(excinfo))


def test_a_log_removed_before_its_hash_is_a_data_error(tmp_path):
    """The SHA-256 is computed after the parse, beside the work that follows; a file that went
    away meanwhile is an error naming it, not a traceback."""
    import threading

    from msmatool.formats.logs import log_files

    path = write(tmp_path, "gone.csv", "time,current,displacement\n0,0,1\n0.1,0.5,2\n")
    release = threading.Event()
    log_files._HASHER.submit(release.wait, 30.0)  # the one hashing thread is busy until released
    try:
        table = read_table(path)
        os.remove(path)
    finally:
        release.set()
    with pytest.raises(DataError) as error:
        table.sha256
    assert str(error.value) == (f"{path}: could not be read again for its SHA-256 "
                                "(No such file or directory)")


def test_utf16_logs_are_read(tmp_path):
    """A spreadsheet's "Unicode text" export: UTF-16 with its byte-order mark."""
    text = "time [s],current [A],displacement [um]\n0,0,1\n0.1,0.5,2\n0.2,1.0,3\n"
    for encoding in ("utf-16", "utf-16-be"):
        path = tmp_path / f"{encoding}.csv"
        path.write_bytes(("\ufeff" + text).encode(encoding) if encoding.endswith("be")
                         else text.encode(encoding))
        table = read_table(str(path))
        assert table.names == ("time", "current", "displacement")
        assert table.units == ("s", "A", "um")
        np.testing.assert_allclose(table.columns[2], [1, 2, 3])


def test_whitespace_headers_with_units_apart(tmp_path):
    path = write(tmp_path, "log.txt", "# rig 2\n\ntime [s]   current [A]  displacement [mm]\n"
                                      "0 0 1\n0.1 1 2\n0.2 2 3\n")
    table = read_table(path)
    assert table.names == ("time", "current", "displacement")
    assert table.units == ("s", "A", "mm")
    np.testing.assert_allclose(table.columns[1], [0, 1, 2])


def test_a_complex_mat_variable_is_refused(tmp_path):
    import scipy.io

    path = tmp_path / "complex.mat"
    scipy.io.savemat(path, {"current": np.arange(5) * (1 + 1j), "displacement": np.arange(5.0)})
    with pytest.raises(DataError, match="the variable 'current' is complex"):
        read_table(str(path))
