"""The msmatool command line: parse, call a workflow, format. No mathematics, no orchestration.

Results (JSON, CSV, model files with ``-o -``) go to stdout; progress, summaries and warnings go
to stderr. Library errors become one line ``Error: ...`` and an exit code (1 data or runtime
error, 2 usage error, 3 solver failure); where an error names a setting that would fix it (a
remedy) and this command has the option, the option's hint is appended. Workflows and heavy
modules are imported inside the commands so that ``msmatool --help`` stays fast.
"""

# no ``from __future__ import annotations`` here: typer would compile and evaluate every
# option's string annotation on each start (30 ms of ``msmatool --help`` for the whole app)
import functools
import inspect
import json
import re
import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer
from typer.core import TyperOption

from msmatool import __version__
from msmatool.errors import MsmaError, UsageError
from msmatool.progress import StderrProgress

app = typer.Typer(
    name="msmatool",
    help="Identify, invert and control hysteretic smart-material actuators "
    "(modified Prandtl–Ishlinskii model).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# an on/off flag takes no value: show none (typer 0.29 would print "<bool>"; earlier ones show
# none by themselves and have no such method)
_display_type = getattr(TyperOption, "display_type_rich", None)
if _display_type is not None:
    TyperOption.display_type_rich = (
        lambda self, ctx: None if self.is_flag else _display_type(self, ctx))

_LOG_PANEL = "Log columns and cleaning"
_MODEL_PANEL = "Model structure"
_VALIDATION_PANEL = "Validation"


def _choices(name: str, *values: str):
    return Enum(name, {value: value for value in values}, type=str)


ThresholdChoice = _choices("ThresholdChoice", "uniform", "quantile", "optimize")
QpModeler = _choices("QpModeler", "clarabel", "cvxpy")
LossChoice = _choices("LossChoice", "l2", "huber")
NanChoice = _choices("NanChoice", "error", "drop", "interpolate")
ReportFormat = _choices("ReportFormat", "html", "md", "json")


def _option(*names, panel=None, **kwargs):
    return typer.Option(*names, rich_help_panel=panel, **kwargs)


# ----------------------------------------------------------------------------- shared options
InputColumn = Annotated[Optional[str], _option(
    "--input", help="Input (current) column: name or 0-based index. \\[default: current]",
    panel=_LOG_PANEL)]
OutputColumn = Annotated[Optional[str], _option(
    "--output", help="Output (displacement) column: name or 0-based index. "
    "\\[default: displacement]", panel=_LOG_PANEL)]
TimeColumn = Annotated[Optional[str], _option(
    "--time", help="Time column in s: name or 0-based index. \\[default: time]", panel=_LOG_PANEL)]
Rate = Annotated[Optional[float], _option(
    "--rate", help="Sampling rate in Hz, for logs without a time column.", panel=_LOG_PANEL)]
NanPolicy = Annotated[Optional[NanChoice], _option(
    "--nan", help="NaN or infinite cells: error, drop or interpolate. \\[default: error]",
    panel=_LOG_PANEL)]
Resample = Annotated[Optional[bool], _option(
    "--resample/--no-resample", help="Interpolate non-uniform sampling onto a uniform grid "
    "instead of failing.", panel=_LOG_PANEL)]
InputUnit = Annotated[Optional[str], _option(
    "--input-unit", help="Unit of the input when the header has none. \\[default: A]",
    panel=_LOG_PANEL)]
OutputUnit = Annotated[Optional[str], _option(
    "--output-unit", help="Unit of the output when the header has none. \\[default: um]",
    panel=_LOG_PANEL)]
JsonFlag = Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout.")]
Quiet = Annotated[bool, typer.Option(
    "--quiet", "-q", help="No progress or summary on stderr (warnings and errors still show).")]
ConfigFile = Annotated[Optional[str], typer.Option(
    "--config", "-c", help="TOML file overriding configs/default.toml.")]
ModelArgument = Annotated[str, typer.Argument(metavar="MODEL", help="Model file (JSON).")]
ModelOption = Annotated[str, typer.Option("--model", "-m", help="Identified model file (JSON).")]
NoAdapt = Annotated[bool, typer.Option(
    "--no-adapt", help="Freeze every estimate at the identified model (static-compensator "
    "baseline).")]
GainFlags = Annotated[Optional[list[str]], _option(
    "--gain", metavar="NAME=VALUE", panel="Controller gains",
    help="Override one \\[controller] gain, e.g. --gain alpha_per_s=120 (repeatable).")]
Warmup = Annotated[Optional[str], typer.Option(
    "--warmup", help="Seconds excluded from the metrics, or auto.")]
_PLANT = "Plant (the actuator simulated)"
def _plant_option(default: str):
    return Annotated[Optional[str], _option(
        "--plant", metavar="PLANT", panel=_PLANT, help="synthetic (the demo's MSMA-like "
        f"actuator) or a model file: its MPIM, lambda*, noise and input range. \\[default: "
        f"{default}]")]


PlantOption = _plant_option("the -m model")
Bandwidth = Annotated[Optional[float], _option(
    "--bandwidth-per-s", panel=_PLANT, help="lambda* of the plant, 1/s (for a model file "
    "without a dynamics block, or over the one it has).")]
NoiseRms = Annotated[Optional[float], _option(
    "--noise-rms", panel=_PLANT, help="The plant's sensor noise, output units rms. "
    "\\[default: the model's fit]")]
CurrentLimits = Annotated[Optional[str], _option(
    "--current-limits", metavar="LO,HI", panel=_PLANT, help="The plant's (and controller's) "
    "input limits. \\[default: the model's identified input range]")]


def _output(help_text: str):
    return typer.Option("--output-file", "-o", help=help_text)


# ----------------------------------------------------------------------------- errors
# the hint each remedy gets, and the parameter a command needs to offer it
_REMEDY_HINTS = {
    "nan_policy": ("nan", " (use --nan drop or --nan interpolate to accept it)"),
    "resample": ("resample", "; use --resample to interpolate onto a uniform grid"),
    "time_source": ("rate", "; name one with --time or give the sampling rate with --rate HZ"),
    "plant_bandwidth": ("bandwidth_per_s", ": give --bandwidth-per-s, or add it with msmatool "
                        "dynamics STEP_LOG -m MODEL -o MODEL"),
    "plant_noise": ("noise_rms", ": give --noise-rms"),
    "plant_limits": ("current_limits", ": give --current-limits LO,HI"),
    "run_size": ("record_every", ": record fewer steps (--record-every N) or shorten the run "
                 "(--duration)"),
    "temperature": ("temperature_column", ": give --temperature-column NAME or --temperature T"),
}
# settings whose option is not "--" + the setting's name with dashes
_SETTING_FLAGS = {
    "warmup_s": "--warmup", "refine": "--no-refine", "threshold_method": "--thresholds",
    "dt_s": "--dt", "duration_s": "--duration", "play": "--max-play-order",
    "deadzone": "--max-deadzone-order", "input_limits": "--current-limits",
    "offsets": "--offset", "log_weighting": "--weight",
}


def _flag(setting: Optional[str], parameters=()) -> Optional[str]:
    from msmatool.control.controller import ControllerGains

    if setting in ControllerGains.__dataclass_fields__ and (setting != "dt_s"
                                                            or "dt" not in parameters):
        return "--gain"
    return setting and _SETTING_FLAGS.get(setting, "--" + setting.replace("_", "-"))


def _handle_errors(command):
    """Library errors → 'Error: ...' (plus the hint this command can offer) and the exit code;
    a UsageError → typer's usage error naming the option."""
    parameters = set(inspect.signature(command).parameters)

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except UsageError as exc:
            raise typer.BadParameter(str(exc), param_hint=_flag(exc.setting, parameters)) from None
        except MsmaError as exc:
            needed, hint = _REMEDY_HINTS.get(exc.remedy, (None, ""))
            typer.echo(f"Error: {exc}{hint if needed in parameters else ''}", err=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            typer.echo("Interrupted.", err=True)
            raise typer.Exit(130) from None
        except (OverflowError, ZeroDivisionError, FloatingPointError, MemoryError) as exc:
            # the last line of defence: values beyond what double precision (or this
            # machine's memory) can hold, which no earlier check caught
            what = "memory" if isinstance(exc, MemoryError) else "double precision"
            typer.echo(f"Error: the inputs hold values beyond {what} ({type(exc).__name__}: "
                       f"{exc}); check their ranges and units", err=True)
            raise typer.Exit(1) from None

    return wrapper


# ----------------------------------------------------------------------------- output
#: the exit status of a process that SIGPIPE stops (128 + 13), a shell's for `cmd | head`
_BROKEN_PIPE_STATUS = 141
#: characters written to stdout at a time (a Linux pipe's default capacity, 64 KiB)
_PIPE_PIECE = 1 << 16


def _emit(text):
    """A result on stdout (a str, or chunks of one; files are the workflows' to write); a
    closed or full stdout is a one-line error, a reader that stopped reading a quiet exit
    with SIGPIPE's status."""
    import os

    from msmatool.errors import DataError

    try:
        if sys.stdout is None:
            raise OSError("it is closed")
        for chunk in (text,) if isinstance(text, str) else text:
            # a pipe's size at a time: a larger write that a closing reader cuts short ends
            # without an error, and the rest would be lost without a word
            for start in range(0, len(chunk), _PIPE_PIECE):
                sys.stdout.write(chunk[start:start + _PIPE_PIECE])
                sys.stdout.flush()
        sys.stdout.flush()
    except BrokenPipeError:
        # the reader stopped reading (`| head`): end as a filter that SIGPIPE stops does, with
        # its exit status (128 + 13) and without a word
        sys.stdout = open(os.devnull, "w")
        raise typer.Exit(_BROKEN_PIPE_STATUS) from None
    except (OSError, ValueError) as exc:
        sys.stdout = open(os.devnull, "w")  # nothing more to flush at exit
        raise DataError(f"cannot write to stdout ({getattr(exc, 'strerror', None) or exc})") \
            from None


def _json(document) -> str:
    """Strict JSON (no NaN or Infinity, which other tools cannot parse), one document a line."""
    from msmatool.errors import DataError

    try:
        return json.dumps(document, indent=2, allow_nan=False) + "\n"
    except ValueError:
        raise DataError("a result is not finite (NaN or infinite): the inputs hold values "
                        "beyond double precision once squared; check their ranges") from None


def _file(output: Optional[str]) -> Optional[str]:
    """The output path a workflow writes (None for stdout, which the CLI writes)."""
    return None if output in (None, "-") else output


def _one_stdout_user(as_json: bool, output_file: Optional[str]):
    if as_json and output_file == "-":
        raise typer.BadParameter("--json and -o - would both write to stdout", param_hint="--json")


def _say(text: str, quiet: bool):
    if not quiet:
        typer.echo(text, err=True)


def _warn(messages, quiet: bool):
    """Warnings go to stderr even with --quiet, which silences progress and summaries only:
    a warning is about the result (``quiet`` is taken for the callers' symmetry)."""
    for message in messages:
        typer.echo(f"Warning: {message}", err=True)


def _notes(messages, quiet: bool):
    for message in messages:
        _say(f"Note: {message}", quiet)


def _one_time_source(time_column, rate) -> None:
    if time_column is not None and rate is not None:
        raise typer.BadParameter("a log's time is its --time column or the --rate, not both",
                                 param_hint="--rate")


def _log_options(input_column, output_column, time_column, rate, nan, resample,
                 input_unit=None, output_unit=None):
    from msmatool.workflows.identify import LogOptions

    # conflicts the options show by themselves: usage errors, before any file is read
    _one_time_source(time_column, rate)
    if input_column is not None and input_column == output_column:
        raise typer.BadParameter(f"column {input_column} is the --input column too",
                                 param_hint="--output")
    return LogOptions(input_column, output_column, time_column, rate,
                      nan.value if nan is not None else None, resample, input_unit, output_unit)


# predict and dynamics read their logs without the configuration's [log] section
_NO_LOG_SECTION = {"nan": "error", "resample": False}


# ----------------------------------------------------------------------------- option groups
def _takes_options_of(builder):
    """Give a command the parameters of ``builder`` (an option group, declared once as a
    function's parameters and shared by several commands) in place of its ``**group``; the
    command passes what it received to ``builder``, whose own signature then refuses anything
    else."""
    def decorate(command):
        own = [parameter for parameter in inspect.signature(command, eval_str=True)
               .parameters.values() if parameter.kind is not inspect.Parameter.VAR_KEYWORD]
        group = [parameter.replace(kind=inspect.Parameter.KEYWORD_ONLY) for parameter in
                 inspect.signature(builder, eval_str=True).parameters.values()]
        command.__signature__ = inspect.Signature(own + group)
        return command
    return decorate


def _group(builder, values: dict) -> dict:
    """The values of ``builder``'s parameters, taken out of ``values`` (a command that has
    several groups passes each its own)."""
    return {name: values.pop(name) for name in inspect.signature(builder).parameters}


def _identify_options(
    config: ConfigFile = None,
    play_order: Annotated[Optional[int], _option(
        "--play-order", help="N, plays besides the identity play.", panel=_MODEL_PANEL)] = None,
    deadzone_order: Annotated[Optional[int], _option(
        "--deadzone-order", help="L, dead zones on each side.", panel=_MODEL_PANEL)] = None,
    play_thresholds: Annotated[Optional[str], _option(
        "--play-thresholds", help="r0,r1,... in input units (r0 = 0).", panel=_MODEL_PANEL)] = None,
    deadzone_thresholds: Annotated[Optional[str], _option(
        "--deadzone-thresholds", help="Breakpoints d' of the static characteristic in output "
        "units relative to the offset, ascending, 2L+1 values with 0 in the middle.",
        panel=_MODEL_PANEL)] = None,
    input_offset: Annotated[Optional[str], _option(
        "--input-offset", help="i0 in input units, or auto (centre of the input range).",
        panel=_MODEL_PANEL)] = None,
    warmup: Annotated[Optional[str], typer.Option(
        "--warmup", help="Seconds excluded from fit and metrics, or auto (until every play has "
        "forgotten its initial state).")] = None,
    no_refine: Annotated[bool, typer.Option(
        "--no-refine", help="Keep the QP solution; skip the output-error refinement.")] = False,
    thresholds: Annotated[Optional[ThresholdChoice], _option(
        "--thresholds", help="Place the thresholds uniformly (docs/design.md §4), from the "
        "log's quantiles, or optimize them with the weights. \\[default: uniform]",
        panel=_MODEL_PANEL)] = None,
    loss: Annotated[Optional[LossChoice], _option(
        "--loss", help="Loss of the output-error refinement; huber resists sensor glitches. "
        "\\[default: l2]", panel=_MODEL_PANEL)] = None,
    seed: Annotated[Optional[int], _option(
        "--seed", min=0, help="Seed of the refinement's extra starts and of the threshold "
        "search. \\[default: 0]", panel=_MODEL_PANEL)] = None,
    qp_modeler: Annotated[Optional[QpModeler], _option(
        "--qp-modeler", help="Pose the QP for Clarabel directly, or through cvxpy (the readable "
        "statement of the problem; imports cvxpy). \\[default: clarabel]",
        panel=_MODEL_PANEL)] = None,
    bandwidth_per_s: Annotated[Optional[str], _option(
        "--bandwidth-per-s", metavar="LAMBDA|auto|none", help="lambda* of a first-order lag "
        "between the model and the measured displacement (a sensor or actuator lag, 1/s): the "
        "model is fitted to the quasi-static characteristic and predicts through the lag, "
        "which goes into the model file's dynamics block; auto: searched by the output "
        "error. \\[default: none]", panel=_MODEL_PANEL)] = None,
    orders: Annotated[Optional[str], _option(
        "--orders", help="auto: choose N and L by the validation error (\\[orders] bounds of "
        "the configuration); without --validate or --split, validates on the last 30 %.",
        panel=_MODEL_PANEL)] = None,
    max_play_order: Annotated[Optional[int], _option(
        "--max-play-order", help="Largest N that --orders auto tries. \\[default: 12]",
        panel=_MODEL_PANEL)] = None,
    max_deadzone_order: Annotated[Optional[int], _option(
        "--max-deadzone-order", help="Largest L that --orders auto tries. \\[default: 6]",
        panel=_MODEL_PANEL)] = None,
    validate: Annotated[Optional[list[str]], _option(
        "--validate", metavar="LOG2", help="Evaluate the model on another log (repeat for "
        "several: each is listed, and --orders auto scores on all of them; same columns "
        "and units; metrics after its warm-up).", panel=_VALIDATION_PANEL)] = None,
    split: Annotated[Optional[float], _option(
        "--split", metavar="FRACTION", help="Fit on the first FRACTION of the log, validate on "
        "the rest (the play state carried across the cut).", panel=_VALIDATION_PANEL)] = None,
    input_column: InputColumn = None, output_column: OutputColumn = None,
    time_column: TimeColumn = None, rate: Rate = None, nan: NanPolicy = None,
    resample: Resample = None,
    input_unit: InputUnit = None, output_unit: OutputUnit = None,
):
    """identify's options (shared with batch identify): (IdentifyOptions, the -c file)."""
    from msmatool.workflows.identify import IdentifyOptions
    from msmatool.workflows.settings import bandwidth_choice, number_list, number_or_auto

    if orders is not None and orders.strip().lower() != "auto":
        raise typer.BadParameter(f"must be auto, got {orders!r} (give --play-order and "
                                 "--deadzone-order for fixed orders)", param_hint="--orders")
    options = IdentifyOptions(
        play_order=play_order, deadzone_order=deadzone_order,
        play_thresholds=number_list(play_thresholds, "play_thresholds"),
        deadzone_thresholds=number_list(deadzone_thresholds, "deadzone_thresholds"),
        input_offset=number_or_auto(input_offset, "input_offset"),
        warmup_s=number_or_auto(warmup, "warmup_s", minimum=0.0),
        refine=False if no_refine else None,
        threshold_method=thresholds.value if thresholds is not None else None,
        loss=loss.value if loss is not None else None, seed=seed,
        qp_modeler=qp_modeler.value if qp_modeler is not None else None,
        bandwidth_per_s=bandwidth_choice(bandwidth_per_s, "bandwidth_per_s"),
        orders_auto=orders is not None, max_play_order=max_play_order,
        max_deadzone_order=max_deadzone_order,
        validate=None if not validate else (validate[0] if len(validate) == 1
                                            else tuple(validate)), split=split,
        log=_log_options(input_column, output_column, time_column, rate, nan, resample,
                         input_unit, output_unit))
    return options, config


ExecutorChoice = _choices("ExecutorChoice", "local", "dask")
_EXECUTOR_PANEL = "Where the work runs"


def _executor_options(
    executor: Annotated[ExecutorChoice, _option(
        "--executor", help="local: a process pool on this machine; dask: the workers of a "
        "running dask.distributed scheduler.", panel=_EXECUTOR_PANEL)] = ExecutorChoice.local,
    scheduler: Annotated[Optional[str], _option(
        "--scheduler", metavar="tcp://HOST:PORT", help="The Dask scheduler (with --executor "
        "dask).", panel=_EXECUTOR_PANEL)] = None,
    jobs: Annotated[Optional[int], _option(
        "--jobs", help="Local worker processes (1: in this process). \\[default: the core "
        "count; for tune, \\[tune] jobs]", panel=_EXECUTOR_PANEL)] = None,
):
    """Where a command's independent tasks run: an ExecutorSpec."""
    from msmatool.workflows.executors import ExecutorSpec

    return ExecutorSpec(executor.value, jobs, scheduler)


_OPEN_LOOP = "Open loop (--open-loop: a lab log from the plant)"


def _open_loop(settings, model_file, excitation, temperature, input_column, time_column, rate,
               dt, output_file, as_json, quiet):
    """simulate --open-loop: run the workflow, print what the user asked for."""
    from msmatool.workflows.inputs import LogSpec
    from msmatool.workflows.openloop import DECAYING_SINE, OpenLoopRequest, run_open_loop

    log = None
    if excitation != DECAYING_SINE:
        log = LogSpec(excitation, {"input": input_column or "current"}, time=time_column,
                      rate_hz=rate)
    request = OpenLoopRequest(settings, model_file, excitation, log, temperature, dt_s=dt,
                              output_path=_file(output_file))
    outcome = run_open_loop(request)
    if output_file == "-":
        _emit(outcome.csv())
    _say(outcome.summary(), quiet)
    if output_file is None:
        _say("log not saved: give -o FILE to write it", quiet)
    if as_json:
        _emit(_json(outcome.to_dict()))


# ----------------------------------------------------------------------------- identify
OffsetChoice = _choices("OffsetChoice", "shared", "per-log")
WeightChoice = _choices("WeightChoice", "samples", "equal")
_LOGS_PANEL = "Several logs"
_FAMILY_PANEL = "Temperature family"


def _knots(text: Optional[str]):
    """``--knots``: (None, None), ("auto", K or None) or (tuple of °C, None)."""
    from msmatool.workflows.settings import number_list

    if text is None:
        return None, None
    stripped = text.strip().lower()
    if stripped == "auto" or stripped.startswith("auto:"):
        count = stripped[5:] if stripped.startswith("auto:") else ""
        if count and not (count.isdigit() and int(count) >= 2):
            raise typer.BadParameter(f"auto:K needs a whole K >= 2, got {text!r}",
                                     param_hint="--knots")
        return "auto", int(count) if count else None
    return number_list(text, "knots"), None


@app.command()
@_handle_errors
@_takes_options_of(_executor_options)
@_takes_options_of(_identify_options)
def identify(
    logs: Annotated[list[str], typer.Argument(
        metavar="LOG...", help="Lab log(s) (CSV, TSV, .dat/.txt, .mat) or - for stdin; "
        "several logs are fitted as one model (or, with a temperature, one family).")],
    output_file: Annotated[Optional[str], _output("Model file to write (- for stdout).")] = None,
    offset: Annotated[Optional[OffsetChoice], _option(
        "--offset", help="Several logs: one offset for all, or one per log (the model's is "
        "their mean). \\[default: shared]", panel=_LOGS_PANEL)] = None,
    weight: Annotated[Optional[WeightChoice], _option(
        "--weight", help="Several logs: each counts by its samples, or all equally. "
        "\\[default: samples]", panel=_LOGS_PANEL)] = None,
    temperature: Annotated[Optional[str], _option(
        "--temperature", metavar="T1,T2,...", help="Each log's temperature (°C, one per log): "
        "identify a temperature family.", panel=_FAMILY_PANEL)] = None,
    temperature_column: Annotated[Optional[str], _option(
        "--temperature-column", metavar="NAME", help="Or the logs' temperature column (°C): "
        "samples are assigned to the knots by linear weights.", panel=_FAMILY_PANEL)] = None,
    knots: Annotated[Optional[str], _option(
        "--knots", metavar="T1,T2,...|auto[:K]", help="The family's knot temperatures, or "
        "auto: K (default 3) equally spaced over the temperatures seen. \\[default: the "
        "logs' temperatures, or auto]", panel=_FAMILY_PANEL)] = None,
    smoothness: Annotated[Optional[float], _option(
        "--smoothness", metavar="LAMBDA", help="Penalty on the weights' second differences "
        "across knots (compares with the mean squared normalized residual), so that sparse "
        "data at one knot borrows from its neighbours. \\[default: 0]",
        panel=_FAMILY_PANEL)] = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
    **group_options,
):
    """Identify an MPIM from lab logs (QP, then output-error refinement), optionally
    validated on held-out data and with the orders chosen by that validation; or, with a
    temperature, a family of models interpolated between knot temperatures."""
    from dataclasses import replace

    from msmatool.workflows.identify import identify_request, run_identify
    from msmatool.workflows.settings import number_list

    _one_stdout_user(as_json, output_file)
    options, config = _identify_options(**_group(_identify_options, group_options))
    knot_values, knot_count = _knots(knots)
    options = replace(
        options, offsets=offset.value if offset is not None else None,
        log_weighting=weight.value if weight is not None else None,
        temperatures_c=number_list(temperature, "temperature"),
        temperature_column=temperature_column, knots=knot_values, knot_count=knot_count,
        smoothness=smoothness)
    log = logs
    executor = _executor_options(**group_options)
    if (executor.kind != "local" or executor.jobs is not None) and not options.orders_auto:
        raise typer.BadParameter("where the work runs is for --orders auto's candidates (one "
                                 "fit's --thresholds optimize runs its searches on this "
                                 "machine's cores by itself; many logs: msmatool batch "
                                 "identify)",
                                 param_hint="--executor" if executor.kind != "local"
                                 else "--jobs")
    request = replace(identify_request(log, options, config, _file(output_file)),
                      executor=executor)
    with StderrProgress("identify", quiet) as progress:
        outcome = run_identify(request, progress)
    if outcome.selection is not None:
        _say(outcome.orders_table(), quiet)
    _warn(outcome.warnings, quiet)
    if output_file == "-":
        _emit(outcome.document.to_json())
    _say(outcome.summary(), quiet)
    if output_file is None:
        _say("model not saved: give -o FILE to write it", quiet)
    if as_json:
        _emit(_json(outcome.to_dict()))


# ----------------------------------------------------------------------------- batch
batch_app = typer.Typer(
    help="The same work over many logs: one result file and one summary row per log, on "
    "local processes or a Dask cluster.", no_args_is_help=True)
app.add_typer(batch_app, name="batch")


def _finish_batch(label: str, run, request, as_json: bool, quiet: bool) -> None:
    """Run a batch workflow with progress, print its summary (and JSON); exit 1 when a row
    failed."""
    with StderrProgress(label, quiet, tenths=True) as progress:
        outcome = run(request, progress)
    _say(outcome.summary(), quiet)
    if as_json:
        _emit(_json(outcome.to_dict()))
    if outcome.failed:
        raise typer.Exit(1)


@batch_app.command("identify")
@_handle_errors
@_takes_options_of(_executor_options)
@_takes_options_of(_identify_options)
def batch_identify(
    logs: Annotated[Optional[list[str]], typer.Argument(
        metavar="LOG...", help="Lab logs (or give --manifest).", show_default=False)] = None,
    out: Annotated[str, typer.Option(
        "--out", help="Folder of the model files (NAME.json) and summary.csv.")] = ...,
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
    from msmatool.workflows.batch import (
        BatchRequest, items_from_logs, items_from_manifest, run_batch_identify,
    )

    options, config = _identify_options(**_group(_identify_options, group_options))
    executor = _executor_options(**group_options)
    if isinstance(options.validate, tuple):
        raise typer.BadParameter("a batch validates every log on one log: give --validate "
                                 "once", param_hint="--validate")
    if manifest is not None and logs:
        raise typer.BadParameter("give the logs or --manifest, not both", param_hint="--manifest")
    items = (items_from_manifest(manifest, options) if manifest is not None
             else items_from_logs(logs or [], options))
    request = BatchRequest(tuple(items), config, out, executor, resume)
    _finish_batch("batch identify", run_batch_identify, request, as_json, quiet)


@batch_app.command("predict")
@_handle_errors
@_takes_options_of(_executor_options)
def batch_predict(
    model_file: ModelArgument,
    logs: Annotated[Optional[list[str]], typer.Argument(
        metavar="LOG...", help="Lab logs (or give --manifest).", show_default=False)] = None,
    out: Annotated[str, typer.Option(
        "--out", help="Folder of summary.csv (and of NAME.csv with --predictions).")] = ...,
    manifest: Annotated[Optional[str], typer.Option(
        "--manifest", help="CSV of the logs: a log column, an optional name column, and "
        "warmup and the log options as columns (per-log settings).")] = None,
    predictions: Annotated[bool, typer.Option(
        "--predictions", help="Write every log's predict CSV (time, input, measured, "
        "predicted, error, each with its unit) as NAME.csv.")] = False,
    warmup: Warmup = None,
    input_column: InputColumn = None, output_column: OutputColumn = None,
    time_column: TimeColumn = None, rate: Rate = None, nan: NanPolicy = None,
    resample: Resample = None, as_json: JsonFlag = False, quiet: Quiet = False,
    **executor_options,
):
    """Predict every log with one model: each one's metrics in summary.csv.

    The metrics are nrmse, max error, mean error and glitches; exit code 1 if any log
    failed."""
    from msmatool.workflows.batch import (
        PREDICT_COLUMNS, BatchPredictRequest, items_from_logs, items_from_manifest,
        run_batch_predict,
    )
    from msmatool.workflows.identify import IdentifyOptions
    from msmatool.workflows.settings import number_or_auto

    executor = _executor_options(**executor_options)
    options = IdentifyOptions(
        warmup_s=number_or_auto(warmup, "warmup_s", minimum=0.0),
        log=_log_options(input_column, output_column, time_column, rate, nan, resample))
    if manifest is not None and logs:
        raise typer.BadParameter("give the logs or --manifest, not both", param_hint="--manifest")
    items = (items_from_manifest(manifest, options, PREDICT_COLUMNS) if manifest is not None
             else items_from_logs(logs or [], options))
    request = BatchPredictRequest(model_file, tuple(items), out, executor, predictions)
    _finish_batch("batch predict", run_batch_predict, request, as_json, quiet)


@batch_app.command("simulate")
@_handle_errors
@_takes_options_of(_executor_options)
def batch_simulate(
    models: Annotated[list[str], typer.Argument(
        metavar="MODEL...", help="Model files: the controller's model, and (without --plant) "
        "the plant too.", show_default=False)],
    out: Annotated[str, typer.Option(
        "--out", help="Folder of summary.csv (and of NAME.csv with --runs).")] = ...,
    runs: Annotated[bool, typer.Option(
        "--runs", help="Write every model's run CSV as NAME.csv.")] = False,
    config: ConfigFile = None,
    scenario: Annotated[Optional[str], typer.Option(
        "--scenario", help="Built-in scenario: steps or sines.")] = None,
    duration: Annotated[Optional[float], typer.Option("--duration", help="Seconds to simulate.")] = None,
    dt: Annotated[Optional[float], typer.Option("--dt", help="Controller step, s.")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Seed of the sensor noise.")] = None,
    no_adapt: NoAdapt = False, gain: GainFlags = None,
    plant: _plant_option("each model file itself") = None, bandwidth_per_s: Bandwidth = None,
    noise_rms: NoiseRms = None,
    current_limits: CurrentLimits = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
    **executor_options,
):
    """Simulate the controller with every model: each one's tracking metrics in summary.csv.

    Without --plant each model is its own plant; exit code 1 if any run failed."""
    from msmatool.workflows.batch import BatchSimulateRequest, items_from_models, run_batch_simulate

    executor = _executor_options(**executor_options)
    settings = _control(config, gain, plant, bandwidth_per_s, noise_rms, current_limits,
                        scenario=scenario, dt_s=dt, duration_s=duration, seed=seed)
    request = BatchSimulateRequest(tuple(items_from_models(models)), settings, out,
                                   not no_adapt, executor, runs)

    _finish_batch("batch simulate", run_batch_simulate, request, as_json, quiet)


# ----------------------------------------------------------------------------- predict
_TEMPERATURE_PANEL = "Temperature (a temperature-family model)"

#: a temperature family's temperature, for predict and compensate
FamilyTemperature = Annotated[Optional[float], _option(
    "--temperature", metavar="DEG_C", panel=_TEMPERATURE_PANEL,
    help="The temperature of every sample in °C, for a temperature-family model.")]
FamilyTemperatureColumn = Annotated[Optional[str], _option(
    "--temperature-column", metavar="COLUMN", panel=_TEMPERATURE_PANEL,
    help="The input file's temperature column (°C): name or 0-based index, for a "
    "temperature-family model.")]


@app.command()
@_handle_errors
def predict(
    model_file: ModelArgument,
    log: Annotated[str, typer.Argument(help="Lab log or - for stdin.")],
    output_file: Annotated[Optional[str], _output("CSV to write \\[default: stdout].")] = None,
    warmup: Warmup = None,
    input_column: InputColumn = None, output_column: OutputColumn = None,
    time_column: TimeColumn = None, rate: Rate = None, nan: NanPolicy = None,
    resample: Resample = None, as_json: JsonFlag = False, quiet: Quiet = False,
    temperature: FamilyTemperature = None,
    temperature_column: FamilyTemperatureColumn = None,
):
    """Predict the displacement of a log with a model: CSV time, input, measured, predicted,
    error, each with its unit in the header (with a temperature column after input, for a
    temperature family)."""
    from msmatool.workflows.predict import PredictRequest, run_predict
    from msmatool.workflows.settings import seconds

    _one_stdout_user(as_json, output_file)
    spec = _log_options(input_column, output_column, time_column, rate, nan,
                        resample).spec(log, _NO_LOG_SECTION)
    request = PredictRequest(model_file, spec, seconds(warmup), _file(output_file),
                             temperature, temperature_column)
    with StderrProgress("predict", quiet) as progress:
        outcome = run_predict(request, progress)
        _warn(outcome.warnings, quiet)
        if as_json:
            _emit(_json(outcome.to_dict()))
        if output_file == "-" or (output_file is None and not as_json):
            _emit(outcome.csv(progress))
    _say(outcome.summary(model_file), quiet)


# ----------------------------------------------------------------------------- compensate
@app.command()
@_handle_errors
def compensate(
    model_file: ModelArgument,
    trajectory: Annotated[str, typer.Argument(
        metavar="TRAJ", help="Desired displacement (CSV…) or - for stdin.")],
    output_file: Annotated[Optional[str], _output("CSV to write \\[default: stdout].")] = None,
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
        outcome = run_compensate(CompensateRequest(model_file, spec, check, _file(output_file),
                                                   temperature, temperature_column), progress)
        _warn(outcome.warnings, quiet)
        if outcome.output_path is None:
            _emit(outcome.csv(progress))
    _say(outcome.summary(), quiet)


# ----------------------------------------------------------------------------- control
def _control(config, gain=None, plant=None, bandwidth=None, noise=None, limits=None, **given):
    from msmatool.workflows.control import ControlOptions, PlantSpec, control_settings
    from msmatool.workflows.settings import gain_overrides, number_list

    limits = number_list(limits, "input_limits")
    if limits is not None and len(limits) != 2:
        raise UsageError(f"give two numbers LO,HI, got {len(limits)}", setting="input_limits")
    spec = PlantSpec(plant, bandwidth, noise, limits)
    return control_settings(config, ControlOptions(spec, gains=gain_overrides(gain), **given))


@app.command()
@_handle_errors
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
    duration: Annotated[Optional[float], typer.Option("--duration", help="Seconds to simulate.")] = None,
    dt: Annotated[Optional[float], typer.Option(
        "--dt", help="Controller step (with --open-loop: the log's sampling period), s.")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Seed of the sensor noise.")] = None,
    record_every: Annotated[Optional[int], typer.Option(
        "--record-every", help="Record one step in this many (replay needs 1).")] = None,
    no_adapt: NoAdapt = False, gain: GainFlags = None,
    plant: PlantOption = None, bandwidth_per_s: Bandwidth = None, noise_rms: NoiseRms = None,
    current_limits: CurrentLimits = None,
    open_loop: Annotated[bool, _option(
        "--open-loop", panel=_OPEN_LOOP, help="No controller: drive the plant with an "
        "excitation and write the log a lab would record (time, current, displacement, "
        "temperature).")] = False,
    temperature: Annotated[Optional[float], _option(
        "--temperature", panel=_OPEN_LOOP, help="The plant's temperature, °C. \\[default: the "
        "scenario's room temperature]")] = None,
    excitation: Annotated[str, _option(
        "--excitation", metavar="decaying-sine|FILE", panel=_OPEN_LOOP,
        help="A sine decaying over the plant's input range, or a log whose input column "
        "(--input, --time or --rate) drives it.")] = "decaying-sine",
    input_column: InputColumn = None, time_column: TimeColumn = None, rate: Rate = None,
    output_file: Annotated[Optional[str], _output("Run CSV to write (- for stdout).")] = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
):
    """Simulate the adaptive controller on a plant: the model file's (or another's), or the
    demo's synthetic actuator; or (--open-loop) drive the plant alone and log it."""
    from msmatool.workflows.inputs import LogSpec
    from msmatool.workflows.simulate import SimulateRequest, run_simulate

    _one_stdout_user(as_json, output_file)
    open_loop_given = {"--temperature": temperature is not None,
                       "--excitation": excitation != "decaying-sine",
                       "--input": input_column is not None, "--time": time_column is not None,
                       "--rate": rate is not None}
    if open_loop:
        closed_loop_given = {"--scenario": scenario, "--reference": reference_file,
                             "--reference-column": None if reference_column == "reference"
                             else reference_column,
                             "--no-adapt": no_adapt or None, "--gain": gain or None,
                             "--record-every": record_every}
        for flag, value in closed_loop_given.items():
            if value is not None:
                raise typer.BadParameter("an open-loop run has no controller", param_hint=flag)
        if model_file is not None and plant is not None:
            raise typer.BadParameter("with --open-loop the -m model is the plant: give -m or "
                                     "--plant, not both", param_hint="--plant")
        if excitation == "decaying-sine":
            for flag in ("--input", "--time", "--rate"):
                if open_loop_given[flag]:
                    raise typer.BadParameter("is for an --excitation file", param_hint=flag)
        for flag, value in (("--dt", dt), ("--duration", duration)):
            if value is not None and excitation != "decaying-sine":
                raise typer.BadParameter("the excitation file's own time gives the sampling "
                                         "and the duration", param_hint=flag)
        settings = _control(config, None, plant, bandwidth_per_s, noise_rms, current_limits,
                            duration_s=duration, seed=seed)
        _open_loop(settings, model_file, excitation, temperature, input_column, time_column,
                   rate, dt, output_file, as_json, quiet)
        return
    if reference_file is not None:
        _one_time_source(time_column, rate)
    for flag, given in open_loop_given.items():
        if not given or (reference_file is not None and flag in ("--time", "--rate")):
            continue  # a headerless reference file takes them as an excitation file does
        raise typer.BadParameter("is for --open-loop" if flag not in ("--time", "--rate") else
                                 "is for --open-loop or a --reference file", param_hint=flag)
    if model_file is None:
        raise typer.BadParameter("the controller's model is required (or give --open-loop)",
                                 param_hint="--model")
    if scenario is not None and reference_file is not None:
        raise typer.BadParameter("a recorded reference replaces the scenario's: give one of "
                                 "--scenario and --reference", param_hint="--reference")
    settings = _control(config, gain, plant, bandwidth_per_s, noise_rms, current_limits,
                        scenario=scenario, dt_s=dt, duration_s=duration, seed=seed,
                        record_every=record_every)
    reference = (None if reference_file is None
                 else LogSpec(reference_file, {"reference": reference_column},
                              time=time_column, rate_hz=rate))
    request = SimulateRequest(model_file, settings, adapt=not no_adapt, reference=reference,
                              duration_limited=duration is not None,
                              output_path=_file(output_file))
    with StderrProgress("simulate", quiet) as progress:
        outcome = run_simulate(request, progress)
    _notes(outcome.notes, quiet)
    _warn(outcome.warnings, quiet)
    if output_file == "-":
        _emit(outcome.csv())
    _say(outcome.summary(), quiet)
    if as_json:
        _emit(_json(outcome.to_dict()))


@app.command()
@_handle_errors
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
    temperature_column: Annotated[Optional[str], _option(
        "--temperature-column", metavar="COLUMN", panel=_TEMPERATURE_PANEL, help="A column "
        "of the run in °C (name or 0-based index): the measured temperature a temperature "
        "family's controller reads (a run simulated with a family has it as "
        "temperature_measured); with --closed-loop, the plant's temperature, by default the "
        "run's temperature column.")] = None,
    temperature: Annotated[Optional[float], _option(
        "--temperature", metavar="DEG_C", panel=_TEMPERATURE_PANEL, help="One temperature in "
        "°C for the whole run, instead.")] = None,
    output_file: Annotated[Optional[str], _output("CSV to write (- for stdout).")] = None,
    as_json: JsonFlag = False, quiet: Quiet = False,
):
    """Feed a recorded run's reference and measured position through the controller.

    A temperature family's controller needs --temperature-column NAME or --temperature T. With
    --closed-loop the simulated plant follows the run's temperature column (a simulated run's
    true temperature), for any model."""
    from msmatool.workflows.predict import check_temperature_options
    from msmatool.workflows.replay import ReplayRequest, run_replay

    _one_stdout_user(as_json, output_file)
    check_temperature_options(temperature, temperature_column)  # before any file is read
    if not closed_loop:
        for flag, value in (("--bandwidth-per-s", bandwidth_per_s), ("--noise-rms", noise_rms)):
            if value is not None:
                raise typer.BadParameter("is for --closed-loop: without it the record's "
                                         "measurements stand for the plant", param_hint=flag)
    settings = _control(config, gain, plant, bandwidth_per_s, noise_rms, current_limits)
    request = ReplayRequest(run_file, model_file, settings, adapt=not no_adapt,
                            closed_loop=closed_loop, output_path=_file(output_file),
                            temperature_column=temperature_column, temperature_c=temperature)
    with StderrProgress("replay", quiet) as progress:
        outcome = run_replay(request, progress)
    _notes(outcome.notes, quiet)
    _warn(outcome.warnings, quiet)
    if output_file == "-":
        _emit(outcome.csv())
    _say(outcome.summary(), quiet)
    if as_json:
        _emit(_json(outcome.to_dict()))


@app.command()
@_handle_errors
def dynamics(
    step_log: Annotated[str, typer.Argument(metavar="STEP_LOG",
                                            help="Step-response log (current steps) or -.")],
    model_file: ModelOption,
    output_file: Annotated[Optional[str], _output(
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

    _one_stdout_user(as_json, output_file)
    spec = _log_options(input_column, output_column, time_column, rate, nan,
                        resample).spec(step_log, _NO_LOG_SECTION)
    outcome = run_dynamics(DynamicsRequest(model_file, spec, seconds(warmup) or 0.0,
                                           _file(output_file), temperature, temperature_column))
    _warn(outcome.warnings, quiet)
    if output_file == "-":
        _emit(outcome.document.to_json())
    _say(outcome.summary(), quiet)
    if output_file is None:
        _say("model not saved: give -o FILE to write it with the dynamics block", quiet)
    if as_json:
        _emit(_json(outcome.to_dict()))


@app.command()
@_handle_errors
@_takes_options_of(_executor_options)
def tune(
    model_file: ModelOption,
    output_file: Annotated[str, _output("TOML file of the tuned \\[controller] gains (- for "
                                        "stdout).")],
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

    _one_stdout_user(as_json, output_file)
    executor = _executor_options(**executor_options)
    settings = _control(config, gain, plant, bandwidth_per_s, noise_rms, current_limits)
    request = tune_request(model_file, settings, config, _file(output_file), scenario=scenario,
                           budget=budget, seed=seed, executor=executor)
    with StderrProgress("tune", quiet) as progress:
        outcome = run_tune(request, progress)
    _notes(outcome.notes, quiet)
    _warn(outcome.warnings, quiet)
    if output_file == "-":
        _emit(outcome.text)
    _say(outcome.summary(), quiet)
    if as_json:
        _emit(_json(outcome.to_dict()))


# ----------------------------------------------------------------------------- report
@app.command()
@_handle_errors
def report(
    inputs: Annotated[Optional[list[str]], typer.Argument(
        metavar="[MODEL.json] [LOG] [RUN.csv]...",
        help="Model files (.json); after a model, the lab log it was identified from; run CSVs "
        "written by simulate or replay (columns reference, desired, position, input).")] = None,
    output_file: Annotated[Optional[str], _output("Report file to write. \\[default: stdout]")] = None,
    output_format: Annotated[ReportFormat, typer.Option(
        "--format", help="html (one self-contained page), md or json.")] = ReportFormat("html"),
    figures: Annotated[Optional[str], typer.Option(
        "--figures", help="Also write every figure as a PNG file into this folder (md and json "
        "name the files). \\[default for md with -o: figures/ beside the page]")] = None,
    title: Annotated[str, typer.Option("--title", help="Title of the report.")] = "msmatool report",
    plant: _plant_option("each model's own, and a run's recorded model's") = None,
    config: ConfigFile = None,
    quiet: Quiet = False,
    input_column: InputColumn = None, output_column: OutputColumn = None,
    time_column: TimeColumn = None, rate: Rate = None,
):
    """A report with the paper's figures and the metrics of models and runs (the lab logs
    read with --input, --output, --time or --rate, as identify reads them)."""
    from msmatool.workflows.report import ReportRequest, run_report

    settings = _control(config)
    gains, scenario = settings.gains, settings.scenario
    columns = {role: column for role, column in (("input", input_column),
                                                 ("output", output_column)) if column}
    outcome = run_report(ReportRequest(
        tuple(inputs or ()), (gains.input_min, gains.input_max) if settings.limits_given else None,
        output_format.value, title, _file(output_file), figures, scenario.band_um,
        scenario.band, plant, log_columns=columns, log_time=time_column, log_rate_hz=rate))
    _warn(outcome.warnings, quiet)
    if outcome.figures_dir is not None:
        _say(f"wrote {len(outcome.figures_written)} figures into {outcome.figures_dir}", quiet)
    if outcome.output_path is None:
        _emit(outcome.text)
    else:
        _say(f"wrote {output_file}: {outcome.figure_count} figures, {outcome.table_count} "
             "tables", quiet)


# ----------------------------------------------------------------------------- export-c
@app.command("export-c")
@_handle_errors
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

    outcome = run_export_c(ExportCRequest(model_file, _control(config, gain), not no_adapt,
                                          output_dir))
    _warn(outcome.warnings, quiet)
    family = "" if outcome.knots is None else f"temperature family, {outcome.knots}: the _t API; "
    _say(f"wrote {' and '.join(outcome.files)} ({family}dt = {outcome.dt_s:g} s, model SHA-256 "
         f"{outcome.model_sha256[:12]}…)", quiet)


# ----------------------------------------------------------------------------- demo
@app.command()
@_handle_errors
def demo(
    out: Annotated[str, typer.Option("--out", help="Folder for the demo's files (created).")] = "demo-out",
    as_json: JsonFlag = False, quiet: Quiet = False,
):
    """The main job end to end on the shipped demo data: identify, validate, compensate,
    control on the simulated actuator, report."""
    from msmatool.demo import run_demo

    with StderrProgress("demo", quiet) as progress:
        summary = run_demo(Path(out), progress)
    _warn(summary.warnings, quiet)
    _emit(_json(summary.to_dict()) if as_json else summary.table() + "\n")


def _version_callback(value: bool):
    if value:
        typer.echo(f"msmatool {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[Optional[bool], typer.Option(
        "--version", callback=_version_callback, is_eager=True, help="Show the version and exit.")] = None,
):
    """Identify, invert and control hysteretic smart-material actuators."""


def _flowing(text: str) -> str:
    """A docstring as one line per paragraph: typer's rich help keeps its line breaks."""
    paragraphs = re.split(r"\n\s*\n", inspect.cleandoc(text))
    return "\n\n".join(" ".join(paragraph.split()) for paragraph in paragraphs)


for _typer_app in (app, batch_app):
    for _info in _typer_app.registered_commands:
        if _info.help is None and _info.callback.__doc__:
            _info.help = _flowing(_info.callback.__doc__)


def run() -> None:
    """The console script (``msmatool``): the app, built with only the command the arguments
    name. Typer turns every command's options into click objects on each start (about 50 ms
    for all of them, a few for one); ``msmatool --help``, ``--version`` and an unknown name get
    the whole app, so their help and errors are typer's own."""
    import copy
    import sys

    from typer.main import get_command_name

    from msmatool import _lean_help, _own_process

    _own_process.console = True
    _lean_help.defer_unused_rich_modules()

    name = sys.argv[1] if len(sys.argv) > 1 else None
    commands = [info for info in app.registered_commands
                if get_command_name(info.name or info.callback.__name__) == name]
    groups = [info for info in app.registered_groups if info.name == name]
    chosen = app
    if commands or groups:
        chosen = copy.copy(app)  # the module's app keeps every command (tests, the demo)
        chosen.registered_commands, chosen.registered_groups = commands, groups
    chosen(prog_name="msmatool")
