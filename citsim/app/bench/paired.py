"""Seed-paired comparisons: each planner against a baseline on the same scenario, traffic and seeds.

Recorded scenes (CommonRoad files, one instance each) pair by scene instead:
the scenes of one folder form one group, and a scene stands where a seed
would. Differences are per seed (planner minus baseline), summarised by their mean
and a percentile bootstrap 95 % interval over seeds; success is compared with
McNemar's exact test on the discordant seeds. ``oracle_position`` places a
planner's mean score between the marginal oracle's (0) and the conditional
oracle's (1), with a bootstrap interval over the same resampled seeds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

BOOTSTRAP_SAMPLES = 10000
BOOTSTRAP_SEED = 0  # the report is deterministic
BASELINE = "cv"
MARGINAL, CONDITIONAL = "oracle_marginal", "oracle"


@dataclass(frozen=True)
class Paired:
    mean: float | None
    low: float | None
    high: float | None
    n: int  # seeds in the comparison

    @property
    def significant(self) -> bool:
        return self.low is not None and (self.low > 0 or self.high < 0)

    def to_json(self) -> dict:
        return {"mean": self.mean, "ci95": None if self.low is None else [self.low, self.high], "n": self.n}


def _resamples(n: int) -> np.ndarray:
    """(BOOTSTRAP_SAMPLES, n) seed indices drawn with replacement, the same for every comparison of n seeds."""
    return np.random.default_rng(BOOTSTRAP_SEED).integers(0, n, size=(BOOTSTRAP_SAMPLES, n))


def bootstrap_mean(differences) -> Paired:
    """Mean of per-seed differences and its percentile bootstrap 95 % interval."""
    d = np.asarray([x for x in differences if x is not None], dtype=np.float64)
    if len(d) == 0:
        return Paired(None, None, None, 0)
    if len(d) == 1:
        return Paired(float(d[0]), None, None, 1)
    means = d[_resamples(len(d))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return Paired(float(d.mean()), float(low), float(high), len(d))


def mcnemar(planner: list[bool], baseline: list[bool]) -> tuple[int, int, float]:
    """(seeds only the planner succeeded on, seeds only the baseline did, exact two-sided p-value)."""
    a, b = np.asarray(planner, bool), np.asarray(baseline, bool)
    wins, losses = int(np.sum(a & ~b)), int(np.sum(~a & b))
    if wins + losses == 0:
        return 0, 0, 1.0
    return wins, losses, float(stats.binomtest(wins, wins + losses, 0.5).pvalue)


def group_of(row: dict) -> str:
    """The scenario group a row is compared in: its scenario, or for a recorded scene its set (``SET/*``)."""
    return f"{row['scene_set']}/*" if row.get("scene_set") is not None else row["scenario"]


def pair_of(row: dict) -> int | str:
    """What pairs rows of one group: the seed, or for a recorded scene (one instance, whatever the seed) the scene."""
    return row["scenario"] if row.get("scene_set") is not None else row["seed"]


def by_seed(rows: list[dict]) -> dict[tuple[str, str], dict[str, dict[int | str, dict]]]:
    """(scenario group, traffic) -> planner -> seed (recorded scenes: scene) -> row."""
    out: dict[tuple[str, str], dict[str, dict[int | str, dict]]] = {}
    for row in rows:
        out.setdefault((group_of(row), row["traffic"]), {}).setdefault(row["planner"], {})[pair_of(row)] = row
    return out


def compare(planner: dict[int, dict], baseline: dict[int, dict]) -> dict:
    """Paired differences on the seeds both ran: score, time to goal (seeds both reached it), success (McNemar)."""
    seeds = sorted(set(planner) & set(baseline))
    score = bootstrap_mean([planner[s]["score"] - baseline[s]["score"] for s in seeds])
    both = [s for s in seeds if planner[s].get("time_to_goal_s") is not None
            and baseline[s].get("time_to_goal_s") is not None and planner[s]["success"] and baseline[s]["success"]]
    time = bootstrap_mean([planner[s]["time_to_goal_s"] - baseline[s]["time_to_goal_s"] for s in both])
    wins, losses, p = mcnemar([planner[s]["success"] for s in seeds], [baseline[s]["success"] for s in seeds])
    return {"score": score, "time_to_goal_s": time, "success_wins": wins, "success_losses": losses,
            "mcnemar_p": p, "seeds": len(seeds)}


def oracle_position(planner: dict[int, dict], marginal: dict[int, dict], conditional: dict[int, dict]) -> Paired:
    """(planner - marginal) / (conditional - marginal) of the mean scores on the seeds all three ran, bootstrapped."""
    seeds = sorted(set(planner) & set(marginal) & set(conditional))
    if len(seeds) < 2:
        return Paired(None, None, None, len(seeds))
    p, m, c = (np.array([runs[s]["score"] for s in seeds]) for runs in (planner, marginal, conditional))
    gap = c.mean() - m.mean()
    if abs(gap) < 1e-9:
        return Paired(None, None, None, len(seeds))
    index = _resamples(len(seeds))
    gaps = c[index].mean(axis=1) - m[index].mean(axis=1)
    ratios = np.where(np.abs(gaps) > 1e-9, (p[index].mean(axis=1) - m[index].mean(axis=1)) / np.where(
        np.abs(gaps) > 1e-9, gaps, 1.0), np.nan)
    low, high = np.nanpercentile(ratios, [2.5, 97.5])
    return Paired(float((p.mean() - m.mean()) / gap), float(low), float(high), len(seeds))


def paired_table(rows: list[dict], baseline: str = BASELINE) -> list[dict]:
    """Per scenario x traffic x planner: its comparison with ``baseline`` and its place between the two oracles."""
    table = []
    for (scenario, traffic), planners in by_seed(rows).items():
        base = planners.get(baseline, {})
        for name, runs in planners.items():
            entry = {"scenario": scenario, "traffic": traffic, "planner": name, "baseline": baseline}
            if base and name != baseline:
                entry.update(compare(runs, base))
            if MARGINAL in planners and CONDITIONAL in planners:
                entry["oracle_position"] = oracle_position(runs, planners[MARGINAL], planners[CONDITIONAL])
            table.append(entry)
    return table


def oracle_gap(rows: list[dict]) -> dict[tuple[str, str], dict]:
    """Per scenario x traffic: the conditional oracle against the marginal one (what conditional prediction can buy)."""
    out = {}
    for group, planners in by_seed(rows).items():
        if MARGINAL in planners and CONDITIONAL in planners:
            out[group] = compare(planners[CONDITIONAL], planners[MARGINAL])
    return out
