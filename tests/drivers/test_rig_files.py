"""Rig files, the backend registry and its entry points, and the hardware rig's checks.

The entry point tests install a real (tiny) distribution into a temporary folder on sys.path, so importlib.metadata
finds its entry points the way it finds an installed lab package's.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from forcepool.drivers import registry
from forcepool.drivers.hardware_rig import HardwareRig, WallClock
from forcepool.drivers.interfaces import PhysicalObject
from forcepool.drivers.rig_file import load_rig_file, open_rig_spec, resolve_rig_spec
from forcepool.protocols.errors import ConfigurationError, DeviceError

#: The installed entry point of this environment (a bare ``collect`` would be whatever PATH finds first).
COLLECT = str(Path(sys.executable).with_name("collect"))

LAB_MODULE = '''
"""A lab's own devices, for the entry point tests."""
import numpy as np
from forcepool.drivers.interfaces import (
    Arm, Camera, DeviceInfo, Gripper, TactileReading, TactileSensor,
)

OPENED = []

class LabGripper(Gripper):
    def __init__(self, force_limit_n, open_gap_mm=90.0):
        self.force_limit_n = force_limit_n
        self._open = open_gap_mm
        self._gap = open_gap_mm
        self.closed = False
        OPENED.append(self)
    def info(self): return DeviceInfo("gripper", "lab-gripper", "lab gripper v1", {"firmware": "7"})
    @property
    def open_gap_mm(self): return self._open
    @property
    def min_gap_mm(self): return 0.0
    def command_gap(self, gap_mm): self._gap = gap_mm
    def read_gap_mm(self): return self._gap
    def shutdown(self): self.closed = True

class LabTactile(TactileSensor):
    def info(self): return DeviceInfo("tactile", "lab-tactile", "lab fingers")
    def zero(self): pass
    def read(self): return TactileReading((0.0, 0.0), False, 0.0)
    def stats(self): return {"rate_hz": 1234.0}

def open_broken_tactile(**settings):
    from forcepool.protocols.errors import DeviceError
    raise DeviceError("lab fingers: no device at /dev/ttyNOPE", hint="plug the fingers in")

class LabCamera(Camera):
    def info(self): return DeviceInfo("camera", "lab-camera", "lab camera")
    def capture(self): return np.zeros((480, 640, 3), np.uint8)

class LabArm(Arm):
    def __init__(self, height_mm=0.0): self._h = height_mm
    def info(self): return DeviceInfo("arm", "lab-arm", "lab arm")
    def move_to_height(self, height_mm, speed_mm_s): self._h = height_mm
    def stop(self): pass
    def read_height_mm(self): return self._h

def open_lab_rig(seed=0, force_limit_n=10.0, **settings):
    return HardwareRig("lab-rig", gripper=LabGripper(force_limit_n), tactile=LabTactile(), camera=LabCamera(),
                       arm=LabArm(), force_limit_n=force_limit_n)

from forcepool.drivers.hardware_rig import HardwareRig
'''

ENTRY_POINTS = """
[forcepool.rigs]
lab-rig = lab_devices:open_lab_rig
[forcepool.grippers]
lab-gripper = lab_devices:LabGripper
[forcepool.tactile]
lab-tactile = lab_devices:LabTactile
broken-tactile = lab_devices:open_broken_tactile
[forcepool.cameras]
lab-camera = lab_devices:LabCamera
[forcepool.arms]
lab-arm = lab_devices:LabArm
"""


@pytest.fixture
def lab_package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A distribution ``lab-devices`` with entry points in every group, importable from a temporary folder."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "lab_devices.py").write_text(LAB_MODULE)
    dist_info = site / "lab_devices-0.1.dist-info"
    dist_info.mkdir()
    (dist_info / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-devices\nVersion: 0.1\n")
    (dist_info / "entry_points.txt").write_text(ENTRY_POINTS)
    monkeypatch.syspath_prepend(str(site))
    yield site
    sys.modules.pop("lab_devices", None)


def write_rig_file(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "bench.toml"
    path.write_text(textwrap.dedent(body))
    return path


LAB_RIG_FILE = """
    name = "bench"
    force_limit_n = 6.0
    control_period_s = 0.004
    [gripper]
    backend = "lab-gripper"
    open_gap_mm = 95.0
    [tactile]
    backend = "lab-tactile"
    [camera]
    backend = "lab-camera"
    [arm]
    backend = "lab-arm"
"""


def test_builtin_backends_are_listed_without_importing_them() -> None:
    assert "legato" in registry.available_backends("gripper")
    assert {"forte", "can"} <= set(registry.available_backends("tactile"))
    assert {"opencv", "realsense"} <= set(registry.available_backends("camera"))
    assert "franka" in registry.available_backends("arm")
    assert {"sim", "emulated"} <= set(registry.available_rigs())


def test_unknown_backend_and_kind_are_clear_errors() -> None:
    with pytest.raises(ConfigurationError, match="unknown gripper backend 'nope'.*legato"):
        registry.open_device("gripper", "nope")
    with pytest.raises(ConfigurationError, match="unknown device kind"):
        registry.available_backends("wrist")


def test_entry_points_add_rigs_and_backends(lab_package: Path) -> None:
    assert "lab-rig" in registry.available_rigs()
    assert "lab-gripper" in registry.available_backends("gripper")
    with registry.open_rig("lab-rig", force_limit_n=7.0) as rig:
        assert rig.name == "lab-rig" and rig.gripper.force_limit_n == 7.0


def test_a_rig_file_of_devices_opens_a_hardware_rig(lab_package: Path, tmp_path: Path) -> None:
    spec = resolve_rig_spec(str(write_rig_file(tmp_path, LAB_RIG_FILE)))
    assert spec.force_limit_n == 6.0 and spec.registered is None
    rig = open_rig_spec(spec, force_limit_n=spec.force_limit_n)
    with rig:
        assert isinstance(rig, HardwareRig)
        assert rig.gripper.force_limit_n == 6.0  # the gripper is opened with the rig's force limit
        assert rig.gripper.open_gap_mm == 95.0
        assert rig.clock.period_s == 0.004
        rig.prepare_trial(PhysicalObject("box", "box", (40, 40, 40), 100, 0.5))
        assert rig.describe()["rig_file"] == spec.source
    assert rig.gripper.closed  # leaving the rig shut the devices down


def test_a_device_that_fails_to_open_closes_the_ones_already_open(lab_package: Path, tmp_path: Path) -> None:
    path = write_rig_file(tmp_path, LAB_RIG_FILE.replace('"lab-tactile"', '"broken-tactile"'))
    with pytest.raises(DeviceError, match="no device"):
        open_rig_spec(load_rig_file(path), force_limit_n=6.0)
    import lab_devices

    assert lab_devices.OPENED[-1].closed


def test_hardware_rig_refuses_a_trial_with_the_gripper_closed(lab_package: Path, tmp_path: Path) -> None:
    with open_rig_spec(load_rig_file(write_rig_file(tmp_path, LAB_RIG_FILE)), force_limit_n=6.0) as rig:
        rig.gripper.command_gap(20.0)
        with pytest.raises(DeviceError, match="not open") as caught:
            rig.prepare_trial(PhysicalObject("box", "box", (40, 40, 40), 100, 0.5))
        assert caught.value.hint


def test_a_rig_file_can_name_a_registered_rig_with_settings(tmp_path: Path) -> None:
    path = write_rig_file(tmp_path, 'rig = "sim"\nforce_limit_n = 8.0\n[settings]\nforce_noise_n = 0.0\n')
    spec = load_rig_file(path)
    with open_rig_spec(spec, force_limit_n=spec.force_limit_n) as rig:
        assert rig.name == "sim" and rig.force_limit_n == 8.0
        assert rig.settings.force_noise_n == 0.0


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("[gripper\n", "not valid TOML"),
        ('colour = "red"\n', "unknown field 'colour'"),
        ('force_limit_n = -1\n[gripper]\nbackend = "x"\n', "force_limit_n = -1: must be greater than 0"),
        ('[gripper]\nbackend = "legato"\n', r"no \[tactile\] table"),
        ('[gripper]\nport = "/dev/ttyUSB0"\n', "needs backend"),
        ('rig = "sim"\n[gripper]\nbackend = "legato"\n', "either rig = NAME or device tables"),
    ],
)
def test_bad_rig_files_name_the_file_and_the_field(tmp_path: Path, body: str, message: str) -> None:
    path = write_rig_file(tmp_path, body)
    with pytest.raises(ConfigurationError, match=message) as caught:
        load_rig_file(path)
    assert str(path) in str(caught.value)


def test_calibration_paths_are_relative_to_the_rig_file(tmp_path: Path) -> None:
    body = LAB_RIG_FILE.replace('backend = "lab-tactile"', 'backend = "lab-tactile"\ncalibration = "cal/f.json"')
    spec = load_rig_file(write_rig_file(tmp_path, body))
    tactile = next(d for d in spec.devices if d.kind == "tactile")
    assert tactile.settings["calibration"] == str((tmp_path / "cal" / "f.json").resolve())


def test_missing_rig_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="does not exist"):
        resolve_rig_spec(str(tmp_path / "nope.toml"))


def test_wall_clock_ticks_at_its_period_and_counts_overruns(monkeypatch: pytest.MonkeyPatch) -> None:
    """On a fake monotonic clock, so that a busy machine cannot make a step late."""
    import forcepool.drivers.hardware_rig as hardware_rig

    now = [100.0]
    monkeypatch.setattr(hardware_rig.time, "monotonic", lambda: now[0])
    monkeypatch.setattr(hardware_rig.time, "sleep", lambda s: now.__setitem__(0, now[0] + s))
    clock = WallClock(0.002)
    for _ in range(5):
        clock.tick()
    assert clock.now_s() == pytest.approx(0.010)
    assert clock.overruns == 0
    now[0] += 0.0015  # work within the period: the next tick sleeps the rest of it
    clock.tick()
    assert clock.now_s() == pytest.approx(0.012)
    now[0] += 0.050  # a step 25 periods late: counted once, and the schedule restarts from now
    clock.tick()
    assert clock.overruns == 1
    clock.tick()
    assert clock.now_s() == pytest.approx(0.064)
    with pytest.raises(ConfigurationError):
        WallClock(0.0)


def run_collect(*args: str, pythonpath: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, COLUMNS="200")
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run([COLLECT, *args], capture_output=True, text=True, env=env, timeout=120)


def test_doctor_reports_every_device_of_a_rig_file(lab_package: Path, tmp_path: Path) -> None:
    path = write_rig_file(tmp_path, LAB_RIG_FILE)
    done = run_collect("doctor", "--rig", str(path), "--json", pythonpath=lab_package)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["healthy"] is True
    by_kind = {d["kind"]: d for d in report["devices"]}
    assert set(by_kind) == {"gripper", "tactile", "camera", "arm"}
    assert by_kind["gripper"]["details"].startswith("firmware 7")
    assert by_kind["tactile"]["rate_hz"] == 1234.0
    assert by_kind["camera"]["details"] == "image 640x480"


def test_doctor_names_the_failing_device_with_a_hint_and_checks_the_others(lab_package: Path, tmp_path: Path) -> None:
    path = write_rig_file(tmp_path, LAB_RIG_FILE.replace('"lab-tactile"', '"broken-tactile"'))
    done = run_collect("doctor", "--rig", str(path), pythonpath=lab_package)
    assert done.returncode == 4
    assert "NOT healthy" in done.stdout
    assert "tactile: DeviceError: lab fingers: no device at /dev/ttyNOPE" in done.stdout
    assert "hint: plug the fingers in" in done.stdout
    assert done.stdout.count(" ok ") == 3  # gripper, camera and arm were still checked
    assert "Traceback" not in done.stderr


def test_the_readmes_rig_file_is_valid_for_every_backend(tmp_path: Path) -> None:
    """The rig file printed under "Wiring a real rig" loads, and each table's settings are accepted by its backend
    (checked without opening hardware: through each backend's settings class)."""
    from forcepool.drivers.forte import ForteSettings
    from forcepool.drivers.franka_arm import FrankaArmSettings
    from forcepool.drivers.legato import LegatoSettings
    from forcepool.drivers.realsense_camera import RealSenseCameraSettings

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    section = readme.split("### Wiring a real rig", 1)[1]
    body = section.split("```toml\n", 1)[1].split("```", 1)[0]
    spec = load_rig_file(write_rig_file(tmp_path, body))
    assert spec.force_limit_n == 10.0 and spec.control_period_s == 0.002
    settings_classes = {
        "legato": LegatoSettings, "forte": ForteSettings, "realsense": RealSenseCameraSettings,
        "franka": FrankaArmSettings,
    }
    for device in spec.devices:
        assert device.backend in registry.available_backends(device.kind)
        settings_classes[device.backend].from_settings(device.settings)
