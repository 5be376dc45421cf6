"""Suite-wide settings."""

from __future__ import annotations

import os
import signal

from hypothesis import settings

# In CI the property tests run the same examples every time, so a submission never fails on a draw of luck; on a
# developer's machine they explore new examples on every run, where a failure can be looked into.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


def pytest_configure(config: object) -> None:
    """Tests send SIGINT and SIGHUP to the processes they start and check that those stop safely. A suite launched
    with them ignored (under nohup, or as a background job of a script) would hand the ignore down to every child,
    which then never sees the signal: give the children the default dispositions whatever the launch."""
    if signal.getsignal(signal.SIGHUP) is signal.SIG_IGN:
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
