"""Whether two benchmark runs produced the same episodes.

    python experiments/same_episodes.py RUN_A RUN_B [--json]

RUN_A and RUN_B are ``citsim bench`` output folders. Rows are matched by scenario, traffic, planner
and seed; every outcome field is compared exactly, except those that depend on the machine or the
commit (wall time, latencies, the job key and the provenance). Exit status 0 when every shared row is
the same and both runs hold the same rows.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from citsim.app.bench.results import RESULTS_NAME, parse_lines

MACHINE_FIELDS = frozenset({"key", "provenance", "wall_s", "latency_max_ms", "latency_p50_ms",
                            "latency_p95_ms", "predict_ms"})


def keyed(folder: Path) -> dict[tuple, dict]:
    """A bench folder's rows keyed by (scenario, traffic, planner, seed); a line that is no valid row
    stops the comparison, naming it (a row left out would read as an episode that did not run)."""
    path = folder / RESULTS_NAME
    report = parse_lines(path.read_bytes())
    if report.rejected:
        bad = report.rejected[0]
        raise SystemExit(f"{path}: line {bad.line}: {bad.reason}")
    return {(r["scenario"], r["traffic"], r["planner"], r["seed"]): r for r in report.rows.values()}


def differences(a: dict, b: dict) -> dict[str, tuple]:
    """Outcome fields whose values differ between two rows of one episode."""
    fields = (set(a) | set(b)) - MACHINE_FIELDS
    return {f: (a.get(f), b.get(f)) for f in sorted(fields) if a.get(f) != b.get(f)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path, help="a citsim bench output folder")
    parser.add_argument("b", type=Path, help="another one")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    a, b = keyed(args.a), keyed(args.b)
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
