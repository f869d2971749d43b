"""CLI tests of identify's held-out validation and model choice: --validate LOG2, --split
FRACTION, --orders auto (with --max-play-order / --max-deadzone-order and the [orders] bounds),
--thresholds uniform|quantile|optimize and --loss l2|huber with the glitch report.

As in test_cli.py, every test asserts on ``result.stdout`` and ``result.stderr`` separately and
on exact error texts. The logs are 3000-sample (6 s) windows of the shipped demo logs and the
models small (N = 2, L = 1), so each identification takes well under a second; runs shared by
several tests are made once per module.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from msmatool.workflows.demo import demo_data_path
from msmatool.formats.modelfile import SCHEMA, read_model
from msmatool.warning_texts import ADVICE

from .cli_helpers import assert_data_error, assert_ok, assert_usage_error, invoke

DT = 0.002  # the demo logs' sampling step, s
ROWS = 3000
SMALL = ("--play-order", 2, "--deadzone-order", 1)
METRIC_KEYS = {"samples", "max_error_percent_of_peak", "max_error_percent_of_range",
               "rms_error", "nrmse_percent", "fit_percent"}
TABLE_HEADER = "   N   L  params   fit nrmse %  validation nrmse %       score"
GLITCH_ROWS = range(2500, 2505)  # t = 5.000 .. 5.008 s, well after the warm-up


def listing(folder: Path) -> dict:
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


def stderr_lines(result):
    return result.stderr.splitlines()


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("cli_validation")


@pytest.fixture(scope="module")
def openloop_frame():
    return pd.read_csv(demo_data_path("msma_openloop.csv"))


@pytest.fixture(scope="module")
def fit_log(workdir, openloop_frame) -> Path:
    """The first 3000 rows (6 s) of the demo identification log."""
    path = workdir / "fit.csv"
    openloop_frame.iloc[:ROWS].to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def val_log(workdir) -> Path:
    """The first 3000 rows of the demo validation log (same columns and units)."""
    path = workdir / "val.csv"
    pd.read_csv(demo_data_path("msma_validation.csv")).iloc[:ROWS].to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def glitch_log(workdir, openloop_frame) -> Path:
    """fit.csv with a burst of 5 outliers (+80 um) at t = 5.000 .. 5.008 s."""
    path = workdir / "glitch.csv"
    frame = openloop_frame.iloc[:ROWS].copy()
    frame.iloc[list(GLITCH_ROWS), 2] += 80.0
    frame.to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def fast_config(workdir) -> Path:
    path = workdir / "fast.toml"
    path.write_text("[identify]\nthreshold_evaluations = 20\n")
    return path


@pytest.fixture
def out(tmp_path) -> Path:
    folder = tmp_path / "out"
    folder.mkdir()
    return folder


def _run(path: Path, *args, orders=SMALL):
    """identify ARGS -o PATH with the small orders (none for --orders auto), run and read."""
    result = invoke("identify", *args, "-o", path, *orders)
    assert_ok(result)
    return {"path": path, "result": result, "document": json.loads(path.read_text())}


@pytest.fixture(scope="module")
def validated(workdir, fit_log, val_log):
    """identify fit.csv --validate val.csv -o validated.json --json"""
    return _run(workdir / "validated.json", fit_log, "--validate", val_log, "--json")


@pytest.fixture(scope="module")
def split(workdir, fit_log):
    """identify fit.csv --split 0.7 -o split.json"""
    return _run(workdir / "split.json", fit_log, "--split", "0.7")


@pytest.fixture(scope="module")
def auto_orders(workdir, fit_log):
    """identify fit.csv --orders auto --max-play-order 2 --max-deadzone-order 1"""
    return _run(workdir / "auto.json", fit_log, "--orders", "auto", "--max-play-order", 2,
                "--max-deadzone-order", 1, orders=())


@pytest.fixture(scope="module")
def by_method(workdir, fit_log, fast_config):
    """identify fit.csv --thresholds METHOD, once per method."""
    runs = {}

    def get(method):
        if method not in runs:
            runs[method] = _run(workdir / f"{method}.json", fit_log, "--thresholds", method,
                                "-c", fast_config)
        return runs[method]

    return get


@pytest.fixture(scope="module")
def huber(workdir, glitch_log):
    """identify glitch.csv --loss huber"""
    return _run(workdir / "huber.json", glitch_log, "--loss", "huber")


# ----------------------------------------------------------------------------- --validate
class TestValidateLog:
    def test_validation_block(self, validated, val_log):
        fit = validated["document"]["fit"]
        block = fit["validation"]
        assert set(block) == METRIC_KEYS | {"kind", "source", "start_s", "mean_error",
                                            "nrmse_without_mean_error_percent"}
        assert METRIC_KEYS <= set(fit)
        assert block["kind"] == "log"
        assert block["source"] == str(val_log)
        # metrics after the validation log's own warm-up
        assert 0 < block["start_s"] < ROWS * DT
        assert block["samples"] == ROWS - round(block["start_s"] / DT)
        for key in METRIC_KEYS - {"samples"}:
            assert np.isfinite(block[key])
        assert block["nrmse_percent"] > 0
        assert block["fit_percent"] > 50
        # the fit block itself is on the identification log alone
        assert fit["samples"] == ROWS - round(fit["warmup_s"] / DT)

    def test_model_file_reads_back(self, validated):
        document = read_model(str(validated["path"]))
        assert document.fit["validation"]["kind"] == "log"
        assert validated["document"]["schema"] == SCHEMA

    def test_summary_on_stderr(self, validated, fit_log, val_log):
        result = validated["result"]
        block = validated["document"]["fit"]["validation"]
        lines = stderr_lines(result)
        assert "identify: validation" in lines
        assert any(line.startswith(f"identified N = 2, L = 1 from {fit_log} (thresholds uniform")
                   for line in lines), result.stderr
        title = f"validated on {val_log} (after its {block['start_s']:g} s warm-up)"
        assert title in lines, result.stderr
        after = lines[lines.index(title) + 1:]
        assert after[0] == f"  samples     {block['samples']}"
        assert after[1] == f"  nrmse       {block['nrmse_percent']:.3f} % of range"
        assert after[5] == (
            f"  mean error  {block['mean_error']:+.4g} um (nrmse "
            f"{block['nrmse_without_mean_error_percent']:.3f} % without it: an offset between "
            "runs is not hysteresis)")
        assert "{" not in result.stderr

    def test_json_on_stdout(self, validated, fit_log, val_log):
        summary = json.loads(validated["result"].stdout)
        # the columns' units of the fitted log, and of each log read (issue 28)
        assert set(summary) == {"model", "fit", "columns", "columns_of_logs"}
        assert [entry["log"] for entry in summary["columns_of_logs"]] == [
            str(fit_log), str(val_log)]
        assert summary["model"] == str(validated["path"])
        assert summary["fit"] == validated["document"]["fit"]
        assert summary["fit"]["validation"]["kind"] == "log"

    def test_provenance_names_the_validation_log(self, validated, fit_log, val_log):
        provenance = validated["document"]["provenance"]
        assert provenance["input_sha256"] == hashlib.sha256(fit_log.read_bytes()).hexdigest()
        assert provenance["config"]["validation"] == {
            "log": str(val_log),
            "input_sha256": hashlib.sha256(val_log.read_bytes()).hexdigest(),
        }

    def test_predict_on_the_validation_log_gives_the_same_metrics(self, validated, val_log):
        """--validate is predict's evaluation on LOG2: same warm-up, same metrics."""
        result = invoke("predict", validated["path"], val_log, "--json")
        assert_ok(result)
        predicted = json.loads(result.stdout)
        block = validated["document"]["fit"]["validation"]
        assert predicted["warmup_s"] == pytest.approx(block["start_s"], abs=1e-12)
        assert predicted["metrics"]["samples"] == block["samples"]
        for key in METRIC_KEYS - {"samples"}:
            assert predicted["metrics"][key] == pytest.approx(block[key], rel=1e-9)

    def test_model_on_stdout(self, fit_log, val_log, out):
        """-o - with --validate: the model JSON alone on stdout, progress and summary on stderr."""
        result = invoke("identify", fit_log, "--validate", val_log, "-o", "-", *SMALL)
        assert_ok(result)
        document = json.loads(result.stdout)  # exactly one JSON document
        assert document["schema"] == SCHEMA
        assert document["fit"]["validation"]["kind"] == "log"
        assert document["fit"]["validation"]["source"] == str(val_log)
        assert result.stdout.endswith("}\n")
        lines = stderr_lines(result)
        assert lines[0] == "identify: QP"
        assert "identify: validation" in lines
        assert any(line.startswith(f"validated on {val_log} (after its ") for line in lines)
        assert "model not saved" not in result.stderr
        assert "{" not in result.stderr
        assert listing(out) == {}

    def test_quiet(self, fit_log, val_log, out):
        result = invoke("identify", fit_log, "--validate", val_log, "-o", out / "m.json", "-q",
                        *SMALL)
        assert_ok(result)
        assert result.stdout == "" and result.stderr == ""
        assert json.loads((out / "m.json").read_text())["fit"]["validation"]["kind"] == "log"

    @pytest.mark.parametrize("column, header", [
        ("output", "time [s],current [A],displacement [mm]"),
        ("input", "time [s],current [mA],displacement [um]"),
    ])
    def test_other_units_are_a_data_error(self, fit_log, val_log, out, column, header):
        other = out.parent / "other_units.csv"
        lines = val_log.read_text().splitlines(keepends=True)
        other.write_text(header + "\n" + "".join(lines[1:]))
        result = invoke("identify", fit_log, "--validate", other, "-o", out / "m.json", *SMALL)
        found, expected = ("mm", "um") if column == "output" else ("mA", "A")
        assert_data_error(result, f"{other}: the {column} is in {found} but the {column} of "
                                  f"{fit_log} is in {expected}")
        assert listing(out) == {}

    def test_missing_column_is_a_data_error(self, fit_log, val_log, out):
        other = out.parent / "position.csv"
        lines = val_log.read_text().splitlines(keepends=True)
        other.write_text("time [s],current [A],position [um]\n" + "".join(lines[1:]))
        result = invoke("identify", fit_log, "--validate", other, "-o", out / "m.json", *SMALL)
        assert_data_error(result, f"{other}: no column 'displacement' for the output "
                                  "(columns: time, current, position)")
        assert listing(out) == {}

    def test_other_columns_by_index_are_a_data_error(self, fit_log, val_log, out):
        """Selected by index, a validation log with other column names is refused: its
        signals are not the fitted log's."""
        other = out.parent / "renamed.csv"
        lines = val_log.read_text().splitlines(keepends=True)
        other.write_text("t [s],coil [A],stroke [um]\n" + "".join(lines[1:]))
        result = invoke("identify", fit_log, "--validate", other, "--time-column", 0,
                        "--input-column", 1, "--output-column", 2, "-o", out / "m.json", *SMALL)
        assert_data_error(result, f"{other}: the input is column 'coil' but in {fit_log} it "
                                  "is 'current': a validation log needs the same signals "
                                  "(rename the column so that both headers agree)")
        assert listing(out) == {}

    def test_a_short_validation_log_warns_that_it_never_forgets(self, fit_log, val_log, out):
        short = out.parent / "short.csv"
        lines = val_log.read_text().splitlines(keepends=True)
        short.write_text("".join(lines[:40]))
        result = invoke("identify", fit_log, "--validate", short, "-o", out / "m.json",
                        *SMALL)
        assert_ok(result)
        assert any(line.startswith("Warning: validation: the input never swings far enough")
                   for line in stderr_lines(result)), result.stderr

    def test_loss_without_refinement_is_a_usage_error(self, fit_log, out):
        result = invoke("identify", fit_log, "--loss", "huber", "--no-refine",
                        "-o", out / "m.json")
        assert_usage_error(result, "--loss", "the loss is the refinement's, which "
                                             "--no-refine skips")
        assert listing(out) == {}

    def test_missing_validation_log(self, fit_log, out):
        missing = out.parent / "nope.csv"
        result = invoke("identify", fit_log, "--validate", missing, "-o", out / "m.json")
        assert_data_error(result, f"{missing}: no such file")
        assert listing(out) == {}

    def test_both_from_stdin_is_a_usage_error(self, out):
        result = invoke("identify", "-", "--validate", "-", "-o", out / "m.json", input="")
        assert_usage_error(result, "--validate",
                           "the log and the validation log cannot both be stdin")
        assert listing(out) == {}


# ----------------------------------------------------------------------------- --split
class TestSplit:
    def test_fit_on_the_first_part_only(self, split):
        fit = split["document"]["fit"]
        cut = 2100  # the first sample at or after 0.7 x 5.998 s
        warmup = round(fit["warmup_s"] / DT)
        assert 0 < warmup < cut
        assert fit["samples"] == cut - warmup
        assert fit["validation"]["samples"] == ROWS - cut

    def test_validation_block(self, split, fit_log):
        block = split["document"]["fit"]["validation"]
        assert set(block) == METRIC_KEYS | {"kind", "source", "start_s", "split", "mean_error",
                                            "nrmse_without_mean_error_percent"}
        assert block["kind"] == "split"
        assert block["split"] == 0.7
        assert block["source"] == str(fit_log)
        duration = (ROWS - 1) * DT
        assert block["start_s"] == pytest.approx(0.7 * duration, abs=DT)
        for key in METRIC_KEYS - {"samples"}:
            assert np.isfinite(block[key])

    def test_summary_and_provenance(self, split, fit_log):
        lines = stderr_lines(split["result"])
        block = split["document"]["fit"]["validation"]
        assert any(line.startswith(f"identified N = 2, L = 1 from {fit_log} (first 0.7) "
                                   "(thresholds uniform") for line in lines), lines
        assert f"validated on {fit_log} after the cut at {block['start_s']:g} s" in lines
        assert split["document"]["provenance"]["config"]["validation"] == {"split": 0.7}
        assert split["result"].stdout == ""

    def test_ranges_cover_the_fitted_part_only(self, workdir, openloop_frame, out):
        # the last 30 % of this window swings wider than the first 70 %
        path = workdir / "growing.csv"
        frame = openloop_frame.iloc[12000:12000 + ROWS]
        frame.to_csv(path, index=False)
        result = invoke("identify", path, "--split", "0.7", "-o", out / "m.json", "-q", *SMALL)
        assert_ok(result)
        fit = json.loads((out / "m.json").read_text())["fit"]
        first = frame.iloc[:2100]
        assert fit["input_range"] == [first.iloc[:, 1].min(), first.iloc[:, 1].max()]
        assert fit["output_range"] == [first.iloc[:, 2].min(), first.iloc[:, 2].max()]

    @pytest.mark.parametrize("value", ["0", "1", "1.5", "-0.2"])
    def test_bad_fraction_is_an_error(self, fit_log, out, value):
        target = out / "m.json"
        target.write_text("previous\n")
        result = invoke("identify", fit_log, "--split", value, "-o", target)
        assert_usage_error(result, "--split", f"must be a fraction in (0, 1), got {value}")
        assert listing(out) == {"m.json": b"previous\n"}

    def test_with_validate_is_a_usage_error(self, fit_log, val_log, out):
        target = out / "m.json"
        target.write_text("previous\n")
        result = invoke("identify", fit_log, "--split", "0.5", "--validate", val_log,
                        "-o", target)
        assert_usage_error(result, "--split",
                           "give either --validate LOG2 or --split FRACTION, not both")
        assert listing(out) == {"m.json": b"previous\n"}

    def test_not_a_number_is_a_usage_error(self, fit_log, out):
        result = invoke("identify", fit_log, "--split", "most", "-o", out / "m.json")
        assert_usage_error(result, "--split",
                           "Invalid value for '--split': 'most' is not a valid float.")
        assert listing(out) == {}


# ----------------------------------------------------------------------------- --orders auto
class TestOrdersAuto:
    def test_every_candidate_in_the_orders_block(self, auto_orders):
        orders = auto_orders["document"]["fit"]["orders"]
        assert set(orders) == {"penalty_per_parameter", "chosen", "candidates", "skipped"}
        assert orders["skipped"] == []
        assert orders["penalty_per_parameter"] == 0.01
        candidates = orders["candidates"]
        assert [(c["play_order"], c["deadzone_order"]) for c in candidates] == [
            (1, 0), (1, 1), (2, 0), (2, 1)]
        for c in candidates:
            assert set(c) == {"play_order", "deadzone_order", "parameters", "fit_nrmse_percent",
                              "validation_nrmse_percent", "score"}
            assert c["parameters"] == c["play_order"] + 1 + 2 * c["deadzone_order"] + 1
            assert c["score"] == pytest.approx(
                c["validation_nrmse_percent"] * (1 + 0.01 * c["parameters"]), rel=1e-12)
        best = min(candidates, key=lambda c: c["score"])
        assert orders["chosen"] == {"play_order": best["play_order"],
                                    "deadzone_order": best["deadzone_order"]}

    def test_the_chosen_model_is_written(self, auto_orders):
        document = auto_orders["document"]
        chosen = document["fit"]["orders"]["chosen"]
        N, L = chosen["play_order"], chosen["deadzone_order"]
        assert len(document["play"]["weights"]) == N + 1
        assert len(document["deadzone"]["weights"]) == 2 * L + 1
        identify_config = document["provenance"]["config"]["identify"]
        assert (identify_config["play_order"], identify_config["deadzone_order"]) == (N, L)
        row = next(c for c in document["fit"]["orders"]["candidates"]
                   if (c["play_order"], c["deadzone_order"]) == (N, L))
        assert row["fit_nrmse_percent"] == pytest.approx(document["fit"]["nrmse_percent"])
        assert row["validation_nrmse_percent"] == pytest.approx(
            document["fit"]["validation"]["nrmse_percent"])

    def test_default_validation_is_the_0_7_split(self, auto_orders, fit_log):
        document = auto_orders["document"]
        block = document["fit"]["validation"]
        assert block["kind"] == "split"
        assert block["split"] == 0.7
        assert block["source"] == str(fit_log)
        assert document["provenance"]["config"]["validation"] == {"split": 0.7}

    def test_candidate_table_on_stderr(self, auto_orders, fit_log):
        result = auto_orders["result"]
        document = auto_orders["document"]
        lines = stderr_lines(result)
        block = document["fit"]["validation"]
        title = ("orders tried (score = validation nrmse x (1 + 0.01 x parameters), validated on "
                 f"{fit_log} after the cut at {block['start_s']:g} s):")
        assert title in lines, result.stderr
        start = lines.index(title) + 1
        assert lines[start] == TABLE_HEADER
        rows = lines[start + 1:start + 5]
        assert len(rows) == 4
        chosen_rows = [row for row in rows if row.endswith("  <- chosen")]
        assert len(chosen_rows) == 1
        assert result.stderr.count("<- chosen") == 1
        chosen = document["fit"]["orders"]["chosen"]
        N, L = chosen_rows[0].split()[:2]
        assert (int(N), int(L)) == (chosen["play_order"], chosen["deadzone_order"])
        for row, candidate in zip(rows, document["fit"]["orders"]["candidates"]):
            assert row.split()[:3] == [str(candidate["play_order"]),
                                       str(candidate["deadzone_order"]),
                                       str(candidate["parameters"])]
        assert any(line.startswith(f"identified N = {N}, L = {L} from {fit_log} (first 0.7)")
                   for line in lines)
        assert result.stdout == ""

    def test_with_validate_uses_the_second_log(self, fit_log, val_log, out):
        result = invoke("identify", fit_log, "--orders", "auto", "--max-play-order", 1,
                        "--max-deadzone-order", 1, "--validate", val_log, "-o", out / "m.json")
        assert_ok(result)
        fit = json.loads((out / "m.json").read_text())["fit"]
        assert fit["validation"]["kind"] == "log"
        assert fit["validation"]["source"] == str(val_log)
        assert "split" not in fit["validation"]
        assert [(c["play_order"], c["deadzone_order"]) for c in fit["orders"]["candidates"]] == [
            (1, 0), (1, 1)]
        assert f"validated on {val_log} (after its " in result.stderr
        assert "(first 0.7)" not in result.stderr

    @pytest.mark.parametrize("extra", [
        ("--play-order", "2"), ("--deadzone-order", "1"), ("--play-thresholds", "0,0.5,1"),
    ])
    def test_with_fixed_orders_is_a_usage_error(self, fit_log, out, extra):
        result = invoke("identify", fit_log, "--orders", "auto", *extra, "-o", out / "m.json")
        assert_usage_error(result, "--orders", "--orders auto chooses N and L itself: drop "
                           "--play-order, --deadzone-order and the threshold lists")
        assert listing(out) == {}

    def test_a_number_is_a_usage_error(self, fit_log, out):
        result = invoke("identify", fit_log, "--orders", "5", "-o", out / "m.json")
        assert_usage_error(result, "--orders", "must be auto, got '5' (give --play-order and "
                           "--deadzone-order for fixed orders)")
        assert listing(out) == {}

    def test_max_play_order_below_one_leaves_no_candidate(self, fit_log, out):
        result = invoke("identify", fit_log, "--orders", "auto", "--max-play-order", 0,
                        "-o", out / "m.json")
        assert_data_error(result, "the order bounds leave no candidate: N in [1, 0], "
                                  "L in [0, 6]")
        assert listing(out) == {}

    def test_empty_bounds_are_a_data_error(self, fit_log, out):
        config = out.parent / "empty.toml"
        config.write_text("[orders]\nplay = [3, 2]\n")
        result = invoke("identify", fit_log, "--orders", "auto", "--max-deadzone-order", 1,
                        "-c", config, "-o", out / "m.json")
        line = assert_data_error(result, "the order bounds leave no candidate: N in [3, 2], "
                                         "L in [0, 1]")
        assert "the order bounds leave no candidate" in line
        assert listing(out) == {}

    def test_malformed_bounds_are_a_data_error(self, fit_log, out):
        config = out.parent / "malformed.toml"
        config.write_text("[orders]\nplay = []\n")
        result = invoke("identify", fit_log, "--orders", "auto", "-c", config,
                        "-o", out / "m.json")
        assert_data_error(result, f"{config}: [orders] play must be two integers [from, to] "
                                  "with from >= 1, got []")
        assert listing(out) == {}

    def test_malformed_bounds_with_max_play_order_are_a_data_error(self, fit_log, out):
        config = out.parent / "malformed.toml"
        config.write_text("[orders]\nplay = []\n")
        result = invoke("identify", fit_log, "--orders", "auto", "--max-play-order", 2,
                        "-c", config, "-o", out / "m.json")
        assert_data_error(result)
        assert "[orders] play must be two integers" in result.stderr
        assert listing(out) == {}


# ----------------------------------------------------------------------------- --thresholds
class TestThresholdMethods:
    @pytest.mark.parametrize("method", ["quantile", "optimize"])
    def test_method_in_the_fit_block(self, by_method, method):
        run = by_method(method)
        fit = run["document"]["fit"]
        assert fit["thresholds"] == method
        assert fit["loss"] == "l2"
        assert fit["status"] == "optimal"
        identify_config = run["document"]["provenance"]["config"]["identify"]
        assert identify_config["threshold_method"] == method
        assert identify_config["threshold_evaluations"] == 20
        assert f"(thresholds {method}, warm-up " in run["result"].stderr
        assert len(run["document"]["play"]["thresholds"]) == 3
        assert len(run["document"]["deadzone"]["thresholds"]) == 3
        assert read_model(str(run["path"])).model.is_invertible()

    def test_quantile_has_no_threshold_search(self, by_method):
        assert "threshold_search" not in by_method("quantile")["document"]["fit"]

    def test_optimize_has_a_threshold_search(self, by_method):
        run = by_method("optimize")
        search = run["document"]["fit"]["threshold_search"]
        assert set(search) == {"evaluations", "start_rms", "best_rms", "joint_iterations",
                               "joint_converged", "candidates"}
        assert 1 <= search["candidates"] <= 3
        assert 1 <= search["evaluations"] <= 20
        assert 0 < search["best_rms"] <= search["start_rms"]
        assert isinstance(search["joint_converged"], bool)
        assert "identify: threshold search" in stderr_lines(run["result"])

    def test_seed_is_used_and_recorded(self, by_method, workdir, fit_log, fast_config):
        """--seed reaches the search: the same seed gives the same model, another seed
        another search, and the provenance records it."""
        again = _run(workdir / "optimize-seed0.json", fit_log, "--thresholds", "optimize",
                     "-c", fast_config, "--seed", "0")
        other = _run(workdir / "optimize-seed3.json", fit_log, "--thresholds", "optimize",
                     "-c", fast_config, "--seed", "3")
        default = by_method("optimize")["document"]
        assert again["document"]["play"] == default["play"]
        assert other["document"]["provenance"]["config"]["identify"]["seed"] == 3
        assert other["document"]["fit"]["threshold_search"] != default["fit"]["threshold_search"]

    def test_bad_method_is_a_usage_error(self, fit_log, out):
        result = invoke("identify", fit_log, "--thresholds", "random", "-o", out / "m.json")
        assert_usage_error(result, "--thresholds", "'random' is not one of")
        assert listing(out) == {}

    @pytest.mark.parametrize("method", [
        "uniform",
        "quantile",
        "optimize",
    ])
    def test_predict_reproduces_the_fit(self, by_method, fit_log, method):
        """predict is the same evaluation on any log: on the identification log it gives the
        fit block's warm-up and metrics. Under optimize the fit's warm-up is the start
        thresholds' (every candidate had to forget by then): the model's own, which predict
        finds by itself, is not later, and given the fit's, predict scores the same samples."""
        run = by_method(method)
        fit = run["document"]["fit"]
        if method == "optimize":
            automatic = invoke("predict", run["path"], fit_log, "--json")
            assert_ok(automatic)
            assert json.loads(automatic.stdout)["warmup_s"] <= fit["warmup_s"]
            result = invoke("predict", run["path"], fit_log, "--json", "--warmup",
                            repr(fit["warmup_s"]))
        else:
            result = invoke("predict", run["path"], fit_log, "--json")
        assert_ok(result)
        predicted = json.loads(result.stdout)
        assert predicted["warmup_s"] == pytest.approx(fit["warmup_s"], abs=1e-12)
        assert predicted["metrics"]["samples"] == fit["samples"]
        assert predicted["metrics"]["nrmse_percent"] == pytest.approx(fit["nrmse_percent"],
                                                                      rel=1e-9)
        for key in METRIC_KEYS - {"samples", "nrmse_percent"}:
            assert predicted["metrics"][key] == pytest.approx(fit[key], rel=1e-9)


# ----------------------------------------------------------------------------- --loss
class TestLoss:
    def test_glitch_warning_on_stderr(self, huber):
        result = huber["result"]
        warnings = [line for line in stderr_lines(result) if line.startswith("Warning: ")]
        glitch = [line for line in warnings if "robust scales" in line]
        assert len(glitch) == 1, result.stderr
        line = glitch[0]
        assert line.startswith("Warning: 5 sample(s) lie beyond 8 robust scales (")
        assert " um) of the model, sensor glitches? t = 5 s (measured " in line
        assert line.endswith(": " + "; ".join(ADVICE["glitches"]))
        for t in ("5", "5.002", "5.004", "5.006", "5.008"):
            assert f"t = {t} s (measured " in line
        assert "more" not in line
        assert result.stdout == ""

    def test_glitches_in_the_fit_block(self, huber):
        fit = huber["document"]["fit"]
        assert fit["loss"] == "huber"
        assert huber["document"]["provenance"]["config"]["identify"]["loss"] == "huber"
        glitches = fit["glitches"]
        assert set(glitches) == {"robust_scale", "threshold", "count", "samples"}
        assert glitches["count"] == 5
        assert glitches["threshold"] == pytest.approx(8 * glitches["robust_scale"])
        assert [g["sample"] for g in glitches["samples"]] == list(GLITCH_ROWS)
        assert [g["time_s"] for g in glitches["samples"]] == pytest.approx(
            [k * DT for k in GLITCH_ROWS], abs=1e-9)
        for g in glitches["samples"]:
            assert g["residual"] > glitches["threshold"]

    def test_predict_names_the_glitches_of_any_log(self, huber, glitch_log):
        result = invoke("predict", huber["path"], glitch_log, "--json")
        assert_ok(result)
        glitches = json.loads(result.stdout)["glitches"]
        assert glitches["count"] == 5
        assert [entry["sample"] for entry in glitches["samples"]] == list(GLITCH_ROWS)
        warnings = [line for line in stderr_lines(result) if "robust scales" in line]
        assert len(warnings) == 1 and warnings[0].startswith("Warning: 5 sample(s) lie beyond")

    def test_clean_log_has_no_glitches(self, split):
        fit = split["document"]["fit"]
        assert fit["loss"] == "l2"
        assert fit["glitches"]["count"] == 0
        assert fit["glitches"]["samples"] == []
        assert "robust scales" not in split["result"].stderr

    def test_bad_loss_is_a_usage_error(self, fit_log, out):
        result = invoke("identify", fit_log, "--loss", "bogus", "-o", out / "m.json")
        assert_usage_error(result, "--loss", "'bogus' is not one of 'l2', 'huber'")
        assert listing(out) == {}
