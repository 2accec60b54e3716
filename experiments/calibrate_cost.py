"""Calibrate one planner setting (a cost weight, a risk bound) on training seeds, for every planner alike.

    .venv/bin/python experiments/calibrate_cost.py --setting cost.weights.route --values 2 4 6 10 --out experiments/results/calibration_route.json
    .venv/bin/python experiments/calibrate_cost.py --setting cost.weights.risk --values 60 20 8 --planners cv cit --seeds 0 1 2
    .venv/bin/python experiments/calibrate_cost.py --summarise experiments/results/calibration_route.json

Every (value, planner, scenario, seed) episode runs through
``citsim.app.runner.simulate`` with the setting (its dotted path in the
planner config TOML) at that value, the others at their defaults or those
of ``--config``, and is scored with the benchmark's score. A value replaces
the current one (the first of ``--values``) only where its mean score over
all planners and scenarios together (one cost for every planner) beats the
current one's with a seed-paired bootstrap 95 % interval that excludes 0;
among those, the best. The tables also give each planner's own paired
difference and the at-fault collisions (they score 0, so the rule prices
them; whether a setting is worth its collisions is left to the reader).
Seeds are training seeds (from 0); the benchmark's held-out seeds start at
100000.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from citsim.app.bench.paired import bootstrap_mean
from citsim.app.closed_loop_metrics import episode_metrics
from citsim.app.runner import simulate
from envs.scenarios import INTERACTIVE, load_scenario
from planners.config import load_planner_config, with_setting
from planners.registry import resolve_planner

FIELDS = ("score", "success", "at_fault_collision", "time_to_goal_s", "follower_hard_brake_s", "fallbacks")


def _interval(paired: dict | None) -> str:
    if not paired or paired["ci95"] is None:
        return "–"
    return f"{paired['mean']:+.3f} [{paired['ci95'][0]:+.3f}, {paired['ci95'][1]:+.3f}]"


def number(text: str) -> int | float:
    """A setting's value: an integer where it is written as one (``num_candidates``), else a float."""
    try:
        return int(text)
    except ValueError:
        return float(text)


def summarise(episodes: list[dict], setting: str, values: list[float], planners: list[str]) -> tuple[float, list[dict]]:
    """Print the sweep's table; returns the chosen value (the first one unless another wins) and the summary."""
    groups = planners + ["all"]
    scores = {v: {(e["planner"], e["scenario"], e["seed"]): e for e in episodes if e["value"] == v} for v in values}
    current = values[0]
    summary = []
    for value in values:
        row = {"setting": setting, "value": value}
        for group in groups:
            mine = [e for e in scores[value].values() if group in (e["planner"], "all")]
            row[group] = _cell(mine)
            if value != current:
                keys = [k for k in scores[current] if group in (k[0], "all") and k in scores[value]]
                row[group]["paired_vs_current"] = bootstrap_mean(
                    [scores[value][k]["score"] - scores[current][k]["score"] for k in keys]).to_json()
        summary.append(row)
    best = current
    for row in summary[1:]:
        paired = row["all"]["paired_vs_current"]
        better = paired["ci95"] is not None and paired["ci95"][0] > 0
        if better and row["all"]["score"] > next(r["all"]["score"] for r in summary if r["value"] == best):
            best = row["value"]
    print(f"| {setting} | " + " | ".join(f"{g} score / success / at-fault" for g in groups) + " | "
          + " | ".join(f"{g}: Δ score vs {current:g} [95 % CI]" for g in groups) + " |")
    print("|---|" + "---|" * (2 * len(groups)))
    for row in summary:
        cells = [_text(row[g]) for g in groups]
        deltas = [_interval(row[g].get("paired_vs_current")) for g in groups]
        print(f"| {row['value']:g}{' (chosen)' if row['value'] == best else ''} | " + " | ".join(cells + deltas) + " |")
    scenarios = list(dict.fromkeys(e["scenario"] for e in episodes))
    columns = [(p, s) for p in planners for s in scenarios]
    print(f"\n| {setting} | " + " | ".join(f"{p} {s}" for p, s in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for value in values:
        cells = [_text(_cell([e for e in scores[value].values() if (e["planner"], e["scenario"]) == c])) for c in columns]
        print(f"| {value:g} | " + " | ".join(cells) + " |")
    return best, summary


def _cell(episodes: list[dict]) -> dict:
    return {"score": float(np.mean([e["score"] for e in episodes])),
            "success": float(np.mean([e["success"] for e in episodes])),
            "at_fault_collisions": int(sum(e["at_fault_collision"] for e in episodes)), "episodes": len(episodes)}


def _text(cell: dict) -> str:
    return f"{cell['score']:.3f} / {cell['success']:.0%} / {cell['at_fault_collisions']}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--setting", default="cost.weights.risk",
                        help="the planner setting to sweep, as its dotted path (cost.weights.route, change_risk_bound)")
    parser.add_argument("--values", type=number, nargs="+", default=[60.0, 20.0, 8.0],
                        help="values to compare; the first is the current one the others must beat")
    parser.add_argument("--config", type=Path, help="planner config TOML for the other settings (default: built-in)")
    parser.add_argument("--scenarios", nargs="+", default=list(INTERACTIVE))
    parser.add_argument("--planners", nargs="+", default=["cv", "cit"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, help="write every episode's fields and the summary as JSON here")
    parser.add_argument("--summarise", type=Path, help="print the table of a saved sweep (its --out) instead of running")
    args = parser.parse_args(argv)
    if args.summarise:
        saved = json.loads(args.summarise.read_text())
        episodes = saved["episodes"]
        summarise(episodes, saved["setting"], saved["values"], list(dict.fromkeys(e["planner"] for e in episodes)))
        return 0
    if any(s >= 100000 for s in args.seeds):
        parser.error("--seeds: calibrate on training seeds (below 100000); the benchmark's are held out")
    base = load_planner_config(args.config)
    episodes = []
    for value in args.values:
        config = with_setting(base, args.setting, value)
        for planner in args.planners:
            spec = resolve_planner(planner)
            for name in args.scenarios:
                for seed in args.seeds:
                    episode, stats = simulate(load_scenario(name), spec, seed, config=config)
                    m = episode_metrics(episode, stats)
                    episodes.append({"value": value, "planner": planner, "scenario": name, "seed": seed,
                                     **{k: m[k] for k in FIELDS}})
                    print(f"{args.setting} {value:g} {planner} {name} seed {seed}: score {m['score']:.3f} "
                          f"({m['termination']})", file=sys.stderr, flush=True)
    best, summary = summarise(episodes, args.setting, args.values, args.planners)
    if args.out:
        args.out.write_text(json.dumps({"setting": args.setting, "values": args.values, "seeds": args.seeds,
                                        "scenarios": args.scenarios, "config": None if args.config is None
                                        else str(args.config), "chosen": best, "summary": summary,
                                        "episodes": episodes}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
