"""The lab's own files (issue 28, items 4 and 5): a headerless CSV whose rows start with an
empty cell, HDF5, TDMS, Parquet and Excel logs written by their own libraries, and European
CSVs (``;`` between cells, ``,`` as the decimal mark); each read through the CLI gives the
numbers its CSV gives."""

from __future__ import annotations

import json
import sys

import numpy as np
import pandas as pd
import pytest

from msmatool.errors import DataError
from msmatool.formats.logs import read_table
from msmatool.workflows.demo import demo_data_path

from .cli_helpers import assert_data_error, assert_ok, assert_usage_error, invoke

MODEL = "tests/data/model_files/model.json"
UNITS = {"time": "s", "current": "A", "displacement": "um"}


@pytest.fixture(scope="module")
def frame():
    """The demo log's first 3000 rows (6 s), its columns named without units."""
    log = pd.read_csv(demo_data_path("msma_openloop.csv")).iloc[:3000]
    return log.rename(columns=lambda header: header.split(" [")[0])


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("formats")


@pytest.fixture(scope="module")
def csv_log(folder, frame):
    path = folder / "log.csv"
    frame.rename(columns=lambda name: f"{name} [{UNITS[name]}]").to_csv(path, index=False)
    return path


def identified(path, *options) -> dict:
    """The model file identify writes for ``path``, without its provenance (which names the
    file and its SHA-256)."""
    out = path.parent / f"{path.name}.json"
    result = invoke("identify", path, "-o", out, "-q", *options)
    assert_ok(result)
    document = json.loads(out.read_text())
    document.pop("provenance")
    return document


def predicted(path, *options) -> str:
    result = invoke("predict", MODEL, path, "-q", *options)
    assert_ok(result)
    return result.stdout


@pytest.fixture(scope="module")
def csv_results(csv_log):
    return identified(csv_log), predicted(csv_log)


# ----------------------------------------------------------------------------- item 4
def test_a_headerless_row_that_starts_with_an_empty_cell_is_data(tmp_path):
    # as an export without an index name writes it; the first row (t = 0, i = 0) was read as a
    # header and refused: "the header names two columns '0'"
    path = tmp_path / "export.csv"
    path.write_text(",0,0,260.1\n,0.002,1.7e-05,260.2\n,0.004,0.0001,260.4\n")
    table = read_table(str(path))
    assert not table.has_header
    assert table.names == ("0", "1", "2", "3")
    # the empty column is kept, NaN in every row, so that the indices are the file's fields
    assert np.isnan(table.columns[0]).all()
    np.testing.assert_array_equal(table.columns[1], [0.0, 0.002, 0.004])
    np.testing.assert_array_equal(table.columns[3], [260.1, 260.2, 260.4])


def test_a_headerless_export_compensates_as_its_csv_does(tmp_path, frame):
    desired = frame[["time", "displacement"]].iloc[:200]
    plain, export = tmp_path / "plain.csv", tmp_path / "export.csv"
    desired.to_csv(plain, header=False, index=False)
    export.write_text("".join(f",{line}\n" for line in plain.read_text().splitlines()))
    results = [invoke("compensate", MODEL, path, "--time", time, "--column", column, "-q")
               for path, time, column in ((plain, 0, 1), (export, 1, 2))]
    for result in results:
        assert_ok(result)
    assert results[0].stdout == results[1].stdout
    # the empty column is never a signal: taken, it says so
    assert_data_error(invoke("compensate", MODEL, export, "--time", 1, "--column", 0),
                      f"{export}: column '0' (the desired) is empty in every row")


# ----------------------------------------------------------------------------- item 5
def write_hdf5(path, frame, extra_group=True):
    import h5py

    with h5py.File(path, "w") as handle:
        run = handle.create_group("run1")
        for name in frame.columns:
            dataset = run.create_dataset(name, data=frame[name].to_numpy())
            dataset.attrs["unit"] = UNITS[name]
        if extra_group:  # another group, of another length: not taken by the defaults
            handle.create_dataset("calibration/gain", data=np.array([1.0, 2.0, 3.0]))


def write_tdms(path, frame):
    from nptdms import ChannelObject, TdmsWriter

    with TdmsWriter(str(path)) as writer:
        writer.write_segment([ChannelObject("Measurement", name, frame[name].to_numpy(),
                                            properties={"unit_string": UNITS[name]})
                              for name in frame.columns])


def write_parquet(path, frame):
    frame.rename(columns=lambda name: f"{name} [{UNITS[name]}]").to_parquet(path)


def write_xlsx(path, frame):
    with pd.ExcelWriter(path, engine="openpyxl") as writer:
        frame.rename(columns=lambda name: f"{name} [{UNITS[name]}]").to_excel(
            writer, sheet_name="log", index=False)
        pd.DataFrame({"gain": [1.0, 2.0]}).to_excel(writer, sheet_name="notes", index=False)


WRITERS = {"log.h5": write_hdf5, "log.tdms": write_tdms, "log.parquet": write_parquet,
           "log.xlsx": write_xlsx}


@pytest.mark.parametrize("name", list(WRITERS))
def test_a_lab_file_gives_the_numbers_of_its_csv(folder, frame, csv_results, name):
    path = folder / name
    WRITERS[name](path, frame)
    model, prediction = csv_results
    assert identified(path) == model  # the same model, units from the file's own metadata
    assert predicted(path) == prediction


def test_hdf5_datasets_are_chosen_by_path_or_by_a_name_one_group_has(tmp_path, frame):
    path = tmp_path / "log.h5"
    write_hdf5(path, frame)
    table = read_table(str(path))
    assert table.names == ("calibration/gain", "run1/current", "run1/displacement",
                           "run1/time")
    assert table.units == (None, "A", "um", "s")  # h5py visits by name
    assert table.find("/run1/current", "input") == table.find("current", "input") == 1
    assert table.find("run1/time", "time") == 3
    # a name two groups have is ambiguous: its path says which
    import h5py

    with h5py.File(path, "a") as handle:
        handle.create_dataset("run2/current", data=np.zeros(5))
    with pytest.raises(DataError) as excinfo:
        read_table(str(path)).find("current", "input")
    assert str(excinfo.value) == (f"{path}: 'current' names several columns for the input "
                                  "(run1/current, run2/current): give its path")
    # columns of two groups of different lengths are not one signal
    result = invoke("identify", path, "--input", "run2/current", "-o", tmp_path / "m.json")
    assert_data_error(result, f"{path}: the columns taken have different lengths "
                              "('run2/current' 5, 'run1/displacement' 3000, 'run1/time' 3000 "
                              "rows): take them from one group")


def test_tdms_channels_by_group_and_name(tmp_path, frame):
    path = tmp_path / "log.tdms"
    write_tdms(path, frame)
    table = read_table(str(path))
    assert table.names == ("Measurement/time", "Measurement/current", "Measurement/displacement")
    assert table.units == ("s", "A", "um")
    assert table.find("Measurement/current", "input") == table.find("CURRENT", "input") == 1


def test_excel_takes_the_first_sheet_and_another_by_its_name(tmp_path, frame):
    path = tmp_path / "log.xlsx"
    write_xlsx(path, frame)
    table = read_table(str(path))
    assert table.names == ("time", "current", "displacement", "notes!gain")
    assert table.units == ("s", "A", "um", None)
    np.testing.assert_array_equal(table.columns[table.find("notes!gain", "x")], [1.0, 2.0])
    np.testing.assert_array_equal(table.columns[1], frame["current"].to_numpy())


@pytest.mark.parametrize("name, module, package, what", [
    ("log.h5", "h5py", "h5py", "an HDF5 file"),
    ("log.tdms", "nptdms", "npTDMS", "a TDMS file"),
    ("log.parquet", "pyarrow", "pyarrow", "a Parquet file"),
    ("log.xlsx", "openpyxl", "openpyxl", "an Excel file"),
])
def test_a_missing_library_names_the_extra(folder, frame, monkeypatch, name, module, package,
                                          what):
    path = folder / name
    if not path.exists():
        WRITERS[name](path, frame)
    monkeypatch.setitem(sys.modules, module, None)  # import module: ImportError
    assert_data_error(invoke("identify", path, "-o", folder / "never.json"),
                      f"{path}: {what} needs {package}, which is not installed "
                      "(pip install 'msmatool[formats]')")


@pytest.mark.parametrize("separator", [";", "\t"])
def test_a_european_csv_is_read_as_its_csv(folder, frame, csv_results, separator):
    # "0,0005;1,234;56,7" was refused: "not a number: '0,0000'"
    path = folder / f"european{len(separator)}{ord(separator)}.csv"
    frame.rename(columns=lambda name: f"{name} [{UNITS[name]}]").to_csv(
        path, sep=separator, decimal=",", index=False)
    assert "0,002" in path.read_text()
    model, prediction = csv_results
    assert identified(path) == model
    assert identified(path, "--decimal", ",") == model
    assert predicted(path) == prediction


def test_a_headerless_european_row(tmp_path):
    path = tmp_path / "eu.csv"
    path.write_text("0,0005;1,234;56,7\n0,0010;-1,5e-3;57\n")
    table = read_table(str(path))
    assert not table.has_header
    np.testing.assert_array_equal(np.column_stack(table.columns),
                                  [[0.0005, 1.234, 56.7], [0.001, -0.0015, 57.0]])


def test_the_decimal_mark_refusals(tmp_path, csv_log):
    assert_data_error(invoke("identify", csv_log, "--decimal", ",", "-o", tmp_path / "m.json"),
                      f"{csv_log}: its cells are separated by commas, so a comma cannot be its "
                      "decimal mark too")
    assert_usage_error(invoke("identify", csv_log, "--decimal", ";"), "--decimal",
                       "the decimal mark is . or , (got ';')")
    # forced to a point, a decimal comma is the cell it is
    path = tmp_path / "eu.csv"
    path.write_text("time;current;displacement\n0;0,5;1\n0.002;0,6;2\n")
    assert_data_error(invoke("identify", path, "--decimal", ".", "-o", tmp_path / "m.json"),
                      f"{path}: line 2, column 'current': not a number: '0,5'")
