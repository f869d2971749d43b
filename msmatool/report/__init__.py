"""Report: the paper's figures and the metric tables of models and runs, as HTML, Markdown or JSON.

The HTML is one self-contained page (docs/design.md §1, job 4).

Reads model documents, logs and run columns; never the command line.

- :mod:`.entries`: what a report is made of, checked (:class:`ModelEntry`, :class:`RunEntry`);
- :mod:`.analysis`: what the report finds in a run (:func:`analyse_run`), its metrics computed
  by :mod:`msmatool.control.tracking`;
- :mod:`.contents`: which figures and tables a report holds, and their captions
  (:func:`build_report`);
- :mod:`.page`: the report as typed data (:class:`Report`, :class:`Figure`, :class:`Table`),
  and its JSON form;
- :mod:`.html`, :mod:`.markdown`: the page written as HTML or Markdown;
- :mod:`.cells`: what a table cell may hold, and how it reads on a page;
- :mod:`.figures`: the figures, drawn with matplotlib (Agg backend).
"""

from msmatool.control.tracking import TemperaturePhases
from msmatool.report.analysis import RunAnalysis, analyse_run
from msmatool.report.contents import build_report
from msmatool.report.entries import ModelEntry, RunEntry
from msmatool.report.page import Figure, Report, Table

__all__ = [
    "Figure",
    "ModelEntry",
    "Report",
    "RunAnalysis",
    "RunEntry",
    "Table",
    "TemperaturePhases",
    "analyse_run",
    "build_report",
]
