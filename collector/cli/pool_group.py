"""``collect pool``: the experience pool's commands (list, show, describe, import, pending, check), each imported
only when it runs, so that `pool list` does not wait for the importers' modules."""

from __future__ import annotations

import typer

from forcepool.collector.cli.lazy import LazyCommand, LazyGroup

__all__ = ["pool_app"]


class PoolGroup(LazyGroup):
    """`collect pool`'s subcommands, each imported when it runs (`pool list` does not wait for the importers)."""

    lazy_commands = {
        "list": LazyCommand("forcepool.collector.cli.pool:pool_list"),
        "show": LazyCommand("forcepool.collector.cli.pool:pool_show"),
        "describe": LazyCommand("forcepool.collector.cli.pool_data:describe_command"),
        "import": LazyCommand("forcepool.collector.cli.pool_data:import_command"),
        "pending": LazyCommand("forcepool.collector.cli.teleop:pending_command"),
        "check": LazyCommand("forcepool.collector.cli.pool_data:check_command"),
    }


pool_app = typer.Typer(cls=PoolGroup, help="The experience pool.", no_args_is_help=True)
