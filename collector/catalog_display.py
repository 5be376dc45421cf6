"""The progress of a run of many objects (objects done, measured, failed, time left) and its summary table."""

from __future__ import annotations

import time
from types import TracebackType

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from forcepool.collector.catalog_campaign import ERROR, SKIPPED, ObjectOutcome
from forcepool.datasets.records import SessionStatus


class CatalogProgress:
    """One progress bar for the whole run on a terminal; elsewhere one line per object as it ends."""

    def __init__(self, console: Console, total: int, jobs: int) -> None:
        self.console = console
        self.total = total
        self.jobs = jobs
        self.done = self.measured = self.failed = 0
        self._started_s = time.monotonic()
        self._progress: Progress | None = None
        self._task = TaskID(0)

    def __enter__(self) -> CatalogProgress:
        if self.console.is_terminal:
            self._progress = Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[counts]}"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                console=self.console, transient=True,
            )
            self._progress.__enter__()
            self._task = self._progress.add_task(f"measuring ({self.jobs} job{'s' if self.jobs > 1 else ''})",
                                                 total=self.total, counts=self._counts())
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        if self._progress is not None:
            self._progress.__exit__(exc_type, exc, traceback)
            self._progress = None

    def _counts(self) -> str:
        return f"measured {self.measured}, failed {self.failed}"

    def _eta(self) -> str:
        if not self.done or self.done >= self.total:
            return "-"
        left_s = (time.monotonic() - self._started_s) / self.done * (self.total - self.done)
        return f"{left_s:.0f} s"

    def object_ended(self, outcome: ObjectOutcome) -> None:
        """Count an object that ended and show it."""
        self.done += 1
        if outcome.status == SessionStatus.MEASURED:
            self.measured += 1
        elif outcome.status not in (SKIPPED, SessionStatus.ABORTED):
            self.failed += 1
        if self._progress is not None:
            self._progress.update(self._task, advance=1, counts=self._counts())
            return
        what = _outcome_words(outcome)
        self.console.print(f"{outcome.object_id}: {what} ({self.done}/{self.total} done, {self._counts()}, "
                           f"ETA {self._eta()})", markup=False, highlight=False)


def _outcome_words(outcome: ObjectOutcome) -> str:
    if outcome.status == SessionStatus.MEASURED and outcome.f_star_n is not None:
        return f"measured, F* {outcome.f_star_n:.2f} N"
    if outcome.status == ERROR:
        return f"error: {outcome.error}"
    reason = outcome.report.get("failure_reason")
    return f"{outcome.status}: {reason}" if reason else str(outcome.status)


def catalog_summary_table(outcomes: list[ObjectOutcome], not_started: list[str]) -> Table:
    """One row per object of the run: how it ended, F*, and why when it has none."""
    total = len(outcomes) + len(not_started)
    table = Table(title=f"{total} object{'' if total == 1 else 's'}")
    for column in ("object", "status", "F* (N)", "verified", "trials", "reason"):
        table.add_column(column, justify="right" if column in ("F* (N)", "trials") else "left", overflow="fold")
    for outcome in sorted(outcomes, key=lambda o: o.object_id):
        report = outcome.report
        table.add_row(
            outcome.object_id, str(outcome.status),
            f"{outcome.f_star_n:.2f}" if outcome.f_star_n is not None else "-",
            "yes" if report.get("verified") else "-",
            str(len(report.get("trials", []))) if "trials" in report else "-",
            outcome.error or report.get("failure_reason") or ("already measured" if outcome.status == SKIPPED else ""),
        )
    for object_id in not_started:
        table.add_row(object_id, "not started", "-", "-", "-", "the run was stopped before it")
    return table
