"""Compare two open-loop evaluations: A minus B with paired bootstrap 95 % intervals over episodes.

A and B are ``citsim eval --json`` outputs of two models (or plans) on the same data file(s). Each
figure's difference (RMSE and NLL per horizon and on average) gets a percentile interval from
resampling the episodes with replacement, the same resample for both, recomputing each resample's
figures from its summed errors; a difference whose interval contains 0 is a tie.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from citsim.open_loop_metrics import difference_table, paired_bootstrap


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("a", help="citsim eval --json output of the model whose figures come first (A)")
    parser.add_argument("b", help="citsim eval --json output of the model it is compared with (B)")
    parser.add_argument("--json", action="store_true", help="print the differences as JSON")


def read(path: str) -> dict:
    try:
        doc = json.loads(Path(path).read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err}); give the output of `citsim eval --json`") from err
    missing = [k for k in ("model", "plan", "per_episode") if not isinstance(doc, dict) or k not in doc]
    if missing:
        raise ValueError(f"{path}: no {', '.join(missing)}; give the output of `citsim eval --json` (of this version)")
    return doc


def main(args: argparse.Namespace) -> int:
    a, b = read(args.a), read(args.b)
    try:
        differences = paired_bootstrap(a, b)
    except ValueError as err:
        raise ValueError(f"{args.a}, {args.b}: {err}") from err
    episodes = len(a["per_episode"]["episode_seed"])
    if args.json:
        print(json.dumps({"a": args.a, "b": args.b, "episodes": episodes, **differences}, indent=2))
    else:
        print(f"{a['model']} ({a['plan']} plan) minus {b['model']} ({b['plan']} plan), {episodes} episodes\n")
        print(difference_table(differences))
    return 0
