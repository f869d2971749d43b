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
    FAMILY_PANEL, LOG_PANEL, LOGS_PANEL, ConfigFile, FamilyTemperature, FamilyTemperatureColumn,
    GainFlags, JsonFlag, LogArgument, ModelArgument, ModelOption, NoAdapt, OffsetChoice, Quiet,
    Warmup, WeightChoice, executor_flags, flags_of, identify_flags, log_flags, option,
    output_option, takes_flags_of,
)
from msmatool.cli.option_values import (
    NO_LOG_SECTION, control_settings, executor_spec, identify_options, knot_choice, log_options,
    refuse_flags,
)
from msmatool.progress import StderrProgress


@handle_errors
@takes_flags_of(executor_flags)
@takes_flags_of(identify_flags)
@takes_flags_of(log_flags)
def identify(
    logs: Annotated[list[str], typer.Argument(
        metavar="LOG...", help="Lab logs (CSV, TSV, .dat, .mat…) or - for stdin: several "
        "are fitted as one model (or family).")],
    output_file: Annotated[Optional[str], output_option(
        "Model file to write (- for stdout).")] = None,
    offset: Annotated[Optional[OffsetChoice], option(
        "--offset", metavar="HOW", help="shared, or per-log (the model's is their mean). "
        "\\[default: shared]", panel=LOGS_PANEL)] = None,
    weight: Annotated[Optional[WeightChoice], option(
        "--weight", metavar="HOW", help="Each log by its samples, or all equal. "
        "\\[default: samples]", panel=LOGS_PANEL)] = None,
    temperature: Annotated[Optional[str], option(
        "--temperature", metavar="T1,T2,...", help="Each log's temperature, °C: identify a "
        "family.", panel=FAMILY_PANEL)] = None,
    temperature_column: Annotated[Optional[str], option(
        "--temperature-column", metavar="COLUMN", help="Or the logs' temperature column, °C "
        "(linear weights to the knots).", panel=FAMILY_PANEL)] = None,
    knots: Annotated[Optional[str], option(
        "--knots", metavar="KNOTS", help="T1,T2,... (°C), or auto:K, K (3) equally "
        "spaced. \\[default: the logs' temperatures, or auto]", panel=FAMILY_PANEL)] = None,
    smoothness: Annotated[Optional[float], option(
        "--smoothness", metavar="LAMBDA", help="Penalty on the weights' second differences "
        "across knots. \\[default: 0]", panel=FAMILY_PANEL)] = None,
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
    log_given, identify_given, executor_given = flags_of(group_options, log_flags,
                                                         identify_flags, executor_flags)
    options, config = identify_options(identify_given, log_given)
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
@takes_flags_of(log_flags)
def predict(
    model_file: ModelArgument,
    log: LogArgument,
    output_file: Annotated[Optional[str], output_option(
        "CSV to write. \\[default: stdout]")] = None,
    warmup: Warmup = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
    temperature: FamilyTemperature = None,
    temperature_column: FamilyTemperatureColumn = None,
    **group_options,
):
    """Predict the displacement of a log with a model: CSV time, input, measured, predicted,
    error, each with its unit in the header (with a temperature column after input, for a
    temperature family). A log without a measured displacement (a planned input) gets time,
    input and predicted, and no metrics."""
    from dataclasses import replace

    from msmatool.workflows.predict import PredictRequest, run_predict
    from msmatool.workflows.settings import seconds

    one_stdout_writer(as_json, output_file)
    options = log_options(*flags_of(group_options, log_flags))
    spec = options.spec(log, NO_LOG_SECTION)
    if options.output_column is None:  # a measured column not asked for may be absent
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


#: compensate's trajectory: its one column is the desired output (``--column`` its old name)
DesiredColumn = Annotated[Optional[str], option(
    "--output-column", "--column", metavar="COLUMN", panel=LOG_PANEL, help="The desired "
    "displacement: name or 0-based index. \\[default: displacement, else desired]")]
#: the log options a trajectory has no use for: it holds the desired output alone
NO_INPUT = {name: "a trajectory holds the desired displacement alone (its column is "
            "--output-column): it has no input" for name in ("input_column", "input_unit")}


@handle_errors
@takes_flags_of(log_flags, hidden=tuple(NO_INPUT), output_column=DesiredColumn)
def compensate(
    model_file: ModelArgument,
    trajectory: Annotated[str, typer.Argument(
        metavar="TRAJ", help="Desired displacement (CSV…) or - for stdin.")],
    output_file: Annotated[Optional[str], output_option(
        "CSV to write. \\[default: stdout]")] = None,
    check: Annotated[bool, typer.Option(
        "--check", help="Add the round-trip error model(compensator(desired)) - desired.")] = False,
    quiet: Quiet = False,
    temperature: FamilyTemperature = None,
    temperature_column: FamilyTemperatureColumn = None,
    **group_options,
):
    """Feedforward compensation: desired displacement -> current through the inverse model
    (of a temperature family, along the temperature given)."""
    from msmatool.workflows.compensate import CompensateRequest, run_compensate

    (given,) = flags_of(group_options, log_flags)
    refuse_flags(given, NO_INPUT)
    spec = log_options(given).spec_of_roles(trajectory, {"desired": given.output_column},
                                            {"desired": given.output_unit}, NO_LOG_SECTION)
    with StderrProgress("compensate", quiet) as progress:
        outcome = run_compensate(CompensateRequest(model_file, spec, check,
                                                   path_to_write(output_file), temperature,
                                                   temperature_column), progress)
        warn(outcome.warnings)
        if outcome.output_path is None:
            emit(outcome.csv(progress))  # under the progress bar
    say(outcome.summary(), quiet)


@handle_errors
@takes_flags_of(log_flags)
def dynamics(
    step_log: Annotated[str, typer.Argument(metavar="STEP_LOG",
                                            help="Step-response log (current steps) or -.")],
    model_file: ModelOption,
    output_file: Annotated[Optional[str], output_option(
        "Model file to write with the dynamics block (- for stdout).")] = None,
    warmup: Annotated[Optional[str], typer.Option(
        "--warmup", metavar="S", help="Seconds at the start left out of the fit.")] = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
    temperature: FamilyTemperature = None,
    temperature_column: FamilyTemperatureColumn = None,
    **group_options,
):
    """Identify lambda* of P(s) = lambda*/(s + lambda*) from a step response, given the model
    (of a temperature family, along the step log's temperature)."""
    from msmatool.workflows.dynamics import DynamicsRequest, run_dynamics
    from msmatool.workflows.settings import seconds

    one_stdout_writer(as_json, output_file)
    spec = log_options(*flags_of(group_options, log_flags)).spec(step_log, NO_LOG_SECTION)
    outcome = run_dynamics(DynamicsRequest(model_file, spec, seconds(warmup) or 0.0,
                                           path_to_write(output_file), temperature,
                                           temperature_column))
    print_outcome(outcome, quiet, as_json=as_json, output_file=output_file,
                  stdout_text=outcome.document.to_json, warnings=outcome.warnings,
                  not_saved="model not saved: give -o FILE to write it with the dynamics block")


@handle_errors
def export_c(
    model_file: ModelArgument,
    output_dir: Annotated[str, output_option(
        "Folder for msma_model.h and msma_model.c (created).", "--output-dir", "DIR")],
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
