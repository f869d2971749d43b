"""One rule for exit codes, over every command and option (issue 15): a refused option value is
a usage error (exit 2, naming the option, nothing on stdout, nothing written); the same value
read from a -c file is a configuration error (exit 1)."""

from __future__ import annotations

import pytest

from msmatool.workflows.demo import demo_data_path

from .cli_helpers import assert_data_error, assert_ok, assert_usage_error, invoke

OPENLOOP = str(demo_data_path("msma_openloop.csv"))
STEPS = str(demo_data_path("msma_steps.csv"))
TRAJECTORY = str(demo_data_path("desired_trajectory.csv"))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("exit_codes")
    model = folder / "model.json"
    assert_ok(invoke("identify", OPENLOOP, "--play-order", 2, "--deadzone-order", 1,
                     "-o", model, "-q"))
    run = folder / "run.csv"
    assert_ok(invoke("simulate", "-m", model, "--plant", "synthetic", "--duration", 0.2,
                     "-o", run, "-q"))
    return {"model": str(model), "run": str(run), "folder": folder}


SIM = ["simulate", "-m", "{model}", "--plant", "synthetic"]
USAGE = [
    # command line, the option named, a fragment of the message
    (["identify", OPENLOOP, "--play-order", "-1"], "--play-order", "integer >= 0"),
    (["identify", OPENLOOP, "--split", "0"], "--split", "must be a fraction in (0, 1)"),
    (["identify", OPENLOOP, "--jobs", "2"], "--jobs", "for --orders auto's candidates"),
    (["identify", OPENLOOP, "--orders", "auto", "--jobs", "0"], "--jobs",
     "must be an integer in 1 .. 256"),
    (["identify", OPENLOOP, "--orders", "auto", "--executor", "dask", "--scheduler", "x:1"],
     "--scheduler", "must be tcp://HOST:PORT"),
    (["identify", OPENLOOP, "--split", "1.5"], "--split", "must be a fraction in (0, 1)"),
    (["identify", OPENLOOP, "--rate", "0"], "--rate", "sampling rate must be a finite number"),
    (["identify", OPENLOOP, "--warmup", "-1"], "--warmup", "finite number >= 0"),
    (["identify", OPENLOOP, "--input-offset", "x"], "--input-offset", "neither a number nor auto"),
    (["identify", OPENLOOP, "--play-thresholds", "0,a"], "--play-thresholds", "is not a number"),
    (["identify", OPENLOOP, "--seed", "-1"], "--seed", ""),
    (["identify", OPENLOOP, "--thresholds", "bogus"], "--thresholds", ""),
    (["identify", OPENLOOP, "--qp-modeler", "gurobi"], "--qp-modeler", ""),
    (["identify", OPENLOOP, "--orders", "5"], "--orders", "must be auto"),
    (["predict", "{model}", OPENLOOP, "--warmup", "-2"], "--warmup", "finite number >= 0"),
    (["predict", "{model}", OPENLOOP, "--rate", "-5"], "--rate", "sampling rate"),
    (["compensate", "{model}", TRAJECTORY, "--rate", "0"], "--rate", "sampling rate"),
    (["dynamics", STEPS, "-m", "{model}", "--warmup", "-1"], "--warmup", "finite number >= 0"),
    (SIM + ["--seed", "-1"], "--seed", "the seed must be an integer >= 0"),
    (SIM + ["--dt", "0"], "--dt", "dt_s must be > 0"),
    (SIM + ["--duration", "-5"], "--duration", "duration_s must be > 0"),
    (SIM + ["--record-every", "0"], "--record-every", "record_every must be an integer >= 1"),
    (SIM + ["--gain", "alpha_per_s=nan"], "--gain", "must be a finite number"),
    (SIM + ["--gain", "nope=1"], "--gain", "unknown gain 'nope'"),
    (SIM + ["--scenario", "bogus"], "--scenario", "unknown scenario 'bogus'"),
    (SIM + ["--scenario", "steps", "--reference", "{run}"], "--reference", "give one of"),
    (["simulate", "-m", "{model}", "--current-limits", "3,1"], "--current-limits",
     "leave no room"),
    (["replay", "{run}", "-m", "{model}", "--plant", "synthetic", "--gain", "k_per_s=-1"],
     "--gain", "k_per_s must be > 0"),
    (["tune", "-m", "{model}", "--plant", "synthetic", "--budget", "0"], "--budget",
     "budget must be in 1"),
    (["tune", "-m", "{model}", "--plant", "synthetic", "--jobs", "0"], "--jobs",
     "must be an integer in 1 .. 256, got 0"),
    (["tune", "-m", "{model}", "--plant", "synthetic", "--executor", "dask"], "--scheduler",
     "--executor dask needs --scheduler"),
    (["tune", "-m", "{model}", "--plant", "synthetic", "--scheduler", "tcp://127.0.0.1:1"],
     "--scheduler", "a scheduler address is for --executor dask"),
    (["tune", "-m", "{model}", "--plant", "synthetic", "--seed", "-3"], "--seed",
     "seed must be >= 0"),
    (["export-c", "{model}", "-o", "-"], "--output", "cannot hold them"),
    (["export-c", "{model}", "--gain", "dt_s=0"], "--gain", "dt_s must be > 0"),
    (["report", "{model}", "--format", "pdf"], "--format", ""),
]


def _fill(arguments, files):
    return [a.format(**files) if isinstance(a, str) else a for a in arguments]


@pytest.mark.parametrize("arguments, option, fragment", USAGE,
                         ids=[" ".join(case[0][:1] + case[0][-2:]) for case in USAGE])
def test_a_refused_option_value_is_a_usage_error(files, tmp_path, arguments, option, fragment):
    args = _fill(arguments, files)
    if args[0] != "export-c" and "-o" not in args:
        args += ["-o", str(tmp_path / "out")]
    if args[0] == "export-c" and "-o" not in args:
        args += ["-o", str(tmp_path / "c")]
    result = invoke(*args)
    assert_usage_error(result, option, fragment)
    assert list(tmp_path.iterdir()) == []


CONFIG = [
    ("[simulate]\nseed = -1\n", SIM, "the seed must be an integer >= 0"),
    ("[controller]\ndt_s = 0.0\n", SIM, "dt_s must be > 0"),
    ("[scenario]\nduration_s = -5.0\n", SIM, "duration_s must be > 0"),
    ("[simulate]\nrecord_every = 0\n", SIM, "record_every must be an integer >= 1"),
    ("[tune]\nbudget = 0\n", ["tune", "-m", "{model}", "--plant", "synthetic"],
     "budget must be in 1"),
    ("[identify]\nplay_order = -1\n", ["identify", OPENLOOP], "play_order must be an integer"),
]


@pytest.mark.parametrize("text, arguments, fragment", CONFIG,
                         ids=[case[0].split("\n")[1] for case in CONFIG])
def test_the_same_value_in_a_config_file_is_a_data_error(files, tmp_path, text, arguments,
                                                         fragment):
    config = tmp_path / "bad.toml"
    config.write_text(text)
    out = tmp_path / "out"
    line = assert_data_error(invoke(*_fill(arguments, files), "-c", config, "-o", out))
    assert fragment in line
    assert not out.exists()


@pytest.mark.parametrize("arguments, flag, text", [
    (["--time-column", "0", "--rate", "200"], "--rate",
     "a log's time is its --time-column or the --rate, not both"),
    (["--input-column", "4", "--output-column", "4"], "--output-column",
     "column 4 is the --input-column too"),
])
@pytest.mark.parametrize("command", ["identify", "predict"])
def test_log_options_that_contradict_each_other_are_usage_errors(command, arguments, flag,
                                                                 text, tmp_path):
    model = tmp_path / "never.json"  # no file is read: the options alone tell
    argv = ([command, str(tmp_path / "log.dat")] if command == "identify"
            else [command, str(model), str(tmp_path / "log.dat")])
    assert_usage_error(invoke(*argv, *arguments), flag, text)


def test_a_model_on_stdin_is_refused_with_what_to_do_instead():
    assert_data_error(invoke("predict", "-", str(demo_data_path("msma_validation.csv"))),
                      "-: a model is read from its file, not from stdin (which a command's log "
                      "may take): write it with -o FILE and name the file")
