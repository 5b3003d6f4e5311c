"""Run the conventional bench with some of the robust planner's module constants set otherwise,
to measure a setting without editing the code (the numbers in README, "choosing the settings on
other seeds", came from this).

    .venv/bin/python scripts/bench_variant.py --out runs/dev-s1-lookahead --seed 1 --trials 300 SHORTENING=lookahead
    .venv/bin/python scripts/bench_variant.py --out runs/dev-s1-penalty1 --seed 1 --trials 300 COST_PENALTY=1.0
    .venv/bin/python scripts/planner_tables.py runs/dev-s1-base/records.jsonl runs/dev-s1-penalty1/records.jsonl

A NAME=VALUE names a constant of llmnav_local.robotics.costgrid, sim.robust, sim.tight_spots
or sim.motion_model (the first module that has it); VALUE is read as that constant's type. The
run is in this one process (--workers 1: spawned workers would not see the change), resumable
like any bench run. Records say planner "robust" and nothing of the variant: keep one --out per
variant.
"""
from __future__ import annotations

import argparse
import sys
import time


def main(argv=None) -> int:
    from llmnav_local.robotics import costgrid
    from llmnav_local.sim import motion_model, robust, tight_spots

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trials", type=int, default=600)
    ap.add_argument("--scene", default="all")
    ap.add_argument("settings", nargs="*", metavar="NAME=VALUE")
    args = ap.parse_args(argv)
    modules = (costgrid, robust, tight_spots, motion_model)
    for kv in args.settings:
        name, sep, value = kv.partition("=")
        mod = next((m for m in modules if name and name.isupper() and hasattr(m, name)), None)
        if not sep or mod is None:
            print(f"error: {kv!r} is not NAME=VALUE for a constant of "
                  f"{', '.join(m.__name__ for m in modules)}", file=sys.stderr)
            return 2
        cur = getattr(mod, name)
        try:
            new = (value.lower() in ("1", "true", "yes")) if isinstance(cur, bool) else type(cur)(value)
        except (TypeError, ValueError):
            print(f"error: {name} is a {type(cur).__name__}; {value!r} is not", file=sys.stderr)
            return 2
        setattr(mod, name, new)
        print(f"{mod.__name__}.{name} = {new!r} (was {cur!r})")
    from llmnav_local.bench.runner import run_bench

    t0 = time.perf_counter()
    run_bench(args.out, scenes=args.scene, methods=("conventional",), trials=args.trials, seed=args.seed,
              workers=1, planner="robust")
    print(f"{time.perf_counter() - t0:.0f} s; records in {args.out}/records.jsonl")
    return 0


if __name__ == "__main__":
    sys.exit(main())
