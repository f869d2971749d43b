"""The Markdown renderer: a report as Markdown, the figures as links to ``<folder>/<key>.png``.

What :meth:`Report.markdown <msmatool.report.page.Report.markdown>` returns.
"""

from __future__ import annotations

import re
from typing import Optional

from msmatool import __version__
from msmatool.report.cells import cell_text

__all__ = ["markdown_page"]


def markdown_page(report, figures_folder: Optional[str] = "figures") -> str:
    """The report as Markdown: the tables as Markdown tables, the figures as images
    ``<figures_folder>/<key>.png``.

    The PNG files are not inside the text: :meth:`Report.write_figures
    <msmatool.report.page.Report.write_figures>` writes them, so fill that folder (relative
    to the Markdown file) with ``report.write_figures(...)``.

    Parameters
    ----------
    report : msmatool.report.page.Report
    figures_folder : str or None
        The folder of the PNG files as the Markdown links it (``/``-separated, relative to
        the Markdown file); None: the figures' captions without images.

    Returns
    -------
    str
    """
    lines = [f"# {report.title}", "", f"msmatool {__version__}", ""]
    if report.tables:
        lines += ["## Tables", ""]
    for number, table in enumerate(report.tables, 1):
        lines += [f"**Table {number}.** {_markdown_text(table.caption)}", ""]
        lines.append("| " + " | ".join(_markdown_cell(h) for h in table.header) + " |")
        lines.append("|" + "|".join("---:" if numeric else "---"
                                    for numeric in table.numeric_columns()) + "|")
        for row in table.rows:
            lines.append("| " + " | ".join(_markdown_cell(cell_text(v)) for v in row) + " |")
        lines.append("")
    if report.figures:
        lines += ["## Figures", ""]
    for number, figure in enumerate(report.figures, 1):
        if figures_folder is not None:
            lines += [f"![{figure.key}]({_link(figures_folder, figure.key)})", ""]
        lines += [f"**Figure {number}.** {_markdown_text(figure.caption)}", ""]
    return "\n".join(lines)


def _link(folder: str, key: str) -> str:
    # a space or parenthesis in the folder would end the link: <...> keeps it whole
    # "#" would start a fragment and "%" an escape: both percent-encoded
    target = f"{folder.rstrip('/')}/{key}.png".replace("%", "%25").replace("#", "%23")
    return f"<{target}>" if re.search(r"[\s()<>]", target) else target


def _markdown_text(text: str) -> str:
    return re.sub(r"([\\`*_\[\]<>|])", r"\\\1", text)


def _markdown_cell(text: str) -> str:
    return _markdown_text(str(text)).replace("\n", " ")
