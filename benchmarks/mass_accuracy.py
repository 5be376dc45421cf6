"""How well the arm weighs each object: the mass measured during the trials against the catalog's, on the sim.

Runs the trials (three by default, no verification: it does not change the weighing) of every object of the built-in
catalog on the simulation and prints, per object, the catalog mass, the session's measured mass (the median over
its trials), the error, and whether it meets the aim for objects of 20 g or more: within 5% or 3 g. The rig's force
limit is raised to 20 N so that the 1131 g bleach bottle (about 16 N of grasp force) is lifted too.

Usage: python benchmarks/mass_accuracy.py [--trials N] [--seed S]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from forcepool.collector.campaign import run_campaign
from forcepool.collector.params import ProtocolParams
from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.pool import Pool
from forcepool.drivers.registry import open_rig

AIM_FROM_G = 20.0
AIM_ABS_G = 3.0
AIM_REL = 0.05
FORCE_LIMIT_N = 20.0


def within_aim(measured_g: float, catalog_g: float) -> bool:
    """Whether a measured mass meets the aim: within 5% or 3 g of the catalog mass, whichever is wider."""
    return abs(measured_g - catalog_g) <= max(AIM_ABS_G, AIM_REL * catalog_g)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=3, help="trials per object (default 3)")
    parser.add_argument("--seed", type=int, default=3, help="the sim's noise seed (default 3)")
    args = parser.parse_args()
    params = ProtocolParams(trials=args.trials, verify=False, force_limit_n=FORCE_LIMIT_N)
    print(f"{'object':<18} {'catalog g':>10} {'measured g':>11} {'error g':>8} {'error %':>8}  aim")
    worst_rel = 0.0
    in_aim = aimed = 0
    with tempfile.TemporaryDirectory() as tmp, open_rig("sim", seed=args.seed, force_limit_n=FORCE_LIMIT_N) as rig:
        pool = Pool(Path(tmp) / "pool")
        for obj in load_catalog():
            result = run_campaign(rig, obj, params, pool, seed=args.seed)
            mass = result.mass
            if mass is None or mass.mass_g is None:
                what = "no trial held it" if mass is None else mass.text()
                verdict = "MISS" if obj.mass_g >= AIM_FROM_G else "-"
                aimed += obj.mass_g >= AIM_FROM_G
                print(f"{obj.id:<18} {obj.mass_g:>10.1f} {what:>28}  {verdict}  ({result.status})")
                continue
            error_g = mass.mass_g - obj.mass_g
            aim = "-"
            if obj.mass_g >= AIM_FROM_G:
                aimed += 1
                ok = within_aim(mass.mass_g, obj.mass_g)
                in_aim += ok
                aim = "ok" if ok else "MISS"
                worst_rel = max(worst_rel, abs(error_g) / obj.mass_g)
            print(f"{obj.id:<18} {obj.mass_g:>10.1f} {mass.mass_g:>11.2f} {error_g:>+8.2f} "
                  f"{100 * error_g / obj.mass_g:>+8.2f}  {aim}", flush=True)
    print(f"\nobjects of {AIM_FROM_G:g} g or more within {100 * AIM_REL:g}% or {AIM_ABS_G:g} g: {in_aim} of {aimed}; "
          f"worst relative error {100 * worst_rel:.2f}%")


if __name__ == "__main__":
    main()
