"""Ctrl-C, SIGTERM and SIGHUP as a request the control loop polls, not an exception that can land in the middle of a
device write.

An exception raised between two bytes of a serial write, or halfway through a message to the log writer, leaves
the other end with half a packet. So while a campaign runs, the first of these signals only sets
:attr:`requested`; the loop sees it at its next step and aborts in order (stop the lift, lower, open). A second one
raises KeyboardInterrupt at once, for an operator who needs everything stopped now. SIGTERM (a supervisor, `kill`)
and SIGHUP (a closed terminal) would otherwise end the process at once, the arm up and the grasp held.
"""

from __future__ import annotations

import logging
import signal
import threading
from types import FrameType, TracebackType
from typing import Self

_log = logging.getLogger(__name__)


#: The signals that ask for an orderly stop.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def stop_reason(signum: int) -> str:
    """What a stop signal means, in the words a session records."""
    if signum == signal.SIGINT:
        return "interrupted by the operator (Ctrl-C)"
    return f"stopped by {signal.Signals(signum).name}"


class StopSignalScope:
    """Base of the handlers of STOP_SIGNALS: installed for a ``with`` block (in the main thread; elsewhere nothing
    is installed), the previous handlers restored after it. A subclass says what a signal does in :meth:`handle`;
    :attr:`requested` is set by the first."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, object] = {}

    def handle(self, signum: int) -> None:
        """What one stop signal does (``requested`` is still as it was before this signal)."""
        raise NotImplementedError

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.handle(signum)
        self.requested = True

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)  # type: ignore[arg-type]
        self._previous = {}


class OperatorInterrupt(StopSignalScope):
    """The polled stop of a campaign or a teleop session: the first stop signal sets :attr:`requested` (the loop
    aborts in order), a second raises KeyboardInterrupt at once. :attr:`reason` says which signal asked."""

    def __init__(self) -> None:
        super().__init__()
        self.reason = stop_reason(signal.SIGINT)

    def handle(self, signum: int) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.reason = stop_reason(signum)
        _log.warning("%s: finishing in order (stop, lower, open); interrupt again to stop at once", self.reason)
