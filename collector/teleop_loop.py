"""The loop of a teleop session: the trial runner's loop (forcepool.collector.trial.TrialRunner) driving a
:class:`~forcepool.collector.teleop.TeleopMachine`, with the operator's commands, the operator's messages and one log
segment per lift in its hooks.

Each lift is a trial with its own MCAP log: a segment runs from the end of the previous lift (or the start of the
session) until this lift is lowered again, so it holds the operator's commands (events of kind "operator") and the
force setting that led to the lift; the first one also holds the pre-grasp image. The tail after the last lift is
not kept. The rig clock keeps ticking while the operator thinks; on the simulation, time is then paced to the wall
clock, so that the object does not hang for minutes of simulated time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from forcepool.collector.interrupts import OperatorInterrupt
from forcepool.collector.log_worker import LogWorker, QueuedTrialLog
from forcepool.collector.machine_io import Observation
from forcepool.collector.params import ProtocolParams
from forcepool.collector.teleop import TeleopMachine, TeleopParams
from forcepool.collector.teleop_commands import OperatorCommand, parse_command
from forcepool.collector.teleop_display import TeleopDisplay
from forcepool.collector.teleop_evidence import Evidence, LiftResult, LiftStatus
from forcepool.collector.teleop_input import OperatorInput
from forcepool.collector.trial import TrialRunner
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.pool import SessionBuilder
from forcepool.datasets.records import Trial
from forcepool.drivers.interfaces import Rig
from forcepool.protocols.errors import ConfigurationError

#: The source of a teleop session in the pool.
SOURCE = "teleop"


@dataclass(frozen=True)
class TeleopContext:
    """What one teleop session is about, fixed for its whole run: the rig, the object, the protocol and teleop
    settings, the seed, the operator's input and note, when it started (UTC) and the pool session it is staged in."""

    rig: Rig
    obj: CatalogObject
    params: ProtocolParams
    teleop: TeleopParams
    seed: int
    note: str
    started_at: str
    source: OperatorInput
    session: SessionBuilder


class _Pacer:
    """Keeps a simulated clock from running ahead of the wall clock while someone is waited for."""

    def __init__(self) -> None:
        self._origin: tuple[float, float] | None = None

    def pace(self, now_s: float, active: bool) -> None:
        if not active:
            self._origin = None
            return
        wall_s = time.perf_counter()
        if self._origin is None:
            self._origin = (now_s, wall_s)
            return
        ahead_s = (now_s - self._origin[0]) - (wall_s - self._origin[1])
        if ahead_s > 0.002:
            time.sleep(ahead_s)



class _TeleopLoop(TrialRunner):
    """The trial runner driving a teleop machine, with one log segment per lift (see the module docstring).

    :attr:`trials` holds the trial record of every lift kept so far; :attr:`operator_commands` counts the commands
    taken (refused ones and blank lines among them).
    """

    announces_stops = False  # the machine's messages tell the operator why the session ends
    captures_in_loop = True  # the first lift's segment, which holds the image, may close before one made elsewhere

    def __init__(
        self,
        context: TeleopContext,
        machine: TeleopMachine,
        log_worker: LogWorker,
        interrupt: OperatorInterrupt,
        display: TeleopDisplay | None,
        display_every: int,
    ) -> None:
        rig = context.rig
        super().__init__(rig, display_every=display_every, interrupt=interrupt,
                         on_step=display.step if display is not None else None)
        self.context = context
        self.machine = machine
        self.session = context.session
        self.source = context.source
        self.log_worker = log_worker
        self.display = display
        self.rig_record = rig.describe()
        self.epoch_ns = time.time_ns() - round(rig.clock.now_s() * 1e9)
        self.trials: list[Trial] = []
        self.operator_commands = 0
        self._pacer = _Pacer()
        self._segment: QueuedTrialLog | None = None
        self._segment_index = 0
        self._segment_start_s = 0.0
        self._segment_wall_s = 0.0

    def run_session(self) -> bool:
        """Run until the machine is done; returns True when a second Ctrl-C stopped it at once."""
        self._open_segment()
        return self.run(self.machine).stopped_at_once

    def finish(self) -> None:
        """Close the open segment (the tail after the last lift, which is not kept)."""
        self.close_segment(None)

    # -- the runner's hooks -------------------------------------------------------------------------------------------

    def _before_step(self, obs: Observation) -> str | None:
        machine = self.machine
        for given in self.source.poll(machine.idle):
            self._operator(given, obs)
        if self.source.ended and machine.idle:
            return "the operator's input ended without an accepted F*"
        return None

    def _after_step(self, obs: Observation, step_index: int) -> None:
        self._tell_and_close_lifts(obs)
        if step_index % 10 == 0:
            idle_wait = self.machine.idle and self.source.waiting
            self._pacer.pace(self.rig.clock.now_s(), self.source.mode == "keys" or idle_wait)

    def _after_abandon(self, last: Observation) -> None:
        self._tell_and_close_lifts(last)
        if self.machine.current_lift is not None:
            self.close_segment(self.machine.current_lift)

    # -- the operator and the segments --------------------------------------------------------------------------------

    def _operator(self, given: str | OperatorCommand, obs: Observation) -> None:
        """Give the machine one command: a key's, or a line's once parsed (a line that does not parse is refused
        here, in the log and on the display)."""
        self.operator_commands += 1
        if not isinstance(given, str):
            self.machine.command(given)
            return
        text = given
        try:
            op = parse_command(text)
        except ConfigurationError as error:
            self._sink().event(obs.t_s, "operator", f"{text.strip()}: refused: {error}", command=text.strip(),
                               ok=False)
            if self.display is not None:
                self.display.message(f"> {text.strip()}: refused: {error}", obs.t_s)
            return
        if op is None:
            return
        if self.display is not None and self.source.mode == "lines":
            self.display.message(f"> {op}", obs.t_s)
        self.machine.command(op)

    def _tell_and_close_lifts(self, obs: Observation) -> None:
        """The machine's messages to the display; the log segment of each lift that has ended closed, and the next
        one opened."""
        machine = self.machine
        for message in machine.drain_messages():
            if self.display is not None:
                self.display.message(message, obs.t_s)
        for lift in machine.drain_finished_lifts():
            self.close_segment(lift)
            if not machine.done:
                self._open_segment()

    def _open_segment(self) -> None:
        index = len(self.trials) + 1
        ctx = self.context
        session = self.session
        metadata = {
            "protocol": ctx.params.as_record(),
            "object": ctx.obj.to_dict(),
            "rig": self.rig_record,
            "trial": {"index": index, "seed": ctx.seed, "source": SOURCE},
            "teleop": ctx.teleop.as_record(),
        }
        image_path = session.image_path(index) if index == 1 else None
        self._segment = self.log_worker.open(session.log_path(index), self.epoch_ns, metadata, image_path=image_path)
        self.log = self._segment
        self._segment_index = index
        self._segment_start_s = self.rig.clock.now_s()
        self._segment_wall_s = time.perf_counter()

    def close_segment(self, lift: LiftResult | None, evidence: Evidence | None = None) -> None:
        segment = self._segment
        if segment is None:
            return
        self._segment = None
        segment.close()
        session = self.session
        index = self._segment_index
        image = session.image_path(index) if index == 1 and self.image is not None else None
        if lift is None:
            # The tail after the last lift: nothing to keep.
            segment.path.unlink(missing_ok=True)
            if image is not None:
                image.unlink(missing_ok=True)
            return
        self.trials.append(Trial.of(
            f"teleop lift {lift.index}",
            index=lift.index,
            status=lift.status.value if lift.status else LiftStatus.ABORTED.value,
            force_n=lift.force_n if lift.status is LiftStatus.HELD else None,
            slip_events=lift.slip_events,
            tightenings=0,
            protocol_time_s=round(self.rig.clock.now_s() - self._segment_start_s, 6),
            wall_time_s=round(time.perf_counter() - self._segment_wall_s, 4),
            reason=lift.reason,
            target_force_n=lift.target_force_n,
            start_force_n=lift.start_force_n,
            peak_force_n=lift.peak_force_n,
            slip_at_mm=lift.slip_at_mm,
            lift_time_s=None if lift.t_lowered_s is None else round(lift.t_lowered_s - lift.t_start_s, 6),
            image=image.relative_to(session.root).as_posix() if image is not None else None,
            log=segment.path.relative_to(session.root).as_posix(),
        ))
