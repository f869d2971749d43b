"""Report: the paper's figures and the metric tables of identified models and runs, as one
self-contained HTML page, Markdown or JSON (DESIGN §1, job 4).

Reads model documents, logs and run columns; never the command line. :mod:`.figures` draws
(matplotlib, Agg backend), :mod:`.html` chooses the figures from the data, computes the
metrics and writes the page.
"""

from msmatool.report.html import (
    Figure,
    ModelEntry,
    Report,
    RunAnalysis,
    RunEntry,
    Table,
    TemperaturePhases,
    analyse_run,
    build_report,
)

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
