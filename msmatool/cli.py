"""The msmatool command line: parse, call the library, format. No mathematics here.

Results (JSON, CSV, model files with ``-o -``) go to stdout; progress, summaries and warnings go
to stderr. Library errors become one line ``Error: ...`` and an exit code (1 data or runtime
error, 2 usage error, 3 solver failure). Heavy modules are imported inside the commands so that
``msmatool --help`` stays fast.
"""

from __future__ import annotations

import functools
import json
import sys
from dataclasses import replace
from pathlib import Path
from enum import Enum
from typing import Annotated, Optional

import numpy as np
import typer

from msmatool import __version__
from msmatool.errors import ConfigError, DataError, MsmaError

app = typer.Typer(
    name="msmatool",
    help="Identify, invert and control hysteretic smart-material actuators "
    "(modified Prandtl–Ishlinskii model).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

_LOG_PANEL = "Log columns and cleaning"
_MODEL_PANEL = "Model structure"
_VALIDATION_PANEL = "Validation"

# ----------------------------------------------------------------------------- shared options
InputColumn = Annotated[
    Optional[str],
    typer.Option("--input", help="Input (current) column: name or 0-based index. \\[default: current]",
                 rich_help_panel=_LOG_PANEL),
]
OutputColumn = Annotated[
    Optional[str],
    typer.Option("--output", help="Output (displacement) column: name or 0-based index. "
                 "\\[default: displacement]", rich_help_panel=_LOG_PANEL),
]
TimeColumn = Annotated[
    Optional[str],
    typer.Option("--time", help="Time column in s: name or 0-based index. \\[default: time]",
                 rich_help_panel=_LOG_PANEL),
]
Rate = Annotated[
    Optional[float],
    typer.Option("--rate", help="Sampling rate in Hz, for logs without a time column.",
                 rich_help_panel=_LOG_PANEL),
]
class ThresholdChoice(str, Enum):
    uniform = "uniform"
    quantile = "quantile"
    optimize = "optimize"


class LossChoice(str, Enum):
    l2 = "l2"
    huber = "huber"


class NanChoice(str, Enum):
    error = "error"
    drop = "drop"
    interpolate = "interpolate"


NanPolicy = Annotated[
    Optional[NanChoice],
    typer.Option("--nan", help="NaN or infinite cells: error, drop or interpolate. \\[default: error]",
                 rich_help_panel=_LOG_PANEL),
]
Resample = Annotated[
    Optional[bool],
    typer.Option("--resample/--no-resample", help="Interpolate non-uniform sampling onto a "
                 "uniform grid instead of failing.", rich_help_panel=_LOG_PANEL),
]
InputUnit = Annotated[
    Optional[str],
    typer.Option("--input-unit", help="Unit of the input when the header has none. \\[default: A]",
                 rich_help_panel=_LOG_PANEL),
]
OutputUnit = Annotated[
    Optional[str],
    typer.Option("--output-unit", help="Unit of the output when the header has none. "
                 "\\[default: um]", rich_help_panel=_LOG_PANEL),
]
JsonFlag = Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout.")]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress or summary on stderr.")]
ConfigFile = Annotated[
    Optional[str], typer.Option("--config", "-c", help="TOML file overriding configs/default.toml.")
]

DEFAULT_UNITS = {"input": "A", "output": "um"}


def _handle_errors(command):
    """Turn library errors into 'Error: ...' on stderr and the error's exit code."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except MsmaError as exc:
            typer.echo(f"Error: {exc}", err=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            typer.echo("Interrupted.", err=True)
            raise typer.Exit(130) from None

    return wrapper


class _Progress:
    """Progress on stderr: a rich bar on a terminal, one line per stage otherwise."""

    def __init__(self, label: str, quiet: bool):
        self.label = label
        self.quiet = quiet
        self.stage = None
        self.bar = None
        self.task = None

    def __enter__(self):
        if not self.quiet and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self.bar = Progress(
                TextColumn(f"{self.label}: {{task.description}}"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TimeElapsedColumn(),
                console=Console(stderr=True),
                transient=True,
            )
            self.bar.__enter__()
        return self

    def __call__(self, stage: str, done: int, total: int):
        if self.quiet:
            return
        if self.bar is not None:
            if stage != self.stage:
                self.task = self.bar.add_task(stage, total=total)
            self.bar.update(self.task, completed=done, total=total)
        elif stage != self.stage:
            typer.echo(f"{self.label}: {stage}", err=True)
        self.stage = stage

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.__exit__(*exc)
        return False


def _number_list(text: Optional[str], option: str):
    if text is None:
        return None
    values = []
    for entry in text.split(","):
        try:
            values.append(float(entry))
        except ValueError:
            raise typer.BadParameter(
                f"'{entry.strip()}' is not a number (expected e.g. 0,0.5,1)", param_hint=option
            ) from None
    return values


def _read_signals(source, selectors, time, rate, nan, resample, units=None):
    from msmatool.formats.logs import extract_signals, read_table

    table = read_table(source, stdin=sys.stdin.buffer if source == "-" else None)
    return extract_signals(
        table,
        selectors,
        time=time,
        rate_hz=rate,
        nan=nan.value if isinstance(nan, NanChoice) else (nan or "error"),
        resample=bool(resample),
        units=units,
    )


def _emit(text: str, output: Optional[str]):
    """Write ``text`` to stdout (output None or '-') or atomically to a file."""
    if output in (None, "-"):
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        from msmatool.formats.atomic import write_atomic

        write_atomic(output, text)


def _json(document, indent=2) -> str:
    """Strict JSON (no NaN or Infinity, which other tools cannot parse)."""
    return json.dumps(document, indent=indent, allow_nan=False)


def _one_stdout_user(as_json: bool, output_file: Optional[str]):
    if as_json and output_file == "-":
        raise typer.BadParameter("--json and -o - would both write to stdout", param_hint="--json")


def _model_and_log(model_file, log, input_column, output_column, time_column, rate, nan,
                   resample, quiet):
    """The model file and a current/displacement log in its units (shared by predict and
    dynamics)."""
    from msmatool.formats.modelfile import read_model

    document = read_model(model_file)
    signals = _read_signals(
        log,
        {"input": input_column or "current", "output": output_column or "displacement"},
        time_column, rate, nan, resample,
    )
    _warn(signals.warnings, quiet)
    for role in ("input", "output"):
        _check_units(role, signals.units[role], document.units[role], signals.source)
    return document, signals


def _check_output_folder(path: Optional[str]):
    """Fail before the work, not after it, when an output file cannot be written there."""
    if path in (None, "-"):
        return
    from msmatool.formats.atomic import check_writable

    check_writable(path)


def _warn(messages, quiet: bool):
    if not quiet:
        for message in messages:
            typer.echo(f"Warning: {message}", err=True)


def _check_units(kind: str, found: Optional[str], expected: Optional[str], source: str,
                 reference: Optional[str] = None):
    if found and expected and found != expected:
        reference = reference or f"the model's {kind}"
        raise DataError(f"{source}: the {kind} is in {found} but {reference} is in {expected}")


def _metrics_lines(title: str, fit: dict, extra=()) -> str:
    rows = [
        ("samples", f"{fit['samples']}"),
        ("nrmse", f"{fit['nrmse_percent']:.3f} % of range"),
        ("max error", f"{fit['max_error_percent_of_range']:.3f} % of range, "
                      f"{fit['max_error_percent_of_peak']:.3f} % of peak"),
        ("rms error", f"{fit['rms_error']:.4g}"),
        ("fit", f"{fit['fit_percent']:.2f} %"),
        *extra,
    ]
    width = max(len(name) for name, _ in rows)
    return "\n".join([title] + [f"  {name:<{width}}  {value}" for name, value in rows])


# ----------------------------------------------------------------------------- identify
@app.command()
@_handle_errors
def identify(
    log: Annotated[str, typer.Argument(help="Lab log (CSV, TSV, .dat/.txt, .mat) or - for stdin.")],
    output_file: Annotated[
        Optional[str], typer.Option("--output-file", "-o", help="Model file to write (- for stdout).")
    ] = None,
    config: ConfigFile = None,
    play_order: Annotated[Optional[int], typer.Option(
        "--play-order", help="N, plays besides the identity play.", rich_help_panel=_MODEL_PANEL)] = None,
    deadzone_order: Annotated[Optional[int], typer.Option(
        "--deadzone-order", help="L, dead zones on each side.", rich_help_panel=_MODEL_PANEL)] = None,
    play_thresholds: Annotated[Optional[str], typer.Option(
        "--play-thresholds", help="r0,r1,... in input units (r0 = 0).", rich_help_panel=_MODEL_PANEL)] = None,
    deadzone_thresholds: Annotated[Optional[str], typer.Option(
        "--deadzone-thresholds", help="Breakpoints d' of the static characteristic in output "
        "units relative to the offset, ascending, 2L+1 values with 0 in the middle.",
        rich_help_panel=_MODEL_PANEL)] = None,
    input_offset: Annotated[Optional[str], typer.Option(
        "--input-offset", help="i0 in input units, or auto (centre of the input range).",
        rich_help_panel=_MODEL_PANEL)] = None,
    warmup: Annotated[Optional[str], typer.Option(
        "--warmup", help="Seconds excluded from fit and metrics, or auto (until every play has "
        "forgotten its initial state).")] = None,
    no_refine: Annotated[bool, typer.Option(
        "--no-refine", help="Keep the QP solution; skip the output-error refinement.")] = False,
    thresholds: Annotated[Optional[ThresholdChoice], typer.Option(
        "--thresholds", help="Place the thresholds uniformly (DESIGN §4), from the log's "
        "quantiles, or optimize them with the weights. \\[default: uniform]",
        rich_help_panel=_MODEL_PANEL)] = None,
    loss: Annotated[Optional[LossChoice], typer.Option(
        "--loss", help="Loss of the output-error refinement; huber resists sensor glitches. "
        "\\[default: l2]", rich_help_panel=_MODEL_PANEL)] = None,
    seed: Annotated[Optional[int], typer.Option(
        "--seed", min=0, help="Seed of the refinement's extra starts and of the threshold "
        "search. \\[default: 0]", rich_help_panel=_MODEL_PANEL)] = None,
    orders: Annotated[Optional[str], typer.Option(
        "--orders", help="auto: choose N and L by the validation error ([orders] bounds of "
        "the configuration); without --validate or --split, validates on the last 30 %.",
        rich_help_panel=_MODEL_PANEL)] = None,
    max_play_order: Annotated[Optional[int], typer.Option(
        "--max-play-order", help="Largest N that --orders auto tries. \\[default: 12]",
        rich_help_panel=_MODEL_PANEL)] = None,
    max_deadzone_order: Annotated[Optional[int], typer.Option(
        "--max-deadzone-order", help="Largest L that --orders auto tries. "
        "\\[default: 6]", rich_help_panel=_MODEL_PANEL)] = None,
    validate: Annotated[Optional[str], typer.Option(
        "--validate", metavar="LOG2", help="Evaluate the model on a second log (same columns "
        "and units; metrics after its warm-up).", rich_help_panel=_VALIDATION_PANEL)] = None,
    split: Annotated[Optional[float], typer.Option(
        "--split", metavar="FRACTION", help="Fit on the first FRACTION of the log, validate on "
        "the rest (the play state carried across the cut).",
        rich_help_panel=_VALIDATION_PANEL)] = None,
    input_column: InputColumn = None,
    output_column: OutputColumn = None,
    time_column: TimeColumn = None,
    rate: Rate = None,
    nan: NanPolicy = None,
    resample: Resample = None,
    input_unit: InputUnit = None,
    output_unit: OutputUnit = None,
    as_json: JsonFlag = False,
    quiet: Quiet = False,
):
    """Identify an MPIM from a lab log (QP, then output-error refinement), optionally
    validated on held-out data and with the orders chosen by that validation."""
    from msmatool.formats.config import identification_settings, load_config, order_bounds
    from msmatool.formats.modelfile import identified_document
    from msmatool.hysteresis import validation as held_out
    from msmatool.hysteresis.identify import identify as run_identify

    _one_stdout_user(as_json, output_file)
    _check_output_folder(output_file)
    if orders is not None and orders.strip().lower() != "auto":
        raise typer.BadParameter(f"must be auto, got {orders!r} (give --play-order and "
                                 "--deadzone-order for fixed orders)", param_hint="--orders")
    if no_refine and loss is not None:
        raise typer.BadParameter("the loss is the refinement's, which --no-refine skips",
                                 param_hint="--loss")
    if validate is not None and split is not None:
        raise typer.BadParameter("give either --validate LOG2 or --split FRACTION, not both",
                                 param_hint="--split")
    if split is not None and not 0.0 < split < 1.0:  # bad input (issue 6): exit 1
        raise ConfigError(f"--split must be a fraction in (0, 1), got {split:g}")
    if validate == "-" and log == "-":
        raise typer.BadParameter("the log and the validation log cannot both be stdin",
                                 param_hint="--validate")
    if orders is not None and (play_order is not None or deadzone_order is not None
                               or play_thresholds is not None or deadzone_thresholds is not None):
        raise typer.BadParameter("--orders auto chooses N and L itself: drop --play-order, "
                                 "--deadzone-order and the threshold lists", param_hint="--orders")
    configuration = load_config(config)
    section = configuration["identify"]
    identification_settings(section)  # a bad configuration file is a data error (exit 1)
    overrides = {
        "play_order": play_order,
        "deadzone_order": deadzone_order,
        "play_thresholds": _number_list(play_thresholds, "--play-thresholds"),
        "deadzone_thresholds": _number_list(deadzone_thresholds, "--deadzone-thresholds"),
        "input_offset": _number_or_auto(input_offset, "--input-offset"),
        "warmup_s": _number_or_auto(warmup, "--warmup", minimum=0.0),
        "refine": False if no_refine else None,
        "threshold_method": thresholds.value if thresholds is not None else None,
        "loss": loss.value if loss is not None else None,
        "seed": seed,
    }
    if play_thresholds is not None and play_order is None:
        section.pop("play_order", None)
    if deadzone_thresholds is not None and deadzone_order is None:
        section.pop("deadzone_order", None)
    section.update({k: v for k, v in overrides.items() if v is not None})
    try:
        settings = identification_settings(section)
    except ConfigError as exc:  # the file was fine, so a flag is at fault: a usage error
        raise typer.BadParameter(str(exc)) from None
    _check_orders(settings, play_order, deadzone_order)
    if orders is None and (max_play_order is not None or max_deadzone_order is not None):
        raise typer.BadParameter("--max-play-order and --max-deadzone-order bound --orders "
                                 "auto: give it too", param_hint="--orders")
    if orders is not None:
        order_section = dict(configuration["orders"])
        order_bounds(order_section)  # the file's bounds are checked before a flag changes them
        for key, value in (("play", max_play_order), ("deadzone", max_deadzone_order)):
            if value is not None:
                order_section[key] = [order_section[key][0], value]
        play_orders, deadzone_orders, penalty = order_bounds(order_section)
        if not play_orders or not deadzone_orders:
            raise ConfigError(
                f"the order bounds leave no candidate: N in {order_section['play']}, "
                f"L in {order_section['deadzone']}")
        if split is None and validate is None:
            split = held_out.DEFAULT_ORDERS_SPLIT
    log_section = configuration["log"]
    log_options = dict(
        time=time_column, rate=rate, nan=nan or log_section["nan"],
        resample=log_section["resample"] if resample is None else resample,
        units={"input": input_unit, "output": output_unit},
    )
    selectors = {"input": input_column or "current", "output": output_column or "displacement"}
    signals = _read_signals(log, selectors, **log_options)
    _warn(signals.warnings, quiet)
    units = {role: signals.units[role] or DEFAULT_UNITS[role] for role in ("input", "output")}
    time, current, displacement = (signals.time, signals.values["input"],
                                   signals.values["output"])
    fit_log = (time, current, displacement)
    check = None
    if validate is not None:
        second = _read_signals(validate, selectors, **log_options)
        _warn(second.warnings, quiet)
        for role in ("input", "output"):
            _check_units(role, second.units[role] or DEFAULT_UNITS[role], units[role],
                         second.source, f"the {role} of {signals.source}")
            first_name, second_name = signals.names[role], second.names[role]
            if (first_name.lower() != second_name.lower()
                    and not (first_name.isdigit() or second_name.isdigit())):
                raise DataError(
                    f"{second.source}: the {role} is column '{second_name}' but in "
                    f"{signals.source} it is '{first_name}': a validation log needs the same "
                    "signals (rename the column, or select both by index)")
        warmup_s = settings.warmup_s

        def check(model):
            return held_out.validate_log(model, second.time, second.values["input"],
                                         second.values["output"], second.source, warmup_s)
    elif split is not None:
        cut = held_out.split_sample(time, split)
        fit_log = (time[:cut], current[:cut], displacement[:cut])

        def check(model):
            return held_out.validate_split(model, time, current, displacement, cut,
                                           signals.source, split)
    selection = validation = None
    with _Progress("identify", quiet) as progress:
        if orders is not None:
            selection = held_out.select_orders(fit_log, check, settings, play_orders,
                                               deadzone_orders, penalty, progress)
            result, validation = selection.result, selection.validation
            settings = result.settings
        else:
            result = run_identify(*fit_log, settings, progress)
            if check is not None:
                progress("validation", 0, 1)
                validation = check(result.model)
    if validation is not None and validation.warning:
        _warn([f"validation: {validation.warning}"], quiet)
    if selection is not None and not quiet:
        typer.echo(f"orders tried (score = validation nrmse x (1 + {penalty:g} x parameters), "
                   f"validated on {_validation_name(validation)}):", err=True)
        typer.echo(selection.table(), err=True)
    _warn(result.warnings, quiet)
    glitch_message = result.glitches.message(units["output"]) if result.glitches else None
    if glitch_message:
        _warn([glitch_message], quiet)
    document = identified_document(result, signals, units, {
        "identify": settings.to_dict(),
        "log": {"source": signals.source, "columns": signals.names,
                "sample_rate_hz": signals.sample_rate_hz},
        "validation": None if check is None else (
            {"split": split} if validate is None else {"log": second.source,
                                                       "input_sha256": second.sha256}),
    }, validation=validation, orders=selection, fitted_rows=slice(0, fit_log[0].size))
    fit = document.fit
    if output_file is not None:
        _emit(document.to_json(), output_file)
    if not quiet:
        typer.echo(_metrics_lines(
            f"identified N = {settings.play_order}, L = {settings.deadzone_order} from "
            f"{signals.source}" + (f" (first {split:g})" if split is not None else "")
            + f" (thresholds {settings.threshold_method}, warm-up {result.warmup_s:g} s, "
            f"QP {result.status}"
            + (f", refined in {result.refinement.iterations} iterations" if result.refinement else "")
            + ")", fit), err=True)
        if validation is not None:
            typer.echo(_metrics_lines(
                f"validated on {_validation_name(validation)}", fit["validation"],
                [_mean_error_row(validation, units["output"])]), err=True)
        if output_file is None:
            typer.echo("model not saved: give -o FILE to write it", err=True)
    if as_json:
        model_path = None if output_file in (None, "-") else str(Path(output_file))
        _emit(_json({"model": model_path, "fit": document.to_dict()["fit"]}, indent=2) + "\n", None)


def _validation_name(validation) -> str:
    if validation.kind == "split":
        return f"{validation.source} after the cut at {validation.start_s:g} s"
    return f"{validation.source} (after its {validation.start_s:g} s warm-up)"


def _check_orders(settings, play_order, deadzone_order):
    if play_order is not None and settings.play_thresholds is not None and play_order != settings.play_order:
        raise typer.BadParameter(
            f"--play-order {play_order} disagrees with the {len(settings.play_thresholds)} play "
            f"thresholds given (N = {settings.play_order})", param_hint="--play-order"
        )
    if (deadzone_order is not None and settings.deadzone_thresholds is not None
            and deadzone_order != settings.deadzone_order):
        raise typer.BadParameter(
            f"--deadzone-order {deadzone_order} disagrees with the "
            f"{len(settings.deadzone_thresholds)} dead-zone thresholds given "
            f"(L = {settings.deadzone_order})", param_hint="--deadzone-order"
        )


# ----------------------------------------------------------------------------- predict
@app.command()
@_handle_errors
def predict(
    model_file: Annotated[str, typer.Argument(metavar="MODEL", help="Model file (JSON).")],
    log: Annotated[str, typer.Argument(help="Lab log or - for stdin.")],
    output_file: Annotated[
        Optional[str], typer.Option("--output-file", "-o", help="CSV to write \\[default: stdout].")
    ] = None,
    warmup: Annotated[Optional[str], typer.Option(
        "--warmup", help="Seconds excluded from the metrics, or auto.")] = None,
    input_column: InputColumn = None,
    output_column: OutputColumn = None,
    time_column: TimeColumn = None,
    rate: Rate = None,
    nan: NanPolicy = None,
    resample: Resample = None,
    as_json: JsonFlag = False,
    quiet: Quiet = False,
):
    """Predict the displacement of a log with a model: CSV time,input,measured,predicted,error."""
    from msmatool.formats.tables import csv_text
    from msmatool.hysteresis.identify import find_glitches
    from msmatool.hysteresis.validation import validate_log

    _one_stdout_user(as_json, output_file)
    _check_output_folder(output_file)
    document, signals = _model_and_log(model_file, log, input_column, output_column, time_column,
                                       rate, nan, resample, quiet)
    # the evaluation of identify --validate, on any log
    evaluation = validate_log(document.model, signals.time, signals.values["input"],
                              signals.values["output"], signals.source,
                              warmup_s=_seconds_or_auto(warmup))
    if evaluation.warning:
        _warn([evaluation.warning], quiet)
    glitches = find_glitches(signals.time, signals.values["output"], evaluation.predicted,
                             start=evaluation.start_sample)
    glitch_message = glitches.message(document.units.get("output", ""))
    if glitch_message:
        _warn([glitch_message], quiet)
    if as_json:
        _emit(_json({"warmup_s": evaluation.start_s, "metrics": evaluation.fit.to_dict(),
                     "mean_error": evaluation.mean_error,
                     "nrmse_without_mean_error_percent":
                         evaluation.nrmse_without_mean_error_percent,
                     "glitches": glitches.to_dict()}, indent=2) + "\n", None)
    if output_file is not None or not as_json:
        _emit(csv_text({
            "time": signals.time,
            "input": signals.values["input"],
            "measured": signals.values["output"],
            "predicted": evaluation.predicted,
            "error": signals.values["output"] - evaluation.predicted,
        }), output_file if output_file is not None else None)
    if not quiet:
        typer.echo(_metrics_lines(
            f"{signals.source} with {model_file} (warm-up {evaluation.start_s:g} s)",
            evaluation.fit.to_dict(), [_mean_error_row(evaluation, document.units["output"])]),
            err=True)


def _mean_error_row(validation, output_unit: str) -> tuple:
    return ("mean error", f"{validation.mean_error:+.4g} {output_unit} (nrmse "
                          f"{validation.nrmse_without_mean_error_percent:.3f} % without it: an "
                          "offset between runs is not hysteresis)")


def _number_or_auto(text: Optional[str], option: str, minimum: Optional[float] = None):
    """None for an absent option, "auto" for auto, else the number (BadParameter otherwise)."""
    if text is None:
        return None
    if text.strip().lower() == "auto":
        return "auto"
    try:
        value = float(text)
    except ValueError:
        raise typer.BadParameter(f"'{text}' is neither a number nor auto", param_hint=option) from None
    if not np.isfinite(value) or (minimum is not None and value < minimum):
        raise typer.BadParameter(f"must be a finite number >= {minimum:g}, got {text}"
                                 if minimum is not None else f"must be finite, got {text}",
                                 param_hint=option)
    return value


def _seconds_or_auto(text: Optional[str]) -> Optional[float]:
    value = _number_or_auto(text, "--warmup", minimum=0.0)
    return None if value in (None, "auto") else value


# ----------------------------------------------------------------------------- compensate
@app.command()
@_handle_errors
def compensate(
    model_file: Annotated[str, typer.Argument(metavar="MODEL", help="Model file (JSON).")],
    trajectory: Annotated[str, typer.Argument(metavar="TRAJ",
                                              help="Desired displacement (CSV…) or - for stdin.")],
    output_file: Annotated[
        Optional[str], typer.Option("--output-file", "-o", help="CSV to write \\[default: stdout].")
    ] = None,
    column: Annotated[Optional[str], typer.Option(
        "--column", help="Desired-displacement column: name or 0-based index. "
        "\\[default: displacement, else desired]")] = None,
    check: Annotated[bool, typer.Option(
        "--check", help="Add the round-trip error model(compensator(desired)) - desired.")] = False,
    time_column: TimeColumn = None,
    rate: Rate = None,
    nan: NanPolicy = None,
    resample: Resample = None,
    quiet: Quiet = False,
):
    """Feedforward compensation: desired displacement -> current through the inverse model."""
    from msmatool.formats.logs import extract_signals, read_table
    from msmatool.formats.modelfile import read_model
    from msmatool.formats.tables import csv_text

    _check_output_folder(output_file)
    document = read_model(model_file)
    table = read_table(trajectory, stdin=sys.stdin.buffer if trajectory == "-" else None)
    if column is None:
        names = [name.lower() for name in table.names]
        column = "desired" if "displacement" not in names and "desired" in names else "displacement"
    signals = extract_signals(table, {"desired": column}, time=time_column, rate_hz=rate,
                              nan=nan.value if nan else "error", resample=bool(resample))
    _warn(signals.warnings, quiet)
    _check_units("output", signals.units["desired"], document.units["output"], signals.source)
    desired = signals.values["desired"]
    current = document.model.inverse().compensate(desired)
    columns = {"time": signals.time, "desired": desired, "current": current}
    if check:
        columns["round_trip_error"] = document.model.predict(current) - desired
    _emit(csv_text(columns), output_file)
    if not quiet:
        output_range = document.fit.get("output_range")
        if output_range and (desired.min() < output_range[0] or desired.max() > output_range[1]):
            _warn([f"the desired displacement [{desired.min():g}, {desired.max():g}] leaves the "
                   f"identified range [{output_range[0]:g}, {output_range[1]:g}]: the model "
                   "extrapolates there"], quiet)
        message = (f"compensated {desired.size} samples: current {current.min():.4g} .. "
                   f"{current.max():.4g} {document.units['input']}")
        if check:
            message += f", max round-trip error {np.max(np.abs(columns['round_trip_error'])):.3g} " \
                       f"{document.units['output']}"
        typer.echo(message, err=True)


# ----------------------------------------------------------------------------- simulate
ModelOption = Annotated[str, typer.Option("--model", "-m", help="Identified model file (JSON).")]
NoAdapt = Annotated[bool, typer.Option(
    "--no-adapt", help="Freeze every estimate at the identified model (static-compensator "
    "baseline).")]


GainFlags = Annotated[Optional[list[str]], typer.Option(
    "--gain", metavar="NAME=VALUE",
    help="Override one [controller] gain, e.g. --gain alpha_per_s=120 (repeatable).",
    rich_help_panel="Controller gains")]


def _gain_overrides(flags: Optional[list[str]]) -> dict:
    """{'alpha_per_s': 120.0, ...} from repeated --gain NAME=VALUE (usage errors otherwise)."""
    from dataclasses import fields

    from msmatool.control.controller import ControllerGains

    known = [f.name for f in fields(ControllerGains)]
    out = {}
    for flag in flags or []:
        name, _, text = flag.partition("=")
        name = name.strip()
        if name not in known:
            raise typer.BadParameter(f"unknown gain '{name}' (known: {', '.join(known)})",
                                     param_hint="--gain")
        try:
            out[name] = float(text)
        except ValueError:
            raise typer.BadParameter(f"'{flag}' is not NAME=NUMBER", param_hint="--gain") from None
    return out


def _control_configuration(config: Optional[str], scenario: Optional[str], dt: Optional[float],
                           overrides: dict, gains: Optional[list[str]] = None):
    """Merged configuration, gains, plant and scenario; flags override files."""
    from msmatool.formats.config import (
        controller_gains, load_config, plant_settings, scenario_settings,
    )

    configuration = load_config(config, scenario)
    configuration["controller"].update(_gain_overrides(gains))
    if dt is not None:
        configuration["controller"]["dt_s"] = dt
    for section, values in overrides.items():
        configuration[section].update({k: v for k, v in values.items() if v is not None})
    return (configuration, controller_gains(configuration), plant_settings(configuration),
            scenario_settings(configuration))


def _lambda_from(document) -> Optional[float]:
    dynamics = document.extra.get("dynamics")
    if dynamics is None:
        return None
    value = dynamics.get("lambda") if isinstance(dynamics, dict) else None
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0
            or not np.isfinite(value)):
        raise DataError(f"the model file's dynamics.lambda must be a finite number > 0, got {value!r}")
    return float(value)


def _tracking_lines(title: str, metrics: dict) -> str:
    width = max(len(name) for name in metrics)
    rows = [f"  {name:<{width}}  {value:.4g}" if isinstance(value, float) else
            f"  {name:<{width}}  {value}" for name, value in metrics.items()]
    return "\n".join([title] + rows)


@app.command()
@_handle_errors
def simulate(
    model_file: ModelOption,
    config: ConfigFile = None,
    scenario: Annotated[Optional[str], typer.Option(
        "--scenario", help="Built-in scenario: steps (paper scenario 1) or sines (scenario 2, "
        "with heating and cooling).")] = None,
    reference_file: Annotated[Optional[str], typer.Option(
        "--reference", help="Take the reference from this recorded run (CSV…) instead.")] = None,
    reference_column: Annotated[str, typer.Option(
        "--reference-column", help="Column of --reference holding the reference.")] = "reference",
    duration: Annotated[Optional[float], typer.Option("--duration", help="Seconds to simulate.")] = None,
    dt: Annotated[Optional[float], typer.Option("--dt", help="Controller step, s.")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Seed of the sensor noise.")] = None,
    record_every: Annotated[Optional[int], typer.Option(
        "--record-every", help="Record one step in this many (replay needs 1).")] = None,
    no_adapt: NoAdapt = False,
    gain: GainFlags = None,
    output_file: Annotated[Optional[str], typer.Option(
        "--output-file", "-o", help="Run CSV to write (- for stdout).")] = None,
    as_json: JsonFlag = False,
    quiet: Quiet = False,
):
    """Simulate the adaptive controller on the simulated actuator."""
    from msmatool.control.simulation import simulate as run_simulation
    from msmatool.formats.modelfile import read_model
    from msmatool.formats.tables import csv_text

    _one_stdout_user(as_json, output_file)
    _check_output_folder(output_file)
    document = read_model(model_file)
    configuration, gains, plant, scenario_ = _control_configuration(
        config, scenario, dt, {"scenario": {"duration_s": duration},
                               "simulate": {"seed": seed, "record_every": record_every}}, gain)
    reference = None
    if reference_file is not None:
        signals = _read_signals(reference_file, {"reference": reference_column}, None, None,
                                None, None)
        _check_units("output", signals.units["reference"], document.units["output"],
                     signals.source)
        grid = np.arange(signals.time[0], signals.time[-1] + 0.5 * gains.dt_s, gains.dt_s)
        if duration is not None:
            grid = grid[grid - grid[0] < duration]
        reference = np.interp(grid, signals.time, signals.values["reference"])
    with _Progress("simulate", quiet) as progress:
        run = run_simulation(
            document.model, gains, scenario_, plant,
            seed=configuration["simulate"]["seed"], adapt=not no_adapt,
            lambda_initial_per_s=_lambda_from(document), reference=reference,
            record_every=configuration["simulate"]["record_every"], progress=progress,
        )
    if output_file is not None:
        _emit(csv_text(run.table(), digits=17), output_file)
    if not quiet:
        label = "fixed compensator" if no_adapt else "adaptive"
        typer.echo(_tracking_lines(
            f"{label} controller, {scenario_.kind if reference is None else reference_file}, "
            f"{run.settings['steps']} steps of {gains.dt_s:g} s",
            run.metrics), err=True)
    if as_json:
        path = None if output_file in (None, "-") else output_file
        _emit(_json({"metrics": run.metrics, "output": path}) + "\n", None)


# ----------------------------------------------------------------------------- replay
@app.command()
@_handle_errors
def replay(
    run_file: Annotated[str, typer.Argument(metavar="RUN", help="Recorded run (CSV…) or -.")],
    model_file: ModelOption,
    config: ConfigFile = None,
    closed_loop: Annotated[bool, typer.Option(
        "--closed-loop", help="Re-run the recorded reference in closed loop on the simulated "
        "actuator and compare the tracking with the record.")] = False,
    no_adapt: NoAdapt = False,
    gain: GainFlags = None,
    output_file: Annotated[Optional[str], typer.Option(
        "--output-file", "-o", help="CSV to write (- for stdout).")] = None,
    as_json: JsonFlag = False,
    quiet: Quiet = False,
):
    """Feed a recorded run's reference and measured position through the controller."""
    from msmatool.control.simulation import replay as run_replay
    from msmatool.control.simulation import simulate as run_simulation
    from msmatool.control.simulation import tracking_metrics
    from msmatool.formats.logs import extract_signals, read_table
    from msmatool.formats.modelfile import read_model
    from msmatool.formats.tables import csv_text

    _one_stdout_user(as_json, output_file)
    _check_output_folder(output_file)
    document = read_model(model_file)
    configuration, gains, plant, scenario_ = _control_configuration(config, None, None, {}, gain)
    table = read_table(run_file, stdin=sys.stdin.buffer if run_file == "-" else None)
    lowered = [name.lower() for name in table.names]
    selectors = {"reference": "reference", "position": "position"}
    if "current" in lowered:
        selectors["current"] = "current"
    signals = extract_signals(table, selectors)
    for role in ("reference", "position"):
        _check_units("output", signals.units[role], document.units["output"], signals.source)
    lam0 = _lambda_from(document)
    if closed_loop:
        dt = float((signals.time[-1] - signals.time[0]) / (signals.time.size - 1))
        gains = replace(gains, dt_s=dt)
        with _Progress("replay", quiet) as progress:
            run = run_simulation(document.model, gains, scenario_, plant,
                                 seed=configuration["simulate"]["seed"], adapt=not no_adapt,
                                 lambda_initial_per_s=lam0,
                                 reference=signals.values["reference"], progress=progress)
        recorded_desired = (table.columns[table.find("desired", "desired")]
                            if "desired" in lowered else run.columns["desired"])
        if not np.all(np.isfinite(recorded_desired)):
            row = int(np.argmax(~np.isfinite(recorded_desired)))
            raise DataError(f"{signals.source}: {table.where(row)}, column 'desired': not finite")
        # both on the measured position: the record has no other
        recorded = tracking_metrics(signals.time, recorded_desired, signals.values["position"],
                                    None, float("nan"))
        recorded.pop("saturation_fraction")
        simulated = tracking_metrics(run.time, run.columns["desired"], run.columns["position"],
                                     None, run.metrics["saturation_fraction"])
        metrics = {"recorded": recorded, "simulated": simulated}
    else:
        run = run_replay(document.model, gains, signals.time, signals.values["reference"],
                         signals.values["position"], adapt=not no_adapt,
                         lambda_initial_per_s=lam0)
        metrics = dict(run.metrics)
        if "current" in signals.values:
            difference = run.columns["current"] - signals.values["current"]
            run.columns["recorded_current"] = signals.values["current"]
            run.columns["current_difference"] = difference
            metrics["max_abs_current_difference_a"] = float(np.max(np.abs(difference)))
    if output_file is not None:
        _emit(csv_text(run.table(), digits=17), output_file)
    if not quiet:
        if closed_loop:
            typer.echo(_tracking_lines("recorded run", metrics["recorded"]), err=True)
            typer.echo(_tracking_lines("re-run on the simulated actuator", metrics["simulated"]),
                       err=True)
        else:
            typer.echo(_tracking_lines(f"replayed {signals.source}", metrics), err=True)
    if as_json:
        path = None if output_file in (None, "-") else output_file
        _emit(_json({"metrics": metrics, "output": path}) + "\n", None)


# ----------------------------------------------------------------------------- dynamics
@app.command()
@_handle_errors
def dynamics(
    step_log: Annotated[str, typer.Argument(metavar="STEP_LOG",
                                            help="Step-response log (current steps) or -.")],
    model_file: ModelOption,
    output_file: Annotated[Optional[str], typer.Option(
        "--output-file", "-o", help="Model file to write with the dynamics block (- for stdout).")] = None,
    warmup: Annotated[Optional[str], typer.Option(
        "--warmup", help="Seconds at the start left out of the fit.")] = None,
    input_column: InputColumn = None,
    output_column: OutputColumn = None,
    time_column: TimeColumn = None,
    rate: Rate = None,
    nan: NanPolicy = None,
    resample: Resample = None,
    as_json: JsonFlag = False,
    quiet: Quiet = False,
):
    """Identify lambda* of P(s) = lambda*/(s + lambda*) from a step response, given the model."""
    from msmatool.control.dynamics import estimate_bandwidth
    from msmatool.formats.modelfile import with_dynamics

    _one_stdout_user(as_json, output_file)
    _check_output_folder(output_file)
    document, signals = _model_and_log(model_file, step_log, input_column, output_column,
                                       time_column, rate, nan, resample, quiet)
    fit = estimate_bandwidth(document.model, signals.time, signals.values["input"],
                             signals.values["output"], warmup_s=_seconds_or_auto(warmup) or 0.0)
    updated = with_dynamics(document, fit, signals.source, signals.sha256)
    block = updated.extra["dynamics"]
    if output_file is not None:
        _emit(updated.to_json(), output_file)
    if not quiet:
        typer.echo(
            f"lambda* = {fit.lambda_per_s:.4g} 1/s (time constant {1e3 / fit.lambda_per_s:.3g} ms) "
            f"from {signals.source}: rms error {fit.rms_error:.4g} {document.units['output']} "
            f"with dynamics, {fit.rms_error_static:.4g} without", err=True)
        if output_file is None:
            typer.echo("model not saved: give -o FILE to write it with the dynamics block", err=True)
    if as_json:
        _emit(_json({"lambda": fit.lambda_per_s, "unit": "1/s", "fit": block["fit"],
                     "model": None if output_file in (None, "-") else output_file}) + "\n", None)


# ----------------------------------------------------------------------------- tune
@app.command()
@_handle_errors
def tune(
    model_file: ModelOption,
    output_file: Annotated[str, typer.Option(
        "--output-file", "-o", help="TOML file of the tuned [controller] gains.")],
    config: ConfigFile = None,
    scenario: Annotated[Optional[str], typer.Option(
        "--scenario", help="Tune on this scenario only (steps or sines). [default: both]")] = None,
    budget: Annotated[Optional[int], typer.Option("--budget", help="Candidates to evaluate.")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Seed of the search.")] = None,
    jobs: Annotated[Optional[int], typer.Option("--jobs", help="Worker processes.")] = None,
    gain: GainFlags = None,
    as_json: JsonFlag = False,
    quiet: Quiet = False,
):
    """Search the controller gains that minimise tracking error on the simulated actuator."""
    from msmatool.control.tune import tune as run_tune
    from msmatool.formats.config import gains_toml, load_config, scenario_settings, tune_settings
    from msmatool.formats.modelfile import read_model

    _one_stdout_user(as_json, output_file)
    _check_output_folder(output_file)
    document = read_model(model_file)
    configuration, gains, plant, _ = _control_configuration(config, None, None, {}, gain)
    settings = tune_settings(configuration, budget=budget, seed=seed, jobs=jobs)
    names = [scenario] if scenario is not None else list(configuration["tune"]["scenarios"])
    scenarios = [scenario_settings(load_config(config, name)) for name in names]
    with _Progress("tune", quiet) as progress:
        result = run_tune(document.model, gains, scenarios, plant, settings, progress,
                          lambda_initial_per_s=_lambda_from(document))
    _emit(gains_toml(result.gains, {"cost": result.cost, "default_cost": result.default_cost,
                                    "scenarios": names, "model": model_file,
                                    "budget": settings.budget, "seed": settings.seed}),
          output_file)
    if not quiet:
        typer.echo(f"tuned over {', '.join(names)} with {settings.budget} candidates: cost "
                   f"{result.cost:.4g} (default gains {result.default_cost:.4g})", err=True)
        for name, value in result.to_dict()["gains"].items():
            typer.echo(f"  {name} = {value:.4g}", err=True)
    if as_json:
        _emit(_json(result.to_dict()) + "\n", None)


# ----------------------------------------------------------------------------- report
class ReportFormat(str, Enum):
    html = "html"
    md = "md"
    json = "json"


@app.command()
@_handle_errors
def report(
    inputs: Annotated[Optional[list[str]], typer.Argument(
        metavar="[MODEL.json] [LOG] [RUN.csv]...",
        help="Model files (.json); after a model, the lab log it was identified from; run CSVs "
        "written by simulate or replay (columns reference, desired, position, current).")] = None,
    output_file: Annotated[Optional[str], typer.Option(
        "--output-file", "-o", help="Report file to write [default: stdout].")] = None,
    output_format: Annotated[ReportFormat, typer.Option(
        "--format", help="html (one self-contained page), md or json.")] = ReportFormat.html,
    figures: Annotated[Optional[str], typer.Option(
        "--figures", help="Also write every figure as a PNG file into this folder.")] = None,
    title: Annotated[str, typer.Option("--title", help="Title of the report.")] = "msmatool report",
    config: ConfigFile = None,
    quiet: Quiet = False,
):
    """A report with the paper's figures and the metrics of models and runs."""
    from msmatool.report.html import build_report

    _check_output_folder(output_file)
    if figures is not None and Path(figures).exists() and not Path(figures).is_dir():
        raise DataError(f"{figures}: exists and is not a folder")
    _, gains, _, _ = _control_configuration(config, None, None, {})
    models, runs = _report_entries(inputs or [])
    built = build_report(models, runs, title=title,
                         current_limits=(gains.current_min_a, gains.current_max_a))
    if output_format is ReportFormat.html:
        text = built.html()
    elif output_format is ReportFormat.md:
        text = built.markdown()
    else:
        text = _json(built.to_dict()) + "\n"
    if figures is not None:
        Path(figures).mkdir(parents=True, exist_ok=True)
        written = built.write_figures(figures)
        if not quiet:
            typer.echo(f"wrote {len(written)} figures into {figures}", err=True)
    _emit(text, output_file)
    if not quiet and output_file not in (None, "-"):
        typer.echo(f"wrote {output_file}: {len(built.figures)} figures, {len(built.tables)} tables",
                   err=True)


def _report_entries(paths):
    """Models (each with the log that follows it, if any) and runs from the report's inputs."""
    from msmatool.formats.logs import extract_signals, read_table
    from msmatool.formats.modelfile import read_model
    from msmatool.report.html import ModelEntry, RunEntry

    models, runs = [], []
    for path in paths:
        if path.lower().endswith(".json"):
            models.append(ModelEntry(name=Path(path).name, document=read_model(path)))
            continue
        table = read_table(path)
        lowered = [name.lower() for name in table.names]
        if "reference" in lowered and "position" in lowered:
            columns = dict(zip(table.names, table.columns))
            if "time" not in columns:
                raise DataError(f"{path}: a run needs a 'time' column")
            runs.append(RunEntry(name=Path(path).name, time=columns.pop("time"), columns=columns))
            continue
        if not models or models[-1].has_log:
            raise DataError(f"{path}: a lab log must follow the model file it belongs to")
        log = extract_signals(table, {"input": "current", "output": "displacement"})
        previous = models[-1]
        models[-1] = ModelEntry(name=previous.name, document=previous.document, time=log.time,
                                current=log.values["input"], displacement=log.values["output"])
    return models, runs


# ----------------------------------------------------------------------------- export-c
@app.command("export-c")
@_handle_errors
def export_c(
    model_file: Annotated[str, typer.Argument(metavar="MODEL", help="Model file (JSON).")],
    output_dir: Annotated[str, typer.Option(
        "--output-dir", "-o", help="Folder for msma_model.h and msma_model.c (created).")],
    config: ConfigFile = None,
    no_adapt: NoAdapt = False,
    gain: GainFlags = None,
    quiet: Quiet = False,
):
    """Dependency-free C99 of the model, its inverse and the controller step, for firmware."""
    import hashlib

    from msmatool.codegen.c import generate_c
    from msmatool.formats.atomic import check_writable, write_atomic
    from msmatool.formats.modelfile import read_model

    folder = Path(output_dir)
    if folder.exists() and not folder.is_dir():
        raise DataError(f"{output_dir}: exists and is not a folder")
    document = read_model(model_file)
    _, gains, _, _ = _control_configuration(config, None, None, {}, gain)
    sha256 = hashlib.sha256(Path(model_file).read_bytes()).hexdigest()
    # both files are rendered before either is written
    files = generate_c(document, gains, sha256, adapt=not no_adapt,
                       lambda_initial_per_s=_lambda_from(document))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"{output_dir}: cannot create the folder ({exc.strerror})") from None
    for name in files:  # both targets checked before either is written
        check_writable(folder / name)
    for name, text in files.items():
        write_atomic(folder / name, text)
    if not quiet:
        typer.echo(f"wrote {folder / 'msma_model.h'} and {folder / 'msma_model.c'} "
                   f"(dt = {gains.dt_s:g} s, model SHA-256 {sha256[:12]}…)", err=True)


# ----------------------------------------------------------------------------- demo
@app.command()
@_handle_errors
def demo(
    out: Annotated[str, typer.Option("--out", help="Folder for the demo's files (created).")] = "demo-out",
    as_json: JsonFlag = False,
    quiet: Quiet = False,
):
    """The main job end to end on the shipped demo data: identify, validate, compensate,
    control on the simulated actuator, report."""
    from msmatool.demo import run_demo

    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise DataError(f"{out}: exists and is not a folder")
    folder.mkdir(parents=True, exist_ok=True)
    with _Progress("demo", quiet) as progress:
        summary = run_demo(folder, progress)
    _warn(summary.warnings, quiet)
    if as_json:
        _emit(_json(summary.to_dict(), indent=2) + "\n", None)
    else:
        _emit(summary.table() + "\n", None)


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

