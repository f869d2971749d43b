"""Every warning says whether the result can be trusted and what to do (msmatool.warning_texts)."""

import ast
import re
from pathlib import Path

import pytest

import msmatool
from msmatool.warning_texts import ADVICE, warned

PACKAGE = Path(msmatool.__file__).resolve().parent


def _sources():
    return {path: path.read_text(encoding="utf-8") for path in PACKAGE.rglob("*.py")}


def _keys_used() -> set:
    used = set()
    for text in _sources().values():
        used.update(re.findall(r"""\bwarned\(\s*["'](\w+)["']""", text))
    return used


@pytest.mark.parametrize("key", sorted(ADVICE))
def test_every_entry_says_whether_to_trust_the_result_and_what_to_do(key):
    trust, action = ADVICE[key]
    for part in (trust, action):
        assert part and part == part.strip() and "\n" not in part, key
        assert not part.endswith((".", ";", ":")), key  # warned() punctuates
    assert len(warned(key, "x")) < 200, key  # one short line on top of what happened


def test_a_warning_is_what_happened_then_its_advice():
    assert warned("qp_status", "the QP was solved only to status inaccurate") == (
        "the QP was solved only to status inaccurate: the weights may not be the optimum; "
        "check the fit's metrics; try --qp-modeler cvxpy")
    with pytest.raises(KeyError):
        warned("no such key", "x")


def test_every_key_is_used_and_every_use_has_an_entry():
    assert _keys_used() == set(ADVICE)


def _appended_text(node) -> bool:
    """A string literal or f-string (or a tuple or list of them) given as a warning."""
    if isinstance(node, (ast.Tuple, ast.List)):
        return any(_appended_text(element) for element in node.elts)
    return isinstance(node, ast.JoinedStr) or (isinstance(node, ast.Constant)
                                               and isinstance(node.value, str))


def test_no_warning_is_written_without_its_advice():
    """Text appended to a list of warnings (or notes that become warnings), or assigned as a
    warning, goes through warned(): none is written as a bare string."""
    bare = []
    for path, text in _sources().items():
        if path.name == "warning_texts.py":
            continue
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                    and node.func.attr in ("append", "extend") \
                    and isinstance(node.func.value, (ast.Name, ast.Attribute)):
                owner = getattr(node.func.value, "id", None) or node.func.value.attr
                if owner.endswith("warnings") and node.args and _appended_text(node.args[0]):
                    bare.append(f"{path.name}:{node.lineno}")
            if isinstance(node, ast.FunctionDef) and node.name.endswith(("warning",
                                                                          "warnings")):
                bare += [f"{path.name}:{returned.lineno}" for returned in ast.walk(node)
                         if isinstance(returned, ast.Return) and returned.value is not None
                         and _appended_text(returned.value)]
            targets = []
            if isinstance(node, (ast.Assign, ast.AugAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                name = getattr(target, "id", "")
                if name in ("warning", "warnings") and _appended_text(node.value):
                    bare.append(f"{path.name}:{node.lineno}")
    assert bare == []
