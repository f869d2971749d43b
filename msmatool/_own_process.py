"""Whether this process is msmatool's own command line, not a program that imports msmatool,
and the one way the command line changes how a module imports.

The console script (:func:`msmatool.cli.run`) sets :data:`console` before a command runs. The
command line may then make choices for the whole process that a library must not make for a
program that imports it: typer's help module imported with stand-ins for two rich modules it
never draws with (``_lean_help.py``), numba's array math and cffi typing imported without what
they probe for and no kernel uses, cached kernels loaded without numba's compiler set-up
(``hysteresis/_jit.py``). The first two go through :func:`while_first_importing`.
"""

from __future__ import annotations

import sys
from typing import Callable

#: True in the console script's process (and the local pool's workers forked from it)
console = False


class _EntriesWhileExecuting:  # a loader (importlib.abc costs 7 ms to import)
    def __init__(self, loader, entries: Callable[[], dict]):
        self._loader, self._entries = loader, entries

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        added = self._entries()
        sys.modules.update(added)
        try:
            self._loader.exec_module(module)
        finally:
            for name, entry in added.items():
                if sys.modules.get(name, module) is entry:  # not replaced by a real import
                    del sys.modules[name]

    def __getattr__(self, name: str):  # get_source etc. for tracebacks: the real loader's
        return getattr(self._loader, name)


class _FirstImportFinder:  # a meta path finder
    """Finds one module as the import system would, once, and wraps its loader."""

    def __init__(self, module_name: str, entries: Callable[[], dict]):
        self.module_name, self._entries = module_name, entries

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self.module_name:
            return None
        sys.meta_path.remove(self)  # only the first import; find the real spec without us
        from importlib.util import find_spec

        spec = find_spec(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _EntriesWhileExecuting(spec.loader, self._entries)
        return spec


def while_first_importing(module_name: str, entries: Callable[[], dict]) -> None:
    """Have the first import of ``module_name`` in this process run with ``entries()`` added
    to ``sys.modules`` (a stand-in module, or None: an import of that name raises ImportError),
    each removed as soon as ``module_name`` has executed, unless a real import replaced it.

    ``entries`` is called when the module executes, so it can leave out what is imported by
    then. Nothing happens if the module is imported already or is watched already.
    """
    if module_name in sys.modules or any(
            isinstance(finder, _FirstImportFinder) and finder.module_name == module_name
            for finder in sys.meta_path):
        return
    sys.meta_path.insert(0, _FirstImportFinder(module_name, entries))
