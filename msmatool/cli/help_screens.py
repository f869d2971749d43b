"""How the help and error screens are drawn: docstrings as paragraphs, whole words, and without
the two parts of rich they never draw.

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

from typer.core import TyperArgument, TyperCommand, TyperGroup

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


# ----------------------------------------------------------------------------- whole words
# Why rich broke words: typer draws each help panel as a rich Table whose columns (the option,
# its metavar, its help) have no width of their own. When they do not fit, rich's
# Table._collapse_widths narrows the widest columns first, down to the next widest, then both
# together, without regard to the longest word a column holds; a metavar column drawn with
# overflow="fold" (typer's) is then cut inside its one word (`<uniform|quantile|opti mize>`).
# WholeWordsTable gives every column its longest word first and shares the rest of the width
# by what each column would take more; only where even the words do not fit does rich's own
# reduction apply.

_whole_words_table = None


def whole_words_table():
    """The rich Table whose columns are never narrower than their longest word (built on first
    use: rich's table module is imported only when a help screen is drawn)."""
    global _whole_words_table
    if _whole_words_table is None:
        from rich.table import Table

        class WholeWordsTable(Table):
            def _calculate_column_widths(self, console, options):
                widths = super()._calculate_column_widths(console, options)
                if sum(column.width is None and not column.no_wrap
                       for column in self.columns) < 2:
                    return widths  # one column shrinks (a list of commands): rich's own way
                measured = [self._measure_column(console, options, column)
                            for column in self.columns]
                minima = [self._get_padding_width(column._index) + max(
                    (longest_word(console, options, cell) for cell in column.cells), default=0)
                    for column in self.columns]
                room = options.max_width - sum(minima)
                if room < 0 or all(w >= m for w, m in zip(widths, minima)):
                    return widths
                wanted = [max(measure.maximum - minimum, 0)
                          for measure, minimum in zip(measured, minima)]
                from rich._ratio import ratio_distribute

                return [minimum + extra for minimum, extra in
                        zip(minima, ratio_distribute(room, wanted) if any(wanted)
                            else [0] * len(minima))]

        _whole_words_table = WholeWordsTable
    return _whole_words_table


def longest_word(console, options, renderable) -> int:
    """The width of the longest word of a table cell: rich's minimum width of a text, and of
    the widest text of typer's help cell (a rich Columns, which measures nothing itself)."""
    from rich.columns import Columns
    from rich.measure import Measurement

    parts = renderable.renderables if isinstance(renderable, Columns) else [renderable]
    return max((Measurement.get(console, options, part).minimum for part in parts), default=0)


class _NoTypeShown:
    """An argument's type as its help row shows it: not at all (its metavar names it)."""

    def __init__(self, param_type):
        self._type = param_type

    def get_metavar(self, *args, **kwargs):
        return ""

    def __getattr__(self, name):
        return getattr(self._type, name)


def as_shown(param, old_spellings):
    """A parameter as the help screen shows it: an option without its old spellings (they
    still work; CHANGELOG.md lists them), an on/off pair as ``--[no-]name``, an argument
    without a type beside its metavar."""
    import copy

    if isinstance(param, TyperArgument):
        shown = copy.copy(param)
        shown.type = _NoTypeShown(param.type)
        return shown
    secondary = getattr(param, "secondary_opts", ())
    if not secondary and not any(name in old_spellings for name in param.opts):
        return param
    shown = copy.copy(param)
    shown.opts = [name for name in param.opts if name not in old_spellings]
    if len(shown.opts) == 1 and secondary == ["--no-" + shown.opts[0][2:]]:
        # --resample/--no-resample as --[no-]resample: a panel column less
        shown.opts, shown.secondary_opts = ["--[no-]" + shown.opts[0][2:]], []
    return shown


def usage_piece(argument, ctx) -> str:
    """An argument in the usage line: its metavar in upper case, in brackets when optional
    (``MODEL LOG``, ``[LOG]...``), where typer writes ``{MODEL} {log}``."""
    name = argument.metavar or (argument.name or "").upper()
    if argument.nargs != 1 and not name.endswith("..."):
        name += "..."
    if name.startswith("[") or argument.required:
        return name
    return f"[{name}]"


class HelpDrawing:
    """What the help screen of a command or group draws through (mixed into typer's classes):
    whole words in its panels, old spellings left out, upper-case metavars in the usage."""

    #: option names that still work but are no longer shown (set by msmatool.cli)
    old_spellings = ()
    _drawing = False

    def format_help(self, ctx, formatter):
        from typer import rich_utils

        table, rich_utils.Table = rich_utils.Table, whole_words_table()
        self._drawing = True
        try:
            return super().format_help(ctx, formatter)
        finally:
            rich_utils.Table, self._drawing = table, False

    def get_params(self, ctx):
        params = super().get_params(ctx)
        if not self._drawing:
            return params
        return [as_shown(param, self.old_spellings) for param in params]



class HelpCommand(HelpDrawing, TyperCommand):
    """A command drawn by :class:`HelpDrawing`, its arguments in the usage line as
    :func:`usage_piece` writes them (in its help and in its usage errors)."""

    def collect_usage_pieces(self, ctx):
        pieces = [self.options_metavar] if self.options_metavar else []
        for param in self.get_params(ctx):
            pieces.extend([usage_piece(param, ctx)] if isinstance(param, TyperArgument)
                          else param.get_usage_pieces(ctx))
        return pieces


class HelpGroup(HelpDrawing, TyperGroup):
    """A group (msmatool, msmatool batch) drawn by :class:`HelpDrawing`."""
