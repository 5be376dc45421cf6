"""The `collect` command line: one module per command group, each imported only when its command runs.

``collect --help`` lists the commands from :data:`COMMANDS` alone, so it starts without importing the rig, the
simulation, numpy or pandas; ``collect run`` imports ``forcepool.collector.cli.run`` and what it needs, and nothing of
the other commands. The exit codes are in :mod:`forcepool.collector.cli.support`.
"""

from __future__ import annotations

import importlib
import logging
from dataclasses import dataclass
from typing import Any

import typer
from typer.core import TyperGroup

from forcepool.collector.cli.exit_codes import EXIT_CODES_HELP, EXIT_INTERRUPTED

__all__ = ["COMMANDS", "app", "main"]

@dataclass(frozen=True)
class LazyCommand:
    """A command by where it lives (``module:attribute``, a function or a typer app) and its one-line help."""

    target: str
    help: str


#: Every command, in the order `collect --help` lists them.
COMMANDS: dict[str, LazyCommand] = {
    "run": LazyCommand("forcepool.collector.cli.run:run", "Measure the minimum grasp force F* of one object, several "
                       "or a whole catalog (--all, --jobs), one session each in the pool."),
    "doctor": LazyCommand("forcepool.collector.cli.doctor:doctor", "Check each device of a rig: found or not, model "
                          "and firmware, stream rate, last error, and what to try."),
    "teleop": LazyCommand("forcepool.collector.cli.teleop:teleop_command", "Find an object's F* by hand: an "
                          "interactive session with a live display on the rig."),
    "grasp": LazyCommand("forcepool.collector.cli.grasp:grasp_command", "Check a commanded grasp force on the rig, "
                         "judged against the pool's F* for the object (the paper's test)."),
    "export": LazyCommand("forcepool.collector.cli.pool_data:export_command", "Export the pool for the predictor: "
                          "jsonl, a Hugging Face imagefolder, or the Exp-Force CSV layout."),
    "report": LazyCommand("forcepool.collector.cli.analysis:report_command", "Write the pool's report: PNG figures "
                          "and the table per category as CSV and markdown."),
    "evaluate": LazyCommand("forcepool.collector.cli.analysis:evaluate_command", "Score grasp-force predictions "
                            "against the pool's F*: MAE, RMSE and the paper's Appropriate, Overestimate and "
                            "Insufficient shares."),
    "predict": LazyCommand("forcepool.collector.cli.analysis:predict_command", "Predict an object's minimum grip "
                           "force from one image with Exp-Force: retrieved experiences and a vision-language model."),
    "objects": LazyCommand("forcepool.collector.cli.objects:objects_app", "The object catalog."),
    "pool": LazyCommand("forcepool.collector.cli.pool:pool_app", "The experience pool."),
    "log": LazyCommand("forcepool.collector.cli.analysis:log_app", "The trial logs (MCAP, one per trial)."),
    "emulate": LazyCommand("forcepool.collector.cli.emulate:emulate_app", "Run a device emulator on a "
                           "pseudo-terminal (linked at --link) until Ctrl-C."),
    "calibrate": LazyCommand("forcepool.collector.cli.calibrate:calibrate_app", "Calibrate devices: fit the finger "
                             "force calibration against known loads."),
}


class LazyGroup(TyperGroup):
    """The top-level group: lists :data:`COMMANDS` without importing them, imports one when it is run."""

    def list_commands(self, ctx: Any) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        entry = COMMANDS.get(cmd_name)
        if entry is None:
            return None
        module_name, _, attribute = entry.target.partition(":")
        target = getattr(importlib.import_module(module_name), attribute)
        if isinstance(target, typer.Typer):  # a command group, even with a single subcommand
            group = typer.main.get_group(target)
            group.name = cmd_name
            return group
        single = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
        single.command(cmd_name)(target)
        command = typer.main.get_command(single)
        command.name = cmd_name
        return command

    def format_help(self, ctx: Any, formatter: Any) -> None:
        """The top-level help, drawn with rich alone: typer's own help renderer imports a markdown parser and
        pygments (0.15 s), which would make `collect --help` wait for them."""
        from rich import box
        from rich.console import Console
        from rich.panel import Panel
        from rich.table import Table

        console = Console()
        console.print(f"\n Usage: {ctx.command_path} [OPTIONS] COMMAND [ARGS]...\n")
        console.print(f" {self.help}\n", highlight=False)
        for title, rows in (("Options", [("--help", "Show this message and exit.")]),
                            ("Commands", [(name, entry.help) for name, entry in COMMANDS.items()])):
            grid = Table.grid(padding=(0, 3))
            grid.add_column(style="bold cyan", no_wrap=True)
            grid.add_column()
            for name, text in rows:
                grid.add_row(name, text)
            console.print(Panel(grid, title=title, title_align="left", border_style="dim", box=box.ROUNDED))


app = typer.Typer(
    cls=LazyGroup,
    help="Measure minimum grasp forces (F*) and collect them into an experience pool. " + EXIT_CODES_HELP,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _collect() -> None:
    """Measure minimum grasp forces (F*) and collect them into an experience pool."""
    # A callback keeps `collect` a group although no command is registered on the app itself (LazyGroup adds them).


def main() -> None:
    """Entry point of the `collect` console script."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        app()
    except KeyboardInterrupt:  # before a command's own handling is in place (start-up, imports)
        typer.echo("interrupted", err=True)
        raise SystemExit(EXIT_INTERRUPTED) from None
