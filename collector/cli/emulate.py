"""`collect emulate gripper|fingers --link PATH`: run one device emulator as a process, for your own tools.

The emulator speaks the device's real wire protocol on a pseudo-terminal and puts a symbolic link to it at PATH, so
the vendor's Dynamixel SDK, the Dynamixel Wizard, a serial terminal or a rig file (``port = "PATH"``) can open it
as if it were the device. It runs until Ctrl-C (or SIGTERM) and removes the link when it stops.
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Any, Callable

import typer

from forcepool.collector.cli.support import err_console, exits_cleanly
from forcepool.protocols.errors import ConfigurationError

emulate_app = typer.Typer(
    help="Run a device emulator on a pseudo-terminal (linked at --link) until Ctrl-C.", no_args_is_help=True
)

_err = err_console

LinkOption = typer.Option(..., "--link", help="Where to put the link to the emulator's pseudo-terminal.")


def _parse_ids(text: str) -> tuple[int, ...]:
    try:
        ids = tuple(int(part) for part in text.split(","))
    except ValueError as error:
        raise ConfigurationError(f"--ids must be comma-separated servo IDs, got {text!r}") from error
    if not ids or len(set(ids)) != len(ids) or not all(0 <= i <= 252 for i in ids):
        raise ConfigurationError(f"--ids must be distinct servo IDs within 0..252, got {text!r}")
    return ids


def _serve_until_stopped(serve: Callable[..., dict[str, int]], **kwargs: Any) -> dict[str, int]:
    """Run ``serve`` until Ctrl-C or SIGTERM, which set its stop event (at any instant, start-up included), so the
    emulator always closes and removes its link, and stopping it is a success (exit 0)."""
    stop = threading.Event()
    stoppers = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in stoppers}
    try:
        return serve(stop_event=stop, **kwargs)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _ready(what: str, link: Path) -> Callable[[Any], None]:
    def announce(emulator: Any) -> None:
        _err.print(f"{what} on {emulator.port}, linked at {link}; Ctrl-C stops it", markup=False, highlight=False)

    return announce


@emulate_app.command("gripper")
@exits_cleanly
def emulate_gripper(
    link: Path = LinkOption,
    ids: str = typer.Option("1,2", "--ids", help="The servo IDs on the bus, comma-separated (LEGATO: 1,2)."),
) -> None:
    """Emulate the LEGATO gripper's bus: XM430-W350 servos answering Dynamixel Protocol 2.0.

    The servos move toward their goal positions at their profile velocity (no load). The vendor SDK pings and
    reads them: PortHandler(PATH), PacketHandler(2.0).
    """
    from forcepool.sim.dynamixel_emulator import serve_gripper_emulator

    servo_ids = _parse_ids(ids)
    stats = _serve_until_stopped(
        serve_gripper_emulator, link=str(link), servo_ids=servo_ids,
        on_ready=_ready(f"emulated XM430-W350 servos (IDs {', '.join(map(str, servo_ids))})", link),
    )
    _err.print(f"stopped; {stats}", markup=False, highlight=False)


@emulate_app.command("fingers")
@exits_cleanly
def emulate_fingers(
    link: Path = LinkOption,
    rate_hz: float = typer.Option(2000.0, "--rate-hz", min=1.0, help="Lines per second (the FORTE board: 2000)."),
    force_n: float = typer.Option(0.0, "--force-n", min=0.0, help="A constant load on each finger, in N."),
    slipping: bool = typer.Option(False, "--slipping", help="Add the vibration of a slipping object."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the channel noise."),
) -> None:
    """Emulate the FORTE fingers' board: six pressure channels as `T1:<v>,...,T6:<v>` lines at 2 kHz."""
    from forcepool.sim.forte_emulator import serve_fingers_emulator

    stats = _serve_until_stopped(
        serve_fingers_emulator, link=str(link), seed=seed, rate_hz=rate_hz, forces_n=(force_n, force_n),
        slipping=slipping, on_ready=_ready(f"emulated FORTE board ({rate_hz:g} lines/s)", link),
    )
    _err.print(f"stopped; {stats}", markup=False, highlight=False)
