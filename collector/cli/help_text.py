"""Every `collect` command's help as it should read, made once where the commands are built (see
:class:`forcepool.collector.cli.lazy.LazyGroup`) rather than per flag."""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

__all__ = ["reflow", "tidy_help"]

_LIST_TYPE = re.compile(r"<list\[(\w+)\]>")


def _element_type(display: Callable[..., str | None]) -> Callable[..., str | None]:
    """A repeatable parameter's type as its element's (`<path>`, not `<list[Path]>`): typer shows the annotation."""

    def shown(ctx: Any) -> str | None:
        label = display(ctx=ctx)
        element = _LIST_TYPE.fullmatch(label or "")
        return f"<{element.group(1).lower()}>" if element else label

    return shown


def reflow(text: str) -> str:
    """A help text with each paragraph on one line, so that the terminal's width wraps it, not the source's."""
    return "\n\n".join(" ".join(paragraph.split()) for paragraph in text.strip().split("\n\n"))


def _as_written(text: str) -> str:
    """text escaped for rich, so that it shows as written. rich's escape changes only a '[' or a trailing backslash:
    text with neither is returned as it is, without importing rich (which every command's start would pay)."""
    if "[" not in text and not text.endswith("\\"):
        return text
    from rich.markup import escape

    return escape(text)


def tidy_help(command: Any, ctx: Any) -> Any:
    """A command (and its subcommands) with its help tidied, returned.

    - Each paragraph of a help text is one line, so the terminal's width wraps it, not the source's line breaks
      (which at 80 columns broke sentences mid-line); the text is taken as it is written, not as rich markup (which
      ate "[ray]").
    - A flag shows no value type (it takes no value, so `<bool>` misled: `--json true` is refused), and a repeatable
      option or argument shows its element's (`<path>`, not `<list[Path]>`).

    The command is typer's (whose click may be its own vendored copy), so its parts are told apart by what they
    have, not by click's classes.
    """
    if command.help:
        command.help = _as_written(reflow(command.help))
    for param in command.get_params(ctx):  # with --help, which click makes (and keeps) apart from the others
        if getattr(param, "help", None):
            param.help = _as_written(reflow(param.help))
        if param.param_type_name == "option" and param.metavar is None and param.is_flag:
            param.metavar = ""
        elif (param.multiple or param.nargs != 1) and hasattr(param, "display_type_rich"):
            param.display_type_rich = _element_type(param.display_type_rich)
    for sub in getattr(command, "commands", {}).values():
        tidy_help(sub, ctx)
    return command
