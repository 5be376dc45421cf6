"""The CAN tactile frame codec: what a layout encodes decodes back, and frames that cannot be a sample are refused."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from forcepool.protocols.can_tactile import CanFrameLayout, CanTactileDecoder, FrameVerdict
from forcepool.protocols.errors import ConfigurationError

layouts = st.builds(
    CanFrameLayout,
    arbitration_ids=st.sampled_from([1, 2, 3, 6]).flatmap(
        lambda n: st.lists(st.integers(0, 2**29 - 1), min_size=n, max_size=n, unique=True).map(tuple)),
    channel_order=st.permutations([1, 2, 3, 4, 5, 6]).map(tuple),
    value_bytes=st.sampled_from([2, 4]),
    signed=st.booleans(),
    byte_order=st.sampled_from(["little", "big"]),
    scale=st.sampled_from([1e-4, 0.01, 1.0]),
    offset=st.sampled_from([0.0, 0.5]),
)


@given(layout=layouts, counts=st.lists(st.integers(0, 3000), min_size=6, max_size=6))
def test_a_sample_encoded_by_a_layout_decodes_back(layout: CanFrameLayout, counts: list[int]) -> None:
    channels = layout.offset + layout.scale * np.array(counts, dtype=float)
    decoder = CanTactileDecoder(layout)
    verdicts = [decoder.feed(arbitration_id, data) for arbitration_id, data in layout.encode(channels)]
    assert verdicts == [FrameVerdict.PART] * (len(verdicts) - 1) + [FrameVerdict.SAMPLE]
    assert decoder.sample == pytest.approx(channels, rel=1e-9, abs=1e-9)


def test_frames_that_cannot_make_a_sample_are_dropped_or_not_ours() -> None:
    layout = CanFrameLayout(arbitration_ids=(0x100, 0x101))
    decoder = CanTactileDecoder(layout)
    first, last = layout.encode([1, 2, 3, 4, 5, 6])
    assert decoder.feed(0x7FF, first[1]) is FrameVerdict.NOT_OURS
    assert decoder.feed(last[0], last[1]) is FrameVerdict.DROPPED  # the last group before the first was ever seen
    assert decoder.feed(first[0], first[1][:-1]) is FrameVerdict.DROPPED  # a byte short
    assert decoder.feed(*first) is FrameVerdict.PART and decoder.feed(*last) is FrameVerdict.SAMPLE
    assert list(decoder.sample) == [1, 2, 3, 4, 5, 6]


@pytest.mark.parametrize(("field", "value"), [("arbitration_ids", (1, 1)), ("arbitration_ids", (1, 2, 3, 4)),
                                              ("channel_order", (1, 2, 3, 4, 5, 5)), ("value_bytes", 3),
                                              ("byte_order", "middle"), ("scale", 0.0), ("offset", float("nan"))])
def test_a_bad_layout_names_its_field(field: str, value: object) -> None:
    with pytest.raises(ConfigurationError, match=f"^CAN frame layout: {field} = "):
        CanFrameLayout(**{field: value})  # type: ignore[arg-type]
