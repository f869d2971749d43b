"""Identification through a first-order lag (identify --bandwidth-per-s), and every consumer
of a model identified that way: predict, compensate, validation, the report, export-c and the
dynamics command."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from msmatool.cli import app
from msmatool.errors import ConfigError, ModelError
from msmatool.formats.modelfile import (
    QUASI_STATIC_KEY, model_from_dict, quasi_static_lambda, read_model,
)
from msmatool.hysteresis.identification import IdentificationSettings, identify, identify_logs
from msmatool.hysteresis.lagged import (
    noise_gain, quasi_static_output, search_bandwidth, through_lag,
)
from msmatool.hysteresis.validation import validate_log
from tests.cli_helpers import read_output_csv, runner
from tests.test_identify import excitation, reference_model

#: lambda* of the reference logs, 1/s (a 12.5 ms time constant, 2.5 samples at 200 Hz)
TRUE_BANDWIDTH = 80.0


def lagged_log(n=8000, dt=5e-3, bandwidth=TRUE_BANDWIDTH, input_offset=0.2, noise=0.0, seed=0):
    """The known MPIM's output through a known lag: (time, current, displacement), for an
    excitation centred on ``input_offset``."""
    time, current = excitation(n, dt, input_offset)
    static = reference_model().predict(current)
    displacement = through_lag(time, static, bandwidth)
    if noise:
        displacement = displacement + noise * np.random.default_rng(seed).standard_normal(n)
    return time, current, displacement


def known_thresholds():
    truth = reference_model()
    return dict(play_thresholds=tuple(truth.play.thresholds),
                deadzone_thresholds=tuple(truth.deadzone.inverse().thresholds),
                input_offset=truth.input_offset)


# -- the lag and its inverse ----------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(steps=st.lists(st.floats(1e-4, 0.05), min_size=2, max_size=60),
       values=st.lists(st.floats(-1e3, 1e3), min_size=61, max_size=61),
       bandwidth=st.floats(0.1, 5e3))
def test_the_lag_undoes_its_inverse(steps, values, bandwidth):
    time = np.concatenate([[0.0], np.cumsum(steps)])
    displacement = np.array(values[:time.size])
    static = quasi_static_output(time, displacement, bandwidth)
    back = through_lag(time, static, bandwidth, start=displacement[0])
    scale = max(1.0, float(np.max(np.abs(displacement))))
    # the inverse divides by 1 - d: its round trip loses at most that factor of round-off
    gain = max(1.0, 1.0 / -math.expm1(-bandwidth * min(steps)))
    np.testing.assert_allclose(back, displacement, rtol=0, atol=1e-12 * scale * gain)


def test_the_lag_is_the_plants_zero_order_hold():
    """x_{k+1} = d x_k + (1 - d) u_k, the recursion of control/lag.py for uniform steps."""
    from msmatool.control.lag import first_order_lag

    time = np.arange(500) * 2e-3
    driving = np.sin(7 * time) + 0.1 * np.cos(31 * time)
    np.testing.assert_allclose(through_lag(time, driving, 250.0, start=0.3),
                               first_order_lag(driving, math.exp(-250.0 * 2e-3), 0.3),
                               rtol=0, atol=1e-14)


def test_the_noise_gain_is_that_of_the_difference():
    rng = np.random.default_rng(3)
    time = np.arange(200_000) * 5e-3
    noise = rng.standard_normal(time.size)
    amplified = quasi_static_output(time, noise, 70.0)[:-1]
    assert np.std(amplified) == pytest.approx(noise_gain(5e-3, 70.0), rel=0.01)


def test_the_search_finds_the_minimum_of_a_smooth_score():
    calls = []

    def score(bandwidth):
        calls.append(bandwidth)
        return (math.log(bandwidth / 123.0)) ** 2 + 1.0

    search = search_bandwidth(score, 5e-3)
    assert search.chosen_per_s == pytest.approx(123.0, rel=3e-3)
    assert not search.at_edge
    assert len(calls) == len(search.bandwidths_per_s) == len(set(calls)) <= 30
    assert search.rms_errors[search.bandwidths_per_s.index(search.chosen_per_s)] == min(
        search.rms_errors)


def test_the_search_says_when_the_best_is_at_its_edge():
    search = search_bandwidth(lambda bandwidth: 1.0 / bandwidth, 5e-3)
    assert search.at_edge
    assert search.chosen_per_s == pytest.approx(3.0 / 5e-3)


# -- identification -------------------------------------------------------------------------

def test_a_known_lagged_mpim_is_recovered_with_its_lag_given():
    time, current, displacement = lagged_log()
    result = identify(time, current, displacement, IdentificationSettings(
        bandwidth_per_s=TRUE_BANDWIDTH, **known_thresholds()))
    truth = reference_model()
    ratio = result.model.play.weights / truth.play.weights
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-6)
    assert result.model.offset == pytest.approx(truth.offset, abs=1e-6)
    assert result.fit.max_error_percent_of_range < 1e-3  # the metrics are through the lag
    np.testing.assert_allclose(result.predicted, displacement, atol=1e-6)


def test_without_the_lag_the_same_log_is_fitted_worse():
    time, current, displacement = lagged_log()
    static = identify(time, current, displacement, IdentificationSettings(**known_thresholds()))
    lagged = identify(time, current, displacement, IdentificationSettings(
        bandwidth_per_s=TRUE_BANDWIDTH, **known_thresholds()))
    assert static.fit.nrmse_percent > 100 * lagged.fit.nrmse_percent


@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_the_searched_lag_is_the_true_one(noise):
    time, current, displacement = lagged_log(noise=noise)
    result = identify(time, current, displacement, IdentificationSettings(
        bandwidth_per_s="auto", **known_thresholds()))
    assert result.settings.bandwidth_per_s == pytest.approx(
        TRUE_BANDWIDTH, rel=0.005 if noise == 0 else 0.05)
    search = result.bandwidth_search
    assert search.chosen_per_s == result.settings.bandwidth_per_s
    assert result.fit.rms_error == min(search.rms_errors)
    assert not search.at_edge and not result.warnings


def test_several_logs_each_keep_their_own_lag():
    """The lag restarts at each log (never across the gap), and per-log offsets stay exact."""
    first = lagged_log(6000)
    time, current, displacement = lagged_log(5000, input_offset=-0.1)
    second = (time, current, displacement + 4.0)
    result = identify_logs([first, second], IdentificationSettings(
        bandwidth_per_s=TRUE_BANDWIDTH, offsets="per-log", **known_thresholds()))
    assert [entry.fit.max_error_percent_of_range < 1e-3 for entry in result.logs] == [True] * 2
    assert result.logs[1].offset - result.logs[0].offset == pytest.approx(4.0, abs=1e-6)


def _known_family():
    """Two logs of a known family through the known lag, and the settings that know its
    thresholds: the reference model's plays without dead zones at 20 °C, and at 40 °C their
    weights 10 % larger and the offset 2 higher."""
    from dataclasses import replace

    from msmatool.hysteresis.mpim import PrandtlIshlinskii, Superposition

    reference = reference_model()
    truth = replace(reference, deadzone=Superposition(np.array([0.0]), np.array([1.0])))
    warm = replace(truth, play=PrandtlIshlinskii(truth.play.thresholds,
                                                 1.1 * truth.play.weights),
                   offset=truth.offset + 2.0)
    logs = []
    for model in (truth, warm):
        time, current = excitation(5000, 5e-3, 0.2)
        logs.append((time, current, through_lag(time, model.predict(current),
                                                TRUE_BANDWIDTH)))
    known = dict(play_thresholds=tuple(truth.play.thresholds), deadzone_order=0,
                 input_offset=truth.input_offset)
    return logs, known


def test_a_family_is_identified_through_a_searched_lag():
    from msmatool.hysteresis.family_fit import identify_family

    logs, known = _known_family()
    result = identify_family(logs, [20.0, 40.0], (20.0, 40.0), IdentificationSettings(
        bandwidth_per_s="auto", **known))
    assert result.settings.bandwidth_per_s == pytest.approx(TRUE_BANDWIDTH, rel=0.005)
    search = result.bandwidth_search
    assert search.chosen_per_s == result.settings.bandwidth_per_s
    # every candidate is a whole family fit, scored on the measured logs through its lag
    assert result.fit.rms_error == min(search.rms_errors)
    static = identify_family(logs, [20.0, 40.0], (20.0, 40.0),
                             IdentificationSettings(**known))
    # what the lag is worth, for the family (not for one model of both temperatures)
    assert search.rms_error_without_lag == static.fit.rms_error
    for entry, without in zip(result.logs, static.logs):
        assert entry.fit.nrmse_percent < min(0.01, 0.01 * without.fit.nrmse_percent)


@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, math.nan, "fast", True])
def test_a_bad_bandwidth_is_refused(value):
    with pytest.raises(ConfigError, match="bandwidth_per_s"):
        IdentificationSettings(bandwidth_per_s=value)


def test_validation_runs_through_the_lag():
    time, current, displacement = lagged_log()
    result = identify(time, current, displacement, IdentificationSettings(
        bandwidth_per_s=TRUE_BANDWIDTH, **known_thresholds()))
    held_time, held_current, held = lagged_log(3000, input_offset=-0.2)
    static = validate_log(result.model, held_time, held_current, held, "held", 1.0)
    through = validate_log(result.model, held_time, held_current, held, "held", 1.0,
                           bandwidth_per_s=TRUE_BANDWIDTH)
    assert through.fit.max_error_percent_of_range < 1e-3 < static.fit.nrmse_percent


# -- the model file and the commands --------------------------------------------------------

def write_log(path, log, header="time [s],current [A],displacement [um]"):
    time, current, displacement = log
    rows = "\n".join(f"{t:.6f},{i:.12g},{x:.12g}" for t, i, x in zip(time, current, displacement))
    path.write_text(f"{header}\n{rows}\n")
    return str(path)


@pytest.fixture(scope="module")
def lagged_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lagged")
    log = write_log(folder / "log.csv", lagged_log())
    held = write_log(folder / "held.csv", lagged_log(3000, input_offset=-0.2))
    model = folder / "model.json"
    known = known_thresholds()
    done = runner.invoke(app, [
        "identify", log, "--bandwidth-per-s", "auto", "--warmup", "2", "--validate", held,
        "--play-thresholds", ",".join(repr(float(v)) for v in known["play_thresholds"]),
        "--deadzone-thresholds", ",".join(repr(float(v)) for v in known["deadzone_thresholds"]),
        "--input-offset", repr(float(known["input_offset"])), "-o", str(model)])
    assert done.exit_code == 0, done.stderr
    return {"folder": folder, "log": log, "held": held, "model": str(model),
            "identify": done}


def test_identify_writes_the_lag_into_the_dynamics_block(lagged_files):
    document = json.loads(open(lagged_files["model"]).read())
    block = document["dynamics"]
    assert block[QUASI_STATIC_KEY] is True and block["source"] == "identify"
    assert block["lambda"] == pytest.approx(TRUE_BANDWIDTH, rel=0.005)
    assert block["fit"]["chosen_by"] == "search"
    assert block["fit"]["search"]["candidates"] == len(block["fit"]["search"]["rms_errors"])
    assert document["provenance"]["config"]["identify"]["bandwidth_per_s"] == "auto"
    stderr = lagged_files["identify"].stderr
    assert f"lambda* = {block['lambda']:.4g} 1/s" in stderr
    assert "the model is the quasi-static characteristic" in stderr
    # the validation log is scored through the lag too
    assert document["fit"]["validation"]["nrmse_percent"] < 0.01


def test_predict_runs_through_the_lag(lagged_files, tmp_path):
    out = tmp_path / "predicted.csv"
    done = runner.invoke(app, ["predict", lagged_files["model"], lagged_files["held"],
                               "--warmup", "1", "-o", str(out)])
    assert done.exit_code == 0, done.stderr
    assert "through its lag (lambda* = " in done.stderr
    table = read_output_csv(out)
    assert np.max(np.abs(table["error"].to_numpy()[200:])) < 5e-3  # of a 50 um stroke


def test_compensate_inverts_the_lag_too(lagged_files, tmp_path):
    time = np.arange(2000) * 5e-3
    desired = 3.0 + 8.0 * np.sin(2 * np.pi * 0.7 * time) + 2.0 * np.sin(2 * np.pi * 2.3 * time)
    trajectory = tmp_path / "desired.csv"
    trajectory.write_text("time [s],displacement [um]\n" + "\n".join(
        f"{t:.6f},{x:.12g}" for t, x in zip(time, desired)) + "\n")
    out = tmp_path / "input.csv"
    done = runner.invoke(app, ["compensate", lagged_files["model"], str(trajectory), "--check",
                               "-o", str(out)])
    assert done.exit_code == 0, done.stderr
    assert "through the inverse of its lag" in done.stderr
    table = read_output_csv(out)
    assert np.max(np.abs(table["round_trip_error"])) < 1e-9
    # the current drives the known lagged actuator along the desired displacement
    bandwidth = quasi_static_lambda(read_model(lagged_files["model"]))
    actuator = through_lag(time, reference_model().predict(table["input"].to_numpy()),
                           bandwidth, start=desired[0])
    assert np.max(np.abs(actuator - desired)) < 0.05


def test_the_dynamics_command_keeps_a_quasi_static_model_quasi_static(lagged_files, tmp_path):
    steps_time = np.arange(6000) * 5e-3
    steps = 0.2 + np.repeat([0.0, 1.2, -0.8, 0.5, 1.5, -1.2], 1000)
    log = write_log(tmp_path / "steps.csv",
                    (steps_time, steps, through_lag(steps_time, reference_model().predict(steps),
                                                     TRUE_BANDWIDTH)))
    out = tmp_path / "with_dynamics.json"
    done = runner.invoke(app, ["dynamics", log, "-m", lagged_files["model"], "-o", str(out)])
    assert done.exit_code == 0, done.stderr
    block = json.loads(out.read_text())["dynamics"]
    assert block[QUASI_STATIC_KEY] is True and block["source"] == log
    assert block["lambda"] == pytest.approx(TRUE_BANDWIDTH, rel=0.01)
    assert "Warning: the model was identified through a lag of lambda* = " in done.stderr
    assert f"identify again with --bandwidth-per-s {block['lambda']:.4g}" in done.stderr


def test_export_c_says_the_model_is_quasi_static(lagged_files, tmp_path):
    done = runner.invoke(app, ["export-c", lagged_files["model"], "-o", str(tmp_path / "c")])
    assert done.exit_code == 0, done.stderr
    header = (tmp_path / "c" / "msma_model.h").read_text()
    assert " * Identified through a first-order lag, lambda* = " in header
    assert " * them u2[k] = (xd[k+1] - d xd[k]) / (1 - d), d = exp(-lambda* dt)" in header
    plain = tmp_path / "plain.json"
    runner.invoke(app, ["identify", lagged_files["log"], "-o", str(plain), "-q"])
    runner.invoke(app, ["export-c", str(plain), "-o", str(tmp_path / "c2")])
    assert "first-order lag" not in (tmp_path / "c2" / "msma_model.h").read_text()


def test_a_given_lag_is_recorded_as_given(lagged_files, tmp_path):
    out = tmp_path / "given.json"
    done = runner.invoke(app, ["identify", lagged_files["log"], "--bandwidth-per-s", "80",
                               "-o", str(out)])
    assert done.exit_code == 0, done.stderr
    block = json.loads(out.read_text())["dynamics"]
    assert block["lambda"] == 80.0 and block["fit"] == {"chosen_by": "given"}
    assert "lambda* = 80 1/s (time constant 12.5 ms, given)" in done.stderr


def test_none_overrides_a_configured_lag(lagged_files, tmp_path):
    config = tmp_path / "lag.toml"
    config.write_text('[identify]\nbandwidth_per_s = "auto"\n')
    out = tmp_path / "none.json"
    done = runner.invoke(app, ["identify", lagged_files["log"], "-c", str(config),
                               "--bandwidth-per-s", "none", "-o", str(out), "-q"])
    assert done.exit_code == 0, done.stderr
    assert "dynamics" not in json.loads(out.read_text())


@pytest.mark.parametrize("value, message", [
    ("fast", "must be a number of 1/s > 0, auto or none, got 'fast'"),
    ("0", "must be a number of 1/s > 0, auto or none, got '0'"),
    ("-5", "must be a number of 1/s > 0, auto or none, got '-5'"),
    ("inf", "must be a number of 1/s > 0, auto or none, got 'inf'"),
])
def test_a_bad_bandwidth_option_is_a_usage_error(lagged_files, tmp_path, value, message):
    out = tmp_path / "never.json"
    done = runner.invoke(app, ["identify", lagged_files["log"], "--bandwidth-per-s", value,
                               "-o", str(out)])
    assert done.exit_code == 2
    assert message in " ".join(done.stderr.replace("│", " ").split())
    assert done.stdout == "" and not out.exists()


def test_a_bad_configured_bandwidth_is_refused(lagged_files, tmp_path):
    config = tmp_path / "bad.toml"
    config.write_text('[identify]\nbandwidth_per_s = "slow"\n')
    done = runner.invoke(app, ["identify", lagged_files["log"], "-c", str(config)])
    assert done.exit_code == 1
    assert ('[identify] bandwidth_per_s must be "none", "auto" or a number of 1/s, got '
            "'slow'") in done.stderr


def test_a_broken_quasi_static_flag_is_refused(lagged_files):
    document = json.loads(open(lagged_files["model"]).read())
    document["dynamics"][QUASI_STATIC_KEY] = "yes"
    with pytest.raises(ModelError, match="'dynamics.quasi_static_model' must be true or false"):
        quasi_static_lambda(model_from_dict(document))
    document["dynamics"][QUASI_STATIC_KEY] = False
    assert quasi_static_lambda(model_from_dict(document)) is None
    # the lambda of a flagged block is checked as every reader of the block checks it
    from msmatool.errors import DataError
    from msmatool.workflows.inputs import model_lambda

    document["dynamics"].update({QUASI_STATIC_KEY: True, "lambda": "fast"})
    broken = model_from_dict(document)
    for read in (quasi_static_lambda, model_lambda):
        with pytest.raises(DataError) as error:
            read(broken)
        assert str(error.value) == ("the model file's dynamics.lambda must be a finite number "
                                    "> 0, got 'fast'")


def test_orders_auto_chooses_the_lag_first(lagged_files, tmp_path):
    out = tmp_path / "orders.json"
    done = runner.invoke(app, ["identify", lagged_files["log"], "--bandwidth-per-s", "auto",
                               "--orders", "auto", "--max-play-order", "3",
                               "--max-deadzone-order", "1", "--jobs", "1", "-o", str(out)])
    assert done.exit_code == 0, done.stderr
    document = json.loads(out.read_text())
    assert document["dynamics"]["fit"]["chosen_by"] == "search"
    assert document["dynamics"]["lambda"] == pytest.approx(TRUE_BANDWIDTH, rel=0.05)
    assert document["provenance"]["config"]["identify"]["bandwidth_per_s"] == "auto"


def test_piezo_runs_share_one_lagged_model(piezo_dir):
    """The two shared piezo runs, identified as one model with per-log offsets through a
    searched lag: each within 10 % of its own model's nrmse (issue 12's target)."""
    from msmatool.workflows.inputs import LogSpec

    logs = []
    for name in ("Model_Vi_Do.dat", "Test_Vi_Do_Di.dat"):
        signals = LogSpec(str(piezo_dir / name), {"input": "0", "output": "4"},
                          rate_hz=200.0).read()
        logs.append((signals.time, signals.values["input"], signals.values["output"]))
    lag = IdentificationSettings(warmup_s=1.0, bandwidth_per_s="auto")
    joint = identify_logs(logs, IdentificationSettings(warmup_s=1.0, bandwidth_per_s="auto",
                                                       offsets="per-log"))
    for log, entry in zip(logs, joint.logs):
        own = identify(*log, lag)
        assert entry.fit.nrmse_percent <= 1.10 * own.fit.nrmse_percent
    assert 50.0 < joint.settings.bandwidth_per_s < 100.0


def test_a_batch_manifest_gives_each_log_its_lag(lagged_files, tmp_path):
    from tests.test_batch import summary_rows

    (tmp_path / "logs.csv").write_text(
        "log,name,bandwidth_per_s\n"
        f"{lagged_files['log']},searched,auto\n"
        f"{lagged_files['log']},given,80\n"
        f"{lagged_files['log']},without,none\n"
        f"{lagged_files['log']},broken,quick\n")
    out = tmp_path / "out"
    done = runner.invoke(app, ["batch", "identify", "--manifest", str(tmp_path / "logs.csv"),
                               "-o", str(out), "--jobs", "1"])
    assert done.exit_code == 1
    rows = summary_rows(out)
    assert [row["status"] for row in rows] == ["ok", "ok", "ok", "error"]
    assert rows[3]["error"] == ("manifest line 5: column bandwidth_per_s: must be a number of "
                                "1/s > 0, auto or none, got 'quick'")
    searched = json.loads((out / "searched.json").read_text())["dynamics"]
    assert searched["fit"]["chosen_by"] == "search"
    assert float(rows[0]["bandwidth_per_s"]) == pytest.approx(searched["lambda"], rel=1e-5)
    assert float(rows[1]["bandwidth_per_s"]) == 80.0 and rows[2]["bandwidth_per_s"] == ""
    assert json.loads((out / "given.json").read_text())["dynamics"]["lambda"] == 80.0
    assert "dynamics" not in json.loads((out / "without.json").read_text())


def test_identify_json_gives_the_lag(lagged_files):
    done = runner.invoke(app, ["identify", lagged_files["log"], "--bandwidth-per-s", "80",
                               "--json", "-q"])
    assert done.exit_code == 0, done.stderr
    printed = json.loads(done.stdout)
    assert printed["dynamics"]["lambda"] == 80.0
    assert printed["dynamics"][QUASI_STATIC_KEY] is True
    plain = json.loads(runner.invoke(app, ["identify", lagged_files["log"], "--json",
                                           "-q"]).stdout)
    assert "dynamics" not in plain


def test_the_report_scores_a_lagged_model_through_its_lag(lagged_files, tmp_path):
    out = tmp_path / "report.md"
    done = runner.invoke(app, ["report", lagged_files["model"], lagged_files["held"],
                               "--format", "md", "-o", str(out), "-q"])
    assert done.exit_code == 0, done.stderr
    text = out.read_text()
    bandwidth = quasi_static_lambda(read_model(lagged_files["model"]))
    assert f"through the first-order lag it was identified with (λ\\* = {bandwidth:.4g}" in text
    assert "Identified through a first-order lag, and scored through it: " in text
    # the caption's nrmse is the lagged prediction's: tiny on a log of the known lagged model
    nrmse = float(text.split("nrmse ")[1].split(" %")[0])
    assert nrmse < 0.01


def test_a_slow_lag_is_warned_about():
    time, current, displacement = lagged_log()
    result = identify(time, current, displacement, IdentificationSettings(
        bandwidth_per_s=5.0, **known_thresholds()))
    assert any("lambda* = 5 1/s is slow against the sampling (a time constant of 40 samples)"
               in warning for warning in result.warnings)
    fine = identify(time, current, displacement, IdentificationSettings(
        bandwidth_per_s=TRUE_BANDWIDTH, **known_thresholds()))
    assert not any("slow against the sampling" in warning for warning in fine.warnings)


def test_the_lag_restarts_at_the_first_scored_sample():
    """A warm-up whose input leaves the fitted range must not reach the scored samples
    through the lag: the lag starts again there, from the measured displacement."""
    from msmatool.hysteresis.lagged import predicted_through_lag

    time = np.arange(10) * 5e-3
    static = np.array([1e4, 1e4, 1e4, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    measured = np.ones(10)
    predicted = predicted_through_lag(time, static, TRUE_BANDWIDTH, measured, 3)
    np.testing.assert_array_equal(predicted[3:], np.ones(7))
    np.testing.assert_array_equal(predicted[:3], through_lag(time, static, TRUE_BANDWIDTH)[:3])
    # nothing left out: from the first measured sample
    assert predicted_through_lag(time, static, TRUE_BANDWIDTH, measured + 2, 0)[0] == 3.0


def test_a_steps_log_gives_its_lag_back():
    """The demo's step log (the synthetic actuator, lambda* = 250 1/s): its warm-up drives the
    actuator outside the range fitted after it, and the search still finds the plant's lag."""
    from pathlib import Path

    from msmatool.workflows.inputs import LogSpec

    signals = LogSpec(str(Path(__file__).resolve().parents[1] / "data" / "msma_steps.csv"),
                      {"input": "current", "output": "displacement"}).read()
    result = identify(signals.time, signals.values["input"], signals.values["output"],
                      IdentificationSettings(bandwidth_per_s="auto"))
    assert result.settings.bandwidth_per_s == pytest.approx(250.0, rel=0.02)
    assert result.fit.rms_error < 0.35  # the sensor's 0.3 um and little else


# -- where the lag starts, and every path that scores through it ----------------------------

def not_at_rest_log(start_offset=100.0):
    """The known lagged MPIM, its actuator 100 um away from rest at the first sample: a
    prediction from rest is wrong for a few time constants, one restarted at the measured
    displacement is exact."""
    time, current = excitation(4000, 5e-3)
    static = reference_model().predict(current)
    return time, current, through_lag(time, static, TRUE_BANDWIDTH, start=static[0] + start_offset)


def test_evaluation_restarts_the_lag_after_the_warm_up():
    from msmatool.hysteresis.evaluate import evaluate_model

    time, current, measured = not_at_rest_log()
    # 10 samples of warm-up: 4 time constants, so from rest 2 um would be left
    evaluation = evaluate_model(reference_model(), time, current, measured, warmup_s=0.05,
                                bandwidth_per_s=TRUE_BANDWIDTH)
    assert evaluation.fit.max_error_percent_of_range < 1e-9
    from_rest = through_lag(time, reference_model().predict(current), TRUE_BANDWIDTH)
    assert abs(from_rest[10] - measured[10]) > 1.0


def test_a_family_validation_restarts_the_lag_after_the_warm_up():
    from msmatool.hysteresis.family import MPIMFamily
    from msmatool.hysteresis.validation import validate_family_log

    truth = reference_model()
    family = MPIMFamily(
        temperatures_c=np.array([20.0, 40.0]), play_thresholds=truth.play.thresholds,
        play_weights=np.array([truth.play.weights] * 2),
        deadzone_thresholds=truth.deadzone.thresholds,
        deadzone_weights=np.array([truth.deadzone.weights] * 2),
        offsets=np.array([truth.offset] * 2), input_offset=truth.input_offset)
    time, current, measured = not_at_rest_log()
    validation = validate_family_log(family, time, current, measured, np.full(time.size, 30.0),
                                     "held", 0.05, bandwidth_per_s=TRUE_BANDWIDTH)
    assert validation.fit.max_error_percent_of_range < 1e-9


def test_a_split_is_validated_through_the_lag():
    time, current, displacement = lagged_log()
    from msmatool.hysteresis.validation import validate_split

    result = identify(time[:5600], current[:5600], displacement[:5600], IdentificationSettings(
        bandwidth_per_s=TRUE_BANDWIDTH, **known_thresholds()))
    through = validate_split(result.model, time, current, displacement, 5600, "log", 0.7,
                             bandwidth_per_s=TRUE_BANDWIDTH)
    assert through.fit.max_error_percent_of_range < 1e-3


def test_identify_split_and_orders_validate_through_the_lag(lagged_files, tmp_path):
    """--split and --orders auto: the validation block scores the model through its lag (a
    validation without the lag would be far worse on this lagged log)."""
    from msmatool.hysteresis.validation import validate_split
    from msmatool.workflows.inputs import LogSpec

    signals = LogSpec(lagged_files["log"], {"input": "current", "output": "displacement"}).read()
    time, current, measured = signals.time, signals.values["input"], signals.values["output"]
    for extra in ([], ["--orders", "auto", "--max-play-order", "3", "--max-deadzone-order",
                       "1", "--jobs", "1"]):
        out = tmp_path / f"split{len(extra)}.json"
        done = runner.invoke(app, ["identify", lagged_files["log"], "--bandwidth-per-s", "80",
                                   "--split", "0.7", *extra, "-o", str(out), "-q"])
        assert done.exit_code == 0, done.stderr
        document = read_model(str(out))
        cut = int(np.searchsorted(time - time[0], 0.7 * (time[-1] - time[0])))
        through = validate_split(document.model, time, current, measured, cut, "log", 0.7,
                                 bandwidth_per_s=80.0)
        static = validate_split(document.model, time, current, measured, cut, "log", 0.7)
        written = document.fit.validation.nrmse_percent
        assert written == pytest.approx(through.fit.nrmse_percent, rel=1e-12)
        assert abs(written - static.fit.nrmse_percent) > 0.1 * static.fit.nrmse_percent


def test_a_family_validates_through_its_lag(tmp_path):
    """identify LOG... --temperature ... --validate: the validation block is the family's
    prediction through the lag, as predict gives it."""
    logs = []
    for index, (scale, shift) in enumerate(((1.0, 0.0), (1.1, 2.0))):
        time, current, displacement = lagged_log(5000)
        rows = "\n".join(f"{t:.6f},{i:.12g},{x * scale + shift:.12g},{20.0 + 20 * index}"
                         for t, i, x in zip(time, current, displacement))
        logs.append(tmp_path / f"at{index}.csv")
        logs[-1].write_text("time [s],current [A],displacement [um],temperature [C]\n"
                            + rows + "\n")
    time, current, displacement = lagged_log(3000, input_offset=-0.2)
    held = tmp_path / "held.csv"
    held.write_text("time [s],current [A],displacement [um],temperature [C]\n" + "\n".join(
        f"{t:.6f},{i:.12g},{x * 1.05 + 1.0:.12g},30" for t, i, x in zip(time, current,
                                                                       displacement)) + "\n")
    out = tmp_path / "family.json"
    done = runner.invoke(app, ["identify", *map(str, logs), "--temperature-column",
                               "temperature", "--bandwidth-per-s", "80", "--validate",
                               str(held), "-o", str(out), "-q"])
    assert done.exit_code == 0, done.stderr
    written = json.loads(out.read_text())["fit"]["validation"]["nrmse_percent"]
    predicted = runner.invoke(app, ["predict", str(out), str(held), "--temperature-column",
                                    "temperature", "--json", "-q"])
    assert predicted.exit_code == 0, predicted.stderr
    assert written == pytest.approx(json.loads(predicted.stdout)["metrics"]["nrmse_percent"],
                                    rel=1e-9)


def test_glitches_are_found_on_the_measured_displacement():
    time, current, displacement = lagged_log()
    displacement = displacement.copy()
    displacement[3000] += 25.0
    result = identify(time, current, displacement, IdentificationSettings(
        bandwidth_per_s=TRUE_BANDWIDTH, loss="huber", **known_thresholds()))
    assert result.glitches is not None
    listed = {int(sample): measured for sample, _, measured, _ in result.glitches.samples}
    assert listed[3000] == displacement[3000]  # the measured value, not the quasi-static one


def test_a_log_without_a_lag_is_told_so(tmp_path):
    """A log with no lag at all: the static fit beats the best lag tried (a one-sample delay
    at the grid's fast edge), and identify says so, with --orders auto too (which searches
    the lag first)."""
    time, current = excitation(6000, 5e-3)
    log = write_log(tmp_path / "static.csv", (time, current, reference_model().predict(current)))
    for extra in ([], ["--orders", "auto", "--max-play-order", "2", "--max-deadzone-order",
                       "1", "--jobs", "1"]):
        out = tmp_path / f"m{len(extra)}.json"
        done = runner.invoke(app, ["identify", log, "--bandwidth-per-s", "auto", *extra,
                                   "-o", str(out)])
        assert done.exit_code == 0, done.stderr
        text = " ".join(done.stderr.split())
        assert "Warning: the logs fit better without a lag (rms error " in text
        assert "; give --bandwidth-per-s none" in text
        assert "at the edge of the searched range" not in text  # the other advice is moot
        search = json.loads(out.read_text())["dynamics"]["fit"]["search"]
        assert search["rms_error_without_lag"] < min(search["rms_errors"])


def test_a_lag_slower_than_the_grid_is_at_its_edge():
    time, current, displacement = lagged_log(bandwidth=0.5)  # a time constant of 400 samples
    result = identify(time, current, displacement, IdentificationSettings(
        bandwidth_per_s="auto", **known_thresholds()))
    search = result.bandwidth_search
    assert search.at_edge and search.chosen_per_s == pytest.approx(0.01 / 5e-3)
    # so slow a lag leaves the displacement out of phase with the current: without the lag
    # the log is refused (its output seems to fall as the input rises), so nothing compares
    assert search.rms_error_without_lag is None
    assert any("is at the edge of the searched range (a lag slower than a hundred samples "
               "may fit better)" in warning for warning in result.warnings)


def test_the_summary_says_what_the_lag_is_worth(lagged_files):
    stderr = " ".join(lagged_files["identify"].stderr.split())
    document = json.loads(open(lagged_files["model"]).read())
    without = document["dynamics"]["fit"]["search"]["rms_error_without_lag"]
    assert f"{without:.4g} um without the lag" in stderr
    assert without > 100 * document["fit"]["rms_error"]


def test_the_search_reports_every_candidate_once():
    seen = []
    search = search_bandwidth(lambda bandwidth: (math.log(bandwidth / 77.0)) ** 2, 5e-3,
                              lambda stage, done, total: seen.append((done, total)))
    assert seen[-1][0] == seen[-1][1] == len(search.bandwidths_per_s)
    assert [done for done, _ in seen[:-1]] == list(range(len(search.bandwidths_per_s)))
