"""How far the rough plans are from the ego's true future, on a prediction data file (README, "Rough plan").

    .venv/bin/python experiments/rough_plan_gap.py data/test_merge.citsim

Two rough plans of the dense 5 s ego future: its own 1 Hz samples densified, and the planner-like
coarse candidate the models are conditioned on (``citsim.training.data.coarse_plan``). Prints the
mean and the 99th percentile over every uncrashed sample and frame of the distance to the true
future, in m.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from citsim.models.batch import densify_plans  # noqa: E402
from citsim.training.data import coarse_plan  # noqa: E402
from envs.dataset import read_samples  # noqa: E402


def gaps(path: str) -> dict:
    arrays = read_samples(path)
    kept = ~arrays["crashed"][:, 0]  # the ego did not crash
    future = arrays["future"][kept, 0].astype(np.float64)  # (N, 25, 2), the ego's
    start_velocity = arrays["history"][kept, 0, -1, 2:4].astype(np.float64)
    plans = {"samples_1hz": densify_plans(future[:, 4::5], start_velocity),
             "coarse_candidate": coarse_plan(future, start_velocity)}
    result = {"file": path, "samples": len(future)}
    for name, plan in plans.items():
        distance = np.linalg.norm(plan - future, axis=-1)
        result[name] = {"mean_m": round(float(distance.mean()), 3), "p99_m": round(float(np.percentile(distance, 99)), 3)}
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+")
    for path in parser.parse_args().data:
        print(json.dumps(gaps(path)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
