"""Replay traffic (nuPlan CLS-NR): the reference run's vehicles, replayed without reacting."""

import numpy as np
import pytest

from envs.episode import Episode
from envs.replay import ReplayVehicle, reference_tracks
from envs.scenarios import load_scenario


def test_reference_ego_under_replay_drives_as_in_the_reference_run():
    scenario = load_scenario("merge")
    reactive = Episode(scenario, 1, ego="idm")
    replay = Episode(scenario, 1, ego="idm", traffic="replay")
    reactive.run_to_end()
    replay.run_to_end()
    a, b = reactive.log.arrays()["state"], replay.log.arrays()["state"]
    assert a.shape == b.shape
    assert np.abs(a[:, :2] - b[:, :2]).max() < 0.05  # only the between-frame interpolation differs
    assert all(isinstance(v, ReplayVehicle) for v in replay.world.road.vehicles if v is not replay.world.ego)


def test_replayed_vehicles_follow_their_tracks_whatever_the_ego_does():
    scenario = load_scenario("highway")
    tracks = reference_tracks(scenario, 3)
    episode = Episode(scenario, 3, ego="tracker", traffic="replay")
    episode.execute(episode.world.lane_keep_plan(speed=5.0), 2.0)  # a very different ego
    ids, states, _ = episode.world.vehicle_states()
    frame = episode.world.frame
    for vid, state in zip(ids.tolist(), states):
        if vid == 0:
            continue
        row = int(np.flatnonzero(tracks.ids == vid)[0])
        assert tracks.mask[row, frame]
        np.testing.assert_allclose(state, tracks.states[row, frame], atol=1e-9)


def test_unknown_traffic_kind_lists_the_valid_ones():
    with pytest.raises(ValueError, match="reactive, replay"):
        Episode(load_scenario("merge"), 0, traffic="recorded")
