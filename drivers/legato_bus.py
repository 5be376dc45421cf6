"""The LEGATO driver's transactions on its Dynamixel Protocol 2.0 port: send a packet, collect the statuses it
expects, retry a lost or corrupted reply, and count what happened (the driver's :meth:`stats`)."""

from __future__ import annotations

import time
from typing import Sequence

import serial

from forcepool.drivers.legato_settings import WHAT
from forcepool.protocols.dynamixel import PacketDecoder, StatusPacket
from forcepool.protocols.errors import DeviceError, DeviceTimeoutError

NO_ANSWER_HINT = (
    "check the 12 V supply to the servos, the servo IDs (left_id, right_id) and the baud rate "
    "(LEGATO 1 Mbps = register 3, FORTE 4 Mbps = register 6); the Dynamixel Wizard can scan the bus"
)
# The shortest status packet: header 4, id 1, length 2, instruction 1, error 1, CRC 2 bytes.
_STATUS_MIN_BYTES = 11


class LegatoBus:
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
