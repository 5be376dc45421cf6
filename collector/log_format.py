"""How log messages reach the user of `collect`: one line in the CLI's own style (``warning: ...``), like its
``error: ...`` lines, not the logging module's raw format (``WARNING forcepool.collector.interrupts: ...``)."""

from __future__ import annotations

import logging

__all__ = ["CliFormatter", "configure_cli_logging"]


class CliFormatter(logging.Formatter):
    """``<level>: <message>``, the level in lower case; an exception logged with the message adds its one line."""

    def format(self, record: logging.LogRecord) -> str:
        line = f"{record.levelname.lower()}: {record.getMessage()}"
        if record.exc_info and record.exc_info[1] is not None:
            error = record.exc_info[1]
            line += f" ({type(error).__name__}: {error})"
        return line


def configure_cli_logging(level: int = logging.WARNING) -> None:
    """Send the warnings (and worse) of every forcepool module to stderr, one line each in the CLI's style."""
    handler = logging.StreamHandler()
    handler.setFormatter(CliFormatter())
    logging.basicConfig(level=level, handlers=[handler], force=True)
