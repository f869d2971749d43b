"""What the command line's option values become: the parsers of their text and the typed options
the workflows take.

A value that cannot be read is a ``UsageError(..., setting=...)``, which the error handler
turns into a usage error naming the option; so is a conflict between options that the parser
cannot see, which is the workflows' to refuse. The workflows are imported inside the
functions, so that ``msmatool --help`` imports none of them.
"""

# no ``from __future__ import annotations`` in the CLI's modules (see option_declarations.py)
from typing import Optional

from msmatool.errors import UsageError


#: the commands other than identify read their logs without the configuration's [log] section
NO_LOG_SECTION = {"nan": "error", "resample": False}


def orders_auto(text: Optional[str]) -> bool:
    """``--orders``: whether the orders are chosen (``auto``, the one value it takes)."""
    if text is not None and text.strip().lower() != "auto":
        raise UsageError(f"must be auto, got {text!r} (give --play-order and "
                         "--deadzone-order for fixed orders)", setting="orders")
    return text is not None


def knot_choice(text: Optional[str]):
    """``--knots``: (None, None), ("auto", K or None) or (tuple of °C, None)."""
    from msmatool.workflows.settings import number_list

    if text is None:
        return None, None
    stripped = text.strip().lower()
    if stripped == "auto" or stripped.startswith("auto:"):
        count = stripped[5:] if stripped.startswith("auto:") else ""
        if count and not (count.isdigit() and int(count) >= 2):
            raise UsageError(f"auto:K needs a whole K >= 2, got {text!r}", setting="knots")
        return "auto", int(count) if count else None
    return number_list(text, "knots"), None


def current_limits(text: Optional[str]) -> Optional[tuple]:
    """``--current-limits LO,HI``: two numbers, or None."""
    from msmatool.workflows.settings import number_list

    limits = number_list(text, "input_limits")
    if limits is not None and len(limits) != 2:
        raise UsageError(f"give two numbers LO,HI, got {len(limits)}", setting="input_limits")
    return limits


def log_options(flags):
    """The LogOptions of a log's flags (the values of
    :func:`~msmatool.cli.option_declarations.log_flags`), refused before any file is read where
    they contradict themselves."""
    from msmatool.workflows.identify import LogOptions

    options = LogOptions(flags.input_column, flags.output_column, flags.time_column, flags.rate,
                         _value(flags.nan), flags.resample, flags.input_unit, flags.output_unit,
                         flags.time_unit, flags.decimal)
    options.check()
    return options


def refuse_flags(flags, refused: dict) -> None:
    """A usage error naming the first option of ``refused`` (its name in ``flags`` -> why it
    means nothing to this command) that was given: refused, not silently ignored."""
    for name, why in refused.items():
        if getattr(flags, name) is not None:
            raise UsageError(why, setting=name)


def identify_options(flags, log) -> tuple:
    """identify's options, shared with batch identify (the values of
    :func:`~msmatool.cli.option_declarations.identify_flags` and of
    :func:`~msmatool.cli.option_declarations.log_flags`): (IdentifyOptions, the -c file)."""
    from msmatool.workflows.identify import IdentifyOptions
    from msmatool.workflows.settings import bandwidth_choice, number_list, number_or_auto

    auto = orders_auto(flags.orders)
    validate = flags.validate
    options = IdentifyOptions(
        play_order=flags.play_order, deadzone_order=flags.deadzone_order,
        play_thresholds=number_list(flags.play_thresholds, "play_thresholds"),
        deadzone_thresholds=number_list(flags.deadzone_thresholds, "deadzone_thresholds"),
        input_offset=number_or_auto(flags.input_offset, "input_offset"),
        warmup_s=number_or_auto(flags.warmup, "warmup_s", minimum=0.0),
        refine=False if flags.no_refine else None,
        threshold_method=_value(flags.thresholds), loss=_value(flags.loss), seed=flags.seed,
        qp_modeler=_value(flags.qp_modeler),
        bandwidth_per_s=bandwidth_choice(flags.bandwidth_per_s, "bandwidth_per_s"),
        orders_auto=auto, max_play_order=flags.max_play_order,
        max_deadzone_order=flags.max_deadzone_order,
        validate=None if not validate else (validate[0] if len(validate) == 1
                                            else tuple(validate)), split=flags.split,
        log=log_options(log))
    return options, flags.config


def executor_spec(flags):
    """Where a command's independent tasks run (the values of
    :func:`~msmatool.cli.option_declarations.executor_flags`): an ExecutorSpec."""
    from msmatool.workflows.executors import ExecutorSpec

    return ExecutorSpec(flags.executor.value, flags.jobs, flags.scheduler)


def control_settings(config, gain=None, plant=None, bandwidth=None, noise=None, limits=None,
                     **given):
    """The ControlSettings of a control command's flags (``given``: ControlOptions' other
    fields, whose constructor refuses any other name)."""
    from msmatool.workflows.control import ControlOptions, PlantSpec
    from msmatool.workflows.control import control_settings as merged
    from msmatool.workflows.settings import gain_overrides

    spec = PlantSpec(plant, bandwidth, noise, current_limits(limits))
    return merged(config, ControlOptions(spec, gains=gain_overrides(gain), **given))


def _value(choice) -> Optional[str]:
    return choice.value if choice is not None else None
