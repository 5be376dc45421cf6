"""A pseudo-terminal pair for an emulated serial device: the emulator holds the master end, drivers open the slave.

The slave path (``/dev/pts/N``) is what a driver or a vendor tool opens as its serial port. Optionally a symbolic
link to it is made at a path of the user's choosing (``collect emulate gripper --link /tmp/ttyDXL``) and removed on
close. Both ends are in raw mode, so no byte is translated, echoed or buffered by line discipline.
"""

from __future__ import annotations

import logging
import os
import select
import threading
import tty
from pathlib import Path
from typing import Any, Callable, Protocol

from forcepool.protocols.errors import ConfigurationError, DeviceError

_log = logging.getLogger(__name__)


class ServingEmulator(Protocol):
    """What serve_until_stopped needs of an emulator: its counters."""

    def stats(self) -> dict[str, int]:
        """Counters of what it served."""


def serve_until_stopped(
    emulator: ServingEmulator, stop_event: threading.Event | None, on_ready: Callable[[Any], None] | None
) -> dict[str, int]:
    """Keep a started emulator serving until Ctrl-C or ``stop_event`` is set; returns its stats.

    ``on_ready(emulator)`` is called first (to print the port, say). The caller closes the emulator (and with it
    the link), typically by a ``with`` block around this call.
    """
    stop = stop_event or threading.Event()
    if on_ready is not None:
        on_ready(emulator)
    try:
        while not stop.wait(0.2):
            pass
    except KeyboardInterrupt:
        _log.info("emulator stopped by Ctrl-C")
    return emulator.stats()


class PseudoTerminal:
    """A raw pseudo-terminal pair; :attr:`port` is the path a driver opens."""

    def __init__(self, link: str | os.PathLike[str] | None = None) -> None:
        """Open the pair; with ``link``, also make a symbolic link to the slave there (an existing link is replaced,
        any other existing file is a ConfigurationError)."""
        self.master_fd, self._slave_fd = os.openpty()
        tty.setraw(self.master_fd)
        tty.setraw(self._slave_fd)
        self.port = os.ttyname(self._slave_fd)
        self.link: Path | None = None
        if link is not None:
            path = Path(link)
            if path.is_symlink():
                path.unlink()
            elif path.exists():
                self.close()
                raise ConfigurationError(f"{path} exists and is not a link; choose another --link path")
            path.symlink_to(self.port)
            self.link = path
        self._closed = False

    def read(self, max_bytes: int = 4096, timeout_s: float = 0.05) -> bytes:
        """Bytes the driver wrote, waiting up to ``timeout_s`` for the first; b"" when none came."""
        ready, _, _ = select.select([self.master_fd], [], [], timeout_s)
        if not ready:
            return b""
        try:
            return os.read(self.master_fd, max_bytes)
        except OSError as error:  # EIO: no process has the slave open right now; nothing to read
            _log.debug("pty read: %s", error)
            return b""

    def write(self, data: bytes) -> None:
        """Send ``data`` to the driver (all of it)."""
        view = memoryview(data)
        while view:
            try:
                written = os.write(self.master_fd, view)
            except BlockingIOError:
                select.select([], [self.master_fd], [], 0.05)
                continue
            except OSError as error:
                raise DeviceError(f"pseudo-terminal {self.port}: write failed: {error}") from error
            view = view[written:]

    def close(self) -> None:
        """Close both ends and remove the link. Safe to call twice."""
        if getattr(self, "_closed", False):
            return
        self._closed = True
        for fd in (self.master_fd, self._slave_fd):
            try:
                os.close(fd)
            except OSError as error:
                _log.debug("closing pty fd %d: %s", fd, error)
        if self.link is not None and self.link.is_symlink():
            self.link.unlink()

    def __enter__(self) -> "PseudoTerminal":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
