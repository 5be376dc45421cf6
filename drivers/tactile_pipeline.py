"""The finger pipeline shared by the tactile drivers (FORTE over serial, pressure channels over CAN).

Raw six-channel samples go in with their timestamps (:meth:`TactilePipeline.push`, :meth:`push_many`); out come
the two finger forces, a slip flag and a touch flag. Stages, per sample:

1. a ring buffer of raw samples; :meth:`zero` takes the mean of the last ``zero_window_s`` of them as the baseline
   (no blocking: the samples are already there); until the first zero, the mean of the first ``zero_window_s``;
2. an 11-sample rolling median of the baseline-subtracted channels (spikes and single bad samples go);
3. the force of each finger through the :class:`FingerCalibration`, optionally smoothed by a 1-D
   constant-velocity Kalman filter per finger (``smoothing="kalman"``, see :class:`_ForceSmoother`);
4. the FORTE band-power slip detector (:class:`SlipDetector`), every ``slip_period_s`` of samples;
5. touch: a channel that rose by more than ``touch_rise`` over the last ``touch_samples`` samples.

Not thread-safe: a driver feeds it from its reader thread and reads it from the caller's under its own lock.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator
from scipy.signal import get_window

from forcepool.drivers.finger_calibration import FingerCalibration
from forcepool.protocols.errors import ConfigurationError, DeviceError
from forcepool.protocols.validation import ListAsTuple, SettingsModel

_log = logging.getLogger(__name__)

CHANNELS = 6


class PipelineSettings(SettingsModel):
    """Every knob of the pipeline. The slip detector's defaults are those of the FORTE reference code
    (merge-lab/FORTE, forte/runtime/force_and_slip.py), which was tuned on the real fingers."""

    what: ClassVar[str] = "tactile pipeline"

    sample_rate_hz: float = Field(2000.0, gt=0)
    zero_window_s: float = Field(0.25, gt=0)
    median_samples: int = Field(11, ge=1)
    smoothing: Literal["none", "kalman"] = "none"
    # Kalman smoothing: the measurement noise of one finger force (N, one sigma) and the white-acceleration
    # process noise (N/s^2, spectral density); see _ForceSmoother.
    kalman_measurement_noise_n: float = Field(0.01, gt=0)
    kalman_process_noise_n_s2: float = Field(2000.0, gt=0)
    # Slip detector (FORTE): every slip_period_s, per channel, a Hann-window Welch spectrum of the last
    # slip_window_samples; max dB within the band into a slip_history-deep history; its variance counts only when
    # every step rose by more than slip_rise_db; per-finger average; both zeroed below slip_finger_min; slip above
    # slip_threshold.
    slip_period_s: float = Field(0.002, gt=0)
    slip_window_samples: int = Field(400, ge=16)
    slip_band_hz: Annotated[tuple[float, float], ListAsTuple] = (10.0, 50.0)
    slip_history: int = Field(15, ge=2)
    slip_rise_db: float = 0.1
    slip_finger_min: float = 0.6
    slip_threshold: float = Field(2.0, gt=0)
    # How each Welch segment is detrended before its spectrum: "constant" (FORTE's, the mean), "linear", or
    # "median" (minus a running median of slip_detrend_samples; the default, see SlipDetector for why).
    slip_detrend: Literal["constant", "linear", "median"] = "median"
    slip_detrend_samples: int = Field(101, ge=3)
    touch_rise: float = 0.01
    touch_samples: int = Field(200, ge=1)

    @model_validator(mode="after")
    def _check_band_and_period(self) -> PipelineSettings:
        low, high = self.slip_band_hz
        if not 0 <= low < high <= self.sample_rate_hz / 2:
            raise ValueError(f"slip_band_hz = {self.slip_band_hz!r}: must be (low, high) with 0 <= low < high <= "
                             f"{self.sample_rate_hz / 2} (half of sample_rate_hz)")
        if round(self.slip_period_s * self.sample_rate_hz) < 1:
            raise ValueError(f"slip_period_s = {self.slip_period_s}: must be at least one sample long")
        return self

    @property
    def slip_step_samples(self) -> int:
        """How many samples make one slip-detector step (4 at 2 kHz and 2 ms)."""
        return max(1, round(self.slip_period_s * self.sample_rate_hz))


class _Ring:
    """A ring of rows whose last n rows are always one contiguous slice (each row is stored twice)."""

    def __init__(self, capacity: int, width: int) -> None:
        self.capacity = capacity
        self._data = np.zeros((2 * capacity, width))
        self._end = 0  # index just past the newest row, in [0, capacity)
        self.count = 0  # rows ever written

    def extend(self, rows: np.ndarray) -> None:
        rows = rows[-self.capacity :]
        n = len(rows)
        first = min(n, self.capacity - self._end)
        end = self._end
        self._data[end : end + first] = rows[:first]
        self._data[end + self.capacity : end + self.capacity + first] = rows[:first]
        rest = n - first
        if rest:
            self._data[0:rest] = rows[first:]
            self._data[self.capacity : self.capacity + rest] = rows[first:]
        self._end = (end + n) % self.capacity
        self.count += n

    def shift(self, offset: np.ndarray) -> None:
        """Add offset to every stored row (both copies), as when the rows' reference changes."""
        self._data += offset

    def last(self, n: int) -> np.ndarray:
        """The newest min(n, available) rows, oldest first (a view: copy before keeping)."""
        n = min(n, self.count, self.capacity)
        stop = self._end + self.capacity
        return self._data[stop - n : stop]


class SlipDetector:
    """FORTE's band-power trend detector, vectorised over the six channels.

    Each :meth:`step` takes the newest ``slip_window_samples`` of the six (baseline-subtracted, median-filtered)
    channels. Per channel: the Welch density spectrum of that window with a Hann window and one segment of the
    window's length (what ``scipy.signal.welch(x, fs, window="hann", nperseg=400)`` computes), the maximum in dB
    within ``slip_band_hz``, pushed into a ``slip_history``-deep history. A channel's score is the variance of its
    history if every step rose by more than ``slip_rise_db``, else 0. The scores are averaged per finger (channels
    1-3, 4-6); if either finger's average is below ``slip_finger_min`` both are zeroed; slip when either exceeds
    ``slip_threshold``. The detector therefore fires on vibration that keeps growing for ``slip_history`` steps in
    both fingers (the onset of slip), not on steady vibration.

    Cost: only the band's bins are needed, so the spectrum is one matrix product of the (channels, samples) window
    with a precomputed (samples, 2 x bins) matrix that folds in the detrend, the Hann window and the DFT; a test
    checks it against scipy.signal.welch. The history's variance is computed only when some channel has risen for
    the whole history (a run counter per channel), which is rare.

    Detrending, and the tightening pitfall: the protocol answers a slip by tightening 2 mm, a step of about
    0.125 N per finger within some 20 ms. With FORTE's own constant detrend (``slip_detrend="constant"``), such a
    step is broadband energy in the 10-50 Hz band that grows steadily while the step moves from the window's edge
    towards its middle (the Hann taper), in both fingers at once: exactly what the detector looks for. It then
    reports a slip after every tightening, and the protocol tightens again, up to the force limit
    (tests/drivers/test_tactile_pipeline.py shows it). A linear detrend (``"linear"``) does not help: a step is not
    a line. ``"median"`` (the default) subtracts, before the spectrum, a centred running median of
    ``slip_detrend_samples`` (101 samples, 50 ms): a running median follows steps and monotonic ramps exactly and
    passes vibration faster than about 1 / 50 ms = 20 Hz (10-20 Hz only in part), so a tightening leaves nothing in
    the band while slip vibration stays. The centred median needs half its length ahead, so the detector's input
    lags by 25 ms. Shorter medians (61, 81) let about 1-2% of noisy tightenings through; 101 let none of 160.
    """

    def __init__(self, settings: PipelineSettings) -> None:
        self.settings = settings
        n = settings.slip_window_samples
        fs = settings.sample_rate_hz
        window = get_window("hann", n)
        freqs = np.fft.rfftfreq(n, d=1.0 / fs)
        low, high = settings.slip_band_hz
        bins = np.flatnonzero((freqs >= low) & (freqs <= high))
        if len(bins) == 0:
            raise ConfigurationError(f"slip_band_hz {settings.slip_band_hz} holds no frequency bin of the spectrum")
        # Density scaling as scipy.signal.welch: 2 / (fs * sum(w^2)), except the DC and Nyquist bins (1 / ...).
        scale = np.full(len(bins), 2.0 / (fs * float(np.sum(window**2))))
        scale[(bins == 0) | ((n % 2 == 0) & (bins == n // 2))] /= 2.0
        self._scale = scale
        t = np.arange(n, dtype=float)
        dft = (
            np.concatenate(
                [np.cos(2 * np.pi * np.outer(t, bins) / n), -np.sin(2 * np.pi * np.outer(t, bins) / n)], axis=1
            )
            * window[:, None]
        )
        if settings.slip_detrend == "linear":
            trend = np.stack([np.ones(n), t - t.mean()], axis=1)
        else:  # constant (and median, whose output is detrended by its mean as well, as welch does by default)
            trend = np.ones((n, 1))
        # x_detrended = (I - P) x, with P the projection onto the trend basis; fold (I - P) into the DFT matrix.
        projection = trend @ np.linalg.pinv(trend)
        self._matrix = np.ascontiguousarray((np.eye(n) - projection) @ dft)
        self._bins = len(bins)
        depth = settings.slip_history
        self._history = np.zeros((depth, CHANNELS))
        self._next = 0
        self._count = 0
        self._previous = np.zeros(CHANNELS)
        self._run = np.zeros(CHANNELS, dtype=int)
        self.scores = (0.0, 0.0)
        self.slip = False

    def reset(self) -> None:
        """Forget the history (after a gap in the stream or a re-zero)."""
        self._count = 0
        self._run[:] = 0
        self.scores = (0.0, 0.0)
        self.slip = False

    def band_db(self, window: np.ndarray) -> np.ndarray:
        """The max band power in dB per channel of ``window`` (samples, channels), after the detrend."""
        y = np.asarray(window, dtype=float).T @ self._matrix
        nb = self._bins
        power = (y[:, :nb] ** 2 + y[:, nb:] ** 2) * self._scale
        band_db: np.ndarray = 10.0 * np.log10(np.maximum(power.max(axis=1), 1e-30))
        return band_db

    def step(self, window: np.ndarray) -> bool:
        """One detector step on the newest window (samples, channels); returns the slip flag."""
        s = self.settings
        db = self.band_db(window)
        if self._count:
            rose = db - self._previous > s.slip_rise_db
            self._run = np.where(rose, self._run + 1, 0)
        self._previous = db
        self._history[self._next] = db
        self._next = (self._next + 1) % s.slip_history
        self._count += 1
        full = self._run >= s.slip_history - 1
        if self._count < s.slip_history or not full.any():
            self.scores = (0.0, 0.0)
            self.slip = False
            return False
        # The variance does not depend on the order, so the ring is used as it stands.
        scores = np.where(full, self._history.var(axis=0), 0.0)
        left = float(scores[0:3].mean())
        right = float(scores[3:6].mean())
        if left < s.slip_finger_min or right < s.slip_finger_min:
            left = right = 0.0
        self.scores = (left, right)
        self.slip = left > s.slip_threshold or right > s.slip_threshold
        return self.slip


class _ForceSmoother:
    """A 1-D constant-velocity Kalman filter per finger, run once per slip-detector step (every 2 ms).

    State (force, force rate), measurement the median-filtered force, white-acceleration process noise. filterpy
    builds the filter (its Q_discrete_white_noise, its predict/update); the filter is run to its steady state once
    at start, and that constant gain is then applied to both fingers at once in numpy (the same estimates as the
    time-varying filter once converged, at a fraction of filterpy's per-call cost). What it buys and costs is
    measured by tests/drivers/test_tactile_pipeline.py::test_kalman_smoothing_tradeoff; see the figures there.
    """

    def __init__(self, settings: PipelineSettings) -> None:
        from filterpy.common import Q_discrete_white_noise
        from filterpy.kalman import KalmanFilter

        dt = settings.slip_period_s
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.F = np.array([[1.0, dt], [0.0, 1.0]])
        kf.H = np.array([[1.0, 0.0]])
        kf.R = np.array([[settings.kalman_measurement_noise_n**2]])
        kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=settings.kalman_process_noise_n_s2)
        kf.P = np.diag([settings.kalman_measurement_noise_n**2, 1.0])
        for _ in range(2000):
            kf.predict()
            kf.update(np.array([[0.0]]))
        self._gain = kf.K[:, 0].copy()  # (2,)
        self._transition = kf.F.copy()
        self._state = np.zeros((2, 2))  # rows: force, rate; columns: left, right
        self._started = False

    def reset(self) -> None:
        self._started = False

    def update(self, forces_n: Sequence[float]) -> tuple[float, float]:
        z = np.asarray(forces_n, dtype=float)
        if not self._started:
            self._state = np.stack([z, np.zeros(2)])
            self._started = True
        else:
            predicted = self._transition @ self._state
            self._state = predicted + np.outer(self._gain, z - predicted[0])
        return float(self._state[0, 0]), float(self._state[0, 1])


@functools.lru_cache(maxsize=32)
def _window_index(n: int, width: int) -> np.ndarray:
    """The (n, width) row indices of n consecutive windows; a read always brings one of a few batch sizes."""
    return np.arange(n)[:, None] + np.arange(width)[None, :]


def _sliding_median(rows: np.ndarray, width: int) -> np.ndarray:
    """The median of each run of ``width`` consecutive rows of ``rows`` (len(rows) - width + 1 of them).

    Fancy indexing into a contiguous (n, width, channels) block and a sort is several times cheaper than np.median
    over a sliding_window_view for these small sizes.
    """
    n = len(rows) - width + 1
    block = rows[_window_index(n, width)]
    medians: np.ndarray = (np.partition(block, width // 2, axis=1)[:, width // 2, :] if width % 2
                           else np.median(block, axis=1))
    return medians


class TactilePipeline:
    """Raw samples in, finger forces, slip and touch out (see the module docstring)."""

    def __init__(self, calibration: FingerCalibration, settings: PipelineSettings | None = None) -> None:
        self.settings = settings or PipelineSettings()
        self.calibration = calibration
        s = self.settings
        self._step_samples = s.slip_step_samples
        self._zero_samples = max(1, round(s.zero_window_s * s.sample_rate_hz))
        capacity = max(
            4096,
            2 * self._zero_samples,
            2 * s.slip_window_samples + s.slip_detrend_samples,
            int(2 * s.sample_rate_hz) + 16,
        )
        self._raw = _Ring(capacity, CHANNELS)
        self._times = _Ring(capacity, 1)
        self._filtered = _Ring(capacity, CHANNELS)  # baseline-subtracted, rolling median
        self._slip_input = _Ring(capacity, CHANNELS)  # what the detector's window is taken from
        self.detector = SlipDetector(s)
        self._smoother = _ForceSmoother(s) if s.smoothing == "kalman" else None
        self._weights, self._bias = calibration.matrix()
        self.baseline = np.zeros(CHANNELS)
        self.zeroed = False
        self._initial_sum = np.zeros(CHANNELS)
        self._initial_count = 0
        self._since_step = 0
        self._smoothed: tuple[float, float] | None = None
        self.samples = 0
        self.last_t_s: float | None = None

    # -- input ----------------------------------------------------------------------------------------------------

    def push(self, t_s: float, channels: Sequence[float]) -> None:
        """One raw sample of the six channels, taken at ``t_s``."""
        self.push_many(np.array([t_s], dtype=float), np.asarray(channels, dtype=float).reshape(1, CHANNELS))

    def push_many(self, t_s: Sequence[float] | np.ndarray | float, channels: np.ndarray) -> None:
        """Several raw samples, oldest first: ``channels`` of shape (n, 6); ``t_s`` one time each, or one for all."""
        rows = np.asarray(channels, dtype=float).reshape(-1, CHANNELS)
        n = len(rows)
        if n == 0:
            return
        times = np.broadcast_to(np.asarray(t_s, dtype=float), (n,))
        start = 0
        while start < n:
            take = min(n - start, self._step_samples - self._since_step)
            self._ingest(times[start : start + take], rows[start : start + take])
            start += take
            self._since_step += take
            if self._since_step >= self._step_samples:
                self._since_step = 0
                self._run_step()

    def _ingest(self, times: np.ndarray, rows: np.ndarray) -> None:
        s = self.settings
        n = len(rows)
        self._raw.extend(rows)
        self._times.extend(times.reshape(-1, 1))
        self.samples += n
        self.last_t_s = float(times[-1])
        if not self.zeroed and self._initial_count < self._zero_samples:
            take = rows[: self._zero_samples - self._initial_count]
            self._initial_sum += take.sum(axis=0)
            self._initial_count += len(take)
            self.baseline = self._initial_sum / self._initial_count
        # Rolling median over the newest median_samples raw samples, for each new sample.
        k = s.median_samples
        raw = self._raw.last(n + k - 1)
        if len(raw) < n + k - 1:  # the first samples of the stream: shorter windows
            medians = np.array(
                [np.median(raw[max(0, i - k + 1) : i + 1], axis=0) for i in range(len(raw) - n, len(raw))]
            )
        else:
            medians = _sliding_median(raw, k)
        self._filtered.extend(medians - self.baseline)
        if s.slip_detrend == "median":
            m = s.slip_detrend_samples
            filtered = self._filtered.last(n + m - 1)
            if len(filtered) == n + m - 1:
                trend = _sliding_median(filtered, m)
                self._slip_input.extend(filtered[m // 2 : m // 2 + n] - trend)
        else:
            self._slip_input.extend(medians)

    def _run_step(self) -> None:
        s = self.settings
        if self._slip_input.count >= s.slip_window_samples:
            self.detector.step(self._slip_input.last(s.slip_window_samples))
        if self._smoother is not None:
            self._smoothed = self._smoother.update(self._raw_forces())

    # -- zero -----------------------------------------------------------------------------------------------------

    def zero(self) -> None:
        """The baseline becomes the mean raw sample over the last ``zero_window_s`` (by the samples' timestamps)."""
        if self._raw.count == 0:
            raise DeviceError("no samples to zero the tactile sensor on", hint="check that the sensor streams")
        times = self._times.last(self._zero_samples * 4)[:, 0]
        recent = times > times[-1] - self.settings.zero_window_s
        count = max(1, min(int(recent.sum()), self._zero_samples * 4))
        raw = self._raw.last(count)
        old = self.baseline
        self.baseline = raw.mean(axis=0)
        self.zeroed = True
        # Re-express the buffered filtered samples against the new baseline, so that the median window and the
        # touch reference stay consistent.
        self._filtered.shift(old - self.baseline)
        if self._smoother is not None:
            self._smoother.reset()
            self._smoothed = None

    # -- output ---------------------------------------------------------------------------------------------------

    def _raw_forces(self) -> tuple[float, float]:
        if self._filtered.count == 0:
            return 0.0, 0.0
        latest = self._filtered.last(1)[0]
        forces = latest @ self._weights + self._bias
        return float(forces[0]), float(forces[1])

    def forces_n(self) -> tuple[float, float]:
        """The latest (left, right) finger forces in N, after zeroing (smoothed when smoothing is "kalman")."""
        if self._smoother is not None and self._smoothed is not None:
            return self._smoothed
        return self._raw_forces()

    @property
    def slip(self) -> bool:
        """Whether the last detector step saw slip."""
        return self.detector.slip

    @property
    def slip_scores(self) -> tuple[float, float]:
        """The last detector step's per-finger scores (left, right)."""
        return self.detector.scores

    @property
    def touch(self) -> bool:
        """Whether any channel rose by more than ``touch_rise`` over the last ``touch_samples`` samples."""
        n = self.settings.touch_samples + 1
        if self._filtered.count < n:
            return False
        window = self._filtered.last(n)
        return bool(np.any(window[-1] - window[0] > self.settings.touch_rise))

    def channels(self) -> tuple[float, ...]:
        """The latest baseline-subtracted, median-filtered channels."""
        if self._filtered.count == 0:
            return (0.0,) * CHANNELS
        return tuple(float(v) for v in self._filtered.last(1)[0])

    def mean_channels(self, window_s: float) -> tuple[float, ...]:
        """The mean of the raw, baseline-subtracted channels over the last ``window_s`` (by timestamps)."""
        if self._raw.count == 0:
            raise DeviceError("no samples yet from the tactile sensor", hint="check that the sensor streams")
        available = min(self._raw.count, self._raw.capacity)
        times = self._times.last(available)[:, 0]
        recent = times > times[-1] - window_s
        count = max(1, int(recent.sum()))
        return tuple(float(v) for v in (self._raw.last(count).mean(axis=0) - self.baseline))

    def rate_hz(self) -> float:
        """Samples per second over the last second of sample timestamps (0 with fewer than two samples)."""
        available = min(self._times.count, self._times.capacity)
        if available < 2:
            return 0.0
        times = self._times.last(available)[:, 0]
        recent = times[times >= times[-1] - 1.0]
        span = float(recent[-1] - recent[0])
        if len(recent) < 2 or span <= 0:
            return 0.0
        return (len(recent) - 1) / span
