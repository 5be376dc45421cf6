"""How long `collect --help` takes to start, against a bare Python start in the same run.

    python benchmarks/cli_startup.py [--repeats 10]

Prints the median wall time of each over the repeats and their ratio. The shared machines are noisy: read the
ratio, not the seconds.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

COLLECT = str(Path(sys.executable).with_name("collect"))


def _median_s(command: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    repeats = parser.parse_args().repeats
    bare_s = _median_s([sys.executable, "-c", "pass"], repeats)
    typer_s = _median_s([sys.executable, "-c", "import typer"], repeats)
    help_s = _median_s([COLLECT, "--help"], repeats)
    run_help_s = _median_s([COLLECT, "run", "--help"], repeats)
    print(f"bare python          {bare_s * 1000:7.0f} ms")
    print(f"python -c 'import typer' {typer_s * 1000:5.0f} ms")
    print(f"collect --help       {help_s * 1000:7.0f} ms  ({help_s / bare_s:.1f}x bare python, "
          f"{help_s - typer_s:+.3f} s over typer alone)")
    print(f"collect run --help   {run_help_s * 1000:7.0f} ms  ({run_help_s / bare_s:.1f}x bare python)")


if __name__ == "__main__":
    main()
