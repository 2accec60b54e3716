"""Two planners of bench folders, seed-paired: A minus B per scenario and pooled over (scenario, seed).

    python experiments/paired_planners.py runs/bench/train8 cit_cut cit
    python experiments/paired_planners.py runs/bench/after cit cit --b-folder runs/bench/before --pool cv

For each scenario (and all of them together) the mean score / success / at-fault collisions of each,
and A's score minus B's with a percentile bootstrap 95 % interval over the shared seeds
(citsim.app.bench.paired). Used to compare two predictors under one planner, or one planner before and
after a change of code (``--b-folder``: B's results come from there), e.g. on training seeds.
``--pool P ...``: also compare these planners between the two folders, and pool every planner's pairs
in a last row (one change judged for every planner alike).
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
    parser.add_argument("--b-folder", type=Path, help="B's bench folder (default: the same folder)")
    parser.add_argument("--pool", nargs="+", default=[], help="more planners compared between the two folders")
    args = parser.parse_args()
    groups_a = results(args.folder, [args.a, *args.pool])
    groups_b = results(args.b_folder or args.folder, [args.b, *args.pool])
    print(f"| scenario | seeds | {args.a} score / success / at-fault | {args.b} score / success / at-fault "
          f"| {args.a} − {args.b} score [95 % CI] |")
    print("| --- | --- | --- | --- | --- |")
    everyone_a, everyone_b = {}, {}
    for name_a, name_b in [(args.a, args.b), *((p, p) for p in args.pool)]:
        pooled_a, pooled_b = {}, {}
        for group, planners in groups_a.items():
            a, b = planners.get(name_a, {}), groups_b.get(group, {}).get(name_b, {})
            label = f"{group[0]} ({group[1]})" + (f", {name_a}" if args.pool else "")
            print(line(label, a, b))
            pooled_a.update({(*group, name_a, s): r for s, r in a.items()})
            pooled_b.update({(*group, name_a, s): r for s, r in b.items()})
        print(line("all, pooled" + (f", {name_a}" if args.pool else ""), pooled_a, pooled_b))
        everyone_a.update(pooled_a)
        everyone_b.update(pooled_b)
    if args.pool:
        print(line("every planner, pooled", everyone_a, everyone_b))
    return 0


def results(folder: Path, planners: list[str]) -> dict:
    """(scenario, traffic) -> planner -> seed -> row of ``folder``, after checking that ``planners`` ran there."""
    groups = by_seed(read_rows(folder))
    names = {name for found in groups.values() for name in found}
    missing = [p for p in planners if p not in names]
    if missing:
        sys.exit(f"{folder}: no results for {', '.join(missing)}; planners there: {', '.join(sorted(names))}")
    return groups


if __name__ == "__main__":
    sys.exit(main())
