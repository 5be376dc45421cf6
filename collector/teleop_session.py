"""A teleoperation session on a rig: the operator's input, the rig clock, the teleop machine, the logs and the pool.

The loop is the trial runner's (forcepool.collector.trial.TrialRunner: the same device reads, command execution,
fault observations and emergency release), driving a :class:`~forcepool.collector.teleop.TeleopMachine` instead of
a trial. Operator input never blocks it: in a terminal, keys are read with ``select`` between control steps; from
a pipe or a file, a reader thread queues the lines and the loop takes the next one only once the last command has
finished (so a script's ``lift`` is judged before its ``lower`` runs). The rig clock keeps ticking meanwhile; on the
simulation, time is then paced to the wall clock, so that the object does not hang for minutes of simulated time
while the operator thinks.

What is recorded, in one pool session with source "teleop":

- each lift is a trial, with its MCAP log: the log runs from the end of the previous lift (or the start of the
  session) until this lift is lowered again, so it holds the operator's commands (events of kind "operator") and
  the force setting that led to the lift; the first one also holds the pre-grasp image;
- the status is "measured" with F* once the operator accepted it with the evidence (see
  :func:`forcepool.collector.teleop.check_evidence`), and "aborted" when the session ended otherwise (quit, end of
  input, Ctrl-C, a device fault) after at least one lift: the lifts are kept, with the reason;
- a session that ends before its first lift records nothing (its staging directory is removed);
- a session that ends on an error (the rig's preparation, the log writer, a bug) stops the arm and opens the gripper
  at once, records the lifts finished so far as "aborted" with the error as the reason (or logs that nothing was
  recorded, and where its staging directory is), and re-raises the error.

The session is committed atomically like every session (forcepool.datasets.pool), so a crash at any instant leaves
no half-written session in the pool.
"""

from __future__ import annotations

import logging
import os
import queue
import select
import shutil
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Protocol

from rich.console import Console, Group
from rich.live import Live
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from forcepool.collector.campaign import physical_object, utc_now
from forcepool.collector.interrupts import OperatorInterrupt
from forcepool.collector.log_worker import LogWorker, QueuedTrialLog
from forcepool.collector.machine_io import Observation
from forcepool.collector.params import ProtocolParams
from forcepool.collector.teleop import (
    KEYS,
    Evidence,
    LiftResult,
    LiftStatus,
    TeleopMachine,
    TeleopParams,
    parse_command,
)
from forcepool.collector.trial import STATE_LOG_PERIOD_S, TrialRunner
from forcepool.datasets.catalog import CatalogObject
from forcepool.datasets.pool import Pool, SessionBuilder
from forcepool.datasets.records import Session, SessionStatus, TeleopEvidence, TeleopRecord, Trial
from forcepool.drivers.interfaces import Rig
from forcepool.protocols.errors import ConfigurationError

_log = logging.getLogger(__name__)

SOURCE = "teleop"
KEY_HELP = "o/c open/close 1 mm (O/C 5 mm)  +/- force 0.25 N  u lift  d lower  a accept  q quit"


class TeleopStatus:
    """How a teleop session ended."""

    MEASURED = SessionStatus.MEASURED  # F* accepted with the evidence; session recorded
    ABORTED = SessionStatus.ABORTED  # ended without an F* after at least one lift; session recorded with the lifts
    NOTHING_RECORDED = "nothing_recorded"  # ended before the first lift; no session


# -- operator input ---------------------------------------------------------------------------------------------------


class OperatorInput(Protocol):
    """Where the operator's commands come from. poll never blocks."""

    mode: str  # "keys" or "lines"

    def poll(self, idle: bool) -> list[str]:
        """The command lines available now; the line mode gives one, and only when idle."""
        ...

    @property
    def ended(self) -> bool:
        """Whether the input has ended (end of file) and every command in it was taken."""
        ...

    @property
    def waiting(self) -> bool:
        """Whether the operator is being waited for (nothing to take now, input not ended)."""
        ...

    def close(self) -> None:
        """Restore the terminal, stop reading."""
        ...


class LineInput:
    """One command per line from a stream that is not a terminal (a pipe, a file): a reader thread queues them."""

    mode = "lines"

    def __init__(self, stream: IO[str]) -> None:
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._ended = False
        self._thread = threading.Thread(target=self._read, args=(stream,), name="teleop-input", daemon=True)
        self._thread.start()

    def _read(self, stream: IO[str]) -> None:
        try:
            for line in stream:
                self._queue.put(line.rstrip("\n"))
        except (OSError, ValueError) as error:  # a closed stream
            _log.warning("reading the operator's commands stopped: %s", error)
        self._queue.put(None)

    def poll(self, idle: bool) -> list[str]:
        """The next line, once the last command has finished (idle)."""
        if not idle or self._ended:
            return []
        try:
            line = self._queue.get_nowait()
        except queue.Empty:
            return []
        if line is None:
            self._ended = True
            return []
        return [line]

    @property
    def ended(self) -> bool:
        """End of input reached and taken."""
        return self._ended

    @property
    def waiting(self) -> bool:
        """No line queued and the input still open."""
        return not self._ended and self._queue.empty()

    def close(self) -> None:
        """Nothing to restore (the daemon thread ends with the process or at end of input)."""


class KeyInput:
    """Single keys from a terminal in cbreak mode (no Enter needed, no echo), read with select between steps."""

    mode = "keys"

    def __init__(self, stream: IO[str]) -> None:
        import termios
        import tty

        self._fd = stream.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self._termios = termios

    def poll(self, idle: bool) -> list[str]:
        """Every key pressed since the last call, as command lines (unknown keys are ignored)."""
        commands: list[str] = []
        while select.select([self._fd], [], [], 0)[0]:
            data = os.read(self._fd, 64).decode(errors="ignore")
            if not data:
                break
            commands.extend(KEYS[key] for key in data if key in KEYS)
        return commands

    @property
    def ended(self) -> bool:
        """A terminal does not end: q quits."""
        return False

    @property
    def waiting(self) -> bool:
        """Always waiting for keys."""
        return True

    def close(self) -> None:
        """Restore the terminal's settings. Safe to call twice."""
        if self._saved is not None:
            self._termios.tcsetattr(self._fd, self._termios.TCSADRAIN, self._saved)
            self._saved = None


def operator_input(stream: IO[str] | None = None) -> OperatorInput:
    """Keys when the stream (default: standard input) is a terminal, else one command per line."""
    stream = stream if stream is not None else sys.stdin
    if stream.isatty():
        return KeyInput(stream)
    return LineInput(stream)


# -- display ----------------------------------------------------------------------------------------------------------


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


class TeleopDisplay:
    """The operator's view: a live panel on a terminal (forces per finger, slip, gap, height, target, lifts), or
    one line per message elsewhere."""

    def __init__(self, console: Console, object_id: str, lift_height_mm: float, *, live: bool | None = None) -> None:
        self.console = console
        self.object_id = object_id
        self.lift_height_mm = lift_height_mm
        self.live = console.is_terminal if live is None else live
        self._now = _Now()
        self._live: Live | None = None

    def __enter__(self) -> "TeleopDisplay":
        if self.live:
            self._live = Live(self, console=self.console, refresh_per_second=10, transient=False)
            self._live.__enter__()
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self._live is not None:
            self._live.__exit__(*exc_info)
            self._live = None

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


# -- the session ------------------------------------------------------------------------------------------------------


@dataclass
class TeleopResult:
    """The end of a teleop session: its status (:class:`TeleopStatus`), F* when accepted, the lifts, and where the
    session lies (None when nothing was recorded)."""

    object_id: str
    status: str
    f_star_n: float | None
    reason: str | None
    lifts: list[LiftResult]
    evidence: Evidence | None
    session_dir: Path | None
    fault: str | None = None
    interrupted: bool = False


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
    """The trial runner's device I/O, driving a teleop machine and one log segment per lift."""

    def __init__(
        self,
        rig: Rig,
        obj: CatalogObject,
        params: ProtocolParams,
        teleop: TeleopParams,
        seed: int,
        session: SessionBuilder,
        log_worker: LogWorker,
        interrupt: OperatorInterrupt,
        source: OperatorInput,
        display: TeleopDisplay | None,
        display_every: int,
    ) -> None:
        self.obj = obj
        self.params = params
        self.teleop = teleop
        self.seed = seed
        self.session = session
        self.log_worker = log_worker
        self.source = source
        self.display = display
        self.rig_record = rig.describe()
        self.epoch_ns = time.time_ns() - round(rig.clock.now_s() * 1e9)
        self.trials: list[dict[str, Any]] = []
        self.operator_commands = 0
        self._segment: QueuedTrialLog | None = None
        self._segment_index = 0
        self._segment_start_s = 0.0
        self._segment_wall_s = 0.0
        super().__init__(rig, log=None, display_every=display_every, interrupt=interrupt)  # type: ignore[arg-type]

    # -- segments -----------------------------------------------------------------------------------------------------

    def _open_segment(self) -> None:
        index = len(self.trials) + 1
        session = self.session
        metadata = {
            "protocol": self.params.as_record(),
            "object": self.obj.to_dict(),
            "rig": self.rig_record,
            "trial": {"index": index, "seed": self.seed, "source": SOURCE},
            "teleop": self.teleop.as_record(),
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
        self.trials.append({
            "index": lift.index,
            "status": lift.status.value if lift.status else LiftStatus.ABORTED.value,
            "force_n": lift.force_n if lift.status is LiftStatus.HELD else None,
            "slip_events": lift.slip_events,
            "tightenings": 0,
            "protocol_time_s": round(self.rig.clock.now_s() - self._segment_start_s, 6),
            "wall_time_s": round(time.perf_counter() - self._segment_wall_s, 4),
            "reason": lift.reason,
            "target_force_n": lift.target_force_n,
            "start_force_n": lift.start_force_n,
            "peak_force_n": lift.peak_force_n,
            "slip_at_mm": lift.slip_at_mm,
            "lift_time_s": None if lift.t_lowered_s is None else round(lift.t_lowered_s - lift.t_start_s, 6),
            "image": image.relative_to(session.root).as_posix() if image is not None else None,
            "log": segment.path.relative_to(session.root).as_posix(),
        })

    # -- the loop -----------------------------------------------------------------------------------------------------

    def run_session(self, machine: TeleopMachine) -> bool:
        """Run until the machine is done; returns True when a second Ctrl-C stopped it at once."""
        clock = self.rig.clock
        state_every = max(1, round(STATE_LOG_PERIOD_S / clock.period_s))
        pacer = _Pacer()
        step_index = 0
        quit_sent = False
        self._open_segment()
        while not machine.done:
            try:
                if self.interrupt is not None and self.interrupt.requested and not quit_sent:
                    quit_sent = True
                    machine.request_quit(self.interrupt.reason)
                if self.log is not None and self.log.failure is not None and not quit_sent:
                    quit_sent = True
                    machine.request_quit(f"the trial log writer failed: {self.log.failure}")
                clock.tick()
                obs = self._observe()
                log = self.log
                log.tactile(clock.now_s(), obs.t_s, obs.finger_forces_n, obs.slip)
                if step_index % state_every == 0:
                    log.gripper_state(obs.t_s, obs.gap_mm, machine.gap_command_mm)
                    log.arm_state(obs.t_s, obs.height_mm)
                for text in self.source.poll(machine.idle):
                    self._operator(machine, text, obs)
                if self.source.ended and machine.idle and not quit_sent:
                    quit_sent = True
                    machine.request_quit("the operator's input ended without an accepted F*")
                for command in machine.step(obs):
                    self._execute(command, obs.t_s)
                self._drain(machine, obs)
                if self.display is not None and step_index % self.display_every == 0:
                    self.display.step(obs, machine)
                if step_index % 10 == 0:
                    pacer.pace(clock.now_s(), self.source.mode == "keys" or (machine.idle and self.source.waiting))
                step_index += 1
            except KeyboardInterrupt:
                if quit_sent:
                    _log.warning("interrupted again: stopping the arm and opening the gripper now")
                    self._emergency_release()
                    machine.request_quit("stopped at once by a second interrupt")
                    self._drain(machine, self._last or Observation(clock.now_s(), (0.0, 0.0), False, 0.0, 0.0))
                    for lift in machine.lifts:
                        if lift.status is None:
                            lift.status = LiftStatus.ABORTED
                            lift.reason = "stopped at once by a second interrupt"
                    if machine.current_lift is not None:
                        self.close_segment(machine.current_lift)
                    return True
                quit_sent = True
                machine.request_quit("interrupted by the operator (Ctrl-C)")
        self._drain(machine, self._last or Observation(clock.now_s(), (0.0, 0.0), False, 0.0, 0.0))
        return False

    def _operator(self, machine: TeleopMachine, text: str, obs: Observation) -> None:
        self.operator_commands += 1
        try:
            op = parse_command(text)
        except ConfigurationError as error:
            self.log.event(obs.t_s, "operator", f"{text.strip()}: refused: {error}", command=text.strip(), ok=False)
            if self.display is not None:
                self.display.message(f"> {text.strip()}: refused: {error}", obs.t_s)
            return
        if op is None:
            return
        if self.display is not None and self.source.mode == "lines":
            self.display.message(f"> {op}", obs.t_s)
        machine.command(op)

    def _drain(self, machine: TeleopMachine, obs: Observation) -> None:
        for event in machine.drain_events():
            self.log.event(event.t_s, event.kind, event.text, **event.fields)
        for message in machine.drain_messages():
            if self.display is not None:
                self.display.message(message, obs.t_s)
        for lift in machine.drain_finished_lifts():
            self.close_segment(lift)
            if not machine.done:
                self._open_segment()

    def finish(self) -> None:
        """Close the open segment (the tail after the last lift, which is not kept)."""
        self.close_segment(None)


def _discard(session: SessionBuilder, pool_existed: bool) -> None:
    """Remove a session that recorded nothing, and the staging folder and pool root if this made them."""
    shutil.rmtree(session.staging_dir, ignore_errors=True)
    if pool_existed:
        return
    for folder in (session.staging_dir.parent, session.pool.root):
        try:
            folder.rmdir()  # only when empty
        except OSError:
            break


def run_teleop(
    rig: Rig,
    obj: CatalogObject,
    params: ProtocolParams,
    pool: Pool,
    *,
    source: OperatorInput,
    seed: int = 0,
    note: str = "",
    teleop: TeleopParams | None = None,
    display: TeleopDisplay | None = None,
    display_every: int = 25,
) -> TeleopResult:
    """Run one teleop session of obj on rig and record it in pool (see the module docstring for what is kept).

    A first Ctrl-C ends the session in order (lower, open) and records it; a second stops the arm and opens the
    gripper at once. Either way the lifts so far are recorded, and KeyboardInterrupt is re-raised afterwards. Any
    other error stops the arm and opens the gripper at once, records the lifts so far, and is re-raised.
    """
    teleop = teleop or TeleopParams(force_step_n=params.round_step_n, min_force_n=params.start_force_n)
    machine = TeleopMachine(params, teleop, open_gap_mm=rig.gripper.open_gap_mm, min_gap_mm=rig.gripper.min_gap_mm)
    started_at = utc_now()
    pool_existed = pool.root.exists()
    session = pool.begin_session(obj.id)
    interrupt_hard = False
    loop: _TeleopLoop | None = None
    released = False
    try:
        with LogWorker() as log_worker, OperatorInterrupt() as interrupt:
            try:
                rig.prepare_trial(physical_object(obj))
                loop = _TeleopLoop(
                    rig, obj, params, teleop, seed, session, log_worker, interrupt, source, display, display_every
                )
                interrupt_hard = loop.run_session(machine)
                loop.finish()
            except BaseException as error:
                released = True
                _release_after_error(rig, machine, loop, error)
                raise
            interrupted = interrupt.requested or interrupt_hard
    except BaseException as error:
        if not released:  # the log writer or the interrupt handler failed to start or stop
            _emergency_release(rig)
        _record_after_error(obj, params, teleop, seed, note, started_at, machine, loop, session, source, error)
        raise
    accepted = machine.accepted
    reason = None if accepted else (machine.end_reason or "ended without an accepted F*")
    if not loop.trials:
        _discard(session, pool_existed)
        result = TeleopResult(obj.id, TeleopStatus.NOTHING_RECORDED, None, reason, machine.lifts, None, None,
                              machine.fault, interrupted)
    else:
        status = TeleopStatus.MEASURED if accepted else TeleopStatus.ABORTED
        record = _session_record(obj, params, teleop, seed, note, started_at, machine, loop, source, status, reason)
        session_dir = session.commit(record)
        result = TeleopResult(obj.id, status, accepted.f_star_n if accepted else None, reason, machine.lifts,
                              accepted, session_dir, machine.fault, interrupted)
    if interrupted:
        raise KeyboardInterrupt
    return result


def _session_record(
    obj: CatalogObject,
    params: ProtocolParams,
    teleop: TeleopParams,
    seed: int,
    note: str,
    started_at: str,
    machine: TeleopMachine,
    loop: _TeleopLoop,
    source: OperatorInput,
    status: str,
    reason: str | None,
) -> Session:
    """The session record of the lifts loop has recorded (F* and the evidence from the machine's accept)."""
    accepted = machine.accepted if status == TeleopStatus.MEASURED else None
    roles = {}
    if accepted is not None:
        if accepted.held is not None:
            roles[accepted.held.index] = "held_at_f_star"
        if accepted.failed is not None:
            roles[accepted.failed.index] = "failed_below_f_star"
    where = f"the teleop session of {obj.id!r}"
    trials = [Trial.of(where, **trial, evidence=roles.get(trial["index"])) for trial in loop.trials]
    evidence = None if accepted is None else TeleopEvidence.of(
        where, held_trial=accepted.held.index if accepted.held else None,
        failed_trial=accepted.failed.index if accepted.failed else None, text=accepted.reason)
    return Session.of(
        where, object=obj.to_dict(), protocol=params.as_record(), rig=loop.rig_record, seed=seed,
        started_at=started_at, ended_at=utc_now(), source=SOURCE, status=status,
        f_star_n=accepted.f_star_n if accepted else None, failure_reason=reason, note=note, trials=trials,
        teleop=TeleopRecord.of(
            where, evidence=evidence,
            rule="F* accepted only after a lift at F* held without slip and a lift at F* - "
                 f"{teleop.force_step_n:g} N slipped or dropped, or F* is the {teleop.min_force_n:g} N minimum",
            input=source.mode, operator_commands=loop.operator_commands, params=teleop.as_record(),
            fault=machine.fault,
        ),
    )


def _emergency_release(rig: Rig) -> None:
    """Stop the arm and open the gripper now, trying each even when the other fails."""
    for action in (rig.arm.stop, lambda: rig.gripper.command_gap(rig.gripper.open_gap_mm)):
        try:
            action()
        except Exception as error:  # noqa: BLE001 - keep trying the rest of the safe stop
            _log.error("emergency release step failed: %s", error)


def _release_after_error(rig: Rig, machine: TeleopMachine, loop: _TeleopLoop | None, error: BaseException) -> None:
    """After an error in the session: the safe stop at once, then finish the log of the lift in progress (kept as
    aborted) or drop the tail's, as far as the log writer still can."""
    _log.error("the teleop session ended on an error (%s: %s): stopping the arm and opening the gripper",
               type(error).__name__, error)
    _emergency_release(rig)
    if loop is None:
        return
    lift = machine.current_lift
    try:
        if lift is not None:
            if lift.status is None:
                lift.status = LiftStatus.ABORTED
                lift.reason = f"the session ended on an error: {type(error).__name__}: {error}"
            loop.close_segment(lift)
        else:
            loop.finish()
    except Exception as close_error:  # noqa: BLE001 - the original error is the one to raise
        what = f"lift {lift.index}" if lift is not None else "the tail after the last lift"
        _log.error("the log of %s could not be finished: %s", what, close_error)


def _record_after_error(
    obj: CatalogObject,
    params: ProtocolParams,
    teleop: TeleopParams,
    seed: int,
    note: str,
    started_at: str,
    machine: TeleopMachine,
    loop: _TeleopLoop | None,
    session: SessionBuilder,
    source: OperatorInput,
    error: BaseException,
) -> None:
    """Record the lifts finished before error as an aborted session, or log clearly that nothing was recorded."""
    staging = session.staging_dir
    if loop is None or not loop.trials:
        _log.error("nothing was recorded for %s (no lift was finished); the session's files stay in %s", obj.id,
                   staging)
        return
    reason = f"ended on an error: {type(error).__name__}: {error}"
    record = _session_record(obj, params, teleop, seed, note, started_at, machine, loop, source,
                             TeleopStatus.ABORTED, reason)
    try:
        session_dir = session.commit(record)
    except Exception as commit_error:  # noqa: BLE001 - the original error is the one to raise
        _log.error("nothing was recorded for %s: the session of %d lift(s) could not be committed (%s); its files "
                   "stay in %s", obj.id, len(loop.trials), commit_error, staging)
        return
    _log.error("recorded the %d lift(s) of %s so far as an aborted session in %s (staged in %s)", len(loop.trials),
               obj.id, session_dir, staging)
