"""predict, compensate and report with a temperature family (docs/design.md §7), through the CLI:
``--temperature`` and ``--temperature-column``, the refusals (no temperature for a family, a
temperature for a single model, both, NaN in the column), the warning outside the knots, the
temperature column of the CSVs, and the family's figures in a report.

The family is identified once per module from the demo's 22, 37 and 52 °C logs (one model per
log with the same play thresholds and no dead zones, so the knots share every threshold); the
45 °C log lies between two knots.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd
import pytest

from msmatool.workflows.demo import demo_data_path
from msmatool.formats.atomic import write_atomic
from msmatool.formats.modelfile import ModelDocument, read_model
from msmatool.hysteresis.family import MPIMFamily
from msmatool.warning_texts import warned

from .cli_helpers import assert_data_error, assert_ok, assert_usage_error, invoke
from .cli_helpers import read_output_csv

KNOTS = (22, 37, 52)
LOG_45 = demo_data_path("msma_45c.csv")
LOG_37 = demo_data_path("msma_37c.csv")
TRAJECTORY = demo_data_path("desired_trajectory.csv")
PREDICT_HEADER = ("time [s],input [A],temperature [C],measured [um],predicted [um],"
                  "error [um]")
COMPENSATE_HEADER = "time [s],desired [um],temperature [C],input [A]"


def frame(text: str) -> pd.DataFrame:
    """An output CSV's text, its columns named without units."""
    return read_output_csv(io.StringIO(text))


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """The knots' model files and the family's: {"22": path, ..., "family": path}."""
    folder = tmp_path_factory.mktemp("family")
    paths = {}
    for temperature in KNOTS:
        path = folder / f"m{temperature}.json"
        result = invoke("identify", demo_data_path(f"msma_{temperature}c.csv"),
                        "--deadzone-order", "0", "--play-order", "4",
                        "--play-thresholds", "0,0.4,0.8,1.2,1.6", "--input-offset", "0",
                        "-o", path, "-q")
        assert_ok(result)
        paths[str(temperature)] = path
    documents = [read_model(str(paths[str(t)])) for t in KNOTS]
    family = MPIMFamily.from_models(KNOTS, [document.model for document in documents])
    first = documents[0]
    paths["family"] = folder / "family.json"
    write_atomic(paths["family"], ModelDocument(family, first.units, first.fit,
                                                first.provenance).to_json())
    return paths


@pytest.fixture(scope="module")
def family(models):
    return read_model(str(models["family"])).model


@pytest.fixture(scope="module")
def log_45():
    return pd.read_csv(LOG_45)


def with_temperature(tmp_path, source, temperature, name="heated.csv"):
    """``source`` with its temperature column replaced by ``temperature`` (one per row)."""
    table = pd.read_csv(source)
    column = [name for name in table.columns if name.startswith("temperature")]
    for existing in column:
        table = table.drop(columns=existing)
    table["temperature [C]"] = temperature
    path = tmp_path / name
    table.to_csv(path, index=False)
    return path


# ----------------------------------------------------------------------------- predict
def test_predict_at_a_knot_is_that_knots_model(models):
    at_knot = invoke("predict", models["family"], LOG_37, "--temperature", "37")
    single = invoke("predict", models["37"], LOG_37)
    assert_ok(at_knot)
    assert_ok(single)
    assert at_knot.stdout.splitlines()[0] == PREDICT_HEADER
    ours, theirs = frame(at_knot.stdout), frame(single.stdout)
    assert (ours["temperature"] == 37).all()
    pd.testing.assert_series_equal(ours["predicted"], theirs["predicted"])
    assert "Warning" not in at_knot.stderr
    assert f"{LOG_37} with {models['family']} at 37 °C (warm-up" in at_knot.stderr


def test_predict_along_the_temperature_column_between_two_knots(models, family, log_45):
    result = invoke("predict", models["family"], LOG_45, "--temperature-column", "temperature")
    assert_ok(result)
    assert "Warning" not in result.stderr
    assert result.stdout.splitlines()[0] == PREDICT_HEADER
    table = frame(result.stdout)
    current = log_45["current [A]"].to_numpy()
    expected = family.predict(current, log_45["temperature [C]"].to_numpy())
    np.testing.assert_allclose(table["predicted"], expected, rtol=1e-11)
    assert f"with {models['family']} along the column 'temperature' (45 to 45 °C)" in \
        result.stderr
    as_json = invoke("predict", models["family"], LOG_45, "--temperature-column",
                     "temperature", "--json", "-q")
    assert_ok(as_json)
    document = json.loads(as_json.stdout)
    assert document["temperature_c"] == {"min": 45.0, "max": 45.0, "samples_outside_knots": 0}


def test_the_family_between_the_knots_predicts_better_than_either_neighbour(models):
    def metrics(*args):
        result = invoke("predict", *args, "--json", "-q")
        assert_ok(result)
        document = json.loads(result.stdout)
        return document["metrics"]["nrmse_percent"], abs(document["mean_error"])

    family_nrmse, family_offset = metrics(models["family"], LOG_45, "--temperature", "45")
    for knot in ("37", "52"):
        nrmse, offset = metrics(models[knot], LOG_45)
        assert family_nrmse < 0.8 * nrmse
        assert family_offset < 0.05 * offset


def test_predict_writes_the_temperature_column_to_its_file(models, tmp_path):
    out = tmp_path / "predicted.csv"
    result = invoke("predict", models["family"], LOG_45, "--temperature", "40", "-o", out)
    assert_ok(result)
    assert result.stdout == ""
    assert out.read_text().splitlines()[0] == PREDICT_HEADER
    assert (read_output_csv(out)["temperature"] == 40).all()


def test_a_family_without_a_temperature_is_refused_and_nothing_is_written(models, tmp_path):
    out = tmp_path / "predicted.csv"
    assert_data_error(
        invoke("predict", models["family"], LOG_45, "-o", out),
        f"{models['family']}: is a temperature family (3 knots at 22, 37, 52 °C); predict needs "
        f"the temperature of every sample, one in °C for all or a column of {LOG_45}: give "
        "--temperature-column NAME or --temperature T")
    assert not out.exists()


@pytest.mark.parametrize("option, value, flag", [
    ("--temperature", "37", "--temperature"),
    ("--temperature-column", "temperature", "--temperature-column"),
])
def test_a_temperature_with_a_single_model_is_a_usage_error(models, option, value, flag):
    assert_usage_error(invoke("predict", models["37"], LOG_45, option, value),
                       f"Invalid value for {flag}: {models['37']}: holds a single model, not a "
                       "temperature family: a temperature applies to a family only")


def test_a_temperature_and_a_column_together_are_a_usage_error(models):
    assert_usage_error(invoke("predict", models["family"], LOG_45, "--temperature", "40",
                              "--temperature-column", "temperature"),
                       "Invalid value for --temperature: a temperature and a temperature "
                       "column were both given: give one")


def test_a_temperature_that_is_not_finite_is_a_usage_error(models):
    assert_usage_error(invoke("predict", models["family"], LOG_45, "--temperature", "nan"),
                       "Invalid value for --temperature: the temperature must be a finite "
                       "number of °C, got nan")


def test_nan_in_the_temperature_column_is_refused_naming_the_sample(models, tmp_path, log_45):
    temperature = log_45["temperature [C]"].to_numpy(dtype=float)
    temperature[100] = np.nan
    path = with_temperature(tmp_path, LOG_45, temperature)
    out = tmp_path / "predicted.csv"
    assert_data_error(
        invoke("predict", models["family"], path, "--temperature-column", "temperature",
               "-o", out),
        f"{path}: line 102, column 'temperature': empty or NaN value (use --nan drop or --nan "
        "interpolate to accept it)")
    assert not out.exists()


def test_a_temperature_column_in_another_unit_is_refused(models, tmp_path, log_45):
    table = log_45.rename(columns={"temperature [C]": "temperature [K]"})
    path = tmp_path / "kelvin.csv"
    table.to_csv(path, index=False)
    assert_data_error(
        invoke("predict", models["family"], path, "--temperature-column", "temperature"),
        f"{path}: the temperature column 'temperature' is in K, but the family's knot "
        "temperatures are in °C")


def test_a_temperature_outside_the_knots_warns_that_the_model_is_held(models):
    result = invoke("predict", models["family"], LOG_45, "--temperature", "60")
    assert_ok(result)
    warnings = [line for line in result.stderr.splitlines() if line.startswith("Warning")]
    assert warnings == ["Warning: " + warned(
        "outside_knots", "the temperature 60 °C is outside the family's knots (22 to 52 °C), "
        "so the model is held at the 52 °C knot for all 15000 samples")]
    # held: the same prediction as at the last knot
    at_knot = invoke("predict", models["family"], LOG_45, "--temperature", "52", "-q")
    assert frame(result.stdout)["predicted"].equals(frame(at_knot.stdout)["predicted"])


def test_a_temperature_column_partly_outside_the_knots_warns_how_many_samples(models, family,
                                                                              tmp_path):
    path = with_temperature(tmp_path, LOG_45, np.linspace(10.0, 60.0, 15000))
    temperature = pd.read_csv(path)["temperature [C]"].to_numpy()
    outside = int(np.count_nonzero((temperature < 22.0) | (temperature > 52.0)))
    assert 0.3 * 15000 < outside < 0.5 * 15000
    result = invoke("predict", models["family"], path, "--temperature-column", "temperature")
    assert_ok(result)
    warnings = [line for line in result.stderr.splitlines() if line.startswith("Warning")]
    assert warnings == ["Warning: " + warned(
        "outside_knots", f"{outside} of 15000 samples of {path} have a temperature outside the "
        "family's knots (22 to 52 °C; they reach 10 to 60 °C), where the model is held at the "
        "nearest knot")]
    table = frame(result.stdout)
    np.testing.assert_allclose(table["temperature"], temperature, rtol=1e-11)  # 12 digits
    np.testing.assert_allclose(table["predicted"],
                               family.predict(table["input"].to_numpy(), temperature),
                               rtol=1e-11)


def test_quiet_keeps_the_warning(models):
    result = invoke("predict", models["family"], LOG_45, "--temperature", "60", "-q")
    assert_ok(result)
    assert result.stderr.startswith("Warning: ") and len(result.stderr.splitlines()) == 1


# ----------------------------------------------------------------------------- compensate
def test_compensate_at_one_temperature_round_trips(models, family):
    result = invoke("compensate", models["family"], TRAJECTORY, "--temperature", "44",
                    "--check")
    assert_ok(result)
    assert result.stdout.splitlines()[0] == COMPENSATE_HEADER + ",round_trip_error [um]"
    table = frame(result.stdout)
    assert (table["temperature"] == 44).all()
    desired = pd.read_csv(TRAJECTORY)["displacement [um]"].to_numpy()
    current, _ = family.compensate(desired, 44.0)
    np.testing.assert_allclose(table["input"], current, rtol=1e-11, atol=1e-12)
    assert np.max(np.abs(table["round_trip_error"])) <= 1e-9 * np.ptp(desired)
    assert "compensated 5000 samples at 44 °C: current" in result.stderr


def test_compensate_along_the_trajectorys_temperature_column(models, family, tmp_path):
    time = np.linspace(0.0, 1.0, 5000)
    temperature = 37.0 + 20.0 * np.sin(2 * np.pi * 1.5 * time)
    path = with_temperature(tmp_path, TRAJECTORY, temperature, "heated_trajectory.csv")
    out = tmp_path / "current.csv"
    result = invoke("compensate", models["family"], path, "--temperature-column",
                    "temperature", "--check", "-o", out)
    assert_ok(result)
    assert result.stdout == ""
    assert out.read_text().splitlines()[0] == COMPENSATE_HEADER + ",round_trip_error [um]"
    table = read_output_csv(out)
    desired = pd.read_csv(path)["displacement [um]"].to_numpy()
    current, _ = family.compensate(desired, temperature)
    np.testing.assert_allclose(table["input"], current, rtol=1e-11, atol=1e-12)
    # the CSV's own numbers: the family's forward of the written current is the desired
    # displacement again (to the 12 digits written)
    forward = family.predict(table["input"].to_numpy(), table["temperature"].to_numpy())
    assert np.max(np.abs(forward - desired)) <= 1e-9 * np.ptp(desired)
    assert np.max(np.abs(table["round_trip_error"])) <= 1e-9 * np.ptp(desired)
    outside = int(np.count_nonzero(family.outside(temperature)))
    assert outside > 0
    assert (f"Warning: {outside} of 5000 samples of {path} have a temperature outside the "
            "family's knots (22 to 52 °C; they reach") in result.stderr


def test_compensate_with_a_family_needs_a_temperature(models, tmp_path):
    out = tmp_path / "current.csv"
    assert_data_error(
        invoke("compensate", models["family"], TRAJECTORY, "-o", out),
        f"{models['family']}: is a temperature family (3 knots at 22, 37, 52 °C); compensate "
        f"needs the temperature of every sample, one in °C for all or a column of "
        f"{TRAJECTORY}: give --temperature-column NAME or --temperature T")
    assert not out.exists()


def test_compensate_with_a_single_model_refuses_a_temperature(models):
    assert_usage_error(invoke("compensate", models["22"], TRAJECTORY, "--temperature", "22"),
                       f"Invalid value for --temperature: {models['22']}: holds a single model, "
                       "not a temperature family: a temperature applies to a family only")


def test_compensate_refuses_nan_in_the_temperature_column(models, tmp_path):
    temperature = np.full(5000, 30.0)
    temperature[7] = np.nan
    path = with_temperature(tmp_path, TRAJECTORY, temperature, "nan_trajectory.csv")
    assert_data_error(
        invoke("compensate", models["family"], path, "--temperature-column", "temperature"),
        f"{path}: line 9, column 'temperature': empty or NaN value (use --nan drop or --nan "
        "interpolate to accept it)")


def test_compensate_outside_the_knots_warns(models):
    result = invoke("compensate", models["family"], TRAJECTORY, "--temperature", "5")
    assert_ok(result)
    assert "Warning: " + warned(
        "outside_knots", "the temperature 5 °C is outside the family's knots (22 to 52 °C), so "
        "the model is held at the 22 °C knot for all 5000 samples") in result.stderr.splitlines()


# ----------------------------------------------------------------------------- report
def test_the_report_of_a_family_draws_its_parameters_and_its_loops(models, family, tmp_path):
    figures = tmp_path / "figures"
    result = invoke("report", models["family"], models["37"], "--format", "json",
                    "--figures", figures, "-q")
    assert_ok(result)
    page = json.loads(result.stdout)
    keys = [figure["key"] for figure in page["figures"]]
    assert keys == ["family-family", "family-loops-family", "inverse-m37"]
    captions = {figure["key"]: figure["caption"] for figure in page["figures"]}
    offsets = family.offsets
    assert captions["family-family"] == (
        "Model family.json: a temperature family of 3 knots (22, 37, 52 °C). Its play weights "
        "p_0…p_4 (top), dead-zone weights (middle) and offset σ (bottom) at each knot "
        "(markers), interpolated linearly between them (lines) and held at the nearest knot "
        f"outside 22…52 °C. The offset goes from {offsets[0]:.4g} µm at 22 °C to "
        f"{offsets[-1]:.4g} µm at 52 °C.")
    loops = captions["family-loops-family"]
    assert loops.startswith("Model family.json: the major loop (displacement against current) "
                            "at each of the 3 knot temperatures, over the identified input "
                            "range (")
    for temperature in KNOTS:
        assert f"{temperature} °C: " in loops
    assert sorted(path.name for path in figures.iterdir()) == [
        "family-family.png", "family-loops-family.png", "inverse-m37.png"]
    rows = page["tables"][0]["rows"]
    assert [row["model"] for row in rows] == ["family.json", "m37.json"]


def test_the_report_does_not_compare_a_family_with_a_log(models):
    assert_data_error(
        invoke("report", models["family"], LOG_45),
        f"{models['family']}: is a temperature family (3 knots at 22, 37, 52 °C); comparing a "
        f"model with the lab log {LOG_45} needs a single model (give the log after a single "
        "model's file)")


def test_a_temperature_column_the_log_does_not_have_is_refused(models):
    assert_data_error(
        invoke("predict", models["family"], LOG_45, "--temperature-column", "heat"),
        f"{LOG_45}: no column 'heat' for the temperature (columns: time, current, "
        "displacement, temperature)")


def test_build_report_refuses_a_family_entry_with_a_log(models, log_45):
    from msmatool.errors import DataError
    from msmatool.report import ModelEntry, build_report

    entry = ModelEntry("family.json", read_model(str(models["family"])),
                       time=log_45["time [s]"], current=log_45["current [A]"],
                       displacement=log_45["displacement [um]"])
    with pytest.raises(DataError) as error:
        build_report([entry], [])
    assert str(error.value) == ("model 'family.json': is a temperature family; comparing a "
                                "model with a log needs a single model")


def test_a_temperature_is_any_finite_real_number_and_nothing_else():
    from msmatool.errors import UsageError
    from msmatool.workflows.predict import check_temperature_options

    for temperature in (22, 22.5, np.float32(22.5), np.int64(30), np.float64(-5.0)):
        check_temperature_options(temperature, None)  # numpy's scalars are numbers too
    for temperature in (True, "22", float("nan"), float("inf"), np.float32("nan")):
        with pytest.raises(UsageError, match="the temperature must be a finite number of °C"):
            check_temperature_options(temperature, None)
    with pytest.raises(UsageError, match="both given: give one"):
        check_temperature_options(22.0, "temperature")
