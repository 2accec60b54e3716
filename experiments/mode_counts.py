"""What decoding fewer modes can save: the decoder's share of the forward, and the modes kept in closed loop.

    .venv/bin/python experiments/mode_counts.py [--model cit] [--scenarios merge_interactive lane_drop ...]
        [--seeds 6] [--repeats 40] [--json]

The scorer (``planners.scoring.top_modes``) keeps per candidate x vehicle the m most probable modes, m
(``kept_modes``) the most modes any row holds with p >= MODE_MIN_PROB rounded up to MODE_BUCKETS. The planner
asks for ``min_mode_prob = MODE_MIN_PROB``, so the networks decode per row only the modes that reach it (the
per-row counts below; before that they decoded all 6, and top-m decoding would have saved what m / 6 says).
Two measurements bound what decoding fewer modes saves:

1. share: CPU median ms (one thread, calls alternating) and FLOPs (torch's FlopCounterMode, which counts
   matrix products only) of the eager forward and of its decoder alone, 9 plans x 20 vehicles on
   ``bench_predictor.py``'s scene.
2. closed loop: the shared planner driving ``model`` through ``--seeds`` episodes (from 100000, reactive
   traffic, as the interactive suite) of each scenario. Per cycle in which the network answers (the other
   vehicles get constant velocity, one mode, which never raises m): m over the network's rows, how many
   targets it answered, and per row the count of modes >= MODE_MIN_PROB. ``kept_share`` is the mean over
   those cycles of m / 6, the share of the decoder's rows the scorer uses.

The machine-speed reference (``machine_speed.py``) is measured before and after.
"""

from __future__ import annotations

import argparse
import collections
import json
import statistics
import sys
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from bench_predictor import network_input
from machine_speed import reference
from citsim.app.runner import simulate
from citsim.predictors.base import NUM_MODES, Prediction, Predictor
from citsim.predictors.registry import NETWORKS
from envs.scenarios import builtin
from planners.registry import PlannerSpec, learned_predictor
from planners.scoring import MODE_MIN_PROB, kept_modes

SCENARIOS = ("merge_interactive", "lane_drop", "exit_interactive")
FIRST_SEED = 100000


def flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def decoder_share(model: str, repeats: int) -> dict:
    """CPU median ms and FLOPs of ``model``'s eager forward and of its decoder on the same rows (9 x 20)."""
    net = learned_predictor(model).net
    torch.set_num_threads(1)
    inp = network_input()
    captured = []
    hook = net.decoder.register_forward_pre_hook(lambda module, args: captured.append(args))
    with torch.inference_mode():
        net(inp)
    hook.remove()
    decoder_args = captured[0]
    calls = {"forward": lambda: net(inp), "decoder": lambda: net.decoder(*decoder_args)}
    cpu = {name: [] for name in calls}
    with torch.inference_mode():
        counted = {name: flops(fn) for name, fn in calls.items()}
        for _ in range(repeats):
            for name, fn in calls.items():
                start = time.process_time()
                fn()
                cpu[name].append(time.process_time() - start)
    ms = {name: 1000 * statistics.median(times) for name, times in cpu.items()}
    return {"model": model, "decoder_rows": int(decoder_args[0].shape[0]),
            "cpu_median_ms": ms, "flops": counted, "time_share": ms["decoder"] / ms["forward"],
            "flop_share": counted["decoder"] / counted["forward"]}


class CountingPredictor(Predictor):
    """``inner`` as it is, keeping the mode probabilities of every answer it gives."""

    def __init__(self, inner: Predictor):
        self.inner = inner
        self.name, self.conditional, self.area, self.num_modes = inner.name, inner.conditional, inner.area, \
            inner.num_modes
        self.answers: list[np.ndarray] = []

    def predict(self, scene, plans: np.ndarray, targets: np.ndarray | None = None, *,
                min_mode_prob: float = 0.0) -> Prediction:
        prediction = self.inner.predict(scene, plans, targets, min_mode_prob=min_mode_prob)
        self.answers.append(prediction.mode_prob)
        return prediction


def closed_loop_counts(model: str, scenarios: list[str], seeds: int) -> dict:
    """m per network cycle, the network's targets and per-row mode counts over the episodes."""
    episodes, answers = [], []
    for name in scenarios:
        for seed in range(FIRST_SEED, FIRST_SEED + seeds):
            counting = CountingPredictor(learned_predictor(model))
            episode, stats = simulate(builtin(name), PlannerSpec(model, model, lambda episode: counting), seed)
            episodes.append({"scenario": name, "seed": seed, "termination": episode.outcome()["termination"],
                             "cycles": stats["cycles"], "network_cycles": len(counting.answers)})
            answers += counting.answers
    m = [kept_modes(prob) for prob in answers]
    rows = np.concatenate([(prob >= MODE_MIN_PROB).sum(-1).ravel() for prob in answers])
    targets = [prob.shape[1] for prob in answers]
    return {"model": model, "episodes": episodes, "network_cycles": len(answers),
            "m": dict(sorted(collections.Counter(m).items())),
            "row_modes_above_min_prob": {int(c): int(n) for c, n in zip(*np.unique(rows, return_counts=True))},
            "mean_row_modes_above_min_prob": float(rows.mean()),
            "targets_mean": float(np.mean(targets)), "targets_max": int(max(targets)),
            "kept_share": float(np.mean(m) / NUM_MODES)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="cit", choices=NETWORKS)
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    parser.add_argument("--seeds", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=40)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    machine = {"before": reference()}
    share = decoder_share(args.model, args.repeats)
    counts = closed_loop_counts(args.model, args.scenarios, args.seeds)
    machine["after"] = reference()
    if args.json:
        print(json.dumps({"machine_reference": machine, "share": share, "closed_loop": counts}, indent=2))
        return 0
    print(f"machine reference (before, after): {machine['before']}, {machine['after']}")
    print(f"{args.model} 9 x 20, decoder of {share['decoder_rows']} rows: CPU median "
          f"{share['cpu_median_ms']['decoder']:.1f} of {share['cpu_median_ms']['forward']:.1f} ms "
          f"({share['time_share']:.0%}), FLOPs {share['flops']['decoder']:.3g} of {share['flops']['forward']:.3g} "
          f"({share['flop_share']:.0%})")
    print(f"closed loop, {len(counts['episodes'])} episodes, {counts['network_cycles']} cycles with network targets "
          f"(mean {counts['targets_mean']:.1f}, most {counts['targets_max']}): m {counts['m']}, kept share "
          f"{counts['kept_share']:.2f}; per row modes >= {MODE_MIN_PROB:g}: {counts['row_modes_above_min_prob']} "
          f"(mean {counts['mean_row_modes_above_min_prob']:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
