"""Tactile samples spread over CAN frames, as pure code: (arbitration id, data) in, six-channel samples out.

A sensor that has no serial line sends each sample of its six pressure channels as one frame per group of channels:
frame ``arbitration_ids[i]`` carries the next ``6 / len(arbitration_ids)`` channels of ``channel_order``, each an
integer of ``value_bytes`` bytes (``signed``, ``byte_order``), the raw value being ``offset + scale * integer``. A
sample is complete when the frame of the last group arrives and every group has been seen at least once. A frame of
another id is not the sensor's; one of a known id but the wrong length is a dropped frame.

The bus itself (python-can, error frames, bus-off) is the driver's, in forcepool.drivers.can_tactile.
"""

from __future__ import annotations

from enum import Enum
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator

from forcepool.protocols.validation import ListAsTuple, SettingsModel

__all__ = ["CHANNELS", "CanFrameLayout", "CanTactileDecoder", "FrameVerdict"]

CHANNELS = 6
#: The largest extended (29-bit) arbitration id, plus one.
ID_LIMIT = 2**29


class CanFrameLayout(SettingsModel):
    """How one sample's six channels are laid out over frames (see the module docstring). A bad layout is a
    ConfigurationError naming the field. (At most 6 channels of 4 bytes share a frame, so every layout fits the
    8 bytes of classic CAN or the 64 of CAN FD.)"""

    what: ClassVar[str] = "CAN frame layout"

    arbitration_ids: Annotated[tuple[Annotated[int, Field(ge=0, lt=ID_LIMIT)], ...], ListAsTuple] = (0x100, 0x101)
    channel_order: Annotated[tuple[int, ...], ListAsTuple] = (1, 2, 3, 4, 5, 6)
    value_bytes: Literal[1, 2, 4] = 2
    signed: bool = False
    byte_order: Literal["little", "big"] = "little"
    scale: float = 1.0
    offset: float = 0.0

    @field_validator("arbitration_ids")
    @classmethod
    def _one_id_per_group(cls, ids: tuple[int, ...]) -> tuple[int, ...]:
        if not ids or len(set(ids)) != len(ids) or CHANNELS % len(ids):
            raise ValueError("must be distinct, 1, 2, 3 or 6 of them (one per group of channels)")
        return ids

    @field_validator("channel_order")
    @classmethod
    def _each_channel_once(cls, order: tuple[int, ...]) -> tuple[int, ...]:
        if sorted(order) != list(range(1, CHANNELS + 1)):
            raise ValueError("must list channels 1..6 once each, in the order the frames carry them")
        return order

    @field_validator("scale")
    @classmethod
    def _nonzero_scale(cls, scale: float) -> float:
        if scale == 0:
            raise ValueError("must not be 0")
        return scale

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
