"""The base of the live displays (a campaign's, a teleop session's): a panel that rich redraws in place while open."""

from __future__ import annotations

from types import TracebackType
from typing import ClassVar, Self

from rich.console import Console, RenderableType
from rich.live import Live


class LivePanel:
    """Opened as a context manager: while open, and when ``live`` (a terminal), rich redraws the panel (the
    subclass's ``__rich__``) ten times a second. A transient panel is cleared when it closes."""

    transient: ClassVar[bool] = False

    def __init__(self, console: Console, *, live: bool) -> None:
        self.console = console
        self.live = live
        self._live: Live | None = None

    def __enter__(self) -> Self:
        if self.live:
            self._live = Live(self, console=self.console, refresh_per_second=10, transient=self.transient)
            self._live.__enter__()
        return self

    def __rich__(self) -> RenderableType:
        """The panel, as rich draws it."""
        raise NotImplementedError

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        if self._live is not None:
            self._live.__exit__(exc_type, exc, traceback)
            self._live = None
