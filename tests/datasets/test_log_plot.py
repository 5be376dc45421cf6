"""`collect log plot`'s drawing, on the log of a real trial on the built-in simulation, and its errors."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from forcepool.datasets.log_plot import check_mcap_file, default_plot_path, plot_trial_log
from forcepool.datasets.trial_log import TrialLogWriter, read_trial_log
from forcepool.protocols.errors import ConfigurationError, PoolError

COLLECT = str(Path(sys.executable).with_name("collect"))


@pytest.fixture(scope="module")
def foam_brick_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The MCAP log of one real trial of the foam brick on the sim rig (about two seconds)."""
    workdir = tmp_path_factory.mktemp("foam_brick")
    proc = subprocess.run([COLLECT, "run", "--object", "foam_brick", "--trials", "1", "--pool", str(workdir / "pool"),
                           "--json"], cwd=workdir, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    [trial] = json.loads(proc.stdout)["trials"]
    return Path(trial["log"])


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_plot_of_a_real_trial(foam_brick_log: Path, tmp_path: Path) -> None:
    log = read_trial_log(foam_brick_log)
    assert any(e["kind"] == "slip" for e in log.events) and any(e["kind"] == "tighten" for e in log.events)
    out = plot_trial_log(foam_brick_log, tmp_path / "plots" / "brick.png")
    assert out == tmp_path / "plots" / "brick.png"
    assert png_size(out) == (1080, 840) and out.stat().st_size > 40_000


def test_default_path_names_object_session_and_trial(foam_brick_log: Path, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    session_id = foam_brick_log.parent.parent.name
    assert default_plot_path(read_trial_log(foam_brick_log), tmp_path) == (
        tmp_path / f"foam_brick-{session_id}-trial-1.png")
    monkeypatch.chdir(tmp_path)
    out = plot_trial_log(foam_brick_log)
    assert out == Path(f"foam_brick-{session_id}-trial-1.png") and (tmp_path / out).is_file()
    assert not list(foam_brick_log.parent.glob("*.png"))  # nothing written into the pool


def test_a_log_cut_short_still_plots(foam_brick_log: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = foam_brick_log.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert not read_trial_log(cut).complete
    assert png_size(plot_trial_log(cut, tmp_path / "cut.png"))[0] == 1080


def test_missing_or_non_mcap_files_are_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="no such trial log"):
        plot_trial_log(tmp_path / "nothing.mcap")
    with pytest.raises(ConfigurationError, match="not a file"):
        check_mcap_file(tmp_path)
    text = tmp_path / "notes.mcap"
    text.write_text("id,predicted_force_n\n")
    with pytest.raises(ConfigurationError, match="not an MCAP file"):
        plot_trial_log(text)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(ConfigurationError, match="not an MCAP file"):
        plot_trial_log(empty)


def test_an_mcap_without_tactile_readings_or_a_bad_out(tmp_path: Path, foam_brick_log: Path) -> None:
    quiet = tmp_path / "quiet.mcap"
    with TrialLogWriter(quiet, 0, {"protocol": {}, "object": {"id": "x"}, "rig": {}, "trial": {"index": 1}}) as log:
        log.event(0.0, "transition", "start -> opening", state_to="opening")
    with pytest.raises(PoolError, match="holds no tactile readings"):
        plot_trial_log(quiet, tmp_path / "q.png")
    with pytest.raises(ConfigurationError, match="the plot is a PNG"):
        plot_trial_log(foam_brick_log, tmp_path / "brick.svg")
