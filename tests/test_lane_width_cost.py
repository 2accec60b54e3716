"""The planner's lane-centre cost is measured in the road's own lane width, not highway-env's 4 m."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from citsim.predictors.base import NUM_MODES, ConstantVelocity, Prediction
from envs.road import build_road
from envs.scenarios import builtin
from envs.scene import FUTURE_FRAMES
from planners.config import CostConfig
from planners.planner import Planner
from planners.proposal import FRAME_TIMES
from planners.scoring import TERMS, CostModel, goal_lanes, road_inputs
from planner_scenes import EGO_X, scene

WIDTH = 3.5
LANE = TERMS.index("lane")
RAMP = np.arange(1, FUTURE_FRAMES + 1) / FUTURE_FRAMES  # the lane term weighs later frames more


@pytest.fixture(scope="module")
def narrow():
    return build_road(dataclasses.replace(builtin("highway"), lane_width_m=WIDTH), np.random.RandomState(0))


def lane_terms(layout, ys: list[float]) -> np.ndarray:
    """The lane term of candidates driving straight at each y, all aiming at lane 1."""
    positions = np.stack([np.stack([EGO_X + 20.0 * FRAME_TIMES, np.full(FUTURE_FRAMES, y)], -1) for y in ys])
    target = np.ones(len(ys), np.int64)
    lane_y, offroad, route = road_inputs(layout, positions, target, 5.0, goal_lanes(layout))
    far = np.full((len(ys), 1, NUM_MODES, FUTURE_FRAMES, 2), 1e3, np.float32)
    prediction = Prediction(np.array([1]), far, np.ones_like(far), np.zeros(far.shape[:-1], np.float32),
                            np.full((len(ys), 1, NUM_MODES), 1 / NUM_MODES, np.float32))
    model = CostModel(CostConfig(), max_candidates=len(ys))
    values, shape = model.inputs(scene(1, 20.0, others=[(1, 500.0, 20.0)], ego_y=WIDTH), positions,
                                 np.array([20.0, 0.0]), np.zeros(2), prediction, lane_y, offroad, route, 25.0, 35.0,
                                 layout.lane_width)
    return model.evaluate(values, shape, len(ys)).terms[:, LANE]


def test_lane_term_is_zero_on_the_narrow_lane_centre_and_counts_half_widths_of_the_road(narrow):
    assert narrow.lane_width == WIDTH
    at_centre, at_4m_centre, at_8m = lane_terms(narrow, [WIDTH, 4.0, 8.0])
    assert at_centre == 0.0
    assert at_4m_centre == pytest.approx(RAMP.mean() * (0.5 / (WIDTH / 2)) ** 2, rel=1e-9)
    assert at_8m == pytest.approx(RAMP.mean() * ((8.0 - WIDTH) / (WIDTH / 2)) ** 2, rel=1e-9)


def test_the_planner_scores_its_candidates_in_the_road_s_lane_width(narrow):
    planner = Planner("test", ConstantVelocity(), narrow, 25.0)
    decision = planner.plan(scene(ego_lane=1, ego_speed=25.0, ego_y=WIDTH + 0.5))  # 0.5 m off the lane centre
    y = decision.refined.position[..., 1]
    lane_y = np.stack([narrow.lane_centre_y(int(lane), decision.refined.position[i, :, 0])
                       for i, lane in enumerate(decision.proposals.target_lane)])
    expected = (RAMP * ((y - lane_y) / (WIDTH / 2)) ** 2).mean(-1)
    assert expected.max() > 1e-3
    np.testing.assert_allclose(decision.scores.terms[:, LANE], expected, rtol=1e-6, atol=1e-12)
    assert decision.plan.waypoints[-1, 1] == pytest.approx(WIDTH, abs=0.1)  # it recentres on the narrow lane
