"""The ``batch`` commands: identify, predict and simulate over many logs (or models), a result
file and a summary row each, on local processes or a Dask cluster.

Each parses its options, calls its workflow and prints the outcome (command_output.py); the
workflows are imported inside the commands so that ``msmatool --help`` stays fast.
"""

# no ``from __future__ import annotations`` in the CLI's modules (see option_declarations.py)
from typing import Annotated, Optional

import typer

from msmatool.cli.command_output import handle_errors, print_outcome
from msmatool.cli.option_declarations import (
    Bandwidth, ConfigFile, CurrentLimits, GainFlags, JsonFlag, ModelArgument, NoAdapt, NoiseRms,
    Quiet, Warmup, executor_flags, flags_of, identify_flags, log_flags, output_option,
    plant_option, takes_flags_of,
)
from msmatool.cli.option_values import (
    control_settings, executor_spec, identify_options, log_options,
)
from msmatool.progress import StderrProgress

#: a batch's exit status when any of its rows failed (the rows say why)
ROW_FAILED_STATUS = 1


def finish_batch(label: str, run, request, as_json: bool, quiet: bool) -> None:
    """Run a batch workflow with progress, print its summary (and JSON); exit 1 when a row
    failed."""
    with StderrProgress(label, quiet, tenths=True) as progress:
        outcome = run(request, progress)
    print_outcome(outcome, quiet, as_json=as_json)
    if outcome.failed:
        raise typer.Exit(ROW_FAILED_STATUS)


@handle_errors
@takes_flags_of(executor_flags)
@takes_flags_of(identify_flags)
@takes_flags_of(log_flags)
def batch_identify(
    logs: Annotated[Optional[list[str]], typer.Argument(
        metavar="LOG...", help="Lab logs (or give --manifest).", show_default=False)] = None,
    out: Annotated[str, output_option(
        "Folder of the model files (NAME.json) and summary.csv.", "--out", "DIR")] = ...,
    manifest: Annotated[Optional[str], typer.Option(
        "--manifest", help="CSV of the logs: a log column, an optional name column and any "
        "identify option as a column (per-log settings).")] = None,
    resume: Annotated[bool, typer.Option(
        "--resume", help="Skip the logs whose model file is there from the same log and "
        "settings (redo only what an interrupted batch left).")] = False,
    as_json: JsonFlag = False, quiet: Quiet = False,
    **group_options,
):
    """Identify every log: a model file each and a row of summary.csv.

    Exit code 1 if any log failed (its row says why)."""
    from msmatool.workflows.batch import BatchRequest, batch_items, run_batch_identify

    log_given, identify_given, executor_given = flags_of(group_options, log_flags,
                                                         identify_flags, executor_flags)
    options, config = identify_options(identify_given, log_given)
    executor = executor_spec(executor_given)
    items = batch_items(logs, manifest, options)
    request = BatchRequest(tuple(items), config, out, executor, resume)
    finish_batch("batch identify", run_batch_identify, request, as_json, quiet)


@handle_errors
@takes_flags_of(executor_flags)
@takes_flags_of(log_flags)
def batch_predict(
    model_file: ModelArgument,
    logs: Annotated[Optional[list[str]], typer.Argument(
        metavar="LOG...", help="Lab logs (or give --manifest).", show_default=False)] = None,
    out: Annotated[str, output_option(
        "Folder of summary.csv (and of NAME.csv with --predictions).", "--out", "DIR")] = ...,
    manifest: Annotated[Optional[str], typer.Option(
        "--manifest", help="CSV of the logs: a log column, an optional name column, and "
        "warmup and the log options as columns (per-log settings).")] = None,
    predictions: Annotated[bool, typer.Option(
        "--predictions", help="Write every log's predict CSV (time, input, measured, "
        "predicted, error, each with its unit) as NAME.csv.")] = False,
    warmup: Warmup = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
    **group_options,
):
    """Predict every log with one model: each one's metrics in summary.csv.

    The metrics are nrmse, max error, mean error and glitches; exit code 1 if any log
    failed."""
    from msmatool.workflows.batch import (
        PREDICT_COLUMNS, BatchPredictRequest, batch_items, run_batch_predict,
    )
    from msmatool.workflows.identify import IdentifyOptions
    from msmatool.workflows.settings import number_or_auto

    log_given, executor_given = flags_of(group_options, log_flags, executor_flags)
    executor = executor_spec(executor_given)
    options = IdentifyOptions(
        warmup_s=number_or_auto(warmup, "warmup_s", minimum=0.0), log=log_options(log_given))
    items = batch_items(logs, manifest, options, PREDICT_COLUMNS)
    request = BatchPredictRequest(model_file, tuple(items), out, executor, predictions)
    finish_batch("batch predict", run_batch_predict, request, as_json, quiet)


@handle_errors
@takes_flags_of(executor_flags)
def batch_simulate(
    models: Annotated[list[str], typer.Argument(
        metavar="MODEL...", help="Model files: the controller's model, and (without --plant) "
        "the plant too.", show_default=False)],
    out: Annotated[str, output_option(
        "Folder of summary.csv (and of NAME.csv with --runs).", "--out", "DIR")] = ...,
    runs: Annotated[bool, typer.Option(
        "--runs", help="Write every model's run CSV as NAME.csv.")] = False,
    config: ConfigFile = None,
    scenario: Annotated[Optional[str], typer.Option(
        "--scenario", help="Built-in scenario: steps or sines.")] = None,
    duration: Annotated[Optional[float], typer.Option(
        "--duration", help="Seconds to simulate.")] = None,
    dt: Annotated[Optional[float], typer.Option("--dt", help="Controller step, s.")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Seed of the sensor noise.")] = None,
    no_adapt: NoAdapt = False, gain: GainFlags = None,
    plant: plant_option("each model file itself") = None, bandwidth_per_s: Bandwidth = None,
    noise_rms: NoiseRms = None,
    current_limits: CurrentLimits = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
    **executor_options,
):
    """Simulate the controller with every model: each one's tracking metrics in summary.csv.

    Without --plant each model is its own plant; exit code 1 if any run failed."""
    from msmatool.workflows.batch import BatchSimulateRequest, items_from_models, run_batch_simulate

    executor = executor_spec(*flags_of(executor_options, executor_flags))
    settings = control_settings(config, gain, plant, bandwidth_per_s, noise_rms, current_limits,
                                scenario=scenario, dt_s=dt, duration_s=duration, seed=seed)
    request = BatchSimulateRequest(tuple(items_from_models(models)), settings, out,
                                   not no_adapt, executor, runs)
    finish_batch("batch simulate", run_batch_simulate, request, as_json, quiet)
