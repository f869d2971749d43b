"""The help screens: whole words at any width, upper-case metavars in the usage lines, and a
short `identify --help`."""

import re

import pytest
import typer

from msmatool.cli import COMMANDS, app, batch_app
from tests.cli_helpers import runner

#: every command line that has a help screen: the app, the batch group and every command
HELP_COMMANDS = [[], ["batch"]] + [
    (["batch"] if typer_app is batch_app else []) + [name] for typer_app, name, _ in COMMANDS]
BOX = re.compile(r"[│╭╮╰╯─]")


def help_screen(args, width: int) -> str:
    result = runner.invoke(app, [*args, "--help"], env={"COLUMNS": str(width)})
    assert result.exit_code == 0, (result.stdout, result.stderr, result.exception)
    return result.stdout


def words(screen: str) -> set:
    return {word for line in screen.splitlines() for word in BOX.sub(" ", line).split()}


def click_command(args):
    command = typer.main.get_command(app)
    for name in args:
        command = command.commands[name]
    return command


@pytest.mark.parametrize("width", [80, 60])
@pytest.mark.parametrize("args", HELP_COMMANDS, ids=lambda args: " ".join(args) or "msmatool")
def test_no_word_is_broken_across_lines(args, width):
    """Every word of a narrow screen is a word of the same screen drawn wide, where nothing
    wraps: a word cut in two (`opti` / `mize>`) or cut short (`temperatur…`) is not."""
    narrow, wide = help_screen(args, width), help_screen(args, 400)
    assert max(len(line) for line in narrow.splitlines()) <= width
    broken = words(narrow) - words(wide)
    assert not broken, broken
    # and every option's shown name is there whole
    shown = words(narrow)
    for param in click_command(args).params:
        if isinstance(param, typer.core.TyperOption) and not param.hidden:
            assert param.opts[0] in shown or f"--[no-]{param.opts[0][2:]}" in shown, param.opts


def test_a_choice_is_drawn_whole_at_80_columns():
    screen = help_screen(["identify"], 80)
    assert "opti\n" not in screen and "mize" not in screen.replace("optimize", "")
    assert "uniform (design §4), quantile (of" in screen


@pytest.mark.parametrize("args", [args for args in HELP_COMMANDS if len(args) > 1
                                  or args and args[0] != "batch"],
                         ids=lambda args: " ".join(args))
def test_usage_lines_show_upper_case_metavars(args):
    usage = next(line for line in help_screen(args, 200).splitlines() if "Usage:" in line)
    assert "{" not in usage and "}" not in usage
    for piece in usage.split("[OPTIONS]", 1)[1].split():
        assert re.fullmatch(r"\[?[A-Z_]+(\.\.\.)?\]?(\.\.\.)?", piece), usage


def test_the_usage_lines_name_the_arguments():
    def usage(*args):
        return next(line for line in help_screen(args, 200).splitlines()
                    if "Usage:" in line).split()
    assert usage("predict")[-2:] == ["MODEL", "LOG"]
    assert usage("identify")[-1] == "LOG..."
    assert usage("report")[-3:] == ["[MODEL]", "[LOG]", "[RUN]..."]
    assert usage("batch", "identify")[-1] == "[LOG...]"


def test_a_usage_error_shows_the_same_usage_line():
    result = runner.invoke(app, ["predict", "model.json"])
    assert result.exit_code == 2
    assert "Usage: msmatool predict [OPTIONS] MODEL LOG" in result.stderr


def test_identify_help_is_short():
    # 179 lines at 80 columns before issue 28
    assert len(help_screen(["identify"], 80).splitlines()) <= 110


def test_old_spellings_still_work_but_are_not_shown():
    screen = help_screen(["identify"], 200)
    assert "--output-file" not in screen and "--input," not in screen
    assert "--input-column" in screen and "-o" in screen
