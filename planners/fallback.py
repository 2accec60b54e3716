"""The safe fallback: brake in the current lane.

Used when no candidate is within the risk bounds, or when the
refinement or the predictor fails. It needs neither solver nor predictor,
so it cannot fail itself; each use is logged and counted by the planner.
"""

from __future__ import annotations

import logging

import numpy as np

from envs.plan import PLAN_TIMES, ROUGH_FRAME_INDEX, Plan
from envs.road import RoadLayout
from planners.proposal import EgoState, distance_along, lateral_path, speed_profile

FALLBACK_DECEL = 4.0  # m/s^2: nuPlan's comfortable limit (4.05), firm but not an emergency stop
log = logging.getLogger("planners.fallback")


def brake_in_lane(ego: EgoState, layout: RoadLayout, recentre_s: float, decel: float = FALLBACK_DECEL) -> Plan:
    """A rough plan that stops at ``decel`` while (re)centring in the ego's lane."""
    v0 = float(np.hypot(*ego.velocity))
    speeds = speed_profile(v0, np.zeros(1), np.zeros(1), np.full(1, decel))
    xs = ego.position[0] + distance_along(v0, speeds)[0]
    ys = lateral_path(layout, ego, ego.lane, xs, recentre_s)
    waypoints = np.stack([xs, ys], axis=1)[ROUGH_FRAME_INDEX]
    return Plan(waypoints, PLAN_TIMES, label="fallback/brake")


def report(time_s: float, reason: str) -> None:
    log.warning("t=%.1f s: fallback (brake in lane): %s", time_s, reason)
