"""The commands that make or use one model: identify, predict, compensate, dynamics, export-c.

Each parses its options, calls its workflow and prints the outcome (command_output.py); the
workflows are imported inside the commands so that ``msmatool --help`` stays fast.
"""

# no ``from __future__ import annotations`` in the CLI's modules (see option_declarations.py)
from typing import Annotated, Optional

import typer

from msmatool.cli.command_output import (
    emit, handle_errors, json_text, note, one_stdout_writer, path_to_write, print_outcome, say,
    warn,
)
from msmatool.cli.option_declarations import (
    FAMILY_PANEL, LOGS_PANEL, ConfigFile, FamilyTemperature, FamilyTemperatureColumn, GainFlags,
    InputColumn, JsonFlag, ModelArgument, ModelOption, NanPolicy, NoAdapt, OffsetChoice,
    OutputColumn, Quiet, Rate, Resample, TimeColumn, Warmup, WeightChoice, executor_flags, flags_of,
    identify_flags, option, output_file_option, takes_flags_of,
)
from msmatool.cli.option_values import (
    control_settings, executor_spec, identify_options, knot_choice, log_options,
)
from msmatool.progress import StderrProgress

#: predict and dynamics read their logs without the configuration's [log] section
NO_LOG_SECTION = {"nan": "error", "resample": False}


@handle_errors
@takes_flags_of(executor_flags)
@takes_flags_of(identify_flags)
def identify(
    logs: Annotated[list[str], typer.Argument(
        metavar="LOG...", help="Lab log(s) (CSV, TSV, .dat/.txt, .mat) or - for stdin; "
        "several logs are fitted as one model (or, with a temperature, one family).")],
    output_file: Annotated[Optional[str], output_file_option(
        "Model file to write (- for stdout).")] = None,
    offset: Annotated[Optional[OffsetChoice], option(
        "--offset", help="Several logs: one offset for all, or one per log (the model's is "
        "their mean). \\[default: shared]", panel=LOGS_PANEL)] = None,
    weight: Annotated[Optional[WeightChoice], option(
        "--weight", help="Several logs: each counts by its samples, or all equally. "
        "\\[default: samples]", panel=LOGS_PANEL)] = None,
    temperature: Annotated[Optional[str], option(
        "--temperature", metavar="T1,T2,...", help="Each log's temperature (°C, one per log): "
        "identify a temperature family.", panel=FAMILY_PANEL)] = None,
    temperature_column: Annotated[Optional[str], option(
        "--temperature-column", metavar="NAME", help="Or the logs' temperature column (°C): "
        "samples are assigned to the knots by linear weights.", panel=FAMILY_PANEL)] = None,
    knots: Annotated[Optional[str], option(
        "--knots", metavar="T1,T2,...|auto[:K]", help="The family's knot temperatures, or "
        "auto: K (default 3) equally spaced over the temperatures seen. \\[default: the "
        "logs' temperatures, or auto]", panel=FAMILY_PANEL)] = None,
    smoothness: Annotated[Optional[float], option(
        "--smoothness", metavar="LAMBDA", help="Penalty on the weights' second differences "
        "across knots (compares with the mean squared normalized residual), so that sparse "
        "data at one knot borrows from its neighbours. \\[default: 0]",
        panel=FAMILY_PANEL)] = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
    **group_options,
):
    """Identify an MPIM from lab logs (QP, then output-error refinement), optionally
    validated on held-out data and with the orders chosen by that validation; or, with a
    temperature, a family of models interpolated between knot temperatures."""
    from dataclasses import replace

    from msmatool.workflows.identify import identify_request, run_identify
    from msmatool.workflows.settings import number_list

    one_stdout_writer(as_json, output_file)
    identify_given, executor_given = flags_of(group_options, identify_flags, executor_flags)
    options, config = identify_options(identify_given)
    knot_values, knot_count = knot_choice(knots)
    options = replace(
        options, offsets=offset.value if offset is not None else None,
        log_weighting=weight.value if weight is not None else None,
        temperatures_c=number_list(temperature, "temperature"),
        temperature_column=temperature_column, knots=knot_values, knot_count=knot_count,
        smoothness=smoothness)
    executor = executor_spec(executor_given)
    request = identify_request(logs, options, config, path_to_write(output_file),
                               executor=executor)
    with StderrProgress("identify", quiet) as progress:
        outcome = run_identify(request, progress)
    print_outcome(outcome, quiet, as_json=as_json, output_file=output_file,
                  stdout_text=outcome.document.to_json, warnings=outcome.warnings,
                  not_saved="model not saved: give -o FILE to write it",
                  first=() if outcome.selection is None else (outcome.orders_table(),))


@handle_errors
def predict(
    model_file: ModelArgument,
    log: Annotated[str, typer.Argument(help="Lab log or - for stdin.")],
    output_file: Annotated[Optional[str], output_file_option(
        "CSV to write \\[default: stdout].")] = None,
    warmup: Warmup = None,
    input_column: InputColumn = None, output_column: OutputColumn = None,
    time_column: TimeColumn = None, rate: Rate = None, nan: NanPolicy = None,
    resample: Resample = None, as_json: JsonFlag = False, quiet: Quiet = False,
    temperature: FamilyTemperature = None,
    temperature_column: FamilyTemperatureColumn = None,
):
    """Predict the displacement of a log with a model: CSV time, input, measured, predicted,
    error, each with its unit in the header (with a temperature column after input, for a
    temperature family). A log without a measured displacement (a planned input) gets time,
    input and predicted, and no metrics."""
    from dataclasses import replace

    from msmatool.workflows.predict import PredictRequest, run_predict
    from msmatool.workflows.settings import seconds

    one_stdout_writer(as_json, output_file)
    spec = log_options(input_column, output_column, time_column, rate, nan,
                       resample).spec(log, NO_LOG_SECTION)
    if output_column is None:  # a measured column not asked for may be absent
        spec = replace(spec, optional=("output",))
    request = PredictRequest(model_file, spec, seconds(warmup), path_to_write(output_file),
                             temperature, temperature_column, metrics_optional=True)
    with StderrProgress("predict", quiet) as progress:
        outcome = run_predict(request, progress)
        # predict's own tail: the CSV is formatted under the progress bar
        note(outcome.notes, quiet)
        warn(outcome.warnings)
        if as_json:
            emit(json_text(outcome.to_dict()))
        if output_file == "-" or (output_file is None and not as_json):
            emit(outcome.csv(progress))
    say(outcome.summary(model_file), quiet)


@handle_errors
def compensate(
    model_file: ModelArgument,
    trajectory: Annotated[str, typer.Argument(
        metavar="TRAJ", help="Desired displacement (CSV…) or - for stdin.")],
    output_file: Annotated[Optional[str], output_file_option(
        "CSV to write \\[default: stdout].")] = None,
    column: Annotated[Optional[str], typer.Option(
        "--column", help="Desired-displacement column: name or 0-based index. "
        "\\[default: displacement, else desired]")] = None,
    check: Annotated[bool, typer.Option(
        "--check", help="Add the round-trip error model(compensator(desired)) - desired.")] = False,
    time_column: TimeColumn = None, rate: Rate = None, nan: NanPolicy = None,
    resample: Resample = None,
    quiet: Quiet = False,
    temperature: FamilyTemperature = None,
    temperature_column: FamilyTemperatureColumn = None,
):
    """Feedforward compensation: desired displacement -> current through the inverse model
    (of a temperature family, along the temperature given)."""
    from msmatool.workflows.compensate import CompensateRequest, run_compensate
    from msmatool.workflows.inputs import LogSpec

    spec = LogSpec(trajectory, {"desired": column}, time_column, rate,
                   nan.value if nan else "error", bool(resample))
    with StderrProgress("compensate", quiet) as progress:
        outcome = run_compensate(CompensateRequest(model_file, spec, check,
                                                   path_to_write(output_file), temperature,
                                                   temperature_column), progress)
        warn(outcome.warnings)
        if outcome.output_path is None:
            emit(outcome.csv(progress))  # under the progress bar
    say(outcome.summary(), quiet)


@handle_errors
def dynamics(
    step_log: Annotated[str, typer.Argument(metavar="STEP_LOG",
                                            help="Step-response log (current steps) or -.")],
    model_file: ModelOption,
    output_file: Annotated[Optional[str], output_file_option(
        "Model file to write with the dynamics block (- for stdout).")] = None,
    warmup: Annotated[Optional[str], typer.Option(
        "--warmup", help="Seconds at the start left out of the fit.")] = None,
    input_column: InputColumn = None, output_column: OutputColumn = None,
    time_column: TimeColumn = None, rate: Rate = None, nan: NanPolicy = None,
    resample: Resample = None, as_json: JsonFlag = False, quiet: Quiet = False,
    temperature: FamilyTemperature = None,
    temperature_column: FamilyTemperatureColumn = None,
):
    """Identify lambda* of P(s) = lambda*/(s + lambda*) from a step response, given the model
    (of a temperature family, along the step log's temperature)."""
    from msmatool.workflows.dynamics import DynamicsRequest, run_dynamics
    from msmatool.workflows.settings import seconds

    one_stdout_writer(as_json, output_file)
    spec = log_options(input_column, output_column, time_column, rate, nan,
                       resample).spec(step_log, NO_LOG_SECTION)
    outcome = run_dynamics(DynamicsRequest(model_file, spec, seconds(warmup) or 0.0,
                                           path_to_write(output_file), temperature,
                                           temperature_column))
    print_outcome(outcome, quiet, as_json=as_json, output_file=output_file,
                  stdout_text=outcome.document.to_json, warnings=outcome.warnings,
                  not_saved="model not saved: give -o FILE to write it with the dynamics block")


@handle_errors
def export_c(
    model_file: ModelArgument,
    output_dir: Annotated[str, typer.Option(
        "--output-dir", "-o", help="Folder for msma_model.h and msma_model.c (created).")],
    config: ConfigFile = None,
    no_adapt: NoAdapt = False, gain: GainFlags = None, quiet: Quiet = False,
):
    """Dependency-free C99 of the model, its inverse and the controller step, for firmware
    (of a temperature family: the _t functions, which take the measured temperature)."""
    from msmatool.workflows.export_c import ExportCRequest, run_export_c

    outcome = run_export_c(ExportCRequest(model_file, control_settings(config, gain),
                                          not no_adapt, output_dir))
    warn(outcome.warnings)
    family = "" if outcome.knots is None else f"temperature family, {outcome.knots}: the _t API; "
    say(f"wrote {' and '.join(outcome.files)} ({family}dt = {outcome.dt_s:g} s, model SHA-256 "
        f"{outcome.model_sha256[:12]}…)", quiet)
