"""Command groups whose commands are imported only when one of them runs: a command is named by where it lives,
so `collect --help` or `collect pool list` does not import the rig, the simulation or pandas for the others."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, ClassVar

import typer
from typer.core import TyperGroup

from forcepool.collector.cli.help_text import reflow, tidy_help

__all__ = ["LazyCommand", "LazyGroup"]


@dataclass(frozen=True)
class LazyCommand:
    """A command by where it lives (``module:attribute``, a function or a typer app) and its one-line help (None:
    the first line of the function's docstring, which costs importing it when the group's help is drawn)."""

    target: str
    help: str | None = None

    def load(self) -> Any:
        """The function or typer app itself (imports its module)."""
        module_name, _, attribute = self.target.partition(":")
        return getattr(importlib.import_module(module_name), attribute)

    def one_line_help(self) -> str:
        """The help line the group's help shows for this command."""
        if self.help is not None:
            return self.help
        target = self.load()
        text = (target.info.help if isinstance(target, typer.Typer) else target.__doc__) or ""
        return text.strip().split("\n\n")[0].replace("\n", " ")


class LazyGroup(TyperGroup):
    """A group that lists :attr:`lazy_commands` without importing them and imports one when it is run. Subclasses
    set lazy_commands."""

    lazy_commands: ClassVar[dict[str, LazyCommand]] = {}

    def list_commands(self, ctx: Any) -> list[str]:
        return list(self.lazy_commands)

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        entry = self.lazy_commands.get(cmd_name)
        if entry is None:
            return None
        target = entry.load()
        if isinstance(target, typer.Typer):  # a command group, even with a single subcommand
            group = typer.main.get_group(target)
            group.name = cmd_name
            return tidy_help(group, ctx)
        single = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
        single.command(cmd_name)(target)
        command = typer.main.get_command(single)
        command.name = cmd_name
        return tidy_help(command, ctx)

    def format_help(self, ctx: Any, formatter: Any) -> None:
        """The group's help, drawn with rich alone: typer's own help renderer imports a markdown parser and
        pygments (0.15 s), which would make `collect --help` wait for them."""
        from rich import box
        from rich.console import Console
        from rich.markup import escape
        from rich.padding import Padding
        from rich.panel import Panel
        from rich.table import Table

        console = Console()
        console.print(f"\n Usage: {ctx.command_path} [OPTIONS] COMMAND [ARGS]...\n")
        for paragraph in reflow(self.help or "").split("\n\n"):  # wrapped with the usage line's indent kept
            console.print(Padding(escape(paragraph), (0, 1, 1, 1)), highlight=False)
        options = [(", ".join(param.opts), getattr(param, "help", None) or "") for param in self.get_params(ctx)
                   if param.param_type_name == "option"]  # --version where the group has it, and --help
        commands = [(name, entry.one_line_help()) for name, entry in self.lazy_commands.items()]
        for title, rows in (("Options", options), ("Commands", commands)):
            grid = Table.grid(padding=(0, 3))
            grid.add_column(style="bold cyan", no_wrap=True)
            grid.add_column()
            for name, text in rows:
                grid.add_row(name, text)
            console.print(Panel(grid, title=title, title_align="left", border_style="dim", box=box.ROUNDED))
