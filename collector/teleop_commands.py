"""The teleop operator's commands, typed: one small frozen dataclass per command, and the parser of a command line.

Each command prints as the line that gives it (``str(SetForce(2.5))`` is ``force 2.5``), so that the log's
operator events read the same whether the command came from a script's line or a terminal's key
(forcepool.collector.teleop_input maps the keys to these commands)::

    open [MM]        open by MM (default: the fine step, 1 mm); manual gap control
    close [MM]       close by MM (default 1 mm, at most max_close_step_mm); manual gap control
    force N|+|-      hold the grasp force at N newtons, or 0.25 N more / less than the current target
    lift             lift 50 mm at 5 mm/s (once the force has settled at the target)
    lower            lower to the grasp pose
    accept [N]       accept F* (default: the lowest force the evidence supports); refused without the evidence
    wait S           do nothing for S seconds of rig time (scripts)
    quit             end without an F* (lowers and opens first)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar, Union

from forcepool.protocols.errors import ConfigurationError


@dataclass(frozen=True)
class _Command:
    """What every command shares: its word, and the argument it prints with (None: none)."""

    word: ClassVar[str]

    def argument(self) -> float | str | None:
        """The argument the command line names: the command's one field, if it has one (None: not given)."""
        values = [getattr(self, f.name) for f in dataclasses.fields(self)]
        return values[0] if values else None

    def __str__(self) -> str:
        value = self.argument()
        if value is None:
            return self.word
        return f"{self.word} {value:g}" if isinstance(value, float) else f"{self.word} {value}"


@dataclass(frozen=True)
class _GapMove(_Command):
    """A manual gap move by step_mm (None: the fine step)."""

    step_mm: float | None = None


@dataclass(frozen=True)
class OpenGap(_GapMove):
    """Open by step_mm (None: the fine step); manual gap control."""

    word: ClassVar[str] = "open"


@dataclass(frozen=True)
class CloseGap(_GapMove):
    """Close by step_mm (None: the fine step; at most max_close_step_mm); manual gap control."""

    word: ClassVar[str] = "close"


@dataclass(frozen=True)
class SetForce(_Command):
    """Hold the grasp force at force_n (N)."""

    word: ClassVar[str] = "force"
    force_n: float


@dataclass(frozen=True)
class StepForce(_Command):
    """Hold the grasp force one force step (0.25 N) above the current target (up), or below it."""

    word: ClassVar[str] = "force"
    up: bool

    def argument(self) -> str:
        return "+" if self.up else "-"


@dataclass(frozen=True)
class Lift(_Command):
    """Lift once the force has settled at the target."""

    word: ClassVar[str] = "lift"


@dataclass(frozen=True)
class Lower(_Command):
    """Lower to the grasp pose (or cancel a lift that waits for the force to settle)."""

    word: ClassVar[str] = "lower"


@dataclass(frozen=True)
class Accept(_Command):
    """Accept F* = f_star_n (N; None: the lowest force the evidence supports)."""

    word: ClassVar[str] = "accept"
    f_star_n: float | None = None


@dataclass(frozen=True)
class Wait(_Command):
    """Do nothing for duration_s seconds of rig time (scripts)."""

    word: ClassVar[str] = "wait"
    duration_s: float


@dataclass(frozen=True)
class Quit(_Command):
    """End without an F* (lowers and opens first)."""

    word: ClassVar[str] = "quit"


OperatorCommand = Union[OpenGap, CloseGap, SetForce, StepForce, Lift, Lower, Accept, Wait, Quit]

#: The command words, in the order the help lists them.
COMMAND_WORDS = ("open", "close", "force", "lift", "lower", "accept", "wait", "quit")

# The commands that take an optional positive number, and those that take nothing.
_OPTIONAL_NUMBER: dict[str, type[OpenGap] | type[CloseGap] | type[Accept]] = {
    "open": OpenGap, "close": CloseGap, "accept": Accept,
}
_BARE: dict[str, type[Lift] | type[Lower] | type[Quit]] = {"lift": Lift, "lower": Lower, "quit": Quit}


def parse_command(text: str) -> OperatorCommand | None:
    """Parse one command line (``force 2.5``, ``force +``, ``lift``, ``wait 0.5``, ...).

    Returns None for a blank line or a comment (``# ...``); raises ConfigurationError for anything else it does not
    understand, naming what it expected.
    """
    line = text.split("#", 1)[0].strip()
    if not line:
        return None
    word, _, rest = line.partition(" ")
    word = word.lower()
    rest = rest.strip()
    if word not in COMMAND_WORDS:
        raise ConfigurationError(f"unknown command {word!r}; commands: {', '.join(COMMAND_WORDS)}")
    if word == "force":
        if rest in ("+", "-"):
            return StepForce(up=rest == "+")
        force_n = _number(word, rest, required=True)
        assert force_n is not None
        return SetForce(force_n)
    if word == "wait":
        duration_s = _positive(word, rest, required=True)
        assert duration_s is not None
        return Wait(duration_s)
    if word in _OPTIONAL_NUMBER:
        return _OPTIONAL_NUMBER[word](_positive(word, rest, required=False))
    if rest:
        raise ConfigurationError(f"{word} takes no argument, got {rest!r}")
    return _BARE[word]()


def _positive(word: str, text: str, *, required: bool) -> float | None:
    value = _number(word, text, required=required)
    if value is not None and value <= 0:
        raise ConfigurationError(f"{word}: the value must be positive, got {text}")
    return value


def _number(word: str, text: str, *, required: bool) -> float | None:
    if not text:
        if required:
            raise ConfigurationError(f"{word} needs a number" + (" (or + or -)" if word == "force" else ""))
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigurationError(f"{word}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ConfigurationError(f"{word}: {text!r} is not a finite number")
    return value


@dataclass(frozen=True)
class Feedback:
    """The answer to one operator command: whether it was taken, and what to tell the operator."""

    ok: bool
    message: str
