"""pybullet, imported without its start-up banner.

pybullet's C extension prints "pybullet build time: ..." on standard error when it is imported, into the middle of
every command's own messages, so the import runs with file descriptor 2 pointed at /dev/null (a failed import still
raises its ImportError as usual).
"""

from __future__ import annotations

import ctypes
import os
import sys
from typing import Any


def _import_quietly() -> Any:
    sys.stderr.flush()
    try:
        saved_fd = os.dup(2)
    except OSError:  # no standard error at all: nothing to protect
        import pybullet

        return pybullet
    devnull_fd = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull_fd, 2)
        import pybullet

        ctypes.CDLL(None).fflush(None)
    finally:
        os.dup2(saved_fd, 2)
        os.close(saved_fd)
        os.close(devnull_fd)
    return pybullet


pb = _import_quietly()
