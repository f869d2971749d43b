"""The ``report`` command: a page (HTML, Markdown or JSON) of models, their logs and runs.

It parses its options, calls the report workflow and prints the outcome (command_output.py);
the workflow is imported inside the command so that ``msmatool --help`` stays fast.
"""

# no ``from __future__ import annotations`` in the CLI's modules (see option_declarations.py)
from typing import Annotated, Optional

import typer

from msmatool.cli.command_output import emit, handle_errors, path_to_write, say, warn
from msmatool.cli.option_declarations import (
    ConfigFile, Quiet, ReportFormat, flags_of, log_flags, output_option, plant_option,
    takes_flags_of,
)
from msmatool.cli.option_values import control_settings, log_options


@handle_errors
@takes_flags_of(log_flags)
def report(
    inputs: Annotated[Optional[list[str]], typer.Argument(
        metavar="[MODEL] [LOG] [RUN]...",
        help="Model files (.json); after a model, the lab log it was identified from; run CSVs "
        "written by simulate or replay (columns reference, desired, position, input).")] = None,
    output_file: Annotated[Optional[str], output_option(
        "Report file to write. \\[default: stdout]")] = None,
    output_format: Annotated[ReportFormat, typer.Option(
        "--format", help="html (one self-contained page), md or json.")] = ReportFormat("html"),
    figures: Annotated[Optional[str], typer.Option(
        "--figures", help="Also write every figure as a PNG file into this folder (md and json "
        "name the files). \\[default for md with -o: figures/ beside the page]")] = None,
    title: Annotated[str, typer.Option("--title", help="Title of the report.")] = "msmatool report",
    plant: plant_option("each model's own, and a run's recorded model's") = None,
    config: ConfigFile = None,
    quiet: Quiet = False,
    **group_options,
):
    """A report with the paper's figures and the metrics of models and runs (the lab logs
    read as identify reads them)."""
    from msmatool.workflows.report import ReportRequest, run_report

    (given,) = flags_of(group_options, log_flags)
    log = log_options(given)
    settings = control_settings(config)
    gains, scenario = settings.gains, settings.scenario
    columns = {role: column for role, column in (("input", given.input_column),
                                                 ("output", given.output_column)) if column}
    outcome = run_report(ReportRequest(
        tuple(inputs or ()), (gains.input_min, gains.input_max) if settings.limits_given else None,
        output_format.value, title, path_to_write(output_file), figures, scenario.band_um,
        scenario.band, plant, log_columns=columns, log_time=log.time_column,
        log_rate_hz=log.rate_hz, log_nan=log.nan or "error", log_resample=bool(log.resample),
        log_units={role: unit for role, unit in (("input", log.input_unit),
                                                 ("output", log.output_unit)) if unit}))
    warn(outcome.warnings)
    if outcome.figures_dir is not None:
        say(f"wrote {len(outcome.figures_written)} figures into {outcome.figures_dir}", quiet)
    if outcome.output_path is None:
        emit(outcome.text)
    else:
        say(f"wrote {output_file}: {outcome.figure_count} figures, {outcome.table_count} "
            "tables", quiet)
