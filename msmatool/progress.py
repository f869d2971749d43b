"""Progress on stderr for long work: a rich bar on a terminal, one line per stage otherwise
(and, for a batch, a line at every tenth of the way, so a log file shows how far it got).

An instance is the ``progress(stage, done, total)`` callback every workflow takes.
"""

from __future__ import annotations

import sys


class StderrProgress:
    """A context manager and progress callback.

    Parameters
    ----------
    label : str
        Printed before every stage (the command's name).
    quiet : bool
        Print nothing.
    tenths : bool
        Off a terminal, also print a line each time another tenth of a stage is done (with
        the failures so far): a batch's hours in a log file.
    """

    def __init__(self, label: str, quiet: bool, tenths: bool = False):
        self.label, self.quiet, self.tenths = label, quiet, tenths
        self.stage = self.bar = self.task = None
        self.tenth = 0

    def __enter__(self):
        if not self.quiet and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import (
                BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn,
            )

            self.bar = Progress(TextColumn(f"{self.label}: {{task.description}}"), BarColumn(),
                                TextColumn("{task.completed}/{task.total}"),
                                TextColumn("{task.fields[failed]}"), TimeElapsedColumn(),
                                TextColumn("ETA"), TimeRemainingColumn(),
                                console=Console(stderr=True), transient=True)
            self.bar.__enter__()
        return self

    def __call__(self, stage: str, done: int, total: int, failed: int = 0):
        """``done`` of ``total`` steps of ``stage``; ``failed`` of them failed (a batch's)."""
        if self.quiet:
            return
        if self.bar is not None:
            if stage != self.stage:
                self.task = self.bar.add_task(stage, total=total, failed="")
            self.bar.update(self.task, completed=done, total=total,
                            failed=f"{failed} failed" if failed else "")
        else:
            if stage != self.stage:
                print(f"{self.label}: {stage}", file=sys.stderr, flush=True)
                self.tenth = 0
            tenth = 10 * done // total if total > 0 else 0
            if self.tenths and tenth > self.tenth:
                self.tenth = tenth
                failures = f", {failed} failed" if failed else ""
                print(f"{self.label}: {done}/{total} {stage}{failures}", file=sys.stderr,
                      flush=True)
        self.stage = stage

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.__exit__(*exc)
        return False
