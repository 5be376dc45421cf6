"""``collect calibrate fingers``: interactive against the emulated board, offline from a CSV, and its errors."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from forcepool.collector.cli import calibrate as calibrate_cli
from forcepool.collector.cli.calibrate import calibrate_app
from forcepool.drivers.finger_calibration import FingerCalibration
from forcepool.sim.forte_emulator import ForteBoardEmulator

runner = CliRunner()


def test_interactive_session_against_the_emulator(tmp_path, monkeypatch):
    out = tmp_path / "fingers.json"
    with ForteBoardEmulator(seed=5) as board:
        prompts = []

        def place_load(message):
            """The operator: put the load the prompt asks for on the finger it names."""
            prompts.append(message)
            match = re.match(r"Place ([0-9.]+) N on the (left|right) finger", message)
            if match:
                load = float(match.group(1))
                board.set_load((load, 0.0) if match.group(2) == "left" else (0.0, load))
            else:
                board.set_load((0.0, 0.0))

        monkeypatch.setattr(calibrate_cli, "_wait_for_enter", place_load)
        result = runner.invoke(
            calibrate_app,
            ["fingers", "--port", board.port, "--seconds", "0.15", "--out", str(out)],
        )
        assert result.exit_code == 0, result.output
        assert len(prompts) == 1 + 2 * 8  # the default eight loads
        fitted = FingerCalibration.load(out)
        truth = board.calibration()
    channels = tuple(board.gains * 1.5)
    assert fitted.forces_n(channels) == pytest.approx(truth.forces_n(channels), abs=0.05)
    assert re.search(r"left: RMSE 0\.0\d\d N, leave-one-out 0\.0\d\d N, over 8 readings", result.output)
    assert "right: RMSE" in result.output


def test_from_csv(tmp_path):
    readings = tmp_path / "readings.csv"
    rows = ["finger,load_n,ch1,ch2,ch3"]
    for finger in ("left", "right"):
        for load in (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0):
            rows.append(f"{finger},{load},{0.2 * load:.4f},{0.1 * load:.4f},{0.05 * load + 0.001:.4f}")
    readings.write_text("\n".join(rows) + "\n")
    out = tmp_path / "cal.json"
    result = runner.invoke(calibrate_app, ["fingers", "--from-csv", str(readings), "--out", str(out)])
    assert result.exit_code == 0, result.output
    calibration = FingerCalibration.load(out)
    assert calibration.forces_n((0.2, 0.1, 0.051, 0.4, 0.2, 0.101)) == pytest.approx((1.0, 2.0), abs=1e-3)
    assert "from-csv" in calibration.source


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("finger,load_n,ch1,ch2\nleft,0,0,0\n", r"readings\.csv:1: the header lacks the column\(s\) ch3"),
        ("finger,load_n,ch1,ch2,ch3\nthumb,0,0,0,0\n", "line 2: finger"),
        ("finger,load_n,ch1,ch2,ch3\nleft,heavy,0,0,0\n", "line 2: load_n"),
        ("finger,load_n,ch1,ch2,ch3\n" + "".join(f"left,{i % 3},{i},{i},{i}\n" for i in range(8)), "right finger"),
        ("finger,load_n,ch1,ch2,ch3\n", "no readings"),
    ],
)
def test_bad_csv_is_one_clear_line(tmp_path, content, match):
    readings = tmp_path / "readings.csv"
    readings.write_text(content)
    result = runner.invoke(calibrate_app, ["fingers", "--from-csv", str(readings), "--out", str(tmp_path / "c.json")])
    assert result.exit_code == 2
    assert re.search(match, result.output)
    assert "Traceback" not in result.output
    assert not (tmp_path / "c.json").exists()


def test_bad_options(tmp_path):
    out = str(tmp_path / "c.json")
    result = runner.invoke(calibrate_app, ["fingers", "--out", out])
    assert result.exit_code == 2 and "either --port" in result.output
    result = runner.invoke(calibrate_app, ["fingers", "--port", "/dev/x", "--loads-n", "1,1", "--out", out])
    assert result.exit_code == 2 and "at least 8 loads" in result.output
    result = runner.invoke(calibrate_app, ["fingers", "--port", "/dev/nonexistent-forte", "--out", out])
    assert result.exit_code == 4 and "no device" in result.output
