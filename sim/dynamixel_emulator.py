"""An emulated Dynamixel Protocol 2.0 bus of XM430-W350 servos on a pseudo-terminal.

The real LEGATO driver and the vendor's ``dynamixel_sdk`` open :attr:`DynamixelBusEmulator.port` (a ``/dev/pts/N``)
as if it were the U2D2, so both are tested end to end without hardware. Each :class:`EmulatedServo` holds a real
control table (:mod:`forcepool.protocols.xm430`) and answers PING, READ, WRITE, REBOOT, SYNC READ, SYNC WRITE,
BULK READ and BULK WRITE the way the servo does: Status Return Level honoured, EEPROM writable only with torque
off, read-only registers refused, a latched hardware error sets the Alert bit and keeps torque off until REBOOT,
and the Bus Watchdog stops the servo when the host goes quiet.

Use from Python::

    with DynamixelBusEmulator((1, 2)) as bus:       # started; closed on exit
        gripper = open_legato_gripper(port=bus.port, force_limit_n=10.0)

Physics: ``physics="kinematic"`` moves Present Position toward Goal Position at Profile Velocity on the injected
``clock`` (no load, so Present Current stays small). ``physics="external"`` moves nothing: a coupling (the emulated
rig stepping a PyBullet world) reads the goals and writes the present values, both thread-safe::

    goal = bus.register(1, "goal_position")        # raw register value (counts, 2.69 mA units, ...)
    limit = bus.register(1, "goal_current")
    on = bus.register(1, "torque_enable")
    bus.set_register(1, "present_position", 2300)   # bypasses access rules (for present_* values)
    bus.set_register(1, "present_current", -45)

Fault injection (thread-safe, any time): :meth:`~DynamixelBusEmulator.inject_drop`,
:meth:`~DynamixelBusEmulator.inject_corruption`, :meth:`~DynamixelBusEmulator.stop_answering`,
:meth:`~DynamixelBusEmulator.hardware_fault`, :meth:`~DynamixelBusEmulator.delay_replies`,
:meth:`~DynamixelBusEmulator.clear_faults`; :meth:`~DynamixelBusEmulator.stats` counts what was served.

For the command line (``collect emulate gripper --link /tmp/ttyDXL``)::

    serve_gripper_emulator("/tmp/ttyDXL", servo_ids=(1, 2))   # blocks until Ctrl-C (or stop_event.set())

It makes a symbolic link at ``link`` to the pseudo-terminal (removed on exit), serves until a KeyboardInterrupt or
until ``stop_event`` is set, and returns the emulator's :meth:`~DynamixelBusEmulator.stats`.

Not emulated: timing on the wire (baud rate, Return Delay Time; use :meth:`delay_replies`), REG WRITE / ACTION /
FACTORY RESET / CLEAR and the fast sync/bulk reads (answered with an instruction error), indirect addresses (the
table ends at address 148; reading past it is an access error), the boot time after a REBOOT.
"""

from __future__ import annotations

import logging
import math
import random
import threading
import time
from typing import Annotated, Callable, ClassVar, Literal, Sequence

from pydantic import Field, field_validator

from forcepool.protocols.dynamixel import (
    BROADCAST_ID,
    Instruction,
    InstructionPacket,
    PacketDecoder,
    ReadRequest,
    ResultError,
    StatusFlags,
    StatusPacket,
    WriteRequest,
    parse_bulk_read,
    parse_bulk_write,
    parse_read,
    parse_sync_read,
    parse_sync_write,
    parse_write,
)
from forcepool.protocols.errors import ConfigurationError, ProtocolError
from forcepool.protocols.validation import SettingsModel
from forcepool.sim.emulated_servo import EmulatedServo
from forcepool.sim.pty_link import PseudoTerminal, serve_until_stopped

_log = logging.getLogger(__name__)

Physics = Literal["kinematic", "external"]

_READ_INSTRUCTIONS = {Instruction.PING, Instruction.READ, Instruction.SYNC_READ, Instruction.BULK_READ}


class ServoBusSettings(SettingsModel):
    """The emulated bus's knobs (see :class:`DynamixelBusEmulator`): the servos' IDs (distinct, 0..252), the
    physics, and how often the serving thread wakes with no traffic, in s."""

    what: ClassVar[str] = "servo bus emulator"

    servo_ids: tuple[Annotated[int, Field(ge=0, le=252)], ...] = (1, 2)
    physics: Physics = "kinematic"
    poll_s: float = Field(0.002, gt=0)

    @field_validator("servo_ids")
    @classmethod
    def _distinct(cls, servo_ids: tuple[int, ...]) -> tuple[int, ...]:
        if len(set(servo_ids)) != len(servo_ids):
            raise ValueError("must be distinct")
        return servo_ids


class DynamixelBusEmulator:
    """A bus of emulated servos served by a thread on a pseudo-terminal; :attr:`port` is what a driver opens."""

    def __init__(
        self,
        servo_ids: Sequence[int] = (1, 2),
        *,
        link: str | None = None,
        clock: Callable[[], float] = time.monotonic,
        physics: Physics = "kinematic",
        seed: int = 0,
        poll_s: float = 0.002,
    ) -> None:
        """Servos with ``servo_ids`` on a new pseudo-terminal (a symbolic link to it at ``link``, if given).

        ``clock`` (seconds) drives the kinematic physics and the Bus Watchdog; ``seed`` the random fault injection;
        ``poll_s`` how often the thread wakes with no traffic (for the watchdog and the physics).
        """
        settings = ServoBusSettings(servo_ids=tuple(servo_ids), physics=physics, poll_s=poll_s)
        self.physics: Physics = settings.physics
        self._clock = clock
        self._poll_s = poll_s
        self._lock = threading.RLock()
        self._random = random.Random(seed)
        now = clock()
        self._servos: dict[int, EmulatedServo] = {}
        for servo_id in servo_ids:
            servo = EmulatedServo(servo_id)
            servo.last_instruction_s = now
            self._servos[servo_id] = servo
        self._last_update_s = now
        self._decoder = PacketDecoder()
        self._pty = PseudoTerminal(link)
        self.port: str = self._pty.port
        self.link: str | None = str(self._pty.link) if self._pty.link is not None else None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        # fault injection
        self._drop_probability = 0.0
        self._drop_next_bytes = 0
        self._drop_next_replies = 0
        self._corrupt_probability = 0.0
        self._corrupt_next_replies = 0
        self._corrupt_offset: int | None = None
        self._reply_delay_s = 0.0
        # counters
        self._counts: dict[str, int] = {
            "instructions": 0,
            "replies": 0,
            "replies_dropped": 0,
            "replies_corrupted": 0,
            "reply_bytes_dropped": 0,
            "status_packets_ignored": 0,
            "sync_writes": 0,
            "sync_reads": 0,
            "refused_writes": 0,
        }
        self._by_instruction: dict[str, int] = {}
        # Called as on_write(servo_id, address, wall_time_s) after each accepted write (benchmarks time the arrival
        # of a command's bytes with it); None by default.
        self.on_write: Callable[[int, int, float], None] | None = None

    # ------------------------------------------------------------------------------------------ lifecycle

    def start(self) -> "DynamixelBusEmulator":
        """Start serving (idempotent); returns self."""
        if self._closed:
            raise ConfigurationError("this emulator is closed; make a new one")
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name=f"dynamixel-emulator {self.port}", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread and close the pseudo-terminal (and its link). Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._pty.close()

    def __enter__(self) -> "DynamixelBusEmulator":
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------------- coupling API

    @property
    def servo_ids(self) -> list[int]:
        """The IDs on the bus, in order."""
        with self._lock:
            return sorted(self._servos)

    def servo(self, servo_id: int) -> EmulatedServo:
        """The emulated servo with ``servo_id`` (for tests; hold no reference across threads without the lock)."""
        with self._lock:
            return self._get_servo(servo_id)

    def _get_servo(self, servo_id: int) -> EmulatedServo:
        try:
            return self._servos[servo_id]
        except KeyError:
            raise ConfigurationError(f"no emulated servo {servo_id}; the bus has {sorted(self._servos)}") from None

    def register(self, servo_id: int, name: str) -> int:
        """The raw value of register ``name`` of servo ``servo_id`` (thread-safe; advances watchdog and physics)."""
        with self._lock:
            self._advance(self._clock())
            return self._get_servo(servo_id).get(name)

    def set_register(self, servo_id: int, name: str, value: int) -> None:
        """Set register ``name`` of servo ``servo_id`` to a raw value, bypassing access rules (thread-safe).

        For a coupling writing present_position, present_velocity, present_current, present_temperature, ...
        """
        with self._lock:
            self._get_servo(servo_id).set(name, int(value))

    # ----------------------------------------------------------------------------------- fault injection

    def inject_drop(
        self,
        probability: float | None = None,
        *,
        next_n_bytes: int | None = None,
        next_n_replies: int | None = None,
    ) -> None:
        """Lose replies: each with ``probability``, and/or the next ``next_n_bytes`` reply bytes, and/or the next
        ``next_n_replies`` whole replies. ``inject_drop(0)`` turns the random drop off."""
        with self._lock:
            if probability is not None:
                self._drop_probability = _probability(probability)
            if next_n_bytes is not None:
                self._drop_next_bytes = max(0, int(next_n_bytes))
            if next_n_replies is not None:
                self._drop_next_replies = max(0, int(next_n_replies))

    def inject_corruption(
        self, probability: float | None = None, *, next_n_replies: int | None = None, offset: int | None = None
    ) -> None:
        """Flip one byte (XOR 0xFF) in replies: each with ``probability`` and/or the next ``next_n_replies``.

        ``offset`` chooses the byte (negative counts from the end: -1 is the CRC's high byte); None picks one at
        random (which may hit the header, so the reply is then lost rather than failing its CRC).
        """
        with self._lock:
            if probability is not None:
                self._corrupt_probability = _probability(probability)
            if next_n_replies is not None:
                self._corrupt_next_replies = max(0, int(next_n_replies))
            self._corrupt_offset = offset

    def stop_answering(self, servo_id: int | None = None, silent: bool = True) -> None:
        """Make one servo (or all, with None) stop answering (``silent`` True) or answer again (False)."""
        with self._lock:
            targets = self._servos.values() if servo_id is None else [self._get_servo(servo_id)]
            for servo in targets:
                servo.answering = not silent

    def hardware_fault(self, servo_id: int, bits: Sequence[str] = ("overload",)) -> None:
        """Latch a hardware error in a servo (torque drops, Alert in every status, torque refused until REBOOT)."""
        with self._lock:
            self._get_servo(servo_id).hardware_fault(bits)

    def delay_replies(self, seconds: float) -> None:
        """Wait ``seconds`` before sending each reply (0 for none)."""
        with self._lock:
            self._reply_delay_s = max(0.0, float(seconds))

    def clear_faults(self) -> None:
        """Undo every injection except latched hardware errors (those need a REBOOT, as on the servo)."""
        with self._lock:
            self._drop_probability = self._corrupt_probability = 0.0
            self._drop_next_bytes = self._drop_next_replies = self._corrupt_next_replies = 0
            self._corrupt_offset = None
            self._reply_delay_s = 0.0
            for servo in self._servos.values():
                servo.answering = True

    def stats(self) -> dict[str, int]:
        """Counters of what was served: instructions, replies, dropped and corrupted replies, decoder drops,
        and per instruction (``instruction_ping``, ``instruction_sync_read``, ...)."""
        with self._lock:
            counts = dict(self._counts)
            counts["decoder_dropped_bytes"] = self._decoder.dropped_bytes
            counts["decoder_crc_errors"] = self._decoder.crc_errors
            counts.update({f"instruction_{name}": n for name, n in self._by_instruction.items()})
            return counts

    # ------------------------------------------------------------------------------------------ serving

    def _serve(self) -> None:
        while not self._stop.is_set():
            data = self._pty.read(4096, timeout_s=self._poll_s)
            with self._lock:
                now = self._clock()
                self._advance(now)
                packets = self._decoder.feed(data) if data else []
            for packet in packets:
                with self._lock:
                    replies = self._handle(packet, self._clock())
                    wire = self._apply_reply_faults(replies)
                    delay = self._reply_delay_s
                if wire:
                    if delay:
                        time.sleep(delay)
                    try:
                        self._pty.write(wire)
                    except OSError as error:  # the pty is closing
                        _log.debug("emulator write failed: %s", error)

    def _advance(self, now_s: float) -> None:
        dt = now_s - self._last_update_s
        self._last_update_s = max(self._last_update_s, now_s)
        for servo in self._servos.values():
            servo.check_watchdog(now_s)
            if self.physics == "kinematic":
                servo.move(dt)

    def _handle(self, packet: object, now_s: float) -> list[StatusPacket]:
        if isinstance(packet, StatusPacket):
            self._counts["status_packets_ignored"] += 1
            return []
        assert isinstance(packet, InstructionPacket)
        self._counts["instructions"] += 1
        try:
            name = Instruction(packet.instruction).name.lower()
        except ValueError:
            name = f"0x{packet.instruction:02x}"
        self._by_instruction[name] = self._by_instruction.get(name, 0) + 1
        broadcast = packet.servo_id == BROADCAST_ID
        for servo in self._servos.values():
            if servo.answering and (broadcast or servo.servo_id == packet.servo_id):
                servo.last_instruction_s = now_s
        if not broadcast and packet.servo_id not in self._servos:
            return []
        try:
            return self._dispatch(packet, broadcast, now_s)
        except ProtocolError as error:
            _log.debug("emulator: malformed %s: %s", name, error)
            if broadcast:
                return []
            return self._reply(self._servos[packet.servo_id], packet.instruction, ResultError.DATA_LENGTH)

    def _dispatch(self, packet: InstructionPacket, broadcast: bool, now_s: float) -> list[StatusPacket]:
        instruction = packet.instruction
        if instruction == Instruction.PING:
            targets = sorted(self._servos) if broadcast else [packet.servo_id]
            replies = []
            for servo_id in targets:
                servo = self._servos[servo_id]
                params = servo.get("model_number").to_bytes(2, "little") + bytes([servo.get("firmware_version")])
                replies += self._reply(servo, instruction, ResultError.NONE, params)
            return replies
        if instruction == Instruction.READ:
            if broadcast:
                return []
            return self._serve_reads([parse_read(packet)])
        if instruction == Instruction.WRITE:
            request = parse_write(packet)
            if broadcast:
                for servo in list(self._servos.values()):
                    self._write(servo, WriteRequest(servo.servo_id, request.address, request.data), now_s)
                return []
            servo = self._servos[packet.servo_id]
            result = self._write(servo, request, now_s)
            return self._reply(servo, instruction, result)
        if instruction == Instruction.REBOOT:
            rebooting = list(self._servos.values()) if broadcast else [self._servos[packet.servo_id]]
            replies = [] if broadcast else self._reply(rebooting[0], instruction, ResultError.NONE)
            for servo in rebooting:
                if servo.answering:
                    servo.reboot(now_s)
            return replies
        if instruction in (Instruction.SYNC_READ, Instruction.BULK_READ) and broadcast:
            self._counts["sync_reads"] += 1
            parse = parse_sync_read if instruction == Instruction.SYNC_READ else parse_bulk_read
            return self._serve_reads(parse(packet), instruction)
        if instruction in (Instruction.SYNC_WRITE, Instruction.BULK_WRITE) and broadcast:
            self._counts["sync_writes"] += 1
            parse_writes = parse_sync_write if instruction == Instruction.SYNC_WRITE else parse_bulk_write
            for request in parse_writes(packet):
                written = self._servos.get(request.servo_id)
                if written is not None and written.answering:
                    self._write(written, request, now_s)
            return []
        if broadcast:
            return []
        return self._reply(self._servos[packet.servo_id], instruction, ResultError.INSTRUCTION)

    def _serve_reads(self, requests: list[ReadRequest], instruction: int = Instruction.READ) -> list[StatusPacket]:
        replies = []
        for request in requests:
            servo = self._servos.get(request.servo_id)
            if servo is None:
                continue
            result, data = servo.read(request.address, request.length)
            replies += self._reply(servo, instruction, result, data)
        return replies

    def _write(self, servo: EmulatedServo, request: WriteRequest, now_s: float) -> ResultError:
        if not servo.answering:
            return ResultError.NONE  # a servo that does not hear does not write either
        old_id = servo.servo_id
        result = servo.write(request.address, request.data, now_s)
        if result is not ResultError.NONE:
            self._counts["refused_writes"] += 1
            return result
        if servo.servo_id != old_id:
            del self._servos[old_id]
            self._servos[servo.servo_id] = servo
        if self.on_write is not None:
            self.on_write(servo.servo_id, request.address, time.perf_counter())
        return result

    def _reply(
        self, servo: EmulatedServo, instruction: int, result: ResultError, params: bytes = b""
    ) -> list[StatusPacket]:
        if not servo.answering:
            return []
        level = servo.get("status_return_level")
        if level == 0 and instruction != Instruction.PING:
            return []
        if level == 1 and instruction not in _READ_INSTRUCTIONS:
            return []
        flags = StatusFlags(alert=servo.flags.alert, result=result)
        return [StatusPacket(servo.servo_id, flags, params if result is ResultError.NONE else b"")]

    def _apply_reply_faults(self, replies: list[StatusPacket]) -> bytes:
        wire = bytearray()
        for reply in replies:
            data = bytearray(reply.encode())
            self._counts["replies"] += 1
            if self._drop_next_replies:
                self._drop_next_replies -= 1
                self._counts["replies_dropped"] += 1
                continue
            if self._drop_probability and self._random.random() < self._drop_probability:
                self._counts["replies_dropped"] += 1
                continue
            corrupt = False
            if self._corrupt_next_replies:
                self._corrupt_next_replies -= 1
                corrupt = True
            elif self._corrupt_probability and self._random.random() < self._corrupt_probability:
                corrupt = True
            if corrupt:
                index = self._corrupt_offset if self._corrupt_offset is not None else self._random.randrange(len(data))
                data[index] ^= 0xFF
                self._counts["replies_corrupted"] += 1
            if self._drop_next_bytes:
                cut = min(self._drop_next_bytes, len(data))
                self._drop_next_bytes -= cut
                self._counts["reply_bytes_dropped"] += cut
                del data[:cut]
            wire += data
        return bytes(wire)


def _probability(value: float) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0 or math.isnan(value):
        raise ConfigurationError(f"a probability must be within 0..1, got {value}")
    return value


def serve_gripper_emulator(
    link: str,
    servo_ids: Sequence[int] = (1, 2),
    stop_event: threading.Event | None = None,
    *,
    physics: Physics = "kinematic",
    on_ready: Callable[[DynamixelBusEmulator], None] | None = None,
) -> dict[str, int]:
    """Serve an emulated LEGATO servo bus at the symbolic link ``link`` until Ctrl-C or ``stop_event`` is set.

    ``on_ready(emulator)`` is called once it serves (to print the port, say). Returns the emulator's stats. The
    link is removed on return; a ``link`` path that exists and is not a link is a ConfigurationError.
    """
    with DynamixelBusEmulator(servo_ids, link=link, physics=physics) as emulator:
        _log.info("emulated Dynamixel bus (IDs %s) on %s, linked at %s", list(servo_ids), emulator.port, link)
        return serve_until_stopped(emulator, stop_event, on_ready)
