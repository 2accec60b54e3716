"""Oracle cost: CPU seconds per oracle episode on fixed episodes, and a digest of each episode.

Each episode runs the oracle planner to its end at the planner's replanning period
(``PlannerConfig.replan_period_s``); its CPU time (``time.process_time``) is measured, and
its digest (SHA-256 of every cycle's record - candidates, cost terms, the chosen one - and
of the ego's state log) tells whether two runs, e.g. of two versions of the simulator,
drove the same episode bit for bit. The machine-speed reference (``machine_speed.py``) is
measured before and after.

    .venv/bin/python experiments/bench_oracle.py      # merge_interactive, lane_drop, exit_interactive, merge; seed 0
    .venv/bin/python experiments/bench_oracle.py --episodes merge:0 merge:1 --planner oracle_marginal --json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from machine_speed import reference
from citsim.app.runner import simulate
from envs.scenarios import builtin
from planners.registry import PLANNERS

EPISODES = ("merge_interactive:0", "lane_drop:0", "exit_interactive:0", "merge:0")
ORACLES = ("oracle", "oracle_marginal")


def parse_episode(item: str) -> tuple[str, int]:
    """``SCENARIO:SEED`` -> (scenario, seed); a clear error otherwise."""
    scenario, sep, seed = item.partition(":")
    if not sep or not seed.isdigit():
        raise argparse.ArgumentTypeError(f"{item!r} is not SCENARIO:SEED (e.g. merge:0)")
    builtin(scenario)  # an unknown scenario fails now, naming the valid ones
    return scenario, int(seed)


def bench(scenario: str, seed: int, planner: str) -> dict:
    """One oracle episode: its CPU and wall seconds, cycles, outcome and digest."""
    with tempfile.TemporaryDirectory() as folder:
        cycles_path = Path(folder) / "cycles.jsonl"
        wall, cpu = time.perf_counter(), time.process_time()
        episode, stats = simulate(builtin(scenario), PLANNERS[planner], seed, cycle_log=cycles_path)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        digest = hashlib.sha256(cycles_path.read_bytes())
    digest.update(np.ascontiguousarray(episode.log.arrays()["state"]).tobytes())
    return {"scenario": scenario, "seed": seed, "planner": planner, "cycles": stats["cycles"],
            "cpu_s": round(cpu, 3), "cpu_ms_per_cycle": round(1000 * cpu / max(stats["cycles"], 1), 1),
            "wall_s": round(wall, 3), "termination": episode.outcome()["termination"],
            "digest": digest.hexdigest()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", nargs="+", type=parse_episode, default=[parse_episode(e) for e in EPISODES],
                        metavar="SCENARIO:SEED", help=f"episodes (default: {' '.join(EPISODES)})")
    parser.add_argument("--planner", choices=ORACLES, default="oracle", help="which oracle (default: oracle)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    machine = {"before": reference()}
    results = []
    for scenario, seed in args.episodes:
        results.append(bench(scenario, seed, args.planner))
        print(f"done {scenario}:{seed} ({results[-1]['cpu_s']:.1f} CPU s)", file=sys.stderr)
    machine["after"] = reference()
    total = round(sum(r["cpu_s"] for r in results), 3)
    if args.json:
        print(json.dumps({"machine_reference": machine, "total_cpu_s": total, "results": results}, indent=2))
        return 0
    print(f"planner: {args.planner}; machine reference (before, after): {machine['before']}, {machine['after']}\n")
    print("| episode | cycles | CPU s | CPU ms / cycle | termination | digest |")
    print("|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['scenario']}:{r['seed']} | {r['cycles']} | {r['cpu_s']:.2f} | {r['cpu_ms_per_cycle']:.0f} | "
              f"{r['termination']} | {r['digest'][:12]} |")
    print(f"\ntotal: {total:.2f} CPU s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
