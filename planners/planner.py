"""The receding-horizon planner: propose, refine, predict, score, choose (or fall back).

One cycle: K candidate rough plans (``proposal``) -> smooth trajectories
(``refine``, OSQP) -> one batched conditional prediction of every vehicle's
response to each (``query``) -> the CasADi cost (``scoring``) -> the
cheapest candidate whose collision risk is within the bound (a lane change's
within a bound of its own), else the in-lane braking fallback. A lane change once begun is kept: candidates
that abandon it are chosen only when continuing is riskier than aborting.
The runner executes the chosen plan for ``replan_period_s`` and asks again.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from citsim.predictors.base import Prediction, Predictor
from envs.plan import Plan
from envs.road import RoadLayout
from envs.scene import FRAME_DT, Scene
from planners.config import PlannerConfig
from planners.fallback import brake_in_lane, report
from planners.proposal import CATALOGUE, FRAME_TIMES, LATERAL, EgoState, Proposals, propose
from planners.query import query
from planners.refine import Refined, RefineError, TrajectoryRefiner
from planners.scoring import MODE_BUCKETS, MODE_MIN_PROB, CostModel, Scores, goal_lanes, road_inputs

STAGES = ("scene", "propose", "refine", "predict", "score", "total")


@dataclass
class Decision:
    """What one planning cycle saw, weighed and chose."""

    plan: Plan  # what the ego executes (world frame)
    proposals: Proposals
    origin: np.ndarray  # the Scene's origin: predictions are relative to it
    refined: Refined | None = None
    prediction: Prediction | None = None
    scores: Scores | None = None
    chosen: int = -1  # index into the candidates; -1 when falling back
    fallback: str = ""  # why the fallback was used ("" when it was not)
    timing_ms: dict[str, float] = field(default_factory=dict)


class Planner:
    """PDM-Closed-style planner around any ``Predictor``.

    ``max_vehicles`` > 0 compiles the cost for every padded vehicle count up to it now (and
    every mode count the predictor declares), so that no cycle pays for it. A predictor
    that fails raises ``PredictionError`` out of ``plan``: the episode cannot go on honestly.
    """

    def __init__(self, name: str, predictor: Predictor, layout: RoadLayout, desired_speed: float,
                 config: PlannerConfig | None = None, max_vehicles: int = 0):
        self.name = name
        self.predictor = predictor
        self.layout = layout
        self.desired_speed = float(desired_speed)
        self.config = config or PlannerConfig()
        self.replan_period_s = self.config.replan_period_s
        k = self.config.proposal.num_candidates
        self.refiner = TrajectoryRefiner(self.config.refine, k)
        self.cost = CostModel(self.config.cost, k)
        if max_vehicles:
            modes = tuple(m for m in MODE_BUCKETS if m < predictor.num_modes) + (
                next(m for m in MODE_BUCKETS if m >= predictor.num_modes),)
            self.cost.warm_up(max_vehicles, modes=modes)
        self._goal_lanes = goal_lanes(layout)
        self.fallbacks = 0
        self.lane_change_target: int | None = None  # the lane of a begun lane change, until the ego is centred in it

    @property
    def replan_frames(self) -> int:
        return max(1, int(round(self.replan_period_s / FRAME_DT)))

    def cycle(self, episode) -> Decision:
        """Plan for the episode's current Scene (the Scene extraction is timed too)."""
        start = time.perf_counter()
        scene = episode.scene
        return self.plan(scene, scene_ms=(time.perf_counter() - start) * 1e3)

    def plan(self, scene: Scene, scene_ms: float = 0.0) -> Decision:
        """One planning cycle on ``scene``."""
        timing = {"scene": scene_ms}
        clock = time.perf_counter()

        def lap(stage: str) -> None:
            nonlocal clock
            now = time.perf_counter()
            timing[stage] = (now - clock) * 1e3
            clock = now

        ego = EgoState.from_scene(scene)
        proposals = propose(scene, self.layout, self.desired_speed, self.config.proposal, self._goal_lanes)
        lap("propose")
        decision = Decision(plan=self._fallback_plan(ego), proposals=proposals, origin=scene.origin, timing_ms=timing)
        try:
            decision.refined = self.refiner.refine(proposals.rough, proposals.keys, ego.position, ego.velocity,
                                                   ego.acceleration, scene.time_s, self._lane_lines(proposals),
                                                   proposals.emergency)
            lap("refine")
            decision.prediction = query(self.predictor, scene, decision.refined.position, MODE_MIN_PROB)
            lap("predict")
            decision.scores = self._score(scene, ego, proposals, decision.refined, decision.prediction)
            lap("score")
        except RefineError as err:
            decision.fallback = str(err)
        if not decision.fallback:
            self._choose(decision)
        self._track_lane_change(ego, decision)
        if decision.fallback:
            self.fallbacks += 1
            report(scene.time_s, decision.fallback)
        for stage in STAGES[1:-1]:
            timing.setdefault(stage, 0.0)
        timing["total"] = sum(timing[s] for s in STAGES[:-1])
        return decision

    def _score(self, scene: Scene, ego: EgoState, proposals: Proposals, refined: Refined,
               prediction: Prediction) -> Scores:
        lane_y, offroad, route = road_inputs(self.layout, refined.position, proposals.target_lane, ego.length,
                                             self._goal_lanes)
        values, shape = self.cost.inputs(scene, refined.position, ego.velocity, ego.acceleration, prediction, lane_y,
                                         offroad, route, self.desired_speed, self.config.proposal.speed_limit_mps,
                                         self.layout.lane_width)
        return self.cost.evaluate(values, shape, len(proposals))

    def _choose(self, decision: Decision) -> None:
        scores, config = decision.scores, self.config
        changing = np.array([LATERAL[CATALOGUE[key][0]] != 0 for key in decision.proposals.keys], dtype=bool)
        safe = (scores.risk <= config.risk_bound) & (~changing | (scores.risk <= config.change_risk_bound))
        if self.lane_change_target is not None:  # commitment: abort only when continuing is the riskier
            going_on = decision.proposals.target_lane == self.lane_change_target
            if (safe & going_on).any() and (~going_on).any() \
                    and scores.risk[going_on].min() <= scores.risk[~going_on].min():
                safe &= going_on
        if not safe.any():
            decision.fallback = f"no candidate within the risk bounds ({config.risk_bound:.2f}, lane changes " \
                                f"{config.change_risk_bound:.2f}; lowest {scores.risk.min():.2f})"
            return
        k = int(np.argmin(np.where(safe, scores.total, np.inf)))
        decision.chosen = k
        key = decision.proposals.keys[k]
        decision.plan = Plan(decision.refined.position[k], FRAME_TIMES, label="/".join(CATALOGUE[key]))

    def _track_lane_change(self, ego: EgoState, decision: Decision) -> None:
        """Begin a commitment once the ego has moved ``commit_offset_m`` towards a chosen lane; end it when centred."""
        target = self.lane_change_target
        if decision.chosen >= 0:
            target = int(decision.proposals.target_lane[decision.chosen])
        elif target is None:
            return
        x, y = ego.position
        here = float(self.layout.lane_centre_y(ego.lane, x))
        there = float(self.layout.lane_centre_y(target, x))
        if target == ego.lane:  # across the line: a begun change holds until the ego is near the centre
            begun = self.lane_change_target == target
            self.lane_change_target = target if begun and abs(y - there) > 2 * self.config.commit_offset_m else None
        else:
            towards = (y - here) * np.sign(there - here)
            self.lane_change_target = target if towards >= self.config.commit_offset_m else None

    def _lane_lines(self, proposals: Proposals):
        """Each candidate's target-lane centre y as a function of world x (K, n), for the refinement."""
        lanes = [int(lane) for lane in proposals.target_lane]

        def line(xs: np.ndarray) -> np.ndarray:
            return np.stack([self.layout.lane_centre_y(lane, x) for lane, x in zip(lanes, xs)])

        return line

    def _fallback_plan(self, ego: EgoState) -> Plan:
        return brake_in_lane(ego, self.layout, self.config.proposal.recentre_s)
