"""Options and helpers shared by the `collect` commands: the common options, the object lookup, and the rule
that picks the force limit (--force-limit-n, else the lower of the rig's and the protocol file's; a protocol file may
lower the rig's limit, never raise it, and --force-limit-n never exceeds a rig file's)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

import typer

from forcepool.drivers.registry import DEFAULT_FORCE_LIMIT_N, DEFAULT_RIG
from forcepool.protocols.errors import ConfigurationError

if TYPE_CHECKING:  # imported where used: `collect pool list` and the other data commands need none of them
    from rich.console import Console

    from forcepool.collector.live_view import LiveAddress
    from forcepool.collector.new_object import NewObject
    from forcepool.collector.params import ProtocolParams
    from forcepool.datasets.catalog import CatalogObject
    from forcepool.drivers.rig_file import RigSpec

CatalogOption = typer.Option(
    None, "--catalog", help="A TOML catalog of your own objects, added to the built-in one (repeatable)."
)
PoolOption = typer.Option(Path("pool"), "--pool", help="The pool directory.")
JsonOption = typer.Option(False, "--json", help="Print one JSON object on stdout and nothing else there.")
RigOption = typer.Option(
    DEFAULT_RIG, "--rig",
    help="The rig: a name (sim, the built-in simulation; emulated, the real drivers against emulated devices) "
    "or the path of a rig file (TOML).",
)
SeedOption = typer.Option(0, "--seed", min=0, help="Seed of the simulated sensor noise (same seed, same result).")
ProtocolOption = typer.Option(
    None, "--protocol", help="A TOML file of protocol parameters (lift_height_mm, lift_speed_mm_s, ...)."
)
ForceLimitOption = typer.Option(
    None, "--force-limit-n",
    help="The grasp force no command may exceed, in newtons (default: the rig file's, else the protocol "
    f"file's, else {DEFAULT_FORCE_LIMIT_N:g}); never above a rig file's own limit.",
)


def lookup_object(files: Optional[list[Path]], object_id: str) -> CatalogObject:
    """The catalog object with this id (built-in catalog plus files); an unknown id is a ConfigurationError."""
    from forcepool.datasets.catalog import load_catalog

    catalog = load_catalog(list(files or []))
    try:
        return catalog.get(object_id)
    except ConfigurationError as error:
        raise ConfigurationError(f"{error} (`collect objects list` shows them all)") from None


def object_markup(obj: CatalogObject | NewObject) -> str:
    """How a command names the object it works on, as rich markup: the id the user typed first, then the name and
    mass ("mustard: mustard bottle (YCB 006), 603 g"; "in no catalog" for an object known only by id and name),
    never the name's parentheses beside ours."""
    from rich.markup import escape

    from forcepool.datasets.catalog import CatalogObject

    known = f"{obj.mass_g:g} g" if isinstance(obj, CatalogObject) else "in no catalog"
    return f"[bold]{escape(obj.id)}[/]: {escape(obj.name)}, {known}"


def resolve_force_limit_n(rig_spec: RigSpec, requested_n: Optional[float], protocol_n: float) -> float:
    """The force limit to run with: --force-limit-n, else the rig file's, else the protocol's; never above the
    rig file's, which is the hardware's own limit."""
    rig_limit_n = rig_spec.force_limit_n
    if requested_n is None:
        return rig_limit_n if rig_limit_n is not None else protocol_n
    if rig_limit_n is not None and requested_n > rig_limit_n:
        raise ConfigurationError(
            f"--force-limit-n {requested_n:g} N exceeds the force limit of rig file {rig_spec.source} "
            f"({rig_limit_n:g} N)"
        )
    return requested_n


def protocol_params(protocol: Optional[Path], rig_spec: RigSpec, force_limit_n: Optional[float]) -> ProtocolParams:
    """The protocol parameters (defaults or a TOML file) with the resolved force limit.

    A protocol file's force_limit_n may lower the rig's limit (its rig file's, else the built-in default of the
    simulated and emulated rigs), never raise it: a file that tries is a ConfigurationError naming it.
    """
    from forcepool.collector.params import ProtocolParams

    params = ProtocolParams.from_toml(protocol) if protocol else ProtocolParams()
    rig_limit_n = rig_spec.force_limit_n if rig_spec.force_limit_n is not None else DEFAULT_FORCE_LIMIT_N
    if protocol and params.force_limit_n > rig_limit_n:
        raise ConfigurationError(
            f"{protocol}: force_limit_n = {params.force_limit_n:g} N is above the rig's force limit "
            f"({rig_limit_n:g} N); a protocol file may lower the limit, never raise it"
        )
    protocol_n = min(params.force_limit_n, rig_limit_n)
    if force_limit_n is None:
        return params.with_overrides(force_limit_n=protocol_n)
    return params.with_overrides(force_limit_n=resolve_force_limit_n(rig_spec, force_limit_n, protocol_n))


def print_json(data: Any) -> None:
    """One JSON document on stdout."""
    sys.stdout.write(json.dumps(data, indent=2, default=str) + "\n")


LiveOption = typer.Option(
    False, "--live", help="Serve the trial's topics to Foxglove while it runs (Open connection, Foxglove WebSocket, "
    "at the URL printed; pip install 'forcepool[live]'). The layout is docs/foxglove-layout.json.",
)
LiveHostOption = typer.Option(
    "127.0.0.1", "--live-host", help="Where --live listens: 127.0.0.1 for this machine, 0.0.0.0 for the network.",
)
LivePortOption = typer.Option(8765, "--live-port", min=0, max=65535, help="The --live port (0: any free one).")


def live_address(live: bool, host: str, port: int) -> LiveAddress | None:
    """The live view's address for --live (None without it), once its package is known to be installed."""
    if not live:
        return None
    from forcepool.collector.live_view import LiveAddress, require_live_view

    require_live_view()
    return LiveAddress(host, port)


def announce_live_view(console: Console, url: str | None) -> None:
    """Tell the user where the live view is served (nothing when there is none)."""
    if url is not None:
        console.print(f"live view: {url} (in Foxglove: Open connection, Foxglove WebSocket)", markup=False,
                      highlight=False)
