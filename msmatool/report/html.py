"""The HTML renderer: a report as one self-contained page, figures as base64 PNGs, style inline.

What :meth:`Report.html <msmatool.report.page.Report.html>` returns.
"""

from __future__ import annotations

import base64
import html as html_escape

from msmatool import __version__
from msmatool.report.cells import cell_text

__all__ = ["html_page", "png_data_uri"]

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif;
       color: #1d1d1f; margin: 0; background: #fafafa; line-height: 1.45; }
main { max-width: 1120px; margin: 0 auto; padding: 1.5rem 1.2rem 3rem; background: #fff; }
h1 { font-size: 1.6rem; margin: 0 0 .2rem; }
h2 { font-size: 1.25rem; margin-top: 2rem; border-bottom: 1px solid #ddd; padding-bottom: .2rem; }
p.meta { color: #666; margin-top: 0; font-size: .9rem; }
nav ul { columns: 2; font-size: .9rem; list-style: none; padding-left: 0; }
nav li { margin-bottom: .25rem; break-inside: avoid; }
div.table { overflow-x: auto; margin: 1rem 0 1.6rem; }
table { border-collapse: collapse; font-size: .8rem; }
caption { caption-side: top; text-align: left; font-weight: 600; padding-bottom: .4rem; }
th, td { border: 1px solid #d5d5d5; padding: .25rem .45rem; text-align: right; }
td { white-space: nowrap; }
th { background: #f0f3f7; vertical-align: bottom; }
th.text, td.text { text-align: left; }
figure { margin: 1.2rem 0 2rem; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: .9rem; color: #333; margin-top: .3rem; }
"""



def png_data_uri(png: bytes) -> str:
    """A PNG as a ``data:image/png;base64,...`` URI, for an ``<img src>``.

    Parameters
    ----------
    png : bytes

    Returns
    -------
    str
    """
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def html_page(report) -> str:
    """One self-contained HTML page of the report.

    Figures are embedded as base64 PNGs (:func:`png_data_uri`), the tables are ``<table>``
    elements (numbers aligned right, headers that wrap after their underscores only), the
    style is inline; the page refers to no external resource (no font, script, style sheet or
    link).

    Parameters
    ----------
    report : msmatool.report.page.Report

    Returns
    -------
    str
    """
    escape = html_escape.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{escape(report.title)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
        "<main>",
        f"<h1>{escape(report.title)}</h1>",
        f'<p class="meta">msmatool {escape(__version__)} · {len(report.tables)} table(s) · '
        f"{len(report.figures)} figure(s)</p>",
    ]
    contents = [(f"table-{t.key}", f"Table {i}. {t.caption}")
                for i, t in enumerate(report.tables, 1)]
    contents += [(f"figure-{f.key}", f"Figure {i}. {f.caption}")
                 for i, f in enumerate(report.figures, 1)]
    if contents:
        parts.append("<nav><ul>")
        parts += [f'<li><a href="#{escape(anchor)}">{escape(_short(text))}</a></li>'
                  for anchor, text in contents]
        parts.append("</ul></nav>")
    if report.tables:
        parts.append("<h2>Tables</h2>")
    for number, table in enumerate(report.tables, 1):
        parts.append(f'<div class="table"><table id="table-{escape(table.key)}">')
        parts.append(f"<caption>Table {number}. {escape(table.caption)}</caption>")
        classes = ["" if numeric else ' class="text"' for numeric in table.numeric_columns()]
        # headers may wrap after their underscores only
        parts.append("<thead><tr>" + "".join(
            f"<th{c}>{escape(h).replace('_', '_<wbr>')}</th>"
            for c, h in zip(classes, table.header)) + "</tr></thead>")
        parts.append("<tbody>")
        for row in table.rows:
            parts.append("<tr>" + "".join(f"<td{c}>{escape(cell_text(v))}</td>"
                                          for c, v in zip(classes, row)) + "</tr>")
        parts.append("</tbody></table></div>")
    if report.figures:
        parts.append("<h2>Figures</h2>")
    for number, figure in enumerate(report.figures, 1):
        width, height = figure.size
        parts.append(f'<figure id="figure-{escape(figure.key)}">')
        parts.append(f'<img src="{png_data_uri(figure.png)}" width="{width}" '
                     f'height="{height}" alt="{escape(figure.key)}">')
        parts.append(f"<figcaption>Figure {number}. {escape(figure.caption)}</figcaption>")
        parts.append("</figure>")
    parts += ["</main>", "</body>", "</html>", ""]
    return "\n".join(parts)


def _short(text: str, limit: int = 90) -> str:
    return text if len(text) <= limit else text[: limit - 1].rstrip() + "…"
