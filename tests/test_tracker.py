import numpy as np
import pytest

from envs.episode import Episode
from envs.plan import PLAN_TIMES, Plan, densify
from envs.scenarios import builtin

LATERAL_TOLERANCE_M = 0.5
LONGITUDINAL_TOLERANCE_M = 1.5


def empty_highway():
    return builtin("highway").with_overrides(vehicles_count=0)


@pytest.mark.parametrize("lane_shift", [1, -1])
def test_tracker_follows_a_lane_change_plan(lane_shift):
    episode = Episode(empty_highway(), seed=0)
    ego = episode.world.ego
    start_lane = episode.world.ego_lane
    if not 0 <= start_lane + lane_shift < 4:
        lane_shift = -lane_shift
    x0, y0, v = ego.position[0], ego.position[1], ego.speed
    xs = x0 + v * PLAN_TIMES
    ys = y0 + 4.0 * lane_shift * np.clip((PLAN_TIMES - 0.5) / 3.5, 0, 1)
    plan = Plan(np.stack([xs, ys], axis=1))
    reference, _ = densify(plan.waypoints, plan.times, ego.position, ego.velocity, PLAN_TIMES)
    reached = []
    for t in range(5):
        episode.execute(plan, 1.0) if t == 0 else episode.advance(1.0)
        reached.append(ego.position.copy())
    error = np.abs(np.array(reached) - reference)
    assert error[:, 1].max() < LATERAL_TOLERANCE_M
    assert error[:, 0].max() < LONGITUDINAL_TOLERANCE_M
    assert episode.world.ego_lane == start_lane + lane_shift


def test_tracker_respects_acceleration_limit():
    episode = Episode(empty_highway(), seed=0)
    ego = episode.world.ego
    # an impossible plan: stop dead within one second
    plan = Plan(np.stack([ego.position[0] + np.full(5, 1.0), np.full(5, ego.position[1])], axis=1))
    episode.execute(plan, 1.0)
    speeds = np.array(episode.log.speed)
    acc = np.diff(speeds) / 0.2
    assert acc.min() >= -ego.MAX_DECELERATION - 1e-6


def test_densify_passes_through_waypoints_and_start_velocity():
    waypoints = np.array([[20.0, 0.0], [41.0, 1.0], [63.0, 3.0], [86.0, 4.0], [110.0, 4.0]])
    pos, vel = densify(waypoints, PLAN_TIMES, np.zeros(2), np.array([20.0, 0.0]), np.array([0.0, 1, 2, 3, 4, 5]))
    np.testing.assert_allclose(pos[1:], waypoints, atol=1e-9)
    np.testing.assert_allclose(vel[0], [20.0, 0.0], atol=1e-9)
    batch_pos, _ = densify(np.stack([waypoints, waypoints + 1]), PLAN_TIMES, np.zeros((2, 2)),
                           np.array([[20.0, 0.0]] * 2), np.array([2.5]))
    assert batch_pos.shape == (2, 1, 2)


def test_tracker_merges_on_the_merge_ramp():
    scenario = builtin("merge").with_overrides(vehicles_count=0)
    episode = Episode(scenario, seed=0)
    episode.advance(9.0)  # hold the ramp lane until the acceleration lane
    ego = episode.world.ego
    assert episode.world.ego_lane == 2
    xs = ego.position[0] + ego.speed * PLAN_TIMES
    plan = Plan(np.stack([xs, 8.0 - 4.0 * np.clip(PLAN_TIMES / 3.0, 0, 1)], axis=1))
    episode.execute(plan, 5.0)
    assert episode.world.ego_lane == 1 and not episode.ego_collisions
