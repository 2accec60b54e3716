"""Recorded scenes in closed loop: a US-101-like CommonRoad file (tests/log_scene.py) as road, traffic and goal."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("commonroad")

from citsim.app import cli  # noqa: E402
from citsim.app.bench.paired import paired_table  # noqa: E402
from citsim.app.runner import run_episode  # noqa: E402
from envs.episode import Episode  # noqa: E402
from envs.logroad import LogDriver  # noqa: E402
from envs.replay import ReplayVehicle  # noqa: E402
from envs.scenarios import load_scenario  # noqa: E402
from log_scene import CENTRES, EGO_LANE, EGO_S, OBSTACLE_ID, WIDTHS, map_motion, to_map, write_scene  # noqa: E402
from planners.registry import PLANNERS, PlannerError, resolve_planner  # noqa: E402


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """The default scene (20 vehicles, 8 s at 0.1 s steps): its file and the vehicles' road-frame paths by id."""
    path = tmp_path_factory.mktemp("logs") / "us101_like.xml"
    return path, {v["id"]: v for v in write_scene(path)}


def logged(path: dict, time_s: float) -> tuple[np.ndarray, float]:
    """A vehicle's map position and speed in the file at ``time_s`` (its 0.1 s steps, linear between)."""
    t = (path["first"] + np.arange(len(path["s"]))) * 0.1
    xy, _, speed = map_motion(path["s"], path["y"], 0.1)
    position = np.array([np.interp(time_s, t, xy[:, 0]), np.interp(time_s, t, xy[:, 1])])
    return position, float(np.interp(time_s, t, speed))


def test_the_road_and_ego_come_from_the_file(scene):
    path, _ = scene
    scenario = load_scenario(str(path))
    episode = Episode(scenario, 0, traffic="replay")
    layout, log = episode.world.layout, episode.world.log
    assert (scenario.road, scenario.vehicles_count, scenario.duration_s) == ("log", 20, 8.0)
    assert layout.main_lanes == 5 and 3.6 <= layout.lane_width <= 3.7
    x = np.linspace(5.0, 390.0, 50)
    centres = np.stack([log.frame.to_world(x, layout.lane_centre_y(k, x)) for k in range(5)])
    np.testing.assert_allclose(centres, np.stack([to_map(x, np.full_like(x, c)) for c in CENTRES]), atol=0.01)
    widths = [layout.road.network.get_lane(layout.main_lane_index(100.0, k)).width for k in range(5)]
    np.testing.assert_allclose(widths, WIDTHS, atol=0.01)
    points = np.random.default_rng(0).uniform([5.0, -16.0], [390.0, 1.5], (500, 2))  # the converter's lanes too
    np.testing.assert_array_equal(layout.lanes_at(*points.T), log.frame.lanes(*points.T))
    ego = episode.world.ego
    np.testing.assert_allclose(log.frame.to_world(*ego.position), to_map(EGO_S, CENTRES[EGO_LANE]), atol=0.01)
    assert episode.world.ego_lane == EGO_LANE and ego.speed == 16.0 and abs(ego.heading) < 1e-3


def test_replay_vehicles_follow_their_log(scene):
    path, paths = scene
    episode = Episode(load_scenario(str(path)), 0, traffic="replay")
    frame = episode.world.log.frame
    seen: set[int] = set()
    for _ in range(30):
        replayed = [v for v in episode.world.road.vehicles if isinstance(v, ReplayVehicle)]
        expected = {i for i, p in paths.items() if p["first"] * 0.1 <= episode.time_s + 1e-9}
        assert {v.citsim_id for v in replayed} == expected
        for v in replayed:
            xy, speed = logged(paths[v.citsim_id], episode.time_s)
            np.testing.assert_allclose(frame.to_world(*v.position), xy, atol=0.01)
            assert abs(v.speed - speed) < 0.01
        seen |= expected
        episode.step_frame()
    assert OBSTACLE_ID + 19 in seen  # the late entrant came in at 2 s
    assert not episode.world.collisions


def test_reactive_vehicles_start_at_their_logged_states_and_drive_their_logged_lanes(scene):
    path, paths = scene
    episode = Episode(load_scenario(str(path)), 0, traffic="reactive")
    world = episode.world
    drivers = {v.citsim_id: v for v in world.road.vehicles if isinstance(v, LogDriver)}
    assert set(drivers) == {i for i, p in paths.items() if p["first"] == 0}
    for vid, v in drivers.items():
        xy, speed = logged(paths[vid], 0.0)
        np.testing.assert_allclose(world.log.frame.to_world(*v.position), xy, atol=0.01)
        assert abs(v.speed - speed) < 0.01
    episode.advance(2.0)
    late = next(v for v in world.road.vehicles if v.citsim_id == OBSTACLE_ID + 19)
    np.testing.assert_allclose(world.log.frame.to_world(*late.position), logged(paths[OBSTACLE_ID + 19], 2.0)[0],
                               atol=0.01)
    episode.advance(5.0)
    changer = next(v for v in world.road.vehicles if v.citsim_id == OBSTACLE_ID)
    assert world.layout.lane_number(changer.lane_index) == 1  # its log changed from lane 0 to lane 1
    assert not world.collisions


def test_the_goal_region_ends_the_episode_with_success(scene, tmp_path):
    path, _ = scene
    outcome = run_episode(load_scenario(str(path)), resolve_planner("cv"), 0, traffic="replay")
    assert (outcome["termination"], outcome["success"], outcome["collision"]) == ("goal", True, False)
    # at 16-19 m/s from x = 120 the goal (x 215-235) is reached after 5-6 s
    assert 4.5 <= outcome["time_to_goal_s"] <= 6.5 and outcome["time_to_goal_s"] >= outcome["reference_time_s"]
    late = tmp_path / "closed.xml"
    write_scene(late, duration_s=3.0)  # the goal's time interval closes before the ego can get there
    outcome = run_episode(load_scenario(str(late)), resolve_planner("cv"), 0, traffic="replay")
    assert (outcome["termination"], outcome["success"]) == ("time_limit", False)


def test_same_file_and_planner_give_the_same_episode_whatever_the_seed(scene):
    path, _ = scene
    scenario = load_scenario(str(path))
    logs = []
    for seed in (0, 0, 7):
        episode = Episode(scenario, seed, traffic="reactive")
        episode.run_to_end()
        logs.append(episode.log.arrays())
    for other in logs[1:]:
        for key, value in logs[0].items():
            np.testing.assert_array_equal(value, other[key], err_msg=key)


def _planners() -> list[str]:
    """Every planner of the table whose predictor loads (learned rows without shipped weights are refused)."""
    names = []
    for name in PLANNERS:
        try:
            resolve_planner(name)
        except PlannerError:
            continue
        names.append(name)
    assert {"cv", "idm", "cit", "pip", "cslstm", "oracle", "oracle_marginal"} <= set(names)
    return names


@pytest.mark.parametrize("traffic", ["replay", "reactive"])
def test_every_planner_runs_a_small_scene_without_collision(tmp_path, traffic):
    path = tmp_path / "small.xml"
    write_scene(path, count=6, duration_s=3.0, goal_s=(150.0, 170.0))
    scenario = load_scenario(str(path))
    for name in _planners():
        outcome = run_episode(scenario, resolve_planner(name), 0, traffic=traffic)
        assert not outcome["collision"] and "error" not in outcome, (name, outcome)
        assert outcome["termination"] in ("goal", "time_limit") and outcome["progress_m"] > 20.0, (name, outcome)


@pytest.mark.slow
@pytest.mark.parametrize("traffic", ["replay", "reactive"])
def test_every_planner_runs_the_full_scene_to_its_goal(scene, traffic):
    path, _ = scene
    scenario = load_scenario(str(path))
    for name in _planners():
        outcome = run_episode(scenario, resolve_planner(name), 0, traffic=traffic)
        assert outcome["success"] and not outcome["collision"], (name, outcome)


def test_bench_takes_a_folder_and_pairs_by_scene(tmp_path, capsys):
    folder = tmp_path / "us101"
    folder.mkdir()
    for i in range(3):
        write_scene(folder / f"scene_{i}.xml", count=6, duration_s=3.0, seed=i, goal_s=(150.0, 170.0))
    out = tmp_path / "bench"
    code = cli.main(["bench", "--scenarios", f"{folder}/", "--planners", "cv,idm", "--traffic", "replay",
                     "--episodes", "4", "--workers", "1", "--no-recordings", "--out", str(out), "--json"])
    assert code == 0
    document = json.loads(capsys.readouterr().out)
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len(rows) == 6  # 3 scenes x 2 planners, one seed each: seeds do not vary a recorded scene
    assert {r["scene_set"] for r in rows} == {"us101"} and {r["scenario"] for r in rows} == {"scene_0", "scene_1",
                                                                                              "scene_2"}
    idm = next(e for e in paired_table(rows) if e["planner"] == "idm")
    assert (idm["scenario"], idm["seeds"], idm["score"].n) == ("us101/*", 3, 3)
    assert [g["episodes"] for g in document["groups"]] == [3, 3]
    assert "pair by scene" in (out / "report.md").read_text()


def test_run_command_on_a_file(scene, tmp_path, capsys):
    path, _ = scene
    out = tmp_path / "run"
    assert cli.main(["run", "--scenario", str(path), "--planner", "idm", "--traffic", "reactive", "--no-record",
                     "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["traffic"] == "reactive" and summary["episodes"][0]["termination"] == "goal"


def _error(capsys, path) -> str:
    assert cli.main(["run", "--scenario", str(path), "--planner", "cv", "--no-record"]) == 2
    return capsys.readouterr().err


def test_bad_files_are_named_with_the_element(tmp_path, capsys, scene):
    other = tmp_path / "other.xml"
    other.write_text("<?xml version='1.0'?><osm version='0.6'></osm>")
    assert f"{other}: not a CommonRoad scenario (root element <osm>" in _error(capsys, other)
    text = tmp_path / "text.xml"
    text.write_text("Vehicle_ID,Frame_ID\n1,2\n")
    assert f"{text}: not a readable CommonRoad scenario" in _error(capsys, text)
    empty = tmp_path / "empty.xml"
    write_scene(empty, obstacles=False)
    assert f"{empty}: no vehicles among the scenario's dynamic obstacles" in _error(capsys, empty)
    unplanned = tmp_path / "unplanned.xml"
    write_scene(unplanned, problem=False)
    assert f"{unplanned}: no planning problem" in _error(capsys, unplanned)
    broken = tmp_path / "broken.xml"
    source = scene[0].read_text()
    broken.write_text(source.replace('<lanelet id="3">', '<lanelet id="3">\n    <successor ref="999"/>', 1))
    assert f'{broken}: <lanelet id="3">: <successor ref="999"> names no lanelet of the file' in _error(capsys, broken)
