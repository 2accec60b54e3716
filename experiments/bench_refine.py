"""Refinement (OSQP) time per planning cycle, this version against another commit's, on the same recorded cycles.

The planner runs ``bench_planner.py``'s highway scenes (K candidates, N vehicles) and every
cycle's refinement inputs are recorded; then each version of ``planners/refine.py`` (this
checkout's, and ``--against REV``'s from git) refines the whole sequence with a fresh refiner,
the two alternating ``--rounds`` times, so that a busy machine slows both alike. Reported per
version: refinement p50 / p95 ms a cycle, OSQP iterations a cycle (p50, summed over its
problems), the share of cycles that had to free a first acceleration (retry rate), and the
largest position difference between the versions' trajectories. The machine-speed reference
(``machine_speed.py``) is measured before and after.

    .venv/bin/python experiments/bench_refine.py --against 7aee370 --predictor cit --json
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_planner import make_predictor
from machine_speed import reference
from envs.episode import Episode
from envs.scenarios import builtin
from planners.config import PlannerConfig
from planners.planner import Planner


def record(k: int, n: int, predictor, cycles: int, seed: int) -> tuple[Planner, list[tuple]]:
    """``cycles`` planning cycles of bench_planner's scene; each one's refinement arguments (a reference line of
    the planner's own making)."""
    scenario = builtin("highway").with_overrides(vehicles_count=n, vehicles_density=4.0, duration_s=1e4)
    base = PlannerConfig()
    config = dataclasses.replace(base, proposal=dataclasses.replace(base.proposal, num_candidates=k))
    episode = Episode(scenario, seed)
    planner = Planner(f"bench-{k}", predictor, episode.world.layout, scenario.ego_target_speed_mps, config,
                      max_vehicles=n)
    episode.advance(3.0)
    calls, refine = [], planner.refiner.refine

    def recording(*args):
        calls.append(args)
        return refine(*args)

    planner.refiner.refine = recording
    for _ in range(cycles):
        decision = planner.cycle(episode)
        episode.execute(decision.plan, planner.replan_period_s)
        if episode.done:
            break
    return planner, calls


def refine_module(revision: str | None):
    """``planners/refine.py`` of this checkout (None) or of a git revision."""
    if revision is None:
        from planners import refine
        return refine
    source = subprocess.run(["git", "show", f"{revision}:planners/refine.py"], check=True, capture_output=True,
                            text=True).stdout
    path = Path(tempfile.mkdtemp()) / "refine_at_revision.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(f"refine_{revision}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def replay(module, planner: Planner, calls: list[tuple]) -> tuple[list[float], list, list[int], list[bool]]:
    """One version's refinement of the recorded cycles: ms, trajectories, iterations and retries of each."""
    refiner = module.TrajectoryRefiner(planner.config.refine, planner.refiner.max_candidates)
    ms, positions, iterations, relaxed = [], [], [], []
    for args in calls:
        start = time.perf_counter()
        refined = refiner.refine(*args)
        ms.append((time.perf_counter() - start) * 1e3)
        positions.append(refined.position)
        iterations.append(refined.iterations)
        relaxed.append(refiner.relaxed)
    return ms, positions, iterations, relaxed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", required=True, help="the git revision to compare with (e.g. 7aee370)")
    parser.add_argument("--k", type=int, default=9)
    parser.add_argument("--n", type=int, default=20)
    parser.add_argument("--predictor", default="cv", help="cv (default) or a learned one with shipped weights")
    parser.add_argument("--cycles", type=int, default=40)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--rounds", type=int, default=5, help="alternations of the two versions (default: 5)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    machine = {"before": reference()}
    predictor = make_predictor(args.predictor, False)
    recorded = [record(args.k, args.n, predictor, args.cycles, seed) for seed in args.seeds]
    versions = {"this": refine_module(None), args.against: refine_module(args.against)}
    runs = {name: [] for name in versions}
    for _ in range(args.rounds):
        for name, module in versions.items():
            runs[name].append([replay(module, planner, calls) for planner, calls in recorded])
    machine["after"] = reference()
    first = {name: [cycle for seed in rounds[0] for cycle in zip(*seed)] for name, rounds in runs.items()}
    results = {}
    for name, rounds in runs.items():
        ms = [t for seeds in rounds for seed in seeds for t in seed[0]]
        results[name] = {
            "cycles": len(first[name]),
            "refine_ms": {"p50": round(float(np.percentile(ms, 50)), 2), "p95": round(float(np.percentile(ms, 95)), 2)},
            "iterations_p50": float(np.median([c[2] for c in first[name]])),
            "retry_rate": round(float(np.mean([c[3] for c in first[name]])), 3),
        }
    difference = max(float(np.abs(a[1] - b[1]).max()) for a, b in zip(first["this"], first[args.against]))
    out = {"machine_reference": machine, "k": args.k, "n": args.n, "predictor": predictor.name, "seeds": args.seeds,
           "rounds": args.rounds, "results": results, "max_position_difference_m": difference}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"predictor {predictor.name}, K={args.k}, N={args.n}, seeds {args.seeds}, {args.rounds} rounds; machine "
          f"reference (before, after): {machine['before']}, {machine['after']}\n")
    print("| version | refine p50 / p95 ms | iterations p50 | retry rate |\n|---|---|---|---|")
    for name, r in results.items():
        print(f"| {name} | {r['refine_ms']['p50']:.2f} / {r['refine_ms']['p95']:.2f} | {r['iterations_p50']:.0f} | "
              f"{r['retry_rate']:.3f} |")
    print(f"\nlargest position difference between the versions: {difference:.2e} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
