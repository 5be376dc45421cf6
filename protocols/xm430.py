"""The ROBOTIS XM430-W350 control table as data, and the unit conversions a driver needs.

Source: ROBOTIS e-Manual, docs/en/dxl/x/xm430-w350.md (firmware v38+). The emulator builds its register memory
from :data:`CONTROL_TABLE` (defaults, ranges, access), and the LEGATO driver addresses registers by name through it,
so the two cannot disagree on an address. Pure data and arithmetic: no I/O.

Values on the wire are little-endian; ``signed`` registers are two's complement. ``unit_scale`` times the raw value
gives the value in ``unit`` (Present Current 2.69 mA per unit, Present Position 0.088 degree per count, ...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Literal

MODEL_NUMBER_XM430_W350 = 1020

MODEL_NAMES: dict[int, str] = {
    1000: "XH430-W350",
    1010: "XH430-W210",
    1020: "XM430-W350",
    1030: "XM430-W210",
    1040: "XH430-V350",
    1050: "XH430-V210",
    1060: "XL430-W250",
    1070: "XC430-W150",
    1080: "XC430-W240",
    1090: "2XL430-W250",
    1100: "XH540-W270",
    1110: "XH540-W150",
    1120: "XM540-W270",
    1130: "XM540-W150",
    1140: "XH540-V270",
    1150: "XH540-V150",
}
"""Model numbers (register 0) of the X series, as the e-Manual lists them."""

MODELS_WITHOUT_GOAL_CURRENT: frozenset[int] = frozenset({1060, 1070, 1080, 1090})
"""X-series models with no Goal Current register (XL430, XC430, 2XL430): no current-based position mode."""

CURRENT_UNIT_MA = 2.69
"""Milliamperes per unit of Goal Current, Present Current and Current Limit."""

VELOCITY_UNIT_RPM = 0.229
"""Revolutions per minute per unit of Present Velocity, Profile Velocity and Velocity Limit."""

COUNTS_PER_REVOLUTION = 4096
CENTER_COUNTS = 2048
"""Present Position at theta = 0 (the LEGATO fingers are closed there)."""

BUS_WATCHDOG_UNIT_MS = 20
BUS_WATCHDOG_EXPIRED = -1
"""What Bus Watchdog (98) reads after it expired; writing 0 clears it."""

BAUD_RATES_BPS: dict[int, int] = {
    0: 9_600,
    1: 57_600,
    2: 115_200,
    3: 1_000_000,
    4: 2_000_000,
    5: 3_000_000,
    6: 4_000_000,
    7: 4_500_000,
}
"""Baud Rate (8) register values and the bit rates they select."""

HARDWARE_ERROR_BITS: dict[int, str] = {
    0: "input_voltage",
    2: "overheating",
    3: "motor_encoder",
    4: "electrical_shock",
    5: "overload",
}
"""Hardware Error Status (70) bit numbers and their names."""

OPERATING_MODES: dict[int, str] = {
    0: "current",
    1: "velocity",
    3: "position",
    4: "extended_position",
    5: "current_based_position",
    16: "pwm",
}
"""Operating Mode (11) values."""

OPERATING_MODE_CURRENT_BASED_POSITION = 5

Area = Literal["eeprom", "ram"]
Access = Literal["r", "rw"]


@dataclass(frozen=True)
class Register:
    """One control table item.

    ``area`` "eeprom" items keep their value over a reboot and can only be written with torque off; ``access`` "r"
    items are read-only. ``default`` is a fresh servo's value; ``minimum`` and ``maximum`` its fixed range (None:
    the whole size, or a range set by a limit register). ``unit_scale`` converts a raw value to ``unit``.
    """

    name: str
    address: int
    size: int
    area: Area
    access: Access
    signed: bool = False
    unit: str = ""
    unit_scale: float = 1.0
    default: int = 0
    minimum: int | None = None
    maximum: int | None = None

    @property
    def end(self) -> int:
        """The address just past this register."""
        return self.address + self.size

    @property
    def writable(self) -> bool:
        """Whether the register can be written at all."""
        return self.access == "rw"

    def encode(self, value: int) -> bytes:
        """``value`` as this register's little-endian bytes; a value that does not fit is a ValueError."""
        return encode_value(value, self.size, signed=self.signed)

    def decode(self, data: bytes) -> int:
        """The value of this register's little-endian bytes."""
        if len(data) != self.size:
            raise ValueError(f"{self.name}: {len(data)} bytes, expected {self.size}")
        return int.from_bytes(data, "little", signed=self.signed)

    def in_range(self, value: int) -> bool:
        """Whether ``value`` is within the register's fixed range."""
        low = self.minimum if self.minimum is not None else _type_min(self.size, self.signed)
        high = self.maximum if self.maximum is not None else _type_max(self.size, self.signed)
        return low <= value <= high


def _type_min(size: int, signed: bool) -> int:
    return -(1 << (8 * size - 1)) if signed else 0


def _type_max(size: int, signed: bool) -> int:
    return (1 << (8 * size - 1)) - 1 if signed else (1 << (8 * size)) - 1


def encode_value(value: int, size: int, *, signed: bool) -> bytes:
    """``value`` as ``size`` little-endian bytes (two's complement when ``signed``)."""
    try:
        return int(value).to_bytes(size, "little", signed=signed)
    except OverflowError as error:
        kind = "signed" if signed else "unsigned"
        raise ValueError(f"{value} does not fit in {size} {kind} bytes") from error


def decode_value(data: bytes, *, signed: bool) -> int:
    """The value of little-endian ``data`` (two's complement when ``signed``)."""
    return int.from_bytes(data, "little", signed=signed)


def _r(name: str, address: int, size: int, area: Area, access: Access, **extra: object) -> Register:
    return Register(name, address, size, area, access, **extra)  # type: ignore[arg-type]


_HOM = 1_044_479  # Homing Offset range: +-1044479 counts

_REGISTERS: tuple[Register, ...] = (
    # EEPROM: kept over a reboot, writable only with torque off
    _r("model_number", 0, 2, "eeprom", "r", default=MODEL_NUMBER_XM430_W350),
    _r("model_information", 2, 4, "eeprom", "r"),
    _r("firmware_version", 6, 1, "eeprom", "r", default=52),
    _r("id", 7, 1, "eeprom", "rw", default=1, minimum=0, maximum=252),
    _r("baud_rate", 8, 1, "eeprom", "rw", default=3, minimum=0, maximum=7),
    _r("return_delay_time", 9, 1, "eeprom", "rw", unit="us", unit_scale=2.0, default=250, maximum=254),
    _r("drive_mode", 10, 1, "eeprom", "rw", default=0, maximum=13),
    _r("operating_mode", 11, 1, "eeprom", "rw", default=3, maximum=16),
    _r("secondary_id", 12, 1, "eeprom", "rw", default=255),
    _r("protocol_type", 13, 1, "eeprom", "rw", default=2, minimum=1, maximum=2),
    _r("homing_offset", 20, 4, "eeprom", "rw", signed=True, unit="deg", unit_scale=0.088, minimum=-_HOM, maximum=_HOM),
    _r("moving_threshold", 24, 4, "eeprom", "rw", unit="rpm", unit_scale=VELOCITY_UNIT_RPM, default=10, maximum=1023),
    _r("temperature_limit", 31, 1, "eeprom", "rw", unit="degC", default=80, maximum=100),
    _r("max_voltage_limit", 32, 2, "eeprom", "rw", unit="V", unit_scale=0.1, default=160, minimum=95, maximum=160),
    _r("min_voltage_limit", 34, 2, "eeprom", "rw", unit="V", unit_scale=0.1, default=95, minimum=95, maximum=160),
    _r("pwm_limit", 36, 2, "eeprom", "rw", unit="%", unit_scale=0.113, default=885, maximum=885),
    _r("current_limit", 38, 2, "eeprom", "rw", unit="mA", unit_scale=CURRENT_UNIT_MA, default=1193, maximum=1193),
    _r("velocity_limit", 44, 4, "eeprom", "rw", unit="rpm", unit_scale=VELOCITY_UNIT_RPM, default=200, maximum=1023),
    _r("max_position_limit", 48, 4, "eeprom", "rw", unit="count", default=4095, maximum=4095),
    _r("min_position_limit", 52, 4, "eeprom", "rw", unit="count", default=0, maximum=4095),
    _r("startup_configuration", 60, 1, "eeprom", "rw", default=0, maximum=3),
    _r("shutdown", 63, 1, "eeprom", "rw", default=52),
    # RAM: back to the defaults on a reboot
    _r("torque_enable", 64, 1, "ram", "rw", maximum=1),
    _r("led", 65, 1, "ram", "rw", maximum=1),
    _r("status_return_level", 68, 1, "ram", "rw", default=2, maximum=2),
    _r("registered_instruction", 69, 1, "ram", "r"),
    _r("hardware_error_status", 70, 1, "ram", "r"),
    _r("velocity_i_gain", 76, 2, "ram", "rw", default=1920, maximum=16383),
    _r("velocity_p_gain", 78, 2, "ram", "rw", default=100, maximum=16383),
    _r("position_d_gain", 80, 2, "ram", "rw", default=0, maximum=16383),
    _r("position_i_gain", 82, 2, "ram", "rw", default=0, maximum=16383),
    _r("position_p_gain", 84, 2, "ram", "rw", default=800, maximum=16383),
    _r("feedforward_2nd_gain", 88, 2, "ram", "rw", default=0, maximum=16383),
    _r("feedforward_1st_gain", 90, 2, "ram", "rw", default=0, maximum=16383),
    _r("bus_watchdog", 98, 1, "ram", "rw", signed=True, unit="ms", unit_scale=20, minimum=0, maximum=127),
    _r("goal_pwm", 100, 2, "ram", "rw", signed=True, unit="%", unit_scale=0.113, minimum=-885, maximum=885),
    _r("goal_current", 102, 2, "ram", "rw", signed=True, unit="mA", unit_scale=CURRENT_UNIT_MA, default=1193),
    _r("goal_velocity", 104, 4, "ram", "rw", signed=True, unit="rpm", unit_scale=VELOCITY_UNIT_RPM),
    _r("profile_acceleration", 108, 4, "ram", "rw", unit="rev/min2", unit_scale=214.577, maximum=32767),
    _r("profile_velocity", 112, 4, "ram", "rw", unit="rpm", unit_scale=VELOCITY_UNIT_RPM, maximum=32767),
    _r("goal_position", 116, 4, "ram", "rw", signed=True, unit="count", default=CENTER_COUNTS),
    _r("realtime_tick", 120, 2, "ram", "r", unit="ms", maximum=32767),
    _r("moving", 122, 1, "ram", "r"),
    _r("moving_status", 123, 1, "ram", "r"),
    _r("present_pwm", 124, 2, "ram", "r", signed=True, unit="%", unit_scale=0.113),
    _r("present_current", 126, 2, "ram", "r", signed=True, unit="mA", unit_scale=CURRENT_UNIT_MA),
    _r("present_velocity", 128, 4, "ram", "r", signed=True, unit="rpm", unit_scale=VELOCITY_UNIT_RPM),
    _r("present_position", 132, 4, "ram", "r", signed=True, unit="count", default=CENTER_COUNTS),
    _r("velocity_trajectory", 136, 4, "ram", "r", signed=True, unit="rpm", unit_scale=VELOCITY_UNIT_RPM),
    _r("position_trajectory", 140, 4, "ram", "r", signed=True, unit="count"),
    _r("present_input_voltage", 144, 2, "ram", "r", unit="V", unit_scale=0.1, default=120),
    _r("present_temperature", 146, 1, "ram", "r", unit="degC", default=30),
    _r("backup_ready", 147, 1, "ram", "r"),
)

CONTROL_TABLE: dict[str, Register] = {register.name: register for register in _REGISTERS}
"""Every register by name, in address order."""

TABLE_SIZE = max(register.end for register in _REGISTERS)
"""The bytes of control table modelled here (0..147); the real table goes on with indirect addresses to 661."""

GOAL_REGISTERS: frozenset[str] = frozenset({"goal_pwm", "goal_current", "goal_velocity", "goal_position"})
"""The registers a Bus Watchdog expiry makes read-only until the watchdog register is written 0."""

_BY_ADDRESS: dict[int, Register] = {register.address: register for register in _REGISTERS}


def register(name: str) -> Register:
    """The register called ``name``; an unknown name is a KeyError listing the known ones."""
    try:
        return CONTROL_TABLE[name]
    except KeyError:
        raise KeyError(f"no XM430 register {name!r}; known: {', '.join(CONTROL_TABLE)}") from None


def register_at(address: int) -> Register | None:
    """The register starting at ``address``, or None."""
    return _BY_ADDRESS.get(address)


def registers_overlapping(address: int, length: int) -> list[Register]:
    """The registers that share at least one byte with ``[address, address + length)``, in address order."""
    end = address + length
    return [r for r in _REGISTERS if r.address < end and address < r.end]


def block_span(first: str, last: str) -> tuple[int, int]:
    """``(address, length)`` of the block from register ``first`` through register ``last`` (for sync reads)."""
    start, stop = register(first), register(last)
    return start.address, stop.end - start.address


def decode_block(data: bytes, address: int, names: Iterable[str]) -> dict[str, int]:
    """Values of the registers ``names`` from ``data``, a block read starting at ``address``."""
    values = {}
    for name in names:
        reg = register(name)
        offset = reg.address - address
        if offset < 0 or offset + reg.size > len(data):
            raise ValueError(f"{name} is not inside the {len(data)}-byte block at {address}")
        values[name] = int.from_bytes(data[offset : offset + reg.size], "little", signed=reg.signed)
    return values


def default_table() -> bytearray:
    """A fresh servo's control table memory (every register at its default, reserved bytes 0)."""
    memory = bytearray(TABLE_SIZE)
    for reg in _REGISTERS:
        memory[reg.address : reg.end] = reg.encode(reg.default)
    return memory


# ------------------------------------------------------------------------------------------------- units


def counts_from_radians(theta_rad: float) -> int:
    """Present/Goal Position counts for a shaft angle (0 rad = 2048 counts, 4096 counts per turn), rounded."""
    return CENTER_COUNTS + round(COUNTS_PER_REVOLUTION * theta_rad / (2.0 * math.pi))


def radians_from_counts(counts: int) -> float:
    """The shaft angle of a position in counts (2048 counts = 0 rad)."""
    return (counts - CENTER_COUNTS) * 2.0 * math.pi / COUNTS_PER_REVOLUTION



def current_ma_from_units(units: int) -> float:
    """Milliamperes of a Goal Current / Present Current / Current Limit value."""
    return units * CURRENT_UNIT_MA


def current_units_from_ma(current_ma: float) -> int:
    """The largest current value (in 2.69 mA units) not above ``current_ma`` (toward zero for a negative one)."""
    return int(current_ma / CURRENT_UNIT_MA)


def velocity_rpm_from_units(units: int) -> float:
    """Revolutions per minute of a Present Velocity / Profile Velocity value."""
    return units * VELOCITY_UNIT_RPM


def watchdog_units_from_ms(period_ms: float) -> int:
    """The Bus Watchdog value (20 ms units, 1..127) for a period, rounded up; 0 ms (off) is 0."""
    if period_ms <= 0:
        return 0
    return max(1, min(127, math.ceil(period_ms / BUS_WATCHDOG_UNIT_MS)))


def decode_hardware_error(value: int) -> list[str]:
    """The names of the bits set in a Hardware Error Status value (an undefined bit is "bit<n>")."""
    return [HARDWARE_ERROR_BITS.get(bit, f"bit{bit}") for bit in range(8) if value & (1 << bit)]


def encode_hardware_error(names: Iterable[str]) -> int:
    """The Hardware Error Status value with the named bits set; an unknown name is a ValueError."""
    by_name = {name: bit for bit, name in HARDWARE_ERROR_BITS.items()}
    value = 0
    for name in names:
        if name not in by_name:
            raise ValueError(f"unknown hardware error {name!r}; known: {', '.join(by_name)}")
        value |= 1 << by_name[name]
    return value


def model_name(model_number: int) -> str:
    """The product name of a model number ("XM430-W350"), or "model <n>" when unknown."""
    return MODEL_NAMES.get(model_number, f"model {model_number}")
