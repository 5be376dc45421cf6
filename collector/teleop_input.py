"""Where a teleop session's operator commands come from: the keys of a terminal, or one command per line.

Input never blocks the control loop. In a terminal (:class:`KeyInput`), keys are read with ``select`` between control
steps, in cbreak mode (no Enter, no echo). From a pipe or a file (:class:`LineInput`), a reader thread queues the
lines and the loop takes the next one only once the last command has finished, so that a script's ``lift`` is judged
before its ``lower`` runs.
"""

from __future__ import annotations

import logging
import os
import queue
import select
import sys
import threading
from typing import IO, Any, Protocol, Sequence

from forcepool.collector.teleop_commands import (
    Accept,
    CloseGap,
    Lift,
    Lower,
    OpenGap,
    OperatorCommand,
    Quit,
    StepForce,
)

_log = logging.getLogger(__name__)

#: Terminal keys and the command each gives.
KEYS: dict[str, OperatorCommand] = {
    "o": OpenGap(),
    "c": CloseGap(),
    "O": OpenGap(5.0),
    "C": CloseGap(5.0),
    "+": StepForce(up=True),
    "=": StepForce(up=True),
    "-": StepForce(up=False),
    "u": Lift(),
    "d": Lower(),
    "a": Accept(),
    "q": Quit(),
}

#: The keys, as the live display and the help list them.
KEY_HELP = "o/c open/close 1 mm (O/C 5 mm)  +/- force 0.25 N  u lift  d lower  a accept  q quit"


class OperatorInput(Protocol):
    """Where the operator's commands come from. poll never blocks."""

    mode: str  # "keys" or "lines"

    def poll(self, idle: bool) -> Sequence[str | OperatorCommand]:
        """What the operator gave since the last call: command lines to parse (the line mode gives one, and only
        when idle), or commands (a terminal's keys)."""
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
        self._saved: list[Any] | None = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self._termios = termios

    def poll(self, idle: bool) -> list[OperatorCommand]:
        """The command of every key pressed since the last call (unknown keys are ignored)."""
        commands: list[OperatorCommand] = []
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
