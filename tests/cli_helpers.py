"""Helpers shared by the CLI tests: run a command, and check its exit code and streams."""

import re

from typer.testing import CliRunner

from msmatool.cli import app

runner = CliRunner()


def invoke(*args, input=None):
    return runner.invoke(app, [str(a) for a in args], input=input)


def read_output_csv(source):
    """A CSV msmatool wrote (a path, or its text) as a DataFrame whose columns are named
    without their units (``input [V]`` -> ``input``); the headers themselves are checked in
    tests/test_output_units.py."""
    import io

    import pandas as pd

    from msmatool.formats.logs import split_name_unit

    if isinstance(source, str) and "\n" in source:
        source = io.StringIO(source)
    frame = pd.read_csv(source, comment="#")
    return frame.rename(columns=lambda header: split_name_unit(header)[0])


def flat(text: str) -> str:
    """stderr without rich's box drawing and line wrapping (usage errors are drawn in a panel)."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


def in_panel(fragment: str, text: str) -> bool:
    """Whether ``fragment`` is in stderr ``text`` drawn by rich: compared without any
    whitespace, since rich breaks a token longer than the panel (a long temporary path) at the
    panel's edge, and :func:`flat` then shows the break as a space."""
    return "".join(fragment.split()) in "".join(flat(text).split())


def assert_ok(result):
    assert result.exit_code == 0, (result.exit_code, result.stdout, result.stderr,
                                   repr(result.exception))
    assert "Traceback" not in result.stderr


def assert_data_error(result, expected=None):
    """Exit 1, nothing on stdout, one line 'Error: ...' on stderr, no traceback."""
    assert result.exit_code == 1, (result.exit_code, result.stdout, result.stderr,
                                   repr(result.exception))
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.stderr
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("Error: ")
    if expected is not None:
        assert lines[0] == f"Error: {expected}"
    return lines[0]


def assert_usage_error(result, *fragments):
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.stderr
    assert result.stdout == ""
    text = flat(result.stderr)
    assert "Usage:" in text
    for fragment in fragments:
        assert in_panel(fragment, result.stderr), text
