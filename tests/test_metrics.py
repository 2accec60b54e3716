"""Closed-loop metrics on constructed trajectories and on real episodes."""

import numpy as np
import pytest

from citsim.app import closed_loop_metrics as metrics
from envs.episode import Episode
from envs.measures import time_to_collision
from envs.scenarios import load_scenario
from envs.scene import FRAME_DT

SIZE = np.array([5.0, 2.0])


def straight(x0, y0, speed, frames, dt=FRAME_DT, vy=0.0):
    """(T, 5) states of a vehicle at constant velocity."""
    t = np.arange(frames) * dt
    return np.stack([x0 + speed * t, y0 + vy * t, np.full_like(t, speed), np.full_like(t, vy),
                     np.full_like(t, np.arctan2(vy, speed))], axis=1)


def test_known_time_to_collision_decides_the_bound():
    # ego at 25 m/s closing on a 15 m/s leader: TTC = bumper gap / 10 m/s
    frames = 9  # the gap shrinks 2 m a frame: by 16 m at the last one
    ego = straight(0.0, 0.0, 25.0, frames)
    for start_gap, expected in ((25.0, 0.9), (30.0, 1.4)):
        leader = straight(start_gap + 5.0, 0.0, 15.0, frames)
        ttc = np.array([time_to_collision(ego[k], leader[k:k + 1], SIZE, SIZE[None]) for k in range(frames)])
        ok, lowest = metrics.ttc_within_bound(ttc, ego[:, 2])
        assert lowest == pytest.approx(expected, abs=1e-9)
        assert ok is (expected >= metrics.TTC_BOUND_S)


def test_ttc_beyond_the_projection_horizon_or_while_stopped_does_not_count():
    ok, lowest = metrics.ttc_within_bound(np.array([3.5, np.inf, 0.5]), np.array([20.0, 20.0, 0.0]))
    assert ok and lowest is None


def test_known_jerk_is_recovered_and_judged():
    t = np.arange(0, 1.01, FRAME_DT)  # 6 frames
    for jerk, comfortable in ((2.0, True), (6.0, False)):
        speed = 20.0 + 0.5 * jerk * t ** 2
        states = np.stack([np.cumsum(speed) * FRAME_DT, np.zeros_like(t), speed, np.zeros_like(t),
                           np.zeros_like(t)], axis=1)
        c = metrics.comfort(states)
        assert c["jerk_abs_mps3"] == pytest.approx(jerk, rel=1e-6)
        assert c["lon_jerk_abs_mps3"] == pytest.approx(jerk, rel=1e-6)
        assert c["lon_acc_max_mps2"] == pytest.approx(jerk * t[-1], rel=1e-6)
        assert c["comfortable"] is comfortable


def test_lateral_acceleration_and_yaw_rate_on_a_circle():
    speed, radius = 20.0, 50.0  # v^2 / r = 8 m/s^2 > 4.89; yaw rate 0.4 rad/s
    heading = speed / radius * np.arange(15) * FRAME_DT
    states = np.stack([radius * np.sin(heading), radius * (1 - np.cos(heading)), speed * np.cos(heading),
                       speed * np.sin(heading), heading], axis=1)
    c = metrics.comfort(states)
    assert c["lat_acc_abs_mps2"] == pytest.approx(8.0, rel=0.05)  # smoothing error at the ends
    assert c["yaw_rate_abs_rps"] == pytest.approx(0.4, rel=1e-6)
    assert c["lon_acc_max_mps2"] == pytest.approx(0.0, abs=0.05)
    assert not c["comfortable"]


@pytest.mark.parametrize("case, ego, other, at_fault, kind", [
    ("ego hits a slower car ahead", straight(0, 0, 25, 5), straight(12, 0.3, 15, 5), True, "ego_rear_ended_other"),
    ("ego is rear-ended", straight(12, 0, 15, 5), straight(0, 0.2, 25, 5), False, "rear_ended"),
    ("ego changes lane into a car alongside", straight(0, 0, 20, 5, vy=2.0), straight(2, 4.0, 20, 5), True, "ego_cut_in"),
    ("a car cuts in on the ego", straight(0, 0, 20, 5), straight(6, 4.0, 20, 5, vy=-2.0), False, "other_cut_in"),
])
def test_fault_of_constructed_collisions(case, ego, other, at_fault, kind):
    assert metrics.collision_at_fault(ego, other, SIZE, SIZE) == (at_fault, kind), case


def test_speed_limit_compliance_integrates_the_overspeed():
    limit = np.full(10, 30.0)
    assert metrics.speed_limit_compliance(np.full(10, 29.0), limit) == (1.0, 0.0)
    speed = np.r_[np.full(5, 30.0 + metrics.OVERSPEED_SCALE_MPS), np.full(5, 25.0)]
    score, worst = metrics.speed_limit_compliance(speed, limit)
    assert score == pytest.approx(0.5) and worst == pytest.approx(metrics.OVERSPEED_SCALE_MPS)


def test_driving_direction_penalises_backwards_travel():
    forward = np.arange(20) * 4.0
    assert metrics.driving_direction_compliance(forward) == 1.0
    assert metrics.driving_direction_compliance(np.r_[forward, forward[-1] - np.arange(1, 6) * 0.7]) == 0.5
    assert metrics.driving_direction_compliance(np.r_[forward, forward[-1] - np.arange(1, 6) * 2.0]) == 0.0


def test_follower_braking():
    assert metrics.follower_braking(np.array([0.5, -2.0, -4.0, -3.5, 0.0])) == (4.0, pytest.approx(2 * FRAME_DT))


def test_score_is_multipliers_times_weighted_mean():
    m = {"at_fault_collision": False, "collision_kind": "", "off_road": False, "driving_direction": 1.0,
         "progress_ratio": 0.8, "ttc_within_bound": True, "speed_limit_compliance": 1.0, "comfortable": False}
    assert metrics.episode_score(m) == pytest.approx((5 * 0.8 + 5 + 4 + 0) / 16)
    assert metrics.episode_score({**m, "driving_direction": 0.5}) == pytest.approx(0.5 * (5 * 0.8 + 5 + 4) / 16)
    assert metrics.episode_score({**m, "progress_ratio": 0.1}) == 0.0  # not making progress
    assert metrics.episode_score({**m, "at_fault_collision": True, "collision_kind": "ego_cut_in"}) == 0.0
    assert metrics.episode_score({**m, "at_fault_collision": True, "collision_kind": "obstacle"}) == pytest.approx(
        0.5 * (5 * 0.8 + 5 + 4) / 16)


def test_progress_against_a_reference_is_clipped():
    m = {"progress_m": 300.0, "at_fault_collision": False, "collision_kind": "", "off_road": False,
         "driving_direction": 1.0, "ttc_within_bound": True, "speed_limit_compliance": 1.0, "comfortable": True}
    assert metrics.with_reference_progress(m, 400.0, "oracle")["progress_ratio"] == 0.75
    assert metrics.with_reference_progress(m, 200.0, "oracle")["nuplan_score"] == 1.0


def test_standing_still_in_replay_traffic_is_rear_ended_not_at_fault():
    episode = Episode(load_scenario("highway"), 0, ego="tracker", traffic="replay")
    episode.execute(episode.world.lane_keep_plan(speed=0.0), 12.0)
    m = metrics.episode_metrics(episode, {})
    assert m["collision"] and not m["at_fault_collision"] and m["collision_kind"] == "rear_ended"
    assert m["nuplan_score"] > 0 and m["follower_hard_brake_s"] > 0
    assert 0 < m["score"] == pytest.approx(m["mean_speed_mps"] / 30.0 * (1 - m["follower_hard_brake_s"] / 10), abs=1e-4)


def test_driving_into_the_lane_end_is_at_fault():
    episode = Episode(load_scenario("merge"), 0, ego="tracker")
    episode.execute(episode.world.lane_keep_plan(speed=25.0), 20.0)
    m = metrics.episode_metrics(episode, {"latency_ms": [10.0, 20.0, 30.0], "fallbacks": 1, "cycles": 3})
    assert m["at_fault_collision"] and m["collision_kind"] == "obstacle" and not m["success"]
    assert m["nuplan_score"] <= metrics.STATIC_OBJECT_MULTIPLIER and m["score"] == 0.0
    assert (m["latency_p50_ms"], m["latency_max_ms"], m["fallbacks"]) == (20.0, 30.0, 1)


def test_running_into_a_wreck_names_the_wreck_and_judges_the_vehicle_collision():
    episode = Episode(load_scenario("highway"), 0, ego="tracker")
    ego = episode.world.ego
    ahead = [v for v in episode.world.road.vehicles
             if v is not ego and v.position[0] > ego.position[0] and abs(v.position[1] - ego.position[1]) < 1.0]
    wreck = min(ahead, key=lambda v: v.position[0])  # the next car in the ego's lane ...
    wreck.crashed, wreck.speed = True, 0.0  # ... crashed before the ego comes: not among a frame's newly crashed
    episode.execute(episode.world.lane_keep_plan(speed=30.0), 10.0)
    assert [c.ids for c in episode.ego_collisions] == [(ego.citsim_id, wreck.citsim_id)]
    m = metrics.episode_metrics(episode, {})
    assert m["collided_with"] == [wreck.citsim_id]
    assert m["at_fault_collision"] and m["collision_kind"] == "ego_rear_ended_other"


def test_metrics_need_a_finished_episode():
    with pytest.raises(ValueError, match="finished"):
        metrics.episode_metrics(Episode(load_scenario("merge"), 0), {})


RANGE_ROW = {"error": "", "at_fault_collision": False, "off_road": False, "success": True, "time_to_goal_s": 12.0,
             "reference_time_s": 9.0, "mean_speed_mps": 20.0, "desired_speed_mps": 25.0, "follower_hard_brake_s": 0.0}


def test_range_score_is_success_weighted_time_to_goal_with_discomfort():
    assert metrics.range_score(RANGE_ROW) == pytest.approx(0.75)
    assert metrics.range_score({**RANGE_ROW, "time_to_goal_s": 6.0}) == 1.0  # faster than the reference: capped
    assert metrics.range_score({**RANGE_ROW, "follower_hard_brake_s": 2.0}) == pytest.approx(0.75 * 0.8)
    for failure in ({"success": False}, {"at_fault_collision": True}, {"off_road": True}, {"error": "broke"}):
        assert metrics.range_score({**RANGE_ROW, **failure}) == 0.0


def test_range_score_on_the_highway_is_speed_relative_to_desired():
    row = {**RANGE_ROW, "reference_time_s": None, "time_to_goal_s": None, "success": False}
    assert metrics.range_score(row) == pytest.approx(0.8)


def test_reference_time_is_the_empty_road_time_to_the_goal():
    merge = Episode(load_scenario("merge"), 0)
    expected = (230.0 - merge.start_x) / 25.0 + 2.0  # to the merge zone at the desired speed, then one lane change
    assert merge.reference_time_s() == pytest.approx(expected, abs=1e-3)
    exit_ = Episode(load_scenario("exit"), 0)  # three lane changes, the first two on the way to the exit lane
    assert exit_.reference_time_s() == pytest.approx(max((400.0 - exit_.start_x) / 25.0, 4.0) + 2.0, abs=1e-3)
    assert Episode(load_scenario("highway"), 0).reference_time_s() is None

