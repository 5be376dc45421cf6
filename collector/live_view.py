"""The live view: the trial log's topics served over a Foxglove WebSocket server while the trial runs.

The server lives in the trial-log worker process (forcepool.collector.log_worker), which already receives every
message the control loop logs: each one is written to the MCAP file and then handed to the server, with the same
topic, schema and bytes. The control loop does no more work with the live view than without it, and a viewer that
is slow or disconnects cannot hold it up. Foxglove opens the stream with "Open connection", "Foxglove WebSocket",
at the URL `collect run --live` prints; the layout in docs/foxglove-layout.json shows the same panels for the live
stream and for any trial log.

Needs the ``foxglove-sdk`` package (``pip install 'forcepool[live]'``), imported only when the live view is asked
for.
"""

from __future__ import annotations

import importlib.util
import logging
from dataclasses import dataclass
from typing import Any

from forcepool.protocols.errors import ConfigurationError

__all__ = ["DEFAULT_LIVE_PORT", "LiveAddress", "LiveServer", "require_live_view"]

_log = logging.getLogger(__name__)

#: Foxglove's own default port for a WebSocket data source.
DEFAULT_LIVE_PORT = 8765


@dataclass(frozen=True)
class LiveAddress:
    """Where the live view listens: a host (127.0.0.1 for this machine only, 0.0.0.0 for the lab's network) and a
    TCP port (0: any free port, the one taken is printed)."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_LIVE_PORT

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"

    @classmethod
    def parse(cls, text: str) -> LiveAddress:
        """``host:port`` as :meth:`__str__` writes it."""
        host, _, port = text.rpartition(":")
        return cls(host, int(port))


def require_live_view() -> None:
    """ConfigurationError naming the extra to install when the foxglove-sdk package is missing."""
    if importlib.util.find_spec("foxglove") is None:
        raise ConfigurationError("--live needs the foxglove-sdk package: pip install 'forcepool[live]'")


class LiveServer:
    """A Foxglove WebSocket server with one channel per trial-log topic (see log_channels)."""

    def __init__(self, address: LiveAddress) -> None:
        import foxglove

        from forcepool.datasets.trial_log import log_channels  # the worker's import: the control process needs none

        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(name="forcepool", host=address.host, port=address.port,
                                                 context=self._context)
        except Exception as error:  # the SDK raises its own RuntimeError-like errors for a taken port
            raise ConfigurationError(f"live view on {address}: cannot serve it: {error}") from None
        self.address = LiveAddress(address.host, self._server.port)
        self._channels: dict[str, Any] = {
            channel.topic: foxglove.Channel(
                channel.topic, message_encoding=channel.message_encoding, context=self._context,
                schema=foxglove.Schema(name=channel.schema_name, encoding=channel.schema_encoding,
                                       data=channel.schema_data))
            for channel in log_channels()}

    @property
    def url(self) -> str:
        """The URL to open in Foxglove."""
        return f"ws://{self.address}"

    def publish(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """Send one logged message to every subscribed viewer (the SDK queues it; this never blocks on them)."""
        self._channels[topic].log(data, log_time=log_time_ns)

    def close(self) -> None:
        """Stop serving; viewers see the connection close."""
        self._server.stop()
