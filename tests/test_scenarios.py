import numpy as np
import pytest

from envs.episode import Episode
from envs.road import build_road
from envs.scenarios import BUILTINS, ScenarioError, load_scenario


def write(tmp_path, text):
    path = tmp_path / "custom.toml"
    path.write_text(text)
    return str(path)


def test_builtins_load_by_name():
    for name in ("merge", "highway", "exit"):
        assert load_scenario(name).name == name


def test_unknown_name_lists_builtins():
    with pytest.raises(ScenarioError) as err:
        load_scenario("mrge")
    for name in BUILTINS:
        assert name in str(err.value)


def test_toml_extends_base(tmp_path):
    scenario = load_scenario(write(tmp_path, 'base = "merge"\nduration_s = 12\nvehicles_count = 10\n'
                                             'traffic_mix = {idm = 1, yielding = 1}\nsimulation_hz = 15\n'))
    assert scenario.road == "merge"
    assert scenario.duration_s == 12.0 and scenario.vehicles_count == 10 and scenario.simulation_hz == 15
    assert scenario.traffic_mix == {"idm": 1, "yielding": 1}
    assert scenario.name == "custom"


@pytest.mark.parametrize("text, key", [
    ('base = "merge"\ndurations = 3\n', "durations"),
    ('base = "merge"\nduration_s = -1\n', "duration_s"),
    ('base = "merge"\nsimulation_hz = 7\n', "simulation_hz"),
    ('base = "merge"\ntraffic_mix = {idm = 1, robot = 2}\n', "traffic_mix"),
    ('base = "merge"\nvehicles_count = "many"\n', "vehicles_count"),
    ('base = "highway"\nlane_width_m = 7.0\n', "lane_width_m"),
    ('base = "highway"\ndriver_spread = -0.1\n', "driver_spread"),
    ('base = "highway"\nspeed_change_s = -2.0\n', "speed_change_s"),
    ('base = "nowhere"\n', "base"),
    ('duration_s = 3\n', "base"),
])
def test_bad_toml_names_key_and_file(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert key in str(err.value) and path in str(err.value)


def test_missing_file_is_reported(tmp_path):
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(str(tmp_path / "absent.toml"))


@pytest.mark.parametrize("text, message", [
    ('traffic_speed_mps = ["a", "b"]', r"traffic_speed_mps must be \[low, high\] \(finite numbers\)"),
    ("traffic_speed_mps = [20, inf]", r"traffic_speed_mps must be \[low, high\]"),
    ("traffic_speed_mps = [20, 1e6]", r"0 < low <= high < 100 m/s"),
    ("duration_s = true", "duration_s must be a finite number, got True"),
    ("duration_s = nan", "duration_s must be a finite number, got nan"),
    ("vehicles_density = -inf", "vehicles_density must be a finite number"),
    ("vehicles_density = -2", "vehicles_density must be a positive number"),
    ("simulation_hz = 1000000", "simulation_hz must be a multiple of 5 .* up to 100"),
    ("vehicles_count = true", "vehicles_count must be an integer, got True"),
    ("traffic_mix = {idm = true}", "traffic_mix weights must be non-negative numbers"),
    ("ego_start_lane = 4", "ego_start_lane applies to the exit road only"),
])
def test_toml_values_of_the_wrong_type_or_range_are_refused(tmp_path, text, message):
    path = write(tmp_path, f'base = "highway"\n{text}\n')
    with pytest.raises(ScenarioError, match=message) as err:
        load_scenario(path)
    assert path in str(err.value)


def test_exit_start_lane_must_be_a_main_lane(tmp_path):
    assert load_scenario(write(tmp_path, 'base = "exit"\nego_start_lane = 3\n')).ego_start_lane == 3
    with pytest.raises(ScenarioError, match=r"ego_start_lane must be a main lane, 0..3, got 4"):
        load_scenario(write(tmp_path, 'base = "exit"\nego_start_lane = 4\n'))


def test_a_file_that_is_not_utf8_is_named(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes('base = "merge"\nname = "Zürich"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError, match=f"{path}: not UTF-8 text"):
        load_scenario(str(path))


def test_lane_width_is_a_property_of_the_road(tmp_path):
    scenario = load_scenario(write(tmp_path, 'base = "merge"\nlane_width_m = 3.5\n'))
    layout = build_road(scenario, np.random.RandomState(0))
    assert layout.lane_width == 3.5
    assert layout.lane_centre_y(1, np.array([0.0])).tolist() == [3.5]
    assert layout.lane_centre_y(2, np.array([0.0])).tolist() == [2 * 3.5 + 6.5]  # the ramp, 2 amplitudes out
    assert layout.road.network.get_lane(layout.main_lane_index(100.0, 1)).width == 3.5


def test_stop_and_go_traffic_changes_speed_and_drivers_differ(tmp_path):
    scenario = load_scenario(write(tmp_path, 'base = "highway"\ntraffic_speed_mps = [0.5, 15.0]\n'
                                             'speed_change_s = 2.0\ndriver_spread = 0.3\nduration_s = 6.0\n'))
    episode = Episode(scenario, 1, ego="idm")
    others = [v for v in episode.world.road.vehicles if v is not episode.world.ego]
    first = {id(v): v.target_speed for v in others}
    assert len({round(v.TIME_WANTED, 6) for v in others}) == len(others) > 1
    while not episode.done:
        episode.step_frame()
    changed = [v.target_speed != first[id(v)] for v in episode.world.road.vehicles if id(v) in first]
    assert any(changed)


def test_ego_start_x_is_a_setting_of_the_exit_road_only(tmp_path):
    near = tmp_path / "near.toml"
    near.write_text('base = "exit"\nego_start_x_m = [300, 310]\n')
    x = Episode(load_scenario(str(near)), 0).world.ego.position[0]
    assert 300.0 <= x <= 310.0
    assert 60.0 <= Episode(BUILTINS["exit"], 0).world.ego.position[0] <= 120.0
    wrong = tmp_path / "wrong.toml"
    wrong.write_text('base = "merge"\nego_start_x_m = [300, 310]\n')
    with pytest.raises(ScenarioError, match="ego_start_x_m applies to the exit road only"):
        load_scenario(str(wrong))
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "exit"\nego_start_x_m = [300, 200]\n')
    with pytest.raises(ScenarioError, match="ego_start_x_m must be"):
        load_scenario(str(bad))
