"""What every command prints, and how it ends: the result on stdout, warnings, notes and the
summary on stderr, JSON, and errors as one line and an exit code.

Results (JSON, CSV, model files with ``-o -``) go to stdout; progress, summaries and warnings go
to stderr. Library errors become one line ``Error: ...`` and an exit code (1 data or runtime
error, 2 usage error, 3 solver failure); where an error names a setting that would fix it (a
remedy) and the command has the option, the option's hint is appended. A ``UsageError`` is
typer's usage error, naming the option of its setting.
"""

# no ``from __future__ import annotations`` in the CLI's modules (see option_declarations.py)
import functools
import inspect
import json
import sys
from typing import Callable, Optional

import typer

from msmatool.errors import MsmaError, UsageError

#: the exit status of a process that SIGPIPE stops (128 + 13), a shell's for `cmd | head`
BROKEN_PIPE_STATUS = 141
#: characters written to stdout at a time (a Linux pipe's default capacity, 64 KiB)
PIPE_PIECE = 1 << 16

# ----------------------------------------------------------------------------- errors
#: the hint each remedy gets, and the parameter a command needs to offer it
REMEDY_HINTS = {
    "nan_policy": ("nan", " (use --nan drop or --nan interpolate to accept it)"),
    "resample": ("resample", "; use --resample to interpolate onto a uniform grid"),
    "time_source": ("rate", "; name one with --time-column or give the sampling rate with "
                    "--rate HZ"),
    "plant_bandwidth": ("bandwidth_per_s", ": give --bandwidth-per-s, or add it with msmatool "
                        "dynamics STEP_LOG -m MODEL -o MODEL"),
    "plant_noise": ("noise_rms", ": give --noise-rms"),
    "plant_limits": ("current_limits", ": give --current-limits LO,HI"),
    "run_size": ("record_every", ": record fewer steps (--record-every N) or shorten the run "
                 "(--duration)"),
    "temperature": ("temperature_column", ": give --temperature-column NAME or --temperature T"),
}
#: settings whose option is not "--" + the setting's name with dashes
SETTING_FLAGS = {
    "warmup_s": "--warmup", "refine": "--no-refine", "threshold_method": "--thresholds",
    "dt_s": "--dt", "duration_s": "--duration", "play": "--max-play-order",
    "deadzone": "--max-deadzone-order", "input_limits": "--current-limits",
    "offsets": "--offset", "log_weighting": "--weight", "adapt": "--no-adapt",
}


def flag_of(setting: Optional[str], parameters=()) -> Optional[str]:
    """The option of ``setting`` in a command with these parameters (a controller gain's is
    ``--gain``, but ``dt_s``'s is ``--dt`` where the command has one)."""
    from msmatool.control.controller import ControllerGains

    if setting in ControllerGains.__dataclass_fields__ and (setting != "dt_s"
                                                            or "dt" not in parameters):
        return "--gain"
    return setting and SETTING_FLAGS.get(setting, "--" + setting.replace("_", "-"))


def handle_errors(command):
    """Library errors → 'Error: ...' (plus the hint this command can offer) and the exit code;
    a UsageError → typer's usage error naming the option."""
    def parameters() -> set:  # read when an error needs them, not on every start
        return set(inspect.signature(command).parameters)

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except UsageError as exc:
            raise typer.BadParameter(str(exc), param_hint=flag_of(exc.setting, parameters())) \
                from None
        except MsmaError as exc:
            needed, hint = REMEDY_HINTS.get(exc.remedy, (None, ""))
            typer.echo(f"Error: {exc}{hint if needed in parameters() else ''}", err=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            typer.echo("Interrupted.", err=True)
            raise typer.Exit(130) from None
        except ZeroDivisionError as exc:
            # not an input beyond double precision (every division by a value that can be
            # zero is checked, or gives NaN in the compiled loops): a bug to report
            typer.echo(f"Error: a division by zero ({exc}): a fault of msmatool, not of the "
                       "inputs; please report it with the command that raised it", err=True)
            raise typer.Exit(1) from None
        except (OverflowError, FloatingPointError, MemoryError) as exc:
            # the last line of defence: values beyond what double precision (or this
            # machine's memory) can hold, which no earlier check caught
            what = "memory" if isinstance(exc, MemoryError) else "double precision"
            typer.echo(f"Error: the inputs hold values beyond {what} ({type(exc).__name__}: "
                       f"{exc}); check their ranges and units", err=True)
            raise typer.Exit(1) from None

    return wrapper


# ----------------------------------------------------------------------------- stdout
def emit(text):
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
            for start in range(0, len(chunk), PIPE_PIECE):
                sys.stdout.write(chunk[start:start + PIPE_PIECE])
                sys.stdout.flush()
        sys.stdout.flush()
    except BrokenPipeError:
        # the reader stopped reading (`| head`): end as a filter that SIGPIPE stops does, with
        # its exit status (128 + 13) and without a word
        sys.stdout = open(os.devnull, "w")
        raise typer.Exit(BROKEN_PIPE_STATUS) from None
    except (OSError, ValueError) as exc:
        sys.stdout = open(os.devnull, "w")  # nothing more to flush at exit
        raise DataError(f"cannot write to stdout ({getattr(exc, 'strerror', None) or exc})") \
            from None


def json_text(document) -> str:
    """Strict JSON (no NaN or Infinity, which other tools cannot parse), one document a line."""
    from msmatool.errors import DataError

    try:
        return json.dumps(document, indent=2, allow_nan=False) + "\n"
    except ValueError:
        raise DataError("a result is not finite (NaN or infinite): the inputs hold values "
                        "beyond double precision once squared; check their ranges") from None


def path_to_write(output_file: Optional[str]) -> Optional[str]:
    """The ``-o`` path a workflow writes (None for none or stdout, which the CLI writes)."""
    return None if output_file in (None, "-") else output_file


def one_stdout_writer(as_json: bool, output_file: Optional[str]) -> None:
    """Refuse ``--json`` with ``-o -``: both would write to stdout."""
    if as_json and output_file == "-":
        raise typer.BadParameter("--json and -o - would both write to stdout", param_hint="--json")


# ----------------------------------------------------------------------------- stderr
def say(text: str, quiet: bool) -> None:
    """A line on stderr, unless ``--quiet``."""
    if not quiet:
        typer.echo(text, err=True)


def warn(messages) -> None:
    """Warnings go to stderr even with --quiet, which silences progress and summaries only:
    a warning is about the result."""
    for message in messages:
        typer.echo(f"Warning: {message}", err=True)


def note(messages, quiet: bool) -> None:
    for message in messages:
        say(f"Note: {message}", quiet)


# ----------------------------------------------------------------------------- the tail
def print_outcome(outcome, quiet: bool, *, as_json: bool = False,
                  output_file: Optional[str] = None,
                  stdout_text: Optional[Callable[[], str]] = None,
                  not_saved: Optional[str] = None, warnings=(), notes=(), first=()) -> None:
    """What a command prints of its outcome, in this order: the lines ``first``, the
    ``notes``, the ``warnings``, the result on stdout with ``-o -`` (``stdout_text()``), the
    outcome's summary, ``not_saved`` without ``-o``, and the outcome as JSON with ``--json``.
    """
    for line in first:
        say(line, quiet)
    note(notes, quiet)
    warn(warnings)
    if output_file == "-":
        emit(stdout_text())
    say(outcome.summary(), quiet)
    if output_file is None and not_saved is not None:
        say(not_saved, quiet)
    if as_json:
        emit(json_text(outcome.to_dict()))
