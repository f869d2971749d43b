"""The report as typed data: its figures and tables with their captions, and their JSON form.

A figure is a rendered PNG (optionally SVG). Which figures and tables a report holds is
:mod:`.contents`' job; :mod:`.html` and :mod:`.markdown` write the page, and the report calls
them (they know it only by its attributes, so the dependency runs one way).
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from msmatool import __version__
from msmatool.errors import DataError
from msmatool.formats.atomic import write_atomic
from msmatool.report.cells import cell_text, json_cell

__all__ = ["Figure", "Report", "Table", "cell_text"]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class Figure:
    """A rendered figure of a report.

    Attributes
    ----------
    key : str
        Unique in the report; the file name stem of :meth:`Report.write_figures`.
    caption : str
    png : bytes
    svg : str or None
    """

    key: str
    caption: str
    png: bytes
    svg: Optional[str] = None

    def __post_init__(self):
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", self.key) or self.key.startswith("."):
            raise ValueError(f"figure key {self.key!r} must be a plain file name stem")
        if not bytes(self.png).startswith(_PNG_SIGNATURE):
            raise ValueError(f"figure {self.key!r}: png is not PNG data")

    @property
    def size(self) -> tuple:
        """(width, height) in pixels, from the PNG header."""
        return struct.unpack(">II", self.png[16:24])


@dataclass(frozen=True)
class Table:
    """A table of a report.

    Attributes
    ----------
    key : str
    caption : str
    header : tuple of str
    rows : tuple of tuples
        One cell per header entry: a number, a string or None (not applicable).
    """

    key: str
    caption: str
    header: tuple
    rows: tuple

    def __post_init__(self):
        header = tuple(str(name) for name in self.header)
        rows = tuple(tuple(json_cell(value) for value in row) for row in self.rows)
        for index, row in enumerate(rows):
            if len(row) != len(header):
                raise ValueError(f"table {self.key!r}: row {index} has {len(row)} cells, the "
                                 f"header {len(header)}")
        object.__setattr__(self, "header", header)
        object.__setattr__(self, "rows", rows)

    def records(self) -> list:
        """The rows as dicts header -> cell."""
        return [dict(zip(self.header, row)) for row in self.rows]

    def numeric_columns(self) -> tuple:
        """For each column, True when it holds a number (its cells are aligned right)."""
        return tuple(any(isinstance(row[i], (int, float)) and not isinstance(row[i], bool)
                         for row in self.rows) for i in range(len(self.header)))


@dataclass(frozen=True)
class Report:
    """Figures and tables, ready to be written as HTML, Markdown or JSON.

    Attributes
    ----------
    title : str
    figures : tuple of Figure
    tables : tuple of Table
    """

    title: str
    figures: tuple = ()
    tables: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "figures", tuple(self.figures))
        object.__setattr__(self, "tables", tuple(self.tables))
        for kind, items in (("figure", self.figures), ("table", self.tables)):
            keys = [item.key for item in items]
            duplicates = sorted({key for key in keys if keys.count(key) > 1})
            if duplicates:
                raise ValueError(f"duplicate {kind} key(s): {', '.join(duplicates)}")

    def figure(self, key: str) -> Figure:
        """The figure of that key (KeyError if there is none)."""
        for figure in self.figures:
            if figure.key == key:
                return figure
        raise KeyError(key)

    def table(self, key: str) -> Table:
        """The table of that key (KeyError if there is none)."""
        for table in self.tables:
            if table.key == key:
                return table
        raise KeyError(key)

    def html(self) -> str:
        """One self-contained HTML page (:func:`msmatool.report.html.html_page`).

        Figures are embedded as base64 PNGs (``<img src="data:image/png;base64,...">``), the
        tables are ``<table>`` elements, the style is inline; the page refers to no external
        resource (no font, script, style sheet or link).

        Returns
        -------
        str
        """
        from msmatool.report.html import html_page

        return html_page(self)

    def markdown(self, figures_folder: Optional[str] = "figures") -> str:
        """The report as Markdown (:func:`msmatool.report.markdown.markdown_page`): the tables
        as Markdown tables, the figures as images ``<figures_folder>/<key>.png``.

        The PNG files are not inside the text: :meth:`write_figures` writes them, so write
        the Markdown beside a ``figures`` folder filled by ``report.write_figures(folder /
        "figures")``, or give the folder's path relative to the Markdown file.

        Parameters
        ----------
        figures_folder : str or None
            The folder the image links point into (``/``-separated, relative to the Markdown
            file); None: the figures' captions without images.

        Returns
        -------
        str
        """
        from msmatool.report.markdown import markdown_page

        return markdown_page(self, figures_folder)

    def to_dict(self, figures_folder: Optional[str] = "figures") -> dict:
        """JSON-ready: the title, the tables (rows as dicts), the figures' keys and captions.

        Parameters
        ----------
        figures_folder : str or None
            Where the figures' PNG files are (``/``-separated), each figure's ``file``;
            None: ``file`` is null (no files written).

        Returns
        -------
        dict
        """
        return {
            "title": self.title,
            "msmatool": __version__,
            "tables": [{"key": t.key, "caption": t.caption, "columns": list(t.header),
                        "rows": t.records()} for t in self.tables],
            "figures": [{"key": f.key, "caption": f.caption,
                         "file": None if figures_folder is None
                         else f"{figures_folder.rstrip('/')}/{f.key}.png"}
                        for f in self.figures],
        }

    def write_figures(self, folder) -> list:
        """Write ``<key>.png`` (and ``<key>.svg`` when the figure has SVG) for each figure into
        an existing folder, each atomically.

        Parameters
        ----------
        folder : str or Path

        Returns
        -------
        list of Path
            The files written, in figure order.

        Raises
        ------
        DataError
            The folder does not exist or is not a folder, or a file cannot be written.
        """
        folder = Path(folder)
        if not folder.is_dir():
            raise DataError(f"{folder}: no such folder (write_figures writes into an existing one)")
        written = []
        for figure in self.figures:
            path = folder / f"{figure.key}.png"
            write_atomic(path, figure.png)
            written.append(path)
            if figure.svg is not None:
                path = folder / f"{figure.key}.svg"
                write_atomic(path, figure.svg)
                written.append(path)
        return written
