"""The command line's shared options: their declarations, the choice enums and the option groups.

Declarations only: what a flag is called, its help and its help panel. What its value becomes
is :mod:`msmatool.cli.option_values`'s; an option that one command alone has is declared in that
command's signature. An option group (:func:`identify_flags`, :func:`executor_flags`) is a
function that is never called: its parameters declare options that several commands share.
:func:`takes_flags_of` gives a command those parameters, :func:`flags_of` takes their values
back out of what the command received. (A function, not a dataclass or a named tuple: building
either class costs ``msmatool --help`` about a millisecond.)
"""

# no ``from __future__ import annotations`` in the CLI's modules: typer would compile and
# evaluate every option's string annotation on each start (30 ms of ``msmatool --help``)
import inspect
from enum import Enum
from types import SimpleNamespace
from typing import Annotated, Optional

import typer

LOG_PANEL = "Log columns and cleaning"
MODEL_PANEL = "Model structure"
VALIDATION_PANEL = "Validation"
PLANT_PANEL = "Plant (the actuator simulated)"
EXECUTOR_PANEL = "Where the work runs"
OPEN_LOOP_PANEL = "Open loop (--open-loop: a lab log from the plant)"
LOGS_PANEL = "Several logs"
FAMILY_PANEL = "Temperature family"
TEMPERATURE_PANEL = "Temperature (a temperature-family model)"


def _choices(name: str, *values: str):
    return Enum(name, {value: value for value in values}, type=str)


ThresholdChoice = _choices("ThresholdChoice", "uniform", "quantile", "optimize")
QpModeler = _choices("QpModeler", "clarabel", "cvxpy")
LossChoice = _choices("LossChoice", "l2", "huber")
NanChoice = _choices("NanChoice", "error", "drop", "interpolate")
ReportFormat = _choices("ReportFormat", "html", "md", "json")
ExecutorChoice = _choices("ExecutorChoice", "local", "dask")
OffsetChoice = _choices("OffsetChoice", "shared", "per-log")
WeightChoice = _choices("WeightChoice", "samples", "equal")


def option(*names, panel=None, **kwargs):
    """A typer option shown in the help panel ``panel`` (None: the command's own options)."""
    return typer.Option(*names, rich_help_panel=panel, **kwargs)


def output_file_option(help_text: str):
    """``-o/--output-file`` with a command's own help."""
    return typer.Option("--output-file", "-o", help=help_text)


def plant_option(default: str):
    """``--plant``, its default as a command words it."""
    return Annotated[Optional[str], option(
        "--plant", metavar="PLANT", panel=PLANT_PANEL, help="synthetic (the demo's MSMA-like "
        f"actuator) or a model file: its MPIM, lambda*, noise and input range. \\[default: "
        f"{default}]")]


# ----------------------------------------------------------------------------- a log's reading
InputColumn = Annotated[Optional[str], option(
    "--input", help="Input (current) column: name or 0-based index. \\[default: current]",
    panel=LOG_PANEL)]
OutputColumn = Annotated[Optional[str], option(
    "--output", help="Output (displacement) column: name or 0-based index. "
    "\\[default: displacement]", panel=LOG_PANEL)]
TimeColumn = Annotated[Optional[str], option(
    "--time", help="Time column in s: name or 0-based index. \\[default: time]", panel=LOG_PANEL)]
Rate = Annotated[Optional[float], option(
    "--rate", help="Sampling rate in Hz, for logs without a time column.", panel=LOG_PANEL)]
NanPolicy = Annotated[Optional[NanChoice], option(
    "--nan", help="NaN or infinite cells: error, drop or interpolate. \\[default: error]",
    panel=LOG_PANEL)]
Resample = Annotated[Optional[bool], option(
    "--resample/--no-resample", help="Interpolate non-uniform sampling onto a uniform grid "
    "instead of failing.", panel=LOG_PANEL)]
InputUnit = Annotated[Optional[str], option(
    "--input-unit", help="Unit of the input when the header has none. \\[default: A]",
    panel=LOG_PANEL)]
OutputUnit = Annotated[Optional[str], option(
    "--output-unit", help="Unit of the output when the header has none. \\[default: um]",
    panel=LOG_PANEL)]
DecimalMark = Annotated[Optional[str], option(
    "--decimal", metavar="MARK", help="A text log's decimal mark: . or , (0,0005;1,234). "
    "\\[default: , for ;- or tab-separated numbers written so, else .]", panel=LOG_PANEL)]
Warmup = Annotated[Optional[str], typer.Option(
    "--warmup", help="Seconds excluded from the metrics, or auto.")]

# ----------------------------------------------------------------------------- every command's
JsonFlag = Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout.")]
Quiet = Annotated[bool, typer.Option(
    "--quiet", "-q", help="No progress or summary on stderr (warnings and errors still show).")]
ConfigFile = Annotated[Optional[str], typer.Option(
    "--config", "-c", help="TOML file overriding configs/default.toml.")]
ModelArgument = Annotated[str, typer.Argument(metavar="MODEL", help="Model file (JSON).")]
ModelOption = Annotated[str, typer.Option("--model", "-m", help="Identified model file (JSON).")]

# ----------------------------------------------------------------------------- the controller
NoAdapt = Annotated[bool, typer.Option(
    "--no-adapt", help="Freeze every estimate at the identified model (static-compensator "
    "baseline).")]
GainFlags = Annotated[Optional[list[str]], option(
    "--gain", metavar="NAME=VALUE", panel="Controller gains",
    help="Override one \\[controller] gain, e.g. --gain alpha_per_s=120 (repeatable).")]

# ----------------------------------------------------------------------------- the plant
PlantOption = plant_option("the -m model")
Bandwidth = Annotated[Optional[float], option(
    "--bandwidth-per-s", panel=PLANT_PANEL, help="lambda* of the plant, 1/s (for a model file "
    "without a dynamics block, or over the one it has).")]
NoiseRms = Annotated[Optional[float], option(
    "--noise-rms", panel=PLANT_PANEL, help="The plant's sensor noise, output units rms. "
    "\\[default: the model's fit]")]
CurrentLimits = Annotated[Optional[str], option(
    "--current-limits", metavar="LO,HI", panel=PLANT_PANEL, help="The plant's (and "
    "controller's) input limits. \\[default: the model's identified input range]")]

# ----------------------------------------------------------------------------- a family's
#: a temperature family's temperature, for predict, compensate and dynamics
FamilyTemperature = Annotated[Optional[float], option(
    "--temperature", metavar="DEG_C", panel=TEMPERATURE_PANEL,
    help="The temperature of every sample in °C, for a temperature-family model.")]
FamilyTemperatureColumn = Annotated[Optional[str], option(
    "--temperature-column", metavar="COLUMN", panel=TEMPERATURE_PANEL,
    help="The input file's temperature column (°C): name or 0-based index, for a "
    "temperature-family model.")]


# ----------------------------------------------------------------------------- option groups
def identify_flags(
    config: ConfigFile = None,
    play_order: Annotated[Optional[int], option(
        "--play-order", help="N, plays besides the identity play.", panel=MODEL_PANEL)] = None,
    deadzone_order: Annotated[Optional[int], option(
        "--deadzone-order", help="L, dead zones on each side.", panel=MODEL_PANEL)] = None,
    play_thresholds: Annotated[Optional[str], option(
        "--play-thresholds", help="r0,r1,... in input units (r0 = 0).", panel=MODEL_PANEL)] = None,
    deadzone_thresholds: Annotated[Optional[str], option(
        "--deadzone-thresholds", help="Breakpoints d' of the static characteristic in output "
        "units relative to the offset, ascending, 2L+1 values with 0 in the middle.",
        panel=MODEL_PANEL)] = None,
    input_offset: Annotated[Optional[str], option(
        "--input-offset", help="i0 in input units, or auto (centre of the input range).",
        panel=MODEL_PANEL)] = None,
    warmup: Annotated[Optional[str], typer.Option(
        "--warmup", help="Seconds excluded from fit and metrics, or auto (until every play has "
        "forgotten its initial state).")] = None,
    no_refine: Annotated[bool, typer.Option(
        "--no-refine", help="Keep the QP solution; skip the output-error refinement.")] = False,
    thresholds: Annotated[Optional[ThresholdChoice], option(
        "--thresholds", help="Place the thresholds uniformly (docs/design.md §4), from the "
        "log's quantiles, or optimize them with the weights. \\[default: uniform]",
        panel=MODEL_PANEL)] = None,
    loss: Annotated[Optional[LossChoice], option(
        "--loss", help="Loss of the output-error refinement; huber resists sensor glitches. "
        "\\[default: l2]", panel=MODEL_PANEL)] = None,
    seed: Annotated[Optional[int], option(
        "--seed", min=0, help="Seed of the refinement's extra starts and of the threshold "
        "search. \\[default: 0]", panel=MODEL_PANEL)] = None,
    qp_modeler: Annotated[Optional[QpModeler], option(
        "--qp-modeler", help="Pose the QP for Clarabel directly, or through cvxpy (the readable "
        "statement of the problem; imports cvxpy). \\[default: clarabel]",
        panel=MODEL_PANEL)] = None,
    bandwidth_per_s: Annotated[Optional[str], option(
        "--bandwidth-per-s", metavar="LAMBDA|auto|none", help="lambda* of a first-order lag "
        "between the model and the measured displacement (a sensor or actuator lag, 1/s): the "
        "model is fitted to the quasi-static characteristic and predicts through the lag, "
        "which goes into the model file's dynamics block; auto: searched by the output "
        "error. \\[default: none]", panel=MODEL_PANEL)] = None,
    orders: Annotated[Optional[str], option(
        "--orders", help="auto: choose N and L by the validation error (\\[orders] bounds of "
        "the configuration); without --validate or --split, validates on the last 30 %.",
        panel=MODEL_PANEL)] = None,
    max_play_order: Annotated[Optional[int], option(
        "--max-play-order", help="Largest N that --orders auto tries. \\[default: 12]",
        panel=MODEL_PANEL)] = None,
    max_deadzone_order: Annotated[Optional[int], option(
        "--max-deadzone-order", help="Largest L that --orders auto tries. \\[default: 6]",
        panel=MODEL_PANEL)] = None,
    validate: Annotated[Optional[list[str]], option(
        "--validate", metavar="LOG2", help="Evaluate the model on another log (repeat for "
        "several: each is listed, and --orders auto scores on all of them; same columns "
        "and units; metrics after its warm-up).", panel=VALIDATION_PANEL)] = None,
    split: Annotated[Optional[float], option(
        "--split", metavar="FRACTION", help="Fit on the first FRACTION of the log, validate on "
        "the rest (the play state carried across the cut).", panel=VALIDATION_PANEL)] = None,
    input_column: InputColumn = None,
    output_column: OutputColumn = None,
    time_column: TimeColumn = None,
    rate: Rate = None,
    nan: NanPolicy = None,
    resample: Resample = None,
    input_unit: InputUnit = None,
    output_unit: OutputUnit = None,
    decimal: DecimalMark = None,
) -> None:
    """identify's options, shared with batch identify (a group: never called)."""


def executor_flags(
    executor: Annotated[ExecutorChoice, option(
        "--executor", help="local: a process pool on this machine; dask: the workers of a "
        "running dask.distributed scheduler.", panel=EXECUTOR_PANEL)] = ExecutorChoice.local,
    scheduler: Annotated[Optional[str], option(
        "--scheduler", metavar="tcp://HOST:PORT", help="The Dask scheduler (with --executor "
        "dask).", panel=EXECUTOR_PANEL)] = None,
    jobs: Annotated[Optional[int], option(
        "--jobs", help="Local worker processes (1: in this process). \\[default: the core "
        "count; for tune, \\[tune] jobs]", panel=EXECUTOR_PANEL)] = None,
) -> None:
    """Where a command's independent tasks run (a group: never called)."""


def takes_flags_of(group):
    """Give a command the parameters of ``group`` (an option group) as keyword parameters, in
    place of its ``**group_options``; the command takes their values with :func:`flags_of`."""
    def decorate(command):
        own = [parameter for parameter in inspect.signature(command, eval_str=True)
               .parameters.values() if parameter.kind is not inspect.Parameter.VAR_KEYWORD]
        declared = [parameter.replace(kind=inspect.Parameter.KEYWORD_ONLY) for parameter in
                    inspect.signature(group, eval_str=True).parameters.values()]
        command.__signature__ = inspect.Signature(own + declared)
        return command
    return decorate


def flags_of(values: dict, *groups) -> list:
    """The values of each group's options, one namespace per group, taken out of ``values``
    (a command's ``**group_options``); a value that no group declares is an error."""
    taken = [SimpleNamespace(**{name: values.pop(name)
                                for name in inspect.signature(group).parameters})
             for group in groups]
    if values:
        raise TypeError(f"no option group declares {', '.join(sorted(values))}")
    return taken
