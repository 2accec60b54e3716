"""The traced forward of this tree's networks against another revision's, calls alternating in one process.

    .venv/bin/python experiments/ab_forward.py --base main [--model cit pip ...] [--repeats 80]
        [--min-mode-prob P] [--scene synthetic|highway] [--json]

Loads ``citsim/models`` as it is at ``--base`` (a git revision) beside this tree's, gives both networks
the same weights (the shipped ones, else torch's initialisation with seed 0), traces each
(``citsim.models.traced``) and times them on ``bench_predictor``'s 9 plans x 20 vehicles on one thread
(``--min-mode-prob``: the forward's, 0 by default; the planner passes 1e-3; ``--scene``: its scene),
alternating which goes first: CPU median ms of each, the median of the paired ratios (this tree / base)
and the largest difference of their outputs, absolute and relative (to the value's magnitude where that
exceeds 1: positions reach 150 m, where float32's spacing is 1.5e-5). Both run under the same load, so the
ratio holds on a busy machine where single timings do not. The machine reference is measured before and after.
"""

from __future__ import annotations

import argparse
import importlib
import json
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
import types
from io import BytesIO
from pathlib import Path

import torch

from machine_speed import reference
from bench_predictor import SCENES, network_input
from citsim.models.network import ConditionalNet
from citsim.models.specs import MODEL_SPECS
from citsim.models.traced import TracedForward
from citsim.predictors.registry import PREDICTORS, WEIGHTS_DIR, load_predictor

ROOT = Path(__file__).resolve().parent.parent


def base_models(revision: str, into: Path) -> tuple[type, type]:
    """``ConditionalNet`` and ``TracedForward`` of ``citsim/models`` at ``revision``, imported from a copy of it
    in ``into`` under the package's own name (this tree's modules are put back afterwards)."""
    archive = subprocess.run(["git", "archive", revision, "citsim/models"], cwd=ROOT, capture_output=True,
                             check=True).stdout
    tarfile.open(fileobj=BytesIO(archive)).extractall(into, filter="data")
    ours = {name: module for name, module in sys.modules.items() if name.startswith("citsim.models")}
    for name in ours:
        del sys.modules[name]
    package = types.ModuleType("citsim.models")
    package.__path__ = [str(into / "citsim" / "models")]
    sys.modules["citsim.models"] = package
    try:
        network = importlib.import_module("citsim.models.network")
        traced = importlib.import_module("citsim.models.traced")
    finally:
        for name in [name for name in sys.modules if name.startswith("citsim.models")]:
            del sys.modules[name]
        sys.modules.update(ours)
    return network.ConditionalNet, traced.TracedForward


def network(model: str) -> tuple[ConditionalNet, str]:
    if (WEIGHTS_DIR / model).is_dir():
        return load_predictor(model).net, "shipped"
    torch.manual_seed(0)
    return ConditionalNet(MODEL_SPECS[model]).eval(), "untrained"


def compare(model: str, base_net: type, base_traced: type, repeats: int, min_mode_prob: float = 0.0,
            scene_kind: str = "synthetic") -> dict:
    net, weights = network(model)
    base = base_net(net.spec)
    base.load_state_dict(net.state_dict())
    forwards = {"base": base_traced(base.eval()), "this": TracedForward(net)}
    inp = network_input(scene_kind=scene_kind)
    cpu = {name: [] for name in forwards}
    with torch.inference_mode():
        outputs = {name: fn(inp, min_mode_prob) for name, fn in forwards.items()}
        for _ in range(3):
            for fn in forwards.values():
                fn(inp, min_mode_prob)
        for i in range(repeats):
            for name in (["base", "this"] if i % 2 == 0 else ["this", "base"]):
                start = time.process_time()
                forwards[name](inp, min_mode_prob)
                cpu[name].append(time.process_time() - start)
    differences = {name: torch.where(out == outputs["this"][name], 0, (out - outputs["this"][name]).abs())
                   for name, out in outputs["base"].items()}  # left-out modes' -inf log-probabilities alike
    return {"model": model, "weights": weights, "repeats": repeats, "min_mode_prob": min_mode_prob, "scene": scene_kind,
            "base_cpu_median_ms": 1000 * statistics.median(cpu["base"]),
            "this_cpu_median_ms": 1000 * statistics.median(cpu["this"]),
            "paired_ratio_median": statistics.median(b / a for a, b in zip(cpu["base"], cpu["this"])),
            "max_difference": max(float(d.max()) for d in differences.values()),
            "max_relative_difference": max(float((d / outputs["base"][name].abs().clamp(min=1)).max())
                                           for name, d in differences.items())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="the git revision to compare with, e.g. main")
    parser.add_argument("--model", nargs="+", default=["cit"], choices=[p for p in PREDICTORS if p in MODEL_SPECS])
    parser.add_argument("--repeats", type=int, default=80)
    parser.add_argument("--min-mode-prob", type=float, default=0.0, metavar="P",
                        help="the forward's min_mode_prob (default 0, every mode; the planner passes 1e-3)")
    parser.add_argument("--scene", default="synthetic", choices=SCENES,
                        help="bench_predictor's scene (default: synthetic)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    machine = {"before": reference()}
    with tempfile.TemporaryDirectory() as tmp:
        base_net, base_traced = base_models(args.base, Path(tmp))
        results = [compare(model, base_net, base_traced, args.repeats, args.min_mode_prob, args.scene)
                   for model in args.model]
    machine["after"] = reference()
    if args.json:
        print(json.dumps({"base": args.base, "machine_reference": machine, "results": results}, indent=2))
        return 0
    print(f"machine reference (before, after): {machine['before']}, {machine['after']}")
    for r in results:
        print(f"{r['model']} ({r['weights']} weights, {r['scene']} scene, min_mode_prob {r['min_mode_prob']:g}): "
              f"CPU median {r['base_cpu_median_ms']:.1f} ms at {args.base}, "
              f"{r['this_cpu_median_ms']:.1f} ms here, paired ratio {r['paired_ratio_median']:.3f}, largest "
              f"difference {r['max_difference']:.2g} (relative {r['max_relative_difference']:.2g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
