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

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import serial

from forcepool.drivers import safe_exit
from forcepool.drivers.device_settings import reject_unknown_settings
from forcepool.drivers.interfaces import DeviceInfo, Gripper
from forcepool.drivers.serial_port import open_serial
from forcepool.protocols import xm430
from forcepool.protocols.dynamixel import (
    PacketDecoder,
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

WHAT = "LEGATO gripper"

NO_ANSWER_HINT = (
    "check the 12 V supply to the servos, the servo IDs (left_id, right_id) and the baud rate "
    "(LEGATO 1 Mbps = register 3, FORTE 4 Mbps = register 6); the Dynamixel Wizard can scan the bus"
)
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
_STATUS_MIN_BYTES = 11
_OPEN_TOLERANCE_MM = 1.0
_REBOOT_WAIT_S = 2.0


@dataclass(frozen=True)
class LegatoSettings:
    """How one LEGATO gripper is wired and calibrated (the keys of its ``[gripper]`` table in a rig file).

    port: a pyserial URL (``/dev/serial/by-id/...``, an emulator's ``/dev/pts/N``). baud: bits per second.
    left_id, right_id: the servo IDs; left_open_sign, right_open_sign: +1 or -1, the direction of increasing
    position counts that opens that finger. gap_a_mm, gap_b_mm: the calibration gap = a sin(theta) + b.
    open_angle_deg: the finger angle when fully open; min_angle_deg: the smallest commanded angle (negative: the
    compliant fingers squeeze past contact, so the smallest gap may be negative). goal_current_ceiling_ma: the
    most current either servo may push with. finger_force_n_per_ma: the pad force per mA of motor current, to turn
    the rig's force limit into a current. profile_velocity: the servo's Profile Velocity (0.229 rpm units; 0 is
    its top speed). timeout_s: how long to wait for a reply; retries: how often to repeat a transaction that got
    no good reply. watchdog_ms: the Bus Watchdog period while moving (0 disables it). reboot_on_fault: reboot a
    servo with a hardware error at once (the fault is still raised).
    """

    port: str
    baud: int = 1_000_000
    left_id: int = 1
    right_id: int = 2
    left_open_sign: int = 1
    right_open_sign: int = -1
    gap_a_mm: float = 160.0
    gap_b_mm: float = -9.5
    open_angle_deg: float = 45.0
    min_angle_deg: float = -35.0
    goal_current_ceiling_ma: float = 320.0
    finger_force_n_per_ma: float = 0.02
    profile_velocity: int = 51
    timeout_s: float = 0.05
    retries: int = 3
    watchdog_ms: float = 100.0
    reboot_on_fault: bool = False

    def __post_init__(self) -> None:
        self._check()

    def gap_mm(self, theta_rad: float) -> float:
        """The gap between the fingers at finger angle ``theta_rad`` (0 closed, positive opening), in mm."""
        return self.gap_a_mm * math.sin(theta_rad) + self.gap_b_mm

    def angle_rad(self, gap_mm: float) -> float:
        """The finger angle that gives ``gap_mm`` (the inverse of :meth:`gap_mm`, clamped to +/-90 degrees)."""
        ratio = (gap_mm - self.gap_b_mm) / self.gap_a_mm
        return math.asin(max(-1.0, min(1.0, ratio)))

    @classmethod
    def known_keys(cls) -> list[str]:
        """Every setting's name, in declaration order."""
        return [f.name for f in dataclasses.fields(cls)]

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any]) -> "LegatoSettings":
        """Settings from a mapping (a rig file's table); an unknown key or a bad value is a ConfigurationError."""
        reject_unknown_settings(settings, cls.known_keys(), WHAT, "gripper")
        if "port" not in settings:
            raise ConfigurationError(f"{WHAT}: the setting 'port' is required (a device path or pyserial URL)")
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name in settings:
                values[f.name] = _coerce(f.name, settings[f.name], f.type)
        return cls(**values)

    def _check(self) -> None:
        def bad(name: str, why: str) -> ConfigurationError:
            return ConfigurationError(f"{WHAT}: {name} = {getattr(self, name)!r}: {why}")

        if not isinstance(self.port, str) or not self.port:
            raise bad("port", "must be a device path or pyserial URL")
        if self.baud <= 0:
            raise bad("baud", f"must be positive (the XM430 knows {sorted(xm430.BAUD_RATES_BPS.values())})")
        for name in ("left_id", "right_id"):
            if not 0 <= getattr(self, name) <= 252:
                raise bad(name, "must be a servo ID, 0..252")
        if self.left_id == self.right_id:
            raise bad("right_id", "must differ from left_id")
        for name in ("left_open_sign", "right_open_sign"):
            if getattr(self, name) not in (1, -1):
                raise bad(name, "must be +1 or -1")
        if not self.gap_a_mm > 0 or not math.isfinite(self.gap_a_mm):
            raise bad("gap_a_mm", "must be a positive number of millimetres")
        if not math.isfinite(self.gap_b_mm):
            raise bad("gap_b_mm", "must be a finite number of millimetres")
        if not 0 < self.open_angle_deg <= 90:
            raise bad("open_angle_deg", "must be within (0, 90] degrees")
        if not -90 <= self.min_angle_deg < self.open_angle_deg:
            raise bad("min_angle_deg", "must be within [-90, open_angle_deg) degrees")
        if not self.goal_current_ceiling_ma > 0:
            raise bad("goal_current_ceiling_ma", "must be a positive current in mA")
        if not self.finger_force_n_per_ma > 0:
            raise bad("finger_force_n_per_ma", "must be positive (newtons per mA)")
        if not 0 <= self.profile_velocity <= 32767:
            raise bad("profile_velocity", "must be within 0..32767 (0.229 rpm units)")
        if not self.timeout_s > 0:
            raise bad("timeout_s", "must be positive seconds")
        if not 0 <= self.retries <= 20:
            raise bad("retries", "must be within 0..20")
        if not 0 <= self.watchdog_ms <= 127 * xm430.BUS_WATCHDOG_UNIT_MS:
            raise bad("watchdog_ms", f"must be within 0..{127 * xm430.BUS_WATCHDOG_UNIT_MS} ms (0 disables it)")


def _coerce(name: str, value: Any, kind: Any) -> Any:
    kind = kind if isinstance(kind, str) else getattr(kind, "__name__", str(kind))
    try:
        if kind == "bool":
            if isinstance(value, bool):
                return value
            raise TypeError
        if kind == "int":
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise TypeError
            return int(value)
        if kind == "float":
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if kind == "str":
            if not isinstance(value, str):
                raise TypeError
            return value
    except (TypeError, ValueError):
        raise ConfigurationError(f"{WHAT}: {name} = {value!r}: must be a {kind}") from None
    return value


class _Bus:
    """Transactions on one Protocol 2.0 port: send, collect the expected statuses, retry, count."""

    def __init__(self, port: serial.SerialBase, retries: int, timeout_s: float) -> None:
        self.port = port
        self.retries = retries
        self.timeout_s = timeout_s
        self.decoder = PacketDecoder()
        self.counts = {"transactions": 0, "retries": 0, "timeouts": 0, "crc_errors": 0, "bad_replies": 0}
        self.last_error = ""
        self._dirty = True

    def send(self, packet: bytes) -> None:
        """Write a packet that gets no reply (sync write, broadcast)."""
        try:
            self.port.write(packet)
        except (serial.SerialException, OSError) as error:
            raise DeviceError(f"{WHAT}: write to {self.port.port} failed: {error}", hint=NO_ANSWER_HINT) from error

    def transact(self, packet: bytes, expected: Sequence[tuple[int, int]], what: str) -> dict[int, StatusPacket]:
        """Send ``packet`` and return the status of every ``(servo_id, data_length)`` in ``expected``.

        A status with an error result has no data and is returned as is. A timeout or a corrupted reply is retried
        (``retries`` times); when a servo stays silent, DeviceTimeoutError names it.
        """
        self.counts["transactions"] += 1
        missing: dict[int, int] = dict(expected)
        for attempt in range(self.retries + 1):
            if attempt:
                self.counts["retries"] += 1
            got = self._attempt(packet, expected)
            if len(got) == len(expected):
                return got
            missing = {servo_id: length for servo_id, length in expected if servo_id not in got}
            self._dirty = True
        self.counts["timeouts"] += 1
        ids = ", ".join(str(servo_id) for servo_id in missing)
        message = f"{WHAT}: no reply from servo {ids} to {what} after {self.retries + 1} tries"
        self.last_error = message
        raise DeviceTimeoutError(message, hint=NO_ANSWER_HINT)

    def _attempt(self, packet: bytes, expected: Sequence[tuple[int, int]]) -> dict[int, StatusPacket]:
        port, decoder = self.port, self.decoder
        try:
            if self._dirty:
                port.reset_input_buffer()
                decoder.clear()
                self._dirty = False
            port.write(packet)
            lengths = dict(expected)
            got: dict[int, StatusPacket] = {}
            crc_errors = decoder.crc_errors
            deadline = time.monotonic() + self.timeout_s
            # First ask for every reply in full (one read when all is well: a reply carrying an error result is
            # shorter, and only then does this read wait out the timeout); after that, for what is surely coming.
            need = sum(_STATUS_MIN_BYTES + length for length in lengths.values())
            while len(got) < len(lengths):
                data = port.read(max(1, need))
                if data:
                    packets = decoder.feed(data)
                elif decoder.pending_bytes:
                    packets = decoder.resync()  # a LEN corrupted upwards: look for good packets behind it
                else:
                    packets = []
                for reply in packets:
                    if not isinstance(reply, StatusPacket) or reply.servo_id not in lengths or reply.servo_id in got:
                        continue
                    if reply.flags.ok and len(reply.params) != lengths[reply.servo_id]:
                        self.counts["bad_replies"] += 1
                        continue
                    got[reply.servo_id] = reply
                if decoder.crc_errors != crc_errors:
                    self.counts["crc_errors"] += decoder.crc_errors - crc_errors
                    self.last_error = f"{WHAT}: corrupted reply (CRC error)"
                    crc_errors = decoder.crc_errors
                    if len(got) < len(lengths) and not decoder.pending_bytes and not port.in_waiting:
                        break  # the reply is lost: retry now rather than wait for the timeout
                if not data and time.monotonic() >= deadline:
                    break
                if time.monotonic() >= deadline + self.timeout_s:
                    break
                others = len(lengths) - len(got) - (1 if decoder.pending_bytes else 0)
                need = decoder.bytes_missing(_STATUS_MIN_BYTES) + _STATUS_MIN_BYTES * max(0, others)
                need = max(need, port.in_waiting)
            return got
        except (serial.SerialException, OSError) as error:
            raise DeviceError(f"{WHAT}: I/O on {port.port} failed: {error}", hint=NO_ANSWER_HINT) from error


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
        self._bus: _Bus | None = None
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
            self._bus = _Bus(self._port, settings.retries, settings.timeout_s)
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

    def _need_bus(self) -> _Bus:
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
    *, force_limit_n: float, clock: Callable[[], float] | None = None, **settings: Any
) -> LegatoGripper:
    """Open a LEGATO gripper from rig-file settings (see :class:`LegatoSettings`) and the rig's force limit in N.

    ``clock`` (seconds; default time.monotonic) is what the driver times silences against the Bus Watchdog with:
    an emulated rig passes the clock its servo emulator runs on.
    """
    return LegatoGripper(
        LegatoSettings.from_settings(settings), force_limit_n=force_limit_n, clock=clock or time.monotonic
    )
