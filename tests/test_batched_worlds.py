"""Worlds stepped together (the oracle's rollouts) end exactly as each stepped alone, and as before batching."""

from __future__ import annotations

import numpy as np
import pytest

from envs.episode import Episode
from envs.fast_road import BatchedDriver
from envs.plan import PLAN_TIMES, Plan
from envs.scenarios import builtin
from envs.world import step_frames
from planners.reference import rollout


def started(name: str, seed: int, seconds: float):
    episode = Episode(builtin(name), seed)
    episode.advance(seconds)
    return episode.world


def candidate_plans(world) -> np.ndarray:
    """World-frame rough plans (4, 5, 2): lane keep 3 m/s slower, as fast, 3 m/s faster, and a lane change."""
    keep = [world.lane_keep_plan(world.ego.speed + dv).waypoints for dv in (-3.0, 0.0, 3.0)]
    over = keep[1].copy()
    over[:, 1] += np.linspace(0.0, 1.0, len(over)) * -world.layout.lane_width * np.sign(over[0, 1] + 1e-9)
    return np.stack(keep + [over])


@pytest.mark.parametrize("name, seed", [("merge_interactive", 0), ("merge", 1)])
def test_worlds_stepped_together_end_as_each_stepped_alone(name, seed):
    world = started(name, seed, 3.0)
    together, alone = ([world.clone() for _ in range(4)] for _ in range(2))
    for pair, plan in zip(zip(together, alone), candidate_plans(world)):
        for branch in pair:
            branch.ego.follow(Plan(plan, PLAN_TIMES))
    for _ in range(15):
        collisions = step_frames(together)
        assert collisions == [branch.step_frame() for branch in alone]
        for a, b in zip(together, alone):
            for x, y in zip(a.vehicle_states(), b.vehicle_states()):
                np.testing.assert_array_equal(x, y)  # bit for bit: ids, states, lanes
    assert len({a.vehicle_states()[1].tobytes() for a in together}) == 4  # the candidates did differ


@pytest.mark.parametrize("name", ["merge_interactive", "merge"])  # platoon drivers; IDM, yielding and linear ones
def test_drivers_decide_together_as_each_alone(name):
    world = started(name, 0, 4.0)
    copies = [world.clone() for _ in range(3)]
    for branch, plan in zip(copies, candidate_plans(world)[1:]):  # the lane change makes drivers respond
        branch.ego.follow(Plan(plan, PLAN_TIMES))
        for _ in range(5):
            branch.step_frame()
    alone = [branch.clone() for branch in copies]
    batches: dict = {}
    for driver in (v for branch in copies for v in branch.road.vehicles if isinstance(v, BatchedDriver)):
        if driver.prepare():  # in the roads' order, as act_roads does
            batches.setdefault(type(driver).act_batch, []).append(driver)
    for act_batch, drivers in batches.items():
        act_batch(drivers)
    solo = [v for branch in alone for v in branch.road.vehicles if isinstance(v, BatchedDriver)]
    for driver in solo:
        driver.act()
    together = [v for branch in copies for v in branch.road.vehicles if isinstance(v, BatchedDriver)]
    assert [d.action for d in together] == [d.action for d in solo]
    assert len({d.action["acceleration"] for d in together}) > 3


# Each candidate's sums of every target's rolled-out x and y over the 25 frames, made by the oracle before its
# rollouts were batched (commit cae04d1). Different traffic code changes them by metres; only a platform whose
# dot products round differently may move them in the last digits.
BEFORE = {
    ("merge_interactive", 0, 4.0): [[29091.030623, -3675.0], [29095.913224, -3675.0], [29093.189335, -3675.0],
                                    [29090.415784, -3677.566998]],
    ("merge", 1, 3.0): [[26432.027061, -3487.5], [26431.047928, -3482.210854], [26434.081223, -3487.5],
                        [26429.398584, -3482.210856]],
}


@pytest.mark.parametrize("case", list(BEFORE))
def test_the_oracle_rolls_out_what_it_did_before(case):
    world = started(*case)
    scene = world.scene()
    mean = rollout(world, scene, candidate_plans(world) - scene.origin, PLAN_TIMES, np.arange(1, scene.num_agents))
    np.testing.assert_allclose(mean.sum(axis=(1, 2)), BEFORE[case], rtol=0, atol=1e-5)
