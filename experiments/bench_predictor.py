"""Latency of one batched prediction: 9 candidate plans x 20 surrounding vehicles, on the CPU.

    .venv/bin/python experiments/bench_predictor.py [--model cit [pip ...]] [--threads 1] [--repeats 50] [--json]
        [--eager] [--compile eager trace inductor] [--scene synthetic|highway] [--min-mode-prob 0 0.001]

Builds a scene of the ego plus 20 vehicles, 9 rough plans (3 lanes x 3 speeds), and times
``predictor.predict(scene, plans, min_mode_prob=p)`` (all K x N in one call, densification
and conversion included). ``--scene synthetic`` (default): synthetic tracks on 3 lanes within
+-45 m; ``highway``: the simulated highway of ``bench_planner.py`` (20 vehicles, 4 per km and lane,
seed 0) after 3 s, every vehicle a target (the network's area would hold 7 of them: the
planner asks it about fewer), so that the mode probabilities, and with them the modes decoded at
``--min-mode-prob`` > 0, are a trained network's on traffic. Several ``--min-mode-prob`` values
(the planner passes 1e-3) are timed in one process, calls alternating between them; each reports
the mean number of modes per row it decoded. Uses the shipped weights when present, else an
untrained network of the same size (the cost does not depend on the
weights); the report says which. Wall-clock median, p90 and minimum, and the
median CPU time (less sensitive to other jobs on the machine), and the page faults per call
(load-independent). The machine-speed reference (``machine_speed.py``: a fixed GEMM and LSTM) is
measured before and after.

The predictor runs its network as a trace (``citsim.models.traced``); ``--eager`` times it without.
``--compile`` compares ways of running the network itself (no densification or conversion) in one
process, calls alternating between them: ``eager``, ``trace`` (the predictor's ``TracedForward``)
and ``inductor`` (``torch.compile``; it needs a C++ compiler). Each reports its build seconds, CPU
times, its largest difference from eager at the benchmark's shapes, and at other shapes (5 plans x
12 vehicles, with the same build).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import statistics
import sys
import time

import numpy as np
import torch

from machine_speed import reference
from citsim.models.batch import ModelInput, densify_plans, make_input
from citsim.models.network import ConditionalNet
from citsim.models.specs import MODEL_SPECS
from citsim.models.traced import TracedForward
from citsim.predictors.base import default_targets
from envs.episode import Episode
from envs.scenarios import builtin
from citsim.predictors.neural import NeuralPredictor
from citsim.predictors.registry import PREDICTORS, WEIGHTS_DIR, load_predictor
from citsim.training.data import sample_scene
from citsim.training.synthetic import synthetic_samples
from envs.plan import PLAN_TIMES
from envs.scene import Scene

CANDIDATES = 9
VEHICLES = 20
COMPILE_MODES = ("eager", "trace", "inductor")
SCENES = ("synthetic", "highway")


def bench_scene(seed: int = 0, vehicles: int = VEHICLES) -> Scene:
    """The ego plus ``vehicles`` vehicles on 3 lanes within +-45 m (the simulator's windows hold fewer)."""
    arrays = synthetic_samples(1, seed, max_agents=vehicles + 1)
    arrays["agent_mask"][:] = True
    arrays["history_mask"][:] = True
    return sample_scene(arrays, 0)


def highway_scene(seed: int = 0, vehicles: int = VEHICLES) -> Scene:
    """``bench_planner``'s highway traffic of ``vehicles`` vehicles after 3 s (every one with a full history)."""
    scenario = builtin("highway").with_overrides(vehicles_count=vehicles, vehicles_density=4.0, duration_s=1e4)
    episode = Episode(scenario, seed)
    episode.advance(3.0)
    return episode.scene


def candidate_plans(scene: Scene) -> np.ndarray:
    speed = float(scene.history[0, -1, 2])
    plans = [np.stack([(speed + dv) * PLAN_TIMES, np.full(5, dy) * np.minimum(PLAN_TIMES / 3, 1)], 1)
             for dy in (-4.0, 0.0, 4.0) for dv in (-3.0, 0.0, 3.0)]
    return np.stack(plans)


def make_predictor(model: str, overrides: dict, traced: bool = True):
    """The shipped predictor, or an untrained network of the model's size (with ``overrides``); and which."""
    if not overrides and (model == "cv" or (WEIGHTS_DIR / model).is_dir()):
        predictor = load_predictor(model)
        if model == "cv" or traced:
            return predictor, "shipped"
        return NeuralPredictor(model, predictor.net, predictor.area, traced=False), "shipped"
    torch.manual_seed(0)
    net = ConditionalNet(dataclasses.replace(MODEL_SPECS[model], **overrides))
    return NeuralPredictor(model, net, traced=traced), "untrained"


def page_faults() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def time_model(model: str, overrides: dict, threads: int, repeats: int, traced: bool = True,
               scene_kind: str = "synthetic", min_mode_probs: tuple[float, ...] = (0.0,)) -> list[dict]:
    """One row per ``min_mode_probs`` value, calls alternating between the values (the first first on even
    repeats, last first on odd ones)."""
    predictor, weights = make_predictor(model, overrides, traced)
    torch.set_num_threads(threads)  # after the predictor, which sets its own inference threads
    scene = highway_scene() if scene_kind == "highway" else bench_scene()
    plans = candidate_plans(scene)
    answers = {}
    for p in min_mode_probs:
        for _ in range(5):
            answers[p] = predictor.predict(scene, plans, min_mode_prob=p)
    times, cpu_times, faults = ({p: [] for p in min_mode_probs} for _ in range(3))
    for i in range(repeats):
        for p in (min_mode_probs if i % 2 == 0 else min_mode_probs[::-1]):
            start, cpu_start, faults_start = time.perf_counter(), time.process_time(), page_faults()
            predictor.predict(scene, plans, min_mode_prob=p)
            times[p].append(time.perf_counter() - start)
            cpu_times[p].append(time.process_time() - cpu_start)
            faults[p].append(page_faults() - faults_start)
    return [{"model": model, "weights": weights, "overrides": overrides, "threads": threads, "traced": traced,
             "scene": scene_kind, "min_mode_prob": p, "candidates": CANDIDATES, "vehicles": len(answers[p].targets),
             "mean_kept_modes": float((answers[p].mode_prob > 0).sum(-1).mean()), "repeats": repeats,
             "median_ms": 1000 * statistics.median(times[p]), "p90_ms": 1000 * float(np.quantile(times[p], 0.9)),
             "min_ms": 1000 * min(times[p]), "cpu_median_ms": 1000 * statistics.median(cpu_times[p]),
             "page_faults_per_call": float(np.mean(faults[p]))} for p in min_mode_probs]


def network_input(plans: int = CANDIDATES, vehicles: int = VEHICLES, scene_kind: str = "synthetic") -> ModelInput:
    """The network's input for the benchmark scene (or a smaller one), as ``NeuralPredictor.predict`` builds it."""
    scene = highway_scene(vehicles=vehicles) if scene_kind == "highway" else bench_scene(vehicles=vehicles)
    targets = default_targets(scene)
    dense = densify_plans(candidate_plans(scene)[:plans], scene.history[0, -1, 2:4])
    return make_input(scene.history[None], scene.history_mask[None], np.ones((1, scene.num_agents), bool),
                      np.zeros(len(targets), np.int64), targets, dense[None])


def build_forward(net: ConditionalNet, mode: str, inp: ModelInput):
    """``mode``'s forward (ModelInput -> outputs), built (and run once) on ``inp``; and the seconds that took."""
    start = time.perf_counter()
    if mode == "eager":
        fn = net
    elif mode == "trace":
        fn = TracedForward(net)
    else:
        torch.compiler.reset()  # no compiled code (nor the recompile budget) carried over from another model
        fn = torch.compile(net)
    fn(inp)
    return fn, time.perf_counter() - start


def max_difference(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    return max(float((a[name] - b[name]).abs().max()) for name in a)


def compare_modes(model: str, overrides: dict, modes: list[str], threads: int, repeats: int) -> dict:
    """Per mode: build seconds, CPU median/min ms of the network's forward (calls alternating between modes),
    the largest difference from eager at the benchmark's shapes and at other shapes (or the error there)."""
    predictor, weights = make_predictor(model, overrides)
    torch.set_num_threads(threads)
    inp, other = network_input(), network_input(plans=5, vehicles=12)
    with torch.no_grad():  # torch.compile's guards fail under inference_mode in torch 2.13
        built = {mode: build_forward(predictor.net, mode, inp) for mode in ["eager", *modes]}
        eager = built["eager"][0]
        cpu = {mode: [] for mode in built}
        for _ in range(repeats):
            for mode, (fn, _) in built.items():
                start = time.process_time()
                fn(inp)
                cpu[mode].append(time.process_time() - start)
        rows = []
        for mode, (fn, build_s) in built.items():
            try:
                other_diff = max_difference(fn(other), eager(other))
            except RuntimeError as error:  # a compiled forward specialised to the benchmark's shapes
                other_diff = f"{type(error).__name__}: {str(error).strip().splitlines()[-1]}"
            rows.append({"mode": mode, "build_s": build_s, "cpu_median_ms": 1000 * statistics.median(cpu[mode]),
                         "cpu_min_ms": 1000 * min(cpu[mode]), "max_difference": max_difference(fn(inp), eager(inp)),
                         "max_difference_other_shapes": other_diff})
    return {"model": model, "weights": weights, "overrides": overrides, "threads": threads, "repeats": repeats,
            "modes": rows}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", nargs="+", default=["cit"], choices=PREDICTORS)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="NetSpec overrides for an untrained network, e.g. frames_per_step=1 pool_rows=5")
    parser.add_argument("--compile", nargs="+", default=[], choices=COMPILE_MODES, metavar="MODE",
                        help=f"compare the network's forward run these ways with eager ({', '.join(COMPILE_MODES)})")
    parser.add_argument("--eager", action="store_true", help="time the predictor with its network run eagerly")
    parser.add_argument("--scene", default="synthetic", choices=SCENES,
                        help="the benchmark's scene (default: synthetic)")
    parser.add_argument("--min-mode-prob", type=float, nargs="+", default=[0.0], metavar="P",
                        help="the predictor's min_mode_prob, several timed alternately (default: 0, every mode)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    overrides = {k: json.loads(v) for k, v in (item.split("=", 1) for item in args.set)}
    machine = {"before": reference()}
    results = [row for model in args.model for row in time_model(model, overrides, args.threads, args.repeats,
                                                                   not args.eager, args.scene,
                                                                   tuple(args.min_mode_prob))]
    compiled = [compare_modes(model, overrides, [m for m in args.compile if m != "eager"], args.threads,
                              args.repeats) for model in args.model if args.compile]
    machine["after"] = reference()
    if args.json:
        print(json.dumps({"machine_reference": machine, "results": results, "compiled": compiled}, indent=2))
        return 0
    print(f"machine reference (before, after): {machine['before']}, {machine['after']}")
    for r in results:
        print(f"{r['model']} {overrides or ''} ({r['weights']} weights, {'traced' if r['traced'] else 'eager'}, "
              f"{args.threads} thread(s), {r['scene']} scene, min_mode_prob {r['min_mode_prob']:g}: "
              f"{r['mean_kept_modes']:.2f} modes a row): {CANDIDATES} plans x "
              f"{r['vehicles']} vehicles, median {r['median_ms']:.1f} ms, p90 {r['p90_ms']:.1f} ms, "
              f"min {r['min_ms']:.1f} ms, CPU median {r['cpu_median_ms']:.1f} ms over {args.repeats} calls, "
              f"{r['page_faults_per_call']:.0f} page faults a call")
    for c in compiled:
        for m in c["modes"]:
            print(f"{c['model']} network forward, {m['mode']}: built in {m['build_s']:.1f} s, CPU median "
                  f"{m['cpu_median_ms']:.1f} ms, min {m['cpu_min_ms']:.1f} ms, largest difference from eager "
                  f"{m['max_difference']:.2g}, at other shapes {m['max_difference_other_shapes']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
