"""The force calibration of a pair of tactile fingers: from baseline-subtracted pressure channels to newtons.

Each finger has three channels (left: channels 1-3, right: channels 4-6). Its normal force is a linear model over
its three baseline-subtracted channels plus a bias, fitted by (lightly ridge-regularised) least squares against
known loads. The model lives in a plain, versioned JSON file, never a pickle, so that it can be read, diffed and
checked by hand::

    {
      "format": "forcepool.finger_calibration",
      "version": 1,
      "fitted_at": "2026-01-31T12:00:00+00:00",
      "source": "collect calibrate fingers --port /dev/serial/by-id/...",
      "fingers": {
        "left":  {"channels": [1, 2, 3], "weights": [w1, w2, w3], "bias_n": b, "samples": 8, "rmse_n": 0.01,
                  "loo_rmse_n": 0.012},
        "right": {"channels": [4, 5, 6], ...}
      }
    }

``weights`` are newtons per raw channel unit. ``rmse_n`` is the in-sample residual of the fit in newtons and
``loo_rmse_n`` its leave-one-out error (each reading predicted by the fit of all the others), the honest figure of
how well the calibration predicts a load it has not seen. A fit needs at least eight readings per finger (twice its
four parameters) at three or more loads, none of them deciding the fit alone (see :func:`fit_finger`).

:func:`record_mean_channels` records one calibration reading from a live sensor (the mean of its raw,
baseline-subtracted channels over a few seconds); ``collect calibrate fingers`` uses it for each known load.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any, Literal, Protocol

import numpy as np
from pydantic import ConfigDict, Field, field_validator

from forcepool.protocols.errors import ConfigurationError, DeviceError
from forcepool.protocols.validation import FrozenModel, ListAsTuple, validate_model

FORMAT = "forcepool.finger_calibration"
VERSION = 1
FINGERS = ("left", "right")
FINGER_CHANNELS = {"left": (1, 2, 3), "right": (4, 5, 6)}
# Relative ridge penalty on the weights: the three channels of a finger respond nearly alike, so plain least
# squares over a handful of loads is ill-conditioned; this keeps the weights small and shared without biasing the
# fit measurably (1e-6 of the channels' own scale).
DEFAULT_RIDGE = 1e-6
#: A finger's model has four parameters (three weights, a bias); a fit needs twice as many readings to be checked.
PARAMETERS = 4
MIN_READINGS = 2 * PARAMETERS
#: Different loads a finger's readings must span.
MIN_LOAD_LEVELS = 3
#: The largest leverage (hat-matrix diagonal) a reading may have: above it, that reading decides the fit alone.
MAX_LEVERAGE = 0.9


@dataclass(frozen=True)
class FingerModel:
    """One finger: force_n = weights . channels + bias_n, over its three baseline-subtracted channels."""

    weights: tuple[float, float, float]
    bias_n: float = 0.0
    samples: int = 0
    rmse_n: float | None = None
    loo_rmse_n: float | None = None

    def force_n(self, channels: Sequence[float]) -> float:
        """The force for this finger's three channels."""
        w = self.weights
        return w[0] * channels[0] + w[1] * channels[1] + w[2] * channels[2] + self.bias_n


@dataclass(frozen=True)
class CalibrationSample:
    """One reading under a known load: which finger, its three baseline-subtracted channels, the load in N."""

    finger: str
    channels: tuple[float, float, float]
    load_n: float


@dataclass(frozen=True)
class FingerCalibration:
    """Both fingers' models and where they came from."""

    left: FingerModel
    right: FingerModel
    fitted_at: str = ""
    source: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    # -- use ------------------------------------------------------------------------------------------------------

    def forces_n(self, channels: Sequence[float]) -> tuple[float, float]:
        """(left, right) forces in N from the six baseline-subtracted channels."""
        return self.left.force_n(channels[0:3]), self.right.force_n(channels[3:6])

    def matrix(self) -> tuple[np.ndarray, np.ndarray]:
        """The model as arrays: forces = channels @ W + b, with W of shape (6, 2) and b of shape (2,)."""
        w = np.zeros((6, 2))
        w[0:3, 0] = self.left.weights
        w[3:6, 1] = self.right.weights
        return w, np.array([self.left.bias_n, self.right.bias_n])

    @property
    def rmse_n(self) -> tuple[float | None, float | None]:
        """The fit's residual per finger (left, right), when fitted."""
        return self.left.rmse_n, self.right.rmse_n

    @classmethod
    def uncalibrated(cls) -> "FingerCalibration":
        """A stand-in for a sensor without a calibration: each finger's force is the sum of its raw channels."""
        model = FingerModel(weights=(1.0, 1.0, 1.0))
        return cls(left=model, right=model, source="uncalibrated (raw channel sums, not newtons)")

    # -- files ----------------------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The JSON document of this calibration."""
        fingers = {}
        for name in FINGERS:
            model: FingerModel = getattr(self, name)
            fingers[name] = {
                "channels": list(FINGER_CHANNELS[name]),
                "weights": [float(w) for w in model.weights],
                "bias_n": float(model.bias_n),
                "samples": int(model.samples),
                "rmse_n": None if model.rmse_n is None else float(model.rmse_n),
                "loo_rmse_n": None if model.loo_rmse_n is None else float(model.loo_rmse_n),
            }
        return {
            "format": FORMAT,
            "version": VERSION,
            "fitted_at": self.fitted_at,
            "source": self.source,
            "fingers": fingers,
            **({"extra": self.extra} if self.extra else {}),
        }

    @classmethod
    def from_dict(cls, data: Any, where: str = "calibration") -> "FingerCalibration":
        """Check and read a calibration document; errors name ``where`` and the field."""
        if not isinstance(data, dict):
            raise ConfigurationError(f"{where}: not a finger calibration (expected a JSON object)")
        document = validate_model(_CalibrationDocument, data, where, noun="field")
        models = {}
        for name in FINGERS:
            finger: _FingerDocument = getattr(document.fingers, name)
            if finger.channels is not None and finger.channels != FINGER_CHANNELS[name]:
                raise ConfigurationError(f"{where}: fingers.{name}.channels = {list(finger.channels)}: must be "
                                         f"{list(FINGER_CHANNELS[name])}")
            models[name] = FingerModel(weights=finger.weights, bias_n=finger.bias_n, samples=finger.samples,
                                       rmse_n=finger.rmse_n, loo_rmse_n=finger.loo_rmse_n)
        return cls(left=models["left"], right=models["right"], fitted_at=document.fitted_at,
                   source=document.source, extra=dict(document.extra))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "FingerCalibration":
        """Read a calibration file; a missing, unreadable or malformed file is a ConfigurationError naming it."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigurationError(
                f"{path}: no such calibration file", hint="run collect calibrate fingers --out FILE"
            ) from None
        except (OSError, UnicodeDecodeError) as error:
            raise ConfigurationError(f"{path}: cannot read the calibration file: {error}") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise ConfigurationError(f"{path}: not valid JSON: {error}") from None
        return cls.from_dict(data, where=str(path))

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the file atomically (a temporary file in the same directory, then a rename); returns the path."""
        path = Path(path)
        text = json.dumps(self.to_dict(), indent=2) + "\n"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            try:
                with os.fdopen(handle, "w", encoding="utf-8") as stream:
                    stream.write(text)
                    stream.flush()
                    os.fsync(stream.fileno())
                os.replace(temporary, path)
            except BaseException:
                Path(temporary).unlink(missing_ok=True)
                raise
        except OSError as error:
            raise ConfigurationError(f"{path}: cannot write the calibration file: {error}") from None
        return path


class _FingerDocument(FrozenModel):
    """One finger's model in a calibration file (see :meth:`FingerCalibration.to_dict`). Keys it does not know
    are ignored, as they always were, so that a file with more in it still reads."""

    model_config = ConfigDict(extra="ignore")

    channels: Annotated[tuple[int, int, int], ListAsTuple] | None = None
    weights: Annotated[tuple[float, float, float], ListAsTuple]
    bias_n: float = 0.0
    samples: int = Field(0, ge=0)
    rmse_n: float | None = Field(None, ge=0)
    loo_rmse_n: float | None = Field(None, ge=0)


class _FingersDocument(FrozenModel):
    model_config = ConfigDict(extra="ignore")

    left: _FingerDocument
    right: _FingerDocument


class _CalibrationDocument(FrozenModel):
    """A calibration file's top level."""

    model_config = ConfigDict(extra="ignore")

    format: Literal["forcepool.finger_calibration"]
    version: int
    fitted_at: str = ""
    source: str = ""
    fingers: _FingersDocument
    extra: dict[str, Any] = Field(default_factory=dict)

    @field_validator("version")
    @classmethod
    def _this_version(cls, version: int) -> int:
        if version != VERSION:
            raise ConfigurationError(f"this forcepool reads version {VERSION}",
                                     hint="re-run collect calibrate fingers, or upgrade forcepool")
        return version


# -- fitting --------------------------------------------------------------------------------------------------------


def _solve(channels: np.ndarray, loads_n: np.ndarray, ridge: float) -> tuple[np.ndarray, float]:
    """The ridge-regularised least-squares weights (N per raw unit) and bias (N); the bias is not penalised."""
    mean_c = channels.mean(axis=0)
    mean_f = loads_n.mean()
    centred = channels - mean_c
    gram = centred.T @ centred
    scale = np.trace(gram) / 3.0
    if not scale > 0:
        raise ConfigurationError("the channels did not change between loads: check the sensor and the loads")
    weights = np.linalg.solve(gram + ridge * scale * np.eye(3), centred.T @ (loads_n - mean_f))
    return weights, float(mean_f - mean_c @ weights)


def _leverages(channels: np.ndarray, ridge: float) -> np.ndarray:
    """Each reading's leverage on the fit (the diagonal of its hat matrix, 0 to 1): near 1, that one reading
    decides the fit by itself."""
    centred = channels - channels.mean(axis=0)
    gram = centred.T @ centred
    inverse = np.linalg.inv(gram + ridge * np.trace(gram) / 3.0 * np.eye(3))
    leverages: np.ndarray = 1.0 / len(channels) + np.einsum("ij,jk,ik->i", centred, inverse, centred)
    return leverages


def fit_finger(channels: np.ndarray, loads_n: np.ndarray, *, ridge: float = DEFAULT_RIDGE) -> FingerModel:
    """Fit one finger: ``channels`` (n, 3) baseline-subtracted readings under ``loads_n`` (n,) newtons.

    Refused (ConfigurationError) unless the readings can say how good the fit is: at least
    :data:`MIN_READINGS` (twice the four parameters), at :data:`MIN_LOAD_LEVELS` or more different loads (a
    straight line through two cannot show that the response is not one), and no reading with a leverage above
    :data:`MAX_LEVERAGE` (one reading deciding the fit alone, e.g. nearly every load the same). The model carries
    the in-sample RMSE and the leave-one-out RMSE: each reading predicted by a fit without it.
    """
    channels = np.asarray(channels, dtype=float).reshape(-1, 3)
    loads_n = np.asarray(loads_n, dtype=float).reshape(-1)
    n = len(loads_n)
    if not (np.all(np.isfinite(channels)) and np.all(np.isfinite(loads_n))):
        raise ConfigurationError("calibration readings must be finite numbers")
    if n < MIN_READINGS:
        raise ConfigurationError(f"a finger needs at least {MIN_READINGS} readings (twice its {PARAMETERS} "
                                 f"parameters) to fit and check the fit, got {n}")
    levels = len(np.unique(loads_n))
    if levels < MIN_LOAD_LEVELS:
        raise ConfigurationError(f"a finger needs readings at {MIN_LOAD_LEVELS} or more different loads, got "
                                 f"{levels}")
    weights, bias = _solve(channels, loads_n, ridge)
    leverage = _leverages(channels, ridge)
    worst = int(np.argmax(leverage))
    if leverage[worst] > MAX_LEVERAGE:
        raise ConfigurationError(
            f"ill-conditioned readings: the one at {loads_n[worst]:g} N decides the fit alone (leverage "
            f"{leverage[worst]:.2f} > {MAX_LEVERAGE:g}); spread the loads over the range, several readings each")
    residual = channels @ weights + bias - loads_n
    held_out = np.empty(n)
    for index in range(n):
        keep = np.arange(n) != index
        loo_weights, loo_bias = _solve(channels[keep], loads_n[keep], ridge)
        held_out[index] = channels[index] @ loo_weights + loo_bias - loads_n[index]
    return FingerModel(
        weights=(float(weights[0]), float(weights[1]), float(weights[2])),
        bias_n=bias,
        samples=n,
        rmse_n=float(np.sqrt(np.mean(residual**2))),
        loo_rmse_n=float(np.sqrt(np.mean(held_out**2))),
    )


def fit_calibration(
    samples: Iterable[CalibrationSample | tuple[str, Sequence[float], float]],
    *,
    source: str = "",
    ridge: float = DEFAULT_RIDGE,
    fitted_at: str | None = None,
) -> FingerCalibration:
    """Fit both fingers from readings under known loads.

    Each sample is a :class:`CalibrationSample` or a tuple ``(finger, channels, load_n)``: finger "left" or
    "right", its three baseline-subtracted channels (or all six, of which the finger's three are taken).
    """
    by_finger: dict[str, tuple[list[Sequence[float]], list[float]]] = {name: ([], []) for name in FINGERS}
    for index, sample in enumerate(samples):
        given: Sequence[float]
        if isinstance(sample, CalibrationSample):
            finger, given, load_n = sample.finger, sample.channels, sample.load_n
        else:
            finger, given, load_n = sample
        if finger not in by_finger:
            raise ConfigurationError(f"calibration sample {index}: finger must be left or right, got {finger!r}")
        channels = [float(value) for value in given]
        if len(channels) == 6:
            first = FINGER_CHANNELS[finger][0] - 1
            channels = channels[first : first + 3]
        if len(channels) != 3:
            raise ConfigurationError(f"calibration sample {index}: expected 3 (or 6) channels, got {len(channels)}")
        by_finger[finger][0].append(channels)
        by_finger[finger][1].append(float(load_n))
    models = {}
    for name in FINGERS:
        readings, loads = by_finger[name]
        try:
            models[name] = fit_finger(np.array(readings, dtype=float), np.array(loads), ridge=ridge)
        except ConfigurationError as error:
            raise ConfigurationError(f"{name} finger: {error}") from None
    return FingerCalibration(
        left=models["left"],
        right=models["right"],
        fitted_at=fitted_at or datetime.now(timezone.utc).isoformat(timespec="seconds"),
        source=source,
    )


# -- recording ------------------------------------------------------------------------------------------------------


class ChannelSource(Protocol):
    """A sensor that can report its raw channels: ForteFingers and CanTactile both can."""

    def mean_channels(self, window_s: float) -> tuple[float, ...]:
        """The mean of the raw, baseline-subtracted channels over the last ``window_s`` of samples."""
        ...


def record_mean_channels(
    sensor: ChannelSource, seconds: float, *, sleep: Callable[[float], None] = time.sleep
) -> tuple[float, ...]:
    """Wait ``seconds`` while the sensor streams, then the mean of its six baseline-subtracted channels over them.

    Zero the sensor (with nothing on the fingers) before the first reading.
    """
    if not seconds > 0:
        raise ConfigurationError(f"the recording time must be positive, got {seconds!r} s")
    sleep(seconds)
    values = sensor.mean_channels(seconds)
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise DeviceError(f"the sensor gave no usable channels over {seconds} s: {values!r}")
    return tuple(float(v) for v in values)
