"""The measured piezo logs of ../shared/data through the command line (skipped where absent)."""

import json

import numpy as np
import pandas as pd
from typer.testing import CliRunner

from msmatool.cli import app

runner = CliRunner()


def test_identify_and_compensate_the_piezo_log(piezo_dir, tmp_path):
    model_path = tmp_path / "piezo.json"
    result = runner.invoke(app, [
        "identify", str(piezo_dir / "Model_Vi_Do.dat"), "--input-column", "0",
        "--output-column", "4", "--rate", "200", "--warmup", "1", "--input-unit", "V", "-o",
        str(model_path), "--json",
    ])
    assert result.exit_code == 0, result.stderr
    fit = json.loads(result.stdout)["fit"]
    assert fit["nrmse_percent"] <= 0.6
    assert fit["max_error_percent_of_range"] <= 2.5
    assert fit["samples"] == 8027 - 200
    document = json.loads(model_path.read_text())
    assert document["units"] == {"input": "V", "output": "um"}
    assert len(document["play"]["weights"]) == 6 and len(document["deadzone"]["weights"]) == 7
    assert document["input_offset"] == 1.8  # centre of the 0..3.6 V command

    # the desired trajectories of the tracking log, through the inverse and back
    trajectory = tmp_path / "desired.csv"
    raw = np.loadtxt(piezo_dir / "Test_Vi_Do_Di.dat")
    desired = -100.0 + raw[:2000, 8]
    pd.DataFrame({"time": np.arange(2000) / 200.0, "displacement": desired}).to_csv(
        trajectory, index=False)
    result = runner.invoke(app, ["compensate", str(model_path), str(trajectory), "--check"])
    assert result.exit_code == 0, result.stderr
    out = pd.read_csv(pd.io.common.StringIO(result.stdout))
    # in the model's units: a trajectory read with the default um, the command in V
    assert list(out.columns) == ["time [s]", "desired [um]", "input [V]",
                                 "round_trip_error [um]"]
    assert np.max(np.abs(out["round_trip_error [um]"])) <= 1e-9 * np.ptp(desired)
    # the measured displacement of the tracking log reaches below what the identification
    # drove: the command it takes leaves 0 .. 3.6 V, and compensate says so
    measured = runner.invoke(app, ["compensate", str(model_path),
                                   str(piezo_dir / "Test_Vi_Do_Di.dat"), "--output-column", "4",
                                   "--rate", "200"])
    assert measured.exit_code == 0, measured.stderr
    command = pd.read_csv(pd.io.common.StringIO(measured.stdout))["input [V]"]
    assert command.min() < 0.0
    assert (f"Warning: the input it commands [{command.min():g}, {command.max():g}] V leaves the "
            "identified input range [0, 3.6] V") in measured.stderr


def test_predict_the_tracking_log_with_the_model(piezo_dir, tmp_path):
    model_path = tmp_path / "piezo.json"
    runner.invoke(app, ["identify", str(piezo_dir / "Model_Vi_Do.dat"), "--input-column", "0",
                        "--output-column", "4", "--rate", "200", "--warmup", "1",
                        "--input-unit", "V", "-o", str(model_path), "-q"])
    result = runner.invoke(app, ["predict", str(model_path), str(piezo_dir / "Test_Vi_Do_Di.dat"),
                                 "--input-column", "0", "--output-column", "4", "--rate",
                                 "200", "--warmup", "1", "--json"])
    assert result.exit_code == 0, result.stderr
    metrics = json.loads(result.stdout)["metrics"]
    # cross-run validation: ramps and holds the model never saw (issue 6 works on this figure)
    assert metrics["samples"] == 14155 - 200
    assert metrics["nrmse_percent"] < 5.0


def test_cross_run_validation_and_orders_on_the_piezo_logs(piezo_dir, tmp_path):
    """identify on Model_Vi_Do, validate on Test_Vi_Do_Di (ramps and holds never seen), the
    orders chosen by that validation. What limits the figure is an offset between the runs,
    which the validation block shows as its mean error."""
    model_path = tmp_path / "auto.json"
    result = runner.invoke(app, [
        "identify", str(piezo_dir / "Model_Vi_Do.dat"), "--input-column", "0",
        "--output-column", "4", "--rate", "200", "--warmup", "1", "--input-unit", "V",
        "--validate", str(piezo_dir / "Test_Vi_Do_Di.dat"), "--orders", "auto",
        "--max-play-order", "6", "--max-deadzone-order", "3", "-o", str(model_path), "--json",
    ])
    assert result.exit_code == 0, result.stderr
    fit = json.loads(result.stdout)["fit"]
    validation, orders = fit["validation"], fit["orders"]
    assert validation["kind"] == "log" and validation["samples"] == 14155 - 200
    assert len(orders["candidates"]) == 6 * 4
    chosen = orders["chosen"]
    best = min(orders["candidates"], key=lambda c: c["score"])
    assert (best["play_order"], best["deadzone_order"]) == (chosen["play_order"],
                                                            chosen["deadzone_order"])
    assert validation["nrmse_percent"] < 2.5
    # the measured output lies below the model all run long: an offset, not hysteresis
    assert -1.0 < validation["mean_error"] < -0.5
    assert validation["nrmse_without_mean_error_percent"] < 0.7 * validation["nrmse_percent"]
    assert "<- chosen" in result.stderr


PIEZO_LOG = ["--input-column", "0", "--output-column", "4", "--rate", "200", "--input-unit", "V",
             "--output-unit", "um", "--warmup", "1"]


def test_both_piezo_runs_one_model_with_their_offsets_and_a_report(piezo_dir, tmp_path):
    """The two shared runs as one model with one offset each, and the report of it beside
    the (headerless) log, read with identify's column options."""
    model = tmp_path / "stage.json"
    logs = [str(piezo_dir / "Model_Vi_Do.dat"), str(piezo_dir / "Test_Vi_Do_Di.dat")]
    result = runner.invoke(app, ["identify", *logs, *PIEZO_LOG, "--offset", "per-log", "-o",
                                 str(model), "-q"])
    assert result.exit_code == 0, result.stderr
    fit = json.loads(model.read_text())["fit"]
    first, second = fit["logs"]
    assert [first["source"], second["source"]] == logs
    # the runs' offsets differ by most of a micrometre; one model fits each far better than
    # either run's own model predicts the other (3.1 %)
    assert 0.5 < first["offset"] - second["offset"] < 1.5
    assert first["nrmse_percent"] < 1.2 and second["nrmse_percent"] < 1.4
    page = tmp_path / "report.md"
    result = runner.invoke(app, ["report", str(model), logs[0], "--input-column", "0",
                                 "--output-column", "4", "--rate", "200", "--format", "md", "-o",
                                 str(page), "-q"])
    assert result.exit_code == 0, result.stderr
    text = page.read_text()
    assert "identification: Model\\_Vi\\_Do.dat" in text and "fit-stage" in text
