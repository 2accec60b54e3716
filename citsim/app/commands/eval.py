"""Open-loop evaluation of a predictor on a dataset: RMSE/NLL per horizon, minADE/FDE, maneuvers, counterfactual errors.

A network is evaluated batched from its checkpoint (--model, --checkpoint); any other predictor,
your own included (--predictor MODULE:NAME), through the Predictor contract, sample by sample.
Targets that crash within their future are left out of every headline figure (--include-crashed
reports them separately); the sample's other targets stay.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from citsim.app.arguments import integer
from citsim.models.checkpoint import CheckpointError, load_model
from citsim.open_loop_metrics import evaluate, markdown_table
from citsim.predictors.registry import NETWORKS, PREDICTORS, check_predictor, checkpoint_folder, load_predictor, \
    own_predictor
from citsim.training.data import lateral_prior, load_samples, restrict_targets, target_mask


def register(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--model", help=f"one of {', '.join(PREDICTORS)}")
    which.add_argument("--predictor", metavar="MODULE:NAME", help="your own Predictor class or factory "
                                                                  "(importable, e.g. via PYTHONPATH)")
    parser.add_argument("--checkpoint", help="checkpoint folder (default: the shipped weights of --model)")
    parser.add_argument("--data", nargs="+", required=True, help=".citsim file(s) to evaluate on")
    parser.add_argument("--rough-plan", action="store_true",
                        help="condition on a planner's kind of coarse candidate for the ego future, not the full one")
    parser.add_argument("--include-crashed", action="store_true",
                        help="also report the targets that crash within their future (left out of every "
                             "headline figure) separately, under 'crashed'")
    parser.add_argument("--prior-data", nargs="+",
                        help="training .citsim file(s) whose lateral class frequencies give lateral_ce_prior "
                             "(default: the checkpoint's recorded training files, where they exist)")
    parser.add_argument("--batch-size", type=integer(1), default=64, help="samples per batch (default: 64)")
    parser.add_argument("--threads", type=integer(1), default=1, help="torch CPU threads (default: 1)")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")


def load(args: argparse.Namespace):
    """(the network for --model NAME, or the Predictor for cv and --predictor; the checkpoint config or {})."""
    if args.predictor is not None:
        if args.checkpoint is not None:
            raise ValueError("--checkpoint goes with --model, not --predictor")
        return own_predictor(args.predictor), {}
    check_predictor(args.model)
    if args.model not in NETWORKS:
        return load_predictor(args.model), {}
    folder = checkpoint_folder(args.model, args.checkpoint)
    name, model, config = load_model(folder)
    if name != args.model:
        raise CheckpointError(f"{folder}: holds model {name!r}, not {args.model!r}")
    return model, config


def _prior_files(args: argparse.Namespace, config: dict) -> list[str]:
    if args.prior_data:
        return args.prior_data
    recorded = [r["path"] for r in config.get("data", {}).get("train", [])]
    return recorded if recorded and all(Path(p).is_file() for p in recorded) else []


def main(args: argparse.Namespace) -> int:
    torch.set_num_threads(args.threads)
    model, config = load(args)
    prior_files = _prior_files(args, config)
    prior = lateral_prior(load_samples(prior_files)) if prior_files else None
    arrays = load_samples(args.data, crashed=True)
    crashed = target_mask(arrays, np.arange(len(arrays["origin"]))) & arrays["crashed"]
    kept, crashed_only = restrict_targets(arrays, ~crashed), restrict_targets(arrays, crashed)
    if not len(kept["origin"]):
        raise ValueError(f"{', '.join(args.data)}: every usable target crashes; nothing to evaluate")
    result = {"model": args.model or args.predictor, "plan": "rough" if args.rough_plan else "full",
              "data": [str(p) for p in args.data], "prior_data": prior_files,
              **evaluate(model, kept, rough=args.rough_plan, batch_size=args.batch_size,
                         progress=True, lateral_prior=prior),
              "excluded_crashed_samples": len(arrays["origin"]) - len(kept["origin"]),
              "excluded_crashed_targets": int(crashed.sum())}
    if args.include_crashed and crashed.any():
        result["crashed"] = evaluate(model, crashed_only, rough=args.rough_plan,
                                     batch_size=args.batch_size, lateral_prior=prior)
    print(json.dumps(result, indent=2) if args.json else markdown_table([result]))
    return 0
