"""An emulated FORTE tactile board: the ESP32's 2 kHz line stream on a pseudo-terminal, from finger forces.

The emulator turns the two finger forces (N) into the six pressure channels through the inverse of a calibration,
channel c = baseline_c + gain_c * force of its finger (channels 1-3 the left finger, 4-6 the right) plus seeded
white noise, and prints them as FORTE lines (``T1:<v>,...,T6:<v>\\n``). :meth:`ForteBoardEmulator.calibration`
is the calibration that inverts its gains exactly (what a perfect fit would give).

Slip: while the object slips, every channel also carries vibration in the detector's 10-50 Hz band: a 30 Hz sine
(a seeded phase per channel) in bursts, 0.12 s on in every 0.3 s from the slip's onset. The FORTE detector flags
growing band power, not steady vibration, so each burst's onset is one detection: the real detector (median
detrend, the default) flags about 60-75 ms after onset, and stops about 0.1 s after the slip ends (while the last
burst moves through its 0.2 s window); a slip that goes on is flagged again every 0.3 s, beyond the protocol's
0.2 s window in which a slip counts as the same one. With no slip there is no vibration and no flag.

Two modes:

- ``mode="standalone"``: a thread streams at ``rate_hz`` in wall time (in batches every 5 ms) with the load set
  by :meth:`set_load`;
- ``mode="coupled"``: no thread; the emulated rig calls :meth:`advance` each simulated control step, which
  synthesises and writes the lines of that step (4 for 2 ms at 2 kHz, forces ramped linearly from the previous
  step's) and returns how many.

Faults (thread-safe, for tests of the driver): :meth:`set_faults` (dropped and corrupted bytes; a corrupted byte
becomes a character that no FORTE line holds, and newlines are never dropped or made, so every line still arrives
as one line, valid or counted as dropped), :meth:`stall` / :meth:`resume` (stop sending), :meth:`inject_garbage`
(an overlong line), :meth:`inject_reset` (the ESP32 boot banner after a line cut short). When the pseudo-terminal's
buffer is full (nobody reads the port), what does not fit is discarded, as a USB CDC device does; it never blocks.

From the command line, ``collect emulate fingers --link PATH`` runs :func:`serve_fingers_emulator`::

    from forcepool.sim.forte_emulator import serve_fingers_emulator
    serve_fingers_emulator("/tmp/ttyFORTE", forces_n=(0.5, 0.5))   # blocks until Ctrl-C (or stop_event.set())

It makes a symbolic link at ``link`` to the pseudo-terminal (removed on exit), streams a constant load until a
KeyboardInterrupt or until ``stop_event`` is set, and returns the emulator's :meth:`~ForteBoardEmulator.stats`.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable, Sequence
from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import AfterValidator, Field

from forcepool.drivers.finger_calibration import FingerCalibration, FingerModel
from forcepool.protocols.errors import ConfigurationError
from forcepool.protocols.forte import CHANNELS, format_lines
from forcepool.protocols.validation import ListAsTuple, SettingsModel
from forcepool.sim.pty_link import PseudoTerminal, serve_until_stopped

_log = logging.getLogger(__name__)

DEFAULT_GAINS = (0.20, 0.16, 0.12, 0.19, 0.15, 0.13)  # raw units per N on the channel's finger
DEFAULT_BASELINES = (1.02, 0.97, 1.11, 0.94, 1.05, 0.99)  # raw units with no load
DEFAULT_NOISE = 0.002  # one sigma, raw units, per channel and sample
DEFAULT_SLIP_VIBRATION = 0.01  # amplitude, raw units
BOOT_BANNER = (
    b"ets Jun  8 2016 00:22:57\r\n\r\n"
    b"rst:0x1 (POWERON_RESET),boot:0x8 (SPI_FAST_FLASH_BOOT)\r\n"
    b"SPIWP:0xee\r\nmode:DIO, clock div:1\r\nload:0x3fce3808,len:0x44c\r\n"
    b"entry 0x403c98d0\r\nFORTE sensor ready\r\n"
)
# Bytes a corrupted byte becomes: none of them can be part of a valid FORTE line.
_CORRUPT_BYTES = np.frombuffer(b"#@!?~%&$^*", dtype=np.uint8)
_NEWLINE = ord("\n")


def _positive(values: tuple[float, ...]) -> tuple[float, ...]:
    if not all(value > 0 for value in values):
        raise ValueError("must all be positive")
    return values


ChannelValues = Annotated[tuple[float, float, float, float, float, float], ListAsTuple]


class ForteBoardSettings(SettingsModel):
    """The emulated board's knobs (see :class:`ForteBoardEmulator`): samples per second, each channel's gain (raw
    units per N) and no-load baseline, the noise (one sigma, raw units), the mode, the slip vibration's amplitude
    (raw units) and frequency (Hz) and its bursts (on for burst_on_s every burst_period_s), how much stream one
    write carries (s), and the digits printed per value."""

    what: ClassVar[str] = "FORTE board emulator"

    rate_hz: float = Field(2000.0, gt=0)
    gains: Annotated[ChannelValues, AfterValidator(_positive)] = DEFAULT_GAINS
    baselines: ChannelValues = DEFAULT_BASELINES
    noise: float = Field(DEFAULT_NOISE, ge=0)
    mode: Literal["standalone", "coupled"] = "standalone"
    slip_vibration: float = Field(DEFAULT_SLIP_VIBRATION, ge=0)
    vibration_hz: float = 30.0
    burst_on_s: float = 0.12
    burst_period_s: float = 0.3
    batch_s: float = 0.005
    digits: int = 5


class ForteBoardEmulator:
    """The FORTE board on a pseudo-terminal; :attr:`port` is what the driver opens. See the module docstring."""

    def __init__(
        self,
        *,
        link: str | os.PathLike[str] | None = None,
        seed: int = 0,
        rate_hz: float = 2000.0,
        gains: Sequence[float] = DEFAULT_GAINS,
        baselines: Sequence[float] = DEFAULT_BASELINES,
        noise: float = DEFAULT_NOISE,
        mode: str = "standalone",
        slip_vibration: float = DEFAULT_SLIP_VIBRATION,
        vibration_hz: float = 30.0,
        burst_on_s: float = 0.12,
        burst_period_s: float = 0.3,
        batch_s: float = 0.005,
        reset_on_start: bool = False,
        digits: int = 5,
    ) -> None:
        """Open the pseudo-terminal (with a symbolic link at ``link``) and, in standalone mode, start streaming.

        ``reset_on_start``: begin with a line cut short and the ESP32's boot banner, as a board that resets when
        its port opens.
        """
        settings = ForteBoardSettings.from_settings({
            "rate_hz": rate_hz, "gains": tuple(gains), "baselines": tuple(baselines), "noise": noise, "mode": mode,
            "slip_vibration": slip_vibration, "vibration_hz": vibration_hz, "burst_on_s": burst_on_s,
            "burst_period_s": burst_period_s, "batch_s": batch_s, "digits": digits,
        })
        self.mode = settings.mode
        self.gains = np.asarray(settings.gains, dtype=float)
        self.baselines = np.asarray(settings.baselines, dtype=float)
        self.rate_hz = settings.rate_hz
        self.noise = settings.noise
        self.slip_vibration = settings.slip_vibration
        self.vibration_hz = settings.vibration_hz
        self.burst_on_s = settings.burst_on_s
        self.burst_period_s = settings.burst_period_s
        self.batch_s = settings.batch_s
        self.digits = settings.digits
        self._rng = np.random.default_rng(seed)
        self._phases = self._rng.uniform(0.0, 2.0 * np.pi, CHANNELS)
        self._lock = threading.Lock()
        self._forces = np.zeros(2)
        self._slipping = False
        self._slip_samples = 0  # samples since the slip's onset (0 when not slipping)
        self._owed = 0.0
        self._stalled = False
        self._drop_byte_rate = 0.0
        self._corrupt_byte_rate = 0.0
        self._pending: list[bytes] = []
        self.samples_sent = 0
        self.bytes_written = 0
        self.bytes_discarded = 0
        self.bytes_dropped = 0
        self.bytes_corrupted = 0
        self._pty = PseudoTerminal(link)
        os.set_blocking(self._pty.master_fd, False)
        self.port = self._pty.port
        self.link = self._pty.link
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        if reset_on_start:
            self.inject_reset()
        if mode == "standalone":
            self._thread = threading.Thread(target=self._stream, name="forte-emulator", daemon=True)
            self._thread.start()

    # -- the load -------------------------------------------------------------------------------------------------

    def set_load(self, finger_forces_n: tuple[float, float], slipping: bool = False) -> None:
        """The finger forces (left, right) in N and whether the object slips, from now on (standalone mode)."""
        with self._lock:
            self._forces = np.asarray(finger_forces_n, dtype=float).reshape(2)
            self._set_slipping(bool(slipping))

    def _set_slipping(self, slipping: bool) -> None:
        if not slipping:
            self._slip_samples = 0
        self._slipping = slipping

    def advance(self, dt_s: float, finger_forces_n: tuple[float, float], slipping: bool) -> int:
        """Coupled mode: ``dt_s`` of simulated time ends with these forces; write its lines, return how many.

        The forces ramp linearly from the previous call's over the step's samples. While stalled, nothing is
        written and 0 is returned (simulated time still passes).
        """
        if self.mode != "coupled":
            raise ConfigurationError("advance() is for mode='coupled'; a standalone emulator streams by itself")
        with self._lock:
            self._owed += max(0.0, dt_s) * self.rate_hz
            count = int(self._owed + 1e-9)
            self._owed -= count
            target = np.asarray(finger_forces_n, dtype=float).reshape(2)
            if count == 0:
                self._forces = target
                self._set_slipping(bool(slipping))
                return 0
            fractions = np.arange(1, count + 1) / count
            forces = self._forces + np.outer(fractions, target - self._forces)
            self._forces = target
            self._set_slipping(bool(slipping))
            rows = self._synthesise(forces)
            if self._stalled:
                return 0
            self._send(rows)
            return count

    # -- synthesis ------------------------------------------------------------------------------------------------

    def _synthesise(self, forces: np.ndarray) -> np.ndarray:
        """(n, 6) channel values for per-sample finger forces (n, 2). Caller holds the lock."""
        n = len(forces)
        per_channel = np.repeat(forces, 3, axis=1)
        rows = self.baselines + self.gains * per_channel
        if self.noise > 0:
            rows = rows + self._rng.normal(0.0, self.noise, (n, CHANNELS))
        if self._slipping:
            k = self._slip_samples + np.arange(n)
            t_s = k / self.rate_hz
            burst = (t_s % self.burst_period_s) < self.burst_on_s
            vibration = self.slip_vibration * np.sin(2.0 * np.pi * self.vibration_hz * t_s[:, None] + self._phases)
            rows = rows + vibration * burst[:, None]
            self._slip_samples += n
        readings: np.ndarray = rows
        return readings

    def _send(self, rows: np.ndarray) -> None:
        """Encode, apply faults, write. Caller holds the lock."""
        data = format_lines(rows.tolist(), self.digits)
        self.samples_sent += len(rows)
        if self._pending:
            data = b"".join(self._pending) + data
            self._pending.clear()
        if self._drop_byte_rate > 0 or self._corrupt_byte_rate > 0:
            data = self._apply_faults(data)
        self._write(data)

    def _apply_faults(self, data: bytes) -> bytes:
        raw = np.frombuffer(data, dtype=np.uint8).copy()
        newline = raw == _NEWLINE
        if self._corrupt_byte_rate > 0:
            corrupt = (self._rng.random(len(raw)) < self._corrupt_byte_rate) & ~newline
            raw[corrupt] = self._rng.choice(_CORRUPT_BYTES, int(corrupt.sum()))
            self.bytes_corrupted += int(corrupt.sum())
        if self._drop_byte_rate > 0:
            drop = (self._rng.random(len(raw)) < self._drop_byte_rate) & ~newline
            self.bytes_dropped += int(drop.sum())
            raw = raw[~drop]
        return raw.tobytes()

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                written = os.write(self._pty.master_fd, view)
            except BlockingIOError:
                self.bytes_discarded += len(view)
                return
            except OSError as error:
                if self._closed:
                    return
                _log.debug("forte emulator: write failed: %s", error)
                self.bytes_discarded += len(view)
                return
            self.bytes_written += written
            view = view[written:]

    def _stream(self) -> None:
        start = time.monotonic()
        sent = 0
        while not self._stop.wait(self.batch_s):
            due = int((time.monotonic() - start) * self.rate_hz) - sent
            if due <= 0:
                continue
            due = min(due, int(self.rate_hz))  # after a long pause, do not flood
            sent += due
            with self._lock:
                forces = np.broadcast_to(self._forces, (due, 2))
                rows = self._synthesise(forces)
                if not self._stalled:
                    self._send(rows)

    # -- faults ---------------------------------------------------------------------------------------------------

    def set_faults(self, *, drop_byte_rate: float = 0.0, corrupt_byte_rate: float = 0.0) -> None:
        """From now on, drop / corrupt each byte (never a newline) with these probabilities (0 turns it off)."""
        if not (0 <= drop_byte_rate <= 1 and 0 <= corrupt_byte_rate <= 1):
            raise ConfigurationError("fault rates are probabilities between 0 and 1")
        with self._lock:
            self._drop_byte_rate = float(drop_byte_rate)
            self._corrupt_byte_rate = float(corrupt_byte_rate)

    def stall(self) -> None:
        """Stop sending (the board hangs or the cable is pulled; the port stays open)."""
        with self._lock:
            self._stalled = True

    def resume(self) -> None:
        """Send again after :meth:`stall`."""
        with self._lock:
            self._stalled = False

    @property
    def stalled(self) -> bool:
        """Whether the stream is stalled."""
        return self._stalled

    def inject_garbage(self, length: int = 600) -> None:
        """Before the next lines: ``length`` bytes of printable garbage without a newline, then a newline."""
        garbage = bytes(self._rng.integers(0x21, 0x7F, int(length), dtype=np.uint8)) + b"\n"
        with self._lock:
            self._pending.append(garbage)

    def inject_reset(self) -> None:
        """Before the next lines: a line cut short and the ESP32 boot banner (the board reset)."""
        with self._lock:
            self._pending.append(b"T1:1.0213,T2:0.97" + b"\r\n" + BOOT_BANNER)

    # -- the perfect fit ------------------------------------------------------------------------------------------

    def calibration(self) -> FingerCalibration:
        """The calibration that inverts the gains exactly (minimum-norm weights: sum_c w_c gain_c = 1 per finger)."""
        models = []
        for gains in (self.gains[0:3], self.gains[3:6]):
            weights = gains / float(np.sum(gains**2))
            models.append(FingerModel(weights=(float(weights[0]), float(weights[1]), float(weights[2])), bias_n=0.0))
        return FingerCalibration(
            left=models[0], right=models[1], source="forcepool.sim.forte_emulator (exact inverse of its gains)"
        )

    def stats(self) -> dict[str, int]:
        """Lines and bytes sent, and the bytes discarded (buffer full), dropped and corrupted (faults)."""
        with self._lock:
            return {
                "samples_sent": self.samples_sent,
                "bytes_written": self.bytes_written,
                "bytes_discarded": self.bytes_discarded,
                "bytes_dropped": self.bytes_dropped,
                "bytes_corrupted": self.bytes_corrupted,
            }

    # -- life -----------------------------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the thread and close the pseudo-terminal (and its link). Safe to call twice."""
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            self._closed = True
            self._pty.close()

    def __enter__(self) -> "ForteBoardEmulator":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def serve_fingers_emulator(
    link: str,
    stop_event: threading.Event | None = None,
    *,
    seed: int = 0,
    rate_hz: float = 2000.0,
    forces_n: tuple[float, float] = (0.0, 0.0),
    slipping: bool = False,
    on_ready: Callable[[ForteBoardEmulator], None] | None = None,
) -> dict[str, int]:
    """Stream an emulated FORTE board at the symbolic link ``link`` until Ctrl-C or ``stop_event`` is set.

    The load is constant (``forces_n`` per finger, ``slipping``). ``on_ready(emulator)`` is called once it
    streams (to print the port, say; it may call set_load). Returns the emulator's stats. The link is removed on
    return; a ``link`` path that exists and is not a link is a ConfigurationError.
    """
    with ForteBoardEmulator(link=link, seed=seed, rate_hz=rate_hz, mode="standalone") as emulator:
        emulator.set_load(forces_n, slipping)
        _log.info("emulated FORTE board on %s, linked at %s", emulator.port, link)
        return serve_until_stopped(emulator, stop_event, on_ready)
