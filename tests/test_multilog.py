"""Several logs, one model (identify_logs) and temperature families (identify_family): known
models recovered, the plays kept apart between logs, the weighting, the CLI and its refusals."""

import json

import numpy as np
import pytest

from msmatool.formats.modelfile import read_model
from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.family_fit import identify_family
from msmatool.hysteresis.identification import IdentificationSettings, identify, identify_logs
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition
from msmatool.hysteresis.operators import SampledSignal, play_bank_rows, play_bank_sampled

from tests.cli_helpers import assert_data_error, assert_ok, assert_usage_error, invoke

PLAY_THRESHOLDS = (0.0, 0.3, 0.6, 0.9)


def _excitation(n=1500, seed=0, amplitude=1.0):
    rng = np.random.default_rng(seed)
    time = np.arange(n) * 0.01
    envelope = amplitude * (0.55 + 0.45 * np.cos(2 * np.pi * time / time[-1]))
    current = envelope * np.sin(2 * np.pi * 0.7 * time + rng.uniform(0, np.pi))
    current += 0.05 * np.sin(2 * np.pi * 3.1 * time)
    return time, current


def _model(offset=10.0):
    return MPIM(PrandtlIshlinskii(np.array(PLAY_THRESHOLDS), np.array([6.0, 2.0, 1.5, 1.0])),
                Superposition(np.array([-4.0, 0.0, 5.0]), np.array([0.4, 1.0, -0.3])),
                offset, 0.0)


def test_one_log_is_identify():
    time, current = _excitation()
    displacement = _model().predict(current)
    one = identify(time, current, displacement)
    many = identify_logs([(time, current, displacement)])
    assert np.array_equal(one.model.play.weights, many.model.play.weights)
    assert np.array_equal(one.model.deadzone.weights, many.model.deadzone.weights)
    assert one.model.offset == many.model.offset
    assert many.logs == ()


def test_concatenated_signals_keep_the_plays_apart():
    thresholds = np.array([0.0, 0.2, 0.5])
    first = np.sin(np.linspace(0, 9, 400))
    second = 0.3 + 0.6 * np.cos(np.linspace(0, 7, 300))
    rows = (slice(50, None, 3), slice(10, None, 2))
    joined = SampledSignal.concatenate([SampledSignal(first, rows[0]),
                                        SampledSignal(second, rows[1])])
    expected = np.vstack([play_bank_rows(first, thresholds, rows[0]),
                          play_bank_rows(second, thresholds, rows[1])])
    assert np.array_equal(play_bank_sampled(joined, thresholds), expected)
    # run across the gap, the second log's plays would remember the first
    across = play_bank_rows(np.concatenate([first, second]), thresholds, slice(0, None))
    assert not np.allclose(across[400 + 10::2], expected[len(range(50, 400, 3)):])


def test_per_log_offsets_are_recovered():
    """Two runs of one model whose sensor zero moved by 0.8: the weights and both offsets."""
    truth = _model()
    logs = []
    for seed, shift in ((1, 0.0), (2, 0.8)):
        time, current = _excitation(seed=seed)
        logs.append((time, current, truth.predict(current) + shift))
    settings = IdentificationSettings(play_thresholds=PLAY_THRESHOLDS,
                                      deadzone_thresholds=(-4.0, 0.0, 5.0), input_offset=0.0,
                                      offsets="per-log", warmup_s=2.0)
    result = identify_logs(logs, settings)
    offsets = [entry.offset for entry in result.logs]
    assert offsets == pytest.approx([10.0, 10.8], abs=1e-6)
    assert result.model.offset == pytest.approx(10.4, abs=1e-6)
    assert result.fit.nrmse_percent < 1e-5
    assert np.allclose(result.model.play.weights, truth.play.weights, rtol=1e-6)
    # one shared offset cannot fit both runs
    shared = identify_logs(logs, IdentificationSettings(
        play_thresholds=PLAY_THRESHOLDS, deadzone_thresholds=(-4.0, 0.0, 5.0),
        input_offset=0.0, warmup_s=2.0))
    assert shared.fit.nrmse_percent > 100 * result.fit.nrmse_percent


def test_equal_weighting_is_a_duplicated_short_log():
    """Equal weights on a log and one of half its length fit as the samples-weighted fit on
    the long log and the short one twice."""
    truth = _model()
    time, current = _excitation(n=1500, seed=3)  # 1400 rows after the warm-up, 2 x 700
    rng = np.random.default_rng(4)
    long_log = (time, current, truth.predict(current) + 0.05 * rng.standard_normal(time.size))
    short_time, short_current = _excitation(n=800, seed=5)
    short_log = (short_time, short_current,
                 1.1 * truth.predict(short_current) + 0.05 * rng.standard_normal(800))
    common = dict(warmup_s=1.0, input_offset=0.0, play_thresholds=PLAY_THRESHOLDS,
                  deadzone_thresholds=(-4.0, 0.0, 5.0))
    equal = identify_logs([long_log, short_log],
                          IdentificationSettings(log_weighting="equal", **common))
    duplicated = identify_logs([long_log, short_log, short_log],
                               IdentificationSettings(**common))
    samples = identify_logs([long_log, short_log], IdentificationSettings(**common))
    assert np.allclose(equal.model.play.weights, duplicated.model.play.weights, rtol=1e-5)
    assert not np.allclose(equal.model.play.weights, samples.model.play.weights, rtol=1e-3)


def _known_family():
    """A family with one dead zone per side whose forward breakpoints every knot shares."""
    return MPIMFamily(
        temperatures_c=[20.0, 35.0, 50.0], play_thresholds=np.array(PLAY_THRESHOLDS),
        play_weights=[[6.0, 2.0, 1.5, 1.0], [5.0, 2.2, 1.2, 0.8], [4.2, 2.5, 1.0, 0.6]],
        deadzone_thresholds=np.array([0.0]), deadzone_weights=[[1.0], [1.0], [1.0]],
        offsets=[10.0, 13.0, 17.0], input_offset=0.0)


def test_a_known_family_is_recovered():
    truth = _known_family()
    logs, temperatures = [], []
    for seed, temperature in zip((6, 7, 8), truth.temperatures_c):
        time, current = _excitation(seed=seed)
        logs.append((time, current, truth.predict(current, temperature)))
        temperatures.append(temperature)
    settings = IdentificationSettings(play_thresholds=PLAY_THRESHOLDS, deadzone_order=0,
                                      input_offset=0.0, warmup_s=2.0)
    result = identify_family(logs, temperatures, truth.temperatures_c, settings)
    family = result.model
    assert isinstance(family, MPIMFamily)
    assert np.allclose(family.play_weights, truth.play_weights, rtol=1e-6)
    assert np.allclose(family.offsets, truth.offsets, atol=1e-6)
    assert result.fit.nrmse_percent < 1e-5
    # between the knots it is the interpolated model; the pooled single model is far worse
    time, current = _excitation(seed=9)
    assert np.allclose(family.predict(current, 41.0), truth.predict(current, 41.0),
                       atol=1e-5)
    pooled = identify_logs(logs, settings)
    assert pooled.fit.nrmse_percent > 1.0


def test_a_temperature_column_assigns_samples_to_knots():
    truth = _known_family()
    time, current = _excitation(n=6000, seed=10)
    temperature = 20.0 + 30.0 * time / time[-1]
    displacement = truth.predict(current, temperature)
    settings = IdentificationSettings(play_thresholds=PLAY_THRESHOLDS, deadzone_order=0,
                                      input_offset=0.0, warmup_s=2.0, max_fit_samples=0)
    result = identify_family([(time, current, displacement)], [temperature],
                             truth.temperatures_c, settings)
    assert np.allclose(result.model.play_weights, truth.play_weights, rtol=1e-5)
    assert np.allclose(result.model.offsets, truth.offsets, atol=1e-5)


def test_smoothness_pulls_a_sparse_knot_towards_its_neighbours():
    truth = _known_family()
    logs = []
    for seed, temperature, n in ((11, 20.0, 1500), (12, 35.0, 260), (13, 50.0, 1500)):
        time, current = _excitation(n=n, seed=seed)
        rng = np.random.default_rng(seed)
        logs.append((time, current, truth.predict(current, temperature)
                     + 0.3 * rng.standard_normal(n)))
    settings = IdentificationSettings(play_thresholds=PLAY_THRESHOLDS, deadzone_order=0,
                                      input_offset=0.0, warmup_s=1.0)
    temperatures = list(truth.temperatures_c)
    free = identify_family(logs, temperatures, truth.temperatures_c, settings)
    stiff = identify_family(logs, temperatures, truth.temperatures_c, settings,
                            smoothness=10.0)
    straight = 0.5 * (stiff.model.play_weights[0] + stiff.model.play_weights[2])
    assert np.abs(stiff.model.play_weights[1] - straight).max() < \
        0.2 * np.abs(free.model.play_weights[1]
                     - 0.5 * (free.model.play_weights[0] + free.model.play_weights[2])).max()


def test_identified_family_round_trips_between_knots():
    truth = _known_family()
    logs = [(t, i, truth.predict(i, temperature)) for (t, i), temperature in
            zip((_excitation(seed=s) for s in (14, 15, 16)), truth.temperatures_c)]
    family = identify_family(logs, list(truth.temperatures_c), truth.temperatures_c,
                             IdentificationSettings(play_thresholds=PLAY_THRESHOLDS,
                                                    deadzone_order=0, input_offset=0.0,
                                                    warmup_s=2.0)).model
    rng = np.random.default_rng(17)
    time, current = _excitation(seed=18)
    for temperature in rng.uniform(20.0, 50.0, size=50):
        desired = family.predict(current, temperature)
        assert family.is_invertible() and family.at(temperature).is_invertible()
        back, _ = family.compensate(desired, temperature)
        assert np.allclose(family.predict(back, temperature), desired, atol=1e-9, rtol=0)
    moving = rng.uniform(20.0, 50.0, size=current.size)
    desired = family.predict(current, moving)
    back, _ = family.compensate(desired, moving)
    assert np.allclose(family.predict(back, moving), desired, atol=1e-9, rtol=0)


def test_family_refusals():
    truth = _known_family()
    time, current = _excitation()
    log = (time, current, truth.predict(current, 20.0))
    settings = IdentificationSettings(play_order=3, deadzone_order=0)
    from msmatool.errors import ConfigError, DataError

    with pytest.raises(ConfigError, match="strictly increasing without repeats, got 20, 20"):
        identify_family([log, log], [20.0, 20.0], [20.0, 20.0], settings)
    with pytest.raises(ConfigError, match="at least 2 knot temperatures, got 1"):
        identify_family([log], [20.0], [20.0], settings)
    with pytest.raises(DataError, match="no sample lies near the knot at 80 °C"):
        identify_family([log, log], [20.0, 35.0], [20.0, 35.0, 80.0], settings)
    with pytest.raises(DataError, match="2 temperatures for 1 logs"):
        identify_family([log], [20.0, 35.0], [20.0, 35.0], settings)
    bad = np.full(time.size, 20.0)
    bad[7] = np.nan
    with pytest.raises(DataError, match=r"log 1: the temperature is not finite at sample 7"):
        identify_family([log], [bad], [20.0, 35.0], settings)


# ----------------------------------------------------------------------------- the CLI
def _write_log(path, time, current, displacement, temperature=None, units=("A", "um")):
    columns = [time, current, displacement] + ([] if temperature is None else [temperature])
    header = f"time [s],current [{units[0]}],displacement [{units[1]}]"
    if temperature is not None:
        header += ",temperature [C]"
    np.savetxt(path, np.column_stack(columns), delimiter=",", header=header, comments="")
    return str(path)


@pytest.fixture
def family_logs(tmp_path):
    truth = _known_family()
    paths = []
    for seed, temperature in zip((20, 21, 22), truth.temperatures_c):
        time, current = _excitation(seed=seed)
        paths.append(_write_log(tmp_path / f"run_{temperature:g}.csv", time, current,
                                truth.predict(current, temperature),
                                np.full(time.size, temperature)))
    return paths


def test_cli_identifies_a_family(family_logs, tmp_path):
    out = tmp_path / "family.json"
    result = invoke("identify", *family_logs, "--temperature", "20,35,50", "--play-order", "3",
                    "--deadzone-order", "0", "-o", out)
    assert_ok(result)
    assert result.stdout == ""
    assert "identified a temperature family at 3 knots, N = 3, L = 0" in result.stderr
    assert "knots at 20, 35, 50 °C" in result.stderr
    family = read_model(str(out)).model
    assert isinstance(family, MPIMFamily)
    assert family.temperatures_c.tolist() == [20.0, 35.0, 50.0]
    document = json.loads(out.read_text())
    assert len(document["provenance"]["input_sha256"]) == 3
    assert [entry["source"] for entry in document["fit"]["logs"]] == family_logs


def test_a_family_file_knows_its_sensor_noise_and_serves_as_a_plant(tmp_path):
    from msmatool.workflows.control import PlantSpec, model_plant

    truth = _known_family()
    rng = np.random.default_rng(3)
    paths = []
    for seed, temperature in zip((40, 41, 42), truth.temperatures_c):
        time, current = _excitation(seed=seed)
        measured = truth.predict(current, temperature) + rng.normal(0.0, 0.05, time.size)
        paths.append(_write_log(tmp_path / f"noisy_{temperature:g}.csv", time, current,
                                measured, np.full(time.size, temperature)))
    out = tmp_path / "family.json"
    assert_ok(invoke("identify", *paths, "--temperature", "20,35,50", "--play-order", "3",
                     "--deadzone-order", "0", "-o", out, "-q"))
    document = read_model(str(out))
    assert document.fit.noise_rms == pytest.approx(0.05, rel=0.15)
    plant = model_plant(document, "family.json", PlantSpec(bandwidth_per_s=250.0), drift=None)
    assert plant.noise_rms == document.fit.noise_rms


def test_cli_several_logs_with_per_log_offsets(tmp_path):
    truth = _model()
    paths = []
    for seed, shift in ((30, 0.0), (31, 0.8)):
        time, current = _excitation(seed=seed)
        paths.append(_write_log(tmp_path / f"run{seed}.csv", time, current,
                                truth.predict(current) + shift))
    result = invoke("identify", *paths, "--offset", "per-log", "--json")
    assert_ok(result)
    fit = json.loads(result.stdout)["fit"]
    first, second = (entry["offset"] for entry in fit["logs"])
    assert second - first == pytest.approx(0.8, abs=0.01)  # the run-to-run offset
    assert f"{paths[1]}: nrmse" in result.stderr


def test_cli_refusals(family_logs, tmp_path):
    assert_usage_error(invoke("identify", *family_logs, "--temperature", "20,35"),
                       "2 temperature(s) for 3 log(s): give one per log")
    assert_usage_error(invoke("identify", family_logs[0], "--offset", "per-log"),
                       "--offset per-log is for several logs")
    assert_usage_error(invoke("identify", family_logs[0], "--knots", "20,30"),
                       "--knots shapes a temperature family")
    assert_usage_error(invoke("identify", *family_logs, "--temperature", "20,35,50",
                              "--orders", "auto"), "--orders auto chooses the orders of one")
    assert_usage_error(invoke("identify", *family_logs, "--temperature", "20,35,50",
                              "--knots", "auto:1"), "auto:K needs a whole K >= 2")
    # knots a family cannot have are --knots' values refused (exit 2), before any log is read
    assert_usage_error(
        invoke("identify", *family_logs, "--temperature", "20,35,50", "--knots", "20,20,50"),
        "the knot temperatures must be strictly increasing without repeats, got 20, 20, 50")
    assert_usage_error(
        invoke("identify", *family_logs, "--temperature", "20,35,50", "--knots", "30"),
        "a family needs at least 2 knot temperatures, got 1")
    assert_usage_error(
        invoke("identify", *family_logs, "--temperature", "20,35,50", "--knots", "20,nan"),
        "the knot temperatures must be finite")
    # logs all at one temperature: not "1 knot"
    assert_data_error(invoke("identify", *family_logs, "--temperature", "20,20,20"),
                      "every temperature is 20 °C: a family needs data at two temperatures "
                      "at least")
    assert_data_error(
        invoke("identify", *family_logs, "--temperature", "20,35,50", "--knots", "20,35,50,90"),
        "no sample lies near the knot at 90 °C (the logs' temperatures run from 20 to "
        "50 °C): choose knots where there is data")
    # a log in other units, or with other columns
    time, current = _excitation(seed=40)
    volts = _write_log(tmp_path / "volts.csv", time, current, current, units=("V", "um"))
    assert_data_error(invoke("identify", family_logs[0], volts),
                      f"{volts}: the input is in V but the input of {family_logs[0]} is in A")
    nan_log = tmp_path / "nan.csv"
    text = open(family_logs[0]).read().splitlines()
    cells = text[5].split(",")
    cells[3] = "nan"
    text[5] = ",".join(cells)
    nan_log.write_text("\n".join(text) + "\n")
    out = tmp_path / "never.json"
    result = invoke("identify", str(nan_log), family_logs[1], "--temperature-column",
                    "temperature", "-o", out)
    line = assert_data_error(result)
    assert "temperature" in line and str(nan_log) in line
    assert not out.exists()


def test_cli_validates_on_several_logs(family_logs, tmp_path):
    out = tmp_path / "two_knots.json"
    result = invoke("identify", family_logs[0], family_logs[2], "--temperature-column",
                    "temperature", "--knots", "20,50", "--play-order", "3", "--deadzone-order",
                    "0",
                    "--validate", family_logs[1], "--validate", family_logs[0], "-o", out)
    assert_ok(result)
    assert (f"validated on 2 logs ({family_logs[1]}, {family_logs[0]}), each after its "
            "warm-up") in result.stderr
    validation = json.loads(out.read_text())["fit"]["validation"]
    assert validation["kind"] == "logs"
    assert [entry["source"] for entry in validation["logs"]] == [family_logs[1],
                                                                 family_logs[0]]
    # at 35 °C the two-knot family interpolates where the truth has a knot of its own: the
    # fitted 20 °C log is the better one
    first, second = (entry["nrmse_percent"] for entry in validation["logs"])
    assert second < first < 10.0
    assert validation["samples"] == sum(entry["samples"] for entry in validation["logs"])


def test_cli_orders_auto_on_several_logs(tmp_path):
    truth = _model()
    paths = []
    for seed in (50, 51, 52):
        time, current = _excitation(seed=seed)
        paths.append(_write_log(tmp_path / f"run{seed}.csv", time, current,
                                truth.predict(current)))
    assert_usage_error(invoke("identify", paths[0], paths[1], "--orders", "auto"),
                       "--orders auto with several logs validates on a held-out log")
    result = invoke("identify", paths[0], paths[1], "--orders", "auto", "--max-play-order",
                    "3", "--max-deadzone-order", "1", "--validate", paths[2], "--jobs", "1",
                    "--json")
    assert_ok(result)
    fit = json.loads(result.stdout)["fit"]
    assert fit["orders"]["chosen"]["play_order"] <= 3
    assert len(fit["logs"]) == 2
    assert fit["validation"]["nrmse_percent"] < 0.5


def test_report_lists_every_log(family_logs, tmp_path):
    model = tmp_path / "two_knots.json"
    assert_ok(invoke("identify", family_logs[0], family_logs[2], "--temperature-column",
                     "temperature", "--knots", "20,50", "--play-order", "3",
                     "--deadzone-order", "0", "--validate", family_logs[1], "--validate",
                     family_logs[0], "-o", model, "-q"))
    page = tmp_path / "report.md"
    assert_ok(invoke("report", model, "--format", "md", "-o", page, "-q"))
    text = page.read_text()
    for row in ("identification: run\\_20.csv", "identification: run\\_50.csv",
                "validation: run\\_35.csv", "validation: run\\_20.csv"):
        assert f"| two\\_knots.json | {row} |" in text, text


def test_cli_logs_with_other_column_names(family_logs, tmp_path):
    renamed = tmp_path / "coil.csv"
    lines = open(family_logs[1]).read().splitlines()
    lines[0] = lines[0].replace("current", "coil")
    renamed.write_text("\n".join(lines) + "\n")
    assert_data_error(invoke("identify", family_logs[0], renamed),
                      f"{renamed}: no column 'current' for the input (columns: time, coil, "
                      "displacement, temperature)")
    assert_data_error(
        invoke("identify", family_logs[0], renamed, "--input-column", "coil"),
        f"{family_logs[0]}: no column 'coil' for the input (columns: time, current, "
        "displacement, temperature)")
    # chosen by index, headers that name other signals are still refused
    assert_data_error(
        invoke("identify", family_logs[0], renamed, "--input-column", "1"),
        f"{renamed}: the input is column 'coil' but in {family_logs[0]} it is 'current': a "
        "log fitted with it needs the same signals (rename the column so that both headers "
        "agree)")


def _runs(shifts, glitches=(0, 0, 0), seeds=(60, 61, 62)):
    truth = _model()
    logs = []
    for seed, shift, count in zip(seeds, shifts, glitches):
        time, current = _excitation(seed=seed)
        rng = np.random.default_rng(seed)
        displacement = truth.predict(current) + shift + 0.01 * rng.standard_normal(time.size)
        displacement[rng.choice(np.arange(300, time.size), count, replace=False)] += 30.0
        logs.append((time, current, displacement))
    return logs


KNOWN = dict(play_thresholds=PLAY_THRESHOLDS, deadzone_thresholds=(-4.0, 0.0, 5.0),
             input_offset=0.0, warmup_s=2.0, offsets="per-log")


@pytest.mark.parametrize("gap", [-300.0, 20.0, 1000.0])
def test_per_log_offsets_do_not_depend_on_the_gap_between_runs(gap):
    """How far apart the runs sit changes their offsets, and nothing else."""
    near = identify_logs(_runs((0.0, 0.8, -0.5)), IdentificationSettings(**KNOWN))
    far = identify_logs(_runs((0.0, 0.8 + gap, -0.5)), IdentificationSettings(**KNOWN))
    assert [entry.fit.nrmse_percent for entry in far.logs] == pytest.approx(
        [entry.fit.nrmse_percent for entry in near.logs], rel=1e-6)
    assert far.logs[1].offset - near.logs[1].offset == pytest.approx(gap, abs=1e-6)
    assert np.allclose(far.model.play.weights, near.model.play.weights, rtol=1e-6)


def test_per_log_offsets_under_huber_ignore_glitches():
    """Every log's offset is its residuals' location under the loss: Huber's keeps the
    glitches of one run out of its offset and out of the weights."""
    logs = _runs((0.0, 0.8, -0.5), glitches=(0, 15, 0))
    robust = identify_logs(logs, IdentificationSettings(loss="huber", **KNOWN))
    assert [entry.offset for entry in robust.logs] == pytest.approx([10.0, 10.8, 9.5],
                                                                    abs=2e-3)
    assert np.allclose(robust.model.play.weights, _model().play.weights, rtol=0.03)
    squares = identify_logs(logs, IdentificationSettings(loss="l2", **KNOWN))
    assert abs(squares.logs[1].offset - 10.8) > 0.1


def test_the_sensor_sign_is_checked_log_by_log():
    """Two increasing runs at other biases and levels: pooled they would correlate
    negatively across the gap, log by log each rises with its input."""
    truth = _model()
    logs = []
    for seed, bias, level in ((70, 0.3, -20.0), (71, -0.3, 0.0)):
        time, current = _excitation(seed=seed, amplitude=0.4)
        logs.append((time, current + bias, truth.predict(current + bias) + level))
    result = identify_logs(logs, IdentificationSettings(offsets="per-log", warmup_s=2.0))
    # (over input ranges that barely overlap, the level between them and the runs' offsets
    # trade off: only the fit is checked)
    assert all(entry.fit.nrmse_percent < 2.0 for entry in result.logs)
    falling = [(t, i, -x) for t, i, x in logs]
    from msmatool.errors import DataError

    with pytest.raises(DataError, match=r"^log 1: the output falls as the input rises"):
        identify_logs(falling, IdentificationSettings(offsets="per-log", warmup_s=2.0))


def test_cli_refuses_logs_without_samples_or_given_twice(family_logs, tmp_path):
    short = tmp_path / "short.csv"
    short.write_text("\n".join(open(family_logs[1]).read().splitlines()[:60]) + "\n")
    assert_data_error(
        invoke("identify", family_logs[0], short, "--warmup", "1"),
        f"{short}: 0 sample(s) remain after its 1 s warm-up; every log fitted needs 10 at "
        "least (a shorter warm-up, or leave the log out)")
    assert_usage_error(invoke("identify", family_logs[0], family_logs[0]),
                       f"{family_logs[0]} is given twice: each log is fitted once")
    assert_usage_error(invoke("identify", *family_logs, "--temperature", "20,nan,50"),
                       "each log's temperature must be a finite number of °C, got 20,nan,50")


def test_cli_default_and_auto_knots(family_logs):
    # logs each at one temperature: a knot at each, whichever way the temperature is given
    result = invoke("identify", family_logs[0], family_logs[2], "--temperature-column",
                    "temperature", "--play-order", "3", "--deadzone-order", "0", "--json")
    assert_ok(result)
    assert "knots at 20, 50 °C" in result.stderr
    # auto: equally spaced over what was seen, here 20 ... 50 with 35 between
    result = invoke("identify", family_logs[0], family_logs[1], family_logs[2],
                    "--temperature", "20,41,50", "--knots", "auto", "--play-order", "3",
                    "--deadzone-order", "0", "-q", "--json")
    assert_ok(result)
    assert json.loads(result.stdout)["fit"]["family"]["knot_samples"] != []
    result = invoke("identify", family_logs[0], family_logs[1], family_logs[2],
                    "--temperature", "20,41,50", "--knots", "auto", "--play-order", "3",
                    "--deadzone-order", "0")
    assert "knots at 20, 35, 50 °C" in result.stderr
