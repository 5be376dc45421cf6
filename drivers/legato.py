"""The LEGATO gripper: two ROBOTIS XM430-W350 servos on Dynamixel Protocol 2.0, commanded by finger gap.

Each finger is a parallelogram linkage on one servo: with theta the finger angle (0 closed, positive opening),
``gap_mm = gap_a_mm * sin(theta) + gap_b_mm`` (stock pads: 160 sin(theta) - 9.5, about 104 mm open at 45 degrees).
Which ID is left and which sign opens are settings. The servos run in current-based position mode (Operating
Mode 5): they go to the goal position but never push with more than the goal current, which the driver sets from
the rig's force limit (``force_limit_n / 2 / finger_force_n_per_ma``, capped by ``goal_current_ceiling_ma`` and by
the servo's Current Limit).

One control step is one SYNC WRITE of both goal positions (only when a gap is commanded; the servos send no reply)
and one SYNC READ of present current, velocity and position of both (126..135), with no sleeping. A missing or
corrupted reply is retried (``retries``) and counted in :meth:`LegatoGripper.stats`; a servo that stays silent is a
DeviceTimeoutError. A status with the Alert bit is a latched hardware error: the driver reads Hardware Error Status,
leaves torque off and raises a DeviceFaultError naming the bits (``["overload"]``); only ``reboot()`` (or
``reboot_on_fault``) clears it. The Bus Watchdog is armed while the fingers move, so a host that stalls for longer
than ``watchdog_ms`` stops the servos; the driver reports that as a DeviceFaultError with bits ``["bus_watchdog"]``.

Open one from a rig file (``backend = "legato"``) or from Python::

    gripper = open_legato_gripper(port="/dev/serial/by-id/usb-FTDI_...", force_limit_n=10.0, left_id=1, right_id=2)
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any, Callable, Mapping, Sequence

import serial

from forcepool.drivers import safe_exit
from forcepool.drivers.interfaces import DeviceInfo, Gripper
from forcepool.drivers.legato_bus import NO_ANSWER_HINT, LegatoBus
from forcepool.drivers.legato_settings import WHAT, LegatoSettings
from forcepool.drivers.serial_port import open_serial
from forcepool.protocols import xm430
from forcepool.protocols.dynamixel import (
    StatusPacket,
    parse_ping_reply,
    ping_packet,
    read_packet,
    reboot_packet,
    sync_read_packet,
    sync_write_packet,
    write_packet,
)
from forcepool.protocols.errors import (
    ConfigurationError,
    DeviceError,
    DeviceFaultError,
    DeviceTimeoutError,
    ProtocolError,
)

_log = logging.getLogger(__name__)

FAULT_HINTS: dict[str, str] = {
    "overload": "a finger pushed harder than the servo can hold (a jam, or too high a goal current): free it, then "
    "call reboot() (or set reboot_on_fault = true)",
    "overheating": "let the servo cool down, lower the goal current, then reboot()",
    "input_voltage": "check the 12 V supply (it must stay within the servo's voltage limits), then reboot()",
    "electrical_shock": "power-cycle the servo; if it comes back, the motor or its driver may be damaged",
    "motor_encoder": "power-cycle the servo; if it comes back, the encoder may be damaged",
}
WATCHDOG_HINT = (
    "the host sent nothing for longer than watchdog_ms while the fingers moved, so the servos stopped: find what "
    "blocks the control loop, or raise watchdog_ms in the rig file (0 disables it); clear_watchdog() goes on"
)

_STATE_FIRST, _STATE_LAST = "present_current", "present_position"
_STATE_ADDRESS, _STATE_LENGTH = xm430.block_span(_STATE_FIRST, _STATE_LAST)  # 126, 10 bytes
_STATE_NAMES = ("present_current", "present_velocity", "present_position")
_GOAL = xm430.register("goal_position")
_WATCHDOG = xm430.register("bus_watchdog")
_TORQUE = xm430.register("torque_enable")
_OPEN_TOLERANCE_MM = 1.0
_REBOOT_WAIT_S = 2.0


class LegatoGripper(Gripper):
    """A LEGATO gripper on two XM430 servos; see the module docstring. Open it with :func:`open_legato_gripper`."""

    def __init__(
        self,
        settings: LegatoSettings,
        *,
        force_limit_n: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """Open the port, check both servos and configure them (torque off, mode 5, goal current, profile
        velocity, torque on). ``force_limit_n`` lowers the goal current below the ceiling; ``clock`` (seconds) times
        the host's silences against the Bus Watchdog (the emulator's clock, in tests)."""
        self.settings = settings
        self.force_limit_n = force_limit_n
        self._clock = clock
        self._ids = (settings.left_id, settings.right_id)
        self._signs = {settings.left_id: settings.left_open_sign, settings.right_id: settings.right_open_sign}
        self._sides = {settings.left_id: "left", settings.right_id: "right"}
        self._open_gap_mm = settings.gap_mm(math.radians(settings.open_angle_deg))
        self._min_gap_mm = settings.gap_mm(math.radians(settings.min_angle_deg))
        self._watchdog_units = xm430.watchdog_units_from_ms(settings.watchdog_ms)
        self._watchdog_armed = False
        self._watchdog_checked_s = clock()
        self._closed = False
        self._port: serial.SerialBase | None = None
        self._bus: LegatoBus | None = None
        self._models: dict[int, int] = {}
        self._firmware: dict[int, int] = {}
        self._goal_current_units = 0
        self._goal_gap_mm: float | None = None
        self._goal_counts: dict[int, int] = {}
        self._present: dict[int, dict[str, int]] = {}
        self._gap_mm = math.nan
        self._last_io_s = clock()
        self._faults: dict[int, list[str]] = {}
        self._state_request = sync_read_packet(_STATE_ADDRESS, _STATE_LENGTH, self._ids)
        self._state_expected = [(servo_id, _STATE_LENGTH) for servo_id in self._ids]
        # Torque off however the process ends but SIGKILL, SIGTERM and SIGHUP included (see safe_exit).
        safe_exit.register(self)
        try:
            self._port = open_serial(settings.port, settings.baud, timeout_s=settings.timeout_s, what=WHAT)
            self._bus = LegatoBus(self._port, settings.retries, settings.timeout_s)
            self._start()
        except BaseException:
            self.shutdown()
            raise

    # ------------------------------------------------------------------------------------ geometry

    def _counts_for_gap(self, gap_mm: float) -> dict[int, int]:
        theta = self.settings.angle_rad(gap_mm)
        return {servo_id: xm430.counts_from_radians(self._signs[servo_id] * theta) for servo_id in self._ids}

    def _gap_of_counts(self, servo_id: int, counts: int) -> float:
        return self.settings.gap_mm(self._signs[servo_id] * xm430.radians_from_counts(counts))

    @property
    def open_gap_mm(self) -> float:
        """The gap at open_angle_deg (about 104 mm for the stock LEGATO)."""
        return self._open_gap_mm

    @property
    def min_gap_mm(self) -> float:
        """The gap at min_angle_deg (negative: the compliant fingers squeeze past contact)."""
        return self._min_gap_mm

    @property
    def goal_current_ma(self) -> float:
        """The current ceiling the servos push with, in mA."""
        return xm430.current_ma_from_units(self._goal_current_units)

    # ------------------------------------------------------------------------------------ bus access

    def _need_bus(self) -> LegatoBus:
        if self._closed or self._bus is None:
            raise DeviceError(f"{WHAT}: already shut down", hint="open the gripper again")
        return self._bus

    def _transact(self, packet: bytes, expected: Sequence[tuple[int, int]], what: str) -> dict[int, StatusPacket]:
        try:
            return self._need_bus().transact(packet, expected, what)
        finally:
            self._last_io_s = self._clock()

    def _send(self, packet: bytes) -> None:
        self._need_bus().send(packet)
        self._last_io_s = self._clock()

    def read_register(self, servo_id: int, name: str) -> int:
        """One register of one servo, raw (for diagnostics); a refusal is a DeviceError naming the result."""
        reg = xm430.register(name)
        reply = self._transact(read_packet(servo_id, reg.address, reg.size), [(servo_id, reg.size)], f"read {name}")
        status = reply[servo_id]
        if not status.flags.ok:
            raise DeviceError(f"{WHAT}: servo {servo_id} refused to read {name}: {status.flags.result.label}")
        return reg.decode(status.params)

    def write_register(self, servo_id: int, name: str, value: int) -> None:
        """Write one register of one servo and check the reply; a refusal is a DeviceError naming the result.

        EEPROM registers (operating_mode, current_limit, baud_rate, ...) are refused while torque is on.
        """
        reg = xm430.register(name)
        try:
            data = reg.encode(value)
        except ValueError as error:
            raise ConfigurationError(f"{WHAT}: {name} = {value}: {error}") from error
        reply = self._transact(write_packet(servo_id, reg.address, data), [(servo_id, 0)], f"write {name}")
        status = reply[servo_id]
        if not status.flags.ok:
            hint = "EEPROM registers can only be written with torque off" if reg.area == "eeprom" else None
            raise DeviceError(
                f"{WHAT}: servo {servo_id} refused {name} = {value}: {status.flags.result.label}", hint=hint
            )

    def _sync_read(self, name_first: str, name_last: str, what: str) -> dict[int, StatusPacket]:
        address, length = xm430.block_span(name_first, name_last)
        replies = self._transact(sync_read_packet(address, length, self._ids), [(i, length) for i in self._ids], what)
        for servo_id in self._ids:
            flags = replies[servo_id].flags
            if not flags.ok:
                raise DeviceError(f"{WHAT}: servo {servo_id} refused {what}: {flags.result.label}")
        return replies

    def _sync_write(self, name: str, values: Mapping[int, int]) -> None:
        reg = xm430.register(name)
        self._send(sync_write_packet(reg.address, reg.size, {i: reg.encode(v) for i, v in values.items()}))

    # ------------------------------------------------------------------------------------ open

    def _start(self) -> None:
        for servo_id in self._ids:
            try:
                reply = self._transact(ping_packet(servo_id), [(servo_id, 3)], f"ping servo {servo_id}")[servo_id]
            except DeviceTimeoutError as error:
                raise DeviceTimeoutError(
                    f"{WHAT}: servo {servo_id} ({self._sides[servo_id]} finger) does not answer on "
                    f"{self.settings.port} at {self.settings.baud} bps",
                    hint=NO_ANSWER_HINT,
                ) from error
            ping = parse_ping_reply(reply)
            self._models[servo_id] = ping.model_number
            self._firmware[servo_id] = ping.firmware_version
            self._check_model(servo_id, ping.model_number)
            if reply.flags.alert:
                if self.settings.reboot_on_fault:
                    self._reboot_servo(servo_id)
                else:
                    self._raise_faults([servo_id])
        self._configure()

    def _check_model(self, servo_id: int, model_number: int) -> None:
        name = xm430.model_name(model_number)
        if model_number in xm430.MODELS_WITHOUT_GOAL_CURRENT:
            raise DeviceError(
                f"{WHAT}: servo {servo_id} is an {name}, which has no Goal Current register",
                hint="the LEGATO needs XM-series servos (XM430-W350): current-based position mode sets the grip force",
            )
        if model_number not in xm430.MODEL_NAMES:
            _log.warning("%s: servo %d reports unknown model %d; assuming an XM430 control table", WHAT, servo_id,
                         model_number)  # fmt: skip
        elif model_number != xm430.MODEL_NUMBER_XM430_W350:
            _log.warning("%s: servo %d is an %s, not the XM430-W350 the LEGATO is built with", WHAT, servo_id, name)

    def _configure(self) -> None:
        """Torque off, watchdog off, current-based position mode, goal current, profile velocity, torque on."""
        for servo_id in self._ids:
            self.write_register(servo_id, "torque_enable", 0)
            self.write_register(servo_id, "bus_watchdog", 0)
            if self.read_register(servo_id, "operating_mode") != xm430.OPERATING_MODE_CURRENT_BASED_POSITION:
                self.write_register(servo_id, "operating_mode", xm430.OPERATING_MODE_CURRENT_BASED_POSITION)
        self._watchdog_armed = False
        limits = [self.read_register(servo_id, "current_limit") for servo_id in self._ids]
        self._goal_current_units = self._goal_current_units_for(min(limits))
        for servo_id in self._ids:
            self.write_register(servo_id, "goal_current", self._goal_current_units)
            self.write_register(servo_id, "profile_velocity", self.settings.profile_velocity)
            self.write_register(servo_id, "torque_enable", 1)
        self._faults.clear()
        self.read_gap_mm()
        self._goal_counts = {i: self._present[i]["present_position"] for i in self._ids}

    def _goal_current_units_for(self, current_limit_units: int) -> int:
        ceiling_ma = self.settings.goal_current_ceiling_ma
        if self.force_limit_n is not None:
            ceiling_ma = min(ceiling_ma, self.force_limit_n / 2.0 / self.settings.finger_force_n_per_ma)
        units = min(xm430.current_units_from_ma(ceiling_ma), current_limit_units)
        if units <= 0:
            raise ConfigurationError(
                f"{WHAT}: the goal current comes out at {ceiling_ma:.1f} mA, below one 2.69 mA step",
                hint="raise force_limit_n or goal_current_ceiling_ma, or check finger_force_n_per_ma",
            )
        return units

    # ------------------------------------------------------------------------------------ control

    def command_gap(self, gap_mm: float) -> None:
        """Send both fingers toward ``gap_mm`` (clamped to [min_gap_mm, open_gap_mm]) in one sync write."""
        if not math.isfinite(gap_mm):
            raise ConfigurationError(f"{WHAT}: commanded gap {gap_mm!r} is not a number of millimetres")
        self._check_silence()
        gap = max(self._min_gap_mm, min(self._open_gap_mm, float(gap_mm)))
        goals = self._counts_for_gap(gap)
        if self._watchdog_units and not self._watchdog_armed and self._moves(goals):
            self._sync_write("bus_watchdog", {i: self._watchdog_units for i in self._ids})
            self._watchdog_armed = True
            self._watchdog_checked_s = self._clock()
        self._sync_write("goal_position", goals)
        self._goal_gap_mm = gap
        self._goal_counts = goals

    def _moves(self, goals: Mapping[int, int]) -> bool:
        return any(abs(goals[i] - self._present.get(i, {}).get("present_position", goals[i])) > 1 for i in self._ids)

    def read_gap_mm(self) -> float:
        """The mean gap of the two fingers now, from one sync read of present current, velocity and position."""
        self._check_silence()
        replies = self._transact(self._state_request, self._state_expected, "read of present state")
        for servo_id in self._ids:
            if not replies[servo_id].flags.ok:
                flags = replies[servo_id].flags
                raise DeviceError(f"{WHAT}: servo {servo_id} refused the read of present state: {flags.result.label}")
        alerted = [servo_id for servo_id in self._ids if replies[servo_id].flags.alert]
        if alerted:
            self._raise_faults(alerted)
        gaps = []
        for servo_id in self._ids:
            values = xm430.decode_block(replies[servo_id].params, _STATE_ADDRESS, _STATE_NAMES)
            self._present[servo_id] = values
            gaps.append(self._gap_of_counts(servo_id, values["present_position"]))
        self._gap_mm = sum(gaps) / len(gaps)
        if (
            self._watchdog_armed
            and self._goal_gap_mm is not None
            and self._goal_gap_mm >= self._open_gap_mm
            and abs(self._gap_mm - self._open_gap_mm) < _OPEN_TOLERANCE_MM
        ):
            self._disarm_watchdog()
        return self._gap_mm

    def finger_gaps_mm(self) -> tuple[float, float]:
        """The gap each finger alone would give (left, right) at the last read: a check of the calibration."""
        left, right = self._ids
        return (
            self._gap_of_counts(left, self._present[left]["present_position"]),
            self._gap_of_counts(right, self._present[right]["present_position"]),
        )

    def present_current_ma(self) -> tuple[float, float]:
        """Each servo's present current (left, right) in mA at the last read; signed, positive in +counts."""
        return tuple(  # type: ignore[return-value]
            xm430.current_ma_from_units(self._present.get(i, {}).get("present_current", 0)) for i in self._ids
        )

    # ------------------------------------------------------------------------------------ watchdog

    def _check_silence(self) -> None:
        """While armed, ask the servos whether the watchdog expired: after a silence longer than half its period,
        and otherwise once per period (a refused goal write gets no reply, so this is how an expiry is seen)."""
        if not self._watchdog_armed:
            return
        now = self._clock()
        period_s = self._watchdog_units * xm430.BUS_WATCHDOG_UNIT_MS / 1000.0
        if now - self._last_io_s > period_s / 2.0 or now - self._watchdog_checked_s > period_s:
            self._check_watchdog()

    def _check_watchdog(self) -> None:
        self._watchdog_checked_s = self._clock()
        replies = self._sync_read("bus_watchdog", "bus_watchdog", "read of the bus watchdog")
        expired = [i for i in self._ids if _WATCHDOG.decode(replies[i].params) == xm430.BUS_WATCHDOG_EXPIRED]
        alerted = [i for i in self._ids if replies[i].flags.alert]
        if alerted:
            self._raise_faults(alerted)
        if expired:
            ids = ", ".join(str(i) for i in expired)
            message = (
                f"{WHAT}: bus watchdog expired on servo {ids} (nothing sent for more than "
                f"{self._watchdog_units * xm430.BUS_WATCHDOG_UNIT_MS} ms while moving); the fingers stopped"
            )
            self._need_bus().last_error = message
            self._torque_off_quietly()
            raise DeviceFaultError(message, bits=["bus_watchdog"], hint=WATCHDOG_HINT)

    def _disarm_watchdog(self) -> None:
        self._check_watchdog()
        self._sync_write("bus_watchdog", {i: 0 for i in self._ids})
        self._watchdog_armed = False

    def clear_watchdog(self) -> None:
        """After a watchdog expiry: write 0 to the watchdog register (goal writes work again) and torque on."""
        for servo_id in self._ids:
            self.write_register(servo_id, "bus_watchdog", 0)
        self._watchdog_armed = False
        for servo_id in self._ids:
            self.write_register(servo_id, "torque_enable", 1)

    # ------------------------------------------------------------------------------------ faults

    def _raise_faults(self, servo_ids: Sequence[int]) -> None:
        faults: dict[int, list[str]] = {}
        for servo_id in servo_ids:
            try:
                value = self.read_register(servo_id, "hardware_error_status")
                faults[servo_id] = xm430.decode_hardware_error(value) or ["unknown"]
            except DeviceError as error:
                _log.error("%s: reading the hardware error of servo %d failed: %s", WHAT, servo_id, error)
                faults[servo_id] = ["unknown"]
        self._faults.update(faults)
        self._torque_off_quietly()
        bits = sorted({bit for names in faults.values() for bit in names})
        described = "; ".join(
            f"servo {i} ({self._sides[i]}): {', '.join(names)}" for i, names in sorted(faults.items())
        )
        message = f"{WHAT}: hardware error, {described}; torque is off"
        if self._bus is not None:
            self._bus.last_error = message
        if self.settings.reboot_on_fault:
            try:
                self.reboot()
                message += " (rebooted, as reboot_on_fault asks)"
            except DeviceError as error:
                _log.error("%s: reboot after the fault failed: %s", WHAT, error)
        hint = "; ".join(FAULT_HINTS.get(bit, "power-cycle the servo") for bit in bits)
        raise DeviceFaultError(message, bits=bits, hint=hint)

    def _torque_off_quietly(self) -> None:
        """Torque off on both servos, each write confirmed (after a fault; a failure is logged, not raised)."""
        for servo_id in self._ids:
            try:
                self.write_register(servo_id, "torque_enable", 0)
            except DeviceError as error:
                _log.error("%s: torque off of servo %d failed: %s", WHAT, servo_id, error)

    def _reboot_servo(self, servo_id: int) -> None:
        self._transact(reboot_packet(servo_id), [(servo_id, 0)], f"reboot servo {servo_id}")
        deadline = time.monotonic() + _REBOOT_WAIT_S
        while True:
            try:
                self._transact(ping_packet(servo_id), [(servo_id, 3)], f"ping servo {servo_id} after reboot")
                return
            except DeviceTimeoutError:
                if time.monotonic() > deadline:
                    raise

    def reboot(self) -> None:
        """REBOOT both servos (clearing latched hardware errors and the watchdog) and configure them again."""
        for servo_id in self._ids:
            self._reboot_servo(servo_id)
        self._watchdog_armed = False
        self._configure()

    # ------------------------------------------------------------------------------------ device

    def info(self) -> DeviceInfo:
        """Model, port, IDs, firmware and the force settings."""
        models = sorted({xm430.model_name(m) for m in self._models.values()}) or ["XM430-W350"]
        details = {
            "port": self.settings.port,
            "baud": str(self.settings.baud),
            "ids": f"left {self.settings.left_id}, right {self.settings.right_id}",
            "firmware": ", ".join(str(self._firmware.get(i, "?")) for i in self._ids),
            "goal_current_ma": f"{self.goal_current_ma:.1f}",
            "open_gap_mm": f"{self._open_gap_mm:.1f}",
            "min_gap_mm": f"{self._min_gap_mm:.1f}",
            "gap_calibration": f"{self.settings.gap_a_mm} sin(theta) + {self.settings.gap_b_mm}",
            "watchdog_ms": str(self._watchdog_units * xm430.BUS_WATCHDOG_UNIT_MS),
        }
        return DeviceInfo(kind="gripper", backend="legato", model=f"LEGATO ({' + '.join(models)})", details=details)

    def stats(self) -> dict[str, float | int | str]:
        """Transactions, retries, timeouts, CRC errors, dropped bytes, the last error and the present currents."""
        stats: dict[str, float | int | str] = {}
        if self._bus is not None:
            stats.update(self._bus.counts)
            stats["dropped_bytes"] = self._bus.decoder.dropped_bytes
            stats["last_error"] = self._bus.last_error
        left, right = self.present_current_ma()
        stats["present_current_ma_left"] = left
        stats["present_current_ma_right"] = right
        for servo_id, side in zip(self._ids, ("left", "right"), strict=True):
            units = self._present.get(servo_id, {}).get("present_velocity", 0)
            stats[f"present_velocity_rpm_{side}"] = xm430.velocity_rpm_from_units(units)
        stats["goal_current_ma"] = self.goal_current_ma
        stats["watchdog_armed"] = int(self._watchdog_armed)
        return stats

    def shutdown(self) -> None:
        """Torque off and watchdog off on both servos, then close the port. Safe twice; logs rather than raises."""
        if self._closed:
            return
        self._closed = True
        safe_exit.unregister(self)
        port, bus = self._port, self._bus
        if port is None:
            return
        if bus is not None:
            try:
                torque = {i: _TORQUE.encode(0) for i in self._ids}
                bus.send(sync_write_packet(_TORQUE.address, _TORQUE.size, torque))
                watchdog = {i: _WATCHDOG.encode(0) for i in self._ids}
                bus.send(sync_write_packet(_WATCHDOG.address, _WATCHDOG.size, watchdog))
                port.flush()
            except (DeviceError, ProtocolError, serial.SerialException, OSError) as error:
                _log.error("%s: torque off at shutdown failed: %s", WHAT, error)
        try:
            port.close()
        except (serial.SerialException, OSError) as error:
            _log.error("%s: closing %s failed: %s", WHAT, self.settings.port, error)


def open_legato_gripper(
    *, force_limit_n: float, clock: Callable[[], float] | None = None, where: str | None = None, **settings: Any
) -> LegatoGripper:
    """Open a LEGATO gripper from rig-file settings (see :class:`LegatoSettings`) and the rig's force limit in N.

    ``clock`` (seconds; default time.monotonic) is what the driver times silences against the Bus Watchdog with:
    an emulated rig passes the clock its servo emulator runs on. ``where`` names the settings' source in an error
    (a rig file's table; default "LEGATO gripper").
    """
    return LegatoGripper(
        LegatoSettings.from_settings(settings, where), force_limit_n=force_limit_n, clock=clock or time.monotonic
    )
