"""The live display of a running campaign and its closing summary, drawn with rich on standard error."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rich.console import Console, Group
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from forcepool.collector.campaign import CampaignResult, TrialSummary
from forcepool.collector.live_panel import LivePanel
from forcepool.collector.machine_io import Observation
from forcepool.collector.trial_machine import MeasurementMachine
from forcepool.datasets.records import FAILED_BELOW_F_STAR, HELD_AT_F_STAR


@dataclass
class _Live:
    trial: int = 0
    lift: int = 0
    target_force_n: float = 0.0
    state: str = "-"
    grasp_force_n: float = 0.0
    height_mm: float = 0.0
    slip_events: int = 0


class CampaignDisplay(LivePanel):
    """A live panel (trial, state, grasp force, lift progress, slip count), refreshed from the trial loop.

    On a terminal it redraws in place; elsewhere it prints one line per finished trial.
    """

    transient = True

    def __init__(self, console: Console, object_id: str, trials: int, lift_height_mm: float) -> None:
        super().__init__(console, live=console.is_terminal)
        self.object_id = object_id
        self.trials = trials
        self.lift_height_mm = lift_height_mm
        self._now = _Live()

    def trial_started(self, index: int) -> None:
        """A trial begins."""
        self._now = _Live(trial=index)

    def lift_started(self, index: int, target_force_n: float) -> None:
        """A verification lift begins."""
        self._now = _Live(lift=index, target_force_n=target_force_n)
        if self._live is None:
            self.console.print(f"verification lift {index} at {target_force_n:.2f} N")

    def step(self, obs: Observation, machine: MeasurementMachine[Any]) -> None:
        """The latest observation of the running trial."""
        now = self._now
        now.state = machine.state.value if machine.state else "-"
        now.grasp_force_n = obs.grasp_force_n
        now.height_mm = obs.height_mm
        now.slip_events = machine.slip_events

    def trial_ended(self, index: int, summary: TrialSummary) -> None:
        """A trial has ended: print its line above the live panel."""
        force = f"{summary.force_n:.3f} N" if summary.force_n is not None else "-"
        line = (
            f"trial {index}/{self.trials}: {summary.status}  force {force}  slips {summary.slip_events}  "
            f"{summary.protocol_time_s:.1f} s protocol time"
        )
        if summary.reason:
            line += f"  ({summary.reason})"
        self.console.print(line)

    def __rich__(self) -> Group:
        now = self._now
        lift = max(0.0, min(1.0, now.height_mm / self.lift_height_mm))
        what = f"verification lift {now.lift} at {now.target_force_n:.2f} N" if now.lift else \
            f"trial {now.trial}/{self.trials}"
        head = Text.assemble(
            (f"{self.object_id}", "bold"),
            f"  {what}  state ",
            (f"{now.state:<11}", "cyan"),
            f"  grasp force {now.grasp_force_n:6.3f} N  slips {now.slip_events}",
        )
        bar = Table.grid(padding=(0, 1))
        bar.add_row("lift", ProgressBar(total=1.0, completed=lift, width=40), f"{now.height_mm:5.1f} mm")
        return Group(head, bar)


def summary_table(result: CampaignResult) -> Table:
    """The campaign's trials as a table, with F* or the failure in its caption."""
    table = Table(title=f"{result.object_id}: {result.status}")
    verification = result.verification
    for column in ("trial", "status", "force (N)", "slips", "tightenings", "protocol time (s)"):
        table.add_column(column, justify="right" if column != "status" else "left")
    for t in result.trials:
        table.add_row(
            str(t.index),
            t.status,
            f"{t.force_n:.3f}" if t.force_n is not None else "-",
            str(t.slip_events),
            str(t.tightenings),
            f"{t.protocol_time_s:.1f}",
        )
    for lift in verification.lifts if verification is not None else []:
        role = {HELD_AT_F_STAR: " (F*)", FAILED_BELOW_F_STAR: " (below)"}.get(lift.evidence or "", "")
        table.add_row(
            f"verify {lift.index}{role}", f"{lift.outcome} at {lift.target_force_n:.2f} N",
            f"{lift.hold_force_n:.3f}" if lift.hold_force_n is not None else "-",
            str(lift.slip_events), "0", f"{lift.protocol_time_s:.1f}",
        )
    if result.f_star_n is not None and verification is not None and verification.verified:
        table.caption = (f"F* = {result.f_star_n:.2f} N, verified: {verification.reason} (the protocol's rounded "
                         f"median: {result.f_star_protocol_n:.2f} N)")
    elif result.f_star_n is not None:
        trials = len(result.trial_forces_n)
        source = "the one trial's force" if trials == 1 else f"the median of {trials} trials"
        table.caption = f"F* = {result.f_star_n:.2f} N ({source}, rounded up; not verified)"
    else:
        table.caption = f"no F*: {result.failure_reason}"
    if result.mass is not None:
        catalog = "in no catalog" if result.catalog_mass_g is None else f"catalog {result.catalog_mass_g:g} g"
        table.caption += f"; weighed {result.mass.text()} ({catalog})"
    return table
