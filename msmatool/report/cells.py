"""Table cells: what a cell may hold (checked, JSON-ready) and how one reads on a page.

The report's :class:`~msmatool.report.page.Table` checks its cells with :func:`json_cell`; the
HTML and Markdown renderers write them with :func:`cell_text`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["cell_text", "json_cell"]


def json_cell(value):
    """A JSON-ready table cell: numpy scalars become Python numbers, non-finite floats None."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    raise ValueError(f"a table cell must be a number, a string or None, got {value!r}")


def cell_text(value) -> str:
    """How a table cell reads on a page (HTML and Markdown): ``–`` for None (not applicable),
    yes / no, integers in full, other numbers to four significant digits.

    Parameters
    ----------
    value : number, str, bool or None
        A cell of :attr:`~msmatool.report.page.Table.rows`.

    Returns
    -------
    str
    """
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
