import pytest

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
