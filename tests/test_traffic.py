import numpy as np
from highway_env.vehicle.behavior import IDMVehicle

from envs.episode import Episode
from envs.gym_env import CitsimEnv
from envs.scenarios import builtin
from envs.traffic import YieldingVehicle


def road_with(driver_class, merging_lateral_speed):
    """An empty highway: a driver in lane 1 and, 15 m ahead in lane 0, a car drifting towards lane 1."""
    episode = Episode(builtin("highway").with_overrides(vehicles_count=0), seed=0)
    road = episode.world.road
    road.vehicles.clear()
    driver = driver_class(road, np.array([100.0, 4.0]), heading=0.0, speed=25.0)
    driver.target_speed = 25.0
    heading = np.arcsin(merging_lateral_speed / 25.0)
    merging = IDMVehicle(road, np.array([115.0, 0.5]), heading=heading, speed=25.0)
    road.vehicles.extend([driver, merging])
    driver.act()
    return driver.action["acceleration"]


def test_yielding_driver_brakes_for_a_car_moving_into_its_lane():
    assert road_with(YieldingVehicle, 1.0) < -1.0


def test_yielding_driver_ignores_a_car_keeping_its_lane():
    assert road_with(YieldingVehicle, 0.0) > -0.5


def test_plain_idm_driver_does_not_yield_early():
    assert road_with(IDMVehicle, 1.0) > -0.5


def test_gymnasium_env_reset_and_step():
    env = CitsimEnv(builtin("merge").with_overrides(duration_s=4.0))
    obs, _ = env.reset(seed=3)
    assert obs["history"].shape == (32, 16, 5) and obs["agent_mask"][0] == 1
    action = np.stack([np.arange(1, 6) * 20.0, np.zeros(5)], axis=1)  # straight on at 20 m/s
    obs, reward, terminated, truncated, info = env.step(action)
    assert reward > 15.0 and not terminated
    assert info["outcome"]["seed"] == 3


def lane_changes(scenario, seed: int, frames: int) -> int:
    """Lane changes of the surrounding traffic over ``frames`` 5 Hz frames of a real episode."""
    world = Episode(scenario, seed=seed).world
    lanes, changes = {}, 0
    for _ in range(frames):
        world.step_frame()
        for vehicle in world.road.vehicles:
            if vehicle is world.ego:
                continue
            lane = vehicle.lane_index[2]
            changes += vehicle.citsim_id in lanes and lanes[vehicle.citsim_id] != lane
            lanes[vehicle.citsim_id] = lane
    return changes


def test_traffic_changes_lanes_on_a_one_edge_highway():
    # highway-env's route pins its first lane; left pinned, MOBIL would refuse every change on this road.
    assert lane_changes(builtin("highway"), seed=1000, frames=150) >= 2

