"""The controller on the user's own actuator (``--plant``) through the CLI: the default plant,
a twin, units, fractional scenarios, the tune file's record of its plant, and bad input."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import pytest

from msmatool.workflows.demo import demo_data_path
from msmatool.formats.modelfile import read_model
from msmatool.warning_texts import warned

from .cli_helpers import assert_data_error, assert_ok, assert_usage_error, flat, invoke
from .cli_helpers import read_output_csv

OPENLOOP = demo_data_path("msma_openloop.csv")
STEPS = demo_data_path("msma_steps.csv")
PIEZO = Path(__file__).resolve().parents[2] / "shared" / "data" / "piezo-aye-ang" / "Model_Vi_Do.dat"
PIEZO_LOG = ["--input-column", "0", "--output-column", "4", "--rate", "200", "--input-unit", "V",
             "--warmup", "1"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("plant")


@pytest.fixture(scope="module")
def model(folder):
    """The demo model without a dynamics block, and with one."""
    plain, with_lambda = folder / "model.json", folder / "model_lambda.json"
    assert_ok(invoke("identify", OPENLOOP, "-o", plain, "-q", "--play-order", 3,
                     "--deadzone-order", 1))
    assert_ok(invoke("dynamics", STEPS, "-m", plain, "-o", with_lambda, "-q"))
    return {"plain": plain, "lambda": with_lambda}


def test_the_default_plant_is_the_model_itself_with_a_note(model, folder):
    result = invoke("simulate", "-m", model["lambda"], "--duration", 6, "--json")
    assert_ok(result)
    text = flat(result.stderr)
    assert f"Note: plant {model['lambda']}: lambda*" in text
    assert "the optimistic case" in text and "--plant TWIN.json" in text
    metrics = json.loads(result.stdout)["metrics"]
    span = read_model(str(model["lambda"])).fit.output_range
    assert metrics["steady_state_band"] <= 0.005 * (span[1] - span[0])


def test_a_plant_without_lambda_says_how_to_get_it(model, folder):
    target = folder / "never.csv"
    result = invoke("simulate", "-m", model["plain"], "-o", target)
    assert_data_error(result, f"{model['plain']}: a plant needs lambda* and the model file has "
                              "no dynamics block: give --bandwidth-per-s, or add it with "
                              "msmatool dynamics STEP_LOG -m MODEL -o MODEL")
    assert not target.exists()
    assert_ok(invoke("simulate", "-m", model["plain"], "--bandwidth-per-s", 250, "--duration",
                     0.5, "-q"))


@pytest.mark.parametrize("arguments, option, message", [
    (["--current-limits", "2,1"], "--current-limits", "the input limits leave no room: 2 >= 1"),
    (["--current-limits", "1"], "--current-limits", "give two numbers LO,HI, got 1"),
    (["--plant", "synthetic", "--bandwidth-per-s", "300"], "--bandwidth-per-s",
     "the synthetic plant takes its settings from [plant]"),
])
def test_bad_plant_options_are_usage_errors(model, folder, arguments, option, message):
    target = folder / "never.csv"
    result = invoke("simulate", "-m", model["lambda"], *arguments, "-o", target)
    assert_usage_error(result, option, message)
    assert not target.exists()


def test_bad_plants_are_data_errors(model, folder, tmp_path):
    document = json.loads(Path(model["lambda"]).read_text())
    other_schema = tmp_path / "schema.json"
    other_schema.write_text(json.dumps({**document, "schema": "msmatool.mpim/9"}))
    volts = tmp_path / "volts.json"
    volts.write_text(json.dumps({**document, "units": {"input": "V", "output": "um"}}))
    far = tmp_path / "far.toml"
    far.write_text("[scenario]\nlevels_um = [300.0, 5000.0]\n")
    target = folder / "never.csv"
    cases = [
        (["-m", model["lambda"], "--plant", other_schema], "unsupported schema 'msmatool.mpim/9'"),
        (["-m", volts, "--plant", "synthetic"],
         f"the plant (synthetic) has its input in A but the controller model {volts} in V"),
        (["-m", model["lambda"], "--plant", volts],
         f"the plant ({volts}) has its input in V but the controller model "
         f"{model['lambda']} in A"),
        (["-m", model["lambda"], "-c", far], "scenario level 2 (5000 um) lies outside what "
                                             f"the plant ({model['lambda']}) reaches"),
    ]
    for arguments, message in cases:
        line = assert_data_error(invoke("simulate", *arguments, "-o", target))
        assert message in line, line
        assert not target.exists()


def test_fractional_levels_follow_the_plants_range(model, folder):
    run = folder / "run.csv"
    assert_ok(invoke("simulate", "-m", model["lambda"], "--duration", 6, "-o", run, "-q"))

    reference = read_output_csv(run)["reference"]
    low, high = read_model(str(model["lambda"])).fit.output_range
    assert reference.iloc[0] == pytest.approx(low + 0.40 * (high - low), rel=1e-12)
    assert reference.iloc[-1] == pytest.approx(low + 0.65 * (high - low), rel=1e-12)


def test_tune_records_its_plant_and_export_c_takes_the_gains(model, folder):
    gains = folder / "gains.toml"
    result = invoke("tune", "-m", model["plain"], "--plant", model["lambda"], "--budget", 3,
                    "--scenario", "steps", "-o", gains, "--json")
    assert_ok(result)
    text = gains.read_text()
    assert f"# plant: {model['lambda']}" in text and "# plant_sha256: " in text
    tuned = tomllib.loads(text)["controller"]
    low, high = read_model(str(model["lambda"])).fit.input_range
    assert (tuned["input_min"], tuned["input_max"]) == (low, high)  # the plant's limits
    out = folder / "c"
    assert_ok(invoke("export-c", model["plain"], "-c", gains, "-o", out, "-q"))
    assert f"{tuned['alpha_per_s']!r}" in (out / "msma_model.c").read_text()


@pytest.mark.skipif(not PIEZO.exists(), reason="../shared/data/piezo-aye-ang is not present")
def test_piezo_controller_on_its_twin(folder):
    piezo, twin = folder / "piezo.json", folder / "twin.json"
    assert_ok(invoke("identify", PIEZO, *PIEZO_LOG, "-o", piezo, "-q"))
    assert_ok(invoke("identify", PIEZO, *PIEZO_LOG, "--thresholds", "optimize", "--play-order",
                     8, "--deadzone-order", 4, "-o", twin, "-q"))
    result = invoke("simulate", "-m", piezo, "--plant", twin, "--bandwidth-per-s", 300,
                    "--json")
    assert_ok(result)
    assert "input 0 .. 3.6 V" in result.stderr and "assumed drift" in result.stderr
    band = json.loads(result.stdout)["metrics"]["steady_state_band"]
    low, high = read_model(str(twin)).fit.output_range
    assert band <= 0.005 * (high - low)  # issue 11: <= 0.5 % of the range


# ----------------------------------------------------------------------------- a gains file's
#                                                                               [tuned] section
@pytest.fixture(scope="module")
def tuned(model, folder):
    """Gains tuned for the demo model on its twin with λ*, printed on stdout (``-o -``)."""
    result = invoke("tune", "-m", model["plain"], "--plant", model["lambda"], "--budget", 2,
                    "--scenario", "steps", "-c", _short(folder), "-o", "-", "-q")
    assert_ok(result)
    assert not Path("-").exists()
    gains = folder / "tuned.toml"
    gains.write_text(result.stdout)
    return gains


def _short(folder):
    config = folder / "short.toml"
    config.write_text("[scenario]\nduration_s = 1.0\n")
    return config


def test_tune_says_what_its_gains_were_tuned_for(tuned, model):
    from msmatool.workflows.inputs import model_sha256

    section = tomllib.loads(tuned.read_text())["tuned"]
    assert section == {"model": str(model["plain"]),
                       "model_sha256": model_sha256(str(model["plain"])),
                       "plant": str(model["lambda"]),
                       "plant_sha256": model_sha256(str(model["lambda"])),
                       "input_unit": "A", "output_unit": "um"}


def test_gains_tuned_in_other_units_are_refused_everywhere(tuned, model, folder, tmp_path):
    volts = tmp_path / "volts.toml"
    volts.write_text(tuned.read_text().replace('input_unit = "A"', 'input_unit = "V"'))
    expected = (f"{volts}: its gains were tuned for {model['plain']} on {model['lambda']}, an "
                f"actuator with its input in V and its output in um; {model['plain']} has them "
                "in A and um: neither the gains nor the input limits carry over (tune again "
                "for it)")
    target = tmp_path / "never"
    for arguments in (["simulate", "-m", model["plain"], "--plant", model["lambda"], "-c", volts,
                       "-o", target],
                      ["export-c", model["plain"], "-c", volts, "-o", target],
                      ["tune", "-m", model["plain"], "--plant", model["lambda"], "-c", volts,
                       "--budget", 1, "-o", target]):
        assert_data_error(invoke(*arguments), expected)
        assert not target.exists()


def test_gains_used_for_another_model_or_plant_are_flagged(tuned, model, folder, tmp_path):
    result = invoke("simulate", "-m", model["lambda"], "--plant", "synthetic", "-c", tuned,
                    "--duration", 0.2, "-o", tmp_path / "run.csv")
    assert_ok(result)
    text = flat(result.stderr)
    assert "Warning: " + warned("gains_other_model", f"{tuned} was tuned for the model "
                                f"{model['plain']}, not {model['lambda']}, so its gains and "
                                "input limits are that model's") in text
    assert "Warning: " + warned("gains_other_plant", f"{tuned} was tuned on the plant "
                                f"{model['lambda']}; this run's plant is synthetic") in text
    # where they were tuned for: nothing to say
    result = invoke("simulate", "-m", model["plain"], "--plant", model["lambda"], "-c", tuned,
                    "--duration", 0.2, "-o", tmp_path / "same.csv")
    assert_ok(result)
    assert "Warning" not in result.stderr
    result = invoke("export-c", model["lambda"], "-c", tuned, "-o", tmp_path / "c")
    assert_ok(result)
    assert f"Warning: {tuned} was tuned for the model {model['plain']}" in flat(result.stderr)


@pytest.mark.parametrize("section, message", [
    ('[tuned]\nmodel = "m.json"\n', "[tuned] lacks model_sha256, plant, plant_sha256, "
                                    "input_unit, output_unit"),
    ('[tuned]\nmodel = 3\nmodel_sha256 = "x"\nplant = "p"\nplant_sha256 = "-"\n'
     'input_unit = "A"\noutput_unit = "um"\n', "[tuned] model = 3 has the wrong type "
                                               "(expected a string)"),
    ('[tuned]\nmodle = "m.json"\n', "unknown key 'modle' in [tuned] (known: input_unit, model, "
                                    "model_sha256, output_unit, plant, plant_sha256)"),
])
def test_a_malformed_tuned_section_is_refused(section, message, model, tmp_path):
    config = tmp_path / "gains.toml"
    config.write_text(section)
    assert_data_error(invoke("export-c", model["plain"], "-c", config, "-o", tmp_path / "c"),
                      f"{config}: {message}")


def test_a_gains_file_of_an_older_tune_is_read_as_before(tuned, model, tmp_path):
    older = tmp_path / "older.toml"
    older.write_text(tuned.read_text().split("\n# what these gains")[0] + "\n")
    assert "[tuned]" not in older.read_text()
    result = invoke("export-c", model["lambda"], "-c", older, "-o", tmp_path / "c")
    assert_ok(result)
    assert "Warning" not in result.stderr


def test_a_plain_replay_simulates_no_plant_and_needs_no_lambda(model, folder, tmp_path):
    run = tmp_path / "run.csv"
    assert_ok(invoke("simulate", "-m", model["plain"], "--bandwidth-per-s", 250, "--duration",
                     0.3, "-o", run, "-q"))
    result = invoke("replay", run, "-m", model["plain"], "--json")  # no λ* anywhere
    assert_ok(result)
    assert json.loads(result.stdout)["metrics"]["max_abs_input_difference"] <= 1e-9
    assert_usage_error(invoke("replay", run, "-m", model["plain"], "--bandwidth-per-s", 250),
                       "--bandwidth-per-s", "is for --closed-loop: without it the record's "
                       "measurements stand for the plant")


def test_a_phase_the_run_does_not_reach_is_a_dash_in_the_summary(model, tmp_path):
    result = invoke("simulate", "-m", model["lambda"], "--scenario", "sines", "--duration", 0.5,
                    "-o", tmp_path / "run.csv")
    assert_ok(result)
    assert "None" not in result.stderr
    assert re.search(r"rms_heating\s+-\n", result.stderr)


@pytest.mark.parametrize("text", ['m"q\\b😀é.json', "x\x7fy\nz\t", "plain.json"])
def test_a_tuned_section_holds_any_file_name_as_toml(text):
    from msmatool.formats.config import toml_string

    assert tomllib.loads(f"name = {toml_string(text)}")["name"] == text


def test_gains_tuned_on_the_model_itself_are_the_same_plant_from_any_path(model, tmp_path,
                                                                          monkeypatch):
    gains = tmp_path / "own.toml"
    assert_ok(invoke("tune", "-m", model["lambda"], "--budget", 1, "--scenario", "steps",
                     "-c", _short(tmp_path), "-o", gains, "-q"))
    from msmatool.workflows.inputs import model_sha256

    section = tomllib.loads(gains.read_text())["tuned"]
    assert section["plant_sha256"] == model_sha256(str(model["lambda"]))  # the model's own
    monkeypatch.chdir(model["lambda"].parent)
    for plant in ([], ["--plant", model["lambda"].name]):  # another spelling, the same file
        result = invoke("simulate", "-m", f"./{model['lambda'].name}", *plant, "-c", gains,
                        "--duration", 0.2, "-o", tmp_path / "run.csv")
        assert_ok(result)
        assert "Warning" not in result.stderr


def test_a_plain_replay_checks_the_plant_s_units(model, tmp_path):
    run = tmp_path / "run.csv"
    assert_ok(invoke("simulate", "-m", model["lambda"], "--duration", 0.2, "-o", run, "-q"))
    volts = tmp_path / "volts.json"
    document = json.loads(Path(model["plain"]).read_text())
    document["units"]["input"] = "V"
    volts.write_text(json.dumps(document))
    assert_data_error(invoke("replay", run, "-m", model["lambda"], "--plant", volts),
                      f"the plant ({volts}) has its input in V but the controller model "
                      f"{model['lambda']} in A")
