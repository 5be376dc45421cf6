"""forcepool's helper processes (the trial-log worker and the job processes of a catalog run, in the collector; the
simulated camera's render process): plain ``python -m <module> <fd> ...`` children joined to the parent by a
socket pair. Here, below both the simulation and the collector, so that each starts its children one way.

A child runs in a session of its own, so a terminal's Ctrl-C reaches only the control process, whose job it is to
stop the rig in order; and unlike a multiprocessing child it never re-imports the caller's main script.
"""

from __future__ import annotations

import socket
import subprocess
import sys
from multiprocessing.connection import Connection

from forcepool.protocols.errors import ForcepoolError, PoolError

__all__ = ["start_child"]


def start_child(module: str, args: list[str], what: str, send_buffer_bytes: int | None = None,
                error: type[ForcepoolError] = PoolError) -> tuple[subprocess.Popen[bytes], Connection]:
    """Start ``python -m module <fd> *args``; the child reads its end of the pair as ``Connection(int(argv[1]))``.
    ``what`` names the child in the ``error`` (a PoolError unless said) raised when it cannot start;
    ``send_buffer_bytes`` enlarges the parent's send buffer (the kernel caps it)."""
    parent_socket, child_socket = socket.socketpair()
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", module, str(child_socket.fileno()), *args],
            pass_fds=(child_socket.fileno(),), stdin=subprocess.DEVNULL, start_new_session=True,
        )
    except OSError as failure:
        parent_socket.close()
        raise error(f"cannot start {what}: {failure}") from None
    finally:
        child_socket.close()
    if send_buffer_bytes is not None:
        parent_socket.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, send_buffer_bytes)
    return process, Connection(parent_socket.detach())
