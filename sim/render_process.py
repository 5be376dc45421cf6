"""The simulated wrist camera's renders, made in a process of their own so that the control loop never waits on one.

A 640x480 ``getCameraImage`` with ER_TINY_RENDERER costs 60-95 ms of CPU, during which a PyBullet client can do
nothing else, and it holds the GIL, so a thread would stall the loop just the same. Instead a render process
(started at a rig's first capture; a closed rig leaves it idle for the next rig of the same settings, since a
catalog run opens a rig per object, and it stops at exit) holds a PyBullet DIRECT world of its own, built by the
same :class:`~forcepool.sim.world.SimWorld` code from the same settings, so its table, pads and objects have the
same shapes, colours and poses. A capture sends it the scene's pose at that instant
(:meth:`SimWorld.scene_pose <forcepool.sim.world.SimWorld.scene_pose>`: the object, the gripper's base pose and joint
positions, the object's pose); the process shows that pose, renders, and sends the image back while the loop goes on.
The image is the one the in-loop render gives for the same scene, byte for byte; on the simulation a render does
not advance simulated time, so where it is made changes no force.

The child is ``python -m forcepool.sim.render_process <fd>``, started by forcepool.drivers.child_process like the
collector's helper processes (joined by a socket pair, in a session of its own). A process that died, failed or did not
answer in time is a DeviceError (DeviceTimeoutError) for that capture, never a hang; the next capture starts a new
process.
"""

from __future__ import annotations

import atexit
import logging
import subprocess
import sys
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from forcepool.drivers.child_process import start_child
from forcepool.drivers.interfaces import ImageCapture
from forcepool.protocols.errors import DeviceError, DeviceTimeoutError
from forcepool.sim.settings import SimSettings
from forcepool.sim.world import ScenePose, SimWorld

__all__ = ["RenderProcess", "RenderRequest", "acquire", "close_idle", "release"]

_log = logging.getLogger(__name__)

_IMAGE, _ERROR = "image", "error"
# How long closing waits for the process to leave after its socket is closed (it may be finishing a render).
_CLOSE_WAIT_S = 5.0


def acquire(settings: SimSettings, force_limit_n: float) -> RenderProcess:
    """A render process for a world of these settings: the one a closed rig of this process left idle, or a new one
    (which starts at its first request)."""
    key = _key(settings, force_limit_n)
    idle = _IDLE.pop(key, None)
    return idle if idle is not None else RenderProcess(settings, force_limit_n)


def release(process: RenderProcess) -> None:
    """Keep ``process`` for the next rig of this process (a catalog run opens a rig per object), or stop it when
    a render is under way; one idle process is kept (another one is stopped), and it is stopped at exit."""
    if not process.idle:
        process.close(kill=True)
        return
    key = _key(*process.scene)
    for other_key in [k for k in _IDLE if k != key]:
        _IDLE.pop(other_key).close()
    previous = _IDLE.get(key)
    if previous is not None and previous is not process:
        previous.close()
    _IDLE[key] = process


def _key(settings: SimSettings, force_limit_n: float) -> str:
    return f"{settings.model_dump_json()}|{float(force_limit_n)!r}"


def close_idle() -> None:
    """Stop the render processes left idle (done at exit)."""
    while _IDLE:
        _IDLE.popitem()[1].close()


#: The render processes left idle by closed rigs, by their world's settings (at most one).
_IDLE: dict[str, RenderProcess] = {}
atexit.register(close_idle)


class RenderProcess:
    """The render process of one simulated world: started at the first :meth:`request`, stopped by :meth:`close`.

    One request is answered at a time, in order; a new request first takes in the previous answer if it was never
    collected. Not thread-safe: the control loop's thread uses it.
    """

    def __init__(self, settings: SimSettings, force_limit_n: float) -> None:
        """Remember what the process builds its world from: the world's settings and force limit (N)."""
        self._settings, self._force_limit_n = settings, float(force_limit_n)
        self._process: subprocess.Popen[bytes] | None = None
        self._conn: Connection | None = None
        self._pending: RenderRequest | None = None

    @property
    def scene(self) -> tuple[SimSettings, float]:
        """The settings and force limit (N) of the world this process renders."""
        return self._settings, self._force_limit_n

    @property
    def idle(self) -> bool:
        """Whether no render is under way (answered or not started): the process can serve another rig."""
        return self._pending is None

    @property
    def pid(self) -> int | None:
        """The process id of the render process, None while none runs."""
        return None if self._process is None else self._process.pid

    def request(self, pose: ScenePose) -> RenderRequest:
        """Ask for the image of ``pose``; returns at once. DeviceError when the process cannot be started."""
        if self._pending is not None:
            self._pending.discard()
        if self._conn is None or self._process is None or self._process.poll() is not None:
            self.close()
            self._start()
        assert self._conn is not None
        try:
            self._conn.send(pose)
        except OSError as error:
            self.close()
            raise DeviceError(f"the render process is gone: {error}") from None
        self._pending = RenderRequest(self)
        return self._pending

    def _start(self) -> None:
        self._process, self._conn = start_child(__name__, [], "the render process", error=DeviceError)
        self._conn.send((self._settings.model_dump(), self._force_limit_n))  # what the child builds its world of

    def _answer(self, request: RenderRequest, timeout_s: float) -> np.ndarray:
        """The answer to ``request`` (the one pending), waiting up to ``timeout_s`` s; see RenderRequest.result."""
        conn = self._conn
        if request is not self._pending or conn is None:
            raise DeviceError("the render was cancelled: the render process was closed or asked again")
        try:
            answered = conn.poll(timeout_s)
            kind, payload = conn.recv() if answered else (None, None)
        except (EOFError, OSError):
            code = self._exit_code()
            self.close()
            raise DeviceError(f"the render process died (exit code {code})") from None
        if not answered:
            self.close(kill=True)
            raise DeviceTimeoutError(f"the render process did not answer within {timeout_s:g} s")
        self._pending = None
        if kind != _IMAGE:
            raise DeviceError(f"the render process failed: {payload}")
        return np.asarray(payload)

    def _exit_code(self) -> int | None:
        if self._process is None:
            return None
        try:
            return self._process.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            return None

    def _ready(self, request: RenderRequest) -> bool:
        conn = self._conn
        if request is not self._pending or conn is None:
            return True  # result() raises at once
        try:
            return conn.poll()
        except OSError:
            return True

    def close(self, kill: bool = False) -> None:
        """Stop the render process (a render under way is abandoned); ``kill`` kills it rather than waiting for it to
        leave (one that did not answer). Safe to call more than once."""
        self._pending = None
        conn, process = self._conn, self._process
        self._conn = self._process = None
        if conn is not None:
            conn.close()  # the process leaves at end of file
        if process is not None:
            if kill:
                process.kill()
            try:
                process.wait(timeout=_CLOSE_WAIT_S)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


class RenderRequest(ImageCapture):
    """A render under way in a :class:`RenderProcess`: :meth:`result` is its image, or a DeviceError."""

    def __init__(self, process: RenderProcess) -> None:
        """The answer to the request just sent to ``process``."""
        self._owner = process
        self._outcome: np.ndarray | DeviceError | None = None

    def done(self) -> bool:
        """Whether the image (or the process's failure) is there, so that :meth:`result` returns at once."""
        return self._outcome is not None or self._owner._ready(self)

    def result(self, timeout_s: float) -> np.ndarray:
        """The (height, width, 3) uint8 RGB image, waiting up to ``timeout_s`` s.

        DeviceTimeoutError when it is not there in time (the process is then stopped: a later capture starts a new
        one), DeviceError when the process died or the render failed. Asked again, it answers the same.
        """
        if self._outcome is None:
            try:
                self._outcome = self._owner._answer(self, timeout_s)
            except DeviceError as error:
                self._outcome = error
        if isinstance(self._outcome, DeviceError):
            raise self._outcome
        return self._outcome

    def discard(self) -> None:
        """Take in the answer and drop it, so that the process can take the next request."""
        try:
            self.result(_CLOSE_WAIT_S)
        except DeviceError as error:
            _log.warning("an earlier render, never collected, failed: %s", error)


def _serve(conn: Connection) -> None:
    """The render process's loop: build the world, then answer each pose with its image, until end of file."""
    try:
        settings, force_limit_n = conn.recv()
    except (EOFError, OSError):
        return
    world = SimWorld(SimSettings.model_validate(settings), force_limit_n)
    try:
        while True:
            try:
                pose = conn.recv()
            except (EOFError, OSError):
                return
            answer: tuple[str, Any]
            try:
                world.show_pose(pose)
                answer = (_IMAGE, world.render())
            except Exception as error:  # noqa: BLE001 - the rig turns it into a DeviceError for this capture
                answer = (_ERROR, f"{type(error).__name__}: {error}")
            try:
                conn.send(answer)
            except OSError:
                return
    finally:
        world.close()


def main(argv: list[str]) -> None:
    """The render process's entry point: ``python -m forcepool.sim.render_process <fd>``."""
    _serve(Connection(int(argv[1])))


if __name__ == "__main__":
    main(sys.argv)
