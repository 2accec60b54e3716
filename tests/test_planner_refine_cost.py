"""The OSQP refinement respects its bounds; the CasADi cost's risk and gradient behave."""

from __future__ import annotations

import numpy as np
import pytest

from citsim.predictors.base import NUM_MODES, Prediction
from envs.plan import PLAN_TIMES
from envs.scene import FRAME_DT, FUTURE_FRAMES
from planners.config import CostConfig, RefineConfig
from planners.proposal import FRAME_TIMES
from planners.refine import TrajectoryRefiner
from planners.scoring import TERMS, CostModel
from planner_scenes import EGO_X, scene

TOL = 0.05  # OSQP solves to 1e-3; finite differences amplify it a little


def test_refined_trajectories_respect_speed_acceleration_and_jerk_bounds():
    c = RefineConfig()
    refiner = TrajectoryRefiner(c, max_candidates=6)
    rng = np.random.default_rng(0)
    for trial in range(5):
        v0 = np.array([rng.uniform(5, 30), rng.uniform(-1, 1)])
        a0 = np.array([rng.uniform(-5, 2), rng.uniform(-1, 1)])
        # wild rough plans: sudden stops, big sideways jumps, speeds beyond the limit
        speeds = rng.uniform(0, 45, size=(6, 1))
        x = speeds * PLAN_TIMES + rng.normal(0, 5, size=(6, 5))
        y = rng.uniform(-8, 8, size=(6, 1)) * np.minimum(PLAN_TIMES / 2, 1) + rng.normal(0, 1, size=(6, 5))
        rough = np.stack([x, y], axis=-1) + [EGO_X, 4.0]
        out = refiner.refine(rough, np.arange(6), np.array([EGO_X, 4.0]), v0, a0, time_s=trial * 0.6)
        vx, vy = out.velocity[..., 0], out.velocity[..., 1]
        ax, ay = out.acceleration[..., 0], out.acceleration[..., 1]
        jx, jy = out.jerk[:, 1:, 0], out.jerk[:, 1:, 1]  # the first frame's jerk starts from the measured a0
        assert vx.min() >= -TOL and vx.max() <= max(c.max_speed_mps, v0[0]) + TOL
        assert np.abs(vy).max() <= max(c.max_lat_speed, abs(v0[1])) + TOL
        assert ax.min() >= c.min_lon_acc - TOL and ax.max() <= c.max_lon_acc + TOL
        assert np.abs(ay).max() <= c.max_lat_acc + TOL
        assert np.abs(jx).max() <= c.max_lon_jerk + 2 * TOL / FRAME_DT
        assert np.abs(jy).max() <= c.max_lat_jerk + 2 * TOL / FRAME_DT


def test_a_new_plan_continues_the_acceleration_the_ego_is_in():
    c = RefineConfig()
    refiner = TrajectoryRefiner(c, max_candidates=1)
    stop_now = np.stack([EGO_X + np.full(5, 2.0), np.full(5, 4.0)], axis=1)[None]  # wants a standstill at once
    for a0 in (-2.0, 1.0):
        out = refiner.refine(stop_now, np.arange(1), np.array([EGO_X, 4.0]), np.array([20.0, 0.0]),
                             np.array([a0, 0.0]), 0.0)
        assert out.acceleration[0, 0, 0] >= a0 - c.max_lon_jerk * FRAME_DT - TOL
    beyond = refiner.refine(stop_now, np.arange(1), np.array([EGO_X, 4.0]), np.array([20.0, 0.0]),
                            np.array([-6.0, 0.0]), 0.0)  # braking harder than the comfort bound: back within it
    assert c.min_lon_acc - TOL <= beyond.acceleration[0, 0, 0] <= c.min_lon_acc + c.max_lon_jerk * FRAME_DT + TOL


def test_only_emergency_candidates_brake_beyond_the_comfort_bounds():
    c = RefineConfig()
    refiner = TrajectoryRefiner(c, max_candidates=2)
    stop_now = np.tile(np.stack([EGO_X + np.full(5, 2.0), np.full(5, 4.0)], axis=1), (2, 1, 1))
    out = refiner.refine(stop_now, np.arange(2), np.array([EGO_X, 4.0]), np.array([25.0, 0.0]), np.zeros(2), 0.0,
                         emergency=np.array([False, True]))
    ax = out.acceleration[..., 0]
    assert ax[0].min() >= c.min_lon_acc - TOL
    assert ax[1].min() < c.min_lon_acc - 1.0 and ax[1].min() >= c.emergency_min_lon_acc - TOL


def test_refinement_follows_a_feasible_rough_plan_closely():
    refiner = TrajectoryRefiner(RefineConfig(), max_candidates=1)
    rough = np.stack([EGO_X + 20.0 * PLAN_TIMES, np.full(5, 4.0)], axis=1)[None]
    out = refiner.refine(rough, np.arange(1), np.array([EGO_X, 4.0]), np.array([20.0, 0.0]), np.zeros(2), 0.0)
    assert np.allclose(out.position[0, :, 0], EGO_X + 20.0 * FRAME_TIMES, atol=0.1)
    assert np.allclose(out.velocity[0, :, 0], 20.0, atol=0.1)


def straight_prediction(k: int, lateral_m: float, ahead_m: float, speed: float) -> Prediction:
    """One vehicle driving parallel to the ego at ``speed``, ``ahead_m`` ahead and ``lateral_m`` aside."""
    t = FRAME_TIMES
    mean = np.zeros((k, 1, NUM_MODES, FUTURE_FRAMES, 2), np.float32)
    mean[..., 0] = ahead_m + speed * t
    mean[..., 1] = lateral_m
    sigma = np.full(mean.shape, 0.5, np.float32)
    prob = np.full((k, 1, NUM_MODES), 1.0 / NUM_MODES, np.float32)
    return Prediction(np.array([1]), mean, sigma, np.zeros(mean.shape[:-1], np.float32), prob)


def cost_of(model: CostModel, lateral_m: float, ahead_m: float, other_speed: float = 20.0):
    sc = scene(ego_lane=1, ego_speed=20.0, others=[(1, ahead_m, other_speed)])
    positions = np.stack([EGO_X + 20.0 * FRAME_TIMES, np.full(FUTURE_FRAMES, 4.0)], axis=1)[None]
    pred = straight_prediction(1, lateral_m, ahead_m, other_speed)
    values, shape = model.inputs(sc, positions, np.array([20.0, 0.0]), np.zeros(2), pred,
                             np.full((1, FUTURE_FRAMES), 4.0), np.zeros((1, FUTURE_FRAMES)), np.zeros(1), 20.0, 35.0, 4.0)
    return model, values, shape


@pytest.fixture(scope="module")
def model():
    return CostModel(CostConfig(), max_candidates=2)


def test_risk_rises_as_the_predicted_car_comes_closer_sideways(model):
    risks = [model.evaluate(*cost_of(model, lateral, 0.0)[1:], count=1).risk[0] for lateral in (8.0, 4.0, 2.5, 1.0, 0.0)]
    assert np.all(np.diff(risks) > 0)
    assert risks[0] < 1e-3 and risks[-1] > 0.9


def test_risk_rises_as_the_predicted_car_comes_closer_ahead(model):
    risks = [model.evaluate(*cost_of(model, 0.0, ahead)[1:], count=1).risk[0] for ahead in (7.0, 6.0, 5.0, 4.0)]
    assert np.all(np.diff(risks) > 0)
    assert risks[0] < 1e-3 and risks[-1] > 0.9


def test_ttc_term_sees_a_slower_car_ahead(model):
    ttc = TERMS.index("ttc")
    far = model.evaluate(*cost_of(model, 0.0, 60.0, other_speed=20.0)[1:], count=1)
    closing = model.evaluate(*cost_of(model, 0.0, 30.0, other_speed=10.0)[1:], count=1)
    assert far.terms[0, ttc] == 0.0 and closing.terms[0, ttc] > 0.0
    assert closing.min_ttc_s[0] < (30.0 - 5.0) / 10.0  # the plan keeps closing in: its TTC drops towards 0
    assert np.isinf(far.min_ttc_s[0])


def test_cost_gradient_matches_finite_differences(model):
    _, values, shape = cost_of(model, 2.5, 3.0, other_speed=21.0)
    gx, gy = model.gradient(values, shape)
    assert np.all(np.isfinite(gx)) and np.all(np.isfinite(gy)) and np.abs(gy).max() > 0
    step = 1e-5

    def total(axis, frame, delta):
        bumped = [v.copy() for v in values]
        bumped[axis][0, frame] += delta
        return model.evaluate(bumped, shape, count=1).total[0]

    for axis, grad in ((0, gx), (1, gy)):
        for frame in (0, 3, 12, 24):
            numeric = (total(axis, frame, step) - total(axis, frame, -step)) / (2 * step)
            assert grad[0, frame] == pytest.approx(numeric, rel=0.02, abs=1e-4)


def test_warm_start_from_the_previous_cycle_saves_iterations():
    refiner = TrajectoryRefiner(RefineConfig(), max_candidates=3)
    rough = np.stack([EGO_X + np.outer([18.0, 22.0, 26.0], PLAN_TIMES),
                      np.tile(4.0 + 2.0 * np.minimum(PLAN_TIMES / 3, 1), (3, 1))], axis=-1)
    start = (np.array([EGO_X, 4.0]), np.array([20.0, 0.0]), np.array([0.5, 0.0]))
    cold = refiner.refine(rough, np.arange(3), *start, time_s=0.0).iterations
    warm = refiner.refine(rough, np.arange(3), *start, time_s=0.0).iterations
    assert warm < cold


def test_refinement_follows_a_curved_lane_with_lateral_bounds_relative_to_it():
    from envs.road import build_road
    from envs.scenarios import builtin

    exit_road = build_road(builtin("exit"), np.random.RandomState(0))
    lane = exit_road.main_lanes  # the exit lane, which curves away after x = 500 m
    start = np.array([520.0, float(exit_road.lane_centre_y(lane, 520.0))])
    xs = start[0] + 20.0 * PLAN_TIMES
    rough = np.stack([xs, exit_road.lane_centre_y(lane, xs)], axis=1)[None]
    heading_slope = (exit_road.lane_centre_y(lane, 520.5) - exit_road.lane_centre_y(lane, 519.5))
    velocity = 20.0 * np.array([1.0, heading_slope]) / np.hypot(1.0, heading_slope)
    out = TrajectoryRefiner(RefineConfig(), max_candidates=1).refine(
        rough, np.arange(1), start, velocity, np.zeros(2), 0.0,
        reference_line=lambda xs: np.stack([exit_road.lane_centre_y(lane, row) for row in xs]))
    path = out.position[0]
    assert np.abs(path[:, 1] - exit_road.lane_centre_y(lane, path[:, 0])).max() < 0.5
    assert np.abs(out.velocity[0, :, 1]).max() > RefineConfig().max_lat_speed  # faster than a straight-road bound
