"""CommonRoad scenarios (XML): the recorded vehicles of each file on its lanelet network, read with commonroad-io.

Each file is one recording. Its lanelets other than sidewalks, crosswalks,
bicycle lanes, parking and bus stops make the road frame. Every dynamic obstacle that is a road vehicle
(not a pedestrian, bicycle or anything static) is a vehicle: its initial
state and its trajectory's states, at the scenario's time step, are
interpolated onto citsim's 5 Hz grid and put into the lanelet network's road
frame (``citsim.data.roadframe``); its size is its rectangle's. The planning
problem's ego has no recorded trajectory and is not among them.
commonroad-io is the optional extra ``citsim[real]``.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from citsim.data.roadframe import road_tracks
from envs.lanelets import RoadFrame, oriented
from citsim.data.tracks import ConvertError, Tracks, resample_to_5hz

VEHICLE_TYPES = ("car", "truck", "bus", "motorcycle", "priorityVehicle", "taxi")  # the ObstacleType values kept
NOT_ROADS = ("sidewalk", "crosswalk", "bicycleLane", "parking", "busStop")  # LaneletType values left out
Warn = Callable[[str], None]


def _module(name: str):
    try:
        return importlib.import_module(name)
    except ImportError:
        raise ConvertError("reading CommonRoad files needs commonroad-io: pip install 'citsim[real]'") from None


def _open(path: Path):
    reader = _module("commonroad.common.file_reader")
    try:
        return reader.CommonRoadFileReader(str(path)).open()[0]
    except Exception as err:  # commonroad-io raises many kinds on a malformed file
        raise ConvertError(f"{path}: not a readable CommonRoad scenario ({type(err).__name__}: {err})") from None


def _rows(path: Path, scenario, warn: Warn):
    """(vehicle, time s, position (n, 2), length, width) of the road vehicles' recorded states."""
    obstacle_type = _module("commonroad.scenario.obstacle").ObstacleType
    rectangle = _module("commonroad.geometry.obstacle_shapes.rect_obstacle_shape").RectObstacleShape
    kept = {obstacle_type(v) for v in VEHICLE_TYPES}
    vehicle, time, xy, length, width = [], [], [], [], []
    left_out = 0
    for obstacle in scenario.dynamic_obstacles:
        if obstacle.obstacle_type not in kept:
            left_out += 1
            continue
        shape = obstacle.obstacle_shape
        if not isinstance(shape, rectangle):
            raise ConvertError(f"{path}: obstacle {obstacle.obstacle_id} has a {type(shape).__name__}; citsim reads "
                               f"vehicles with a rectangle shape")
        states = [obstacle.initial_state]
        if obstacle.prediction is not None:
            states += list(obstacle.prediction.trajectory.state_list)
        vehicle += [obstacle.obstacle_id] * len(states)
        time += [s.time_step * scenario.dt for s in states]
        # the rectangle's centre lies origin_x_shift behind the state's position
        xy += [np.asarray(s.position, np.float64) - shape.origin_x_shift * np.array(
            [np.cos(s.orientation), np.sin(s.orientation)]) if shape.origin_x_shift else s.position for s in states]
        length += [shape.length] * len(states)
        width += [shape.width] * len(states)
    if left_out:
        warn(f"{path}: {left_out} pedestrians, bicycles and other non-vehicle obstacles left out")
    if not vehicle:
        raise ConvertError(f"{path}: no vehicles among the scenario's dynamic obstacles")
    return (np.array(vehicle, np.int64), np.array(time), np.array(xy, np.float64), np.array(length),
            np.array(width))


def read(path: Path, warn: Warn = lambda message: None) -> Iterator[Tracks]:
    """One CommonRoad scenario as 5 Hz tracks in its lanelet network's road frame."""
    scenario = _open(path)
    lanelet_type = _module("commonroad.common.common_lanelet").LaneletType
    not_roads = {lanelet_type(v) for v in NOT_ROADS}
    lanelets = [oriented(l.lanelet_id, l.left_vertices, l.right_vertices)
                for l in scenario.lanelet_network.lanelets if not (l.lanelet_type or set()) & not_roads]
    frame = RoadFrame(lanelets, str(path))
    vehicle, time, xy, length, width = _rows(path, scenario, warn)
    v, f, values = resample_to_5hz(vehicle, time, np.column_stack([xy, length, width]), scenario.dt)
    yield road_tracks(str(path), frame, 5, v, f, values[:, :2], values[:, 2], values[:, 3], None, warn)
