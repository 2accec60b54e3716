"""Benchmark planners in closed loop: many seeded episodes, nuPlan-style metrics, a Markdown and HTML report.

Every planner meets the same seeds. Results go one JSON line per episode
to DIR/results.jsonl; running the same command again resumes (finished
episodes are skipped, torn or corrupt lines are set aside and re-run).
Options given on the command line override those of --suite.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
from pathlib import Path

from citsim.app import arguments
from envs import fileio

OPTIONS = ("scenarios", "planners", "config", "episodes", "seed", "traffic", "workers", "executor", "ray_address")


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--suite", type=Path, help="a suite TOML file (experiments/suites/quick.toml, full.toml)")
    parser.add_argument("--scenarios", help="comma list of built-in names, scenario TOML files, CommonRoad .xml files "
                                            "or folders of them (default: merge,highway,exit)")
    parser.add_argument("--planners", help="comma list of planner table names (cit, pip, cslstm, cv, idm, oracle, "
                                           "...), LABEL=MODULE:NAME (your own Predictor) or LABEL=DIR (a checkpoint "
                                           "folder) (default: cv,idm)")
    parser.add_argument("--config", help="planner config TOML for every planner (default: built-in defaults, "
                                         "see experiments/configs/planner.toml)")
    parser.add_argument("--episodes", type=arguments.integer(1),
                        help="episodes per scenario and traffic mode (default: 10)")
    parser.add_argument("--seed", type=arguments.seed, help="first seed; seeds seed..seed+episodes-1 (default: 100000, "
                                                 "held out from data collection's seeds)")
    parser.add_argument("--traffic", help="reactive, replay or both (default: reactive)")
    parser.add_argument("--out", type=Path, help="results folder (default: runs/bench/SUITE_NAME)")
    parser.add_argument("--workers", type=arguments.integer(1), help="parallel episodes (default: 2)")
    parser.add_argument("--executor", choices=("local", "ray"), help="local process pool (default) or Ray")
    parser.add_argument("--ray-address", help="Ray cluster address (e.g. ray://head:10001; its nodes need citsim "
                                              "installed); implies --executor ray")
    parser.add_argument("--no-recordings", action="store_true",
                        help="do not re-run the worst episodes with Rerun recordings")
    parser.add_argument("--log-cycles", action="store_true", help="write every planning cycle's candidates, cost "
                                                                   "terms, risk and choice to OUT/cycles/KEY.jsonl")
    parser.add_argument("--json", action="store_true", help="print the per-group table as JSON on stdout")


def build_suite(args: argparse.Namespace):
    from citsim.app.bench.suite import Suite, expand_folders, load_suite, parse_names, parse_traffic

    suite = load_suite(args.suite) if args.suite else Suite(name="bench", scenarios=("merge", "highway", "exit"),
                                                            planners=("cv", "idm"))
    changes = {}
    for key in OPTIONS:
        value = getattr(args, key)
        if value is None:
            continue
        if key in ("scenarios", "planners"):
            value = parse_names(value, f"--{key}", "command line")
            if key == "scenarios":
                value = expand_folders(value, "command line")
        elif key == "traffic":
            value = parse_traffic(value, "command line")
        changes[key] = value
    if args.ray_address:
        changes["executor"] = "ray"
    if args.no_recordings:
        changes["record_worst"] = False
    suite = dataclasses.replace(suite, **changes)
    suite.validate("command line" if not args.suite else str(args.suite))
    return suite


def main(args: argparse.Namespace) -> int:
    suite = build_suite(args)
    out = fileio.ensure_folder(args.out or Path("runs") / "bench" / suite.name, "--out folder")
    with fileio.output_lock(out, "bench"):  # held until the recordings and the report are written
        return bench_into(out, args, suite)


def bench_into(out: Path, args: argparse.Namespace, suite) -> int:
    from citsim.app.bench.benchmark import record_worst, run_suite
    from citsim.app.bench.report import write_report
    from citsim.app.bench.suite import suite_to_json

    log = sys.stderr if args.json else sys.stdout
    print(f"{suite.name}: {len(suite.jobs())} episodes ({len(suite.scenarios)} scenarios x {len(suite.traffic)} "
          f"traffic x {suite.episodes} seeds (recorded scenes: 1) x {len(suite.planners)} planners), "
          f"{suite.executor} executor, "
          f"{suite.workers} workers -> {out}", file=log)
    run = run_suite(suite, out, log=sys.stderr, log_cycles=args.log_cycles)
    recordings = record_worst(suite, run.rows, out, log=sys.stderr) if suite.record_worst and run.rows else {}
    command = shlex.join(["citsim", "bench", *sys.argv[2:]]) if len(sys.argv) > 1 else "citsim bench"
    failed = [key for key, _ in run.failures]
    table = write_report(out, suite_to_json(suite), run.rows, recordings, command, failed) if run.rows else []
    for entry in table:
        m = entry["metrics"]
        print(f"{entry['scenario']:>10s}/{entry['traffic']:<8s} {entry['planner']:>7s}  n={entry['episodes']:<3d} "
              f"score {m['score']['mean']:.3f}  success {m['success']['mean']:.0%}  "
              f"at-fault {m['at_fault_collision']['mean']:.0%}  progress {m['progress_ratio']['mean']:.3f}", file=log)
    report = f"report: {out / 'report.md'}, {out / 'report.html'}" if run.rows else "no report (no episode finished)"
    print(f"{run.ran} episodes run, {run.resumed} resumed, {len(run.failures)} failed; {report}", file=log)
    if args.json:
        print(json.dumps({"suite": suite_to_json(suite), "groups": table, "failed": failed},
                         indent=2, sort_keys=True))
    return 1 if run.failures else 0
