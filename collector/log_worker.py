"""Trial logs written by a child process, so the control loop never waits on encoding, compression or the disk.

A 500 Hz loop has 2 ms a step. Writing MCAP in the loop costs about 10 us a message, and every 1 MB chunk is
zstd-compressed inside one ``add_message`` call, a pause of several milliseconds. Here the loop only appends each
call to a batch; full batches go down a socket to a worker process that owns the
:class:`~forcepool.datasets.trial_log.TrialLogWriter` and also writes the pre-grasp image file. Closing a trial's
log waits until the worker has finished the file, so a session is committed only with complete logs.

The worker runs in a session of its own, so Ctrl-C at the terminal reaches only the control loop, whose job it is to
handle it; if the control process dies, the worker finishes the open file before it exits, so a log is never left
unreadable.
"""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
from multiprocessing.connection import Connection
from pathlib import Path
from types import TracebackType
from typing import Any, Mapping

import numpy as np

from forcepool.collector.live_view import LiveAddress
from forcepool.drivers.child_process import start_child
from forcepool.protocols.errors import ConfigurationError, PoolError

_log = logging.getLogger(__name__)

# Calls per batch sent to the worker: large enough that pickling is a fraction of a microsecond a call.
BATCH_CALLS = 256
_OPEN, _CLOSE = "_open", "_close"
SEND_BUFFER_BYTES = 4 << 20
# Finishing a log (the last chunk, the summary) takes milliseconds; this long means the worker is stuck.
CLOSE_TIMEOUT_S = 60.0
# The worker's messages back: a write failure as soon as it happens (a full disk), and the answer to a close;
# with the live view, first its URL or why it could not start.
_FAILED, _CLOSED = "failed", "closed"
_LIVE, _LIVE_FAILED = "live", "live_failed"
# Starting the live view (importing the SDK, binding the port) takes well under a second; this long means stuck.
LIVE_START_TIMEOUT_S = 60.0


def _serve(conn: Connection, live: LiveAddress | None = None) -> None:
    """The worker's loop: apply batches of calls to the open writer; answer each close with its error or None.
    With ``live``, first start the live view there and answer with its URL (or why it could not start)."""
    from forcepool.datasets.trial_log import MessageTee, TrialLogWriter

    tee: MessageTee | None = None
    if live is not None:
        from forcepool.collector.live_view import LiveServer

        try:
            server = LiveServer(live)
        except Exception as error:  # noqa: BLE001 - the control process reports it and stops
            conn.send((_LIVE_FAILED, str(error)))
            return
        conn.send((_LIVE, server.url))
        tee = server.publish
    writer: TrialLogWriter | None = None
    image_path: Path | None = None
    failure: str | None = None
    while True:
        try:
            batch = conn.recv()
        except (EOFError, OSError):
            if writer is not None:  # the control process is gone: leave a finished, readable file
                writer.close()
            return
        for name, args in batch:
            try:
                if name == _OPEN:
                    failure = None
                    log_path, epoch_ns, metadata, image_path = args
                    writer = TrialLogWriter(log_path, epoch_ns, metadata, tee=tee)
                elif name == _CLOSE:
                    if writer is not None:
                        writer.close()
                    conn.send((_CLOSED, failure))
                    writer, failure = None, None
                elif writer is not None and failure is None:
                    if name == "event":
                        t_s, kind, text, fields = args
                        writer.event(t_s, kind, text, **fields)
                    elif name == "pregrasp_image":
                        png = writer.pregrasp_image(*args)
                        if image_path is not None:
                            image_path.write_bytes(png)
                    else:
                        getattr(writer, name)(*args)
            except Exception as error:  # noqa: BLE001 - reported to the control process at once and at close
                if failure is None:
                    failure = f"{type(error).__name__}: {error}"
                    _log.error("trial log writer failed: %s", failure)
                    try:
                        conn.send((_FAILED, failure))
                    except OSError:
                        return


class LogWorker:
    """One worker process for the trial logs of a campaign. A context manager; leaving it stops the worker.

    The worker is a child process of forcepool.drivers.child_process, talking over a socket pair.
    """

    def __init__(self, live: LiveAddress | None = None) -> None:
        """Start the worker; with ``live``, it also serves the live view there (see forcepool.collector.live_view)
        and :attr:`live_url` is its URL. ConfigurationError when the live view cannot start (a taken port)."""
        # Room in the send buffer for the first seconds of messages while the worker is still importing.
        self._process, self._conn = start_child(__name__, [] if live is None else ["--live", str(live)],
                                                "the trial log writer process", SEND_BUFFER_BYTES)
        #: The worker's messages received but not yet handled (see _FAILED and _CLOSED).
        self._inbox: list[tuple[str, str | None]] = []
        #: The live view's URL, when the worker serves one.
        self.live_url: str | None = None
        if live is not None:
            self.live_url = self._wait_for_live_view(live)

    def _wait_for_live_view(self, live: LiveAddress) -> str:
        try:
            answer = self._conn.recv() if self._conn.poll(LIVE_START_TIMEOUT_S) else None
        except (EOFError, OSError):
            answer = None
        if answer is None or answer[0] != _LIVE:
            self.shutdown()
            raise ConfigurationError(str(answer[1]) if answer is not None
                                     else f"live view on {live}: the trial log writer process did not start it")
        return str(answer[1])

    @property
    def pid(self) -> int | None:
        """The worker's process id."""
        return self._process.pid

    def open(
        self,
        path: Path,
        epoch_ns: int,
        metadata: Mapping[str, Mapping[str, Any]],
        image_path: Path | None = None,
    ) -> "QueuedTrialLog":
        """Start a trial's log at path (see TrialLogWriter for epoch_ns and metadata).

        With image_path, the pre-grasp image is also kept there as a PNG file (the same bytes as in the log).
        """
        opening = (Path(path), epoch_ns, dict(metadata), Path(image_path) if image_path else None)
        return QueuedTrialLog(self, Path(path), [(_OPEN, opening)])

    def send(self, batch: list[tuple[str, tuple[Any, ...]]]) -> None:
        """Hand a batch of calls to the worker; a write failure it has reported since is raised as a PoolError."""
        try:
            self._conn.send(batch)
            while self._conn.poll():
                self._inbox.append(self._conn.recv())
        except (BrokenPipeError, EOFError, OSError) as error:
            raise PoolError(f"the trial log writer process has stopped ({error})") from None
        for kind, text in self._inbox:
            if kind == _FAILED:
                self._inbox.remove((kind, text))
                raise PoolError(f"writing the trial log failed: {text}")

    def wait_closed(self, path: Path) -> None:
        """Wait until the worker has finished the log at path; raises PoolError if writing it failed."""
        try:
            while True:  # a write failure reported earlier may come before the close's answer
                if not self._inbox:
                    if not self._conn.poll(CLOSE_TIMEOUT_S):
                        raise PoolError(
                            f"{path}: the trial log writer did not finish it within {CLOSE_TIMEOUT_S:g} s"
                        )
                    self._inbox.append(self._conn.recv())
                kind, failure = self._inbox.pop(0)
                if kind == _CLOSED:
                    break
        except (EOFError, OSError) as error:
            raise PoolError(f"{path}: the trial log writer process stopped before finishing it ({error})") from None
        if failure is not None:
            raise PoolError(f"{path}: writing the trial log failed: {failure}")

    def shutdown(self) -> None:
        """Stop the worker (safe to call twice): it finishes any open log, then exits."""
        if not self._conn.closed:
            self._conn.close()
        try:
            self._process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            _log.error("the trial log writer did not stop; terminating it")
            self._process.terminate()
            self._process.wait()

    def __enter__(self) -> "LogWorker":
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.shutdown()


class QueuedTrialLog:
    """A trial log whose calls are queued to a :class:`LogWorker`; same methods as TrialLogWriter."""

    def __init__(self, worker: LogWorker, path: Path, batch: list[tuple[str, tuple[Any, ...]]]) -> None:
        self.path = path
        #: Why the log cannot be written any more (the worker died), or None. A call never raises for it: the
        #: control loop polls this and stops the trial in order, since a lift must not end mid-air for a log.
        self.failure: str | None = None
        self._worker = worker
        self._batch = batch
        self._closed = False

    def _call(self, name: str, args: tuple[Any, ...]) -> None:
        batch = self._batch
        batch.append((name, args))
        if len(batch) >= BATCH_CALLS:
            self._flush()

    def _flush(self) -> None:
        if self._batch:
            batch, self._batch = self._batch, []
            if self.failure is not None:
                return
            try:
                self._worker.send(batch)
            except PoolError as error:
                self.failure = f"{self.path}: {error}"
                _log.error("trial log lost: %s", self.failure)

    def tactile(self, log_t_s: float, device_t_s: float, finger_forces_n: tuple[float, float], slip: bool) -> None:
        """See TrialLogWriter.tactile (queued without the call through _call: this one comes every control step)."""
        batch = self._batch
        batch.append(("tactile", (log_t_s, device_t_s, finger_forces_n, slip)))
        if len(batch) >= BATCH_CALLS:
            self._flush()

    def gripper_state(self, t_s: float, gap_mm: float, commanded_gap_mm: float) -> None:
        """See TrialLogWriter.gripper_state."""
        self._call("gripper_state", (t_s, gap_mm, commanded_gap_mm))

    def gripper_command(self, t_s: float, gap_mm: float) -> None:
        """See TrialLogWriter.gripper_command."""
        self._call("gripper_command", (t_s, gap_mm))

    def arm_state(self, t_s: float, height_mm: float) -> None:
        """See TrialLogWriter.arm_state."""
        self._call("arm_state", (t_s, height_mm))

    def arm_command(self, t_s: float, target_height_mm: float, speed_mm_s: float) -> None:
        """See TrialLogWriter.arm_command."""
        self._call("arm_command", (t_s, target_height_mm, speed_mm_s))

    def arm_stop(self, t_s: float) -> None:
        """See TrialLogWriter.arm_stop."""
        self._call("arm_stop", (t_s,))

    def pregrasp_image(self, t_s: float, rgb: np.ndarray) -> None:
        """See TrialLogWriter.pregrasp_image."""
        self._call("pregrasp_image", (t_s, rgb))
        self._flush()

    def event(self, t_s: float, kind: str, text: str, **fields: Any) -> None:
        """See TrialLogWriter.event."""
        self._call("event", (t_s, kind, text, fields))

    def close(self) -> None:
        """Finish the log and wait until the file is complete on disk. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._call(_CLOSE, ())
        self._flush()
        if self.failure is not None:
            raise PoolError(self.failure)
        # The trial has ended when its log closes: an interrupt now must not leave a finished trial without its
        # log, so the wait goes on (milliseconds) and the interrupt is raised once the file is complete.
        interrupted = False
        while True:
            try:
                self._worker.wait_closed(self.path)
                break
            except KeyboardInterrupt:
                interrupted = True
                _log.warning("interrupted while %s closes: finishing it first", self.path.name)
        if interrupted:
            raise KeyboardInterrupt

    def __enter__(self) -> "QueuedTrialLog":
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # an interrupt is for the control loop, even one sent here
    _serve(Connection(int(sys.argv[1])), LiveAddress.parse(sys.argv[3]) if sys.argv[2:3] == ["--live"] else None)
