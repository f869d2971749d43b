"""The msmatool command line: parse, call a workflow, format. No mathematics, no orchestration.

This module is the app: :data:`COMMANDS` names every command, in the order ``--help`` lists
them, and the module that holds it; :func:`run` is the console script. Beside it:

- ``option_declarations.py``: the options several commands share, the choice enums, the
  option groups;
- ``option_values.py``: what an option's text becomes (its parser), and the typed options
  the workflows take;
- ``command_output.py``: what every command prints and how it ends (stdout, stderr, JSON,
  errors and exit codes), written once;
- ``model_commands.py``, ``control_commands.py``, ``batch_commands.py``,
  ``report_command.py``, ``demo_command.py``: the commands, by family;
- ``help_screens.py``: how the help and error screens are drawn.

Workflows and heavy modules are imported inside the commands so that ``msmatool --help``
stays fast.
"""

# no ``from __future__ import annotations`` in the CLI's modules: typer would compile and
# evaluate every option's string annotation on each start (30 ms of ``msmatool --help`` for
# the whole app)
from typing import Annotated, Optional

import typer
from typer.core import TyperOption

from msmatool import __version__
from msmatool.cli import (
    batch_commands, control_commands, demo_command, model_commands, report_command,
)
from msmatool.cli.help_screens import HelpCommand, HelpDrawing, HelpGroup, flowing
from msmatool.cli.option_declarations import OLD_SPELLINGS

HelpDrawing.old_spellings = OLD_SPELLINGS
app = typer.Typer(
    name="msmatool", cls=HelpGroup,
    help="Identify, invert and control hysteretic smart-material actuators "
    "(modified Prandtl–Ishlinskii model).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
batch_app = typer.Typer(
    help="The same work over many logs: one result file and one summary row per log, on "
    "local processes or a Dask cluster.", no_args_is_help=True, cls=HelpGroup)

# an on/off flag takes no value: show none (typer 0.29 would print "<bool>"; earlier ones show
# none by themselves and have no such method)
_display_type = getattr(TyperOption, "display_type_rich", None)
if _display_type is not None:
    TyperOption.display_type_rich = (
        lambda self, ctx: None if self.is_flag else _display_type(self, ctx))

#: (app, command name, the function) for every command, in the order --help lists them
COMMANDS = (
    (app, "identify", model_commands.identify),
    (app, "predict", model_commands.predict),
    (app, "compensate", model_commands.compensate),
    (app, "simulate", control_commands.simulate),
    (app, "replay", control_commands.replay),
    (app, "dynamics", model_commands.dynamics),
    (app, "tune", control_commands.tune),
    (app, "report", report_command.report),
    (app, "export-c", model_commands.export_c),
    (app, "demo", demo_command.demo),
    (app, "warmup", demo_command.warmup),
    (batch_app, "identify", batch_commands.batch_identify),
    (batch_app, "predict", batch_commands.batch_predict),
    (batch_app, "simulate", batch_commands.batch_simulate),
)
app.add_typer(batch_app, name="batch")
for _typer_app, _name, _command in COMMANDS:
    # a command's help is its docstring, one line a paragraph
    _typer_app.command(_name, help=flowing(_command.__doc__), cls=HelpCommand)(_command)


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


def run() -> None:
    """The console script (``msmatool``): the app, built with only the command the arguments
    name. Typer turns every command's options into click objects on each start (about 50 ms
    for all of them, a few for one); ``msmatool --help``, ``--version`` and an unknown name get
    the whole app, so their help and errors are typer's own."""
    import copy
    import sys

    from typer.main import get_command_name

    from msmatool import _own_process
    from msmatool.cli import help_screens

    _own_process.console = True
    help_screens.defer_unused_rich_modules()

    name = sys.argv[1] if len(sys.argv) > 1 else None
    commands = [info for info in app.registered_commands
                if get_command_name(info.name or info.callback.__name__) == name]
    groups = [info for info in app.registered_groups if info.name == name]
    chosen = app
    if commands or groups:
        chosen = copy.copy(app)  # the module's app keeps every command (tests, the demo)
        chosen.registered_commands, chosen.registered_groups = commands, groups
    chosen(prog_name="msmatool")
