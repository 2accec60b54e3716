"""Foundation figures: simulation speed, collection throughput, and how hard each scenario is.

For each scenario: 5 Hz frames simulated per second by one process with the
reference IDM/MOBIL ego, that ego's success/collision/failure rates over
``--episodes`` seeds, and dataset samples collected per minute with
``--workers`` processes (with counterfactual branches).

    python experiments/bench_foundation.py --episodes 40 --collect-episodes 8 --json

The machine-speed reference (``machine_speed.py``) is measured before and after.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from machine_speed import reference
from envs.dataset import DatasetReader
from envs.episode import Episode
from envs.scenarios import BUILTINS


def reference_rates(name: str, episodes: int, first_seed: int) -> dict:
    scenario = BUILTINS[name]
    frames, outcomes = 0, []
    start = time.perf_counter()
    for seed in range(first_seed, first_seed + episodes):
        episode = Episode(scenario, seed, ego="idm")
        episode.run_to_end()
        frames += episode.world.frame
        outcomes.append(episode.outcome())
    elapsed = time.perf_counter() - start
    n = len(outcomes)
    return {
        "frames_per_s": round(frames / elapsed, 1),
        "reference_success_rate": round(sum(o["success"] for o in outcomes) / n, 3),
        "reference_collision_rate": round(sum(o["collision"] for o in outcomes) / n, 3),
        "reference_failure_rate": round(1 - sum(o["success"] for o in outcomes) / n, 3),
        "terminations": dict(Counter(o["termination"] for o in outcomes)),
        "mean_speed_mps": round(sum(o["mean_speed_mps"] for o in outcomes) / n, 2),
    }


def collection_rate(name: str, episodes: int, workers: int, counterfactual: int, candidate_share: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / f"{name}.citsim"
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "citsim", "collect", "--scenario", name, "--episodes", str(episodes),
                        "--seed", "900000", "--out", str(out), "--workers", str(workers),
                        "--counterfactual", str(counterfactual), "--candidate-share", str(candidate_share)],
                       check=True, capture_output=True)
        elapsed = time.perf_counter() - start
        reader = DatasetReader(out)
        spread = reader.metadata.get("counterfactual", {})
        return {"samples": len(reader), "samples_per_min": round(60 * len(reader) / elapsed, 1),
                "workers": workers, "counterfactual_spread": spread}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40, help="reference-ego episodes per scenario")
    parser.add_argument("--seed", type=int, default=100000, help="first seed of the reference episodes")
    parser.add_argument("--collect-episodes", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--counterfactual", type=int, default=3)
    parser.add_argument("--candidate-share", type=float, default=0.5,
                        help="share of the branches that follow a planner candidate (default: 0.5, as the "
                             "prediction data of experiments/predictors.py)")
    parser.add_argument("--scenarios", default=",".join(BUILTINS))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    machine = {"before": reference()}
    report = {}
    for name in args.scenarios.split(","):
        report[name] = {**reference_rates(name, args.episodes, args.seed),
                        **collection_rate(name, args.collect_episodes, args.workers, args.counterfactual,
                                           args.candidate_share)}
        if not args.json:
            print(name, json.dumps(report[name]), flush=True)
    machine["after"] = reference()
    if args.json:
        print(json.dumps({"machine_reference": machine, "scenarios": report}, indent=2))
    else:
        print("machine reference (before, after):", json.dumps(machine))
    return 0


if __name__ == "__main__":
    sys.exit(main())
