"""Dynamixel Protocol 2.0 as pure code: packets to bytes and bytes to packets, no I/O.

Used by the LEGATO gripper driver (it sends instruction packets and decodes status packets) and by the servo
emulator (the other way round). Everything here is wire format only; what the registers mean is in
:mod:`forcepool.protocols.xm430`.

Wire format (ROBOTIS e-Manual, "Protocol 2.0"; DynamixelSDK ``protocol2_packet_handler.py``)::

    instruction: FF FF FD 00 | ID | LEN_L LEN_H | INST | params...       | CRC_L CRC_H
    status:      FF FF FD 00 | ID | LEN_L LEN_H | 55   | ERR | params... | CRC_L CRC_H

LEN counts the bytes after it (instruction, error, params after stuffing, and the CRC). The CRC-16 (polynomial
0x8005, initial value 0, not reflected) covers everything from the first FF to the last parameter. Wherever
``FF FF FD`` occurs after the header, an extra ``FD`` is stuffed after it, so that a header never appears inside a
packet.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

from forcepool.protocols.errors import ProtocolError

HEADER = b"\xff\xff\xfd\x00"
"""The four bytes every Protocol 2.0 packet starts with (three header bytes and the reserved 0)."""

BROADCAST_ID = 0xFE
"""The ID every servo on the bus listens to; sync and bulk instructions are sent to it."""

MAX_SERVO_ID = 0xFC
"""The highest ID a servo can have (252)."""

MAX_PACKET_LENGTH = 1024
"""The largest LEN field the decoder accepts; a larger one is taken for a corrupted header (the SDK's limit)."""

_STUFF_PATTERN = b"\xff\xff\xfd"
_STUFFED_PATTERN = b"\xff\xff\xfd\xfd"
_HEADER_AND_LENGTH = 7  # FF FF FD 00 ID LEN_L LEN_H
_STATUS_INSTRUCTION = 0x55


class Instruction(enum.IntEnum):
    """Instruction codes of Protocol 2.0 (the byte after LEN)."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93
    FAST_BULK_READ = 0x9A


class ResultError(enum.IntEnum):
    """The low seven bits of a status packet's ERR byte: why the servo did not carry out an instruction."""

    NONE = 0
    RESULT_FAIL = 1  # failed to process the instruction
    INSTRUCTION = 2  # undefined instruction, or ACTION without REG_WRITE
    CRC = 3  # the instruction packet's CRC did not match
    DATA_RANGE = 4  # a value is outside the register's range
    DATA_LENGTH = 5  # the data is shorter or longer than the registers addressed
    DATA_LIMIT = 6  # a value exceeds a limit register (position, current, velocity limit)
    ACCESS = 7  # a read-only register written, EEPROM written with torque on, an address outside the table

    @property
    def label(self) -> str:
        """A readable name: "data range error", "access error", ..."""
        return _RESULT_LABELS[self]


_RESULT_LABELS = {
    ResultError.NONE: "no error",
    ResultError.RESULT_FAIL: "result fail",
    ResultError.INSTRUCTION: "instruction error",
    ResultError.CRC: "CRC error",
    ResultError.DATA_RANGE: "data range error",
    ResultError.DATA_LENGTH: "data length error",
    ResultError.DATA_LIMIT: "data limit error",
    ResultError.ACCESS: "access error",
}

ALERT_BIT = 0x80
"""Bit 7 of the ERR byte: the servo has a latched hardware error (read its Hardware Error Status register)."""


@dataclass(frozen=True)
class StatusFlags:
    """The decoded ERR byte of a status packet.

    ``alert`` says a hardware error is latched in the servo (the reply is still valid); ``result`` says whether the
    instruction itself was carried out. Check them separately: a read can succeed with the alert set.
    """

    alert: bool = False
    result: ResultError = ResultError.NONE

    @classmethod
    def from_byte(cls, value: int) -> "StatusFlags":
        """Decode an ERR byte; an undefined result code (8..127) is a ProtocolError."""
        code = value & 0x7F
        try:
            result = ResultError(code)
        except ValueError as error:
            raise ProtocolError(f"status ERR byte 0x{value:02X}: undefined result code {code}") from error
        return cls(alert=bool(value & ALERT_BIT), result=result)

    def to_byte(self) -> int:
        """Encode as an ERR byte."""
        return (ALERT_BIT if self.alert else 0) | int(self.result)

    @property
    def ok(self) -> bool:
        """True when the instruction was carried out (the alert may still be set)."""
        return self.result is ResultError.NONE

    def describe(self) -> str:
        """One line: "data range error", "access error, alert", "no error"."""
        parts = [self.result.label] if self.result is not ResultError.NONE or not self.alert else []
        if self.alert:
            parts.append("alert")
        return ", ".join(parts)


@dataclass(frozen=True)
class InstructionPacket:
    """A packet from the host to a servo (or to all, with ``servo_id`` = :data:`BROADCAST_ID`)."""

    servo_id: int
    instruction: int
    params: bytes = b""

    def encode(self) -> bytes:
        """The bytes on the wire, stuffed and with their CRC."""
        return encode_packet(self.servo_id, bytes([self.instruction]) + bytes(self.params))


@dataclass(frozen=True)
class StatusPacket:
    """A servo's reply: its ID, the decoded ERR byte and the parameters (read data, ping's model and firmware)."""

    servo_id: int
    flags: StatusFlags = field(default_factory=StatusFlags)
    params: bytes = b""

    def encode(self) -> bytes:
        """The bytes on the wire, stuffed and with their CRC (for emulators)."""
        return encode_packet(self.servo_id, bytes([_STATUS_INSTRUCTION, self.flags.to_byte()]) + bytes(self.params))


Packet = InstructionPacket | StatusPacket


# ---------------------------------------------------------------------------------------------------------- CRC


def _make_crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _make_crc_table()


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """The Protocol 2.0 CRC-16 of ``data`` (polynomial 0x8005, initial 0, not reflected), table-driven.

    ``crc`` continues a running CRC, so ``crc16(b, crc16(a)) == crc16(a + b)``.
    """
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[((crc >> 8) ^ byte) & 0xFF]
    return crc


# ------------------------------------------------------------------------------------------------ byte stuffing


def stuff(body: bytes) -> bytes:
    """Insert an ``FD`` after every ``FF FF FD`` in ``body`` (the bytes from the instruction to the last param)."""
    return body.replace(_STUFF_PATTERN, _STUFFED_PATTERN)


def unstuff(body: bytes) -> bytes:
    """Remove the stuffed ``FD`` after every ``FF FF FD``; a ``FF FF FD`` not followed by ``FD`` is a ProtocolError."""
    if _STUFF_PATTERN not in body:
        return body
    start = 0
    while True:
        index = body.find(_STUFF_PATTERN, start)
        if index < 0:
            break
        if body[index + 3 : index + 4] != b"\xfd":
            raise ProtocolError(f"unstuffed FF FF FD at offset {index} inside a packet body")
        start = index + 4
    return body.replace(_STUFFED_PATTERN, _STUFF_PATTERN)


# ---------------------------------------------------------------------------------------------------- encoding


def encode_packet(servo_id: int, body: bytes) -> bytes:
    """Frame ``body`` (instruction and params, or 0x55, ERR and params) for ``servo_id``: header, LEN, CRC."""
    if not 0 <= servo_id <= 0xFF:
        raise ProtocolError(f"servo ID {servo_id} does not fit in a byte")
    stuffed = stuff(bytes(body))
    length = len(stuffed) + 2
    if length > 0xFFFF:
        raise ProtocolError(f"packet body of {len(body)} bytes is too long")
    frame = bytearray(HEADER)
    frame.append(servo_id)
    frame += length.to_bytes(2, "little")
    frame += stuffed
    frame += crc16(frame).to_bytes(2, "little")
    return bytes(frame)


def _u16(value: int) -> bytes:
    if not 0 <= value <= 0xFFFF:
        raise ProtocolError(f"{value} does not fit in 16 bits")
    return value.to_bytes(2, "little")


def _check_id(servo_id: int, *, broadcast_ok: bool = False) -> None:
    if 0 <= servo_id <= MAX_SERVO_ID or (broadcast_ok and servo_id == BROADCAST_ID):
        return
    raise ProtocolError(f"servo ID {servo_id} is not 0..{MAX_SERVO_ID}" + (" or broadcast" if broadcast_ok else ""))


def ping_packet(servo_id: int) -> bytes:
    """PING: the servo answers with its model number and firmware version (broadcast: every servo answers)."""
    _check_id(servo_id, broadcast_ok=True)
    return InstructionPacket(servo_id, Instruction.PING).encode()


def read_packet(servo_id: int, address: int, length: int) -> bytes:
    """READ ``length`` bytes from ``address`` of one servo."""
    _check_id(servo_id)
    return InstructionPacket(servo_id, Instruction.READ, _u16(address) + _u16(length)).encode()


def write_packet(servo_id: int, address: int, data: bytes) -> bytes:
    """WRITE ``data`` at ``address`` of one servo (broadcast: every servo writes, none answers)."""
    _check_id(servo_id, broadcast_ok=True)
    return InstructionPacket(servo_id, Instruction.WRITE, _u16(address) + bytes(data)).encode()


def reboot_packet(servo_id: int) -> bytes:
    """REBOOT: the servo answers, then restarts (clearing a latched hardware error)."""
    _check_id(servo_id, broadcast_ok=True)
    return InstructionPacket(servo_id, Instruction.REBOOT).encode()


def sync_read_packet(address: int, length: int, servo_ids: Sequence[int]) -> bytes:
    """SYNC READ the same ``length`` bytes at ``address`` of several servos; each answers in the order given."""
    for servo_id in servo_ids:
        _check_id(servo_id)
    if not servo_ids:
        raise ProtocolError("sync read needs at least one servo ID")
    params = _u16(address) + _u16(length) + bytes(servo_ids)
    return InstructionPacket(BROADCAST_ID, Instruction.SYNC_READ, params).encode()


def sync_write_packet(address: int, length: int, data_by_id: Mapping[int, bytes]) -> bytes:
    """SYNC WRITE ``length`` bytes at ``address`` of several servos, each its own data; no servo answers."""
    if not data_by_id:
        raise ProtocolError("sync write needs at least one servo")
    params = bytearray(_u16(address) + _u16(length))
    for servo_id, data in data_by_id.items():
        _check_id(servo_id)
        if len(data) != length:
            raise ProtocolError(f"sync write: servo {servo_id} has {len(data)} bytes, expected {length}")
        params.append(servo_id)
        params += data
    return InstructionPacket(BROADCAST_ID, Instruction.SYNC_WRITE, bytes(params)).encode()


def bulk_read_packet(requests: Iterable[tuple[int, int, int]]) -> bytes:
    """BULK READ: ``(servo_id, address, length)`` per servo, each its own block; they answer in the order given."""
    params = bytearray()
    for servo_id, address, length in requests:
        _check_id(servo_id)
        params.append(servo_id)
        params += _u16(address) + _u16(length)
    if not params:
        raise ProtocolError("bulk read needs at least one servo")
    return InstructionPacket(BROADCAST_ID, Instruction.BULK_READ, bytes(params)).encode()


def bulk_write_packet(writes: Iterable[tuple[int, int, bytes]]) -> bytes:
    """BULK WRITE: ``(servo_id, address, data)`` per servo, each its own block; no servo answers."""
    params = bytearray()
    for servo_id, address, data in writes:
        _check_id(servo_id)
        params.append(servo_id)
        params += _u16(address) + _u16(len(data)) + bytes(data)
    if not params:
        raise ProtocolError("bulk write needs at least one servo")
    return InstructionPacket(BROADCAST_ID, Instruction.BULK_WRITE, bytes(params)).encode()


def status_packet(servo_id: int, params: bytes = b"", *, flags: StatusFlags | None = None) -> bytes:
    """A status packet's bytes (for emulators)."""
    return StatusPacket(servo_id, flags or StatusFlags(), bytes(params)).encode()


# ------------------------------------------------------------------------------------- instruction parameters


@dataclass(frozen=True)
class ReadRequest:
    """The parameters of a READ, or one servo's block of a SYNC READ or BULK READ."""

    servo_id: int
    address: int
    length: int


@dataclass(frozen=True)
class WriteRequest:
    """The parameters of a WRITE, or one servo's block of a SYNC WRITE or BULK WRITE."""

    servo_id: int
    address: int
    data: bytes


def _need(params: bytes, size: int, what: str) -> None:
    if len(params) < size:
        raise ProtocolError(f"{what}: {len(params)} parameter bytes, need at least {size}")


def parse_read(packet: InstructionPacket) -> ReadRequest:
    """A READ's address and length."""
    _need(packet.params, 4, "read")
    if len(packet.params) != 4:
        raise ProtocolError(f"read: {len(packet.params)} parameter bytes, expected 4")
    p = packet.params
    return ReadRequest(packet.servo_id, p[0] | p[1] << 8, p[2] | p[3] << 8)


def parse_write(packet: InstructionPacket) -> WriteRequest:
    """A WRITE's address and data."""
    _need(packet.params, 2, "write")
    p = packet.params
    return WriteRequest(packet.servo_id, p[0] | p[1] << 8, bytes(p[2:]))


def parse_sync_read(packet: InstructionPacket) -> list[ReadRequest]:
    """A SYNC READ as one request per servo, in the order they must answer."""
    _need(packet.params, 5, "sync read")
    p = packet.params
    address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
    return [ReadRequest(servo_id, address, length) for servo_id in p[4:]]


def parse_sync_write(packet: InstructionPacket) -> list[WriteRequest]:
    """A SYNC WRITE as one write per servo."""
    _need(packet.params, 4, "sync write")
    p = packet.params
    address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
    block = length + 1
    rest = p[4:]
    if length == 0 or len(rest) % block:
        raise ProtocolError(f"sync write: {len(rest)} bytes of data do not divide into blocks of 1 + {length}")
    return [WriteRequest(rest[i], address, bytes(rest[i + 1 : i + block])) for i in range(0, len(rest), block)]


def parse_bulk_read(packet: InstructionPacket) -> list[ReadRequest]:
    """A BULK READ as one request per servo, in the order they must answer."""
    p = packet.params
    if not p or len(p) % 5:
        raise ProtocolError(f"bulk read: {len(p)} parameter bytes are not blocks of 5")
    return [ReadRequest(p[i], p[i + 1] | p[i + 2] << 8, p[i + 3] | p[i + 4] << 8) for i in range(0, len(p), 5)]


def parse_bulk_write(packet: InstructionPacket) -> list[WriteRequest]:
    """A BULK WRITE as one write per servo."""
    p = packet.params
    writes = []
    i = 0
    while i < len(p):
        if len(p) - i < 5:
            raise ProtocolError(f"bulk write: truncated block at parameter byte {i}")
        length = p[i + 3] | p[i + 4] << 8
        if len(p) - i - 5 < length:
            raise ProtocolError(f"bulk write: block at byte {i} wants {length} bytes, {len(p) - i - 5} left")
        writes.append(WriteRequest(p[i], p[i + 1] | p[i + 2] << 8, bytes(p[i + 5 : i + 5 + length])))
        i += 5 + length
    if not writes:
        raise ProtocolError("bulk write: no blocks")
    return writes


@dataclass(frozen=True)
class PingReply:
    """What a servo says in answer to a PING."""

    model_number: int
    firmware_version: int


def parse_ping_reply(packet: StatusPacket) -> PingReply:
    """A PING reply's model number and firmware version."""
    if len(packet.params) != 3:
        raise ProtocolError(f"ping reply from servo {packet.servo_id}: {len(packet.params)} bytes, expected 3")
    p = packet.params
    return PingReply(p[0] | p[1] << 8, p[2])


# ---------------------------------------------------------------------------------------------------- decoding


def _parse_frame(frame: bytes) -> Packet:
    """A packet from one complete frame whose header, LEN and CRC were already checked."""
    body = unstuff(frame[_HEADER_AND_LENGTH:-2])
    servo_id = frame[4]
    if body[0] == _STATUS_INSTRUCTION:
        if len(body) < 2:
            raise ProtocolError(f"status packet from servo {servo_id} without an ERR byte")
        return StatusPacket(servo_id, StatusFlags.from_byte(body[1]), bytes(body[2:]))
    return InstructionPacket(servo_id, body[0], bytes(body[1:]))


def _min_length(instruction: int) -> int:
    return 4 if instruction == _STATUS_INSTRUCTION else 3


def decode_packet(data: bytes) -> Packet:
    """Decode exactly one packet from ``data``; anything wrong (header, length, CRC, stuffing) is a ProtocolError."""
    data = bytes(data)
    if len(data) < _HEADER_AND_LENGTH + 3:
        raise ProtocolError(f"{len(data)} bytes are too short for a packet")
    if not data.startswith(HEADER):
        raise ProtocolError(f"packet does not start with FF FF FD 00: {data[:4].hex(' ')}")
    length = data[5] | data[6] << 8
    if length + _HEADER_AND_LENGTH != len(data):
        raise ProtocolError(f"LEN says {length} bytes follow, {len(data) - _HEADER_AND_LENGTH} do")
    if length < _min_length(data[7]):
        raise ProtocolError(f"LEN {length} is too short for instruction 0x{data[7]:02X}")
    expected = crc16(data[:-2])
    received = data[-2] | data[-1] << 8
    if expected != received:
        raise ProtocolError(f"CRC mismatch: received 0x{received:04X}, computed 0x{expected:04X}")
    return _parse_frame(data)


class PacketDecoder:
    """Finds packets in a byte stream fed as it arrives (instruction packets for an emulator, status for a driver).

    ``feed(data)`` returns every packet completed by ``data``; a packet split across calls is kept until its last
    byte arrives. Bytes before a header are dropped. A header whose LEN is impossible, whose CRC does not match or
    whose body is malformed is skipped by one byte and the search starts again, so a good packet right after it is
    still found. ``dropped_bytes``, ``crc_errors`` and ``malformed`` count what was thrown away.
    """

    def __init__(self, max_length: int = MAX_PACKET_LENGTH) -> None:
        """``max_length``: the largest LEN accepted; a longer one is taken for a corrupted header."""
        self.max_length = max_length
        self._buffer = bytearray()
        self.dropped_bytes = 0
        self.crc_errors = 0
        self.malformed = 0
        self.packets = 0

    @property
    def pending_bytes(self) -> int:
        """Bytes held back, waiting for the rest of a packet."""
        return len(self._buffer)

    def bytes_missing(self, minimum_frame: int = 11) -> int:
        """How many more bytes at least complete the packet held back (a reader can ask for exactly that many).

        Once its LEN has arrived that is exact; before, ``minimum_frame`` (a status packet is at least 11 bytes)
        bounds it. 0 when nothing is held back.
        """
        pending = len(self._buffer)
        if pending == 0:
            return 0
        if pending < _HEADER_AND_LENGTH:
            return max(1, minimum_frame - pending)
        total = _HEADER_AND_LENGTH + (self._buffer[5] | self._buffer[6] << 8)
        return max(1, total - pending)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Packet]:
        """Take the next bytes of the stream; return the packets they complete, in order."""
        buffer = self._buffer
        buffer += data
        packets: list[Packet] = []
        while True:
            start = buffer.find(HEADER)
            if start < 0:
                keep = _header_prefix_length(buffer)
                self._drop(len(buffer) - keep)
                break
            if start:
                self._drop(start)
            if len(buffer) < _HEADER_AND_LENGTH + 1:
                break
            length = buffer[5] | buffer[6] << 8
            if length < _min_length(buffer[7]) or length > self.max_length:
                self.malformed += 1
                self._drop(1)
                continue
            total = _HEADER_AND_LENGTH + length
            if len(buffer) < total:
                break
            frame = bytes(buffer[:total])
            if crc16(memoryview(frame)[:-2]) != (frame[-2] | frame[-1] << 8):
                self.crc_errors += 1
                self._drop(1)
                continue
            try:
                packet = _parse_frame(frame)
            except ProtocolError:
                self.malformed += 1
                self._drop(1)
                continue
            del buffer[:total]
            self.packets += 1
            packets.append(packet)
        return packets

    def resync(self) -> list[Packet]:
        """Give up on the packet being waited for: skip one byte past its header and search the rest again.

        For a reader that timed out on a packet whose LEN was corrupted upwards: the good packets behind it are
        still found. Returns what the held-back bytes then yield.
        """
        if self._buffer:
            self._drop(1)
        return self.feed(b"")

    def clear(self) -> None:
        """Throw away the held-back bytes (counted as dropped), for example before a retry."""
        self._drop(len(self._buffer))

    def _drop(self, count: int) -> None:
        if count > 0:
            del self._buffer[:count]
            self.dropped_bytes += count


def _header_prefix_length(buffer: bytearray) -> int:
    """How many bytes at the end of ``buffer`` could be the start of a header."""
    for size in (3, 2, 1):
        if len(buffer) >= size and buffer[-size:] == HEADER[:size]:
            return size
    return 0
