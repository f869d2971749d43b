"""Tables written by the output's suffix (issue 28, item 7): ``.csv.gz`` and ``.parquet`` runs
replay as their CSV does, the other commands' tables read back alike, and a plain CSV over
50 MB says so."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

from msmatool.formats.logs import read_table

from .cli_helpers import assert_data_error, assert_ok, invoke, read_output_csv

MODEL = "tests/data/model_files/model_dyn.json"
#: the first bytes of each format written
MAGIC = {".csv.gz": b"\x1f\x8b", ".parquet": b"PAR1", ".csv": b"# model_sha256"}


def assert_format(path) -> None:
    suffix = next(suffix for suffix in MAGIC if str(path).endswith(suffix))
    assert path.read_bytes().startswith(MAGIC[suffix]), path
LOG = "msmatool/demo_data/msma_validation.csv"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One simulated run written as run.csv, run.csv.gz and run.parquet (the same seed)."""
    folder = tmp_path_factory.mktemp("runs")
    for name in ("run.csv", "run.csv.gz", "run.parquet"):
        result = invoke("simulate", "-m", MODEL, "--duration", "1", "-o", folder / name, "-q")
        assert_ok(result)
        assert result.stderr == ""
    return folder


def test_a_gzipped_run_is_its_csv_gzipped(runs):
    assert gzip.decompress((runs / "run.csv.gz").read_bytes()) == (runs / "run.csv").read_bytes()


def test_a_parquet_run_holds_the_csvs_doubles_units_and_preamble(runs):
    import pyarrow.parquet as parquet

    schema = parquet.read_schema(runs / "run.parquet")
    text = (runs / "run.csv").read_text()
    preamble, header = text.splitlines()[:2]
    assert schema.names == header.split(",")  # "time [s]", "position [um]", ...
    assert schema.field("position [um]").metadata == {b"unit": b"um"}
    assert schema.metadata[b"msmatool.preamble"].decode() == preamble + "\n"
    csv, packed = read_table(str(runs / "run.csv")), read_table(str(runs / "run.parquet"))
    assert (csv.names, csv.units) == (packed.names, packed.units)
    for ours, theirs in zip(csv.columns, packed.columns):
        np.testing.assert_array_equal(ours, theirs)  # 17 digits: every double round-trips


@pytest.mark.parametrize("closed_loop", [False, True])
def test_each_run_replays_as_its_csv(runs, closed_loop):
    flags = ["--closed-loop"] if closed_loop else []
    results = {}
    for name in ("run.csv", "run.csv.gz", "run.parquet"):
        out = runs / f"replayed-{int(closed_loop)}-{name}"
        result = invoke("replay", runs / name, "-m", MODEL, "--json", "-q", "-o", out, *flags)
        assert_ok(result)
        assert result.stderr == ""  # its model's SHA-256 was found: no warning, no note
        assert_format(runs / name)
        assert_format(out)
        results[name] = (json.loads(result.stdout)["metrics"], read_table(str(out)))
    metrics, table = results["run.csv"]
    if not closed_loop:
        assert metrics["max_abs_input_difference"] == 0.0
    for name in ("run.csv.gz", "run.parquet"):
        assert results[name][0] == metrics
        assert results[name][1].names == table.names
        for ours, theirs in zip(results[name][1].columns, table.columns):
            np.testing.assert_array_equal(ours, theirs)


@pytest.mark.parametrize("suffix", [".csv.gz", ".parquet"])
def test_predict_and_compensate_write_by_the_suffix(tmp_path, suffix):
    for command in (["predict", "tests/data/model_files/model.json", LOG],
                    ["compensate", "tests/data/model_files/model.json",
                     "msmatool/demo_data/desired_trajectory.csv"]):
        plain, other = tmp_path / f"{command[0]}.csv", tmp_path / f"{command[0]}{suffix}"
        for path in (plain, other):
            assert_ok(invoke(*command, "-o", path, "-q"))
        assert other.read_bytes().startswith(MAGIC[suffix])
        expected, table = read_table(str(plain)), read_table(str(other))
        assert (table.names, table.units) == (expected.names, expected.units)
        for ours, theirs in zip(table.columns, expected.columns):
            if suffix == ".parquet":  # the doubles themselves, the CSV's rounded to 12 digits
                np.testing.assert_allclose(ours, theirs, rtol=1e-11, atol=1e-300)
            else:
                np.testing.assert_array_equal(ours, theirs)


def test_a_large_plain_csv_says_its_size_and_how_to_write_a_smaller_one(tmp_path,
                                                                       monkeypatch):
    from msmatool.formats import table_outputs

    monkeypatch.setattr(table_outputs, "LARGE_CSV_BYTES", 100_000)
    path = tmp_path / "run.csv"
    result = invoke("simulate", "-m", MODEL, "--duration", "1", "-o", path, "-q")
    assert_ok(result)
    size = path.stat().st_size / 1e6
    stem = str(path)[:-4]
    assert result.stderr == (
        f"Warning: {path}: {size:.0f} MB written; -o {stem}.csv.gz (gzip) or -o "
        f"{stem}.parquet writes the same table in about a third of it: the table is complete "
        "and exact; write it compressed if its size matters\n")
    # not for a compressed one, nor for one under the limit
    assert invoke("simulate", "-m", MODEL, "--duration", "1", "-o", tmp_path / "run.csv.gz",
                  "-q").stderr == ""
    monkeypatch.setattr(table_outputs, "LARGE_CSV_BYTES", 50_000_000)
    assert invoke("simulate", "-m", MODEL, "--duration", "1", "-o", path, "-q").stderr == ""


def test_a_table_read_back_from_a_gzipped_log(tmp_path):
    # every reader of a log takes a .csv.gz: identify, predict, report...
    packed = tmp_path / "log.csv.gz"
    packed.write_bytes(gzip.compress(open(LOG, "rb").read()))
    results = [invoke("predict", "tests/data/model_files/model.json", path, "-q")
               for path in (LOG, packed)]
    for result in results:
        assert_ok(result)
    assert results[0].stdout == results[1].stdout
    broken = tmp_path / "broken.csv.gz"
    broken.write_bytes(packed.read_bytes()[:100])
    line = assert_data_error(invoke("predict", "tests/data/model_files/model.json", broken))
    assert line.startswith(f"Error: {broken}: not a readable gzip file (")


def test_a_parquet_output_of_a_text_is_refused(tmp_path):
    log = tmp_path / "log.csv"
    log.write_text(open(LOG).read())
    assert_data_error(invoke("identify", log, "-o", tmp_path / "model.parquet", "-q"),
                      f"{tmp_path / 'model.parquet'}: what this command writes is not a table: "
                      "a Parquet file cannot hold it")


def test_read_output_csv_reads_a_gzipped_table(runs):
    # pandas takes a .csv.gz as it is (compression by the suffix), its # preamble skipped
    frame = read_output_csv(str(runs / "run.csv.gz"))
    assert list(frame.columns)[:3] == ["time", "reference", "desired"]


def test_a_parquet_output_without_pyarrow_is_refused_before_the_work(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pyarrow", None)
    path = tmp_path / "run.parquet"
    assert_data_error(invoke("simulate", "-m", MODEL, "--duration", "1", "-o", path),
                      f"{path}: writing a Parquet file needs pyarrow, which is not installed "
                      "(pip install 'msmatool[formats]')")
    assert not path.exists()


def test_a_gzipped_run_on_stdin_replays_with_its_preamble(runs):
    assert_format(runs / "run.csv.gz")
    result = invoke("replay", "-", "-m", MODEL, "--json",
                    input=(runs / "run.csv.gz").read_bytes())
    assert_ok(result)
    assert "replayed <stdin>" in result.stderr
    assert "SHA-256" not in result.stderr  # read from the text it holds: no "records no..."
    assert json.loads(result.stdout)["metrics"]["max_abs_input_difference"] == 0.0
