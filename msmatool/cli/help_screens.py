"""How the help and error screens are drawn: docstrings as paragraphs, and without the two
parts of rich they never draw.

Typer's rich help keeps a docstring's line breaks: :func:`flowing` makes each paragraph one
line, which rich then wraps to the terminal's width.

typer draws ``--help`` and usage errors through ``typer.rich_utils``. That module imports
``rich.markdown`` (markdown-it-py), for the "markdown" markup mode, and ``rich.traceback``
(pygments, through ``rich.syntax``), for pretty exceptions. msmatool uses neither: its markup
mode is "rich" and pretty exceptions are off. Importing both is 60-90 ms of a 0.3 s
``msmatool --help``.

In the console process only (:func:`defer_unused_rich_modules`, called by
``msmatool.cli.run``), the first import of ``typer.rich_utils`` runs with two stand-in modules
in ``sys.modules``. Their classes, ``Markdown`` and ``Traceback``, import the real class when
they are first called or asked for an attribute. The stand-ins are removed as soon as
``typer.rich_utils`` has imported, so any later ``import rich.markdown`` or ``rich.traceback``
is the real module.
"""

# no ``from __future__ import annotations`` in the CLI's modules (see option_declarations.py)
import importlib
import inspect
import re
import sys

from msmatool import _own_process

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


def _stand_ins() -> dict:
    return {name: stand_in(name, class_name)
            for name, class_name in DEFERRED_CLASSES.items() if name not in sys.modules}


def defer_unused_rich_modules() -> None:
    """Have the first import of ``typer.rich_utils`` in this process take stand-ins for
    ``rich.markdown`` and ``rich.traceback`` (see the module's docstring). Nothing happens if
    it is imported already."""
    _own_process.while_first_importing(HELP_MODULE, stand_ins=_stand_ins)


def flowing(text: str) -> str:
    """A docstring as one line per paragraph: typer's rich help keeps its line breaks."""
    paragraphs = re.split(r"\n\s*\n", inspect.cleandoc(text))
    return "\n\n".join(" ".join(paragraph.split()) for paragraph in paragraphs)
