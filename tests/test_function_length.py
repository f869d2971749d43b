"""No function of the package, its benchmarks or its tests is longer than a reader holds in mind.

A function's length is its span from ``def`` to its last line, without its docstring. Where one
must be longer (a compiled kernel whose split costs speed, say), the line directly above its
``def`` or its first decorator is the comment ``# long function: <why>``.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LONGEST_LINES = 100
EXCUSE = "# long function:"


def _docstring_lines(node) -> int:
    first = node.body[0]
    if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
            and isinstance(first.value.value, str)):
        return first.end_lineno - first.lineno + 1
    return 0


def function_lengths(source: str):
    """``(name, first line, length, excused)`` of every function in ``source``."""
    lines = source.splitlines()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = min([node.lineno] + [decorator.lineno for decorator in node.decorator_list])
            length = node.end_lineno - node.lineno + 1 - _docstring_lines(node)
            excused = first >= 2 and lines[first - 2].strip().startswith(EXCUSE)
            yield node.name, node.lineno, length, excused


def test_the_measure_counts_the_span_without_the_docstring():
    body = "\n".join(f"    x{i} = {i}" for i in range(LONGEST_LINES))
    source = f'def f():\n    """One.\n\n    Two."""\n{body}\n\n{EXCUSE} a kernel\n@jit\ndef g():\n{body}\n'
    assert list(function_lengths(source)) == [("f", 1, LONGEST_LINES + 1, False),
                                              ("g", LONGEST_LINES + 8, LONGEST_LINES + 1, True)]


@pytest.mark.parametrize("folder", ["msmatool", "benchmarks", "tests"])
def test_no_function_is_longer_than_a_hundred_lines_unless_it_says_why(folder):
    too_long = [f"{path.relative_to(ROOT)}:{line} {name} ({length} lines)"
                for path in sorted((ROOT / folder).rglob("*.py"))
                for name, line, length, excused in function_lengths(path.read_text("utf-8"))
                if length > LONGEST_LINES and not excused]
    assert too_long == [], (f"functions over {LONGEST_LINES} lines: split them, or say why on the "
                            f"line above with '{EXCUSE} ...'")
