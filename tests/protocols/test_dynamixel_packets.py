"""Protocol 2.0 packets and the XM430 control table: ROBOTIS's CRC vectors, stuffing, encoders checked byte
for byte against the vendor SDK, status decoding, parameter parsing, and the unit helpers."""

from __future__ import annotations

import math

import pytest

from forcepool.protocols import xm430
from forcepool.protocols.dynamixel import (
    BROADCAST_ID,
    Instruction,
    InstructionPacket,
    PacketDecoder,
    ResultError,
    StatusFlags,
    StatusPacket,
    bulk_read_packet,
    bulk_write_packet,
    crc16,
    decode_packet,
    parse_bulk_read,
    parse_bulk_write,
    parse_ping_reply,
    parse_read,
    parse_sync_read,
    parse_sync_write,
    parse_write,
    ping_packet,
    read_packet,
    reboot_packet,
    status_packet,
    stuff,
    sync_read_packet,
    sync_write_packet,
    unstuff,
    write_packet,
)
from forcepool.protocols.errors import ProtocolError

# CRC test vectors of two packets built by ROBOTIS's DynamixelSDK (protocol2_packet_handler.py)
PING_ID1 = bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")
READ_132_4_ID1 = bytes.fromhex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15")
_SHORT = bytes.fromhex("FF FF FD 00 01 02 00 01")
SHORT_LEN = _SHORT + crc16(_SHORT).to_bytes(2, "little")


def test_hardware_md_ping_vector() -> None:
    assert ping_packet(1) == PING_ID1
    assert crc16(PING_ID1[:-2]) == 0x4E19


def test_hardware_md_read_vector() -> None:
    assert read_packet(1, 132, 4) == READ_132_4_ID1
    assert crc16(READ_132_4_ID1[:-2]) == 0x151D


def test_crc_continues_a_running_value() -> None:
    data = bytes(range(200))
    assert crc16(data[120:], crc16(data[:120])) == crc16(data)
    assert crc16(b"") == 0


def test_stuffing_inserts_fd_after_every_header_pattern_and_round_trips() -> None:
    body = b"\x03\xff\xff\xfd\x01\xff\xff\xfd"
    assert stuff(body) == b"\x03\xff\xff\xfd\xfd\x01\xff\xff\xfd\xfd"
    assert unstuff(stuff(body)) == body
    assert stuff(b"\xff\xff\xfd\xfd") == b"\xff\xff\xfd\xfd\xfd"
    assert unstuff(b"\xff\xff\xfd\xfd\xfd") == b"\xff\xff\xfd\xfd"


def test_unstuffing_an_unstuffed_header_is_a_protocol_error() -> None:
    with pytest.raises(ProtocolError):
        unstuff(b"\x01\xff\xff\xfd\x00")


def test_len_counts_stuffed_bytes() -> None:
    packet = write_packet(1, 116, b"\xff\xff\xfd\x00")
    assert packet[5] | packet[6] << 8 == len(packet) - 7
    assert b"\xff\xff\xfd\xfd" in packet[7:]
    decoded = decode_packet(packet)
    assert isinstance(decoded, InstructionPacket)
    assert parse_write(decoded).data == b"\xff\xff\xfd\x00"


def _sdk_bytes(servo_id: int, instruction: int, params: bytes) -> bytes:
    """The packet as dynamixel_sdk frames it: its addStuffing, then header and updateCRC as in its txPacket.

    (The SDK's txPacket itself drops the stuffed copy that addStuffing returns when stuffing lengthens a packet,
    so it sends such packets unstuffed; its addStuffing is the reference here.)
    """
    sdk = pytest.importorskip("dynamixel_sdk")
    handler = sdk.Protocol2PacketHandler()
    tx = [0] * (10 + len(params))
    tx[4] = servo_id
    tx[5] = (len(params) + 3) & 0xFF
    tx[6] = (len(params) + 3) >> 8
    tx[7] = instruction
    tx[8 : 8 + len(params)] = list(params)
    tx = handler.addStuffing(tx)
    tx[0:4] = [0xFF, 0xFF, 0xFD, 0x00]
    total = (tx[5] | tx[6] << 8) + 7
    crc = handler.updateCRC(0, tx, total - 2)
    tx[total - 2] = crc & 0xFF
    tx[total - 1] = crc >> 8
    return bytes(tx[:total])


@pytest.mark.parametrize(
    ("ours", "servo_id", "instruction", "params"),
    [
        (ping_packet(7), 7, 0x01, b""),
        (read_packet(2, 126, 10), 2, 0x02, bytes([126, 0, 10, 0])),
        (write_packet(1, 116, (2560).to_bytes(4, "little")), 1, 0x03, bytes([116, 0]) + (2560).to_bytes(4, "little")),
        (write_packet(1, 0, b"\xff\xff\xfd\x07"), 1, 0x03, bytes([0, 0]) + b"\xff\xff\xfd\x07"),
        (reboot_packet(3), 3, 0x08, b""),
        (sync_read_packet(126, 10, [1, 2]), BROADCAST_ID, 0x82, bytes([126, 0, 10, 0, 1, 2])),
        (
            sync_write_packet(116, 4, {1: b"\xff\xff\xfd\x00", 2: b"\x00\x08\x00\x00"}),
            BROADCAST_ID,
            0x83,
            bytes([116, 0, 4, 0, 1]) + b"\xff\xff\xfd\x00" + bytes([2, 0, 8, 0, 0]),
        ),
        (bulk_read_packet([(1, 132, 4), (2, 126, 2)]), BROADCAST_ID, 0x92, bytes([1, 132, 0, 4, 0, 2, 126, 0, 2, 0])),
        (bulk_write_packet([(1, 65, b"\x01")]), BROADCAST_ID, 0x93, bytes([1, 65, 0, 1, 0, 1])),
    ],
)
def test_encoders_match_the_vendor_sdk_byte_for_byte(ours: bytes, servo_id: int, instruction: int, params: bytes):
    assert ours == _sdk_bytes(servo_id, instruction, params)


def test_crc_matches_the_vendor_sdk_table() -> None:
    sdk = pytest.importorskip("dynamixel_sdk")
    handler = sdk.Protocol2PacketHandler()
    data = bytes((i * 37 + 11) % 256 for i in range(300))
    assert crc16(data) == handler.updateCRC(0, list(data), len(data))


def test_status_packet_round_trip_with_alert_and_error() -> None:
    flags = StatusFlags(alert=True, result=ResultError.DATA_RANGE)
    wire = status_packet(2, b"\x01\x02", flags=flags)
    assert wire[7] == 0x55 and wire[8] == 0x84
    decoded = decode_packet(wire)
    assert decoded == StatusPacket(2, flags, b"\x01\x02")
    assert not decoded.flags.ok and decoded.flags.alert
    assert decoded.flags.describe() == "data range error, alert"


@pytest.mark.parametrize(
    ("byte", "result", "label"),
    [
        (0x00, ResultError.NONE, "no error"),
        (0x01, ResultError.RESULT_FAIL, "result fail"),
        (0x02, ResultError.INSTRUCTION, "instruction error"),
        (0x03, ResultError.CRC, "CRC error"),
        (0x04, ResultError.DATA_RANGE, "data range error"),
        (0x05, ResultError.DATA_LENGTH, "data length error"),
        (0x06, ResultError.DATA_LIMIT, "data limit error"),
        (0x07, ResultError.ACCESS, "access error"),
    ],
)
def test_err_byte_low_bits_are_named(byte: int, result: ResultError, label: str) -> None:
    flags = StatusFlags.from_byte(byte)
    assert flags.result is result and not flags.alert
    assert flags.result.label == label
    assert StatusFlags.from_byte(byte | 0x80) == StatusFlags(alert=True, result=result)
    assert flags.to_byte() == byte


def test_alert_alone_is_still_a_carried_out_instruction() -> None:
    flags = StatusFlags.from_byte(0x80)
    assert flags.ok and flags.alert and flags.describe() == "alert"


def test_undefined_result_code_is_a_protocol_error() -> None:
    with pytest.raises(ProtocolError):
        StatusFlags.from_byte(0x09)


@pytest.mark.parametrize(
    "bad",
    [
        PING_ID1[:-1] + bytes([PING_ID1[-1] ^ 1]),  # CRC
        b"\xff\xff\xfe\x00" + PING_ID1[4:],  # header
        PING_ID1[:6],  # short
        PING_ID1 + b"\x00",  # LEN disagrees with the size
        bytes.fromhex("FF FF FD 00 01 02 00 01")
        + crc16(bytes.fromhex("FF FF FD 00 01 02 00 01")).to_bytes(2, "little"),
    ],
)
def test_decode_packet_refuses_broken_packets(bad: bytes) -> None:
    with pytest.raises(ProtocolError):
        decode_packet(bad)


def test_instruction_parameters_parse_back() -> None:
    read = decode_packet(read_packet(4, 132, 4))
    assert isinstance(read, InstructionPacket) and read.instruction == Instruction.READ
    assert parse_read(read).address == 132 and parse_read(read).length == 4
    sync_read = decode_packet(sync_read_packet(126, 10, [2, 1]))
    assert [(r.servo_id, r.address, r.length) for r in parse_sync_read(sync_read)] == [(2, 126, 10), (1, 126, 10)]
    sync_write = decode_packet(sync_write_packet(116, 4, {1: b"\x01\x02\x03\x04", 2: b"\x05\x06\x07\x08"}))
    assert [(w.servo_id, w.data) for w in parse_sync_write(sync_write)] == [
        (1, b"\x01\x02\x03\x04"),
        (2, b"\x05\x06\x07\x08"),
    ]
    bulk_read = decode_packet(bulk_read_packet([(1, 132, 4), (2, 70, 1)]))
    assert [(r.servo_id, r.address, r.length) for r in parse_bulk_read(bulk_read)] == [(1, 132, 4), (2, 70, 1)]
    bulk_write = decode_packet(bulk_write_packet([(1, 65, b"\x01"), (2, 116, b"\x00\x08\x00\x00")]))
    assert [(w.servo_id, w.address, w.data) for w in parse_bulk_write(bulk_write)] == [
        (1, 65, b"\x01"),
        (2, 116, b"\x00\x08\x00\x00"),
    ]


def test_malformed_parameters_are_protocol_errors() -> None:
    with pytest.raises(ProtocolError):
        parse_read(InstructionPacket(1, Instruction.READ, b"\x84\x00"))
    with pytest.raises(ProtocolError):
        parse_sync_write(InstructionPacket(BROADCAST_ID, Instruction.SYNC_WRITE, b"\x74\x00\x04\x00\x01\x02"))
    with pytest.raises(ProtocolError):
        parse_bulk_write(InstructionPacket(BROADCAST_ID, Instruction.BULK_WRITE, b"\x01\x41\x00\x05\x00\x01"))
    with pytest.raises(ProtocolError):
        sync_write_packet(116, 4, {1: b"\x00"})
    with pytest.raises(ProtocolError):
        read_packet(BROADCAST_ID, 0, 1)


def test_ping_reply_gives_model_and_firmware() -> None:
    reply = decode_packet(status_packet(1, b"\xfc\x03\x34"))
    assert isinstance(reply, StatusPacket)
    ping = parse_ping_reply(reply)
    assert ping.model_number == 1020 and ping.firmware_version == 52


def test_decoder_finds_split_packets_and_counts_drops() -> None:
    decoder = PacketDecoder()
    stream = b"\x00\x13" + PING_ID1 + b"\xff\xff\xfd" + READ_132_4_ID1
    packets = []
    for byte in stream:
        packets += decoder.feed(bytes([byte]))
    assert [p.instruction for p in packets] == [Instruction.PING, Instruction.READ]
    assert decoder.dropped_bytes == 5 and decoder.crc_errors == 0


def test_decoder_resynchronises_after_a_bad_crc() -> None:
    decoder = PacketDecoder()
    bad = PING_ID1[:-1] + bytes([PING_ID1[-1] ^ 0xFF])
    packets = decoder.feed(bad + READ_132_4_ID1)
    assert [p.instruction for p in packets] == [Instruction.READ]
    assert decoder.crc_errors == 1 and decoder.dropped_bytes == len(bad)


def test_decoder_resync_recovers_packets_behind_a_corrupted_length() -> None:
    decoder = PacketDecoder()
    corrupted = bytearray(PING_ID1)
    corrupted[6] = 0x03  # LEN 0x0303: waits for bytes that never come
    assert decoder.feed(bytes(corrupted) + READ_132_4_ID1) == []
    assert decoder.bytes_missing() > 0
    found = []
    while decoder.pending_bytes:
        found += decoder.resync()
    assert [p.instruction for p in found] == [Instruction.READ]


def test_bytes_missing_is_exact_once_len_arrived() -> None:
    decoder = PacketDecoder()
    wire = status_packet(1, bytes(10))
    decoder.feed(wire[:3])
    assert decoder.bytes_missing() == 8
    decoder.feed(wire[3:9])
    assert decoder.bytes_missing() == len(wire) - 9


# --------------------------------------------------------------------------------------------- XM430 table


@pytest.mark.parametrize(
    ("name", "address", "size"),
    [
        ("model_number", 0, 2),
        ("firmware_version", 6, 1),
        ("id", 7, 1),
        ("baud_rate", 8, 1),
        ("return_delay_time", 9, 1),
        ("drive_mode", 10, 1),
        ("operating_mode", 11, 1),
        ("homing_offset", 20, 4),
        ("current_limit", 38, 2),
        ("max_position_limit", 48, 4),
        ("min_position_limit", 52, 4),
        ("shutdown", 63, 1),
        ("torque_enable", 64, 1),
        ("led", 65, 1),
        ("status_return_level", 68, 1),
        ("hardware_error_status", 70, 1),
        ("bus_watchdog", 98, 1),
        ("goal_current", 102, 2),
        ("goal_velocity", 104, 4),
        ("profile_acceleration", 108, 4),
        ("profile_velocity", 112, 4),
        ("goal_position", 116, 4),
        ("moving", 122, 1),
        ("present_current", 126, 2),
        ("present_velocity", 128, 4),
        ("present_position", 132, 4),
        ("present_input_voltage", 144, 2),
        ("present_temperature", 146, 1),
    ],
)
def test_control_table_addresses(name: str, address: int, size: int) -> None:
    reg = xm430.register(name)
    assert (reg.address, reg.size) == (address, size)
    assert reg.area == ("eeprom" if address < 64 else "ram")


def test_control_table_access_signs_and_defaults() -> None:
    assert xm430.register("model_number").default == 1020 and xm430.register("model_number").access == "r"
    assert xm430.register("present_position").access == "r"
    assert xm430.register("goal_current").signed and xm430.register("present_current").signed
    watchdog = xm430.register("bus_watchdog")
    assert watchdog.signed and watchdog.decode(watchdog.encode(-1)) == -1 and watchdog.encode(-1) == b"\xff"
    assert xm430.register("present_current").decode(b"\xfe\xff") == -2
    assert xm430.register("current_limit").default == 1193
    registers = list(xm430.CONTROL_TABLE.values())
    assert all(a.end <= b.address for a, b in zip(registers, registers[1:], strict=False))


def test_table_lookups() -> None:
    assert xm430.block_span("present_current", "present_position") == (126, 10)
    assert [r.name for r in xm430.registers_overlapping(126, 10)] == [
        "present_current",
        "present_velocity",
        "present_position",
    ]
    assert xm430.register_at(116).name == "goal_position" and xm430.register_at(117) is None
    with pytest.raises(KeyError, match="goal_position"):
        xm430.register("goal_positon")
    memory = xm430.default_table()
    assert memory[0:2] == (1020).to_bytes(2, "little") and len(memory) == xm430.TABLE_SIZE
    block = bytes(memory[126:136])
    assert xm430.decode_block(block, 126, ["present_position"]) == {"present_position": 2048}


def test_unit_helpers() -> None:
    assert xm430.counts_from_radians(0.0) == 2048
    assert xm430.counts_from_radians(math.radians(45)) == 2560
    assert xm430.counts_from_radians(-math.radians(45)) == 1536
    assert xm430.radians_from_counts(3072) == pytest.approx(math.pi / 2)
    assert xm430.current_ma_from_units(119) == pytest.approx(320.11)
    assert xm430.current_units_from_ma(320.0) == 118
    assert xm430.watchdog_units_from_ms(100) == 5 and xm430.watchdog_units_from_ms(0) == 0
    assert xm430.watchdog_units_from_ms(10) == 1 and xm430.watchdog_units_from_ms(10_000) == 127


def test_hardware_error_bits_and_baud_rates() -> None:
    assert xm430.decode_hardware_error(0b100000) == ["overload"]
    assert xm430.decode_hardware_error(0b111101) == [
        "input_voltage",
        "overheating",
        "motor_encoder",
        "electrical_shock",
        "overload",
    ]
    assert xm430.encode_hardware_error(["overload", "overheating"]) == 0b100100
    with pytest.raises(ValueError, match="known"):
        xm430.encode_hardware_error(["overcurrent"])
    assert xm430.BAUD_RATES_BPS[3] == 1_000_000 and xm430.BAUD_RATES_BPS[6] == 4_000_000
    assert xm430.BAUD_RATES_BPS[7] == 4_500_000 and xm430.BAUD_RATES_BPS[0] == 9600
    assert 1060 in xm430.MODELS_WITHOUT_GOAL_CURRENT and xm430.model_name(1020) == "XM430-W350"
