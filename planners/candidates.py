"""The planner's own candidates for a world's ego, as Plans: what collection branches can follow.

A conditional predictor is asked about the planner's candidates (lane keep and changes at IDM
speed targets, braking, the lean), so the data it learns from should hold plans of that kind,
not only random ones (``citsim collect --candidate-share``), and states a planner reaches, not only
those of random driving (``citsim collect --ego-planner``: a ``PlannerDriver``).
"""

from __future__ import annotations

from envs.episode import Episode
from envs.plan import PLAN_TIMES, Plan
from envs.world import World
from planners.config import PlannerConfig, ProposalConfig
from planners.planner import Planner
from planners.proposal import propose
from planners.registry import PlannerError, resolve_planner
from planners.scoring import goal_lanes


def candidate_plans(world: World, config: ProposalConfig | None = None) -> list[Plan]:
    """The candidates ``propose`` gives the ego of ``world`` now (world coordinates, labelled), at the
    scenario's desired speed; at least lane keep."""
    layout = world.layout
    proposals = propose(world.scene(), layout, world.scenario.ego_target_speed_mps, config or ProposalConfig(),
                        goal_lanes(layout))
    return [Plan(rough, PLAN_TIMES, label=label) for rough, label in zip(proposals.rough, proposals.labels)]


class PlannerDriver:
    """A planner of the table driving collection egos (an ``envs.collect.EgoDriver``): the plan it
    chooses, asked every replanning period; built anew for each episode, as in closed loop."""

    def __init__(self, name: str, config: PlannerConfig | None = None):
        self.spec = resolve_planner(name)
        if self.spec.predictor is None:
            raise PlannerError(f"planner {name!r} drives itself (IDM/MOBIL) and chooses no plans to track")
        self.config = config or PlannerConfig()
        self.period_s = self.config.replan_period_s
        self._episode: Episode | None = None
        self._planner: Planner | None = None

    def __call__(self, episode: Episode) -> Plan:
        if episode is not self._episode:
            self._episode, self._planner = episode, self.spec.build(episode, self.config)
        return self._planner.cycle(episode).plan
