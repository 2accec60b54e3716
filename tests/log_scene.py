"""A US-101-like recorded scene written as a CommonRoad XML file by commonroad-io itself.

Five lanes 3.6-3.7 m wide on a gentle left curve (radius 1 km at the
reference), each lane two lanelets (the middle lane's cut 10 m off the
others'), turned and moved to arbitrary map coordinates. The recorded
vehicles drive at 0.1 s steps in platoons at 1.2-1.8 s headways, one per
lane speed; one changes lanes, one enters late from behind. The planning
problem's ego starts in a gap of the middle lane; its goal is a polygon
across the road ahead, open from time 0 to the scene's end.
"""

from __future__ import annotations

import numpy as np
import shapely
from commonroad.common.common_lanelet import LaneletType
from commonroad.common.common_scenario import Location
from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
from commonroad.common.util import FileFormat, Interval
from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape
from commonroad.geometry.occupancy.polygon_occupancy import PolygonOccupancy
from commonroad.planning.goal import GoalRegion
from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
from commonroad.prediction.prediction import TrajectoryPrediction
from commonroad.scenario.lanelet import Lanelet
from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
from commonroad.scenario.scenario import Scenario, Tag
from commonroad.scenario.state import CustomState, InitialState, KSState
from commonroad.scenario.trajectory import Trajectory

WIDTHS = (3.7, 3.6, 3.65, 3.6, 3.7)  # lanes 0 (left) .. 4
EDGES = np.concatenate([[0.0], np.cumsum(WIDTHS)])  # lane bounds, m right of the road's left edge
CENTRES = 0.5 * (EDGES[:-1] + EDGES[1:])
RADIUS = 1000.0  # of the reference, the rightmost (outermost, longest) lane's centre
ROAD = (0.0, 400.0)  # s range of the lanelets
CUT = 200.0  # lanelets end and start here (the middle lane 10 m later)
TURN, SHIFT = 0.4, np.array([1234.5, -678.9])  # map frame: the road turned and moved
DT = 0.1
EGO_LANE, EGO_S = 2, 120.0
OBSTACLE_ID = 1000  # obstacle ids share CommonRoad's id space with the lanelets


def to_map(s, y) -> np.ndarray:
    """Map (x, y) of road position s (arc length along the reference) and y (m right of the left edge)."""
    s, y = np.asarray(s, np.float64), np.asarray(y, np.float64)
    theta = s / RADIUS
    r = RADIUS - CENTRES[-1] + y  # the left edge lies CENTRES[-1] inside the reference
    local = np.stack([r * np.sin(theta), RADIUS - r * np.cos(theta)], -1)
    c, s_ = np.cos(TURN), np.sin(TURN)
    return local @ np.array([[c, s_], [-s_, c]]) + SHIFT


def map_motion(s: np.ndarray, y: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map positions, orientations and speeds of a road-frame path sampled at ``dt``."""
    xy = to_map(s, y)
    d = np.gradient(xy, dt, axis=0)
    return xy, np.unwrap(np.arctan2(d[:, 1], d[:, 0])), np.hypot(d[:, 0], d[:, 1])


def vehicles(count: int = 20, duration_s: float = 8.0, seed: int = 0) -> list[dict]:
    """Road-frame paths of the recorded vehicles: id, first step, s (n,), y (n,), length, width."""
    rng = np.random.default_rng(seed)
    lane_speed = np.array([19.0, 17.5, 16.0, 15.0, 14.0]) + rng.uniform(-1, 1, 5)
    steps = int(round(duration_s / DT)) + 1
    out, lane = [], 0
    s_front = np.full(5, 290.0) - rng.uniform(0, 30, 5)
    s_front[1] = min(s_front[1], s_front[0] - 25.0)  # room for lane 0's front vehicle to change into lane 1
    while len(out) < count - 1:
        speed = lane_speed[lane]
        length = 4.5 if rng.random() < 0.85 else 12.0
        s0 = s_front[lane]
        s_front[lane] -= length + 2.0 + speed * rng.uniform(1.2, 1.8)
        if lane == EGO_LANE and abs(s0 - EGO_S) < 30.0:  # the ego's gap
            s_front[lane] = EGO_S - 30.0
            continue
        if s0 > 20.0:
            t = np.arange(steps) * DT
            s = s0 + speed * t
            y = np.full(steps, CENTRES[lane])
            out.append({"id": OBSTACLE_ID + len(out), "first": 0, "s": s, "y": y, "length": length, "width": 1.9})
        lane = (lane + 1) % 5
    changer = out[0]  # lane 0's front vehicle changes to the right at 3-6 s
    t = np.arange(steps) * DT
    u = np.clip((t - 3.0) / 3.0, 0, 1)
    changer["y"] = CENTRES[0] + (CENTRES[1] - CENTRES[0]) * u * u * (3 - 2 * u)
    first = int(round(2.0 / DT))  # enters late, behind everything in the right lane
    s = 5.0 + lane_speed[4] * (np.arange(steps - first) * DT)
    out.append({"id": OBSTACLE_ID + len(out), "first": first, "s": s, "y": np.full(len(s), CENTRES[4]),
                "length": 4.5, "width": 1.9})
    return out


def _lanelets() -> list[Lanelet]:
    lanelets = []
    for k in range(5):
        cut = CUT + (10.0 if k == EGO_LANE else 0.0)
        for piece, (lo, hi) in enumerate(((ROAD[0], cut), (cut, ROAD[1]))):
            s = np.linspace(lo, hi, int(hi - lo) // 5 + 1)
            left, right = to_map(s, np.full_like(s, EDGES[k])), to_map(s, np.full_like(s, EDGES[k + 1]))
            lanelets.append(Lanelet(left, 0.5 * (left + right), right, 1 + 2 * k + piece,
                                    lanelet_type={LaneletType.MAIN_CARRIAGE_WAY}))
    return lanelets


def _obstacle(v: dict, dt: float) -> DynamicObstacle:
    xy, heading, speed = map_motion(v["s"], v["y"], dt)
    shape = RectObstacleShape(length=v["length"], width=v["width"])
    k0 = v["first"]
    initial = InitialState(time_step=k0, position=xy[0], orientation=float(heading[0]), velocity=float(speed[0]),
                           acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)
    states = [KSState(time_step=k0 + i, position=p, orientation=float(h), velocity=float(w), steering_angle=0.0)
              for i, (p, h, w) in enumerate(zip(xy[1:], heading[1:], speed[1:]), start=1)]
    return DynamicObstacle(v["id"], ObstacleType.CAR, shape, initial,
                           TrajectoryPrediction(Trajectory(k0 + 1, states), shape))


def planning_problem(duration_s: float, goal_s: tuple[float, float], ego_speed: float) -> PlanningProblem:
    xy, heading, _ = map_motion(np.array([EGO_S, EGO_S + 0.1]), np.full(2, CENTRES[EGO_LANE]), 0.1)
    initial = InitialState(time_step=0, position=xy[0], orientation=float(heading[0]), velocity=ego_speed,
                           acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)
    s = np.linspace(*goal_s, 5)
    outline = np.concatenate([to_map(s, np.full(5, EDGES[0])), to_map(s[::-1], np.full(5, EDGES[-1]))])
    goal = CustomState(time_step=Interval(0, int(round(duration_s / DT))),
                       position=PolygonOccupancy(shapely.Polygon(outline)))
    return PlanningProblem(1, initial, GoalRegion([goal]))


def write_scene(path, count: int = 20, duration_s: float = 8.0, seed: int = 0, goal_s=(215.0, 235.0),
                ego_speed: float = 16.0, problem: bool = True, obstacles: bool = True):
    """The scene as a CommonRoad XML file; returns the road-frame paths of its vehicles."""
    paths = vehicles(count, duration_s, seed)
    scenario = Scenario(dt=DT)
    scenario.add_objects(_lanelets())
    if obstacles:
        scenario.add_objects([_obstacle(v, DT) for v in paths])
    problems = PlanningProblemSet([planning_problem(duration_s, goal_s, ego_speed)] if problem else None)
    writer = CommonRoadFileWriter(scenario, problems, "citsim tests", "citsim", "citsim US-101-like scene",
                                  tags={Tag.HIGHWAY}, location=Location(), file_format=FileFormat.XML)
    writer.write_to_file(str(path), OverwriteExistingFile.ALWAYS)
    return paths

