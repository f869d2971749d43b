"""Issue 15's leftovers, through typer's CliRunner (stdout and stderr apart) and the library:

- run CSVs record the controller model's SHA-256 in a leading ``# model_sha256:`` line, and
  ``replay`` warns when the model it is given is another one (a note where the run records
  none);
- extreme but valid inputs never let a raw numpy RuntimeWarning reach stderr: each is a
  one-line error or a finite result (checked with warnings turned into errors);
- models with tiny, still invertible weights: no division by zero in the compiled controller
  (the loop's divergence check reports the state instead), and a model whose inverse does not
  exist in double precision is refused at load time, naming the weight.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from msmatool.control.inverse_compensator import _pim_inverse, _superposition_inverse
from msmatool.control.tracking import root_mean_square, tracking_summary
from msmatool.workflows.demo import demo_data_path
from msmatool.errors import ModelError
from msmatool.formats.logs import read_table
from msmatool.formats.modelfile import model_from_dict, read_model
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition
from msmatool.workflows.simulate import RunPreamble, is_sha256, read_run_preamble
from msmatool.warning_texts import warned

from .cli_helpers import assert_data_error, assert_ok, flat, invoke
from .cli_helpers import read_output_csv

OPENLOOP = str(demo_data_path("msma_openloop.csv"))
STEPS = str(demo_data_path("msma_steps.csv"))
TRAJECTORY = str(demo_data_path("desired_trajectory.csv"))
EXIT_CODES = {0, 1, 2, 3}


def invoke_strict(*args, input=None):
    """``invoke`` with every warning an error: a RuntimeWarning escapes as an exception (and
    fails :func:`assert_clean`) instead of being printed."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return invoke(*args, input=input)


def assert_clean(result):
    """An exit code of the contract, no exception but SystemExit, no warning on stderr; on
    failure nothing on stdout and one ``Error:`` line."""
    context = (result.exit_code, result.stdout[:300], result.stderr[-600:],
               repr(result.exception))
    assert result.exit_code in EXIT_CODES, context
    assert result.exception is None or isinstance(result.exception, SystemExit), context
    # no raw Python warning (msmatool's own "Warning: ..." lines are part of the contract)
    assert not re.search(r"\w+Warning\b", result.stderr), context
    assert "Traceback" not in result.stderr, context
    if result.exit_code != 0:
        assert result.stdout == "", context
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("Error: "), context


def sha256_of(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def edited_model(source, path, edit, rebuild=True):
    """The model file ``source`` with ``edit(document)`` applied, its inverse recomputed from
    the edited forward parameters (so that the reader's inverse check lets them through)."""
    document = json.loads(Path(source).read_text())
    edit(document)
    if rebuild:
        forward = {key: value for key, value in document.items() if key != "inverse"}
        document = {**model_from_dict(forward).to_dict(),
                    **{key: forward[key] for key in ("dynamics",) if key in forward}}
    path.write_text(json.dumps(document))
    return path


def scaled(block, factor, key="weights"):
    def edit(document):
        document[block][key] = [value * factor for value in document[block][key]]
    return edit


def edited_csv(source, path, edit, rows=None):
    frame = read_output_csv(source)
    if rows is not None:
        frame = frame.iloc[rows].reset_index(drop=True)
    edit(frame)
    frame.to_csv(path, index=False, float_format="%.17g")
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A model with a dynamics block (N = 2, L = 1), a second model, and a short run of the
    first (0.2 s of steps on itself as the plant)."""
    folder = tmp_path_factory.mktemp("hardening")
    static = folder / "static.json"
    assert_ok(invoke("identify", OPENLOOP, "--play-order", 2, "--deadzone-order", 1,
                     "-o", static, "-q"))
    model = folder / "model.json"
    assert_ok(invoke("dynamics", STEPS, "-m", static, "-o", model, "-q"))
    other_static, other = folder / "other-static.json", folder / "other.json"
    assert_ok(invoke("identify", OPENLOOP, "--play-order", 3, "--deadzone-order", 1,
                     "-o", other_static, "-q"))
    assert_ok(invoke("dynamics", STEPS, "-m", other_static, "-o", other, "-q"))
    run = folder / "run.csv"
    assert_ok(invoke("simulate", "-m", model, "--duration", 0.2, "-o", run, "-q"))
    return {"folder": folder, "model": model, "other": other, "run": run}


# ----------------------------------------------------------------------------- run CSVs
class TestRunRecordsTheModel:
    def test_the_first_line_is_the_models_sha256_and_the_input_limits(self, files):
        first = files["run"].read_text().splitlines()[0]
        low, high = read_model(str(files["model"])).fit.input_range  # its own plant's
        assert first == (f"# model_sha256: {sha256_of(files['model'])}; input_min [A]: "
                         f"{low!r}; input_max [A]: {high!r}; adapt: true")
        assert read_run_preamble(files["run"].read_bytes(), "run") == RunPreamble(
            sha256_of(files["model"]), (low, high), "A", adapt=True)

    def test_a_preamble_of_an_older_msmatool_gives_its_sha256_alone(self, files):
        sha = sha256_of(files["model"])
        assert read_run_preamble(f"# model_sha256: {sha}\ntime,x\n".encode(), "old.csv") == \
            RunPreamble(sha)

    @pytest.mark.parametrize("fields, message", [
        ("input_min [A]: -2; input_max [A]: x", "its preamble's input_max must be a finite "
                                                  "number, got 'x'"),
        ("input_min [A]: -2", "its preamble's input_max must be a finite number, got 'none'"),
        ("input_min [A]: 2; input_max [A]: -2", "its preamble's input limits must increase, "
                                                  "got 2 and -2"),
        ("input_min [A]: -2; input_max [V]: 2", "its preamble's input limits need one unit"),
        ("input_min: -2; input_max: 2", "its preamble's input limits need one unit"),
        ("input_min [A]: -2; input_max [A]: 2; adapt: maybe",
         "its preamble's adapt must be true or false, got 'maybe'"),
    ])
    def test_broken_recorded_limits_are_one_error(self, files, tmp_path, fields, message):
        broken = tmp_path / "limits.csv"
        lines = files["run"].read_text().splitlines(keepends=True)
        broken.write_text(f"# model_sha256: {sha256_of(files['model'])}; {fields}\n"
                          + "".join(lines[1:]))
        line = assert_data_error(invoke("replay", broken, "-m", files["model"]))
        assert line.startswith(f"Error: {broken}: {message}"), line

    def test_replay_takes_the_limits_the_run_recorded(self, files, tmp_path):
        # a run simulated on the synthetic plant (+-2 A), replayed without --plant: the
        # controller gets the recorded limits, not the model's identified range
        run = tmp_path / "synthetic.csv"
        assert_ok(invoke("simulate", "-m", files["model"], "--plant", "synthetic",
                         "--duration", 0.2, "-o", run, "-q"))
        assert read_run_preamble(run.read_bytes(), "run").input_limits == (-2.0, 2.0)
        result = invoke("replay", run, "-m", files["model"], "--json", "-q")
        assert_ok(result)
        assert json.loads(result.stdout)["metrics"]["max_abs_input_difference"] == 0.0
        narrowed = invoke("replay", run, "-m", files["model"], "--current-limits",
                          "-0.5,0.5", "--json", "-q")  # given limits still win
        assert_ok(narrowed)
        assert json.loads(narrowed.stdout)["metrics"]["max_abs_input_difference"] > 0.1

    def test_pandas_numpy_and_our_reader_read_the_columns(self, files):
        # as the README reads it: pandas keeps the units in the names, numpy folds them in
        frame = pd.read_csv(files["run"], comment="#")
        assert list(frame.columns[:4]) == ["time [s]", "reference [um]", "desired [um]",
                                           "position [um]"]
        assert len(frame) == 400 and np.isfinite(frame.to_numpy()).all()
        array = np.genfromtxt(files["run"], delimiter=",", names=True, skip_header=1)
        assert array.dtype.names[:4] == ("time_s", "reference_um", "desired_um", "position_um")
        np.testing.assert_array_equal(array["position_um"], frame["position [um]"].to_numpy())
        table = read_table(str(files["run"]))
        assert table.names == tuple(read_output_csv(files["run"]).columns)
        assert table.units[:6] == ("s", "um", "um", "um", "um", "A")
        np.testing.assert_array_equal(table.columns[table.find("input", "input")],
                                      frame["input [A]"].to_numpy())

    def test_csv_on_stdout_has_the_line_too(self, files):
        result = invoke("simulate", "-m", files["model"], "--duration", 0.2, "-o", "-", "-q")
        assert_ok(result)
        assert result.stdout == files["run"].read_text()

    def test_replay_output_records_the_model_replayed_with(self, files, tmp_path):
        out = tmp_path / "replayed.csv"
        result = invoke("replay", files["run"], "-m", files["other"], "-o", out, "-q")
        assert_ok(result)
        assert read_run_preamble(out.read_bytes(), "out").model_sha256 == sha256_of(files["other"])
        assert "input_difference" in read_output_csv(out).columns

    def test_report_reads_a_run_with_the_line(self, files, tmp_path):
        result = invoke("report", files["model"], files["run"], "--format", "md",
                        "-o", tmp_path / "report.md", "-q")
        assert_ok(result)
        assert "run" in (tmp_path / "report.md").read_text()


class TestReplayChecksTheModel:
    def test_same_model_no_warning_no_note(self, files):
        result = invoke("replay", files["run"], "-m", files["model"], "--json")
        assert_ok(result)
        assert "Warning" not in result.stderr and "Note" not in result.stderr
        assert json.loads(result.stdout)["metrics"]["max_abs_input_difference"] <= 1e-9

    def test_another_model_warns_on_stderr_only(self, files):
        result = invoke("replay", files["run"], "-m", files["other"], "--json")
        assert_ok(result)
        json.loads(result.stdout)  # stdout: the JSON document alone
        warning = [line for line in result.stderr.splitlines() if line.startswith("Warning:")]
        expected = "Warning: " + warned(
            "run_other_model", f"{files['run']} was recorded with another model (SHA-256 "
            f"{sha256_of(files['model'])[:12]}…, {files['other']} is "
            f"{sha256_of(files['other'])[:12]}…), so the replayed currents will not match the "
            "record's")
        assert warning == [expected]

    def test_another_model_in_closed_loop(self, files):
        result = invoke("replay", files["run"], "-m", files["other"], "--closed-loop")
        assert_ok(result)
        assert result.stdout == ""
        assert "was recorded with another model" in result.stderr
        assert "the re-run's controller is not the record's" in result.stderr

    def test_another_model_through_stdin(self, files):
        result = invoke("replay", "-", "-m", files["other"], input=files["run"].read_bytes())
        assert_ok(result)
        assert "Warning: <stdin> was recorded with another model" in result.stderr

    def test_a_model_file_changed_since_the_run_warns(self, files, tmp_path):
        changed = tmp_path / "model.json"
        changed.write_text(files["model"].read_text() + "\n")  # same model, other bytes
        result = invoke("replay", files["run"], "-m", changed)
        assert_ok(result)
        assert "was recorded with another model" in result.stderr

    def test_quiet_keeps_the_warning(self, files):
        # --quiet silences progress and summaries; a warning is about the result
        result = invoke("replay", files["run"], "-m", files["other"], "-q")
        assert_ok(result)
        assert result.stdout == ""
        assert result.stderr.startswith(f"Warning: {files['run']} was recorded with another "
                                        "model")
        assert len(result.stderr.splitlines()) == 1

    def test_an_old_run_without_the_line_is_read_with_a_note(self, files, tmp_path):
        old = tmp_path / "old.csv"
        old.write_text("".join(files["run"].read_text().splitlines(keepends=True)[1:]))
        for model in (files["model"], files["other"]):
            result = invoke("replay", old, "-m", model, "--json")
            assert_ok(result)
            assert "Warning" not in result.stderr
            assert (f"Note: {old} records no model SHA-256 (a run CSV of an older msmatool or "
                    f"of another tool): whether it was recorded with {model} cannot be "
                    "checked") in result.stderr.splitlines()

    @pytest.mark.parametrize("line", ["# model_sha256: 1234", "# model_sha256:",
                                      "# model_sha256: " + "G" * 64])
    def test_a_broken_sha256_line_warns(self, files, tmp_path, line):
        broken = tmp_path / "broken.csv"
        lines = files["run"].read_text().splitlines(keepends=True)
        broken.write_text(line + "\n" + "".join(lines[1:]))
        result = invoke("replay", broken, "-m", files["model"])
        assert_ok(result)
        assert f"Warning: {broken}: its model_sha256 line holds no SHA-256" in result.stderr

    def test_the_line_is_found_after_a_bom_and_other_comments(self, files):
        sha = sha256_of(files["model"])
        head = f"\ufeff# written by a bench script\n\n# model_sha256: {sha}\ntime,x\n"
        assert read_run_preamble(head.encode("utf-8"), "run").model_sha256 == sha
        assert read_run_preamble(head.encode("utf-16"), "run").model_sha256 == sha
        assert read_run_preamble(b"time,x\n# model_sha256: " + sha.encode(),
                                 "run").model_sha256 is None
        assert is_sha256(sha) and not is_sha256(sha.upper()) and not is_sha256(sha[:-1])


# ----------------------------------------------------------------------------- no RuntimeWarning
@pytest.fixture(scope="module")
def extreme(files):
    """Extreme but valid inputs: model files and logs, by name."""
    folder, model = files["folder"], files["model"]

    def set_key(key, value):
        return lambda document: document.__setitem__(key, value)

    def inverse_value(document):
        document["inverse"]["play"]["weights"][0] = -1e308

    def column(name, factor=None, value=None):
        def edit(frame):
            label = next(c for c in frame.columns if c.split(" [")[0] == name)
            frame[label] = frame[label] * factor if factor is not None else value
        return edit

    steps_rows = slice(1700, 2300)  # a current step in 600 rows, as the fuzz test uses
    return {
        "offset-1e308": edited_model(model, folder / "offset.json", set_key("offset", 1e308),
                                     rebuild=False),
        "thresholds-1e308": edited_model(model, folder / "thresholds.json",
                                         scaled("play", 1e308, "thresholds"), rebuild=False),
        "inverse-weight-minus-1e308": edited_model(model, folder / "inverse.json",
                                                   inverse_value, rebuild=False),
        "play-1e-200": edited_model(model, folder / "play-1e-200.json", scaled("play", 1e-200)),
        "deadzone-1e-200": edited_model(model, folder / "dz-1e-200.json",
                                        scaled("deadzone", 1e-200)),
        "play-1e-310": edited_model(model, folder / "play-1e-310.json",
                                    scaled("play", 1e-310), rebuild=False),
        "deadzone-1e-310": edited_model(model, folder / "dz-1e-310.json",
                                        scaled("deadzone", 1e-310), rebuild=False),
        "input-range-2e300": edited_model(
            model, folder / "range.json",
            lambda d: d["fit"].__setitem__("input_range", [-2e300, 2e300]), rebuild=False),
        "steps-flat": edited_csv(STEPS, folder / "flat.csv", column("displacement", value=250.0),
                                 steps_rows),
        "steps-x-1e300": edited_csv(STEPS, folder / "x1e300.csv",
                                    column("displacement", factor=1e300), steps_rows),
        "steps-i-1e300": edited_csv(STEPS, folder / "i1e300.csv", column("current", factor=1e300),
                                    steps_rows),
        "run-position-1e300": edited_csv(files["run"], folder / "run1e300.csv",
                                         column("position", factor=1e300)),
        "run-reference-position-1e9": edited_csv(
            files["run"], folder / "run1e9.csv",
            lambda f: f.update({"reference": f["reference"] * 1e9,
                                "position": f["position"] * 1e9})),
        "log-current-1e300": edited_csv(OPENLOOP, folder / "log-i1e300.csv",
                                        column("current", factor=1e300), slice(0, 3000)),
    }


# (command line with {names} of `extreme` and of `files`, exit code, a fragment of stderr)
EXTREME = [
    (["predict", "{offset-1e308}", OPENLOOP], 1, "cannot be represented in double precision"),
    (["compensate", "{thresholds-1e308}", TRAJECTORY], 1,
     "the play thresholds (largest 1.28e+308) and the input offset"),
    (["simulate", "-m", "{inverse-weight-minus-1e308}", "--duration", "0.2"], 1,
     "'inverse.play.weights' does not match the analytic inverse"),
    (["predict", "{play-1e-200}", OPENLOOP, "--json"], 0, ""),
    (["compensate", "{play-1e-200}", TRAJECTORY, "--check"], 0, ""),
    (["compensate", "{deadzone-1e-200}", TRAJECTORY, "--check"], 0, ""),
    (["simulate", "-m", "{play-1e-200}", "--plant", "synthetic", "--duration", "0.2"], 1,
     "the model's output does not change over the current limits"),
    (["predict", "{play-1e-310}", OPENLOOP], 1,
     "the play weights have no inverse in double precision: the inverse's weight p'_0 = 1/p_0"),
    (["export-c", "{deadzone-1e-310}", "-o", "{folder}/c"], 1,
     "the dead-zone weights have no inverse in double precision: the inverse's weight w'_"),
    (["export-c", "{input-range-2e300}", "-o", "{folder}/c"], 1,
     "the current limits' half-range is 2e+300, outside 1e-150..1e+150"),
    (["simulate", "-m", "{model}", "--current-limits", "-1e300,1e300", "--duration", "0.2"], 1,
     "the current limits' half-range is 1e+300"),
    (["dynamics", "{steps-flat}", "-m", "{model}"], 1,
     "the displacement is constant: there is no step response to fit"),
    (["dynamics", "{steps-x-1e300}", "-m", "{model}"], 1, "the displacement reaches 3.68e+302"),
    (["dynamics", "{steps-i-1e300}", "-m", "{model}"], 1,
     "the model's output for the log's current reaches"),
    (["replay", "{run-position-1e300}", "-m", "{model}", "--closed-loop", "--json"], 0, ""),
    (["replay", "{run-reference-position-1e9}", "-m", "{model}"], 1,
     "the loop diverged at t = "),
    (["identify", "{log-current-1e300}", "--play-order", "2", "--deadzone-order", "1"], 1,
     "values this small or large cannot be normalized"),
]


@pytest.mark.parametrize("arguments, code, fragment", EXTREME,
                         ids=[" ".join(a[:2]) for a, _, _ in EXTREME])
def test_extreme_inputs_never_warn(files, extreme, tmp_path, arguments, code, fragment):
    names = {**{k: str(v) for k, v in files.items()}, **{k: str(v) for k, v in extreme.items()}}
    args = [a.format(**names) for a in arguments]
    if args[0] in ("predict", "compensate"):
        args += ["-o", str(tmp_path / "out.csv")]
    result = invoke_strict(*args, "-q")
    assert_clean(result)
    assert result.exit_code == code, (result.stderr, repr(result.exception))
    assert fragment in flat(result.stderr), result.stderr
    if code == 0 and "--json" in args:
        metrics = json.loads(result.stdout, parse_constant=lambda c: pytest.fail(c))
        assert metrics


def test_rms_cannot_overflow():
    assert root_mean_square(np.array([1e300, -1e300, 1e300])) == pytest.approx(1e300)
    assert root_mean_square(np.array([3e-320, 4e-320])) > 0
    assert root_mean_square(np.zeros(3)) == 0.0
    assert math.isinf(root_mean_square(np.array([1.0, math.inf])))
    values = np.random.default_rng(0).normal(size=1000)
    assert root_mean_square(values) == pytest.approx(np.sqrt(np.mean(values**2)), rel=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        summary = tracking_summary(np.array([1.7e308, -1.7e308]), 0.0)
    assert summary["rms_tracking_error"] == pytest.approx(1.7e308)


# ----------------------------------------------------------------------------- tiny weights
def test_tiny_weights_have_a_finite_inverse_that_round_trips():
    """Partial sums of 1e-200: their product underflows, the two-step division does not."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = MPIM(PrandtlIshlinskii([0.0, 0.5, 1.0], np.array([2.0, 1.0, 0.5]) * 1e-200),
                     Superposition([-1e-200, 0.0, 1e-200], [0.5, 1.0, 0.25]))
        inverse = model.inverse()
        current = np.sin(np.linspace(0, 12, 400)) * 1.5
        displacement = model.predict(current)
        back = inverse.compensate(displacement)
    assert np.all(np.isfinite(inverse.play.weights)) and np.all(np.isfinite(back))
    assert inverse.play.weights[0] == pytest.approx(0.5e200)
    np.testing.assert_allclose(model.predict(back), displacement, rtol=1e-9, atol=0)


@pytest.mark.parametrize("weights, message", [
    ([1e-309, 1.0], "p'_0 = 1/p_0 with p_0 = 1e-309 is beyond 1.8e+308"),
    # P_1 = 5e-316 > 0: invertible, but p'_1 = -(p_1 / P_1) / P_0 = 2e315
    ([1e-300, -1e-300 + 5e-316], "p'_1 = -p_1/(P_1 P_0) with p_1 = -1e-300"),
])
def test_a_play_inverse_beyond_double_precision_is_refused_by_name(weights, message):
    operator = PrandtlIshlinskii([0.0, 1.0], weights)
    assert operator.is_invertible()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ModelError, match="no inverse in double precision") as caught:
            operator.inverse()
    assert message in str(caught.value) and "too close to 0" in str(caught.value)


def test_a_deadzone_inverse_beyond_double_precision_is_refused_by_name():
    operator = Superposition([-1.0, 0.0, 1.0], [0.5, 1e-300, -1e-300 + 5e-316])
    assert operator.is_invertible()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ModelError, match=r"w'_1 = -w_1/\(W\+_1 W\+_0\)"):
            operator.inverse()


def test_compiled_inverse_does_not_divide_by_zero():
    """Partial sums or slopes that are not positive (the projection's floor lost to round-off
    in diverging estimates) give NaN, which the loops' divergence check reports."""
    thresholds = np.array([0.0, 0.5, 1.0])
    state = np.zeros(3)
    assert math.isnan(_pim_inverse(0.3, state, thresholds, np.array([5e8, -5e8, 0.0])))
    # W+_1 = w_0 + w_1 = 0: no inverse beyond d_1 = 1
    assert math.isnan(_superposition_inverse(5.0, np.array([-1.0, 0.0, 1.0]),
                                             np.array([1.0, 1.0, -1.0])))
    assert _superposition_inverse(0.5, np.array([-1.0, 0.0, 1.0]),
                                  np.array([1.0, 1.0, -1.0])) == 0.5
    # tiny partial sums: P_i P_{i-1} = 1e-340 underflows, the inverse stays finite and exact
    weights = np.array([2.0, 1.0, 0.5]) * 1e-170
    model = PrandtlIshlinskii(thresholds, weights)
    v = float(model.apply(np.array([0.0, 0.8]))[0][-1])
    assert _pim_inverse(v, np.zeros(3), thresholds, weights) == pytest.approx(0.8, rel=1e-12)


@pytest.mark.parametrize("block, factor", [("play", 1e-9), ("play", 1e-12),
                                           ("deadzone", 1e-12)])
def test_tiny_weights_in_the_controller_are_a_divergence_not_a_zero_division(
        files, tmp_path, block, factor):
    """The controller adapts a model 1e9 times too weak for the plant, with rates normalized
    by the model's own range: the estimates run away (a genuine divergence), and the loop
    says so with the state instead of stopping on a division by zero."""
    model = edited_model(files["model"], tmp_path / "tiny.json", scaled(block, factor))
    simulated = invoke_strict("simulate", "-m", model, "--plant", "synthetic", "--duration",
                              "0.2", "-q")
    replayed = invoke_strict("replay", files["run"], "-m", model, "-q")
    for result in (simulated, replayed):
        assert_clean(result)
    for result in (simulated, replayed) if factor < 1e-9 else (simulated,):
        line = assert_data_error(result)
        assert line.startswith("Error: the loop diverged at t = "), line
        assert "p_hat = [" in line and "ZeroDivisionError" not in line
    if factor == 1e-9:  # the replay's estimates stay in range
        assert replayed.exit_code == 0, replayed.stderr
