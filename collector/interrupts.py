"""Ctrl-C as a request the control loop polls, not an exception that can land in the middle of a device write.

An exception raised between two bytes of a serial write, or halfway through a message to the log writer, leaves
the other end with half a packet. So while a campaign runs, the first Ctrl-C only sets :attr:`requested`; the loop
sees it at its next step and aborts in order (stop the lift, lower, open). A second Ctrl-C raises
KeyboardInterrupt at once, for an operator who needs everything stopped now.
"""

from __future__ import annotations

import logging
import signal
import threading
from types import FrameType, TracebackType

_log = logging.getLogger(__name__)


class OperatorInterrupt:
    """A context manager that installs the polled Ctrl-C handler (in the main thread; elsewhere it does nothing)."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: object = None
        self._installed = False

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        _log.warning("interrupted: finishing in order (stop, lower, open); press Ctrl-C again to stop at once")

    def __enter__(self) -> "OperatorInterrupt":
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)  # type: ignore[arg-type]
            self._installed = False
