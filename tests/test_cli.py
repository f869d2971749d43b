"""CLI tests through typer's CliRunner: results on stdout, progress, summaries and errors on
stderr (docs/design.md §6), exit codes 0 / 1 (data) / 2 (usage), atomic output files.

The installed typer (>= 0.24) carries its own click and its CliRunner always keeps stdout and
stderr apart, so every test asserts on ``result.stdout`` and ``result.stderr`` separately.

One model is identified from the shipped demo log per module (``model`` fixture) and reused; the
other logs are small truncations of it, so the whole file runs in a few seconds.
"""

from __future__ import annotations

import hashlib
import io
import json
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from msmatool import __version__
from msmatool.workflows.demo import demo_data_path
from msmatool.formats.modelfile import SCHEMA, read_model

from .cli_helpers import assert_data_error, assert_ok, assert_usage_error, invoke
from .cli_helpers import read_output_csv


OPENLOOP = demo_data_path("msma_openloop.csv")
VALIDATION = demo_data_path("msma_validation.csv")
TRAJECTORY = demo_data_path("desired_trajectory.csv")
HEADER = "time [s],current [A],displacement [um]"
PREDICT_HEADER = "time [s],input [A],measured [um],predicted [um],error [um]"

FIT_KEYS = {
    "samples", "warmup_s", "max_error_percent_of_peak", "max_error_percent_of_range",
    "rms_error", "nrmse_percent", "fit_percent", "solver", "status",
}
MODEL_KEYS = {
    "schema", "units", "input_offset", "play", "deadzone", "offset", "inverse", "fit",
    "provenance",
}


def read_csv_text(text: str) -> pd.DataFrame:
    """An output CSV's text, its columns named without units."""
    return read_output_csv(io.StringIO(text))


def listing(folder: Path) -> dict:
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("cli")


@pytest.fixture(scope="module")
def openloop_frame():
    return pd.read_csv(OPENLOOP)


@pytest.fixture(scope="module")
def small_log(workdir, openloop_frame) -> Path:
    """The first 3000 rows (6 s) of the demo log: enough to identify, fast to read."""
    path = workdir / "small.csv"
    openloop_frame.iloc[:3000].to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def model(workdir):
    """`identify OPENLOOP -o model.json --json`, run once for the module."""
    path = workdir / "model.json"
    result = invoke("identify", OPENLOOP, "-o", path, "--json")
    assert_ok(result)
    return {"path": path, "result": result, "document": json.loads(path.read_text())}


@pytest.fixture
def out(tmp_path) -> Path:
    """An empty folder for a test's output files."""
    folder = tmp_path / "out"
    folder.mkdir()
    return folder


def small_text(rows=20, bad=None, header=HEADER, time_column=True):
    """A small uniformly sampled log; ``bad`` = {row: (column, text)} replaces cells."""
    bad = bad or {}
    lines = [header] if header else []
    for k in range(rows):
        cells = [f"{k * 0.002:g}", f"{np.sin(k / 3):.6f}", f"{200 + 50 * np.sin(k / 3 - 0.2):.6f}"]
        if not time_column:
            cells = cells[1:]
        for column, text in [bad[k]] if k in bad else []:
            cells[column] = text
        lines.append(",".join(cells) if header or time_column else " ".join(cells))
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- identify
class TestIdentify:
    def test_model_file_written_with_the_schema(self, model):
        document = model["document"]
        assert document["schema"] == "msmatool.mpim/2" == SCHEMA
        assert MODEL_KEYS <= set(document)
        assert document["units"] == {"input": "A", "output": "um"}
        assert isinstance(document["input_offset"], float)
        assert isinstance(document["offset"], float)
        assert set(document["play"]) == {"thresholds", "weights", "initial_state"}
        assert set(document["deadzone"]) == {"thresholds", "weights"}
        assert set(document["inverse"]) == {"deadzone", "play"}
        assert set(document["inverse"]["deadzone"]) >= {"thresholds", "weights"}
        assert set(document["inverse"]["play"]) >= {"thresholds", "weights", "initial_state"}
        # the paper's default orders N = 5, L = 3
        assert len(document["play"]["thresholds"]) == len(document["play"]["weights"]) == 6
        assert len(document["play"]["initial_state"]) == 6
        assert len(document["deadzone"]["thresholds"]) == len(document["deadzone"]["weights"]) == 7
        assert len(document["inverse"]["play"]["weights"]) == 6
        assert len(document["inverse"]["deadzone"]["weights"]) == 7
        assert document["play"]["thresholds"][0] == 0.0
        assert np.all(np.diff(document["play"]["thresholds"]) > 0)

    def test_fit_block(self, model):
        fit = model["document"]["fit"]
        assert FIT_KEYS <= set(fit)
        assert fit["solver"] == "CLARABEL"
        assert fit["status"] == "optimal"
        assert 0 < fit["samples"] <= 15000
        assert fit["warmup_s"] >= 0
        for key in ("max_error_percent_of_peak", "max_error_percent_of_range", "rms_error",
                    "nrmse_percent"):
            assert np.isfinite(fit[key]) and fit[key] > 0
        # a usable model of the demo actuator
        assert fit["fit_percent"] > 80
        assert fit["max_error_percent_of_range"] < 15

    def test_provenance(self, model):
        provenance = model["document"]["provenance"]
        assert {"msmatool", "input_sha256", "config", "created"} <= set(provenance)
        assert provenance["msmatool"] == __version__
        assert provenance["input_sha256"] == hashlib.sha256(OPENLOOP.read_bytes()).hexdigest()
        assert provenance["config"]["identify"]["play_order"] == 5
        assert provenance["config"]["identify"]["deadzone_order"] == 3
        assert provenance["config"]["identify"]["refine"] is True
        created = datetime.fromisoformat(provenance["created"])
        assert created.tzinfo is not None

    def test_model_file_reads_back(self, model):
        document = read_model(str(model["path"]))
        assert document.units == {"input": "A", "output": "um"}
        assert document.model.is_invertible()

    def test_json_is_one_document_on_stdout(self, model):
        result = model["result"]
        summary = json.loads(result.stdout)  # fails on anything but exactly one JSON document
        assert set(summary) == {"model", "fit", "columns"}  # the columns' units: issue 28
        assert summary["model"] == str(model["path"])
        assert summary["fit"] == model["document"]["fit"]

    def test_progress_and_summary_on_stderr(self, model):
        stderr = model["result"].stderr
        assert "identified N = 5, L = 3" in stderr
        assert "nrmse" in stderr and "fit" in stderr
        assert "model not saved" not in stderr
        assert "{" not in stderr

    def test_json_without_output_file(self, small_log):
        result = invoke("identify", small_log, "--json")
        assert_ok(result)
        summary = json.loads(result.stdout)
        assert summary["model"] is None
        assert FIT_KEYS <= set(summary["fit"])
        assert "model not saved: give -o FILE to write it" in result.stderr

    def test_no_output_file_no_json(self, small_log, out):
        result = invoke("identify", small_log)
        assert_ok(result)
        assert result.stdout == ""
        assert "model not saved: give -o FILE to write it" in result.stderr

    def test_model_on_stdout(self, small_log, out):
        result = invoke("identify", small_log, "-o", "-")
        assert_ok(result)
        document = json.loads(result.stdout)
        assert document["schema"] == SCHEMA
        assert MODEL_KEYS <= set(document)
        assert "identified N = 5, L = 3" in result.stderr
        assert "model not saved" not in result.stderr
        assert not (Path.cwd() / "-").exists()

    def test_quiet(self, small_log, out):
        result = invoke("identify", small_log, "-o", out / "m.json", "-q")
        assert_ok(result)
        assert result.stdout == ""
        assert result.stderr == ""
        assert (out / "m.json").exists()

    def test_log_from_stdin(self, small_log, out):
        text = small_log.read_text()
        result = invoke("identify", "-", "-o", out / "m.json", input=text)
        assert_ok(result)
        assert result.stdout == ""
        document = json.loads((out / "m.json").read_text())
        assert document["schema"] == SCHEMA
        assert document["units"] == {"input": "A", "output": "um"}
        assert document["provenance"]["input_sha256"] == hashlib.sha256(text.encode()).hexdigest()
        assert document["provenance"]["config"]["log"]["source"] == "<stdin>"
        assert "from <stdin>" in result.stderr

    def test_orders(self, small_log, out):
        result = invoke("identify", small_log, "--play-order", 3, "--deadzone-order", 2,
                        "-o", out / "m.json")
        assert_ok(result)
        document = json.loads((out / "m.json").read_text())
        assert len(document["play"]["thresholds"]) == len(document["play"]["weights"]) == 4
        assert len(document["deadzone"]["thresholds"]) == len(document["deadzone"]["weights"]) == 5
        assert len(document["inverse"]["play"]["thresholds"]) == 4
        assert len(document["inverse"]["deadzone"]["thresholds"]) == 5
        assert document["provenance"]["config"]["identify"]["play_order"] == 3
        assert document["provenance"]["config"]["identify"]["deadzone_order"] == 2
        assert "identified N = 3, L = 2" in result.stderr

    def test_play_thresholds(self, small_log, out):
        result = invoke("identify", small_log, "--play-thresholds", "0,0.5,1", "-o", out / "m.json")
        assert_ok(result)
        document = json.loads((out / "m.json").read_text())
        assert document["play"]["thresholds"] == [0.0, 0.5, 1.0]
        assert len(document["play"]["weights"]) == 3
        assert document["provenance"]["config"]["identify"]["play_thresholds"] == [0.0, 0.5, 1.0]
        assert document["provenance"]["config"]["identify"]["play_order"] == 2
        assert "identified N = 2, L = 3" in result.stderr
        # the thresholds are named as the user's, not as the uniform placement's
        assert document["fit"]["thresholds"] == "given play thresholds, uniform for the others"
        assert "(thresholds given play thresholds, uniform for the others," in result.stderr

    def test_bad_play_thresholds_is_a_usage_error(self, small_log, out):
        result = invoke("identify", small_log, "--play-thresholds", "0,x", "-o", out / "m.json")
        assert_usage_error(result, "--play-thresholds", "'x' is not a number")
        assert listing(out) == {}

    @pytest.mark.parametrize("option, value, fragment", [
        ("--nan", "sometimes", "'sometimes' is not one of"),
        ("--input-offset", "middle", "'middle' is neither a number nor auto"),
        ("--warmup", "-1", "must be a finite number >= 0"),
        ("--warmup", "soon", "'soon' is neither a number nor auto"),
    ])
    def test_bad_option_values_are_usage_errors(self, small_log, out, option, value, fragment):
        result = invoke("identify", small_log, option, value, "-o", out / "m.json")
        assert_usage_error(result, option, fragment)
        assert listing(out) == {}

    def test_input_offset_and_warmup_given(self, small_log, out):
        result = invoke("identify", small_log, "--input-offset", "0.1", "--warmup", "0.01",
                        "--json")
        assert_ok(result)
        document = json.loads(result.stdout)
        assert document["fit"]["warmup_s"] == pytest.approx(0.01)

    def test_play_order_disagreeing_with_thresholds(self, small_log, out):
        result = invoke("identify", small_log, "--play-thresholds", "0,0.5,1", "--play-order", 4,
                        "-o", out / "m.json")
        assert_usage_error(result, "--play-order", "disagrees")
        assert listing(out) == {}

    def test_invalid_play_thresholds_are_a_usage_error(self, small_log, out):
        result = invoke("identify", small_log, "--play-thresholds", "0.1,0.5", "-o", out / "m.json")
        assert_usage_error(result, "play thresholds must start at 0 and increase strictly, got 0.1,0.5")
        assert listing(out) == {}

    @pytest.mark.parametrize("flags", [["--play-order", "-1"], ["--deadzone-thresholds", "1,0,2"]])
    def test_invalid_structure_flags_are_usage_errors(self, small_log, out, flags):
        result = invoke("identify", small_log, *flags, "-o", out / "m.json")
        assert result.exit_code == 2, result.stderr
        assert listing(out) == {}

    def test_missing_output_folder_fails_before_the_fit(self, small_log, out):
        target = out / "nowhere" / "m.json"
        result = invoke("identify", small_log, "-o", target)
        assert_data_error(result, f"{target}: the folder {target.parent} does not exist")
        assert "identify:" not in result.stderr  # no progress: nothing was fitted

    def test_no_refine(self, small_log, out):
        result = invoke("identify", small_log, "--no-refine", "-o", out / "m.json")
        assert_ok(result)
        document = json.loads((out / "m.json").read_text())
        assert "refinement" not in document["fit"]
        assert FIT_KEYS <= set(document["fit"])
        assert document["provenance"]["config"]["identify"]["refine"] is False
        assert "refined" not in result.stderr

    def test_refinement_is_reported(self, small_log, out):
        result = invoke("identify", small_log, "-o", out / "m.json", "-q")
        assert_ok(result)
        fit = json.loads((out / "m.json").read_text())["fit"]
        assert fit["refinement"]["final_rms"] <= fit["refinement"]["initial_rms"]

    def test_config_file(self, small_log, out, tmp_path):
        config = tmp_path / "config.toml"
        config.write_text("[identify]\nplay_order = 2\ndeadzone_order = 1\n")
        result = invoke("identify", small_log, "-c", config, "-o", out / "m.json")
        assert_ok(result)
        document = json.loads((out / "m.json").read_text())
        assert len(document["play"]["weights"]) == 3
        assert len(document["deadzone"]["weights"]) == 3

    def test_flags_override_the_config_file(self, small_log, out, tmp_path):
        config = tmp_path / "config.toml"
        config.write_text("[identify]\nplay_order = 2\n")
        result = invoke("identify", small_log, "-c", config, "--play-order", 4, "-o", out / "m.json")
        assert_ok(result)
        assert len(json.loads((out / "m.json").read_text())["play"]["weights"]) == 5

    def test_config_with_unknown_key(self, small_log, out, tmp_path):
        config = tmp_path / "config.toml"
        config.write_text("[identify]\nplay_ordr = 3\n")
        line = assert_data_error(invoke("identify", small_log, "-c", config, "-o", out / "m.json"))
        assert line.startswith(f"Error: {config}: unknown key 'play_ordr' in [identify] (known: ")
        assert listing(out) == {}

    @pytest.mark.parametrize("text, message", [
        ("epsilon = 2.0", "epsilon must be in (0, 1), got 2.0"),
        ("bandwidth_per_s = 0.0", "bandwidth_per_s must be a finite number > 0 (1/s), got 0.0"),
        ('bandwidth_per_s = "fast"',
         "bandwidth_per_s must be \"none\", \"auto\" or a number of 1/s, got 'fast'"),
    ])
    def test_a_refused_config_value_names_its_file_and_section(self, small_log, out, tmp_path,
                                                               text, message):
        config = tmp_path / "config.toml"
        config.write_text(f"[identify]\n{text}\n")
        assert_data_error(invoke("identify", small_log, "-c", config, "-o", out / "m.json"),
                          f"{config}: [identify] {message}")
        assert listing(out) == {}

    def test_config_with_unknown_section(self, small_log, out, tmp_path):
        config = tmp_path / "config.toml"
        config.write_text("[identfy]\nplay_order = 3\n")
        line = assert_data_error(invoke("identify", small_log, "-c", config, "-o", out / "m.json"))
        assert line.startswith(f"Error: {config}: unknown section [identfy]")

    def test_missing_config_file(self, small_log, out, tmp_path):
        config = tmp_path / "nope.toml"
        assert_data_error(invoke("identify", small_log, "-c", config),
                          f"{config}: no such configuration file")

    def test_json_with_model_on_stdout_is_a_usage_error(self, small_log):
        result = invoke("identify", small_log, "--json", "-o", "-")
        assert_usage_error(result, "--json", "would both write to stdout")

    def test_headerless_dat_with_columns_and_rate(self, openloop_frame, tmp_path, out):
        path = tmp_path / "run.dat"
        frame = openloop_frame.iloc[:3000, [2, 1]]  # displacement, current; no time
        frame.to_csv(path, sep=" ", header=False, index=False)
        result = invoke("identify", path, "--input-column", 1, "--output-column", 0, "--rate", 500,
                        "--input-unit", "A", "--output-unit", "um", "-o", out / "m.json")
        assert_ok(result)
        document = json.loads((out / "m.json").read_text())
        assert document["units"] == {"input": "A", "output": "um"}
        assert document["provenance"]["config"]["log"]["columns"] == {"input": "1", "output": "0"}
        assert document["provenance"]["config"]["log"]["sample_rate_hz"] == pytest.approx(500.0)

    @pytest.mark.parametrize("option", ["--input-unit", "--output-unit"])
    @pytest.mark.parametrize("unit", ["", "  "])
    def test_an_empty_unit_is_a_usage_error_not_the_default(self, small_log, out, option,
                                                             unit):
        # it read as no unit given, and the demo's A (or um) silently applied
        result = invoke("identify", small_log, option, unit, "-o", out / "m.json")
        role = option[2:].split("-")[0]
        assert_usage_error(result, option, f"the {role} unit must be a unit's name")
        assert not (out / "m.json").exists()

    @pytest.mark.parametrize("unit", ["V,x", "A [peak]", "mA)", '"V"', "V#2", "V\t2", " V",
                                      "V;2"])
    def test_a_unit_no_header_can_carry_is_a_usage_error(self, small_log, out, unit):
        # msmatool writes its CSV headers as "name [unit]": such a unit would not read back
        result = invoke("identify", small_log, "--input-unit", unit, "-o", out / "m.json")
        assert_usage_error(result, "--input-unit",
                           f"the input unit {unit!r} cannot stand in a CSV header")
        assert not (out / "m.json").exists()

    def test_constant_input(self, openloop_frame, tmp_path, out):
        frame = openloop_frame.iloc[:3000].copy()
        frame.iloc[:, 1] = 0.5
        path = tmp_path / "constant.csv"
        frame.to_csv(path, index=False)
        result = invoke("identify", path, "-o", out / "m.json")
        assert result.exit_code == 1
        assert result.stdout == ""
        assert "Traceback" not in result.stderr
        assert result.stderr.splitlines()[-1] == (
            "Error: the input is constant: there is no hysteresis to identify"
        )
        assert result.stderr.count("Error: ") == 1
        assert listing(out) == {}

    def test_fewer_samples_than_parameters(self, openloop_frame, tmp_path, out):
        path = tmp_path / "tiny.csv"
        openloop_frame.iloc[:10].to_csv(path, index=False)
        result = invoke("identify", path, "--warmup", 0, "-o", out / "m.json")
        assert result.exit_code == 1
        assert result.stdout == ""
        assert "Traceback" not in result.stderr
        assert result.stderr.splitlines()[-1] == (
            "Error: only 10 samples remain after the 0 s warm-up, fewer than the 14 needed for "
            "13 parameters"
        )
        assert listing(out) == {}
        # a warm-up longer than the log: the message says the seconds given
        result = invoke("identify", path, "--warmup", 100, "-o", out / "m.json")
        assert result.stderr.splitlines()[-1] == (
            "Error: only 0 samples remain after the 100 s warm-up, fewer than the 14 needed for "
            "13 parameters")

    def test_output_folder_missing(self, small_log, tmp_path):
        target = tmp_path / "no" / "such" / "m.json"
        assert_data_error(invoke("identify", small_log, "-o", target, "-q"),
                          f"{target}: the folder {target.parent} does not exist")


# ----------------------------------------------------------------------------- bad logs
def _bad_logs():
    """(id, file name, content or None for a missing file, extra args, expected message tail)."""
    return [
        ("missing", "missing.csv", None, [], "no such file"),
        ("empty", "empty.csv", "", [], "the file is empty"),
        ("header-only", "header.csv", HEADER + "\n", [],
         "the file has a header (line 1) but no data rows"),
        ("non-numeric", "text.csv", small_text(bad={5: (1, "abc")}), [],
         "line 7, column 'current': not a number: 'abc'"),
        ("nan", "nan.csv", small_text(bad={3: (2, "nan")}), [],
         "line 5, column 'displacement': empty or NaN value "
         "(use --nan drop or --nan interpolate to accept it)"),
        ("inf", "inf.csv", small_text(bad={8: (1, "inf")}), [],
         "line 10, column 'current': infinite value "
         "(use --nan drop or --nan interpolate to accept it)"),
        ("non-increasing", "back.csv", small_text(bad={6: (0, "0.01")}), [],
         "line 8, column 'time': time does not increase (0.01 s, then 0.01 s)"),
        ("non-uniform", "jitter.csv", small_text(bad={6: (0, "0.0115")}), [],
         "line 8, column 'time': non-uniform sampling (step 0.0015 s, median 0.002 s); "
         "use --resample to interpolate onto a uniform grid"),
        ("unknown-column", "log.csv", small_text(), ["--input-column", "voltage"],
         "no column 'voltage' for the input (columns: time, current, displacement)"),
        ("index-out-of-range", "run.dat", small_text(header=None, time_column=False),
         ["--input-column", "0", "--output-column", "7", "--rate", "500"],
         "no column 7 for the output (the file has 2 columns, numbered from 0)"),
        ("binary", "garbage.csv", b"time,current\x00\x01\x02garbage", [],
         "not a text table (binary data at byte 12)"),
        # gzip's magic bytes: a log is unpacked first (issue 28), and this one cannot be
        ("corrupt-gzip", "garbage.csv", b"\x1f\x8b\x08\x00\x00\x00\x00\x00\x00\x03garbage", [],
         "not a readable gzip file (Error -3 while decompressing data: invalid block type)"),
        ("headerless-without-input", "run.dat", small_text(header=None, time_column=False),
         ["--output-column", "1", "--rate", "500"],
         "no column 'current' for the input (columns: 0, 1); "
         "the file has no header, so give a 0-based index"),
        ("no-time-no-rate", "run.dat", small_text(header=None, time_column=False),
         ["--input-column", "0", "--output-column", "1"],
         "no 'time' column; name one with --time-column or give the sampling rate with --rate HZ"),
    ]


BAD_LOGS = _bad_logs()


def _make_log(folder: Path, name, content) -> Path:
    path = folder / name
    if content is not None:
        path.write_bytes(content.encode() if isinstance(content, str) else content)
    return path


@pytest.mark.parametrize("case", BAD_LOGS, ids=[case[0] for case in BAD_LOGS])
def test_identify_bad_log(case, tmp_path, out):
    _, name, content, args, expected = case
    log = _make_log(tmp_path, name, content)
    result = invoke("identify", log, *args, "-o", out / "model.json")
    assert_data_error(result, f"{log}: {expected}")
    assert listing(out) == {}  # no model file, no temporary file left behind


@pytest.mark.parametrize("case", BAD_LOGS, ids=[case[0] for case in BAD_LOGS])
def test_identify_bad_log_leaves_existing_model_untouched(case, tmp_path, out):
    _, name, content, args, expected = case
    log = _make_log(tmp_path, name, content)
    existing = out / "model.json"
    existing.write_bytes(b'{"keep": "me"}\n')
    before = listing(out)
    result = invoke("identify", log, *args, "-o", existing)
    assert_data_error(result, f"{log}: {expected}")
    assert listing(out) == before
    assert existing.read_bytes() == b'{"keep": "me"}\n'


def test_identify_bad_log_on_stdin(out):
    result = invoke("identify", "-", "-o", out / "model.json", input="")
    assert_data_error(result, "<stdin>: the file is empty")
    assert listing(out) == {}


def test_identify_nan_accepted_on_request(tmp_path, out):
    log = _make_log(tmp_path, "nan.csv", small_text(rows=600, bad={300: (2, "nan")}))
    result = invoke("identify", log, "--nan", "interpolate", "--play-order", 2,
                    "--deadzone-order", 1, "-o", out / "model.json")
    assert_ok(result)
    assert "Warning: interpolated 1 rows with NaN or infinite values" in result.stderr
    assert (out / "model.json").exists()


def test_identify_non_uniform_resampled_on_request(tmp_path, out):
    log = _make_log(tmp_path, "jitter.csv", small_text(rows=600, bad={6: (0, "0.0115")}))
    result = invoke("identify", log, "--resample", "--play-order", 2, "--deadzone-order", 1,
                    "-o", out / "model.json")
    assert_ok(result)
    assert "Warning: resampled 600 samples onto 600 at a uniform 0.002 s" in result.stderr


# ----------------------------------------------------------------------------- predict
class TestPredict:
    def test_csv_on_stdout(self, model, small_log):
        result = invoke("predict", model["path"], small_log)
        assert_ok(result)
        assert result.stdout.splitlines()[0] == PREDICT_HEADER
        table = read_csv_text(result.stdout)
        log = pd.read_csv(small_log)
        assert len(table) == len(log) == 3000
        np.testing.assert_allclose(table["time"], log.iloc[:, 0], rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(table["input"], log.iloc[:, 1], rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(table["measured"], log.iloc[:, 2], rtol=1e-11)
        np.testing.assert_allclose(table["error"], table["measured"] - table["predicted"],
                                   atol=1e-8)
        # the summary goes to stderr, never into the CSV
        assert f"{small_log} with {model['path']}" in result.stderr
        assert "nrmse" in result.stderr

    def test_predicted_matches_the_model(self, model, small_log):
        result = invoke("predict", model["path"], small_log, "-q")
        assert_ok(result)
        assert result.stderr == ""
        table = read_csv_text(result.stdout)
        expected = read_model(str(model["path"])).model.predict(table["input"].to_numpy())
        np.testing.assert_allclose(table["predicted"], expected, rtol=1e-10)

    def test_json(self, model, small_log):
        result = invoke("predict", model["path"], small_log, "--json")
        assert_ok(result)
        summary = json.loads(result.stdout)
        assert set(summary) == {"columns", "warmup_s", "metrics", "mean_error",
                                "nrmse_without_mean_error_percent", "glitches"}
        assert {"samples", "max_error_percent_of_peak", "max_error_percent_of_range",
                "rms_error", "nrmse_percent", "fit_percent"} <= set(summary["metrics"])
        assert summary["metrics"]["samples"] <= 3000
        assert summary["nrmse_without_mean_error_percent"] <= summary["metrics"]["nrmse_percent"]
        assert summary["glitches"]["count"] == 0
        assert PREDICT_HEADER not in result.stdout

    def test_output_file(self, model, small_log, out):
        result = invoke("predict", model["path"], small_log, "-o", out / "out.csv")
        assert_ok(result)
        assert result.stdout == ""
        text = (out / "out.csv").read_text()
        assert text.splitlines()[0] == PREDICT_HEADER
        assert len(read_csv_text(text)) == 3000
        assert "nrmse" in result.stderr
        assert set(listing(out)) == {"out.csv"}

    def test_json_and_output_file(self, model, small_log, out):
        result = invoke("predict", model["path"], small_log, "--json", "-o", out / "out.csv")
        assert_ok(result)
        assert {"warmup_s", "metrics"} <= set(json.loads(result.stdout))
        assert (out / "out.csv").read_text().splitlines()[0] == PREDICT_HEADER

    def test_json_with_csv_on_stdout_is_a_usage_error(self, model, small_log):
        result = invoke("predict", model["path"], small_log, "--json", "-o", "-")
        assert_usage_error(result, "--json")

    def test_validation_log(self, model):
        result = invoke("predict", model["path"], VALIDATION, "--json")
        assert_ok(result)
        metrics = json.loads(result.stdout)["metrics"]
        assert metrics["samples"] > 0
        assert metrics["fit_percent"] > 80

    def test_warmup_warning_is_printed(self, model):
        result = invoke("predict", model["path"], VALIDATION, "--json")
        assert_ok(result)
        assert "Warning: the input never swings far enough" in result.stderr

    def test_log_from_stdin(self, model, small_log):
        from_file = invoke("predict", model["path"], small_log, "-q")
        from_stdin = invoke("predict", model["path"], "-", "-q", input=small_log.read_text())
        assert_ok(from_stdin)
        assert from_stdin.stdout == from_file.stdout

    def test_wrong_schema(self, model, tmp_path):
        document = dict(model["document"], schema="msmatool.mpim/3")
        path = tmp_path / "future.json"
        path.write_text(json.dumps(document))
        assert_data_error(
            invoke("predict", path, OPENLOOP),
            f"{path}: unsupported schema 'msmatool.mpim/3' "
            f"(this msmatool {__version__} reads msmatool.mpim/1 and msmatool.mpim/2)",
        )

    def test_not_a_model(self, tmp_path):
        path = tmp_path / "other.json"
        path.write_text('{"hello": 1}')
        assert_data_error(invoke("predict", path, OPENLOOP),
                          f"{path}: not an msmatool model file (no 'schema' key)")

    def test_missing_model(self, tmp_path):
        path = tmp_path / "nope.json"
        assert_data_error(invoke("predict", path, OPENLOOP), f"{path}: no such model file")

    def test_edited_model_with_stale_inverse(self, model, tmp_path):
        document = json.loads(json.dumps(model["document"]))
        document["play"]["weights"][0] *= 1.5
        path = tmp_path / "edited.json"
        path.write_text(json.dumps(document))
        line = assert_data_error(invoke("predict", path, OPENLOOP))
        assert line.startswith(f"Error: {path}: 'inverse.")
        assert "does not match the analytic inverse" in line

    def test_unit_mismatch(self, model, openloop_frame, tmp_path):
        path = tmp_path / "milliamps.csv"
        frame = openloop_frame.iloc[:500].copy()
        frame.columns = ["time [s]", "current [mA]", "displacement [um]"]
        frame.to_csv(path, index=False)
        assert_data_error(invoke("predict", model["path"], path),
                          f"{path}: the input is in mA but the model's input is in A")

    @pytest.mark.parametrize("case", [c for c in BAD_LOGS if c[0] in ("nan", "non-uniform",
                                                                      "binary", "missing")],
                             ids=lambda case: case[0])
    def test_bad_log_leaves_existing_output_untouched(self, model, case, tmp_path, out):
        _, name, content, args, expected = case
        log = _make_log(tmp_path, name, content)
        existing = out / "out.csv"
        existing.write_text("time,input,measured,predicted,error\n1,2,3,4,5\n")
        before = listing(out)
        result = invoke("predict", model["path"], log, *args, "-o", existing)
        assert_data_error(result, f"{log}: {expected}")
        assert listing(out) == before


# ----------------------------------------------------------------------------- compensate
class TestCompensate:
    def test_csv_on_stdout(self, model):
        result = invoke("compensate", model["path"], TRAJECTORY)
        assert_ok(result)
        assert result.stdout.splitlines()[0] == "time [s],desired [um],input [A]"
        table = read_csv_text(result.stdout)
        trajectory = pd.read_csv(TRAJECTORY)
        assert len(table) == len(trajectory) == 5000
        np.testing.assert_allclose(table["desired"], trajectory.iloc[:, 1], rtol=1e-11)
        assert np.all(np.isfinite(table["input"]))
        assert "compensated 5000 samples" in result.stderr

    def test_current_drives_the_model_onto_the_trajectory(self, model):
        result = invoke("compensate", model["path"], TRAJECTORY, "-q")
        assert_ok(result)
        assert result.stderr == ""
        table = read_csv_text(result.stdout)
        predicted = read_model(str(model["path"])).model.predict(table["input"].to_numpy())
        spread = np.ptp(table["desired"])
        # the CSV holds 12 significant digits
        assert np.max(np.abs(predicted - table["desired"])) < 1e-7 * spread

    def test_check(self, model):
        result = invoke("compensate", model["path"], TRAJECTORY, "--check")
        assert_ok(result)
        assert result.stdout.splitlines()[0] == "time [s],desired [um],input [A],round_trip_error [um]"
        table = read_csv_text(result.stdout)
        spread = np.ptp(table["desired"])
        assert spread > 0
        assert np.all(np.abs(table["round_trip_error"]) < 1e-9 * spread)
        assert "max round-trip error" in result.stderr

    def test_from_stdin(self, model):
        from_file = invoke("compensate", model["path"], TRAJECTORY, "-q")
        result = invoke("compensate", model["path"], "-", "-q", input=TRAJECTORY.read_text())
        assert_ok(result)
        assert result.stdout.splitlines()[0] == "time [s],desired [um],input [A]"
        assert result.stdout == from_file.stdout

    def test_output_file(self, model, out):
        result = invoke("compensate", model["path"], TRAJECTORY, "-o", out / "c.csv")
        assert_ok(result)
        assert result.stdout == ""
        assert (out / "c.csv").read_text().splitlines()[0] == "time [s],desired [um],input [A]"

    def test_desired_column_and_rate(self, model, tmp_path):
        path = tmp_path / "traj.csv"
        path.write_text("desired [um]\n250\n260\n270\n260\n")
        result = invoke("compensate", model["path"], path, "--rate", 100, "-q")
        assert_ok(result)
        table = read_csv_text(result.stdout)
        np.testing.assert_allclose(table["time"], [0, 0.01, 0.02, 0.03])
        np.testing.assert_allclose(table["desired"], [250, 260, 270, 260])

    def test_bad_trajectory(self, model, tmp_path, out):
        path = tmp_path / "traj.csv"
        path.write_text("time [s],displacement [um]\n0,250\n0.002,nan\n0.004,270\n")
        result = invoke("compensate", model["path"], path, "-o", out / "c.csv")
        assert_data_error(
            result,
            f"{path}: line 3, column 'displacement': empty or NaN value "
            "(use --nan drop or --nan interpolate to accept it)",
        )
        assert listing(out) == {}

    def test_wrong_schema(self, model, tmp_path):
        document = dict(model["document"], schema="msmatool.mpim/0")
        path = tmp_path / "old.json"
        path.write_text(json.dumps(document))
        line = assert_data_error(invoke("compensate", path, TRAJECTORY))
        assert "unsupported schema 'msmatool.mpim/0'" in line


# ----------------------------------------------------------------------------- demo
@pytest.fixture(scope="module")
def demo_run(workdir):
    folder = workdir / "demo-out"
    return folder, invoke("demo", "-o", folder)


class TestDemo:
    def test_files_and_summary(self, demo_run):
        folder, result = demo_run
        assert_ok(result)
        for name in ("model.json", "validation.csv", "compensated.csv", "report.html"):
            assert (folder / name).is_file(), name
        page = (folder / "report.html").read_text()
        assert page.count("<img ") >= 11 and "<table" in page
        assert json.loads((folder / "model.json").read_text())["schema"] == SCHEMA
        assert read_model(str(folder / "model.json")).model.is_invertible()
        assert (folder / "validation.csv").read_text().splitlines()[0] == PREDICT_HEADER
        assert (folder / "compensated.csv").read_text().splitlines()[0].startswith(
            "time [s],desired [um],input [A]"
        )
        assert "identification (msma_openloop.csv)" in result.stdout
        assert "validation (msma_validation.csv)" in result.stdout
        assert "adaptive control, scenario 1 (steps)" in result.stdout
        assert f"wrote {folder / 'model.json'}" in result.stdout
        # progress stays on stderr
        assert "demo:" not in result.stdout
        assert "demo:" in result.stderr

    def test_json(self, tmp_path):
        folder = tmp_path / "demo"
        result = invoke("demo", "-o", folder, "--json", "-q")
        assert_ok(result)
        summary = json.loads(result.stdout)
        assert set(summary) == {"dynamics", "identification", "validation", "compensation",
                                "control", "files", "warnings", "family"}
        assert set(summary["files"]) == {"model", "validation", "compensation", "run_steps",
                                         "run_sines", "run_sines_no_adapt", "family",
                                         "run_sines_family", "run_sines_family_no_adapt",
                                         "report"}
        for path in summary["files"].values():
            assert Path(path).is_file()
        # its runs gzipped: the folder was 80 MB of CSVs (issue 28)
        assert {name for name, path in summary["files"].items() if path.endswith(".csv.gz")} \
            == {name for name in summary["files"] if name.startswith("run_")}
        assert sum(path.stat().st_size for path in folder.iterdir()) <= 30_000_000
        assert summary["identification"]["fit_percent"] > 80
        assert summary["validation"]["samples"] > 0
        assert (summary["compensation"]["rms_tracking_error_um"]
                < summary["compensation"]["linear_drive_rms_error_um"])
        control = summary["control"]
        assert control["steps"]["steady_state_band"] <= 2.0
        assert control["sines"]["rms_heating"] <= 0.5 * control["sines_no_adapt"]["rms_heating"]
        # the family knows the temperature: as good as the single model at room temperature
        # (where both are a model of the 22 C actuator), better once it heats, and under 1 %
        # nrmse on the 45 C log between its knots
        family = summary["family"]
        assert read_model(summary["files"]["family"]).model.temperatures_c.tolist() == \
            family["knots_c"] == [22.0, 37.0, 52.0]
        assert family["validation"]["nrmse_percent"] < 1.0
        for adapt in ("", "_no_adapt"):
            ours, single = control[f"sines_family{adapt}"], control[f"sines{adapt}"]
            assert ours["rms_room"] <= 1.02 * single["rms_room"]
            for phase in ("rms_heating", "rms_cooling"):
                assert ours[phase] < 0.95 * single[phase]

    def test_out_is_a_file(self, tmp_path):
        path = tmp_path / "taken"
        path.write_text("x")
        assert_data_error(invoke("demo", "-o", path), f"{path}: exists and is not a folder")
        assert path.read_text() == "x"


def test_version():
    result = invoke("--version")
    assert_ok(result)
    assert result.stdout == f"msmatool {__version__}\n"


@pytest.mark.parametrize("arguments", [["identify", "--help"], ["batch", "--help"],
                                       ["batch", "identify", "--help"], ["--help"],
                                       ["nonsense"], ["--version"]])
def test_the_console_script_builds_the_named_command_only_and_answers_alike(arguments):
    """``msmatool`` (cli.run) builds only the command its arguments name: what it prints, and
    its exit code, are the whole app's."""
    import os
    import subprocess
    import sys

    from typer.testing import CliRunner

    from msmatool.cli import app

    environment = {**os.environ, "COLUMNS": "100", "TERM": "dumb", "NO_COLOR": "1"}
    done = subprocess.run([sys.executable, "-m", "msmatool", *arguments], capture_output=True,
                          text=True, env=environment, timeout=120)
    whole = CliRunner().invoke(app, arguments, env={"COLUMNS": "100", "TERM": "dumb",
                                                    "NO_COLOR": "1"})
    assert done.returncode == whole.exit_code
    assert done.stdout == whole.stdout
    assert done.stderr == whole.stderr


def test_every_bracket_in_help_is_escaped_so_rich_shows_it():
    # rich reads an unescaped "[tune]" or "[default: x]" as a markup tag and drops it from the
    # screen; help texts write "\\[" (the test also draws one, to see the bracket on it)
    import re

    import typer.main

    from msmatool.cli import app

    def commands(command, path):
        yield path, command
        for name, sub in getattr(command, "commands", {}).items():
            yield from commands(sub, f"{path} {name}")

    unescaped = [
        f"{path} {name}: {text}"
        for path, command in commands(typer.main.get_command(app), "msmatool")
        for name, text in [("(help)", command.help or "")]
        + [(param.name, getattr(param, "help", None) or "") for param in command.params]
        if re.search(r"(?<!\\)\[", text)]
    assert unescaped == []
    drawn = invoke("tune", "--help")
    assert_ok(drawn)
    assert "tuned [controller]" in " ".join(re.sub("[│]", " ", drawn.stdout).split())


def test_command_help_flows_in_paragraphs_not_in_the_docstrings_lines():
    # rich keeps a docstring's line breaks: "--help" broke its descriptions mid-sentence
    from msmatool.cli import app, batch_app
    from msmatool.cli.help_screens import flowing

    assert flowing("One\n    line.\n\n    Two\n    more.") == "One line.\n\nTwo more."
    for info in app.registered_commands + batch_app.registered_commands:
        assert info.help and all("\n" not in paragraph for paragraph in info.help.split("\n\n"))
