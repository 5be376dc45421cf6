"""The FORTE tactile board's line stream, as pure code: bytes in, six-channel samples out.

The ESP32-S3 on the FORTE fingers prints one ASCII line per sample at about 2 kHz::

    T1:<float>,T2:<float>,T3:<float>,T4:<float>,T5:<float>,T6:<float>\\n

There is no checksum and no sequence number, so a line that does not parse is dropped and counted; the stream is
resynchronised at the next newline. :class:`ForteLineParser` takes whatever bytes the port delivered (partial lines
across reads, ``\\r\\n``, a boot banner, corrupted bytes) and returns the samples of the complete, valid lines.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

CHANNELS = 6
LABELS = tuple(f"T{i}" for i in range(1, CHANNELS + 1))
MAX_LINE_BYTES = 256

# The reasons a line is dropped, the keys of ForteLineParser.dropped_by_reason.
DROP_REASONS = ("overlong", "not_ascii", "field_count", "label", "number", "not_finite")


class ForteLineParser:
    """Incremental parser of the FORTE line stream.

    ``feed(data)`` returns the samples (6-tuples of floats, channels T1..T6) of every complete valid line in the
    bytes fed so far. A line longer than ``max_line_bytes`` is discarded up to the next newline (the buffer never
    grows past the cap). Counters: :attr:`lines_parsed`, :attr:`lines_dropped` and :attr:`dropped_by_reason`.
    Empty lines (a lone ``\\r\\n``) are ignored, not counted.
    """

    def __init__(self, max_line_bytes: int = MAX_LINE_BYTES) -> None:
        self.max_line_bytes = max_line_bytes
        self.lines_parsed = 0
        self.lines_dropped = 0
        self.dropped_by_reason: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        self._buffer = bytearray()
        self._discarding = False

    def reset(self) -> None:
        """Forget any partial line (the counters stay)."""
        self._buffer.clear()
        self._discarding = False

    def feed(self, data: bytes) -> list[tuple[float, ...]]:
        """Parse ``data``; the samples of the lines it completed, in order."""
        samples: list[tuple[float, ...]] = []
        start = 0
        length = len(data)
        while start < length:
            newline = data.find(b"\n", start)
            if newline < 0:
                self._keep_partial(data[start:])
                break
            piece = data[start:newline]
            start = newline + 1
            if self._discarding:
                # The tail of an overlong line: it was counted when it overflowed.
                self._discarding = False
                self._buffer.clear()
                continue
            if self._buffer:
                if len(self._buffer) + len(piece) > self.max_line_bytes:
                    self._buffer.clear()
                    self._drop("overlong")
                    continue
                self._buffer += piece
                line = bytes(self._buffer)
                self._buffer.clear()
            else:
                if len(piece) > self.max_line_bytes:
                    self._drop("overlong")
                    continue
                line = piece
            sample = self._parse(line)
            if sample is not None:
                samples.append(sample)
        return samples

    def _keep_partial(self, tail: bytes) -> None:
        if self._discarding:
            return
        if len(self._buffer) + len(tail) > self.max_line_bytes:
            self._buffer.clear()
            self._discarding = True
            self._drop("overlong")
            return
        self._buffer += tail

    def _drop(self, reason: str) -> None:
        self.lines_dropped += 1
        self.dropped_by_reason[reason] += 1

    def _parse(self, line: bytes) -> tuple[float, ...] | None:
        if line.endswith(b"\r"):
            line = line[:-1]
        if not line.strip():
            return None
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            self._drop("not_ascii")
            return None
        fields = text.split(",")
        if len(fields) != CHANNELS:
            self._drop("field_count")
            return None
        values = []
        for label, field in zip(LABELS, fields, strict=True):
            name, sep, number = field.partition(":")
            if not sep or name.strip() != label:
                self._drop("label")
                return None
            try:
                value = float(number)
            except ValueError:
                self._drop("number")
                return None
            if not math.isfinite(value):
                self._drop("not_finite")
                return None
            values.append(value)
        self.lines_parsed += 1
        return tuple(values)


def parse_line(line: bytes) -> tuple[float, ...] | None:
    """The sample of one complete line (without or with its newline), or None when it does not parse."""
    parser = ForteLineParser()
    samples = parser.feed(line if line.endswith(b"\n") else line + b"\n")
    return samples[0] if samples else None


def format_line(values: Sequence[float], digits: int = 5) -> bytes:
    """One FORTE line for six channel values, ``T1:v1,...,T6:v6\\n`` with ``digits`` decimals (for emulators)."""
    if len(values) != CHANNELS:
        raise ValueError(f"a FORTE line has {CHANNELS} values, got {len(values)}")
    return (",".join(f"{label}:{value:.{digits}f}" for label, value in zip(LABELS, values, strict=True)) + "\n").encode(
        "ascii"
    )


def format_lines(rows: Sequence[Sequence[float]], digits: int = 5) -> bytes:
    """Several lines at once (one per row of six values)."""
    template = ",".join(f"{label}:{{:.{digits}f}}" for label in LABELS) + "\n"
    return "".join(template.format(*row) for row in rows).encode("ascii")
