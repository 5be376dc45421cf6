"""The `collect` command line: one module per command group, each imported only when its command runs.

``collect --help`` lists the commands from :data:`COMMANDS` alone, so it starts without importing the rig, the
simulation, numpy or pandas; ``collect run`` imports ``forcepool.collector.cli.run`` and what it needs, and nothing of
the other commands. The exit codes are in :mod:`forcepool.collector.cli.support`.
"""

from __future__ import annotations

from typing import Optional

import typer

from forcepool.collector.cli.exit_codes import EXIT_CODES_HELP, EXIT_INTERRUPTED
from forcepool.collector.cli.lazy import LazyCommand, LazyGroup
from forcepool.collector.log_format import configure_cli_logging

__all__ = ["COMMANDS", "app", "main"]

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
    "pool": LazyCommand("forcepool.collector.cli.pool_group:pool_app", "The experience pool."),
    "log": LazyCommand("forcepool.collector.cli.analysis:log_app", "The trial logs (MCAP, one per trial)."),
    "emulate": LazyCommand("forcepool.collector.cli.emulate:emulate_app", "Run a device emulator on a "
                           "pseudo-terminal (linked at --link) until Ctrl-C."),
    "calibrate": LazyCommand("forcepool.collector.cli.calibrate:calibrate_app", "Calibrate devices: fit the finger "
                             "force calibration against known loads."),
}


def _print_version(value: bool) -> None:
    """--version: the installed distribution's version, then exit."""
    if value:
        import importlib.metadata  # here, not at the top: `collect --help` does not wait for it

        typer.echo(f"collect (forcepool) {importlib.metadata.version('forcepool')}")
        raise typer.Exit()


class CollectGroup(LazyGroup):
    """The top-level group: :data:`COMMANDS`."""

    lazy_commands = COMMANDS


app = typer.Typer(
    cls=CollectGroup,
    help="Measure minimum grasp forces (F*) and collect them into an experience pool.\n\n" + EXIT_CODES_HELP,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _collect(
    version: Optional[bool] = typer.Option(None, "--version", callback=_print_version, is_eager=True,
                                           help="Show the version and exit."),
) -> None:
    """Measure minimum grasp forces (F*) and collect them into an experience pool."""
    # A callback keeps `collect` a group although no command is registered on the app itself (CollectGroup adds them).


def main() -> None:
    """Entry point of the `collect` console script."""
    configure_cli_logging()
    try:
        app()
    except KeyboardInterrupt:  # before a command's own handling is in place (start-up, imports)
        typer.echo("interrupted", err=True)
        raise SystemExit(EXIT_INTERRUPTED) from None
