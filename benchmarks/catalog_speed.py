"""How fast a whole catalog is measured by one `collect run --all --jobs N`, against a shell loop of one
`collect run --object ID` per object, in the same run, and whether both give every object the same F*.

Prints, for each way: wall time, CPU time (the command and every process it started), the simulated protocol time
of all the campaigns (trials and verification lifts), the real-time factor (protocol time over wall time; aim: at
least 60 for `--all --jobs 2` on the 2-core machine), and the ratio of the two wall times. Then every object whose
status or F* differs between the two (there should be none).

Usage: python benchmarks/catalog_speed.py [--jobs 2] [--catalog FILE] [--limit N]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from forcepool.datasets.catalog import load_catalog, load_catalog_files

COLLECT = str(Path(sys.executable).with_name("collect"))


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _protocol_time_s(report: dict[str, Any]) -> float:
    lifts = (report.get("verification") or {}).get("lifts", [])
    return sum(t["protocol_time_s"] for t in report.get("trials", [])) + sum(lift["protocol_time_s"] for lift in lifts)


def _timed(commands: list[list[str]]) -> tuple[float, float, list[dict[str, Any]]]:
    """Run the commands one after another: wall s, CPU s, and the per-object JSON reports they printed."""
    cpu_before_s, start_s = _children_cpu_s(), time.perf_counter()
    reports: list[dict[str, Any]] = []
    for command in commands:
        proc = subprocess.run(command, capture_output=True, text=True)
        if proc.returncode not in (0, 3):
            raise SystemExit(f"{' '.join(command)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
        out = json.loads(proc.stdout)
        reports.extend(out if isinstance(out, list) else [out])
    return time.perf_counter() - start_s, _children_cpu_s() - cpu_before_s, reports


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--catalog", type=Path, action="append", default=[])
    parser.add_argument("--limit", type=int, default=None, help="measure only the first N objects")
    args = parser.parse_args()
    catalog = load_catalog_files(args.catalog) if args.catalog else load_catalog()
    ids = catalog.ids()[: args.limit]
    catalog_args = [arg for path in args.catalog for arg in ("--catalog", str(path))]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        objects = [arg for object_id in ids for arg in ("--object", object_id)]
        all_wall_s, all_cpu_s, all_reports = _timed(
            [[COLLECT, "run", *objects, "--jobs", str(args.jobs), "--json", "--pool", str(work / "all"),
              *catalog_args]])
        loop_wall_s, loop_cpu_s, loop_reports = _timed(
            [[COLLECT, "run", "--object", object_id, "--json", "--pool", str(work / "loop"), *catalog_args]
             for object_id in ids])
    protocol_s = sum(_protocol_time_s(r) for r in loop_reports)
    print(f"{len(ids)} objects, {protocol_s:.0f} s of simulated protocol time")
    for label, wall_s, cpu_s in ((f"run --jobs {args.jobs}", all_wall_s, all_cpu_s),
                                 ("serial loop", loop_wall_s, loop_cpu_s)):
        print(f"  {label:14s} wall {wall_s:7.1f} s  CPU {cpu_s:7.1f} s  {protocol_s / wall_s:5.1f}x real time")
    print(f"  the serial loop takes {loop_wall_s / all_wall_s:.2f}x the wall time of --jobs {args.jobs}")
    by_object = {r["object"]: (r["status"], r["f_star_n"]) for r in all_reports}
    differ = [(r["object"], by_object.get(r["object"]), (r["status"], r["f_star_n"])) for r in loop_reports
              if by_object.get(r["object"]) != (r["status"], r["f_star_n"])]
    print(f"objects whose status or F* differ: {len(differ)}")
    for object_id, many, alone in differ:
        print(f"  {object_id}: --jobs {many}, alone {alone}")


if __name__ == "__main__":
    main()
