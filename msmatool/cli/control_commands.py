"""The commands of the adaptive controller: simulate (and its open loop), replay, tune.

Each parses its options, calls its workflow and prints the outcome (command_output.py); the
workflows are imported inside the commands so that ``msmatool --help`` stays fast.
"""

# no ``from __future__ import annotations`` in the CLI's modules (see option_declarations.py)
from typing import Annotated, Optional

import typer

from msmatool.cli.command_output import (
    handle_errors, one_stdout_writer, path_to_write, print_outcome,
)
from msmatool.cli.option_declarations import (
    OPEN_LOOP_PANEL, TEMPERATURE_PANEL, Bandwidth, ConfigFile, CurrentLimits, GainFlags,
    JsonFlag, ModelOption, NoAdapt, NoiseRms, PlantOption, Quiet, executor_flags, flags_of,
    log_flags, option, output_option, takes_flags_of,
)
from msmatool.cli.option_values import (
    NO_LOG_SECTION, control_settings, executor_spec, log_options, refuse_flags,
)

#: the log options simulate has no use for: an excitation file drives the plant's input, a
#: reference file gives the reference (--reference-column)
SIMULATE_REFUSES = {name: "simulate reads no measured output: an --excitation file gives the "
                    "input, a --reference file its --reference-column"
                    for name in ("output_column", "output_unit")}
#: replay reads a run by the names simulate gives its columns
REPLAY_REFUSES = {name: "replay reads a run by its own columns (time, reference, position, "
                  "current), as simulate and replay write them" for name in (
                      "input_column", "output_column", "time_column", "rate", "nan",
                      "resample", "input_unit", "output_unit", "time_unit", "decimal")}
from msmatool.progress import StderrProgress


@handle_errors
@takes_flags_of(log_flags, hidden=tuple(SIMULATE_REFUSES))
def simulate(
    model_file: Annotated[Optional[str], typer.Option(
        "--model", "-m", help="The controller's model file (JSON); with --open-loop, the "
        "plant when --plant is not given.")] = None,
    config: ConfigFile = None,
    scenario: Annotated[Optional[str], typer.Option(
        "--scenario", help="Built-in scenario: steps (paper scenario 1) or sines (scenario 2, "
        "with heating and cooling).")] = None,
    reference_file: Annotated[Optional[str], typer.Option(
        "--reference", help="Take the reference from this recorded run (CSV…) instead.")] = None,
    reference_column: Annotated[str, typer.Option(
        "--reference-column", help="Column of --reference holding the reference.")] = "reference",
    duration: Annotated[Optional[float], typer.Option(
        "--duration", help="Seconds to simulate.")] = None,
    dt: Annotated[Optional[float], typer.Option(
        "--dt", help="Controller step (with --open-loop: the log's sampling period), s.")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Seed of the sensor noise.")] = None,
    record_every: Annotated[Optional[int], typer.Option(
        "--record-every", help="Record one step in this many (replay needs 1).")] = None,
    no_adapt: NoAdapt = False, gain: GainFlags = None,
    plant: PlantOption = None, bandwidth_per_s: Bandwidth = None, noise_rms: NoiseRms = None,
    current_limits: CurrentLimits = None,
    open_loop: Annotated[bool, option(
        "--open-loop", panel=OPEN_LOOP_PANEL, help="No controller: drive the plant with an "
        "excitation and write the log a lab would record (time, current, displacement, "
        "temperature).")] = False,
    temperature: Annotated[Optional[float], option(
        "--temperature", panel=OPEN_LOOP_PANEL, help="The plant's temperature, °C. \\[default: "
        "the scenario's room temperature]")] = None,
    excitation: Annotated[str, option(
        "--excitation", metavar="decaying-sine|FILE", panel=OPEN_LOOP_PANEL,
        help="A sine decaying over the plant's input range, or a log whose --input-column "
        "drives it.")] = "decaying-sine",
    output_file: Annotated[Optional[str], output_option(
        "Run CSV to write (- for stdout).")] = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
    **group_options,
):
    """Simulate the adaptive controller on a plant: the model file's (or another's), or the
    demo's synthetic actuator; or (--open-loop) drive the plant alone and log it."""
    from msmatool.workflows.simulate import (
        SimulateRequest, check_closed_loop_options, run_simulate,
    )

    one_stdout_writer(as_json, output_file)
    (log_given,) = flags_of(group_options, log_flags)
    refuse_flags(log_given, SIMULATE_REFUSES)
    log = log_options(log_given)
    open_loop_given = {"temperature": temperature is not None,
                       "excitation": excitation != "decaying-sine",
                       **{name: getattr(log_given, name) is not None for name in (
                           "input_column", "time_column", "rate", "nan", "resample",
                           "input_unit", "time_unit")}}
    if open_loop:
        from msmatool.workflows.openloop import check_open_loop_options

        controller_given = {"scenario": scenario is not None,
                            "reference": reference_file is not None,
                            "reference_column": reference_column != "reference",
                            "adapt": no_adapt, "gain": bool(gain),
                            "record_every": record_every is not None}
        check_open_loop_options(controller_given, model_file, plant, excitation,
                                open_loop_given, dt, duration)
        settings = control_settings(config, None, plant, bandwidth_per_s, noise_rms,
                                    current_limits, duration_s=duration, seed=seed)
        _open_loop(settings, model_file, excitation, temperature, log, dt, output_file,
                   as_json, quiet)
        return
    check_closed_loop_options(model_file, scenario, reference_file, open_loop_given,
                              log_given.time_column, log_given.rate)
    settings = control_settings(config, gain, plant, bandwidth_per_s, noise_rms,
                                current_limits, scenario=scenario, dt_s=dt, duration_s=duration,
                                seed=seed, record_every=record_every)
    reference = (None if reference_file is None
                 else log.spec_of_roles(reference_file, {"reference": reference_column}, {},
                                        NO_LOG_SECTION))
    request = SimulateRequest(model_file, settings, adapt=not no_adapt, reference=reference,
                              duration_limited=duration is not None,
                              output_path=path_to_write(output_file))
    with StderrProgress("simulate", quiet) as progress:
        outcome = run_simulate(request, progress)
    print_outcome(outcome, quiet, as_json=as_json, output_file=output_file,
                  stdout_text=outcome.csv, warnings=outcome.warnings, notes=outcome.notes)


def _open_loop(settings, model_file, excitation, temperature, options, dt, output_file,
               as_json, quiet):
    """simulate --open-loop: run the workflow, print what the user asked for."""
    from msmatool.workflows.openloop import DECAYING_SINE, OpenLoopRequest, run_open_loop

    log = None
    if excitation != DECAYING_SINE:
        log = options.spec_of_roles(
            excitation, {"input": options.input_column or "current"},
            {"input": options.input_unit}, NO_LOG_SECTION)
    request = OpenLoopRequest(settings, model_file, excitation, log, temperature, dt_s=dt,
                              output_path=path_to_write(output_file))
    outcome = run_open_loop(request)
    print_outcome(outcome, quiet, as_json=as_json, output_file=output_file,
                  stdout_text=outcome.csv, not_saved="log not saved: give -o FILE to write it")


@handle_errors
@takes_flags_of(log_flags, hidden=tuple(REPLAY_REFUSES))
def replay(
    run_file: Annotated[str, typer.Argument(metavar="RUN", help="Recorded run (CSV…) or -.")],
    model_file: ModelOption,
    config: ConfigFile = None,
    closed_loop: Annotated[bool, typer.Option(
        "--closed-loop", help="Re-run the recorded reference in closed loop on the simulated "
        "actuator and compare the tracking with the record.")] = False,
    no_adapt: NoAdapt = False, gain: GainFlags = None,
    plant: PlantOption = None, bandwidth_per_s: Bandwidth = None, noise_rms: NoiseRms = None,
    current_limits: CurrentLimits = None,
    temperature_column: Annotated[Optional[str], option(
        "--temperature-column", metavar="COLUMN", panel=TEMPERATURE_PANEL, help="A column "
        "of the run, °C: the temperature a family's controller measures (a run simulated "
        "with a family has it); with --closed-loop, the plant's. \\[default with "
        "--closed-loop: the run's temperature]")] = None,
    temperature: Annotated[Optional[float], option(
        "--temperature", metavar="DEG_C", panel=TEMPERATURE_PANEL, help="One temperature in "
        "°C for the whole run, instead.")] = None,
    output_file: Annotated[Optional[str], output_option(
        "CSV to write (- for stdout).")] = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
    **group_options,
):
    """Feed a recorded run's reference and measured position through the controller.

    A temperature family's controller needs --temperature-column NAME or --temperature T. With
    --closed-loop the simulated plant follows the run's temperature column (a simulated run's
    true temperature), for any model."""
    from msmatool.workflows.replay import ReplayRequest, check_replay_options, run_replay

    one_stdout_writer(as_json, output_file)
    refuse_flags(*flags_of(group_options, log_flags), REPLAY_REFUSES)
    check_replay_options(closed_loop, temperature, temperature_column, bandwidth_per_s,
                         noise_rms)
    settings = control_settings(config, gain, plant, bandwidth_per_s, noise_rms,
                                current_limits)
    request = ReplayRequest(run_file, model_file, settings, adapt=not no_adapt,
                            closed_loop=closed_loop, output_path=path_to_write(output_file),
                            temperature_column=temperature_column, temperature_c=temperature)
    with StderrProgress("replay", quiet) as progress:
        outcome = run_replay(request, progress)
    print_outcome(outcome, quiet, as_json=as_json, output_file=output_file,
                  stdout_text=outcome.csv, warnings=outcome.warnings, notes=outcome.notes)


@handle_errors
@takes_flags_of(executor_flags)
def tune(
    model_file: ModelOption,
    output_file: Annotated[str, output_option("TOML file of the tuned \\[controller] gains "
                                              "(- for stdout).")],
    config: ConfigFile = None,
    scenario: Annotated[Optional[str], typer.Option(
        "--scenario", help="Tune on this scenario only (steps or sines). \\[default: both]")] = None,
    budget: Annotated[Optional[int], typer.Option("--budget", help="Candidates to evaluate.")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Seed of the search.")] = None,
    gain: GainFlags = None,
    plant: PlantOption = None, bandwidth_per_s: Bandwidth = None, noise_rms: NoiseRms = None,
    current_limits: CurrentLimits = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
    **executor_options,
):
    """Search the controller gains that minimise the tracking error on a plant."""
    from msmatool.workflows.tune import run_tune, tune_request

    one_stdout_writer(as_json, output_file)
    executor = executor_spec(*flags_of(executor_options, executor_flags))
    settings = control_settings(config, gain, plant, bandwidth_per_s, noise_rms,
                                current_limits)
    request = tune_request(model_file, settings, config, path_to_write(output_file),
                           scenario=scenario, budget=budget, seed=seed, executor=executor)
    with StderrProgress("tune", quiet) as progress:
        outcome = run_tune(request, progress)
    print_outcome(outcome, quiet, as_json=as_json, output_file=output_file,
                  stdout_text=lambda: outcome.text, warnings=outcome.warnings,
                  notes=outcome.notes)
