"""`collect run` in a terminal offers teleoperation when the object needs it (a real pseudo-terminal, no mock)."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

#: The installed entry point of this environment (a bare ``collect`` would be whatever PATH finds first).
COLLECT = str(Path(sys.executable).with_name("collect"))


def read_until(fd: int, text: str, timeout_s: float = 120.0) -> str:
    seen = b""
    deadline = time.monotonic() + timeout_s
    while text.encode() not in seen:
        assert time.monotonic() < deadline, f"no {text!r} in {seen.decode(errors='replace')[-2000:]}"
        ready, _, _ = select.select([fd], [], [], 0.5)
        if ready:
            try:
                seen += os.read(fd, 65536)
            except OSError:  # EIO: the child closed the terminal
                break
    return seen.decode(errors="replace")


def test_a_run_that_needs_teleoperation_offers_it_and_a_no_keeps_exit_3(tmp_path: Path) -> None:
    master, slave = os.openpty()
    env = dict(os.environ, COLUMNS="120", TERM="xterm")
    process = subprocess.Popen(
        [COLLECT, "run", "--object", "pudding_box", "--trials", "1", "--force-limit-n", "2.5", "--pool",
         str(tmp_path / "pool")],
        stdin=slave, stdout=slave, stderr=slave, env=env, cwd=tmp_path, close_fds=True,
    )
    os.close(slave)
    try:
        read_until(master, "start teleoperation of pudding_box now?")
        os.write(master, b"n\r")
        rest = read_until(master, "collect teleop --object pudding_box")
        assert process.wait(timeout=60) == 3
        assert "Traceback" not in rest
    finally:
        if process.poll() is None:
            process.kill()
        os.close(master)
