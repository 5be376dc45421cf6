"""Determinism for a seed (in one process and across processes) and the wrist camera."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import numpy as np
import pytest

from forcepool.drivers.interfaces import PhysicalObject
from forcepool.sim.rig import SimRig, open_sim_rig

pytestmark = pytest.mark.physics

CYLINDER = PhysicalObject("can", "cylinder", (60.0, 100.0), 250.0, 0.6, (0.9, 0.1, 0.1, 1.0))


def scripted_run(rig: SimRig) -> list[tuple[float, ...]]:
    """A short grasp and lift with slip tightening; every reading of every step, as floats."""
    rig.prepare_trial(CYLINDER)
    rig.tactile.zero()
    gap_mm = CYLINDER.grasp_width_mm - 4.0
    rig.gripper.command_gap(gap_mm)
    rows: list[tuple[float, ...]] = []
    for step in range(1400):
        rig.clock.tick()
        reading = rig.tactile.read()
        rows.append(
            (*reading.finger_forces_n, float(reading.slip), reading.t_s, rig.gripper.read_gap_mm(),
             rig.arm.read_height_mm())
        )
        if step == 800:
            rig.arm.move_to_height(5.0, 5.0)
        if reading.slip and step % 100 == 0:
            gap_mm -= 2.0
            rig.gripper.command_gap(gap_mm)
    return rows


def digest(rows: list[tuple[float, ...]]) -> str:
    return hashlib.sha256(np.asarray(rows, dtype=np.float64).tobytes()).hexdigest()


def test_same_seed_gives_identical_readings(make_rig) -> None:
    first = scripted_run(make_rig(seed=7))
    second = scripted_run(make_rig(seed=7))
    assert first == second
    assert any(row[2] for row in first), "the scripted run should see slip"


def test_different_seeds_give_different_noise(make_rig) -> None:
    first = scripted_run(make_rig(seed=1))
    second = scripted_run(make_rig(seed=2))
    forces_1 = np.asarray([row[:2] for row in first])
    forces_2 = np.asarray([row[:2] for row in second])
    assert not np.array_equal(forces_1, forces_2)
    # Only the noise differs: the physics is the same.
    assert np.abs(forces_1 - forces_2).max() < 0.1
    assert [row[4] for row in first] == [row[4] for row in second]


def test_runs_are_bit_identical_across_processes() -> None:
    code = (
        "import runpy, sys\n"
        "from forcepool.sim.rig import open_sim_rig\n"
        "ns = runpy.run_path(sys.argv[1])\n"
        "rig = open_sim_rig(seed=11)\n"
        "print(ns['digest'](ns['scripted_run'](rig)))\n"
        "rig.shutdown()\n"
    )
    with open_sim_rig(seed=11) as rig:
        here = digest(scripted_run(rig))
    out = subprocess.run([sys.executable, "-c", code, __file__], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == here


def test_the_camera_gives_a_640x480_rgb_image_that_shows_the_object(make_rig) -> None:
    rig = make_rig()
    rig.prepare_trial(CYLINDER)
    red = rig.camera.capture()
    assert red.shape == (480, 640, 3)
    assert red.dtype == np.uint8
    rig.prepare_trial(PhysicalObject("can", "cylinder", (60.0, 100.0), 250.0, 0.6, (0.1, 0.2, 0.9, 1.0)))
    blue = rig.camera.capture()
    assert not np.array_equal(red, blue)
    centre_red, centre_blue = red[240, 320].astype(int), blue[240, 320].astype(int)
    assert centre_red[0] > centre_red[2]
    assert centre_blue[2] > centre_blue[0]
