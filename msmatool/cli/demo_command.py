"""The ``demo`` command: the main job end to end on the shipped demo data.

The demo is imported inside the command so that ``msmatool --help`` stays fast.
"""

# no ``from __future__ import annotations`` in the CLI's modules (see option_declarations.py)
from pathlib import Path
from typing import Annotated

from msmatool.cli.command_output import emit, handle_errors, json_text, say, warn
from msmatool.cli.option_declarations import JsonFlag, Quiet, output_option
from msmatool.progress import StderrProgress


@handle_errors
def demo(
    out: Annotated[str, output_option("Folder for the demo's files (created).", "--out",
                                      "DIR")] = "demo-out",
    as_json: JsonFlag = False, quiet: Quiet = False,
):
    """The main job end to end on the shipped demo data: identify, validate, compensate,
    control on the simulated actuator, report."""
    from msmatool.workflows.demo import run_demo

    with StderrProgress("demo", quiet) as progress:
        summary = run_demo(Path(out), progress)
    warn(summary.warnings)
    emit(json_text(summary.to_dict()) if as_json else summary.table() + "\n")


@handle_errors
def warmup(quiet: Quiet = False):
    """Compile every kernel the commands use into numba's cache, once after an install (about
    20 s here), so that no later command waits for the compiler."""
    from msmatool.workflows.warmup import run_warmup

    with StderrProgress("warmup", quiet) as progress:
        outcome = run_warmup(progress)
    say(outcome.summary(), quiet)
