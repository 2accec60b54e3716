"""Run closed-loop episodes of a scenario with a planner and summarise them."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tqdm import tqdm

from citsim.runner import PLANNERS, aggregate, check_planner, run_episode, write_json_atomic
from envs.scenarios import load_scenario


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="merge", help="built-in name or a .toml file (default: merge)")
    parser.add_argument("--planner", default="idm", help=f"one of {', '.join(PLANNERS)} (default: idm)")
    parser.add_argument("--seed", type=int, default=0, help="first episode seed (default: 0)")
    parser.add_argument("--episodes", type=int, default=1, help="episodes, seeds seed..seed+E-1 (default: 1)")
    parser.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    parser.add_argument("--no-record", action="store_true", help="write no Rerun recordings")
    parser.add_argument("--json", action="store_true", help="print summary.json on stdout")


def default_out_dir(scenario: str, planner: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{stamp}-{Path(scenario).stem}-{planner}"
    out, n = base, 1
    while out.exists():
        out, n = base.with_name(f"{base.name}-{n}"), n + 1
    return out


def main(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    check_planner(args.planner)
    if args.episodes < 1:
        raise ValueError("--episodes must be at least 1")
    out = args.out or default_out_dir(args.scenario, args.planner)
    out.mkdir(parents=True, exist_ok=True)
    log = sys.stderr if args.json else sys.stdout
    if args.planner == "idm":
        print("note: the ego is driven by the reference IDM/MOBIL driver (no prediction, no recording)", file=log)
    episodes = []
    document = {"scenario": scenario.name, "planner": args.planner, "episodes": episodes}
    for seed in tqdm(range(args.seed, args.seed + args.episodes), desc=f"{scenario.name}/{args.planner}",
                     unit="episode", file=sys.stderr):
        episodes.append(run_episode(scenario, args.planner, seed))
        document["aggregate"] = aggregate(episodes)
        write_json_atomic(out / "summary.json", document)
    for e in episodes:
        ttc = "-" if e["min_ttc_s"] is None else f"{e['min_ttc_s']:.2f}"
        print(f"seed {e['seed']:4d}  success={e['success']!s:5}  collision={e['collision']!s:5}  "
              f"progress={e['progress_m']:7.1f} m  mean speed={e['mean_speed_mps']:5.2f} m/s  min TTC={ttc} s  "
              f"({e['termination']})", file=log)
    agg = document["aggregate"]
    print(f"{scenario.name}/{args.planner}: success {agg['success_rate']:.0%}, collisions {agg['collision_rate']:.0%}, "
          f"mean speed {agg['mean_speed_mps']:.2f} m/s over {agg['episodes']} episode(s)", file=log)
    print(f"summary: {out / 'summary.json'}", file=log)
    if args.json:
        print(json.dumps(document, indent=2, sort_keys=True))
    return 0
