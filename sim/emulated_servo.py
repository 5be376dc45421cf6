"""One emulated XM430-W350 servo: its control table memory (:mod:`forcepool.protocols.xm430`) and the rules the
servo enforces on it (EEPROM writable only with torque off, read-only registers refused, value limits, the latched
hardware error and its Alert bit, the Bus Watchdog), and its kinematic motion. No I/O: the bus,
:class:`forcepool.sim.dynamixel_emulator.DynamixelBusEmulator`, serves it on a pseudo-terminal.
"""

from __future__ import annotations

from typing import Iterable

from forcepool.protocols import xm430
from forcepool.protocols.dynamixel import ResultError, StatusFlags

NO_LOAD_CURRENT_UNITS = 4
"""Present Current (2.69 mA units) of a servo holding still without load, in the kinematic physics."""

MOVING_CURRENT_UNITS = 25
"""Present Current of a servo moving without load, in the kinematic physics."""

# The operating modes in which Goal Current caps the motor current (current control, current-based position).
_CURRENT_LIMITED_MODES = {0, 5}


class EmulatedServo:
    """One XM430-W350: its control table memory and the rules it enforces. Not thread-safe; the bus locks it."""

    def __init__(self, servo_id: int, *, model_number: int = xm430.MODEL_NUMBER_XM430_W350, firmware_version: int = 52):
        """A fresh servo with ID ``servo_id`` (defaults like a new XM430, baud register 3 as on the LEGATO)."""
        self.memory = xm430.default_table()
        self._put("id", servo_id)
        self._put("model_number", model_number)
        self._put("firmware_version", firmware_version)
        self.answering = True
        self.last_instruction_s = 0.0
        self.position_counts = float(self.get("present_position"))

    @property
    def servo_id(self) -> int:
        """The servo's current ID (register 7)."""
        return self.get("id")

    def get(self, name: str) -> int:
        """A register's raw value."""
        reg = xm430.register(name)
        return int.from_bytes(self.memory[reg.address : reg.end], "little", signed=reg.signed)

    def _put(self, name: str, value: int) -> None:
        reg = xm430.register(name)
        self.memory[reg.address : reg.end] = reg.encode(value)

    def set(self, name: str, value: int) -> None:
        """Set a register's raw value, bypassing every access rule (for couplings and tests)."""
        self._put(name, value)
        if name == "present_position":
            self.position_counts = float(value)

    @property
    def flags(self) -> StatusFlags:
        """The ERR byte this servo puts in a successful status (the Alert bit when a hardware error is latched)."""
        return StatusFlags(alert=self.get("hardware_error_status") != 0)

    @property
    def watchdog_expired(self) -> bool:
        """Whether the Bus Watchdog has expired (register 98 reads -1) and goal writes are refused."""
        return self.get("bus_watchdog") == xm430.BUS_WATCHDOG_EXPIRED

    def read(self, address: int, length: int) -> tuple[ResultError, bytes]:
        """The result of a READ: the bytes, or an error and no bytes."""
        if length <= 0:
            return ResultError.DATA_LENGTH, b""
        if address < 0 or address + length > xm430.TABLE_SIZE:
            return ResultError.ACCESS, b""
        return ResultError.NONE, bytes(self.memory[address : address + length])

    def write(self, address: int, data: bytes, now_s: float) -> ResultError:
        """Carry out a WRITE as the servo does (all of it or nothing), returning the result to report."""
        if not data:
            return ResultError.DATA_LENGTH
        end = address + len(data)
        if address < 0 or end > xm430.TABLE_SIZE:
            return ResultError.ACCESS
        registers = xm430.registers_overlapping(address, len(data))
        if not registers:
            return ResultError.ACCESS
        if any(reg.address < address or reg.end > end for reg in registers):
            return ResultError.DATA_LENGTH
        if any(not reg.writable for reg in registers):
            return ResultError.ACCESS
        if self.get("torque_enable") and any(reg.area == "eeprom" for reg in registers):
            return ResultError.ACCESS
        values = {reg.name: reg.decode(data[reg.address - address : reg.end - address]) for reg in registers}
        result = self._check_values(values)
        if result is not ResultError.NONE:
            return result
        torque_was_on = self.get("torque_enable")
        for name, value in values.items():
            self._put(name, value)
        if "torque_enable" in values and values["torque_enable"] and not torque_was_on:
            self._put("goal_position", self.get("present_position"))
            self.last_instruction_s = now_s
        if "bus_watchdog" in values:
            self.last_instruction_s = now_s
        return ResultError.NONE

    def _check_values(self, values: dict[str, int]) -> ResultError:
        if self.watchdog_expired and xm430.GOAL_REGISTERS & values.keys():
            return ResultError.DATA_RANGE
        for name, value in values.items():
            if not xm430.register(name).in_range(value):
                return ResultError.DATA_RANGE
        if "operating_mode" in values and values["operating_mode"] not in xm430.OPERATING_MODES:
            return ResultError.DATA_RANGE

        def limit(name: str) -> int:
            return values.get(name, self.get(name))

        if "goal_current" in values and abs(values["goal_current"]) > limit("current_limit"):
            return ResultError.DATA_LIMIT
        if "goal_velocity" in values and abs(values["goal_velocity"]) > limit("velocity_limit"):
            return ResultError.DATA_LIMIT
        if "goal_position" in values and limit("operating_mode") == 3:
            if not limit("min_position_limit") <= values["goal_position"] <= limit("max_position_limit"):
                return ResultError.DATA_LIMIT
        if values.get("torque_enable") and self.get("hardware_error_status"):
            return ResultError.RESULT_FAIL  # torque stays off until a REBOOT
        return ResultError.NONE

    def reboot(self, now_s: float) -> None:
        """REBOOT: clear the hardware error, RAM back to its defaults (torque off); EEPROM and the shaft stay."""
        present = {name: self.get(name) for name in ("present_position", "present_input_voltage")}
        for reg in xm430.CONTROL_TABLE.values():
            if reg.area == "ram":
                self.memory[reg.address : reg.end] = reg.encode(reg.default)
        for name, value in present.items():
            self._put(name, value)
        self._put("goal_position", present["present_position"])
        self._put("goal_current", self.get("current_limit"))
        self.last_instruction_s = now_s

    def hardware_fault(self, bits: Iterable[str]) -> None:
        """Latch a hardware error: Hardware Error Status set, torque off, Alert in every status until REBOOT."""
        self._put("hardware_error_status", self.get("hardware_error_status") | xm430.encode_hardware_error(bits))
        self._put("torque_enable", 0)
        self._stop_here()

    def _stop_here(self) -> None:
        self._put("goal_position", self.get("present_position"))
        self._put("goal_velocity", 0)
        self._put("present_velocity", 0)
        self._put("moving", 0)

    def check_watchdog(self, now_s: float) -> None:
        """Expire the Bus Watchdog when armed, torque on, and no instruction came within its period."""
        units = self.get("bus_watchdog")
        if units <= 0 or not self.get("torque_enable"):
            return
        if now_s - self.last_instruction_s > units * xm430.BUS_WATCHDOG_UNIT_MS / 1000.0:
            self._put("bus_watchdog", xm430.BUS_WATCHDOG_EXPIRED)
            self._stop_here()

    def move(self, dt_s: float) -> None:
        """Kinematic physics: Present Position toward Goal Position at Profile Velocity for ``dt_s`` seconds."""
        if dt_s <= 0:
            return
        torque = self.get("torque_enable") and not self.get("hardware_error_status")
        goal = self.get("goal_position")
        speed_units = self.get("profile_velocity") or self.get("velocity_limit")
        speed_counts_s = speed_units * xm430.VELOCITY_UNIT_RPM / 60.0 * xm430.COUNTS_PER_REVOLUTION
        delta = goal - self.position_counts
        if not torque or delta == 0:
            self._put("present_velocity", 0)
            self._put("moving", 0)
            self._put("present_current", NO_LOAD_CURRENT_UNITS if torque else 0)
            return
        step = min(abs(delta), speed_counts_s * dt_s)
        direction = 1 if delta > 0 else -1
        self.position_counts += direction * step
        if abs(goal - self.position_counts) < 1e-9:
            self.position_counts = float(goal)
        self._put("present_position", round(self.position_counts))
        arrived = self.position_counts == goal
        still_moving = abs(goal - self.position_counts) > self.get("moving_threshold")
        self._put("moving", 1 if still_moving else 0)
        velocity_units = round(direction * step / dt_s / xm430.COUNTS_PER_REVOLUTION * 60.0 / xm430.VELOCITY_UNIT_RPM)
        self._put("present_velocity", 0 if arrived else velocity_units)
        current = NO_LOAD_CURRENT_UNITS if arrived else direction * MOVING_CURRENT_UNITS
        if self.get("operating_mode") in _CURRENT_LIMITED_MODES:
            ceiling = abs(self.get("goal_current"))
            current = max(-ceiling, min(ceiling, current))
        self._put("present_current", current)
