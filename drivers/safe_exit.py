"""Hardware left safe on every way out of the process but SIGKILL.

A process that holds a gripper with its torque on must turn it off however it ends: a normal exit, an uncaught
exception, and also SIGTERM or SIGHUP (a supervisor stopping it, a closed terminal), whose default action ends the
process at once, without running any cleanup. Each real driver that can hold a force registers itself here while
it is open:

- an ``atexit`` hook shuts every registered device down (torque off), after the ``with`` blocks and ``finally``
  clauses have run their own shutdowns (each shutdown is safe to call twice);
- while any device is registered, SIGTERM and SIGHUP raise SystemExit(128 + signal) in the main thread instead of
  killing the process, so that the unwinding and the hook run. A handler the program installed itself is left
  alone (the collector's own, forcepool.collector.interrupts, stops the trial in order first).

Only SIGKILL (and a power cut) can skip this; the servos' Bus Watchdog (see forcepool.drivers.legato) stops them
moving then, but cannot turn their torque off.
"""

from __future__ import annotations

import atexit
import logging
import signal
import threading
import weakref
from types import FrameType
from typing import Protocol

_log = logging.getLogger(__name__)

#: The signals whose default action would end the process without cleanup.
TERMINATING_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class _ShutsDown(Protocol):
    def shutdown(self) -> None: ...


_open: "weakref.WeakSet[_ShutsDown]" = weakref.WeakSet()
_installed: dict[int, object] = {}
_lock = threading.Lock()


def _exit_on_signal(signum: int, frame: FrameType | None) -> None:
    _log.warning("%s: shutting the devices down before exit", signal.Signals(signum).name)
    raise SystemExit(128 + signum)


def register(device: _ShutsDown) -> None:
    """Shut device down at exit, and let SIGTERM and SIGHUP exit through cleanup while it is open."""
    with _lock:
        _open.add(device)
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in TERMINATING_SIGNALS:
            if sig not in _installed and signal.getsignal(sig) is signal.SIG_DFL:
                _installed[sig] = signal.signal(sig, _exit_on_signal)


def unregister(device: _ShutsDown) -> None:
    """device has shut down; once none is open, the signals' default actions are back."""
    with _lock:
        _open.discard(device)
        if _open or threading.current_thread() is not threading.main_thread():
            return
        for sig, previous in list(_installed.items()):
            if signal.getsignal(sig) is _exit_on_signal:
                signal.signal(sig, previous)  # type: ignore[arg-type]
            del _installed[sig]


def shutdown_all() -> None:
    """Shut every registered device down (the atexit hook); errors are logged, never raised."""
    for device in list(_open):
        try:
            device.shutdown()
        except Exception as error:  # noqa: BLE001 - at exit, keep shutting the others down
            _log.error("shutting %s down at exit failed: %s", type(device).__name__, error)


atexit.register(shutdown_all)
