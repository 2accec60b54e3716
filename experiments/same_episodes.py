"""Whether two benchmark runs produced the same episodes.

    python experiments/same_episodes.py A/results.jsonl B/results.jsonl [--json]

Rows are matched by scenario, traffic, planner and seed; every outcome field is compared exactly,
except those that depend on the machine or the commit (wall time, latencies, the job key and the
provenance). Exit status 0 when every shared row is the same and both files hold the same rows.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

MACHINE_FIELDS = frozenset({"key", "provenance", "wall_s", "latency_max_ms", "latency_p50_ms",
                            "latency_p95_ms", "predict_ms"})


def load_rows(path: Path) -> dict[tuple, dict]:
    """Rows of one results.jsonl keyed by (scenario, traffic, planner, seed)."""
    rows = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        try:
            row = json.loads(line)
            key = (row["scenario"], row["traffic"], row["planner"], row["seed"])
        except (json.JSONDecodeError, KeyError) as error:
            raise SystemExit(f"{path}: line {number}: not a results row ({error})")
        rows[key] = row
    return rows


def differences(a: dict, b: dict) -> dict[str, tuple]:
    """Outcome fields whose values differ between two rows of one episode."""
    fields = (set(a) | set(b)) - MACHINE_FIELDS
    return {f: (a.get(f), b.get(f)) for f in sorted(fields) if a.get(f) != b.get(f)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path)
    parser.add_argument("b", type=Path)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    a, b = load_rows(args.a), load_rows(args.b)
    shared = sorted(set(a) & set(b))
    changed = {"/".join(map(str, k)): differences(a[k], b[k]) for k in shared}
    changed = {k: v for k, v in changed.items() if v}
    report = {"rows_a": len(a), "rows_b": len(b), "shared": len(shared),
              "only_a": len(set(a) - set(b)), "only_b": len(set(b) - set(a)),
              "differing": len(changed), "differences": changed}
    if args.json:
        print(json.dumps(report, indent=2, default=str))
    else:
        print(f"{report['shared']} shared rows ({report['only_a']} only in A, "
              f"{report['only_b']} only in B), {report['differing']} differ")
        for key, fields in changed.items():
            print(f"  {key}: " + ", ".join(f"{f} {x!r} -> {y!r}" for f, (x, y) in fields.items()))
    same = not changed and report["only_a"] == report["only_b"] == 0
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
