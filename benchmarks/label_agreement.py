"""How often the labels are right: the protocol's rounded median and the verified label, against the known answer.

Runs a whole campaign (three trials, then verification) on the built-in simulation for each object of
forcepool.datasets.known_need (whose right label is the smallest 0.25 N level at or above m g / mu) and prints, by
shape, how many labels were exact, one 0.25 N step off, or worse, for the paper's rounded median
(``f_star_protocol_n``) and for the verified label (``f_star_n``), with what verification cost per object in
protocol seconds (simulated) and wall seconds.

Usage: python benchmarks/label_agreement.py [--per-shape N] [--seed S]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from collections import Counter, defaultdict
from pathlib import Path

from forcepool.collector.campaign import run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.known_need import STEP_N, known_need_objects
from forcepool.datasets.pool import Pool
from forcepool.drivers.registry import open_rig


def _agreement(label_n: float | None, right_n: float) -> str:
    if label_n is None:
        return "no label"
    steps = round((label_n - right_n) / STEP_N)
    return {0: "exact", 1: "one step high", -1: "one step low"}.get(steps, "worse")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-shape", type=int, default=21, help="objects per shape (default 21)")
    parser.add_argument("--seed", type=int, default=8, help="the seed that draws the objects (default 8)")
    args = parser.parse_args()
    objects = known_need_objects(args.per_shape, args.seed)
    counts: dict[str, dict[str, Counter[str]]] = defaultdict(lambda: defaultdict(Counter))
    protocol_s: list[float] = []
    wall_s: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        pool = Pool(Path(tmp) / "pool")
        for index, known in enumerate(objects, 1):
            with open_rig("sim", seed=3) as rig:
                result = run_campaign(rig, known.obj, ProtocolParams(), pool, seed=3)
            shape = known.obj.shape
            counts[shape]["protocol"][_agreement(result.f_star_protocol_n, known.right_label_n)] += 1
            counts[shape]["verified"][_agreement(result.f_star_n, known.right_label_n)] += 1
            lifts = result.verification.lifts if result.verification else []
            protocol_s.append(sum(lift.protocol_time_s for lift in lifts))
            wall_s.append(sum(lift.wall_time_s for lift in lifts))
            print(f"[{index}/{len(objects)}] {known.obj.id}: need {known.need_n:.3f} N, "
                  f"right {known.right_label_n:g} N, "
                  f"protocol {result.f_star_protocol_n}, verified {result.f_star_n} ({len(lifts)} lifts)", flush=True)
    kinds = ("exact", "one step high", "one step low", "worse", "no label")
    print()
    print(f"{'shape':<9} {'label':<9} " + " ".join(f"{k:>13}" for k in kinds))
    for shape in sorted(counts):
        for label in ("protocol", "verified"):
            print(f"{shape:<9} {label:<9} " + " ".join(f"{counts[shape][label][k]:>13}" for k in kinds))
    print()
    print(f"verification per object: protocol time median {statistics.median(protocol_s):.1f} s, max "
          f"{max(protocol_s):.1f} s; wall time median {statistics.median(wall_s):.2f} s, max {max(wall_s):.2f} s")


if __name__ == "__main__":
    main()
