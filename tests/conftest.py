"""Suite-wide settings."""

from __future__ import annotations

import os

from hypothesis import settings

# In CI the property tests run the same examples every time, so a submission never fails on a draw of luck; on a
# developer's machine they explore new examples on every run, where a failure can be looked into.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
