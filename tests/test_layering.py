"""The package's layout keeps its rules (docs/design.md §8): imports run one way, no circle.

Every module of the package is parsed (not imported), and every import in it counts, at the
top or inside a function: the graph of imports between msmatool's modules has no cycle, and no
import runs against the layering. A name imported from a package that exports it lazily
(:func:`msmatool._exports.lazy_exports`) counts as an import of the module that holds it.
"""

from __future__ import annotations

import ast
import functools
from collections import Counter
from pathlib import Path

import msmatool

PACKAGE = Path(msmatool.__file__).resolve().parent

#: the top-level helpers every layer may use; they import none of the sub-packages
SHARED = frozenset({"msmatool", "msmatool._exports", "msmatool._own_process", "msmatool.errors",
                    "msmatool.warning_texts",
                    "msmatool.progress", "msmatool.units"})


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@functools.lru_cache(maxsize=None)
def _modules() -> dict:
    """module name -> (path, parsed tree) of every module of the package."""
    return {_module_name(path): (path, ast.parse(path.read_text(encoding="utf-8"), str(path)))
            for path in sorted(PACKAGE.rglob("*.py"))}


def _lazy_homes(tree) -> dict:
    """name -> module of a package ``__init__`` that calls ``lazy_exports(__name__, {...})``."""
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "lazy_exports"
                and len(node.args) == 2):
            return {name: module for module, names in ast.literal_eval(node.args[1]).items()
                    for name in names}
    return {}


def _is_cli(module: str) -> bool:
    return module in ("msmatool.cli", "msmatool.__main__") \
        or module.startswith("msmatool.cli.")


def _imports(modules: dict) -> dict:
    """module -> {imported msmatool module or outside top-level package: line}."""
    lazy = {name: _lazy_homes(tree) for name, (path, tree) in modules.items()
            if path.name == "__init__.py"}
    graph = {}
    for name, (path, tree) in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found = {}

        def add(target, line):
            if target.split(".")[0] != "msmatool":
                found.setdefault(target.split(".")[0], line)
                return
            while target not in modules:  # ``import msmatool.x.y`` of a name, not a module
                target = target.rpartition(".")[0]
            if target != name:
                found.setdefault(target, line)

        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    add(alias.name, node.lineno)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module
                for alias in node.names:
                    if f"{source}.{alias.name}" in modules:
                        add(f"{source}.{alias.name}", node.lineno)
                    elif alias.name in lazy.get(source, {}):
                        add(f"{source}.{lazy[source][alias.name]}", node.lineno)
                    else:
                        add(source, node.lineno)
        graph[name] = found
    return graph


def _cycles(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, components = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in graph.get(node, ()):
            if target not in graph:
                continue
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return components


def _layer(module: str) -> str:
    if module in SHARED:
        return "shared"
    if _is_cli(module):
        return "cli"
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else module


def _refusal(importer: str, imported: str):
    """Why ``importer`` may not import ``imported`` (None: it may)."""
    layer = _layer(importer)
    if not imported.startswith("msmatool"):
        if imported == "typer" and layer != "cli":
            return "typer is imported by the command line alone"
        return None
    target = _layer(imported)
    if layer == "shared" and target != "shared":
        return "the shared top-level helpers import no sub-package"
    if layer == "hysteresis" and target not in ("hysteresis", "shared"):
        return "hysteresis/ imports no other sub-package"
    if layer == "control" and target not in ("control", "hysteresis", "shared"):
        return "control/ imports only hysteresis/"
    if layer in ("formats", "report", "codegen") and target in ("workflows", "cli"):
        return f"{layer}/ knows nothing of the workflows or the command line"
    if layer == "workflows" and target == "cli":
        return "the workflows know nothing of the command line"
    return None


def test_no_import_cycle_between_modules():
    cycles = _cycles(_imports(_modules()))
    assert cycles == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_every_import_follows_the_layering():
    modules = _modules()
    wrong = []
    for importer, targets in sorted(_imports(modules).items()):
        for imported, line in sorted(targets.items()):
            reason = _refusal(importer, imported)
            if reason is not None:
                path = modules[importer][0].relative_to(PACKAGE.parent)
                wrong.append(f"{path}:{line} imports {imported}: {reason}")
    assert wrong == [], "\n".join(wrong)


def test_the_graph_sees_imports_inside_functions():
    # run_demo imports the report inside its body
    assert "msmatool.report" in _imports(_modules())["msmatool.workflows.demo"]


def _top_level_names(tree) -> set:
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                names.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
        elif isinstance(node, ast.ImportFrom):
            names.update(alias.asname or alias.name for alias in node.names)
    return names


def test_every_lazily_exported_name_is_in_the_module_its_package_names():
    modules = _modules()
    missing = []
    for package, (path, tree) in modules.items():
        for name, home in (_lazy_homes(tree) if path.name == "__init__.py" else {}).items():
            module = f"{package}.{home}"
            # a sub-package may export the name lazily in its turn: follow it to its module
            while module in modules and modules[module][0].name == "__init__.py" \
                    and name in _lazy_homes(modules[module][1]):
                module = f"{module}.{_lazy_homes(modules[module][1])[name]}"
            if module not in modules or name not in _top_level_names(modules[module][1]):
                missing.append(f"{package}.{name} (said to be in {module})")
    assert missing == []


def test_no_lazily_exported_name_is_also_a_module_of_its_package():
    # ``from msmatool.control import tune`` gave the module control/tune.py, not the function
    # the package exports: ``from package import name`` imports a submodule of that name first
    modules = _modules()
    clashes = sorted(f"{package}.{name}" for package, (path, tree) in modules.items()
                     if path.name == "__init__.py" for name in _lazy_homes(tree)
                     if f"{package}.{name}" in modules)
    assert clashes == [], "lazy names that are also modules: " + ", ".join(clashes)


def test_no_two_modules_share_a_file_name():
    names = Counter(path.name for path in PACKAGE.rglob("*.py") if path.name != "__init__.py")
    shared = sorted(name for name, count in names.items() if count > 1)
    assert shared == [], "file names used twice: " + ", ".join(
        f"{name} ({', '.join(str(p.relative_to(PACKAGE.parent)) for p in PACKAGE.rglob(name))})"
        for name in shared)
