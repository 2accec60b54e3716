"""Kinematic measures on arrays of vehicle states, shared by episodes, planners and reports."""

from __future__ import annotations

import numpy as np

LATERAL_MARGIN_M = 0.3  # extra half-width when deciding whether two vehicles share a path


def time_to_collision(ego: np.ndarray, others: np.ndarray, ego_size: np.ndarray, other_sizes: np.ndarray) -> float:
    """Smallest time (s) until the ego reaches a vehicle ahead of it on its path, at current speeds.

    ``ego`` (5,) and ``others`` (N, 5) are states (x, y, vx, vy, heading);
    sizes are (length, width). A vehicle counts when it overlaps the ego
    laterally and is ahead; ``inf`` when nothing is closing in.
    """
    if len(others) == 0:
        return float("inf")
    dx = others[:, 0] - ego[0]
    dy = np.abs(others[:, 1] - ego[1])
    overlap = dy < (ego_size[1] + other_sizes[:, 1]) / 2 + LATERAL_MARGIN_M
    gap = dx - (ego_size[0] + other_sizes[:, 0]) / 2
    closing = ego[2] - others[:, 2]
    valid = overlap & (dx > 0) & (closing > 1e-6)
    if not valid.any():
        return float("inf")
    return float(np.min(np.maximum(gap[valid], 0.0) / closing[valid]))
