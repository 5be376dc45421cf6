"""The base of the streaming tactile drivers (FORTE over serial, pressure channels over CAN): a reader thread that
feeds each raw sample to the finger pipeline (:mod:`forcepool.drivers.tactile_pipeline`), the settings both share,
the calibration file, and the stall and error handling of a live stream.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from forcepool.drivers.finger_calibration import FingerCalibration
from forcepool.drivers.interfaces import TactileReading, TactileSensor
from forcepool.drivers.tactile_pipeline import PipelineSettings, TactilePipeline
from forcepool.protocols.errors import DeviceError, DeviceTimeoutError

_log = logging.getLogger(__name__)


class StreamSettings(PipelineSettings):
    """What the settings of both streaming tactile drivers share: the pipeline's settings (given flat in the
    ``[tactile]`` table: ``smoothing``, ``slip_threshold``, ...), the calibration file, and the stream's timeouts.
    A subclass adds its transport's fields and a ``what`` naming the device.

    calibration: the path of the calibration file (already resolved against the rig file), or None for raw channel
    sums. stale_timeout_s: how long without a valid sample before read() raises. open_timeout_s: how long open
    waits for the first valid sample.
    """

    what: ClassVar[str] = "tactile sensor"

    calibration: str | None = None
    stale_timeout_s: float = Field(0.1, gt=0)
    open_timeout_s: float = Field(3.0, gt=0)

    @property
    def pipeline(self) -> PipelineSettings:
        """The pipeline's own settings out of these."""
        return PipelineSettings(**{name: getattr(self, name) for name in PipelineSettings.model_fields})


def calibration_argument(
    calibration: FingerCalibration | str | os.PathLike[str] | None, settings: dict[str, Any]
) -> FingerCalibration | None:
    """A factory's ``calibration`` argument as an object; a path (the registry passes the rig file's
    ``calibration`` setting by name) is moved into ``settings`` instead."""
    if isinstance(calibration, (str, os.PathLike)):
        settings["calibration"] = os.fspath(calibration)
        return None
    return calibration


def resolve_calibration(path: str | None, calibration: FingerCalibration | None, what: str) -> FingerCalibration:
    """The calibration object given, else the file named, else the uncalibrated stand-in (with a warning)."""
    if calibration is not None:
        return calibration
    if path is not None:
        return FingerCalibration.load(Path(path))
    _log.warning("%s: no calibration file: forces are raw channel sums, not newtons", what)
    return FingerCalibration.uncalibrated()


class StreamingTactileSensor(TactileSensor):
    """What the streaming tactile drivers share: a reader thread feeding a :class:`TactilePipeline`.

    A subclass opens its transport after this base's ``__init__``, then calls :meth:`_start`; it implements
    :meth:`_receive` (block briefly for data, push samples through :meth:`_accept`) and :meth:`_close_transport`.
    This base owns the calibration and the pipeline, the lock and condition, the staleness check on wall time, the
    counters, :meth:`wait_for_samples`, and a shutdown that is safe to call twice.

    ``settings`` is the driver's StreamSettings: it has ``calibration`` (a path or None), ``pipeline``
    (PipelineSettings), ``stale_timeout_s`` and ``open_timeout_s``. A ``calibration`` object given here wins over
    the path; ``clock`` (seconds) timestamps the samples.
    """

    what = "tactile sensor"
    stale_hint = "check the cable and the port, or replug the sensor"
    open_hint = "check the port and that the sensor streams"

    def __init__(
        self,
        settings: Any,
        *,
        clock: Callable[[], float] | None = None,
        calibration: FingerCalibration | None = None,
    ) -> None:
        self.settings = settings
        self.calibration = resolve_calibration(settings.calibration, calibration, self.what)
        self.pipeline = TactilePipeline(self.calibration, settings.pipeline)
        self.stale_timeout_s = settings.stale_timeout_s
        self._clock = clock or time.monotonic
        self._lock = threading.Lock()
        self._condition = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._last_error = ""
        # When the last valid sample came, on the driver's clock: wall time on hardware (a real stall), the rig's
        # simulated time on the emulated rig (so a busy host, which slows the simulation too, is never a stall).
        self._last_sample_s: float | None = None
        self._valid = 0
        self._dropped = 0
        self._closed = False

    # -- the reader thread ----------------------------------------------------------------------------------------

    def _start(self, thread_name: str) -> None:
        """Start the reader thread and wait for the first valid sample; on any failure, shut down and re-raise."""
        try:
            self._thread = threading.Thread(target=self._reader, name=thread_name, daemon=True)
            self._thread.start()
            self.wait_for_first_sample(self.settings.open_timeout_s, self.open_hint)
        except BaseException:
            self.shutdown()
            raise

    def _reader(self) -> None:
        while not self._stop.is_set():
            try:
                self._receive()
            except Exception as error:  # noqa: BLE001 - any failure of the transport ends the stream: report it
                if self._stop.is_set():
                    break
                with self._condition:
                    self._error = error
                    self._last_error = f"{type(error).__name__}: {error}"
                    self._condition.notify_all()
                _log.error("%s: the reader stopped: %s", self.what, error)
                break

    def _receive(self) -> None:
        """Wait briefly for data and hand it to :meth:`_accept`; raise on a transport failure."""
        raise NotImplementedError

    def _close_transport(self) -> None:
        """Release the port or bus (the reader thread has stopped, or will on its next timeout)."""

    def _accept(self, rows: Sequence[Sequence[float]] | np.ndarray, valid: int, dropped: int) -> None:
        """Samples received now (timestamped with the clock), and how many valid and dropped units they came from."""
        t_s = self._clock()
        with self._condition:
            if len(rows):
                self.pipeline.push_many(t_s, np.asarray(rows, dtype=float))
                self._last_sample_s = t_s
            self._valid += valid
            self._dropped += dropped
            self._condition.notify_all()

    # -- the caller's side ----------------------------------------------------------------------------------------

    @property
    def samples_seen(self) -> int:
        """Valid plus dropped samples received so far (lines for FORTE, frames for CAN): only ever grows."""
        with self._lock:
            return self._valid + self._dropped

    def wait_for_samples(self, count: int, timeout_s: float) -> bool:
        """Wait (without polling) until :attr:`samples_seen` reaches ``count``; False on timeout or a dead stream."""
        with self._condition:
            self._condition.wait_for(
                lambda: self._valid + self._dropped >= count or self._error is not None or self._closed,
                timeout=max(0.0, timeout_s),
            )
            return self._valid + self._dropped >= count

    def wait_for_first_sample(self, timeout_s: float, hint: str) -> None:
        """Wait for the first valid sample, or raise DeviceTimeoutError (or the reader's error as a DeviceError)."""
        with self._condition:
            self._condition.wait_for(lambda: self._valid > 0 or self._error is not None, timeout=timeout_s)
            self._check_error()
            if self._valid == 0:
                raise DeviceTimeoutError(
                    f"{self.what}: no valid sample within {timeout_s:g} s of opening ({self._dropped} unreadable ones)",
                    hint=hint,
                )

    def _check_error(self) -> None:
        if self._closed:
            raise DeviceError(f"{self.what}: already shut down")
        if self._error is not None:
            error = self._error
            if isinstance(error, DeviceError):
                raise DeviceError(f"{self.what}: {error}", hint=error.hint or self.stale_hint) from error
            raise DeviceError(f"{self.what}: the stream failed: {error}", hint=self.stale_hint) from error

    def _check_fresh(self) -> None:
        self._check_error()
        if self._last_sample_s is None:
            raise DeviceTimeoutError(f"{self.what}: no sample received yet", hint=self.stale_hint)
        age_s = self._clock() - self._last_sample_s
        if age_s > self.stale_timeout_s:
            raise DeviceTimeoutError(
                f"{self.what}: the stream stalled (no valid sample for {age_s * 1000:.0f} ms)", hint=self.stale_hint
            )

    def read(self) -> TactileReading:
        """The latest finger forces and slip flag; DeviceTimeoutError when no sample came for stale_timeout_s."""
        with self._lock:
            self._check_fresh()
            forces = self.pipeline.forces_n()
            return TactileReading(
                finger_forces_n=forces, slip=self.pipeline.slip, t_s=float(self.pipeline.last_t_s or 0.0)
            )

    def zero(self) -> None:
        """The baseline becomes the mean of the last zero_window_s of raw samples (the fingers open and free)."""
        with self._lock:
            self._check_fresh()
            self.pipeline.zero()

    @property
    def touch(self) -> bool:
        """Whether a channel rose by more than touch_rise over the last touch_samples samples."""
        with self._lock:
            return self.pipeline.touch

    def mean_channels(self, window_s: float) -> tuple[float, ...]:
        """The mean raw, baseline-subtracted channels over the last ``window_s`` of samples (for calibration)."""
        with self._lock:
            self._check_fresh()
            return self.pipeline.mean_channels(window_s)

    def stats(self) -> dict[str, float | int | str]:
        """samples (valid), dropped_lines, rate_hz (over the last second of sample timestamps), last_error."""
        with self._lock:
            return {
                "samples": self._valid,
                "dropped_lines": self._dropped,
                "rate_hz": round(self.pipeline.rate_hz(), 1),
                "last_error": self._last_error,
            }

    def shutdown(self) -> None:
        """Stop the reader thread and close the transport. Safe to call twice."""
        with self._condition:
            if self._closed:
                return
            self._closed = True
            self._condition.notify_all()
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=1.0)
            if thread.is_alive():
                _log.warning("%s: the reader thread did not stop within 1 s", self.what)
        self._close_transport()
