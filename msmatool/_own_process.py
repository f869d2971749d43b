"""Whether this process is msmatool's own command line, not a program that imports msmatool,
and the one way the command line changes how a module imports.

The console script (:func:`msmatool.cli.run`) sets :data:`console` before a command runs. The
command line may then make choices for the whole process that a library must not make for a
program that imports it: typer's help module imported with stand-ins for two rich modules it
never draws with (``cli/help_screens.py``), numba's array math, cffi typing and settings
imported without what they probe for and no kernel uses, cached kernels loaded without numba's
compiler set-up (``hysteresis/_jit.py``). All but the last go through
:func:`while_first_importing`.
"""

from __future__ import annotations

import sys
import threading
from typing import Callable

#: True in the console script's process (and the local pool's workers forked from it)
console = False


class _Refusals:  # a meta path finder, first while a watched module executes
    """Refuses the given module names to one thread: an import of one of them that is not
    imported yet raises ModuleNotFoundError there, and goes on as usual in every other."""

    def __init__(self, names, thread: int):
        self.names, self.thread = frozenset(names), thread

    def find_spec(self, fullname, path=None, target=None):
        if fullname in self.names and threading.get_ident() == self.thread:
            raise ModuleNotFoundError(f"No module named {fullname!r} (left out by msmatool's "
                                      "console while another module imports)", name=fullname)
        return None


class _WhileExecuting:  # a loader (importlib.abc costs 7 ms to import)
    def __init__(self, loader, stand_ins: Callable[[], dict], refused: Callable[[], tuple]):
        self.__dict__.update(_loader=loader, _stand_ins=stand_ins, _refused=refused)

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        added = self._stand_ins()
        names = {parent for name in self._refused()
                 for parent in _with_parents(name) if parent not in sys.modules}
        refusals = _Refusals(names, threading.get_ident())
        sys.modules.update(added)
        sys.meta_path.insert(0, refusals)
        try:
            self._loader.exec_module(module)
        finally:
            sys.meta_path.remove(refusals)
            for name, entry in added.items():
                if sys.modules.get(name) is entry:  # not replaced by a real import
                    del sys.modules[name]
            # from now on the module is as the import system would have left it
            if getattr(module, "__loader__", None) is self:
                module.__loader__ = self._loader
            if getattr(getattr(module, "__spec__", None), "loader", None) is self:
                module.__spec__.loader = self._loader

    def __getattr__(self, name: str):  # get_source etc. for a traceback meanwhile
        if "_loader" not in self.__dict__:
            raise AttributeError(name)
        return getattr(self.__dict__["_loader"], name)


def _with_parents(name: str) -> list:
    """``a.b.c`` -> ``a``, ``a.b``, ``a.b.c``: what ``import a.b.c`` imports first."""
    parts = name.split(".")
    return [".".join(parts[: end]) for end in range(1, len(parts) + 1)]


class _FirstImportFinder:  # a meta path finder
    """Finds one module as the import system would, once, and wraps its loader."""

    def __init__(self, module_name: str, stand_ins, refused):
        self.module_name, self._stand_ins, self._refused = module_name, stand_ins, refused

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self.module_name:
            return None
        sys.meta_path.remove(self)  # only the first import; find the real spec without us
        from importlib.util import find_spec

        spec = find_spec(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _WhileExecuting(spec.loader, self._stand_ins, self._refused)
        return spec


def while_first_importing(module_name: str, *, stand_ins: Callable[[], dict] = dict,
                          refused: Callable[[], tuple] = tuple) -> None:
    """Have the first import of ``module_name`` in this process run with ``stand_ins()``
    (module objects by name) in ``sys.modules`` and the module names ``refused()`` refused.

    The stand-ins are seen by every thread, and each is removed as soon as ``module_name`` has
    executed, unless a real import replaced it. A refused name (and any of its parent packages
    not imported yet) raises ModuleNotFoundError, as an absent module does, only in the
    thread executing ``module_name`` and only meanwhile: an import of it in another thread at
    that moment goes on as usual, and so does any import of it afterwards. Both callables are
    called when the module executes, so they can leave out what is imported by then. Nothing
    happens if the module is imported already or is watched already.
    """
    if module_name in sys.modules or any(
            isinstance(finder, _FirstImportFinder) and finder.module_name == module_name
            for finder in sys.meta_path):
        return
    sys.meta_path.insert(0, _FirstImportFinder(module_name, stand_ins, refused))
