"""Two runs' cycle logs side by side: in how many cycles the chosen candidate changed, and the costs.

    .venv/bin/python experiments/compare_cycles.py RUN_A RUN_B [--json]

RUN_A, RUN_B: ``citsim run --log-cycles`` output folders of the same scenario and seeds (e.g. one run
at a revision, one at another). Per ``cycles_<seed>.jsonl`` present in both: the cycles, those whose chosen
candidate (index and label) differs, the first time the ego's positions differ, and over all candidates
scored in both the number whose total differs (at the log's 4 decimals) and the largest difference.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def compare(a: Path, b: Path) -> dict:
    episodes, totals, largest = [], 0, 0.0
    differing = 0
    for log in sorted(a.glob("cycles_*.jsonl")):
        if not (b / log.name).exists():
            continue
        first = [json.loads(line) for line in log.open()]
        second = [json.loads(line) for line in (b / log.name).open()]
        changed = sum((x["chosen"], x["plan"]) != (y["chosen"], y["plan"]) for x, y in zip(first, second))
        apart = next((x["time_s"] for x, y in zip(first, second) if x["ego_xy"] != y["ego_xy"]), None)
        for x, y in zip(first, second):
            for cx, cy in zip(x["candidates"], y["candidates"]):
                if "total" in cx and "total" in cy:
                    totals += 1
                    difference = abs(cx["total"] - cy["total"])
                    differing += difference > 0
                    largest = max(largest, difference)
        episodes.append({"log": log.name, "cycles": [len(first), len(second)], "chosen_changed": changed,
                         "ego_apart_from_s": apart})
    return {"episodes": episodes, "cycles": sum(min(e["cycles"]) for e in episodes),
            "chosen_changed": sum(e["chosen_changed"] for e in episodes), "candidate_totals": totals,
            "totals_differing": differing, "largest_total_difference": largest}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = compare(args.run_a, args.run_b)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for e in result["episodes"]:
        print(f"{e['log']}: {e['cycles']} cycles, chosen changed in {e['chosen_changed']}, ego apart from "
              f"{e['ego_apart_from_s']} s")
    print(f"{result['cycles']} cycles, chosen changed in {result['chosen_changed']}; {result['totals_differing']} of "
          f"{result['candidate_totals']} candidate totals differ, at most by {result['largest_total_difference']:.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
