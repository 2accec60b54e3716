"""Run closed-loop episodes of a scenario with a planner, record them, and summarise them."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tqdm import tqdm

from citsim.app import arguments
from citsim.app.runner import aggregate, run_episode, write_json_atomic
from envs import fileio
from envs.scenarios import load_scenario
from planners.config import load_planner_config
from planners.registry import DEFAULT_PLANNER, PLANNER_NAMES, planner_from_options


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="merge", help="built-in name, a .toml file or a CommonRoad .xml file "
                                                            "(a recorded scene, docs/real_data.md) (default: merge)")
    parser.add_argument("--planner", help=f"one of {', '.join(PLANNER_NAMES)} (default: {DEFAULT_PLANNER})")
    parser.add_argument("--checkpoint", help="a checkpoint folder for the --planner's network instead of its "
                                             "shipped weights")
    parser.add_argument("--predictor", metavar="MODULE:NAME",
                        help="your own Predictor class or factory (importable, e.g. via PYTHONPATH), driving the "
                             "shared planner; see docs/own_predictor.md")
    parser.add_argument("--label", help="the planner's name in summary.json for --predictor or --checkpoint "
                                        "(default: MODULE:NAME, or PLANNER@FOLDER)")
    parser.add_argument("--seed", type=arguments.seed, default=0, help="first episode seed (default: 0)")
    parser.add_argument("--episodes", type=arguments.integer(1), default=1,
                        help="episodes, seeds seed..seed+E-1 (default: 1)")
    parser.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    parser.add_argument("--config", type=Path, help="planner config TOML (default: built-in defaults, "
                                                    "see experiments/configs/planner.toml)")
    parser.add_argument("--traffic", default="reactive", help="surrounding traffic: reactive (default) or replay")
    parser.add_argument("--no-record", action="store_true", help="write no Rerun recordings")
    parser.add_argument("--log-cycles", action="store_true", help="write every planning cycle's candidates, cost "
                                                                   "terms, risk and choice to OUT/cycles_<seed>.jsonl")
    parser.add_argument("--json", action="store_true", help="print summary.json on stdout")


def default_out_dir(scenario: str, planner: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{stamp}-{Path(scenario).stem}-{planner}"
    out, n = base, 1
    while out.exists():
        out, n = base.with_name(f"{base.name}-{n}"), n + 1
    return out


def _fmt(value, spec: str, missing: str = "-") -> str:
    return missing if value is None else format(value, spec)


def print_episode(e: dict, log) -> None:
    print(f"seed {e['seed']:4d}  score={e['score']:.3f}  success={e['success']!s:5}  collision={e['collision']!s:5}  "
          f"progress={e['progress_m']:7.1f} m  mean speed={e['mean_speed_mps']:5.2f} m/s  "
          f"min TTC={_fmt(e['min_ttc_s'], '.2f')} s  comfort bounds exceeded={e['comfort_violations']}/7  "
          f"fallbacks={e['fallbacks']}  latency p50/p95={_fmt(e['latency_ms']['p50'], '.1f')}/"
          f"{_fmt(e['latency_ms']['p95'], '.1f')} ms  ({e['termination']}{': ' + e['error'] if 'error' in e else ''})",
          file=log)


def main(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    config = load_planner_config(args.config)
    log = sys.stderr if args.json else sys.stdout
    arguments.check_seed_range(args.seed, args.episodes)
    spec = planner_from_options(args.planner, args.checkpoint, args.predictor, args.label)
    print(f"planner: {spec.name} ({spec.description})", file=log)
    out = fileio.ensure_folder(args.out or default_out_dir(args.scenario, spec.name), "--out folder")
    with fileio.output_lock(out, "run"):
        return run_into(out, args, scenario, spec, config, log)


def run_into(out: Path, args: argparse.Namespace, scenario, spec, config, log) -> int:
    """Run the episodes into the (locked) folder ``out``: summary.json after each, recordings beside it."""
    planner = spec.name
    print(f"output: {out}", file=log)
    episodes = []
    document = {"scenario": scenario.name, "planner": planner, "traffic": args.traffic, "episodes": episodes}
    for seed in tqdm(range(args.seed, args.seed + args.episodes), desc=f"{scenario.name}/{planner}",
                     unit="episode", file=sys.stderr):
        recording = None if args.no_record else out / f"episode_{seed}.rrd"
        cycle_log = out / f"cycles_{seed}.jsonl" if args.log_cycles else None
        episodes.append(run_episode(scenario, spec, seed, recording, args.traffic, config, cycle_log))
        print_episode(episodes[-1], log)  # on screen even if summary.json cannot be written (a full disk)
        document["aggregate"] = aggregate(episodes)
        write_json_atomic(out / "summary.json", document)
    agg = document["aggregate"]
    print(f"{scenario.name}/{planner}: score {agg['mean_score']:.3f}, success {agg['success_rate']:.0%}, "
          f"collisions {agg['collision_rate']:.0%}, "
          f"mean speed {agg['mean_speed_mps']:.2f} m/s, mean progress {agg['mean_progress_m']:.1f} m, "
          f"min TTC {_fmt(agg['min_ttc_s'], '.2f')} s, comfort bounds exceeded {agg['comfort_violations']} (summed), "
          f"fallbacks {agg['fallbacks']}, latency p95 {_fmt(agg['latency_p95_ms'], '.1f')} ms "
          f"over {agg['episodes']} episode(s)", file=log)
    print(f"summary: {out / 'summary.json'}", file=log)
    if not args.no_record:
        print(f"recordings: {out}/episode_<seed>.rrd (open with `citsim view FILE`)", file=log)
    if args.json:
        print(json.dumps(document, indent=2, sort_keys=True))
    return 0
