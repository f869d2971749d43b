"""The command line's shared options: their declarations, the choice enums and the option groups.

Declarations only: what a flag is called, its help and its help panel. What its value becomes
is :mod:`msmatool.cli.option_values`'s; an option that one command alone has is declared in that
command's signature. An option group (:func:`identify_flags`, :func:`log_flags`,
:func:`executor_flags`) is a function that is never called: its parameters declare options
that several commands share.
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

LOG_PANEL = "The log: columns, units, cleaning"
MODEL_PANEL = "Model structure"
VALIDATION_PANEL = "Validation"
PLANT_PANEL = "Plant (the actuator simulated)"
EXECUTOR_PANEL = "Where the work runs"
OPEN_LOOP_PANEL = "Open loop (--open-loop: a lab log from the plant)"
LOGS_PANEL = "Several logs"
FAMILY_PANEL = "Temperature family"
TEMPERATURE_PANEL = "Temperature (a temperature-family model)"
#: the options' old names: they still work, and the help screens no longer show them
OLD_SPELLINGS = ("--input", "--time", "--output-file", "--output-dir", "--out", "--column")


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


def output_option(help_text: str, alias: str = "--output-file", metavar: str = "FILE"):
    """``-o/--output``, what a command writes (its old name ``alias`` still works), with the
    command's own help."""
    return typer.Option("--output", "-o", alias, metavar=metavar, help=help_text)


def plant_option(default: str):
    """``--plant``, its default as a command words it."""
    return Annotated[Optional[str], option(
        "--plant", metavar="PLANT", panel=PLANT_PANEL, help="synthetic (the demo's MSMA-like "
        f"actuator) or a model file: its MPIM, lambda*, noise and input range. \\[default: "
        f"{default}]")]


# ----------------------------------------------------------------------------- a log's reading
InputColumn = Annotated[Optional[str], option(
    "--input-column", "--input", metavar="COLUMN", panel=LOG_PANEL,
    help="The input (current): name or 0-based index. \\[default: current]")]
OutputColumn = Annotated[Optional[str], option(
    "--output-column", metavar="COLUMN", panel=LOG_PANEL,
    help="The output (displacement). \\[default: displacement]")]
TimeColumn = Annotated[Optional[str], option(
    "--time-column", "--time", metavar="COLUMN", panel=LOG_PANEL,
    help="The time. \\[default: time]")]
Rate = Annotated[Optional[float], option(
    "--rate", metavar="HZ", panel=LOG_PANEL, help="Sampling rate, for a log without time.")]
NanPolicy = Annotated[Optional[NanChoice], option(
    "--nan", metavar="POLICY", panel=LOG_PANEL,
    help="NaN cells: error, drop or interpolate. \\[default: error]")]
Resample = Annotated[Optional[bool], option(
    "--resample/--no-resample", panel=LOG_PANEL,
    help="Interpolate uneven sampling onto a uniform grid.")]
InputUnit = Annotated[Optional[str], option(
    "--input-unit", metavar="UNIT", panel=LOG_PANEL,
    help="Where the header has none. \\[default: A]")]
OutputUnit = Annotated[Optional[str], option(
    "--output-unit", metavar="UNIT", panel=LOG_PANEL,
    help="Where the header has none. \\[default: um]")]
TimeUnit = Annotated[Optional[str], option(
    "--time-unit", metavar="UNIT", panel=LOG_PANEL,
    help="Where the header has none. \\[default: s]")]
DecimalMark = Annotated[Optional[str], option(
    "--decimal", metavar="MARK", help="A text log's decimal mark: . or , (0,0005;1,234). "
    "\\[default: , for ;- or tab-separated numbers written so, else .]", panel=LOG_PANEL)]
Warmup = Annotated[Optional[str], typer.Option(
    "--warmup", metavar="S|auto", help="Seconds excluded from the metrics, or auto.")]

# ----------------------------------------------------------------------------- every command's
JsonFlag = Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout.")]
Quiet = Annotated[bool, typer.Option(
    "--quiet", "-q", help="No progress or summary on stderr (warnings and errors still show).")]
ConfigFile = Annotated[Optional[str], typer.Option(
    "--config", "-c", metavar="FILE", help="A TOML file of settings, over the defaults.")]
ModelArgument = Annotated[str, typer.Argument(metavar="MODEL", help="Model file (JSON).")]
LogArgument = Annotated[str, typer.Argument(metavar="LOG", help="Lab log or - for stdin.")]
ModelOption = Annotated[str, typer.Option("--model", "-m", metavar="MODEL",
                                          help="Identified model file (JSON).")]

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
    "--bandwidth-per-s", metavar="LAMBDA", panel=PLANT_PANEL, help="lambda* of the plant, 1/s "
    "(for a model file without a dynamics block, or over the one it has).")]
NoiseRms = Annotated[Optional[float], option(
    "--noise-rms", metavar="RMS", panel=PLANT_PANEL, help="The plant's sensor noise, output "
    "units rms. \\[default: the model's fit]")]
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
        "--play-order", metavar="N", help="Plays besides the identity play.",
        panel=MODEL_PANEL)] = None,
    deadzone_order: Annotated[Optional[int], option(
        "--deadzone-order", metavar="L", help="Dead zones on each side.",
        panel=MODEL_PANEL)] = None,
    play_thresholds: Annotated[Optional[str], option(
        "--play-thresholds", metavar="R0,R1,...", help="In input units (r0 = 0).",
        panel=MODEL_PANEL)] = None,
    deadzone_thresholds: Annotated[Optional[str], option(
        "--deadzone-thresholds", metavar="D,...", help="2L+1 breakpoints, output units from "
        "the offset, ascending, 0 in the middle.", panel=MODEL_PANEL)] = None,
    input_offset: Annotated[Optional[str], option(
        "--input-offset", metavar="I0|auto", help="In input units; auto: the range's centre.",
        panel=MODEL_PANEL)] = None,
    warmup: Annotated[Optional[str], typer.Option(
        "--warmup", metavar="S|auto", help="Seconds left out of fit and metrics; auto: until "
        "every play forgot its start.")] = None,
    no_refine: Annotated[bool, typer.Option(
        "--no-refine", help="Keep the QP solution (no output-error refinement).")] = False,
    thresholds: Annotated[Optional[ThresholdChoice], option(
        "--thresholds", metavar="HOW", help="uniform (design §4), quantile (of the log) or "
        "optimize (with the weights). \\[default: uniform]", panel=MODEL_PANEL)] = None,
    loss: Annotated[Optional[LossChoice], option(
        "--loss", metavar="LOSS", help="The refinement's: l2 or huber (resists glitches). "
        "\\[default: l2]", panel=MODEL_PANEL)] = None,
    seed: Annotated[Optional[int], option(
        "--seed", metavar="SEED", min=0, help="Of the extra starts and the threshold search. "
        "\\[default: 0]", panel=MODEL_PANEL)] = None,
    qp_modeler: Annotated[Optional[QpModeler], option(
        "--qp-modeler", metavar="HOW", help="clarabel (direct) or cvxpy (the readable "
        "statement). \\[default: clarabel]", panel=MODEL_PANEL)] = None,
    bandwidth_per_s: Annotated[Optional[str], option(
        "--bandwidth-per-s", metavar="LAMBDA|auto", help="A first-order lag (1/s) before the "
        "measurement: the model fits through it, and the model file keeps it; auto: searched. "
        "\\[default: none]", panel=MODEL_PANEL)] = None,
    orders: Annotated[Optional[str], option(
        "--orders", metavar="auto", help="Choose N and L by the validation error (without "
        "--validate or --split: on the last 30 %).", panel=MODEL_PANEL)] = None,
    max_play_order: Annotated[Optional[int], option(
        "--max-play-order", metavar="N", help="Largest N auto tries. \\[default: 12]",
        panel=MODEL_PANEL)] = None,
    max_deadzone_order: Annotated[Optional[int], option(
        "--max-deadzone-order", metavar="L", help="Largest L auto tries. \\[default: 6]",
        panel=MODEL_PANEL)] = None,
    validate: Annotated[Optional[list[str]], option(
        "--validate", metavar="LOG2", help="Evaluate on another log, read as LOG is "
        "(repeatable; --orders auto scores on all).", panel=VALIDATION_PANEL)] = None,
    split: Annotated[Optional[float], option(
        "--split", metavar="FRACTION", help="Fit on the first FRACTION, validate on the rest.",
        panel=VALIDATION_PANEL)] = None,
) -> None:
    """identify's options, shared with batch identify (a group: never called)."""


def log_flags(
    input_column: InputColumn = None,
    output_column: OutputColumn = None,
    time_column: TimeColumn = None,
    rate: Rate = None,
    nan: NanPolicy = None,
    resample: Resample = None,
    input_unit: InputUnit = None,
    output_unit: OutputUnit = None,
    time_unit: TimeUnit = None,
    decimal: DecimalMark = None,
) -> None:
    """How a log is read, the same options on every command that reads one (a group: never
    called; a command refuses those that mean nothing to it, see
    :func:`~msmatool.cli.option_values.refuse_flags`)."""


def executor_flags(
    executor: Annotated[ExecutorChoice, option(
        "--executor", metavar="WHERE", help="local (processes here) or dask (a running "
        "scheduler's workers).", panel=EXECUTOR_PANEL)] = ExecutorChoice.local,
    scheduler: Annotated[Optional[str], option(
        "--scheduler", metavar="tcp://HOST:PORT", help="The Dask scheduler.",
        panel=EXECUTOR_PANEL)] = None,
    jobs: Annotated[Optional[int], option(
        "--jobs", metavar="N", help="Local processes (1: this one). \\[default: the cores; "
        "tune: \\[tune] jobs]", panel=EXECUTOR_PANEL)] = None,
) -> None:
    """Where a command's independent tasks run (a group: never called)."""


def takes_flags_of(group, hidden=(), **redeclared):
    """Give a command the parameters of ``group`` (an option group) as keyword parameters, in
    place of its ``**group_options``; the command takes their values with :func:`flags_of`.
    ``redeclared`` (a parameter's name -> its annotation) declares one of them anew for this
    command (its own alias or help); the options named in ``hidden`` are left out of its help
    (still parsed, so that the command can refuse them in words of its own)."""
    for name in hidden:
        redeclared[name] = _hidden(inspect.signature(group, eval_str=True).parameters[name])

    def decorate(command):
        own = [parameter for parameter in inspect.signature(command, eval_str=True)
               .parameters.values() if parameter.kind is not inspect.Parameter.VAR_KEYWORD]
        declared = [parameter.replace(kind=inspect.Parameter.KEYWORD_ONLY,
                                      annotation=redeclared.pop(parameter.name,
                                                                parameter.annotation))
                    for parameter in inspect.signature(group, eval_str=True).parameters.values()]
        if redeclared:
            raise TypeError(f"{group.__name__} declares no {', '.join(sorted(redeclared))}")
        command.__signature__ = inspect.Signature(own + declared)
        return command
    return decorate


def _hidden(parameter):
    """The annotation of ``parameter`` with its option left out of the help screens."""
    import copy

    declared = copy.copy(parameter.annotation.__metadata__[0])
    declared.hidden = True
    return Annotated[parameter.annotation.__origin__, declared]


def flags_of(values: dict, *groups) -> list:
    """The values of each group's options, one namespace per group, taken out of ``values``
    (a command's ``**group_options``); a value that no group declares is an error."""
    taken = [SimpleNamespace(**{name: values.pop(name)
                                for name in inspect.signature(group).parameters})
             for group in groups]
    if values:
        raise TypeError(f"no option group declares {', '.join(sorted(values))}")
    return taken
