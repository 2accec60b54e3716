"""The interactive benchmark's goals, checked on a results folder: seed-paired, per scenario and pooled.

    python experiments/interactive_goals.py experiments/results/bench_interactive [--planner cit]

Prints, per scenario and planner, the mean score / success rate / at-fault collisions; then per scenario
(and pooled over the scenarios, pairing scenario x seed), the conditional oracle's score over the marginal one, the planner's over cv and over cslstm (mean and percentile bootstrap 95 %
interval, citsim.app.bench.paired), its place between the oracles, its at-fault collisions and its
success rate against the conditional oracle's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from citsim.app.bench.paired import CONDITIONAL, MARGINAL, bootstrap_mean, by_seed, oracle_position
from citsim.app.bench.results import read_rows


def difference(a: dict, b: dict):
    seeds = sorted(set(a) & set(b))
    return bootstrap_mean([a[s]["score"] - b[s]["score"] for s in seeds])


def interval(p) -> str:
    return "-" if p.mean is None else f"{p.mean:+.3f} [{p.low:+.3f}, {p.high:+.3f}]"


def row(name: str, runs: dict[str, dict], planner: str) -> str:
    mine, oracle = runs[planner], runs[CONDITIONAL]
    success = np.mean([r["success"] for r in mine.values()])
    ceiling = np.mean([r["success"] for r in oracle.values()])
    place = oracle_position(mine, runs[MARGINAL], oracle)
    return (f"| {name} | {len(mine)} | {interval(difference(oracle, runs[MARGINAL]))} "
            f"| {interval(difference(mine, runs['cv']))} | {interval(difference(mine, runs['cslstm']))} "
            f"| {'-' if place.mean is None else f'{place.mean:.2f} [{place.low:.2f}, {place.high:.2f}]'} "
            f"| {sum(r['at_fault_collision'] for r in mine.values())} | {success:.0%} / {ceiling:.0%} |")


def planner_table(groups: dict, names: list[str]) -> str:
    """One row per scenario, one "score / success / at-fault collisions" cell per planner of ``names``."""
    lines = ["| scenario | " + " | ".join(names) + " |", "|" + " --- |" * (len(names) + 1)]
    for (scenario, _), planners in groups.items():
        cells = []
        for name in names:
            runs = list(planners.get(name, {}).values())
            cells.append("-" if not runs else f"{np.mean([r['score'] for r in runs]):.3f} / "
                         f"{np.mean([r['success'] for r in runs]):.0%} / {sum(r['at_fault_collision'] for r in runs)}")
        lines.append(f"| {scenario} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a citsim bench output folder (its results.jsonl)")
    parser.add_argument("--planner", default="cit")
    args = parser.parse_args()
    groups = by_seed(read_rows(args.folder))
    pooled: dict[str, dict] = {}
    for (scenario, _), planners in groups.items():
        for name, runs in planners.items():
            pooled.setdefault(name, {}).update({(scenario, seed): r for seed, r in runs.items()})
    print(planner_table(groups, json.loads((args.folder / "suite.json").read_text())["planners"]) + "\n")
    p = args.planner
    print(f"| scenario | seeds | oracle − oracle_marginal | {p} − cv | {p} − cslstm | {p} between the oracles "
          f"| {p} at-fault collisions | {p} / oracle success |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for (scenario, traffic), planners in groups.items():
        print(row(f"{scenario} ({traffic})", planners, p))
    print(row("all, pooled", pooled, p))
    return 0


if __name__ == "__main__":
    sys.exit(main())
