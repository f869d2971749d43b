"""`predict` of a planned input: a log without a measured displacement, or a constant one."""

import json

import numpy as np
import pandas as pd
import pytest

from msmatool.errors import DataError
from msmatool.formats.modelfile import quasi_static_lambda, read_model
from msmatool.hysteresis.lagged import through_lag
from msmatool.workflows.demo import demo_data_path
from msmatool.workflows.inputs import LogSpec
from msmatool.warning_texts import warned
from msmatool.workflows.predict import PredictRequest, run_predict
from tests.cli_helpers import assert_ok, invoke

MODEL = "tests/data/model_files/model.json"
LAG_MODEL = "tests/data/model_files/model_lag.json"
PLANNED_NOTE = ("Note: {log} has no measured displacement (no column 'displacement'): the "
                "prediction is written without the measured and error columns, and no metrics "
                "were computed")
CONSTANT_WARNING = "Warning: " + warned(
    "measured_constant", "the measured displacement (column 'displacement') is constant after "
    "the warm-up, so no metrics were computed (they are relative to its range)")


@pytest.fixture
def demo_rows():
    return pd.read_csv(demo_data_path("msma_validation.csv")).iloc[:1500]


@pytest.fixture
def planned(tmp_path, demo_rows):
    """A log of time and current only (a planned input)."""
    path = tmp_path / "planned.csv"
    demo_rows.iloc[:, :2].to_csv(path, index=False)
    return path


@pytest.fixture
def constant(tmp_path, demo_rows):
    path = tmp_path / "constant.csv"
    frame = demo_rows.iloc[:, :2].copy()
    frame["displacement [um]"] = 5.0
    frame.to_csv(path, index=False)
    return path


def test_a_log_without_a_measurement_is_predicted(planned, tmp_path):
    result = invoke("predict", MODEL, planned, "-o", tmp_path / "out.csv")
    assert_ok(result)
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert PLANNED_NOTE.format(log=planned) in lines
    assert "Warning" not in result.stderr and "nrmse" not in result.stderr
    assert lines[-3:] == [f"{planned} with {MODEL}", "  samples  1500",
                          "  metrics  none (see above)"]
    text = (tmp_path / "out.csv").read_text()
    assert text.splitlines()[0] == "time [s],input [A],predicted [um]"
    table = pd.read_csv(tmp_path / "out.csv")
    current = pd.read_csv(planned).iloc[:, 1].to_numpy()
    np.testing.assert_allclose(table.iloc[:, 2], read_model(MODEL).model.predict(current),
                               rtol=1e-11)


def test_a_log_without_a_measurement_as_json(planned):
    result = invoke("predict", MODEL, planned, "--json", "-q")
    assert_ok(result)
    assert result.stderr == ""  # -q: the note is silenced, as every note is
    summary = json.loads(result.stdout)
    assert set(summary.pop("columns")) == {"input", "time"}  # the log's, with their units
    assert summary == {
        "warmup_s": None, "metrics": None, "mean_error": None,
        "nrmse_without_mean_error_percent": None, "glitches": None,
        "metrics_skipped": PLANNED_NOTE.format(log=planned)[len("Note: "):]}


def test_through_a_lag_the_prediction_runs_from_rest(planned):
    result = invoke("predict", LAG_MODEL, planned, "-q")
    assert_ok(result)
    table = pd.read_csv(pd.io.common.StringIO(result.stdout))
    assert list(table.columns) == ["time [s]", "input [A]", "predicted [um]"]
    document = read_model(LAG_MODEL)
    static = document.model.predict(table.iloc[:, 1].to_numpy())
    expected = through_lag(table.iloc[:, 0].to_numpy(), static, quasi_static_lambda(document))
    np.testing.assert_allclose(table.iloc[:, 2], expected, rtol=1e-11)


def named(path) -> LogSpec:
    """The log with its measured column named (``--output-column displacement``)."""
    return LogSpec(str(path), {"input": "current", "output": "displacement"})


def test_a_named_measured_column_must_exist(planned):
    with pytest.raises(DataError, match="^" + str(planned) + ": no column 'displacement' for "
                       r"the output \(columns: time, current\)$"):
        run_predict(PredictRequest(MODEL, named(planned), metrics_optional=True))


def test_a_constant_measurement_predicts_with_a_warning(constant, tmp_path):
    result = invoke("predict", MODEL, constant, "--json", "-o", tmp_path / "out.csv")
    assert_ok(result)
    assert CONSTANT_WARNING in result.stderr.splitlines()
    assert "Note:" not in result.stderr and "nrmse" not in result.stderr
    summary = json.loads(result.stdout)
    assert summary["metrics"] is None and summary["glitches"] is None
    assert summary["metrics_skipped"] == CONSTANT_WARNING[len("Warning: "):]
    table = pd.read_csv(tmp_path / "out.csv")
    assert list(table.columns) == ["time [s]", "input [A]", "measured [um]", "predicted [um]",
                                   "error [um]"]
    np.testing.assert_allclose(table["error [um]"],
                               table["measured [um]"] - table["predicted [um]"], atol=1e-8)
    # named explicitly, the same
    outcome = run_predict(PredictRequest(MODEL, named(constant), metrics_optional=True))
    assert outcome.evaluation is None and outcome.warnings == (CONSTANT_WARNING[9:],)
    np.testing.assert_allclose(outcome.columns["predicted"], table["predicted [um]"], rtol=1e-11)


def test_batch_predict_still_refuses_a_constant_measurement(constant):
    with pytest.raises(DataError, match="the measured output is constant after the warm-up"):
        run_predict(PredictRequest(MODEL, named(constant)))
