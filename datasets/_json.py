"""JSON encoding of the values records and logs carry beyond plain Python (numpy scalars and arrays, paths)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any


def json_default(value: Any) -> Any:
    """``default=`` for json.dumps: numpy scalars and arrays as numbers and lists, paths as strings."""
    np = sys.modules.get("numpy")  # a numpy value exists only once numpy is imported: readers need not import it
    if np is not None and isinstance(value, np.generic):
        return value.item()
    if np is not None and isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serializable")
