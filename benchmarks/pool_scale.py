"""How the data-side commands scale with the pool: import, list, show, export, report and evaluate at 1,000 and
10,000 objects, each as the real `collect` command, with its CPU time and peak memory (of that process alone).

The pools are imported from a generated Exp-Force CSV (one small PNG image per object; masses and forces spread as
in the published pool). Aim: every command linear in the pool; report at 10,000 objects under 15 s of CPU and
500 MB; `pool list` at 10,000 objects under 1 s of CPU. The first `pool list` after the import reads every
session and writes the pool's index; the commands after it read the index (see forcepool.datasets.pool_index).
The last column is the CPU per object, which a linear command keeps about constant from one size to the next.

The read-only commands that are quick (pool list, pool show) can be run several times (--repeat N), the median CPU
shown: on a loaded machine one run's CPU time swings by a third.

Usage: python benchmarks/pool_scale.py [--sizes 1000 10000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import csv
import os
import random
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

COLLECT = str(Path(sys.executable).with_name("collect"))


def _write_table(folder: Path, count: int) -> Path:
    """An Exp-Force CSV of count objects, with a 32x32 PNG each."""
    rng = random.Random(count)
    images = folder / "images"
    images.mkdir(parents=True)
    png = cv2.imencode(".png", np.full((32, 32, 3), 128, np.uint8))[1].tobytes()
    table = folder / "pool.csv"
    with table.open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(["Object", "Image", "Mass", "Gripping Force"])
        for index in range(count):
            (images / f"object-{index}.png").write_bytes(png)
            mass_g = round(10 ** rng.uniform(1, 3.3), 1)
            force_n = max(0.25, round(min(mass_g / 1000 * 9.81 / rng.uniform(0.3, 1.0), 40) * 4) / 4)
            writer.writerow([f"benchmark object {index}", f"images/object-{index}.png", mass_g, force_n])
    return table


def _measure(command: list[str]) -> tuple[float, float]:
    """CPU s and peak resident MB of one command (its own process, from wait4), which must succeed."""
    with open(os.devnull, "w") as devnull:
        process = subprocess.Popen(command, stdout=devnull, stderr=subprocess.PIPE)
        assert process.stderr is not None
        _, status, usage = os.wait4(process.pid, 0)
        error = process.stderr.read().decode(errors="replace")
        process.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(command)} failed: {error[-2000:]}")
    return usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024


def _commands(work: Path, table: Path) -> list[tuple[str, list[str], bool]]:
    """Each command in the order run: its name, its arguments, and whether it may be repeated (it only reads)."""
    pool = ["--pool", str(work / "pool")]
    return [
        ("pool import", [COLLECT, "pool", "import", str(table), "--format", "expforce-csv", *pool], False),
        ("pool list, 1st", [COLLECT, "pool", "list", *pool], False),  # reads every session, writes the index
        ("pool list", [COLLECT, "pool", "list", *pool], True),
        ("pool list --json", [COLLECT, "pool", "list", "--json", *pool], True),
        ("pool show", [COLLECT, "pool", "show", "benchmark_object_7", *pool], True),
        ("export jsonl", [COLLECT, "export", "--format", "jsonl", "--out", str(work / "export"), *pool], False),
        ("report", [COLLECT, "report", "--out", str(work / "report"), *pool], False),
        ("evaluate", [COLLECT, "evaluate", "--baseline", "all", *pool], False),
    ]


def _measure_median(command: list[str], runs: int) -> tuple[float, float]:
    """The median CPU s of runs runs of command, and the largest peak resident MB among them."""
    measured = [_measure(command) for _ in range(runs)]
    return statistics.median(cpu for cpu, _ in measured), max(mb for _, mb in measured)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--repeat", type=int, default=1, help="runs of each quick read-only command (median shown)")
    args = parser.parse_args()
    results: dict[str, dict[int, tuple[float, float]]] = {}
    for size in args.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            table = _write_table(work / "table", size)
            for name, command, repeatable in _commands(work, table):
                results.setdefault(name, {})[size] = _measure_median(command, args.repeat if repeatable else 1)
    print(f"{'command':18s}" + "".join(f"{f'{size:,} objects':>26s}" for size in args.sizes) + "  CPU per object")
    for name, by_size in results.items():
        cells = "".join(f"{by_size[size][0]:9.2f} s CPU {by_size[size][1]:7.0f} MB" for size in args.sizes)
        per_object = "  ".join(f"{by_size[size][0] / size * 1000:.2f} ms" for size in args.sizes)
        print(f"{name:18s}{cells}  {per_object}")


if __name__ == "__main__":
    main()
