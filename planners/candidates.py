"""The planner's own candidates for a world's ego, as Plans: what collection branches can follow.

A conditional predictor is asked about the planner's candidates (lane keep and changes at IDM
speed targets, braking, the lean), so the data it learns from should hold plans of that kind,
not only random ones (``citsim collect --candidate-share``).
"""

from __future__ import annotations

from envs.plan import PLAN_TIMES, Plan
from envs.world import World
from planners.config import ProposalConfig
from planners.proposal import propose
from planners.scoring import goal_lanes


def candidate_plans(world: World, config: ProposalConfig | None = None) -> list[Plan]:
    """The candidates ``propose`` gives the ego of ``world`` now (world coordinates, labelled), at the
    scenario's desired speed; at least lane keep."""
    layout = world.layout
    proposals = propose(world.scene(), layout, world.scenario.ego_target_speed_mps, config or ProposalConfig(),
                        goal_lanes(layout))
    return [Plan(rough, PLAN_TIMES, label=label) for rough, label in zip(proposals.rough, proposals.labels)]
