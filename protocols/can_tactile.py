"""Tactile samples spread over CAN frames, as pure code: (arbitration id, data) in, six-channel samples out.

A sensor that has no serial line sends each sample of its six pressure channels as one frame per group of channels:
frame ``arbitration_ids[i]`` carries the next ``6 / len(arbitration_ids)`` channels of ``channel_order``, each an
integer of ``value_bytes`` bytes (``signed``, ``byte_order``), the raw value being ``offset + scale * integer``. A
sample is complete when the frame of the last group arrives and every group has been seen at least once. A frame of
another id is not the sensor's; one of a known id but the wrong length is a dropped frame.

The bus itself (python-can, error frames, bus-off) is the driver's, in forcepool.drivers.can_tactile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np

from forcepool.protocols.errors import ConfigurationError

__all__ = ["CHANNELS", "CanFrameLayout", "CanTactileDecoder", "FrameVerdict"]

CHANNELS = 6
#: CAN FD's largest data field, in bytes.
MAX_FRAME_BYTES = 64
#: The largest extended (29-bit) arbitration id, plus one.
ID_LIMIT = 2**29


@dataclass(frozen=True)
class CanFrameLayout:
    """How one sample's six channels are laid out over frames (see the module docstring). A bad layout is a
    ConfigurationError naming the field."""

    arbitration_ids: tuple[int, ...] = (0x100, 0x101)
    channel_order: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    value_bytes: int = 2
    signed: bool = False
    byte_order: str = "little"
    scale: float = 1.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "arbitration_ids", tuple(self.arbitration_ids))
        object.__setattr__(self, "channel_order", tuple(self.channel_order))
        ids = self.arbitration_ids
        if not ids or any(not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < ID_LIMIT for i in ids):
            raise self._bad("arbitration_ids", "must be a list of CAN ids (0 .. 2^29 - 1)")
        if len(set(ids)) != len(ids) or CHANNELS % len(ids):
            raise self._bad("arbitration_ids", "must be distinct, 1, 2, 3 or 6 of them (one per group of channels)")
        if sorted(self.channel_order) != list(range(1, CHANNELS + 1)):
            raise self._bad("channel_order", "must list channels 1..6 once each, in the order the frames carry them")
        if self.value_bytes not in (1, 2, 4):
            raise self._bad("value_bytes", "must be 1, 2 or 4")
        if self.frame_bytes > MAX_FRAME_BYTES:
            raise self._bad("value_bytes", f"{self.frame_bytes} bytes per frame do not fit a CAN FD frame")
        if self.byte_order not in ("little", "big"):
            raise self._bad("byte_order", "must be 'little' or 'big'")
        if not isinstance(self.signed, bool):
            raise self._bad("signed", "must be true or false")
        for name in ("scale", "offset"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)):
                raise self._bad(name, "must be a finite number")
        if self.scale == 0:
            raise self._bad("scale", "must not be 0")

    def _bad(self, name: str, why: str) -> ConfigurationError:
        return ConfigurationError(f"{name} = {getattr(self, name)!r}: {why}")

    @property
    def channels_per_frame(self) -> int:
        """How many channels each frame carries."""
        return CHANNELS // len(self.arbitration_ids)

    @property
    def frame_bytes(self) -> int:
        """The data length of each frame, in bytes."""
        return self.channels_per_frame * self.value_bytes

    @property
    def dtype(self) -> np.dtype[Any]:
        """The numpy dtype of one value on the wire."""
        return np.dtype(f"{'<' if self.byte_order == 'little' else '>'}{'i' if self.signed else 'u'}{self.value_bytes}")

    def encode(self, channels: Any) -> list[tuple[int, bytes]]:
        """The (arbitration id, data) frames of one sample of six raw channel values, clipped to the integer's
        range (for emulators and tests)."""
        ordered = np.asarray(channels, dtype=float)[np.array(self.channel_order) - 1]
        counts = np.round((ordered - self.offset) / self.scale)
        limits = np.iinfo(self.dtype)
        counts = np.clip(counts, limits.min, limits.max).astype(self.dtype)
        per = self.channels_per_frame
        return [(arbitration_id, counts[i * per:(i + 1) * per].tobytes())
                for i, arbitration_id in enumerate(self.arbitration_ids)]


class FrameVerdict(Enum):
    """What one frame did to the sample being assembled."""

    NOT_OURS = "not_ours"  # another id: not the sensor's
    PART = "part"  # one group of the sample stored
    SAMPLE = "sample"  # the last group: a whole sample is ready
    DROPPED = "dropped"  # a frame of the wrong length, or a last group before every group was seen


class CanTactileDecoder:
    """Assembles samples from frames of one :class:`CanFrameLayout`. :meth:`feed` one frame at a time; after a
    :attr:`FrameVerdict.SAMPLE`, :attr:`sample` holds the six raw channel values (channels 1..6)."""

    def __init__(self, layout: CanFrameLayout) -> None:
        self.layout = layout
        self._group = {arbitration_id: i for i, arbitration_id in enumerate(layout.arbitration_ids)}
        self._targets = np.array(layout.channel_order) - 1  # the channel (0-based) of each value, in frame order
        self._values = np.zeros(CHANNELS)
        self._seen = np.zeros(len(layout.arbitration_ids), dtype=bool)
        self.sample = np.zeros(CHANNELS)

    def feed(self, arbitration_id: int, data: bytes) -> FrameVerdict:
        """Take one frame; say what it did (see FrameVerdict)."""
        group = self._group.get(arbitration_id)
        if group is None:
            return FrameVerdict.NOT_OURS
        layout = self.layout
        if len(data) != layout.frame_bytes:
            return FrameVerdict.DROPPED
        per = layout.channels_per_frame
        values = np.frombuffer(bytes(data), dtype=layout.dtype).astype(float) * layout.scale + layout.offset
        self._values[self._targets[group * per:(group + 1) * per]] = values
        self._seen[group] = True
        if group < len(self._seen) - 1:
            return FrameVerdict.PART
        if not self._seen.all():
            return FrameVerdict.DROPPED
        self.sample = self._values.copy()
        return FrameVerdict.SAMPLE
