"""What a fresh process imports: the console script loads cached kernels without numba's
compiler set-up and compiles without numba's optional integrations that no kernel uses
(``hysteresis/_jit.py``), and a program that imports msmatool keeps numba as it is."""

import json
import os
import subprocess
import sys

import pytest

from typer.testing import CliRunner

from msmatool.cli import app
from msmatool.workflows.demo import demo_data_path
from tests.test_batch import model_without_date

LOG = str(demo_data_path("msma_openloop.csv"))


def _run(script: str) -> dict:
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


#: what numba imports to compile, and a process that only loads cached kernels never needs:
#: array-method typing, the random generators, typed containers (and, through the array
#: methods, scipy.linalg; through cffi's typing, cffi's C parser); and PyYAML, for a numba
#: settings file there is not
_COMPILER_SET_UP = ("numba.np.arraymath", "numba.np.random.generator_methods",
                    "numba.typed.typeddict", "scipy.linalg", "pycparser", "yaml")

_CONSOLE_IDENTIFY = (
    "import json, sys\n"
    "sys.argv = ['msmatool', 'identify', {log!r}, '-o', {model!r}, '--quiet']\n"
    "from msmatool.cli import run\n"
    "try:\n"
    "    run()\n"
    "except SystemExit as exit:\n"
    "    assert not exit.code, exit.code\n"
    "imported = {{name: name in sys.modules for name in {modules!r}}}\n"
    # left out only for loading: a kernel compiled now is typed with numba's tables as ever
    "import cffi, numba, numpy as np\n"
    "dot = numba.njit(lambda a, b: np.dot(a, b))\n"
    "a = np.arange(3.0)\n"
    "print(json.dumps({{**imported, 'dot': float(dot(a, a)), 'ffi': bool(cffi.FFI())}}))\n")


def test_the_console_loads_cached_kernels_without_numba_s_compiler_set_up(tmp_path):
    model = tmp_path / "model.json"
    script = _CONSOLE_IDENTIFY.format(log=LOG, model=str(model), modules=_COMPILER_SET_UP)
    _run(script)  # compiles what a fresh checkout has not cached yet
    seen = _run(script)
    assert seen == {**dict.fromkeys(_COMPILER_SET_UP, False), "dot": 5.0, "ffi": True}
    # the same model file as this process's (numba as it is), to the last digit
    in_library = tmp_path / "in_library.json"
    result = CliRunner().invoke(app, ["identify", LOG, "-o", str(in_library), "--quiet"])
    assert result.exit_code == 0, result.stderr
    console, library = (model_without_date(path) for path in (model, in_library))
    assert console == library


def test_the_console_s_numba_reads_a_numba_settings_file_where_there_is_one(tmp_path):
    pytest.importorskip("yaml")  # numba reads such a file only with PyYAML installed
    script = ("import json, sys\n"
              "from msmatool import _own_process\n"
              "_own_process.console = True\n"
              "from msmatool.hysteresis import _jit\n"
              "import numba\n"
              "print(json.dumps({'boundscheck': numba.config.BOUNDSCHECK, "
              "'yaml': 'yaml' in sys.modules}))\n")

    def console(folder):
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                              cwd=folder, env={**os.environ, "PYTHONPATH": os.pathsep.join(
                                  sys.path)})
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.splitlines()[-1])

    assert console(tmp_path)["yaml"] is False
    (tmp_path / ".numba_config.yaml").write_text("boundscheck: 1\n")
    assert console(tmp_path) == {"boundscheck": 1, "yaml": True}


def test_the_console_simulates_as_the_library_does(tmp_path):
    # the controller's and plant's kernels, loaded without the compiler's set-up
    model, runs = tmp_path / "model.json", {}
    assert CliRunner().invoke(app, ["identify", LOG, "-o", str(model), "-q"]).exit_code == 0
    for where in ("console", "library"):
        runs[where] = tmp_path / f"{where}.csv"
        arguments = ["simulate", "-m", str(model), "--bandwidth-per-s", "250", "--duration", "2",
                     "-o", str(runs[where]),
                     "-q"]
        if where == "console":
            done = subprocess.run([sys.executable, "-m", "msmatool", *arguments],
                                  capture_output=True, text=True)
            assert done.returncode == 0, done.stderr
        else:
            result = CliRunner().invoke(app, arguments)
            assert result.exit_code == 0, result.stderr
    assert runs["console"].read_text() == runs["library"].read_text()


_NEW_KERNELS = """
import numpy as np
from msmatool.hysteresis._jit import kernel


@kernel()
def scaled(values, factor):
    out = np.empty_like(values)
    for k in range(values.size):
        out[k] = factor * values[k]
    return out


@kernel()
def scaled_sum(values):
    return scaled(values, 2.0).sum()
"""

_CONSOLE_KERNEL = (
    "import json, sys\n"
    "from msmatool import _own_process\n"
    "_own_process.console = True\n"
    "import numpy as np\n"
    "import new_kernels\n"
    "total = new_kernels.scaled_sum(np.arange(4.0))\n"
    "hits = sum(new_kernels.scaled_sum.stats.cache_hits.values())\n"
    "imported = {name: name in sys.modules for name in\n"
    "            ('numba.np.arraymath', 'scipy.linalg', 'numba.typed.typeddict')}\n"
    "print(json.dumps({'total': float(total), 'hits': hits, **imported}))\n")


def test_the_console_compiles_a_kernel_on_a_cache_miss_and_loads_it_next(tmp_path):
    (tmp_path / "new_kernels.py").write_text(_NEW_KERNELS)
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
                   "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}

    def console():
        done = subprocess.run([sys.executable, "-c", _CONSOLE_KERNEL], capture_output=True,
                              text=True, env=environment)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.splitlines()[-1])

    # a miss: numba's compiler, with its tables, but without the probe of scipy.linalg
    assert console() == {"total": 12.0, "hits": 0, "numba.np.arraymath": True,
                         "scipy.linalg": False, "numba.typed.typeddict": True}
    # then a hit, loaded without the compiler's tables; the array math that .sum() is
    # numba's own function of (named by the kernel's environment) without scipy.linalg still
    assert console() == {"total": 12.0, "hits": 1, "numba.np.arraymath": True,
                         "scipy.linalg": False, "numba.typed.typeddict": False}


def test_a_program_that_imports_msmatool_keeps_numba_as_it_is():
    seen = _run(
        "import json, numpy as np\n"
        "from msmatool.hysteresis.operators import play_bank\n"
        "play_bank(np.linspace(0, 1, 10), np.array([0.0, 0.1]))\n"
        "from numba.core.typing import cffi_utils\n"
        "from numba.np import arraymath\n"
        "print(json.dumps({'blas': arraymath._HAVE_BLAS, 'cffi': cffi_utils.SUPPORTED}))\n")
    assert seen == {"blas": True, "cffi": True}


#: what numba compiles through BLAS (scipy.linalg) or cffi: none of it may be in a kernel, since
#: the console's numba counts both as absent (a cached kernel is shared by both kinds of
#: process, so a comparison of their results could not see a difference)
_BLAS_OR_CFFI = {"dot", "vdot", "matmul", "inner", "linalg", "convolve", "correlate", "cov",
                 "corrcoef", "ffi", "cffi"}


def test_no_kernel_uses_blas_or_cffi():
    import ast
    from pathlib import Path

    import msmatool

    kernels, found = 0, []
    for path in sorted(Path(msmatool.__file__).parent.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for function in ast.walk(tree):
            if not isinstance(function, ast.FunctionDef) or not any(
                    isinstance(decorator, ast.Call) and getattr(decorator.func, "id", None)
                    == "kernel" for decorator in function.decorator_list):
                continue
            kernels += 1
            for node in ast.walk(function):
                name = (node.attr if isinstance(node, ast.Attribute)
                        else node.id if isinstance(node, ast.Name) else None)
                if name in _BLAS_OR_CFFI or (isinstance(node, ast.BinOp)
                                             and isinstance(node.op, ast.MatMult)):
                    found.append(f"{path.name}:{node.lineno} {function.name}: "
                                 f"{name or 'the @ operator'}")
    assert kernels >= 40, kernels  # every kernel is declared through kernel()
    assert found == []


def test_the_control_commands_start_without_scipy_signal():
    # scipy.signal pulls in scipy.stats: 1.4-1.8 s of a fresh simulate on a slow machine
    seen = _run(
        "import json, sys\n"
        "import msmatool.control.simulation, msmatool.control.plant, msmatool.control.step_response\n"
        "import msmatool.workflows.simulate, msmatool.workflows.replay\n"
        "print(json.dumps({name: name in sys.modules for name in "
        "('scipy.signal', 'scipy.stats')}))\n")
    assert seen == {"scipy.signal": False, "scipy.stats": False}


_HELP_SCRIPT = (
    "import json, sys\n"
    "sys.argv = ['msmatool'] + {args!r}\n"
    "from msmatool.cli import app, run\n"
    "try:\n"
    "    {call}\n"
    "except SystemExit as exit:\n"
    "    code = exit.code\n"
    "seen = {{name: name in sys.modules for name in ('markdown_it', 'pygments')}}\n"
    # the stand-ins are gone: a later import is the real module, which draws Markdown
    "import io, rich.console, rich.markdown, rich.traceback\n"
    "out = io.StringIO()\n"
    "rich.console.Console(file=out, width=40).print(rich.markdown.Markdown('# Title'))\n"
    "sys.stdout.write('\\n' + json.dumps({{**seen, 'code': code, 'drawn': 'Title' in out.getvalue(),"
    " 'traceback': rich.traceback.Traceback.__module__}}) + '\\n')\n")


@pytest.mark.parametrize("args", [["--help"], ["identify", "--help"], ["identify", "--bogus"]],
                         ids=["help", "command-help", "usage-error"])
def test_the_console_draws_help_and_errors_without_markdown_or_pygments(args):
    def console(call):
        done = subprocess.run(
            [sys.executable, "-c", _HELP_SCRIPT.format(args=args, call=call)],
            capture_output=True, text=True, env={**os.environ, "COLUMNS": "100"})
        *screen, seen = done.stdout.split("\n")[:-1]
        return "\n".join(screen), done.stderr, json.loads(seen)

    own = console("run()")
    library = console("app(prog_name='msmatool')")  # no stand-ins: typer as it is
    assert own[2] == {"markdown_it": False, "pygments": False, "code": own[2]["code"],
                      "drawn": True, "traceback": "rich.traceback"}
    assert library[2]["markdown_it"]
    assert own[2]["code"] == library[2]["code"] == (2 if "--bogus" in args else 0)
    assert own[:2] == library[:2]  # the same screen, to the character
    assert "msmatool" in own[0] + own[1]


def test_a_stand_in_class_is_the_real_class_when_used():
    from rich.text import Text

    from msmatool.cli.help_screens import stand_in

    module = stand_in("rich.markdown", "Markdown")
    deferred = module.Markdown
    drawn = deferred("# Title")  # the real class, imported now
    import rich.markdown

    assert type(drawn) is rich.markdown.Markdown
    assert isinstance(drawn, deferred)
    assert not isinstance(Text("x"), deferred)
    assert deferred.elements is rich.markdown.Markdown.elements  # class attributes too
    assert set((deferred | Text).__args__) == {deferred, Text}  # as typer's annotations write
    traceback = stand_in("rich.traceback", "Traceback").Traceback
    assert traceback.from_exception.__func__ is rich.traceback.Traceback.from_exception.__func__


def test_the_cli_s_annotations_are_objects_not_strings():
    import importlib
    import pkgutil

    import msmatool.cli

    modules = [msmatool.cli] + [importlib.import_module(f"msmatool.cli.{info.name}")
                                for info in pkgutil.iter_modules(msmatool.cli.__path__)]
    assert len(modules) > 5
    # see the comment at their imports
    assert [module.__name__ for module in modules if "annotations" in vars(module)] == []


#: what ``msmatool --help`` must not import: each takes tens to hundreds of milliseconds
_HEAVY = ("numpy", "pandas", "numba", "scipy", "matplotlib")


@pytest.mark.parametrize("args", [["--help"], ["identify", "--help"], ["batch", "--help"],
                                  ["--version"]])
def test_help_imports_none_of_the_heavy_libraries(args):
    seen = _run(
        "import json, sys\n"
        f"sys.argv = ['msmatool'] + {args!r}\n"
        "from msmatool.cli import run\n"
        "try:\n"
        "    run()\n"
        "except SystemExit as exit:\n"
        "    assert not exit.code, exit.code\n"
        f"print(json.dumps(sorted(name for name in {_HEAVY!r} if name in sys.modules)))\n")
    assert seen == []


_WATCHED = """
import threading

try:
    import probed_package.probed  # refused here, in this thread, while this module executes
    refused_here = False
except ModuleNotFoundError as exc:
    refused_here, refused_name = True, exc.name
other = {}
# the same import in another thread meanwhile: as usual there
reader = threading.Thread(target=lambda: other.update(
    value=__import__("probed_package.probed", fromlist=["VALUE"]).VALUE))
reader.start()
reader.join()
"""


def test_a_name_refused_while_a_module_imports_is_refused_to_that_thread_only(tmp_path,
                                                                               monkeypatch):
    from msmatool import _own_process

    (tmp_path / "watched_module.py").write_text(_WATCHED)
    (tmp_path / "probed_package").mkdir()
    (tmp_path / "probed_package" / "__init__.py").write_text("")
    (tmp_path / "probed_package" / "probed.py").write_text("VALUE = 42\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    for name in ("watched_module", "probed_package", "probed_package.probed"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    finders = list(sys.meta_path)
    _own_process.while_first_importing("watched_module", refused=lambda: (
        "probed_package.probed",))
    import watched_module

    # the package was refused first (it was not imported yet): nothing of it was imported
    assert (watched_module.refused_here, watched_module.refused_name) == (True,
                                                                          "probed_package")
    assert watched_module.other == {"value": 42}
    assert sys.meta_path == finders  # the watch and its refusals are gone
    # and the module is as a plain import leaves it
    assert type(watched_module.__loader__).__name__ == "SourceFileLoader"
    assert watched_module.__spec__.loader is watched_module.__loader__
    import probed_package.probed  # and afterwards it imports as usual
    assert probed_package.probed.VALUE == 42
    for name in ("watched_module", "probed_package", "probed_package.probed"):
        del sys.modules[name]
