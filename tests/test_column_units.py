"""A log's units are never guessed silently (issue 28).

A column's header unit comes first, then a unit at the end of its name (``t_ms``, ``U_V``,
``disp_um``), then the unit given for its role, then the default; a header or name unit and a
given one that differ are a usage error; and every command that reads a log says each
column's unit and where it came from."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pandas as pd
import pytest

from msmatool.errors import UsageError
from msmatool.formats.logs import ColumnUnit, extract_signals, name_suffix_unit, read_table
from msmatool.workflows.demo import demo_data_path

from .cli_helpers import assert_ok, assert_usage_error, invoke


def table(text: str):
    return read_table("-", io.BytesIO(text.encode()))


@pytest.mark.parametrize("name, role, unit", [
    ("t_ms", "time", "ms"), ("time_s", "time", "s"), ("t_us", "time", "us"),
    ("t_µs", "time", "µs"), ("clock_min", "time", "min"), ("U_V", "input", "V"),
    ("drive_mV", "input", "mV"), ("coil_mA", "input", "mA"), ("I_A", "input", "A"),
    ("disp_um", "output", "um"), ("x_mm", "output", "mm"), ("stroke_nm", "output", "nm"),
    ("ref_µm", "reference", "µm"), ("want_um", "desired", "um"),
    # not a unit of the role's quantity, or not a unit at all: part of the name
    ("pos_x", "output", None), ("t_MS", "time", None), ("U_V", "output", None),
    ("disp_um", "input", None), ("t_ms", "input", None), ("_ms", "time", None),
    ("ms", "time", None), ("temp_C", "temperature", None), ("a__V", "input", "V"),
])
def test_a_unit_at_the_end_of_a_name(name, role, unit):
    assert name_suffix_unit(name, role) == unit


def test_a_time_in_ms_by_its_name_is_converted_to_seconds():
    signals = extract_signals(table("t_ms,U_V,pos_x\n0,0,1\n2,1,2\n4,0,1\n"),
                              {"input": "U_V", "output": "pos_x"}, time="t_ms")
    assert signals.time.tolist() == [0.0, 0.002, 0.004]
    assert signals.units == {"input": "V", "output": None}
    assert signals.column_units == {"time": ColumnUnit("ms", "name"),
                                    "input": ColumnUnit("V", "name"),
                                    "output": ColumnUnit(None, "none")}


def test_the_header_unit_comes_before_the_name_and_the_option_fills_the_rest():
    signals = extract_signals(table("t_ms [s],U_V (mV),disp\n0,0,1\n1,1,2\n2,0,1\n"),
                              {"input": "U_V", "output": "disp"}, time="t_ms",
                              units={"output": "nm"})
    assert signals.time.tolist() == [0.0, 1.0, 2.0]
    assert signals.column_units == {"time": ColumnUnit("s", "header"),
                                    "input": ColumnUnit("mV", "header"),
                                    "output": ColumnUnit("nm", "option")}


def test_a_time_unit_given_converts_a_plain_time_column():
    signals = extract_signals(table("time,current,displacement\n0,0,1\n5,1,2\n10,0,1\n"),
                              {"input": "current", "output": "displacement"},
                              units={"time": "ms"})
    assert signals.time.tolist() == [0.0, 0.005, 0.01]
    assert signals.column_units["time"] == ColumnUnit("ms", "option")
    # the same unit spelled otherwise agrees with the name
    again = extract_signals(table("t_s,current,displacement\n0,0,1\n1,1,2\n2,0,1\n"),
                            {"input": "current", "output": "displacement"}, time="t_s",
                            units={"time": "sec"})
    assert again.column_units["time"] == ColumnUnit("s", "name")


@pytest.mark.parametrize("header, units, message", [
    ("t_ms,current,displacement", {"time": "s"},
     "column 't_ms' is in ms by its name, but the time unit given is s"),
    ("t,U_V,displacement", {"input": "A"},
     "column 'U_V' is in V by its name, but the input unit given is A"),
    ("t,current [mA],displacement", {"input": "A"},
     "column 'current' is in mA by its header, but the input unit given is A"),
    ("t,current,disp_um", {"output": "nm"},
     "column 'disp_um' is in um by its name, but the output unit given is nm"),
])
def test_a_unit_given_against_the_header_or_the_name_is_a_usage_error(header, units, message):
    roles = {"input": header.split(",")[1].split(" ")[0], "output": header.split(",")[2]}
    with pytest.raises(UsageError) as caught:
        extract_signals(table(f"{header}\n0,0,1\n1,1,2\n2,0,1\n"), roles,
                        time=header.split(",")[0], units=units)
    assert str(caught.value) == f"<stdin>: {message}"
    assert caught.value.setting == f"{next(iter(units))}_unit"


def test_a_time_unit_with_a_rate_is_a_usage_error():
    from msmatool.workflows.inputs import LogSpec

    with pytest.raises(UsageError) as caught:
        LogSpec("log.csv", {"input": "a"}, rate_hz=1000.0, units={"time": "ms"})
    assert str(caught.value) == ("a time unit is a time column's, but this log's time comes "
                                 "from the sampling rate")
    with pytest.raises(UsageError) as caught:
        LogSpec("log.csv", {"input": "a"}, units={"time": "h"})
    assert str(caught.value) == "unknown time unit 'h' (known: s, ms, us, ns, min)"


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict:
    """The demo log's first 6000 rows (12 s at 500 Hz) with its time in ms and in s, its input
    named U_V (in V by its name) and its output named without a unit."""
    folder = tmp_path_factory.mktemp("column_units")
    frame = pd.read_csv(demo_data_path("msma_openloop.csv")).iloc[:6000]
    paths = {}
    for unit, scale in (("ms", 1e3), ("s", 1.0)):
        named = pd.DataFrame({f"t_{unit}": frame["time [s]"] * scale,
                              "U_V": frame["current [A]"],
                              "displacement": frame["displacement [um]"]})
        paths[unit] = folder / f"log_{unit}.csv"
        named.to_csv(paths[unit], index=False)
    paths["model"] = folder / "model.json"
    assert_ok(invoke("identify", paths["s"], "--time", "t_s", "--input", "U_V",
                     "-o", paths["model"], "-q"))
    return paths


def columns_line(result) -> str:
    lines = [line for line in result.stderr.splitlines() if line.startswith("columns")]
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_identify_says_and_records_the_units_it_read(logs):
    result = invoke("identify", logs["ms"], "--time", "t_ms", "--input", "U_V", "--json")
    assert_ok(result)
    assert columns_line(result) == ("columns: time t_ms [ms → s, from the name], input U_V "
                                    "[V, from the name], output displacement [um, default]")
    assert json.loads(result.stdout)["columns"] == {
        "time": {"column": "t_ms", "unit": "ms", "from": "name"},
        "input": {"column": "U_V", "unit": "V", "from": "name"},
        "output": {"column": "displacement", "unit": "um", "from": "default"}}
    # the model is in the units read: V by the name, before issue 28 A
    assert json.loads(Path(logs["model"]).read_text())["units"] == {"input": "V",
                                                                     "output": "um"}


def test_a_log_in_ms_keeps_one_second_of_warm_up(logs):
    # before, t_ms was read as seconds: --warmup 1 kept all but one sample (8 false glitches
    # on the README's piezo log); now its metrics are those of the same log in seconds
    metrics = {}
    for unit in ("ms", "s"):
        result = invoke("predict", logs["model"], logs[unit], "--time", f"t_{unit}", "--input",
                        "U_V", "--warmup", "1", "--json", "-o", "/dev/null")
        assert_ok(result)
        metrics[unit] = json.loads(result.stdout)
    assert metrics["ms"]["metrics"]["samples"] == 6000 - 500
    assert metrics["ms"]["warmup_s"] == 1.0
    assert metrics["ms"]["metrics"] == metrics["s"]["metrics"]
    assert metrics["ms"]["glitches"] == metrics["s"]["glitches"]
    assert metrics["ms"]["columns"]["output"] == {"column": "displacement", "unit": "um",
                                                  "from": "model"}
    assert metrics["s"]["columns"]["time"] == {"column": "t_s", "unit": "s", "from": "name"}


def test_predict_says_the_units_it_read(logs):
    result = invoke("predict", logs["model"], logs["ms"], "--time", "t_ms", "--input", "U_V",
                    "-o", "/dev/null")
    assert_ok(result)
    assert columns_line(result) == ("columns: time t_ms [ms → s, from the name], input U_V "
                                    "[V, from the name], output displacement [um, the model's]")


def test_a_name_unit_against_the_option_is_refused_by_the_cli(logs):
    assert_usage_error(
        invoke("identify", logs["ms"], "--time", "t_ms", "--input", "U_V", "--input-unit", "A"),
        "Invalid value for --input-unit:",
        f"{logs['ms']}: column 'U_V' is in V by its name, but the input unit given is A")


def test_a_log_with_header_units_reads_as_before():
    log = demo_data_path("msma_openloop.csv")
    result = invoke("identify", log, "--json")
    assert_ok(result)
    assert columns_line(result) == (
        "columns: time time [s, from the header], input current [A, from the header], "
        "output displacement [um, from the header]")
    assert json.loads(result.stdout)["fit"]["samples"] > 0


def test_a_log_without_units_takes_the_defaults(tmp_path):
    frame = pd.read_csv(demo_data_path("msma_openloop.csv")).iloc[:3000]
    frame.columns = ["time", "current", "displacement"]
    path = tmp_path / "bare.csv"
    frame.to_csv(path, index=False)
    model = tmp_path / "bare.json"
    result = invoke("identify", path, "-o", model)
    assert_ok(result)
    assert columns_line(result) == ("columns: time time [s, default], input current [A, "
                                    "default], output displacement [um, default]")
    assert json.loads(model.read_text())["units"] == {"input": "A", "output": "um"}


def test_a_time_unit_option_of_the_log_options_is_read():
    # LogOptions.time_unit: the CLI's --time-unit (the option itself comes with the renames)
    from msmatool.workflows.identify import LogOptions

    spec = LogOptions(time_unit="ms").spec("log.csv", {"nan": "error", "resample": False})
    assert spec.units["time"] == "ms"
    assert "time" not in LogOptions().spec("log.csv", {"nan": "error",
                                                       "resample": False}).units


def test_a_rate_made_time_is_said_so():
    signals = extract_signals(table("a,b\n0,1\n1,2\n0,1\n"), {"input": "a", "output": "b"},
                              rate_hz=1000.0)
    columns = signals.columns()
    assert columns.line() == ("columns: time from the sampling rate 1000 Hz, input a [no unit], "
                              "output b [no unit]")
    assert columns.to_dict()["time"] == {"column": None, "unit": "s", "from": "rate",
                                         "rate_hz": 1000.0}
