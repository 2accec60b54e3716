"""Closed-loop episodes by planner name, and the summary file they produce."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from envs.episode import Episode
from envs.scenarios import Scenario

PLANNERS = ("idm",)


def check_planner(name: str) -> str:
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; valid: {', '.join(PLANNERS)}")
    return name


def run_episode(scenario: Scenario, planner: str, seed: int) -> dict:
    """Run one episode to its end; returns its outcome record."""
    check_planner(planner)
    episode = Episode(scenario, seed, ego="idm")
    episode.run_to_end()
    return {"planner": planner, **episode.outcome()}


def aggregate(episodes: list[dict]) -> dict:
    """Rates and means over episodes, for the summary's headline."""
    if not episodes:
        return {}
    ttc = [e["min_ttc_s"] for e in episodes if e["min_ttc_s"] is not None]
    return {
        "episodes": len(episodes),
        "success_rate": float(np.mean([e["success"] for e in episodes])),
        "collision_rate": float(np.mean([e["collision"] for e in episodes])),
        "mean_progress_m": float(np.mean([e["progress_m"] for e in episodes])),
        "mean_speed_mps": float(np.mean([e["mean_speed_mps"] for e in episodes])),
        "min_ttc_s": float(min(ttc)) if ttc else None,
    }


def write_json_atomic(path: Path, document: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(document, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)
