"""The teleop operator's view: a live panel on a terminal, or one line per message elsewhere."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from rich.console import Console, Group
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from forcepool.collector.live_panel import LivePanel
from forcepool.collector.machine_io import Observation
from forcepool.collector.teleop import TeleopMachine
from forcepool.collector.teleop_input import KEY_HELP


@dataclass
class _Now:
    forces_n: tuple[float, float] = (0.0, 0.0)
    slip: bool = False
    gap_mm: float = 0.0
    gap_command_mm: float = 0.0
    height_mm: float = 0.0
    t_s: float = 0.0
    phase: str = "starting"
    target_n: float | None = None
    settled: bool = False
    lifts: str = ""
    evidence: str = ""
    last: list[str] = field(default_factory=list)


class TeleopDisplay(LivePanel):
    """The operator's view: a live panel on a terminal (forces per finger, slip, gap, height, target, lifts), or
    one line per message elsewhere."""

    def __init__(self, console: Console, object_id: str, lift_height_mm: float, *, live: bool | None = None) -> None:
        super().__init__(console, live=console.is_terminal if live is None else live)
        self.object_id = object_id
        self.lift_height_mm = lift_height_mm
        self._now = _Now()

    def message(self, text: str, t_s: float) -> None:
        """Tell the operator something (a command's answer, a lift's result)."""
        if self._live is not None:
            self._now.last = [*self._now.last[-5:], f"{t_s:7.2f} s  {text}"]
        else:
            self.console.print(f"[{t_s:7.2f} s] {text}", markup=False, highlight=False)

    def step(self, obs: Observation, machine: TeleopMachine) -> None:
        """The latest observation and machine state."""
        now = self._now
        now.forces_n = obs.finger_forces_n
        now.slip = obs.slip
        now.gap_mm = obs.gap_mm
        now.gap_command_mm = machine.gap_command_mm
        now.height_mm = obs.height_mm
        now.t_s = obs.t_s
        now.phase = machine.phase.value
        now.target_n = machine.target_force_n
        now.settled = machine.settled
        now.lifts = "  ".join(
            f"#{lift.index} {lift.target_force_n:.2f} N {lift.status.value if lift.status else '...'}"
            for lift in machine.lifts[-6:]
        )
        evidence = machine.evidence()
        now.evidence = f"F* {evidence.f_star_n:.2f} N can be accepted" if evidence.ok else evidence.reason

    def __rich__(self) -> Group:
        now = self._now
        left, right = now.forces_n
        target = f"{now.target_n:.2f} N" + (" (settled)" if now.settled else "") if now.target_n is not None else (
            "none (manual gap)"
        )
        head = Text.assemble(
            (self.object_id, "bold"), f"  {now.t_s:7.2f} s  ", (f"{now.phase:<9}", "cyan"),
            "  target ", (target, "bold"),
        )
        grid = Table.grid(padding=(0, 2))
        grid.add_row(
            f"grasp {left + right:6.3f} N", f"left {left:6.3f} N", f"right {right:6.3f} N",
            Text("SLIP", style="bold red") if now.slip else Text("no slip", style="green"),
        )
        grid.add_row(f"gap {now.gap_mm:6.1f} mm", f"commanded {now.gap_command_mm:6.1f} mm", "", "")
        lift = max(0.0, min(1.0, now.height_mm / self.lift_height_mm))
        bar = Table.grid(padding=(0, 1))
        bar.add_row("lift", ProgressBar(total=1.0, completed=lift, width=40), f"{now.height_mm:5.1f} mm")
        lines: list[Any] = [head, grid, bar, Text(f"lifts: {now.lifts or 'none yet'}"),
                            Text(f"evidence: {now.evidence}")]
        lines.extend(Text(line, style="dim") for line in now.last)
        lines.append(Text(KEY_HELP, style="italic"))
        return Group(*lines)
