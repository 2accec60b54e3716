"""What a planner's predictor says at one moment of an episode: per candidate the risk, and per nearby target
the most probable mode under the lane-keep plan and under a lane-change plan.

    .venv/bin/python experiments/inspect_prediction.py --scenario merge_interactive --seed 1 --time 9.6 \
        [--planner cit | LABEL=CHECKPOINT_DIR] [--compare LABEL=CHECKPOINT_DIR] [--within 12]

The episode is driven by ``--planner`` up to the first planning cycle at or after ``--time``; that
cycle's scene and refined candidates are then given to the planner's predictor (and to ``--compare``'s,
on the same scene and candidates). A target is listed when one of its modes comes within ``--within``
metres of the lane-change candidate at 1-4 s: the vehicles a merge negotiates with. Training seeds only.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from envs.episode import Episode  # noqa: E402
from envs.scenarios import load_scenario  # noqa: E402
from envs.scene import FRAME_DT  # noqa: E402
from planners.proposal import CATALOGUE  # noqa: E402
from planners.query import query  # noqa: E402
from planners.registry import resolve_planner  # noqa: E402

FRAMES_1_TO_4_S = [4, 9, 14, 19]


def drive_to(scenario, planner_item: str, seed: int, time_s: float):
    """The episode and the planner's decision at the first cycle at or after ``time_s``."""
    spec = resolve_planner(planner_item)
    episode = Episode(scenario, seed, ego=spec.ego_kind, traffic="reactive")
    agent = spec.build(episode, None)
    while True:
        decision = agent.cycle(episode)
        if episode.time_s >= time_s - 1e-9 or episode.done:
            return episode, decision
        episode.execute(decision.plan, FRAME_DT)
        for step in range(agent.replan_frames):
            if step and episode.done:
                break
            episode.step_frame()


def describe(label: str, prediction, decision, change: int, keep: int, within_m: float) -> None:
    ego_change = decision.refined.position[change] - decision.origin
    for n, agent in enumerate(prediction.targets):
        means = prediction.mean[change, n]
        near = np.linalg.norm(means[:, FRAMES_1_TO_4_S] - ego_change[None, FRAMES_1_TO_4_S], axis=-1).min()
        if near > within_m:
            continue
        for k, plan in ((keep, "keep"), (change, "change")):
            prob = prediction.mode_prob[k, n]
            mode = int(np.argmax(prob))
            print(f"  {label} target {agent} under {plan}: mode probabilities {[round(float(p), 2) for p in prob]}, "
                  f"mode {mode} x at 2 s {prediction.mean[k, n, mode, 9, 0]:.1f} m, "
                  f"sigma x at 2 s {prediction.sigma[k, n, mode, 9, 0]:.2f} m")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--time", type=float, required=True, help="seconds into the episode")
    parser.add_argument("--planner", default="cit")
    parser.add_argument("--compare", help="another planner's predictor on the same scene and candidates")
    parser.add_argument("--within", type=float, default=12.0, help="metres (default: 12)")
    args = parser.parse_args()
    episode, decision = drive_to(load_scenario(args.scenario), args.planner, args.seed, args.time)
    if decision.prediction is None:
        raise SystemExit(f"no prediction at {episode.time_s:.1f} s (fallback: {decision.fallback})")
    keys = [CATALOGUE[k] for k in decision.proposals.keys]
    print(f"{args.scenario} seed {args.seed} at {episode.time_s:.1f} s, ego at {np.round(decision.origin, 1).tolist()}")
    for key, risk in zip(keys, decision.scores.risk):
        print(f"  candidate {'/'.join(key)}: risk {risk:.3f}")
    changes = [k for k, key in enumerate(keys) if key[0] != "keep"]
    if not changes:
        raise SystemExit("no lane-change candidate in this cycle")
    change, keep = changes[0], keys.index(("keep", "cruise"))
    describe(args.planner, decision.prediction, decision, change, keep, args.within)
    if args.compare:
        other = resolve_planner(args.compare).predictor(episode)
        describe(args.compare, query(other, episode.scene, decision.refined.position), decision, change, keep,
                 args.within)
    return 0


if __name__ == "__main__":
    sys.exit(main())
