"""A recorded scene for the closed loop: a CommonRoad file's road, recorded vehicles and planning problem.

Everything is put in the road frame of the file's lanelets (``envs.lanelets``),
the frame the converter writes training data in: x is arc length along the
reference lane, y the offset to its right, headings relative to the
reference's direction (positive to the right). The map's curvature is taken up by the frame;
distances along a lane y metres from the reference are (1 - y / R) of the
map's on a curve of radius R (under 1 % for |y| < 10 m and R > 1 km).
Time 0 is the planning problem's initial time.
"""

from __future__ import annotations

import functools
import hashlib
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs import commonroad
from envs.commonroad import CommonRoadError
from envs.lanelets import STEP_M, RoadFrame, Sections, densified, road_sections
from envs.replay import Tracks



@dataclass(frozen=True)
class RoadGoal:
    """A goal state in the road frame: polygons (n, 2) of (x, y) (none: anywhere), time (s) and speed (m/s)
    intervals, and a map-frame orientation interval (None: any)."""

    polygons: tuple[np.ndarray, ...]
    time_s: tuple[float, float]
    speed: tuple[float, float] | None
    orientation: tuple[float, float] | None


@dataclass(frozen=True)
class LogScene:
    """One CommonRoad file in the road frame (immutable: clones of a World share it)."""

    path: str
    digest: str
    frame: RoadFrame
    sections: Sections
    tracks: Tracks  # the recorded vehicles at the file's time step, from time 0
    ego_state: np.ndarray  # (5,) x, y, vx, vy, heading at time 0
    goal: tuple[RoadGoal, ...]

    def __deepcopy__(self, memo):
        return self

    @property
    def duration_s(self) -> float:
        """Until the goal region's last time."""
        return max(g.time_s[1] for g in self.goal)

    def goal_reached(self, time_s: float, x: float, y: float, speed: float, heading: float) -> bool:
        """Whether an ego in this road-frame state at ``time_s`` is in any state of the goal region."""
        map_heading = float(self.frame.heading(np.array(x))) - heading
        for g in self.goal:
            if not g.time_s[0] - 1e-9 <= time_s <= g.time_s[1] + 1e-9:
                continue
            if g.speed is not None and not g.speed[0] <= speed <= g.speed[1]:
                continue
            if g.orientation is not None and not _in_angle(map_heading, g.orientation):
                continue
            if not g.polygons or any(inside(p, x, y) for p in g.polygons):
                return True
        return False

    def goal_x(self) -> float:
        """The goal region's nearest x (the ego's start x for a goal without a position)."""
        xs = [p[:, 0].min() for g in self.goal for p in g.polygons]
        return float(min(xs)) if xs else float(self.ego_state[0])


def _in_angle(angle: float, interval: tuple[float, float]) -> bool:
    """``angle`` within [start, end] (rad), modulo full turns, as commonroad's AngleInterval."""
    start, end = interval
    return (angle - start) % (2 * np.pi) <= (end - start) + 1e-9


def inside(polygon: np.ndarray, x: float, y: float) -> bool:
    """Whether (x, y) lies inside a closed polygon (n, 2) (even-odd rule)."""
    xs0, ys0, xs1, ys1 = polygon[:-1, 0], polygon[:-1, 1], polygon[1:, 0], polygon[1:, 1]
    crosses = (ys0 > y) != (ys1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = xs0 + (y - ys0) * (xs1 - xs0) / (ys1 - ys0)
    return bool(np.count_nonzero(crosses & (x < at)) % 2)


def _road_states(frame: RoadFrame, xy: np.ndarray, orientation: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """(n, 5) road-frame x, y, vx, vy, heading of map positions, orientations and speeds."""
    s, y = frame.to_road(xy)
    heading = np.angle(np.exp(1j * (frame.heading(s) - orientation)))
    return np.stack([s, y, speed * np.cos(heading), speed * np.sin(heading), heading], 1)


def _tracks(path: Path, frame: RoadFrame, rows: commonroad.VehicleRows, t0: float, dt: float) -> Tracks:
    """The recorded vehicles from time ``t0`` on, one row each, at the file's step ``dt``."""
    missing = np.isnan(rows.speed)
    if missing.any():
        raise CommonRoadError(f"{path}: obstacle {rows.vehicle[missing][0]} has no velocity at time step "
                              f"{round(rows.time[missing][0] / dt)}; citsim replays recorded speeds")
    bad = np.unique(rows.vehicle[rows.vehicle <= 0])
    if bad.size:
        raise CommonRoadError(f"{path}: obstacle id {bad[0]}: citsim needs obstacle ids > 0 (0 is the ego)")
    step = np.round((rows.time - t0) / dt).astype(np.int64)
    keep = step >= 0
    states = _road_states(frame, rows.xy[keep], rows.orientation[keep], rows.speed[keep])
    vehicle, step = rows.vehicle[keep], step[keep]
    if not len(vehicle):
        raise CommonRoadError(f"{path}: no vehicle is recorded at or after the planning problem's initial time")
    ids, row = np.unique(vehicle, return_inverse=True)
    order = np.lexsort((step, row))
    first = order[np.searchsorted(row[order], np.arange(len(ids)))]
    last = order[np.searchsorted(row[order], np.arange(len(ids)), side="right") - 1]
    backwards = ids[states[last, 0] < states[first, 0] - 1.0]
    if backwards.size:
        warnings.warn(f"{path}: {backwards.size} vehicles drive against the road frame's reference lane and are "
                      f"left out (obstacle {backwards[0]}, ...)", stacklevel=3)
    table = np.zeros((len(ids), int(step.max()) + 1, 5))
    mask = np.zeros(table.shape[:2], bool)
    table[row, step], mask[row, step] = states, True
    sizes = np.zeros((len(ids), 2))
    sizes[row] = np.stack([rows.length[keep], rows.width[keep]], 1)
    top_speed = np.zeros(len(ids))
    np.maximum.at(top_speed, row, rows.speed[keep])
    forward = ~np.isin(ids, backwards)
    return Tracks(ids[forward], table[forward], mask[forward], sizes[forward], top_speed[forward], dt=dt)


def _road_goal(frame: RoadFrame, goal: commonroad.GoalState, t0: float) -> RoadGoal:
    polygons = []
    for polygon in goal.polygons:
        s, y = frame.to_road(densified(polygon, STEP_M))
        polygons.append(np.stack([s, y], 1))
    return RoadGoal(tuple(polygons), (goal.time_s[0] - t0, goal.time_s[1] - t0), goal.speed, goal.orientation)


def file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


@functools.lru_cache(maxsize=16)
def _load(path: str, digest: str) -> LogScene:
    source = Path(path)
    if file_digest(source) != digest:
        raise CommonRoadError(f"{path}: the file changed since its scenario was made; load it again")
    scenario, problems = commonroad.open_file(source)
    frame = RoadFrame(commonroad.road_lanelets(scenario), path)
    problem = commonroad.planning_problem(source, scenario, problems)
    rows = commonroad.vehicle_rows(source, scenario, lambda message: warnings.warn(message, stacklevel=2))
    tracks = _tracks(source, frame, rows, problem.time_s, scenario.dt)
    ego = _road_states(frame, problem.xy[None], np.array([problem.orientation]), np.array([problem.speed]))[0]
    goal = tuple(_road_goal(frame, g, problem.time_s) for g in problem.goal)
    scene = LogScene(path, digest, frame, road_sections(frame), tracks, ego, goal)
    if scene.duration_s <= 0:
        raise CommonRoadError(f"{path}: <planningProblem id=\"{problem.id}\">: its goal's time interval ends before "
                              f"its initial state")
    return scene


def load_log_scene(path: str | Path, digest: str | None = None) -> LogScene:
    """The scene of a CommonRoad file, read once per process (``digest``: the file's, checked when given)."""
    path = str(Path(path).resolve())
    if not Path(path).is_file():
        raise CommonRoadError(f"{path}: no such CommonRoad file")
    return _load(path, digest or file_digest(Path(path)))
