"""Progress on stderr for long work: a rich bar on a terminal, one line per stage otherwise.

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
    """

    def __init__(self, label: str, quiet: bool):
        self.label, self.quiet = label, quiet
        self.stage = self.bar = self.task = None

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
        elif stage != self.stage:
            print(f"{self.label}: {stage}", file=sys.stderr, flush=True)
        self.stage = stage

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.__exit__(*exc)
        return False
