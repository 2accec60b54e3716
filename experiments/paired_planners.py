"""Two planners of one bench folder, seed-paired: A minus B per scenario and pooled over (scenario, seed).

    python experiments/paired_planners.py runs/bench/train8 cit_cut cit

For each scenario (and all of them together) the mean score / success / at-fault collisions of each,
and A's score minus B's with a percentile bootstrap 95 % interval over the shared seeds
(citsim.app.bench.paired). Used to compare two predictors under one planner, e.g. on training seeds.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from citsim.app.bench.paired import bootstrap_mean, by_seed
from citsim.app.bench.results import read_rows


def cell(runs: list[dict]) -> str:
    return (f"{np.mean([r['score'] for r in runs]):.3f} / {np.mean([r['success'] for r in runs]):.0%} / "
            f"{sum(r['at_fault_collision'] for r in runs)}")


def line(name: str, a: dict, b: dict) -> str:
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return f"| {name} | 0 | - | - | - |"
    diff = bootstrap_mean([a[s]["score"] - b[s]["score"] for s in seeds])
    return (f"| {name} | {len(seeds)} | {cell([a[s] for s in seeds])} | {cell([b[s] for s in seeds])} "
            f"| {diff.mean:+.3f} [{diff.low:+.3f}, {diff.high:+.3f}] |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a citsim bench output folder (its results.jsonl)")
    parser.add_argument("a", help="planner name (as in the results) whose score comes first")
    parser.add_argument("b", help="planner name it is compared with")
    args = parser.parse_args()
    groups = by_seed(read_rows(args.folder))
    names = {name for planners in groups.values() for name in planners}
    missing = [p for p in (args.a, args.b) if p not in names]
    if missing:
        sys.exit(f"{args.folder}: no results for {', '.join(missing)}; planners there: {', '.join(sorted(names))}")
    print(f"| scenario | seeds | {args.a} score / success / at-fault | {args.b} score / success / at-fault "
          f"| {args.a} − {args.b} score [95 % CI] |")
    print("| --- | --- | --- | --- | --- |")
    pooled_a, pooled_b = {}, {}
    for (scenario, traffic), planners in groups.items():
        a, b = planners.get(args.a, {}), planners.get(args.b, {})
        print(line(f"{scenario} ({traffic})", a, b))
        pooled_a.update({(scenario, traffic, s): r for s, r in a.items()})
        pooled_b.update({(scenario, traffic, s): r for s, r in b.items()})
    print(line("all, pooled", pooled_a, pooled_b))
    return 0


if __name__ == "__main__":
    sys.exit(main())
