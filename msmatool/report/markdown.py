"""The Markdown renderer: a report as Markdown (:meth:`Report.markdown
<msmatool.report.page.Report.markdown>`), the figures as image links to ``figures/<key>.png``.
"""

from __future__ import annotations

import re

from msmatool import __version__
from msmatool.report.page import Report, cell_text

__all__ = ["markdown_page"]


def markdown_page(report: Report) -> str:
    """The report as Markdown: the tables as Markdown tables, the figures as images
    ``figures/<key>.png``.

    The PNG files are not inside the text: :meth:`Report.write_figures
    <msmatool.report.page.Report.write_figures>` writes them, so write the Markdown beside a
    ``figures`` folder filled by ``report.write_figures(folder / "figures")``.

    Parameters
    ----------
    report : Report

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
        lines += [f"![{figure.key}](figures/{figure.key}.png)", "",
                  f"**Figure {number}.** {_markdown_text(figure.caption)}", ""]
    return "\n".join(lines)


def _markdown_text(text: str) -> str:
    return re.sub(r"([\\`*_\[\]<>|])", r"\\\1", text)


def _markdown_cell(text: str) -> str:
    return _markdown_text(str(text)).replace("\n", " ")
