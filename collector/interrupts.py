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

_log = logging.getLogger(__name__)


#: The signals that ask for an orderly stop.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class OperatorInterrupt:
    """A context manager that installs the polled handler of STOP_SIGNALS (in the main thread; elsewhere it does
    nothing). :attr:`reason` says which signal asked."""

    def __init__(self) -> None:
        self.requested = False
        self.reason = "interrupted by the operator (Ctrl-C)"
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        if signum != signal.SIGINT:
            self.reason = f"stopped by {signal.Signals(signum).name}"
        _log.warning("%s: finishing in order (stop, lower, open); interrupt again to stop at once", self.reason)

    def __enter__(self) -> "OperatorInterrupt":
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
