"""From results rows to tables: oracle-relative progress (nuPlan score), and per group mean with a 95 % confidence interval."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from citsim.app.bench.paired import group_of
from citsim.app.closed_loop_metrics import with_reference_progress

Z95 = 1.959963984540054

# (row field, label, kind, (low, high) range): "rate" fields are booleans (Wilson interval), "mean" fields
# numbers (Student t interval, clipped to the field's range).
UNIT = (0.0, 1.0)
NONNEGATIVE = (0.0, math.inf)
METRICS = (
    ("score", "score", "mean", UNIT),
    ("nuplan_score", "nuPlan score", "mean", UNIT),
    ("success", "success", "rate", UNIT),
    ("at_fault_collision", "at-fault collision", "rate", UNIT),
    ("collision", "any collision", "rate", UNIT),
    ("off_road", "off road", "rate", UNIT),
    ("making_progress", "making progress", "rate", UNIT),
    ("progress_ratio", "progress ratio", "mean", UNIT),
    ("ttc_within_bound", "TTC within bound", "rate", UNIT),
    ("speed_limit_compliance", "speed-limit compliance", "mean", UNIT),
    ("comfortable", "comfortable", "rate", UNIT),
    ("driving_direction", "driving direction", "mean", UNIT),
    ("mean_speed_mps", "mean speed (m/s)", "mean", NONNEGATIVE),
    ("time_to_goal_s", "time to merge/exit (s)", "mean", NONNEGATIVE),
    ("reference_time_s", "reference time to goal (s)", "mean", NONNEGATIVE),
    ("min_gap_m", "min gap (m)", "mean", NONNEGATIVE),
    ("min_ttc_s", "min TTC within 3 s (s)", "mean", NONNEGATIVE),
    ("follower_max_decel_mps2", "follower max braking (m/s²)", "mean", NONNEGATIVE),
    ("follower_hard_brake_s", "follower hard braking (s)", "mean", NONNEGATIVE),
    ("latency_p50_ms", "latency p50 (ms)", "mean", NONNEGATIVE),
    ("latency_p95_ms", "latency p95 (ms)", "mean", NONNEGATIVE),
    ("fallbacks", "fallbacks", "mean", NONNEGATIVE),
)
HEADLINE = ("score", "success", "at_fault_collision", "time_to_goal_s", "follower_hard_brake_s", "mean_speed_mps",
            "nuplan_score", "comfortable", "latency_p95_ms")


@dataclass(frozen=True)
class Estimate:
    mean: float | None  # None when no episode has the field (e.g. time to merge when none merged)
    low: float | None
    high: float | None
    n: int

    def to_json(self) -> dict:
        return {"mean": self.mean, "ci95": None if self.low is None else [self.low, self.high], "n": self.n}


def wilson(successes: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a rate (sensible also at 0 % and 100 %)."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    centre = (p + Z95 ** 2 / (2 * n)) / (1 + Z95 ** 2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95 ** 2 / (4 * n * n)) / (1 + Z95 ** 2 / n)
    return max(0.0, min(centre - half, p)), min(1.0, max(centre + half, p))  # p inside despite rounding


def estimate(values: list, kind: str, bounds: tuple[float, float] = (-math.inf, math.inf)) -> Estimate:
    """Mean and 95 % interval of the non-missing ``values`` (Wilson for rates, Student t within ``bounds``)."""
    x = np.array([float(v) for v in values if v is not None], dtype=np.float64)
    n = len(x)
    if n == 0:
        return Estimate(None, None, None, 0)
    mean = float(x.mean())
    if kind == "rate":
        low, high = wilson(int(round(x.sum())), n)
    elif n == 1:
        return Estimate(mean, None, None, 1)
    else:
        half = float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / math.sqrt(n))
        low, high = max(mean - half, bounds[0]), min(mean + half, bounds[1])
    return Estimate(mean, low, high, n)


def rescore_against_oracle(rows: list[dict]) -> list[dict]:
    """Rows whose nuPlan score rates progress against the oracle's on the same scenario, traffic and seed, where it ran.

    The main ``score`` never depends on another planner's row.
    """
    oracle = {(r["scenario_digest"], r["traffic"], r["seed"]): r["progress_m"] for r in rows if r["planner"] == "oracle"}
    out = []
    for row in rows:
        reference = oracle.get((row["scenario_digest"], row["traffic"], row["seed"]))
        out.append(row if reference is None else with_reference_progress(row, reference, "oracle"))
    return out


def group_table(rows: list[dict]) -> list[dict]:
    """One entry per scenario (recorded scenes: per set) x traffic x planner (in first-seen order) with an Estimate
    per metric."""
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for row in rescore_against_oracle(rows):
        groups.setdefault((group_of(row), row["traffic"], row["planner"]), []).append(row)
    table = []
    for (scenario, traffic, planner), members in groups.items():
        references = sorted({m["progress_reference"] for m in members})
        entry = {"scenario": scenario, "traffic": traffic, "planner": planner, "episodes": len(members),
                 "progress_reference": "+".join(references),
                 "metrics": {name: estimate([m.get(name) for m in members], kind, bounds)
                             for name, _, kind, bounds in METRICS}}
        table.append(entry)
    return table


def format_estimate(e: Estimate, kind: str) -> str:
    if e.mean is None:
        return "–"
    scale, unit = (100.0, "%") if kind == "rate" else (1.0, "")
    digits = 0 if kind == "rate" else (3 if abs(e.mean) < 10 else 1)
    text = f"{e.mean * scale:.{digits}f}{unit}"
    if e.low is not None:
        text += f" [{e.low * scale:.{digits}f}, {e.high * scale:.{digits}f}]"
    return text
