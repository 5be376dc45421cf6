"""The finger pipeline: the slip detector against vibration, the 2 mm tightening ramp and noise; zero; touch; the
Kalman smoothing trade-off; the fast spectrum against scipy.signal.welch."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import welch

from forcepool.drivers.finger_calibration import FingerCalibration, FingerModel
from forcepool.drivers.tactile_pipeline import PipelineSettings, SlipDetector, TactilePipeline
from forcepool.protocols.errors import ConfigurationError, DeviceError

FS = 2000.0
GAINS = np.array([0.20, 0.16, 0.12, 0.19, 0.15, 0.13])  # the emulator's defaults, raw units per N
NOISE = 0.002


def inverse_calibration():
    models = [FingerModel(tuple(g / np.sum(g**2))) for g in (GAINS[:3], GAINS[3:])]
    return FingerCalibration(models[0], models[1])


def run(signal, **settings):
    """Feed ``signal`` (n, 6) in 2 ms steps; the slip flag and the left force after each step, and the times."""
    pipeline = TactilePipeline(inverse_calibration(), PipelineSettings(**settings))
    flags, forces, times = [], [], []
    for i in range(0, len(signal), 4):
        pipeline.push_many(np.arange(i, i + 4) / FS, signal[i : i + 4])
        flags.append(pipeline.slip)
        forces.append(pipeline.forces_n()[0])
        times.append((i + 4) / FS)
    return np.array(flags), np.array(forces), np.array(times)


def noisy(seconds, seed):
    n = int(seconds * FS)
    return 1.0 + np.random.default_rng(seed).normal(0.0, NOISE, (n, 6)), np.arange(n) / FS


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vibration_is_a_slip_within_100_ms_and_ends_soon_after(seed):
    signal, t = noisy(2.0, seed)
    phases = np.random.default_rng(seed).uniform(0, 2 * np.pi, 6)
    on = (t >= 1.0) & (t < 1.1)
    signal += np.where(on[:, None], 0.01 * np.sin(2 * np.pi * 30.0 * (t[:, None] - 1.0) + phases), 0.0)
    flags, _, times = run(signal)
    assert not flags[times < 1.0].any()
    first = times[flags][0]
    assert 1.0 < first < 1.1, first
    assert times[flags][-1] < 1.1 + 0.12  # it stops once the window's band power stops growing


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("step_n", [0.125, 0.25, 1.0])
def test_the_tightening_ramp_is_not_a_slip(seed, step_n):
    """The protocol's 2 mm tightening: about 0.125 N per finger within ~20 ms, then held."""
    signal, t = noisy(2.0, seed)
    ramp = np.clip((t - 1.0) / 0.02, 0.0, 1.0) * step_n
    signal += ramp[:, None] * GAINS
    flags, forces, times = run(signal)
    assert not flags.any()
    assert forces[-1] == pytest.approx(step_n, abs=0.02)


def test_the_faithful_constant_detrend_takes_the_tightening_for_a_slip():
    """Why the default detrend is "median": with FORTE's constant detrend (and a linear one) the step is a slip."""
    signal, t = noisy(2.0, 0)
    signal += (np.clip((t - 1.0) / 0.02, 0.0, 1.0) * 0.125)[:, None] * GAINS
    for detrend in ("constant", "linear"):
        flags, _, times = run(signal, slip_detrend=detrend)
        assert flags.any(), detrend
        assert 1.0 < times[flags][0] < 1.2


@pytest.mark.parametrize("seed", range(4))
def test_noise_is_not_a_slip(seed):
    signal, _ = noisy(3.0, 10 + seed)
    flags, _, _ = run(signal)
    assert not flags.any()


def test_vibration_in_one_finger_only_is_not_a_slip():
    signal, t = noisy(1.5, 5)
    on = t >= 1.0
    signal[:, :3] += np.where(on[:, None], 0.01 * np.sin(2 * np.pi * 30.0 * (t[:, None] - 1.0)), 0.0)
    flags, _, _ = run(signal)
    assert not flags.any()


@pytest.mark.parametrize("detrend", ["constant", "linear"])
def test_the_band_spectrum_equals_scipy_welch(detrend):
    settings = PipelineSettings(slip_detrend=detrend)
    detector = SlipDetector(settings)
    window = np.random.default_rng(0).normal(0.0, 1.0, (400, 6)) + np.linspace(0, 3, 400)[:, None]
    freqs, power = welch(window.T, fs=FS, window="hann", nperseg=400, detrend=detrend, axis=-1)
    band = (freqs >= 10.0) & (freqs <= 50.0)
    expected = 10 * np.log10(power[:, band].max(axis=1))
    assert detector.band_db(window) == pytest.approx(expected, abs=1e-9)


def test_zero_is_the_mean_of_the_last_quarter_second():
    pipeline = TactilePipeline(inverse_calibration())
    rows = np.tile(np.linspace(1.0, 2.0, 6), (2000, 1))
    rows[-500:] += 0.05  # the last 0.25 s at 2 kHz
    pipeline.push_many(np.arange(2000) / FS, rows)
    pipeline.zero()
    assert pipeline.baseline == pytest.approx(rows[-1])
    assert pipeline.forces_n() == pytest.approx((0.0, 0.0), abs=1e-12)
    pipeline.push_many(np.arange(2000, 2020) / FS, np.tile(rows[-1] + GAINS * 0.5, (20, 1)))
    assert pipeline.forces_n() == pytest.approx((0.5, 0.5), abs=1e-9)


def test_before_the_first_zero_the_first_samples_are_the_baseline():
    pipeline = TactilePipeline(inverse_calibration())
    pipeline.push_many(np.arange(600) / FS, np.ones((600, 6)))
    pipeline.push_many(np.arange(600, 620) / FS, np.tile(1.0 + GAINS, (20, 1)))
    assert pipeline.forces_n() == pytest.approx((1.0, 1.0), abs=1e-9)


def test_zero_without_samples_is_a_device_error():
    with pytest.raises(DeviceError):
        TactilePipeline(inverse_calibration()).zero()


def test_the_median_removes_single_spikes():
    pipeline = TactilePipeline(inverse_calibration())
    pipeline.push_many(np.arange(600) / FS, np.ones((600, 6)))
    pipeline.zero()
    rows = np.ones((100, 6))
    rows[95] += 10.0
    pipeline.push_many(np.arange(600, 700) / FS, rows)
    assert pipeline.forces_n() == pytest.approx((0.0, 0.0), abs=1e-12)


def test_touch():
    pipeline = TactilePipeline(inverse_calibration())
    pipeline.push_many(np.arange(400) / FS, np.ones((400, 6)))
    assert not pipeline.touch
    pipeline.push_many(np.arange(400, 500) / FS, np.ones((100, 6)) + np.array([0, 0, 0.02, 0, 0, 0]))
    assert pipeline.touch


def test_bad_settings():
    with pytest.raises(ConfigurationError, match="smoothing"):
        PipelineSettings(smoothing="lowpass")
    with pytest.raises(ConfigurationError, match="slip_band_hz"):
        PipelineSettings(slip_band_hz=(50.0, 10.0))
    with pytest.raises(ConfigurationError, match="slip_detrend"):
        PipelineSettings.from_settings({"slip_detrend": "cubic"})


def test_kalman_smoothing_tradeoff():
    """Measured: the 11-sample median alone leaves about 2.5 mN of force noise (one sigma) at the emulator's
    channel noise and follows the 20 ms tightening ramp about 3.5 ms late (the median's half width, 5 samples, at
    half height); the Kalman filter (defaults: R = 0.01 N, q = 2000 N^2/s^3) lowers the noise to about 1.5 mN and
    adds about 4 ms of lag; at five times the channel noise it halves 12 mN to 5 mN for about 10 ms more lag.
    Both are far below the 0.2 N force resolution the protocol rounds to, while the protocol confirms forces
    within 6 ms, so the default is smoothing = "none"."""
    signal, t = noisy(3.0, 7)
    signal += (np.clip((t - 2.0) / 0.02, 0.0, 1.0) * 0.125)[:, None] * GAINS
    results = {}
    for smoothing in ("none", "kalman"):
        _, forces, times = run(signal, smoothing=smoothing)
        steady = forces[(times > 0.5) & (times < 1.9)]
        # subtract the pre-zero baseline offset: both runs share it
        half_at = times[(times >= 2.0) & (forces - steady.mean() >= 0.0625)][0] - 2.01
        results[smoothing] = (steady.std(), half_at)
    noise_none, lag_none = results["none"]
    noise_kalman, lag_kalman = results["kalman"]
    assert noise_none < 0.005
    assert noise_kalman < 0.8 * noise_none
    assert lag_none < 0.006
    assert lag_none < lag_kalman < lag_none + 0.010
