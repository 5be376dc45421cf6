"""Property tests of the Protocol 2.0 decoder: arbitrary bytes, garbage before packets, and any split of a stream."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from forcepool.protocols.dynamixel import (
    BROADCAST_ID,
    InstructionPacket,
    Packet,
    PacketDecoder,
    ResultError,
    StatusFlags,
    StatusPacket,
    decode_packet,
)
from forcepool.protocols.errors import ProtocolError

params = st.binary(max_size=40) | st.lists(st.sampled_from([0xFF, 0xFD, 0x00]), max_size=20).map(bytes)

instruction_packets = st.builds(
    InstructionPacket,
    servo_id=st.integers(0, 252) | st.just(BROADCAST_ID),
    instruction=st.sampled_from([0x01, 0x02, 0x03, 0x08, 0x82, 0x83, 0x92, 0x93]),
    params=params,
)
status_packets = st.builds(
    StatusPacket,
    servo_id=st.integers(0, 252),
    flags=st.builds(StatusFlags, alert=st.booleans(), result=st.sampled_from(list(ResultError))),
    params=params,
)
packets = instruction_packets | status_packets


def _feed_all(decoder: PacketDecoder, data: bytes) -> list[Packet]:
    try:
        return decoder.feed(data)
    except ProtocolError:
        return []


@settings(max_examples=300)
@given(st.binary(max_size=300))
def test_arbitrary_bytes_raise_nothing_but_protocol_errors(data: bytes) -> None:
    decoder = PacketDecoder()
    _feed_all(decoder, data)
    while decoder.pending_bytes:
        decoder.resync()
    try:
        decode_packet(data)
    except ProtocolError:
        pass


@settings(max_examples=200)
@given(packets, st.integers(0, 200), st.integers(0, 255))
def test_a_flipped_byte_raises_nothing_but_protocol_errors(packet: Packet, position: int, mask: int) -> None:
    wire = bytearray(packet.encode())
    wire[position % len(wire)] ^= mask
    try:
        decode_packet(bytes(wire))
    except ProtocolError:
        pass
    _feed_all(PacketDecoder(), bytes(wire))


@given(packets)
def test_encode_then_decode_is_identity(packet: Packet) -> None:
    assert decode_packet(packet.encode()) == packet
    assert PacketDecoder().feed(packet.encode()) == [packet]


@settings(max_examples=200)
@given(st.binary(max_size=100).map(lambda b: b.replace(b"\xff", b"")), packets)
def test_a_packet_after_garbage_without_header_bytes_is_found_at_once(garbage: bytes, packet: Packet) -> None:
    decoder = PacketDecoder()
    assert decoder.feed(garbage + packet.encode()) == [packet]
    assert decoder.dropped_bytes == len(garbage)


@settings(max_examples=300)
@given(st.binary(max_size=120), packets)
def test_a_packet_after_any_garbage_is_still_found(garbage: bytes, packet: Packet) -> None:
    decoder = PacketDecoder()
    found = list(decoder.feed(garbage + packet.encode()))
    while decoder.pending_bytes and packet not in found:  # garbage may end in a header whose LEN swallows the packet
        found += decoder.resync()
    assert packet in found


@settings(max_examples=200)
@given(
    st.lists(packets.map(lambda p: p.encode()) | st.binary(max_size=30), max_size=8).map(b"".join),
    st.lists(st.integers(0, 400), max_size=10),
)
def test_split_feeding_equals_whole_feeding(stream: bytes, cuts: list[int]) -> None:
    whole = PacketDecoder()
    expected = whole.feed(stream)
    split = PacketDecoder()
    got: list[Packet] = []
    edges = sorted({0, len(stream), *(c % (len(stream) + 1) for c in cuts)})
    for start, end in zip(edges, edges[1:], strict=False):
        got += split.feed(stream[start:end])
    assert got == expected
    assert (split.dropped_bytes, split.crc_errors, split.malformed, split.pending_bytes) == (
        whole.dropped_bytes,
        whole.crc_errors,
        whole.malformed,
        whole.pending_bytes,
    )
