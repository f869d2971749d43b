"""The console's help and error screens without the two parts of rich they never draw.

typer draws ``--help`` and usage errors through ``typer.rich_utils``. That module imports
``rich.markdown`` (markdown-it-py), for the "markdown" markup mode, and ``rich.traceback``
(pygments, through ``rich.syntax``), for pretty exceptions. msmatool uses neither: its markup
mode is "rich" and pretty exceptions are off. Importing both is 60-90 ms of a 0.3 s
``msmatool --help``.

In the console process only (:func:`defer_unused_rich_modules`, called by ``cli.run``), the
first import of ``typer.rich_utils`` runs with two stand-in modules in ``sys.modules``. Their
classes, ``Markdown`` and ``Traceback``, import the real class when they are first called or
asked for an attribute. The stand-ins are removed as soon as ``typer.rich_utils`` has
imported, so any later ``import rich.markdown`` or ``rich.traceback`` is the real module.
"""

from __future__ import annotations

import importlib
import sys

#: the module whose import is watched, and the classes it takes from each deferred module
HELP_MODULE = "typer.rich_utils"
DEFERRED_CLASSES = {"rich.markdown": "Markdown", "rich.traceback": "Traceback"}


class DeferredClass(type):
    """The metaclass of a stand-in: calling the class, reading one of its attributes or an
    ``isinstance`` check imports the real class and uses it."""

    def real(cls) -> type:
        return getattr(importlib.import_module(cls.deferred_module), cls.__name__)

    def __call__(cls, *args, **kwargs):
        return cls.real()(*args, **kwargs)

    def __getattr__(cls, name: str):  # only for names the stand-in itself lacks
        return getattr(cls.real(), name)

    def __instancecheck__(cls, instance) -> bool:
        return isinstance(instance, cls.real())


def stand_in(module_name: str, class_name: str):
    """A module object named ``module_name`` holding a stand-in for its class ``class_name``."""
    module = type(sys)(module_name)
    setattr(module, class_name,
            DeferredClass(class_name, (), {"deferred_module": module_name}))
    return module


class _StandInsWhileImporting:  # a loader (importlib.abc costs 7 ms to import)
    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        stand_ins = {name: stand_in(name, class_name)
                     for name, class_name in DEFERRED_CLASSES.items() if name not in sys.modules}
        sys.modules.update(stand_ins)
        try:
            self._loader.exec_module(module)
        finally:
            for name, stand_in_module in stand_ins.items():
                if sys.modules.get(name) is stand_in_module:
                    del sys.modules[name]


class _HelpModuleFinder:  # a meta path finder
    """Finds ``typer.rich_utils`` as the import system would, once, and wraps its loader."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != HELP_MODULE:
            return None
        sys.meta_path.remove(self)  # only the first import; find the real spec without us
        from importlib.util import find_spec

        spec = find_spec(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _StandInsWhileImporting(spec.loader)
        return spec


def defer_unused_rich_modules() -> None:
    """Have the first import of ``typer.rich_utils`` in this process take stand-ins for
    ``rich.markdown`` and ``rich.traceback`` (see the module's docstring). Nothing happens if
    it is imported already."""
    if HELP_MODULE in sys.modules or any(
            isinstance(finder, _HelpModuleFinder) for finder in sys.meta_path):
        return
    sys.meta_path.insert(0, _HelpModuleFinder())
