"""The words a pool record is made of, defined once: every reader and writer of the pool takes them from here."""

from __future__ import annotations

from enum import StrEnum

__all__ = ["SessionStatus"]


class SessionStatus(StrEnum):
    """How a session ended; stored as its plain value in session.json (a StrEnum is a str, so it compares and
    serialises as one)."""

    #: F* found (by the protocol, by teleoperation, or imported from a published pool).
    MEASURED = "measured"
    #: The automatic protocol failed on the object (force limit, drop, no contact): measure it by hand.
    NEEDS_TELEOP = "needs_teleop"
    #: A device failed: the rig needs a look, then the object is measured again.
    DEVICE_FAULT = "device_fault"
    #: Stopped by the operator (Ctrl-C, a signal, a teleop session quit after a lift).
    ABORTED = "aborted"
