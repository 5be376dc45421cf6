"""The FORTE line stream parser: valid lines, every kind of corrupt line, partial and overlong lines."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from forcepool.protocols.forte import MAX_LINE_BYTES, ForteLineParser, format_line, format_lines, parse_line

VALID = b"T1:0.10000,T2:0.20000,T3:0.30000,T4:-0.40000,T5:5.00000,T6:6.50000\n"
SAMPLE = (0.1, 0.2, 0.3, -0.4, 5.0, 6.5)


def test_a_valid_line_and_crlf():
    parser = ForteLineParser()
    assert parser.feed(VALID) == [SAMPLE]
    assert parser.feed(VALID.replace(b"\n", b"\r\n")) == [SAMPLE]
    assert parser.lines_parsed == 2 and parser.lines_dropped == 0


def test_format_round_trip():
    assert parse_line(format_line(SAMPLE)) == pytest.approx(SAMPLE)
    assert ForteLineParser().feed(format_lines([SAMPLE, SAMPLE])) == [SAMPLE, SAMPLE]
    with pytest.raises(ValueError):
        format_line((1.0, 2.0))


def test_partial_lines_across_feeds():
    parser = ForteLineParser()
    assert parser.feed(VALID[:10]) == []
    assert parser.feed(VALID[10:40]) == []
    assert parser.feed(VALID[40:] + VALID[:5]) == [SAMPLE]
    assert parser.feed(VALID[5:]) == [SAMPLE]


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (b"T1:1,T2:2,T3:3,T4:4,T5:5\n", "field_count"),
        (b"T1:1,T2:2,T3:3,T4:4,T5:5,T6:6,T7:7\n", "field_count"),
        (b"T1:1,T2:2,T3:3,T4:4,T5:5,X6:6\n", "label"),
        (b"T1:1,T2:2,T4:3,T3:4,T5:5,T6:6\n", "label"),
        (b"T1:1,T2:2,T3:3,T4:4,T5:5,T66\n", "label"),
        (b"T1:1,T2:2,T3:x,T4:4,T5:5,T6:6\n", "number"),
        (b"T1:1,T2:2,T3:,T4:4,T5:5,T6:6\n", "number"),
        (b"T1:nan,T2:2,T3:3,T4:4,T5:5,T6:6\n", "not_finite"),
        (b"T1:1,T2:inf,T3:3,T4:4,T5:5,T6:6\n", "not_finite"),
        (b"T1:1,T2:2,T3:3,T4:4,T5:5,T6:\xff\n", "not_ascii"),
        (b"ets Jun  8 2016 00:22:57\r\n", "field_count"),
    ],
)
def test_corrupt_lines_are_dropped_by_reason(line, reason):
    parser = ForteLineParser()
    assert parser.feed(line + VALID) == [SAMPLE]
    assert parser.lines_dropped == 1
    assert parser.dropped_by_reason[reason] == 1


def test_empty_lines_are_ignored():
    parser = ForteLineParser()
    assert parser.feed(b"\n\r\n" + VALID) == [SAMPLE]
    assert parser.lines_dropped == 0


def test_overlong_lines_are_capped_and_discarded_to_the_newline():
    parser = ForteLineParser()
    garbage = b"x" * 1000
    for i in range(0, len(garbage), 100):  # fed in pieces: the buffer never holds more than the cap
        assert parser.feed(garbage[i : i + 100]) == []
        assert len(parser._buffer) <= MAX_LINE_BYTES
    assert parser.feed(b"tail\n" + VALID) == [SAMPLE]
    assert parser.dropped_by_reason["overlong"] == 1
    assert parser.feed(garbage + b"\n" + VALID) == [SAMPLE]  # in one piece as well
    assert parser.dropped_by_reason["overlong"] == 2


@given(st.binary(max_size=2000), st.integers(min_value=1, max_value=97))
def test_arbitrary_bytes_never_raise_and_valid_lines_after_garbage_are_found(garbage, chunk):
    parser = ForteLineParser()
    data = garbage + b"\n" + VALID + VALID
    samples = []
    for i in range(0, len(data), chunk):
        samples += parser.feed(data[i : i + chunk])
    assert samples[-2:] == [SAMPLE, SAMPLE]


@given(
    st.lists(
        st.sampled_from([VALID, b"T1:1,T2:2\n", b"junk", b"\r\n", b"T1:1,", b"\xff\xfe", b"9" * 300]), max_size=40
    ),
    st.lists(st.integers(min_value=0, max_value=4000), max_size=10),
)
def test_split_feeding_equals_whole_feeding(pieces, cuts):
    data = b"".join(pieces)
    whole = ForteLineParser()
    expected = whole.feed(data)
    split = ForteLineParser()
    got = []
    previous = 0
    for cut in sorted(min(c, len(data)) for c in cuts) + [len(data)]:
        got += split.feed(data[previous:cut])
        previous = cut
    assert got == expected
    assert (split.lines_parsed, split.lines_dropped) == (whole.lines_parsed, whole.lines_dropped)
