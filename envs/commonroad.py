"""Reading CommonRoad scenario files (XML) with commonroad-io: road lanelets, recorded vehicles, the planning problem.

Shared by the converter (``citsim.data.commonroad``) and the closed-loop log
scenes (``envs.logscene``). Road lanelets are all but sidewalks, crosswalks,
bicycle lanes, parking and bus stops; vehicles are the dynamic obstacles
that are road vehicles (cars, trucks, buses, motorcycles, priority vehicles,
taxis) with rectangle shapes, at their rectangle's centre. commonroad-io is
the optional extra ``citsim[real]``.
"""

from __future__ import annotations

import importlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from envs.lanelets import Lanelet, oriented

VEHICLE_TYPES = ("car", "truck", "bus", "motorcycle", "priorityVehicle", "taxi")  # the ObstacleType values kept
NOT_ROADS = ("sidewalk", "crosswalk", "bicycleLane", "parking", "busStop")  # LaneletType values left out
LANELET_REFERENCES = ("predecessor", "successor", "adjacentLeft", "adjacentRight", "lanelet")  # XML tags with ref=
Warn = Callable[[str], None]


class CommonRoadError(ValueError):
    """A CommonRoad file that cannot be read or used; the message names the file and the element."""


def _module(name: str):
    try:
        return importlib.import_module(name)
    except ImportError:
        raise CommonRoadError("reading CommonRoad files needs commonroad-io: pip install 'citsim[real]'") from None


def _check_references(path: Path) -> None:
    """Every lanelet reference (predecessor, successor, adjacent, goal lanelet) names a lanelet of the file."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise CommonRoadError(f"{path}: not a readable CommonRoad scenario (XML: {err})") from None
    if root.tag != "commonRoad":
        raise CommonRoadError(f"{path}: not a CommonRoad scenario (root element <{root.tag}>, expected <commonRoad>)")
    ids = {element.get("id") for element in root.iter("lanelet") if element.get("id") is not None}
    for parent in root.iter():
        for element in parent:
            if element.tag in LANELET_REFERENCES and element.get("ref") is not None and element.get("ref") not in ids:
                owner = f"<{parent.tag} id=\"{parent.get('id')}\">" if parent.get("id") else f"<{parent.tag}>"
                raise CommonRoadError(f"{path}: {owner}: <{element.tag} ref=\"{element.get('ref')}\"> names no "
                                      f"lanelet of the file")


def open_file(path: Path):
    """(scenario, planning problem set) of a CommonRoad XML file."""
    path = Path(path)
    reader = _module("commonroad.common.file_reader")
    _check_references(path)
    try:
        return reader.CommonRoadFileReader(str(path)).open()
    except Exception as err:  # commonroad-io raises many kinds on a malformed file
        raise CommonRoadError(f"{path}: not a readable CommonRoad scenario ({type(err).__name__}: {err})") from None


def road_lanelets(scenario) -> list[Lanelet]:
    """The scenario's lanelets that are road (bounds turned to run the same way)."""
    lanelet_type = _module("commonroad.common.common_lanelet").LaneletType
    not_roads = {lanelet_type(v) for v in NOT_ROADS}
    return [oriented(l.lanelet_id, l.left_vertices, l.right_vertices)
            for l in scenario.lanelet_network.lanelets if not (l.lanelet_type or set()) & not_roads]


@dataclass(frozen=True)
class VehicleRows:
    """Every recorded state of the road vehicles, one row each: obstacle id, time (s), rectangle centre (n, 2),
    orientation (rad, map frame), speed (m/s; NaN where the state has none), length and width (m)."""

    vehicle: np.ndarray
    time: np.ndarray
    xy: np.ndarray
    orientation: np.ndarray
    speed: np.ndarray
    length: np.ndarray
    width: np.ndarray


def vehicle_rows(path: Path, scenario, warn: Warn) -> VehicleRows:
    """The road vehicles' recorded states (initial state and trajectory); others left out with a warning."""
    obstacle_type = _module("commonroad.scenario.obstacle").ObstacleType
    rectangle = _module("commonroad.geometry.obstacle_shapes.rect_obstacle_shape").RectObstacleShape
    kept = {obstacle_type(v) for v in VEHICLE_TYPES}
    columns: dict[str, list] = {k: [] for k in ("vehicle", "time", "xy", "orientation", "speed", "length", "width")}
    left_out = 0
    for obstacle in scenario.dynamic_obstacles:
        if obstacle.obstacle_type not in kept:
            left_out += 1
            continue
        shape = obstacle.obstacle_shape
        if not isinstance(shape, rectangle):
            raise CommonRoadError(f"{path}: obstacle {obstacle.obstacle_id} has a {type(shape).__name__}; citsim "
                                  f"reads vehicles with a rectangle shape")
        states = [obstacle.initial_state]
        if obstacle.prediction is not None:
            states += list(obstacle.prediction.trajectory.state_list)
        heading = np.array([s.orientation for s in states], np.float64)
        # the rectangle's centre lies origin_x_shift behind the state's position
        xy = np.array([s.position for s in states], np.float64) - shape.origin_x_shift * np.stack(
            [np.cos(heading), np.sin(heading)], 1)
        columns["vehicle"] += [obstacle.obstacle_id] * len(states)
        columns["time"] += [s.time_step * scenario.dt for s in states]
        columns["xy"] += list(xy)
        columns["orientation"] += list(heading)
        columns["speed"] += [float(s.velocity) if s.has_value("velocity") else np.nan for s in states]
        columns["length"] += [shape.length] * len(states)
        columns["width"] += [shape.width] * len(states)
    if left_out:
        warn(f"{path}: {left_out} pedestrians, bicycles and other non-vehicle obstacles left out")
    if not columns["vehicle"]:
        raise CommonRoadError(f"{path}: no vehicles among the scenario's dynamic obstacles")
    return VehicleRows(np.array(columns["vehicle"], np.int64), np.array(columns["time"]),
                       np.array(columns["xy"], np.float64).reshape(-1, 2), np.array(columns["orientation"]),
                       np.array(columns["speed"]), np.array(columns["length"]), np.array(columns["width"]))


@dataclass(frozen=True)
class GoalState:
    """One state of a goal region: map-frame polygons (none: anywhere), and time (s), speed and orientation
    intervals (None: any)."""

    polygons: tuple[np.ndarray, ...]
    time_s: tuple[float, float]
    speed: tuple[float, float] | None
    orientation: tuple[float, float] | None


@dataclass(frozen=True)
class Problem:
    """A planning problem: the ego's initial state (map frame) and its goal region's states."""

    id: int
    time_s: float
    xy: np.ndarray
    orientation: float
    speed: float
    goal: tuple[GoalState, ...]


def _interval(value, scale: float = 1.0) -> tuple[float, float]:
    """A commonroad Interval / AngleInterval as (start, end) x ``scale``."""
    return float(value.start) * scale, float(value.end) * scale


def planning_problem(path: Path, scenario, problems) -> Problem:
    """The file's planning problem (the lowest id if it has several)."""
    shapely = _module("shapely")
    if not problems.planning_problem_dict:
        raise CommonRoadError(f"{path}: no planning problem; citsim starts the ego at a planning problem's initial "
                              f"state and ends the episode at its goal region (add a <planningProblem>)")
    pid = min(problems.planning_problem_dict)
    problem = problems.planning_problem_dict[pid]
    start = problem.initial_state
    for name in ("position", "orientation", "velocity"):
        if not start.has_value(name):
            raise CommonRoadError(f"{path}: <planningProblem id=\"{pid}\">: its initial state has no {name}")
    goal = []
    for state in problem.goal.state_list:
        polygons = ()
        if state.has_value("position"):
            polygons = tuple(np.asarray(part.exterior.coords, np.float64)
                             for part in shapely.get_parts(state.position.shapely_object))
        speed = _interval(state.velocity) if state.has_value("velocity") else None
        orientation = _interval(state.orientation) if state.has_value("orientation") else None
        goal.append(GoalState(polygons, _interval(state.time_step, scenario.dt), speed, orientation))
    return Problem(int(pid), start.time_step * scenario.dt, np.asarray(start.position, np.float64),
                   float(start.orientation), float(start.velocity), tuple(goal))
