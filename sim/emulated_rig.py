"""The emulated rig: the real LEGATO and FORTE drivers, talking over pseudo-terminals to emulated devices that are
coupled to the PyBullet world.

Each control step (one :meth:`EmulatedClock.tick`):

1. the emulated servos' goal positions (what the LEGATO driver last sync-wrote) become the world's commanded gap,
   and their goal current becomes the pads' force cap (torque off makes the pads limp);
2. the world steps once;
3. the measured gap, the pads' drive forces and their speed become the servos' present position, current and
   velocity (what the driver sync-reads next);
4. the simulated contact forces and slip become the FORTE board's six pressure channels (through the inverse of a
   calibration, with noise, and with slip vibration in the band the detector listens to): 2 ms of the 2 kHz stream,
   and the step waits until the driver's reader thread has taken them in, so the drivers stay in lockstep with
   simulated time.

The real drivers, the real slip detector and the collector then run unchanged. All PyBullet calls stay on the
thread that ticks; the emulator threads only touch their control tables, under their locks. The camera and the arm
have no wire protocol worth emulating here and are the sim backends.
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

from forcepool.drivers.forte import ForteFingers, open_forte_fingers
from forcepool.drivers.interfaces import Clock, PhysicalObject, Rig
from forcepool.drivers.legato import LegatoGripper, open_legato_gripper
from forcepool.drivers.legato_settings import LegatoSettings
from forcepool.protocols import xm430
from forcepool.protocols.errors import DeviceError
from forcepool.sim.backends import SimArm, SimCamera, SimTactile
from forcepool.sim.dynamixel_emulator import DynamixelBusEmulator
from forcepool.sim.forte_emulator import ForteBoardEmulator
from forcepool.sim.settings import SimSettings
from forcepool.sim.world import SimWorld, require_physical

_log = logging.getLogger(__name__)

LEFT_ID = 1
RIGHT_ID = 2
# The pad force per mA of motor current in the emulated linkage: the goal current ceiling caps the squeeze.
FINGER_FORCE_N_PER_MA = 0.02
# How long a step waits for the driver to take in the step's tactile samples, in s of wall time. A stalled stream
# (fault injection) is then seen by the driver's own stale check, not hidden by this wait.
LOCKSTEP_TIMEOUT_S = 0.05
_RAD_S_PER_RPM_UNIT = xm430.VELOCITY_UNIT_RPM * 2.0 * math.pi / 60.0
# The emulated gripper's wiring and linkage: the LEGATO defaults; the port is the servo emulator's, set when it opens.
EMULATED_GRIPPER = LegatoSettings(
    port="(the servo emulator's)", left_id=LEFT_ID, right_id=RIGHT_ID, finger_force_n_per_ma=FINGER_FORCE_N_PER_MA
)


class EmulatedClock(Clock):
    """Simulated time; one tick couples the emulators to the world and steps it (see the module docstring)."""

    def __init__(self, rig: "EmulatedRig") -> None:
        self._rig = rig

    @property
    def period_s(self) -> float:
        """The physics time step, in s."""
        return self._rig.world.settings.time_step_s

    def now_s(self) -> float:
        """Simulated seconds since the rig was opened."""
        return self._rig.world.time_s

    def tick(self) -> None:
        """One coupled control step."""
        self._rig.step()


class EmulatedRig(Rig):
    """PyBullet physics behind an emulated XM430 pair and an emulated FORTE board, driven by the real drivers."""

    name = "emulated"
    simulated = True

    def __init__(self, settings: SimSettings | None = None, seed: int = 0, force_limit_n: float = 10.0) -> None:
        """Start the world and both emulators, and open the real drivers on the emulators' pseudo-terminals."""
        self.seed = int(seed)
        self.force_limit_n = float(force_limit_n)
        geometry = EMULATED_GRIPPER
        # The world's gripper range is the linkage's: open at the open angle, closed at the minimum angle.
        self.settings = (settings or SimSettings()).replace(
            open_gap_mm=geometry.gap_mm(math.radians(geometry.open_angle_deg)),
            min_gap_mm=geometry.gap_mm(math.radians(geometry.min_angle_deg)),
            force_noise_n=0.0,  # the noise is the FORTE board's, on its pressure channels
        )
        self.world = SimWorld(self.settings, self.force_limit_n)
        self.truth = SimTactile(self.world, self.seed)  # noise-free forces and the slip truth the board is fed
        self.camera = SimCamera(self.world)
        self.arm = SimArm(self.world)
        self.clock = EmulatedClock(self)
        self._last_gap_mm = self.world.measured_gap_mm
        self._closers = [self.world.close]
        try:
            self.servos = DynamixelBusEmulator((LEFT_ID, RIGHT_ID), clock=self.clock.now_s, physics="external")
            self._closers.insert(0, self.servos.close)
            self.board = ForteBoardEmulator(seed=self.seed, mode="coupled")
            self._closers.insert(0, self.board.close)
            self.gripper_settings = geometry.replace(port=self.servos.port)
            self.servos.start()
            self._write_present_state(0.0)
            self.gripper: LegatoGripper = open_legato_gripper(
                force_limit_n=self.force_limit_n,
                clock=self.clock.now_s,  # the servos' Bus Watchdog runs on simulated time too
                **self.gripper_settings.model_dump(),
            )
            self.tactile: ForteFingers = self._open_fingers()
        except BaseException:
            self._close_emulators()
            raise

    def _open_fingers(self) -> ForteFingers:
        """Open the FORTE driver while the world streams: its open waits for the first valid lines."""
        opened: dict[str, Any] = {}

        def open_driver() -> None:
            try:
                opened["driver"] = open_forte_fingers(
                    port=self.board.port, clock=self.clock.now_s, calibration=self.board.calibration()
                )
            except BaseException as error:  # noqa: BLE001 - handed to the opening thread below
                opened["error"] = error

        opener = threading.Thread(target=open_driver, name="forte-open", daemon=True)
        opener.start()
        while opener.is_alive():
            self._step_world_and_board()
            opener.join(timeout=self.settings.time_step_s)
        if "error" in opened:
            raise opened["error"]
        driver: ForteFingers = opened["driver"]
        return driver

    def step(self) -> None:
        """Goals to the world, one physics step, present values back, 2 ms of tactile stream (lockstep)."""
        seen_before = self.tactile.samples_seen
        sent = self._step_world_and_board()
        if not self.tactile.wait_for_samples(seen_before + sent, LOCKSTEP_TIMEOUT_S):
            _log.debug("the FORTE driver did not take in this step's samples within %s s", LOCKSTEP_TIMEOUT_S)

    def _step_world_and_board(self) -> int:
        world = self.world
        self._apply_servo_goals()
        world.step()
        dt_s = world.settings.time_step_s
        self._write_present_state(dt_s)
        reading = self.truth.read()
        return self.board.advance(dt_s, reading.finger_forces_n, reading.slip)

    def _apply_servo_goals(self) -> None:
        s = self.gripper_settings
        servos = self.servos
        torque_on = servos.register(LEFT_ID, "torque_enable") and servos.register(RIGHT_ID, "torque_enable")
        if not torque_on:
            self.world.set_pad_force_cap_n(0.0)
            return
        theta_left = s.left_open_sign * xm430.radians_from_counts(servos.register(LEFT_ID, "goal_position"))
        theta_right = s.right_open_sign * xm430.radians_from_counts(servos.register(RIGHT_ID, "goal_position"))
        self.world.command_gap_mm(s.gap_mm((theta_left + theta_right) / 2.0))
        goal_current_ma = min(
            abs(servos.register(servo_id, "goal_current")) * xm430.CURRENT_UNIT_MA for servo_id in (LEFT_ID, RIGHT_ID)
        )
        self.world.set_pad_force_cap_n(goal_current_ma * FINGER_FORCE_N_PER_MA)

    def _write_present_state(self, dt_s: float) -> None:
        s = self.gripper_settings
        world = self.world
        gap_mm = world.measured_gap_mm
        theta = s.angle_rad(gap_mm)
        speed_rad_s = 0.0
        if dt_s > 0:
            speed_rad_s = (theta - s.angle_rad(self._last_gap_mm)) / dt_s
        self._last_gap_mm = gap_mm
        force_left_n, force_right_n = world.pad_drive_forces_n
        for servo_id, sign, closing_force_n in (
            (LEFT_ID, s.left_open_sign, force_left_n),
            (RIGHT_ID, s.right_open_sign, -force_right_n),
        ):
            # A closing force is a negative current for a servo whose positive direction opens.
            current_ma = -sign * closing_force_n / FINGER_FORCE_N_PER_MA
            self.servos.set_register(servo_id, "present_position", xm430.counts_from_radians(sign * theta))
            self.servos.set_register(servo_id, "present_velocity", round(sign * speed_rad_s / _RAD_S_PER_RPM_UNIT))
            self.servos.set_register(servo_id, "present_current", round(current_ma / xm430.CURRENT_UNIT_MA))

    def prepare_trial(self, obj: PhysicalObject | None) -> None:
        """Place ``obj`` between the open pads, carriage at height 0."""
        self.world.place_object(require_physical(obj, self.name))
        self._last_gap_mm = self.world.measured_gap_mm

    def describe(self) -> dict[str, object]:
        """The rig, its devices (the real drivers' descriptions), the seed and the sim settings."""
        description = super().describe()
        description["seed"] = self.seed
        description["emulated"] = {"servo_port": self.servos.port, "fingers_port": self.board.port}
        return description

    def shutdown(self) -> None:
        """Shut the drivers down (torque off, stream closed), then the emulators and the world. Safe twice."""
        try:
            super().shutdown()
        finally:
            self._close_emulators()

    def _close_emulators(self) -> None:
        for close in self._closers:
            try:
                close()
            except (OSError, DeviceError) as error:
                _log.error("closing the emulated rig: %s", error)


def open_emulated_rig(
    seed: int = 0, force_limit_n: float = 10.0, where: str | None = None, **settings: Any
) -> EmulatedRig:
    """Open the emulated rig with a noise seed, a force limit in N and SimSettings field overrides; a bad one is a
    ConfigurationError naming ``where`` (a rig file's ``[settings]``; default "sim settings") and the setting."""
    return EmulatedRig(SimSettings.from_settings(settings, where), seed=seed, force_limit_n=force_limit_n)
