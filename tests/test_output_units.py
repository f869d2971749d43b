"""The CSVs msmatool writes carry their columns' units in the header, so that an output read
back as a log (a prediction re-identified, a compensation checked, a run replayed) is in the
model's units, never in the defaults (A, um)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from msmatool.workflows.demo import demo_data_path
from msmatool.errors import DataError
from msmatool.formats.logs import is_header_unit, read_table
from msmatool.formats.tables import csv_text, header_row
from msmatool.units import input_quantity, same_unit

from .cli_helpers import assert_data_error, assert_ok, assert_usage_error, invoke

#: the volt log's columns, and those of a prediction read back as a log
DRIVE = ["--input-column", "drive", "--output-column", "stroke"]
PREDICTED = ["--input-column", "input", "--output-column", "predicted"]


def header(path: Path) -> str:
    """The first line that is not a comment."""
    return next(line for line in path.read_text().splitlines() if not line.startswith("#"))


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("units")


@pytest.fixture(scope="module")
def volt_log(folder) -> Path:
    """The demo log's first 4000 rows as a stage driven in V whose stroke is logged in nm."""
    frame = pd.read_csv(demo_data_path("msma_openloop.csv")).iloc[:4000]
    frame.columns = ["time [s]", "drive [V]", "stroke [nm]"]
    path = folder / "stage.csv"
    frame.to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def volt_model(folder, volt_log) -> Path:
    path = folder / "stage.json"
    assert_ok(invoke("identify", volt_log, *DRIVE, "-o", path,
                     "--quiet"))
    assert json.loads(path.read_text())["units"] == {"input": "V", "output": "nm"}
    return path


@pytest.fixture(scope="module")
def prediction(folder, volt_model, volt_log) -> Path:
    path = folder / "prediction.csv"
    assert_ok(invoke("predict", volt_model, volt_log, *DRIVE,
                     "-o", path, "--quiet"))
    return path


@pytest.fixture(scope="module")
def run(folder, volt_model) -> Path:
    path = folder / "run.csv"
    assert_ok(invoke("simulate", "-m", volt_model, "--bandwidth-per-s", 300, "--scenario",
                     "steps", "--duration", 0.3, "-o", path, "--quiet"))
    return path


def test_predict_writes_the_model_units(prediction):
    assert header(prediction) == ("time [s],input [V],measured [nm],predicted [nm],"
                                  "error [nm]")


def test_predict_on_stdout_writes_them_too(volt_model, volt_log, prediction):
    result = invoke("predict", volt_model, volt_log, *DRIVE,
                    "--quiet")
    assert_ok(result)
    assert result.stdout == prediction.read_text()


def test_a_prediction_re_identified_is_in_the_model_units(folder, prediction):
    # before, the header had no units and the model came out in A and um
    path = folder / "again.json"
    assert_ok(invoke("identify", prediction, *PREDICTED,
                     "-o", path, "--quiet"))
    assert json.loads(path.read_text())["units"] == {"input": "V", "output": "nm"}


def test_a_prediction_read_back_refuses_another_unit(folder, prediction):
    path = folder / "never.json"
    assert_usage_error(  # a usage error (exit 2) since issue 28
        invoke("identify", prediction, *PREDICTED,
               "--input-unit", "A", "-o", path), "Invalid value for --input-unit:",
        f"{prediction}: column 'input' is in V by its header, but the input unit given is A")
    assert not path.exists()


def test_compensate_writes_the_model_units(folder, volt_model, prediction):
    path = folder / "compensated.csv"
    assert_ok(invoke("compensate", volt_model, prediction, "--output-column", "measured", "--check",
                     "-o", path, "--quiet"))
    assert header(path) == "time [s],desired [nm],input [V],round_trip_error [nm]"
    table = read_table(str(path))
    assert table.units == ("s", "nm", "V", "nm")


def test_compensate_refuses_a_trajectory_in_other_units(folder, volt_model):
    trajectory = folder / "microns.csv"
    trajectory.write_text("time [s],desired [um]\n0,1\n0.01,2\n0.02,3\n")
    assert_data_error(invoke("compensate", volt_model, trajectory, "-o", folder / "x.csv"),
                      f"{trajectory}: the output is in um but the model's output is in nm")
    assert not (folder / "x.csv").exists()


def test_a_run_records_its_units(run):
    names = header(run).split(",")
    assert names[:13] == ["time [s]", "reference [nm]", "desired [nm]", "position [nm]",
                          "position_true [nm]", "input [V]", "u [nm]", "e_F [nm]",
                          "sigma_hat [nm]", "lambda_hat [1/s]", "b_L [nm/s]", "b_U [nm/s]",
                          "temperature [C]"]
    # the weight estimates: p_hat in output per input unit, w_hat dimensionless (design §2)
    weights = names[13:]
    assert weights[0] == "p_hat_0 [nm/V]" and weights[-1].startswith("w_hat_")
    assert all(name.endswith(" [nm/V]") for name in weights if name.startswith("p_hat_"))
    assert all(name.endswith(" [1]") for name in weights if name.startswith("w_hat_"))


def test_a_run_replays_to_the_bit_with_its_units(folder, run, volt_model):
    path = folder / "replayed.csv"
    result = invoke("replay", run, "-m", volt_model, "-o", path, "--json", "--quiet")
    assert_ok(result)
    assert json.loads(result.stdout)["metrics"]["max_abs_input_difference"] == 0.0
    names = header(path).split(",")
    assert names[-2:] == ["recorded_input [V]", "input_difference [V]"]


def test_replay_refuses_a_run_whose_input_is_in_other_units(folder, run, volt_model):
    relabelled = folder / "run_in_amperes.csv"
    relabelled.write_text(run.read_text().replace("input [V]", "input [A]", 1))
    assert_data_error(invoke("replay", relabelled, "-m", volt_model),
                      f"{relabelled}: the input is in A but the model's input is in V")


def test_the_open_loop_log_reads_back_in_its_units(folder, volt_model):
    path = folder / "openloop.csv"
    assert_ok(invoke("simulate", "--open-loop", "--plant", volt_model, "--bandwidth-per-s", 300,
                     "--temperature", 22, "--duration", 2, "-o", path, "--quiet"))
    table = read_table(str(path))
    assert dict(zip(table.names, table.units)) == {
        "time": "s", "current": "V", "displacement": "nm", "temperature": "C"}


@pytest.mark.parametrize("unit", ["V", "um", "µm", "1/s", "um/s", "deg C", "%"])
def test_units_a_header_carries(unit):
    assert is_header_unit(unit)
    text = csv_text({"time": np.array([0.0, 1.0]), "x": np.array([1.0, 2.0])},
                    units={"time": "s", "x": unit})
    assert read_table("-", io.BytesIO(text.encode())).units == ("s", unit)


@pytest.mark.parametrize("unit", ["", "V,x", "A [peak]", "mA)", "(mA", '"V"', "V#2", "V\n",
                                  " V", "V ", "V;2"])
def test_units_a_header_cannot_carry(unit):
    assert not is_header_unit(unit)


def test_the_header_writer_refuses_such_a_unit():
    with pytest.raises(DataError) as caught:
        header_row(["input"], {"input": "A,rms"})
    assert str(caught.value) == ("the unit 'A,rms' of column 'input' cannot be written in a CSV "
                                 "header (a bracket, parenthesis, comma, semicolon, quote, '#', "
                                 "'/*', '*/' or control character)")


def test_a_model_file_with_such_a_unit_is_one_error_and_nothing_written(folder, volt_model,
                                                                        volt_log):
    document = json.loads(volt_model.read_text())
    document["units"]["input"] = "V,peak"
    edited = folder / "edited.json"
    edited.write_text(json.dumps(document))
    bare = folder / "stage_without_units.csv"  # a header unit V would be refused first
    lines = volt_log.read_text().splitlines(keepends=True)
    bare.write_text("time,drive,stroke\n" + "".join(lines[1:]))
    written = folder / "edited_prediction.csv"
    for output in (written, "-"):
        # refused where the model is read (issue 28), as a log's header is
        assert_data_error(
            invoke("predict", edited, bare, *DRIVE,
                   "-o", output, "--quiet"),
            f"{edited}: the input unit 'V,peak' is not a unit's text (a unit has no bracket, "
            "parenthesis, comma, semicolon, quote, '#', '/*', '*/' or control character, and "
            "no space at its ends)")
    assert not written.exists()


def test_columns_without_a_unit_stay_bare():
    assert header_row(["time", "p_hat_0"], {"time": "s"}) == "time [s],p_hat_0\n"
    assert header_row(["a", "b"]) == "a,b\n"


def test_the_summaries_give_their_numbers_units(volt_model, volt_log, run):
    predicted = invoke("predict", volt_model, volt_log, *DRIVE,
                       "-o", "/dev/null")
    assert_ok(predicted)
    rms = [line.split() for line in predicted.stderr.splitlines() if "rms error" in line]
    assert len(rms) == 1 and rms[0][-1] == "nm", predicted.stderr
    replayed = invoke("replay", run, "-m", volt_model)
    assert_ok(replayed)
    lines = {line.split()[0]: line.split()[1:] for line in replayed.stderr.splitlines()
             if line.startswith("  ")}
    assert lines["rms_tracking_error"][-1] == "nm"
    assert lines["max_abs_tracking_error"][-1] == "nm"
    assert lines["max_abs_input_difference"] == ["0", "V"]
    assert lines["saturation_fraction"][1:] == ["%", "of", "the", "steps", "at", "an", "input",
                                                "limit"]


@pytest.mark.parametrize("unit, quantity", [
    ("A", "current"), ("mA", "current"), ("µA", "current"), ("V", "voltage"),
    ("kV", "voltage"), ("mV", "voltage"), ("%", "input"), ("counts", "input"), (None, "input"),
    ("MVA", "input"), ("", "input")])
def test_what_an_input_unit_names(unit, quantity):
    assert input_quantity(unit) == quantity


def test_a_stage_in_volts_is_said_to_be_driven_by_a_voltage(folder, volt_model, prediction, run):
    compensated = invoke("compensate", volt_model, prediction, "--output-column", "measured",
                         "-o", folder / "words.csv")
    assert_ok(compensated)
    assert "compensated 4000 samples: voltage " in compensated.stderr
    assert_ok(invoke("export-c", volt_model, "-o", folder / "c", "-q"))
    header_text = (folder / "c" / "msma_model.h").read_text()
    assert " * Units: voltage (the functions' `current`) in V, displacement in nm," in header_text
    page = folder / "page.md"
    assert_ok(invoke("report", volt_model, run, "--format", "md", "-o", page, "-q"))
    text = page.read_text()
    assert "commanded voltage i with the saturation limits" in text
    assert "commanded current" not in text


def test_an_msma_header_still_says_current(folder):
    from msmatool.codegen.c import _input_words

    assert _input_words("A") == "current"


def test_a_run_alone_is_reported_in_the_units_of_its_header(folder, run):
    # its model is not given: the limits are unknown, but the header still says V and nm
    result = invoke("report", run, "--format", "json", "-q")
    assert_ok(result)
    page = json.loads(result.stdout)
    current = next(figure["caption"] for figure in page["figures"]
                   if figure["key"].startswith("current-"))
    assert current.startswith("Run run.csv: commanded voltage i with the saturation limits ")
    assert "V (dashed; the limits the run recorded)" in current
    tracking = next(table["caption"] for table in page["tables"] if table["key"] == "tracking")
    assert "e_T = position − desired in nm" in tracking


def test_a_band_derived_from_the_model_is_shown_rounded(folder, volt_model):
    # the band of a model's own range is a long decimal (0.247117 um): captions show 3 digits
    steps = folder / "steps.csv"
    assert_ok(invoke("simulate", "-m", volt_model, "--bandwidth-per-s", 300, "--scenario",
                     "steps", "-o", steps, "-q"))
    result = invoke("report", volt_model, steps, "--format", "json", "-q")
    assert_ok(result)
    caption = next(figure["caption"] for figure in json.loads(result.stdout)["figures"]
                   if figure["key"].startswith("steps-"))
    import re

    bands = re.findall(r"±([0-9.e+-]+) nm band", caption)
    assert bands and all(len(band.replace(".", "").lstrip("0")) <= 4 for band in bands), caption


@pytest.mark.parametrize("band, text", [(0.247117, "0.2471"), (0.2475, "0.2475"),
                                        (12345.6, "12350"), (2.0, "2"), (1.5e-7, "1.5e-07")])
def test_how_a_band_is_shown(band, text):
    from msmatool.report.figures import band_text

    assert band_text(band) == text


def test_a_header_unit_no_output_could_carry_is_refused_where_it_is_read(folder, volt_log):
    # it went into the model file, and every CSV written from that model failed later
    quoted = folder / "quoted.csv"
    lines = volt_log.read_text().splitlines(keepends=True)
    quoted.write_text('time [s],drive [V],"stroke [nm, filtered]"\n' + "".join(lines[1:]))
    model = folder / "never_written.json"
    assert_data_error(
        invoke("identify", quoted, *DRIVE, "-o", model),
        f"{quoted}: column 'stroke': its unit 'nm, filtered' cannot stand in the CSV headers "
        "msmatool writes (a bracket, parenthesis, comma, semicolon, quote, '#', '/*', '*/' or "
        "control character): rename it in the header")
    assert not model.exists()


def test_a_model_with_such_a_unit_is_refused_where_it_is_read(folder, volt_model):
    # (an edited or older model file): before issue 28 it simulated, and only the run's CSV
    # failed; a model file's units now pass the rule of a log header's
    document = json.loads(volt_model.read_text())
    document["units"]["output"] = "nm, filtered"
    edited = folder / "edited_output.json"
    edited.write_text(json.dumps(document))
    for command in (["simulate", "-m", edited, "--bandwidth-per-s", 300, "--duration", 0.2],
                    ["simulate", "--open-loop", "--plant", edited, "--bandwidth-per-s", 300,
                     "--temperature", 22, "--duration", 1]):
        written = folder / "edited_run.csv"
        line = assert_data_error(invoke(*command, "-o", written, "-q"))
        assert "the output unit 'nm, filtered' is not a unit's text" in line
        assert not written.exists()


@pytest.mark.parametrize("first, second", [("um", "µm"), ("µm", "μm"), ("um", "micron"),
                                           ("V", "volts"), ("uA", "µA")])
def test_spellings_of_one_unit_are_one_unit(first, second):
    assert same_unit(first, second) and same_unit(second, first)


@pytest.mark.parametrize("first, second", [("um", "mm"), ("V", "mV"), ("um", "UM"),
                                           ("A", "V")])
def test_other_units_are_other_units(first, second):
    assert not same_unit(first, second)


def test_a_run_in_micro_signs_replays_with_a_model_in_um(folder, volt_log):
    # a lab log written with µm identifies a model in µm; its runs replay with a um model
    micro = folder / "micro.csv"
    lines = volt_log.read_text().splitlines(keepends=True)
    micro.write_text("time [s],drive [V],stroke [µm]\n" + "".join(lines[1:]))
    micro_model, plain_model = folder / "micro.json", folder / "plain.json"
    assert_ok(invoke("identify", micro, *DRIVE, "-o",
                     micro_model, "-q"))
    assert json.loads(micro_model.read_text())["units"]["output"] == "µm"
    document = json.loads(micro_model.read_text())
    document["units"]["output"] = "um"
    plain_model.write_text(json.dumps(document))
    run = folder / "micro_run.csv"
    assert_ok(invoke("simulate", "-m", micro_model, "--bandwidth-per-s", 300, "--duration", 0.2,
                     "-o", run, "-q"))
    assert "position [µm]" in header(run)
    result = invoke("replay", run, "-m", plain_model, "--json", "-q")
    assert_ok(result)


def test_report_refuses_a_plant_in_other_units_than_a_run(folder, run):
    # a run driven in V judged against the synthetic MSMA actuator's +-2 A
    assert_data_error(invoke("report", run, "--plant", "synthetic", "--format", "json"),
                      f"{run}: the input is in V but the input of the plant synthetic is in A")
