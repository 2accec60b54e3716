import numpy as np

from envs.episode import Episode
from envs.scenarios import builtin
from envs.scene import FRAME_DT, HISTORY_FRAMES, HistoryBuffer


def test_scene_shapes_units_and_masks():
    episode = Episode(builtin("highway"), seed=3, ego="idm")
    episode.advance(4.0)
    scene = episode.scene
    a = scene.num_agents
    assert a > 5
    assert scene.history.shape == (a, HISTORY_FRAMES, 5) and scene.history.dtype == np.float32
    assert scene.history_mask.shape == (a, HISTORY_FRAMES) and scene.lane.shape == (a, HISTORY_FRAMES)
    assert scene.ids[0] == 0 and np.allclose(scene.current[0, :2], 0.0)  # ego first, at the origin
    np.testing.assert_allclose(scene.origin, episode.world.ego.position)
    assert scene.history_mask[0].all()  # the ego has been there from the start
    # velocities are m/s: 0.2 s frame-to-frame displacement matches vx
    ego = scene.history[0]
    np.testing.assert_allclose(np.diff(ego[:, 0]) / FRAME_DT, ego[1:, 2], rtol=0.1)
    assert 0.0 < ego[-1, 2] < 40.0
    assert np.all(scene.length > 3.0) and np.all(scene.width > 1.0)
    # others are sorted by distance
    distance = np.hypot(*scene.current[1:, :2].T)
    assert np.all(np.diff(distance) >= -1e-4)


def test_new_vehicles_are_padded_and_masked():
    buffer = HistoryBuffer(capacity=2)
    sizes = np.array([[5.0, 2.0]])
    for frame in range(HISTORY_FRAMES):
        buffer.record(np.array([0]), np.array([[frame * 5.0, 0, 25, 0, 0]]), np.array([1]), sizes)
    buffer.record(np.array([0, 7]), np.array([[80.0, 0, 25, 0, 0], [100.0, 4, 20, 0, 0]]), np.array([1, 2]),
                  np.repeat(sizes, 2, axis=0))
    scene = buffer.scene(3.2, np.array([0, 7]))
    assert scene.history_mask[0].all()
    assert scene.history_mask[1].sum() == 1 and scene.history_mask[1, -1]
    assert np.all(scene.history[1, :-1] == 0.0) and np.all(scene.lane[1, :-1] == -1)
    np.testing.assert_allclose(scene.history[1, -1, :2], [20.0, 4.0])


def test_traffic_is_kept_to_the_window():
    scenario = builtin("highway")
    episode = Episode(scenario, seed=1, ego="idm")
    for _ in range(10):
        episode.advance(2.0)
        ids, states, _ = episode.world.vehicle_states()
        dx = states[:, 0] - episode.world.ego.position[0]
        assert len(ids) - 1 <= scenario.vehicles_count
        assert dx.min() >= -scenario.window_behind_m - 25 and dx.max() <= scenario.window_ahead_m + 25
