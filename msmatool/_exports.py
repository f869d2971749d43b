"""Lazy public names for the sub-packages: ``from msmatool.control import simulate`` works, and
importing a package costs nothing until a name is used (a CLI run pays only for what its
command needs)."""

from __future__ import annotations

import importlib


def lazy_exports(package: str, modules: dict):
    """``(__all__, __getattr__, __dir__)`` for a package whose public names live in modules.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    modules : dict module name -> tuple of public names
    """
    home = {name: module for module, names in modules.items() for name in names}

    def __getattr__(name: str):
        if name not in home:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{home[name]}"), name)

    def __dir__():
        return sorted(home)

    return sorted(home), __getattr__, __dir__
