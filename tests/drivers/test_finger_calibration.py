"""The finger calibration: fitted from emulator readings it recovers the emulator's inverse; its file; its errors."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from forcepool.drivers.finger_calibration import (
    FORMAT,
    CalibrationSample,
    FingerCalibration,
    FingerModel,
    fit_calibration,
    record_mean_channels,
)
from forcepool.drivers.forte import open_forte_fingers
from forcepool.protocols.errors import ConfigurationError
from forcepool.sim.forte_emulator import ForteBoardEmulator

LOADS_N = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)


def open_while_streaming(board, opener):
    """Open the driver in a thread while the coupled board streams (its open waits for the first valid line)."""
    result = {}

    def run():
        try:
            result["driver"] = opener()
        except BaseException as error:  # noqa: BLE001 - handed to the test
            result["error"] = error

    thread = threading.Thread(target=run)
    thread.start()
    while thread.is_alive():
        board.advance(0.002, (0.0, 0.0), False)
        thread.join(0.002)
    if "error" in result:
        raise result["error"]
    return result["driver"]


@pytest.fixture
def coupled():
    """A coupled emulator and the FORTE driver on it, with a sleep that advances simulated time in lockstep."""
    board = ForteBoardEmulator(seed=3, mode="coupled")
    state = {"forces": (0.0, 0.0), "t": 0.0}

    def advance(seconds, fingers=None):
        steps = int(round(seconds / 0.002))
        for _ in range(steps):
            seen = fingers.samples_seen if fingers is not None else 0
            state["t"] += 0.002
            sent = board.advance(0.002, state["forces"], False)
            if fingers is not None:
                assert fingers.wait_for_samples(seen + sent, 1.0)

    fingers = open_while_streaming(
        board,
        lambda: open_forte_fingers(
            port=board.port, clock=lambda: state["t"], calibration=FingerCalibration.uncalibrated()
        ),
    )
    try:
        yield board, fingers, state, lambda seconds: advance(seconds, fingers)
    finally:
        fingers.shutdown()
        board.close()


def test_fit_from_emulator_readings_recovers_its_calibration(coupled):
    board, fingers, state, sleep = coupled
    record_mean_channels(fingers, 0.3, sleep=sleep)
    fingers.zero()
    samples = []
    for index, finger in enumerate(("left", "right")):
        for load in LOADS_N:
            state["forces"] = (load, 0.0) if index == 0 else (0.0, load)
            sleep(0.05)  # let the ramp pass before recording
            channels = record_mean_channels(fingers, 0.2, sleep=sleep)
            samples.append((finger, channels, load))
    fitted = fit_calibration(samples, source="test")
    truth = board.calibration()
    rng = np.random.default_rng(0)
    for _ in range(20):
        forces = rng.uniform(0.0, 3.0, 2)
        channels = board.gains * np.repeat(forces, 3)
        assert fitted.forces_n(channels) == pytest.approx(truth.forces_n(channels), abs=0.02)
        assert truth.forces_n(channels) == pytest.approx(tuple(forces), abs=1e-9)
    assert fitted.left.rmse_n < 0.02 and fitted.right.rmse_n < 0.02
    assert fitted.left.samples == 8 and fitted.left.loo_rmse_n < 0.03


def test_fit_recovers_exact_weights_from_clean_readings():
    weights = np.array([2.0, -1.0, 0.5])
    rng = np.random.default_rng(1)
    samples = []
    for finger in ("left", "right"):
        for _ in range(30):
            channels = rng.uniform(-1.0, 1.0, 3)
            samples.append(CalibrationSample(finger, tuple(channels), float(channels @ weights + 0.1)))
    fitted = fit_calibration(samples)
    assert fitted.left.weights == pytest.approx(tuple(weights), abs=1e-4)
    assert fitted.right.bias_n == pytest.approx(0.1, abs=1e-4)
    assert fitted.left.rmse_n < 1e-4


def _readings(finger, loads, seed=0, noise=2e-4):
    """Emulator-like readings: three collinear channels (gains 0.2, 0.16, 0.12 per N) with a little noise."""
    rng = np.random.default_rng(seed)
    gains = np.array([0.2, 0.16, 0.12])
    return [(finger, tuple(gains * load + rng.normal(0.0, noise, 3)), float(load)) for load in loads]


GOOD_LOADS = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)


def test_fit_needs_readings_for_each_finger():
    with pytest.raises(ConfigurationError, match="right finger: a finger needs at least 8 readings"):
        fit_calibration(_readings("left", GOOD_LOADS) + _readings("right", (0.0, 1.0)))
    with pytest.raises(ConfigurationError, match="left or right"):
        fit_calibration([("middle", (0, 0, 0), 0.0)])


@pytest.mark.parametrize(("left_loads", "match"), [
    # As many readings as parameters: an exact fit (RMSE 0) whatever the weights, so nothing checks it.
    ((0.0, 0.5, 1.0, 2.0), r"at least 8 readings \(twice its 4 parameters\).*got 4"),
    ((0.0, 2.0) * 4, "3 or more different loads, got 2"),
    # Nearly every load the same: the one reading far from them alone sets the slope.
    ((0.0,) * 8 + (0.05, 3.0), r"ill-conditioned readings: the one at 3 N decides the fit alone \(leverage 1\.00"),
])
def test_a_fit_that_cannot_be_checked_is_refused(left_loads, match):
    with pytest.raises(ConfigurationError, match=match):
        fit_calibration(_readings("left", left_loads) + _readings("right", GOOD_LOADS))


def test_the_leave_one_out_error_is_reported_and_tells_a_bad_fit_from_a_good_one():
    good = fit_calibration(_readings("left", GOOD_LOADS) + _readings("right", GOOD_LOADS, seed=1))
    assert 0 < good.left.rmse_n <= good.left.loo_rmse_n < 0.005
    # A reading taken with the wrong load on it: in-sample it hides among the others, held out it shows.
    wrong = _readings("left", GOOD_LOADS)
    wrong[4] = (wrong[4][0], wrong[4][1], 2.5)
    bad = fit_calibration(wrong + _readings("right", GOOD_LOADS, seed=1))
    assert bad.left.loo_rmse_n > 1.2 * bad.left.rmse_n and bad.left.loo_rmse_n > 0.3
    assert FingerCalibration.from_dict(good.to_dict()).left.loo_rmse_n == pytest.approx(good.left.loo_rmse_n)


def test_file_round_trip(tmp_path):
    calibration = FingerCalibration(
        left=FingerModel((1.0, 2.0, 3.0), 0.1, samples=4, rmse_n=0.01),
        right=FingerModel((4.0, 5.0, 6.0), -0.2, samples=5, rmse_n=None),
        fitted_at="2026-01-01T00:00:00+00:00",
        source="test",
    )
    path = calibration.save(tmp_path / "sub" / "fingers.json")
    assert FingerCalibration.load(path) == calibration
    document = json.loads(path.read_text())
    assert document["format"] == FORMAT and document["version"] == 1
    assert document["fingers"]["left"]["channels"] == [1, 2, 3]
    assert list(tmp_path.joinpath("sub").iterdir()) == [path]  # no temporary file left behind


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(format="something else"), "format = 'something else'"),
        (lambda d: d.update(version=99), "version = 99"),
        (lambda d: d.pop("fingers"), "'fingers'"),
        (lambda d: d["fingers"].pop("right"), "fingers.right"),
        (lambda d: d["fingers"]["left"].update(weights=[1, 2]), "fingers.left.weights"),
        (lambda d: d["fingers"]["left"].update(weights=[1, "x", 2]), "fingers.left.weights"),
        (lambda d: d["fingers"]["right"].update(bias_n=None), "fingers.right.bias_n"),
        (lambda d: d["fingers"]["right"].update(channels=[1, 2, 3]), "fingers.right.channels"),
        (lambda d: d["fingers"]["right"].update(rmse_n=-1), "fingers.right.rmse_n"),
    ],
)
def test_bad_files_name_the_file_and_field(tmp_path, mutate, match):
    document = FingerCalibration(FingerModel((1.0, 1.0, 1.0)), FingerModel((1.0, 1.0, 1.0))).to_dict()
    mutate(document)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(document))
    with pytest.raises(ConfigurationError, match=match) as caught:
        FingerCalibration.load(path)
    assert str(path) in str(caught.value)


def test_missing_and_unparsable_files(tmp_path):
    with pytest.raises(ConfigurationError, match="no such calibration file"):
        FingerCalibration.load(tmp_path / "missing.json")
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(ConfigurationError, match="not valid JSON"):
        FingerCalibration.load(path)
    path.write_bytes(b"\x80\x81")
    with pytest.raises(ConfigurationError, match="broken.json"):
        FingerCalibration.load(path)
