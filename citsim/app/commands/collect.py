"""Collect a prediction dataset from simulated episodes (factual and counterfactual)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

from citsim.app import arguments
from citsim.app.arguments import integer, non_negative_number, positive_number
from citsim.app.workers import watch_parent
from envs.collect import CollectConfig, collect_episode, stack_samples
from envs.dataset import DatasetWriter, sample_fields
from envs.labels import LABEL_RULES
from envs.scenarios import Scenario, load_scenario
from planners.candidates import PlannerDriver, candidate_plans


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True, help="built-in name or a .toml file")
    parser.add_argument("--episodes", type=integer(1), required=True, help="number of episodes (seeds seed..seed+N-1)")
    parser.add_argument("--seed", type=arguments.seed, default=0, help="first episode seed (default: 0)")
    parser.add_argument("--out", type=Path, required=True, help="output .citsim file")
    parser.add_argument("--counterfactual", type=integer(0), default=0, metavar="M",
                        help="branches per branching state (default: 0, factual only)")
    parser.add_argument("--branch-every", type=integer(1), default=CollectConfig.branch_every, metavar="FRAMES",
                        help=f"frames between branching states (default: {CollectConfig.branch_every})")
    parser.add_argument("--stride", type=integer(1), default=CollectConfig.stride,
                        help=f"frames between factual samples (default: {CollectConfig.stride})")
    parser.add_argument("--max-agents", type=integer(2), default=CollectConfig.max_agents,
                        help=f"agent slots per sample, the ego and its neighbours (default: {CollectConfig.max_agents})")
    parser.add_argument("--area-m", type=positive_number, default=CollectConfig.area_ahead_m,
                        help="targets within this many metres ahead of or behind the ego (default: 50)")
    parser.add_argument("--area-lateral-m", type=positive_number, default=CollectConfig.area_lateral_m,
                        help=f"targets less than this many metres to either side of the ego "
                             f"(default: {CollectConfig.area_lateral_m:g}, half the width of the models' grid)")
    parser.add_argument("--labels", default=CollectConfig.labels, choices=LABEL_RULES,
                        help="maneuver label rule (default: cue; cslstm: CS-LSTM's and PiP's)")
    parser.add_argument("--history-noise-m", type=non_negative_number, default=0.0,
                        help="sensor noise: N(0, this) metres on the other vehicles' history positions (default: 0)")
    parser.add_argument("--candidate-share", type=non_negative_number, default=0.0, metavar="P",
                        help="share of the counterfactual branches that follow one of the planner's candidates "
                             "(lane keep/change at IDM speed targets, braking, lean) instead of a random plan "
                             "(default: 0)")
    parser.add_argument("--ego-planner", default="", metavar="PLANNER",
                        help="a planner of the table (e.g. cv) drives the egos that the reference IDM/MOBIL "
                             "driver does not, instead of random plans: on-policy data (default: random plans)")
    parser.add_argument("--reference-share", type=non_negative_number, default=CollectConfig.reference_share,
                        metavar="P", help="share of the episodes whose ego is the reference IDM/MOBIL driver "
                                          f"(default: {CollectConfig.reference_share:g})")
    parser.add_argument("--workers", type=integer(1), default=1)
    parser.add_argument("--json", action="store_true", help="print the collection report as JSON")


def _one(job: tuple[Scenario, int, CollectConfig]):
    scenario, seed, config = job
    driver = PlannerDriver(config.ego_planner) if config.ego_planner else None
    samples, spreads, crashed = collect_episode(scenario, seed, config, candidate_plans, driver)
    return stack_samples(samples, config.max_agents), spreads, crashed


def spread_report(spreads: list[float], crashed_branches: int, branches: int) -> dict:
    """How much the counterfactual branches disagree: the signal a conditional predictor can learn."""
    if not spreads:
        return {"targets": 0, "crashed_branches": crashed_branches, "branches": branches}
    s = np.asarray(spreads)
    return {
        "targets": int(len(s)),
        "branches": branches,
        "crashed_branches": crashed_branches,
        "spread_5s_m": {q: round(float(np.percentile(s, p)), 3) for q, p in
                        (("p10", 10), ("p50", 50), ("p90", 90), ("max", 100))},
        "share_over_1m": round(float(np.mean(s > 1.0)), 3),
        "share_over_5m": round(float(np.mean(s > 5.0)), 3),
    }


def main(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    arguments.check_seed_range(args.seed, args.episodes)
    config = CollectConfig(max_agents=args.max_agents, area_ahead_m=args.area_m, area_behind_m=args.area_m,
                           area_lateral_m=args.area_lateral_m, stride=args.stride, counterfactual=args.counterfactual,
                           branch_every=args.branch_every, labels=args.labels,
                           history_noise_m=args.history_noise_m, candidate_share=args.candidate_share,
                           reference_share=args.reference_share, ego_planner=args.ego_planner)
    if config.ego_planner:
        PlannerDriver(config.ego_planner)  # an unknown planner, or one that drives itself, fails now
    seeds = list(range(args.seed, args.seed + args.episodes))
    metadata = {"scenario": scenario.name, "seeds": [seeds[0], seeds[-1]], "config": config.__dict__,
                "area": dataclasses.asdict(config.area),
                "source": "citsim collect"}
    jobs = [(scenario, seed, config) for seed in seeds]
    spreads, crashed, total, branches = [], 0, 0, 0
    with DatasetWriter(args.out, sample_fields(config.max_agents), metadata) as writer:
        if args.workers == 1:
            results = map(_one, jobs)
            pool = None
        else:
            pool = ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("fork"),
                                       initializer=watch_parent, initargs=(os.getpid(),))
            results = pool.map(_one, jobs)
        try:
            for batch, episode_spreads, episode_crashed in tqdm(results, total=len(jobs), unit="episode",
                                                               desc=f"collect {scenario.name}", file=sys.stderr):
                writer.append(batch)
                total += len(batch["frame"])
                branches += int((batch["branch"] >= 0).sum())
                spreads += episode_spreads
                crashed += episode_crashed
            if args.counterfactual:
                writer.metadata["counterfactual"] = spread_report(spreads, crashed, branches)
        finally:
            if pool is not None:
                pool.shutdown(cancel_futures=True)
    report = {"out": str(args.out), "samples": total, "episodes": len(seeds), "scenario": scenario.name,
              **({"counterfactual": writer.metadata["counterfactual"]} if args.counterfactual else {})}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"wrote {total} samples from {len(seeds)} episodes to {args.out}")
        if args.counterfactual:
            print("counterfactual spread:", json.dumps(report["counterfactual"]))
    return 0
