"""The names of issue 28: -o/--output is what a command writes, the log's columns are
--input-column, --output-column and --time-column, and every command that reads a log takes
the same log options (the README walk-through's $LOG)."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from msmatool.workflows.batch_items import items_from_manifest
from msmatool.workflows.identify import IdentifyOptions
from tests.cli_helpers import assert_ok, flat, in_panel, invoke

ROOT = Path(__file__).resolve().parents[1]


def readme_log() -> list:
    """The walk-through's LOG="..." options, as the README gives them."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return re.search(r'LOG="([^"]+)"', text).group(1).split()


@pytest.fixture(scope="module")
def piezo_like(tmp_path_factory) -> Path:
    """A small headerless log shaped like the walk-through's: volts in column 0, the
    displacement in column 4, sampled at 200 Hz (no time column)."""
    folder = tmp_path_factory.mktemp("walk")
    t = np.arange(600) / 200.0
    volts = 1.8 + 1.8 * np.sin(2 * np.pi * t) * np.exp(-0.1 * t)
    play, state = np.empty_like(volts), volts[0]
    for k, v in enumerate(volts):
        state = min(max(state, v - 0.3), v + 0.3)
        play[k] = state
    um = 10.0 * volts + 4.0 * play + 0.01 * np.sin(37 * t)
    rows = np.column_stack([volts, np.zeros_like(t), t * 0 + 1.0, -volts, um])
    path = folder / "stage.dat"
    np.savetxt(path, rows, fmt="%.6f")
    return path


@pytest.fixture(scope="module")
def walk_model(piezo_like) -> Path:
    model = piezo_like.with_name("stage.json")
    assert_ok(invoke("identify", piezo_like, *readme_log(), "--play-order", 2,
                     "--deadzone-order", 1, "-o", model, "-q"))
    return model


def test_the_readme_log_options_name_the_new_flags():
    log = readme_log()
    assert log == ["--input-column", "0", "--output-column", "4", "--rate", "200",
                   "--input-unit", "V", "--warmup", "1"]


def test_the_readme_log_reads_with_identify_predict_dynamics_and_the_batches(
        piezo_like, walk_model, tmp_path):
    log = readme_log()
    predicted = invoke("predict", walk_model, piezo_like, *log, "--json")
    assert_ok(predicted)
    assert '"nrmse' in predicted.stdout
    stepped = invoke("dynamics", piezo_like, "-m", walk_model, *log, "-o", tmp_path / "d.json")
    assert stepped.exit_code in (0, 1, 3), stepped.stderr  # options read; a sine is no step
    assert "No such option" not in stepped.stderr
    assert_ok(invoke("batch", "identify", piezo_like, *log, "--play-order", 2,
                     "--deadzone-order", 1, "-o", tmp_path / "models", "-q", "--jobs", 1))
    assert (tmp_path / "models" / "stage.json").is_file()
    assert_ok(invoke("batch", "predict", walk_model, piezo_like, *log, "-o",
                     tmp_path / "predicted", "-q", "--jobs", 1))
    assert (tmp_path / "predicted" / "summary.csv").is_file()


def test_the_readme_log_is_refused_in_one_line_where_it_means_nothing(piezo_like,
                                                                      walk_model, tmp_path):
    log = [flag for flag in readme_log() if flag not in ("--warmup", "1")]  # identify's own
    cases = [
        (["compensate", walk_model, piezo_like, *log], "--input-column",
         "a trajectory holds the desired displacement alone (its column is --output-column): "
         "it has no input"),
        (["replay", piezo_like, "-m", walk_model, *log], "--input-column",
         "replay reads a run by its own columns"),
        (["simulate", "--open-loop", "-m", walk_model, "--excitation", piezo_like, *log],
         "--output-column", "simulate reads no measured output"),
    ]
    for arguments, flag, text in cases:
        result = invoke(*arguments)
        assert result.exit_code == 2, (arguments, result.stderr)
        assert result.stdout == ""
        assert f"Invalid value for {flag}: {text}" in flat(result.stderr), result.stderr


def test_report_reads_the_walk_through_s_log(piezo_like, walk_model, tmp_path):
    log = [flag for flag in readme_log() if flag not in ("--warmup", "1")]
    page = tmp_path / "page.json"
    assert_ok(invoke("report", walk_model, piezo_like, *log, "--format", "json", "-o", page, "-q"))
    assert page.stat().st_size > 0
    refused = invoke("report", walk_model, piezo_like, *log[:-2], "--input-unit", "A")
    assert refused.exit_code == 1
    assert "the input is in A but the model's input is in V" in refused.stderr


def test_a_batch_folder_that_is_a_bare_column_index_says_what_changed(piezo_like, walk_model,
                                                                      tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for arguments in (["batch", "identify", piezo_like], ["batch", "predict", walk_model,
                                                           piezo_like]):
        result = invoke(*arguments, "--input-column", 0, "--rate", 200, "--output", 4)
        assert result.exit_code == 2
        assert ("Invalid value for --output: 4 looks like a column index: --output is now the "
                "folder to write" in flat(result.stderr))
        assert not (tmp_path / "4").exists()


def test_compensate_reads_the_walk_through_s_trajectory_by_its_output_column(
        piezo_like, walk_model, tmp_path):
    for column_flag in ("--output-column", "--column"):  # the old spelling still works
        out = tmp_path / f"volts{column_flag}.csv"
        assert_ok(invoke("compensate", walk_model, piezo_like, column_flag, 4, "--rate", 200,
                         "--output-unit", "um", "-o", out, "-q"))
        assert out.read_text().startswith("time [s],desired [um]")
    refused = invoke("compensate", walk_model, piezo_like, "--output-column", 4, "--rate", 200,
                     "--output-unit", "mm")
    assert refused.exit_code == 1
    assert "the output is in mm but the model's output is in um" in refused.stderr


@pytest.mark.parametrize("value, said", [
    ("4", "4 is column 4 of {log}"),
    ("0", "0 is column 0 of {log}"),
])
def test_output_given_a_column_says_what_changed(piezo_like, walk_model, tmp_path, value, said,
                                                 monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = (f"Invalid value for --output: {said.format(log=piezo_like)}: --output is now the "
            "file to write; name the displacement column with --output-column (see "
            f"CHANGELOG.md), or give ./{value} to write a file of that name")
    for arguments in (["identify", piezo_like, "--input-column", 0, "--rate", 200],
                      ["predict", walk_model, piezo_like, "--input-column", 0, "--output-column",
                       4, "--rate", 200],
                      ["identify", piezo_like, "--input", 0, "--rate", 200]):
        for flag in ("--output", "-o"):
            result = invoke(*arguments, flag, value)
            assert result.exit_code == 2, result.stderr
            assert text in flat(result.stderr)
            assert not (tmp_path / value).exists()


def test_output_given_a_header_name_says_what_changed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    log = tmp_path / "log.csv"
    t = np.arange(200) / 100
    current = np.sin(2 * np.pi * t)
    log.write_text("time,current,stroke\n" + "".join(
        f"{a:.4f},{b:.4f},{3 * b:.4f}\n" for a, b in zip(t, current)))
    result = invoke("identify", log, "--output", "stroke")
    assert result.exit_code == 2
    assert in_panel(f"'stroke' is a column of {log}: --output is now the file to write",
                    result.stderr)
    assert not (tmp_path / "stroke").exists()
    # a path that is not a column name is a file, as ever
    assert_ok(invoke("identify", log, "--output-column", "stroke", "--play-order", 1,
                     "--deadzone-order", 0, "-o", "./stroke", "-q"))
    assert (tmp_path / "stroke").is_file()


def test_old_spellings_still_work(piezo_like, walk_model, tmp_path):
    assert_ok(invoke("identify", piezo_like, "--input", 0, "--output-column", 4, "--rate", 200,
                     "--play-order", 2, "--deadzone-order", 1, "--output-file",
                     tmp_path / "m.json", "-q"))
    assert (tmp_path / "m.json").is_file()
    assert_ok(invoke("predict", walk_model, piezo_like, "--input", 0, "--output-column", 4,
                     "--rate", 200, "--output-file", tmp_path / "p.csv", "-q"))
    assert_ok(invoke("export-c", walk_model, "--output-dir", tmp_path / "c", "-q"))
    assert (tmp_path / "c" / "msma_model.h").is_file()
    assert_ok(invoke("export-c", walk_model, "--output", tmp_path / "c2", "-q"))
    assert (tmp_path / "c2" / "msma_model.h").is_file()
    assert_ok(invoke("batch", "predict", walk_model, piezo_like, "--input-column", 0,
                     "--output-column", 4, "--rate", 200, "--out", tmp_path / "b", "-q",
                     "--jobs", 1))
    assert (tmp_path / "b" / "summary.csv").is_file()


def test_a_manifest_reads_the_new_and_the_old_column_names(tmp_path):
    (tmp_path / "a.dat").write_text("")
    (tmp_path / "new.csv").write_text("log,input_column,output_column,time_column,time_unit\n"
                                      "a.dat,0,4,1,ms\n")
    (tmp_path / "old.csv").write_text("log,input,output,time\na.dat,0,4,1\n")
    new, = items_from_manifest(str(tmp_path / "new.csv"), IdentifyOptions())
    old, = items_from_manifest(str(tmp_path / "old.csv"), IdentifyOptions())
    for item in (new, old):
        assert (item.options.log.input_column, item.options.log.output_column,
                item.options.log.time_column) == ("0", "4", "1")
    assert new.options.log.time_unit == "ms"
    (tmp_path / "both.csv").write_text("log,output,output_column\na.dat,4,4\n")
    from msmatool.errors import DataError
    with pytest.raises(DataError, match="the columns output and output_column are one option"):
        items_from_manifest(str(tmp_path / "both.csv"), IdentifyOptions())


@pytest.mark.parametrize("first", ["hysteresis", "control"])
def test_exported_names_are_functions_whatever_was_imported_first(first):
    """`from msmatool.hysteresis import identify` and `from msmatool.control import tune` give
    the functions (issue 27), in a fresh process, in either order."""
    imports = {"hysteresis": "from msmatool.hysteresis import identify as f",
               "control": "from msmatool.control import tune as f"}
    order = [first, *(name for name in imports if name != first)]
    script = "; ".join(f"{imports[name]}; print(type(f).__name__, f.__name__)"
                       for name in order)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=ROOT, check=True)
    names = {"hysteresis": "identify", "control": "tune"}
    assert done.stdout.splitlines() == [f"function {names[name]}" for name in order]
