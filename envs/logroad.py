"""The road and traffic of a recorded scene (``envs.logscene``) as a highway-env world.

The road: one network edge per road section (``envs.lanelets.road_sections``),
its lanes straight highway-env lanes, numbered 0.. from the left, with the
widths of the map's lanelets, so a lane id is the citsim lane number.
Traffic: ``replay`` plays every recorded vehicle back from its log
(``envs.replay.ReplayTraffic``, interpolated at every simulation tick);
``reactive`` is nuPlan's reactive agents: each vehicle enters at its
logged state when its log starts, then drives by IDM (``LogDriver``) along
the lanes its log drove (at each position along the road, the lane its log
held a little ahead).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle

from envs.fast_road import FastRoad
from envs.lanelets import Sections
from envs.logscene import LogScene
from envs.replay import ReplayTraffic, Tracks
from envs.road import RoadLayout
from envs.scene import FRAME_DT

SPEED_LIMIT_MPS = 35.0  # as the built-in roads'
ENTRY_CLEARANCE_M = 1.0  # a reactive vehicle enters only with this bumper gap to every vehicle in its way


@dataclass
class LogLayout(RoadLayout):
    """A RoadLayout over road sections: lane centres and existence per section, lanes numbered per section."""

    sections: Sections | None = None

    def __post_init__(self):
        s = self.sections
        self._bounds = s.bounds
        self._count = np.array([len(w) for w in s.width])
        lanes = max(self.main_lanes + 1, int(self._count.max()))
        # lanes a section lacks lie where they would: one more lane width right of its last lane
        self._start, self._end = (np.stack([np.concatenate([c, c[-1] + np.arange(1, lanes - len(c) + 1) * w[-1]])
                                            for c, w in zip(centres, s.width)]) for centres in (s.start, s.end))
        self._width = np.stack([np.concatenate([w, np.full(lanes - len(w), w[-1])]) for w in s.width])

    def _section(self, x: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self._bounds, x, side="right") - 1, 0, len(self._count) - 1)

    def lane_centre_y(self, lane: int, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        k = self._section(x)
        a, b = self._bounds[k], self._bounds[k + 1]
        u = np.clip((x - a) / (b - a), 0.0, 1.0)
        lane = min(max(int(lane), 0), self._start.shape[1] - 1)
        return self._start[k, lane] + u * (self._end[k, lane] - self._start[k, lane])

    def lane_exists(self, lane: int, x: float) -> bool:
        return self.x_min <= x <= self.x_max and 0 <= lane < self._count[self._section(np.array(x))]

    def lane_change_allowed(self, from_lane: int, to_lane: int, x: float) -> bool:
        """Adjacent lane numbers that both exist at ``x`` and lie side by side (a ramp still apart is not)."""
        if abs(from_lane - to_lane) != 1 or not (self.lane_exists(from_lane, x) and self.lane_exists(to_lane, x)):
            return False
        gap = abs(float(self.lane_centre_y(to_lane, x) - self.lane_centre_y(from_lane, x)))
        return gap < 1.5 * self.lane_width

    def main_lane_index(self, x: float, lane: int):
        k = int(self._section(np.array(x)))
        return str(k), str(k + 1), min(int(lane), int(self._count[k]) - 1)

    def lanes_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Lane numbers of road positions: the section's lane nearest in half widths (the converter's rule)."""
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        k = self._section(x)
        u = np.clip((x - self._bounds[k]) / (self._bounds[k + 1] - self._bounds[k]), 0.0, 1.0)
        centres = self._start[k] + u[:, None] * (self._end[k] - self._start[k])
        distance = np.abs(centres - y[:, None]) / self._width[k]
        distance[np.arange(centres.shape[1])[None] >= self._count[k][:, None]] = np.inf
        return distance.argmin(axis=1)


def _line_types(lane: int, lanes: int):
    return [LineType.CONTINUOUS_LINE if lane == 0 else LineType.STRIPED,
            LineType.CONTINUOUS_LINE if lane == lanes - 1 else LineType.NONE]


def log_road(scene: LogScene, np_random: np.random.RandomState) -> LogLayout:
    """The scene's road sections as a network of straight lanes; main lanes: the count over most of its length."""
    s = scene.sections
    net = RoadNetwork()
    for k, (a, b) in enumerate(zip(s.bounds[:-1], s.bounds[1:])):
        lanes = len(s.width[k])
        for i in range(lanes):
            net.add_lane(str(k), str(k + 1), StraightLane([a, s.start[k][i]], [b, s.end[k][i]], width=s.width[k][i],
                                                          line_types=_line_types(i, lanes),
                                                          speed_limit=SPEED_LIMIT_MPS))
    counts = np.array([len(w) for w in s.width])
    lengths = np.diff(s.bounds)
    main = int(max(set(counts.tolist()), key=lambda n: (lengths[counts == n].sum(), -n)))
    widths = np.concatenate([w[:main] for w in s.width])
    weights = np.concatenate([np.full(min(main, len(w)), length) for w, length in zip(s.width, lengths)])
    width = float(np.average(widths, weights=weights))
    return LogLayout(FastRoad(network=net, np_random=np_random), main, traffic_destination=str(len(lengths)),
                     x_min=float(s.bounds[0]), x_max=float(s.bounds[-1]), lane_width=width, sections=s)


class LogDriver(IDMVehicle):
    """A recorded vehicle driven by IDM from its logged state, along the lanes its log drove.

    highway-env's IDM, with the standstill gap bumper to bumper (``MIN_GAP_M``, whatever the two
    lengths), a desired speed ``DESIRED_FACTOR`` x its highest logged speed, and its own time
    headway (``TIME_WANTED``): the one at which its logged state when it entered is IDM's
    equilibrium behind its logged leader, within ``HEADWAY_S``, so that a logged platoon does not
    start by braking apart.
    """

    MIN_GAP_M = 2.0
    HEADWAY_S = (0.5, 1.5)  # highway-env's (and nuPlan's) 1.5 s at most
    DESIRED_FACTOR = 1.1
    LANE_PREVIEW_S = 1.5  # it heads for the lane its log held this far ahead, so its lane changes start in time

    def __init__(self, road, tracks: Tracks, row: int, frame: int, route: tuple[np.ndarray, np.ndarray],
                 headway_s: float):
        state = tracks.state_at(row, frame * FRAME_DT)
        super().__init__(road, state[:2].copy(), heading=float(state[4]), speed=float(np.hypot(state[2], state[3])),
                         target_speed=self.DESIRED_FACTOR * float(tracks.target_speed[row]), enable_lane_change=False)
        self.LENGTH, self.WIDTH = (float(v) for v in tracks.sizes[row])
        self.diagonal = float(np.hypot(self.LENGTH, self.WIDTH))
        self.TIME_WANTED = float(np.clip(headway_s, *self.HEADWAY_S))
        self.citsim_id = int(tracks.ids[row])
        self.citsim_behaviour = "log_idm"
        self.route_x, self.route_lane = route

    def desired_gap(self, ego_vehicle, front_vehicle=None, projected: bool = True) -> float:
        """highway-env's desired centre distance, its standstill part ``MIN_GAP_M`` plus the half lengths."""
        standstill = self.MIN_GAP_M + (ego_vehicle.LENGTH + front_vehicle.LENGTH) / 2
        return super().desired_gap(ego_vehicle, front_vehicle, projected) - self.DISTANCE_WANTED + standstill

    def act(self, action=None):
        """Aim for the lane the log held a little ahead (one lane at a time), then IDM."""
        if not self.crashed:
            _from, _to, lane = self.lane_index
            ahead = self.position[0] + self.speed * self.LANE_PREVIEW_S
            k = min(int(np.searchsorted(self.route_x, ahead)), len(self.route_x) - 1)
            wanted = lane + int(np.sign(self.route_lane[k] - lane))
            if 0 <= wanted < len(self.road.network.graph[_from][_to]):
                self.target_lane_index = (_from, _to, wanted)
        super().act()


class LogReactiveTraffic:
    """Recorded vehicles as IDM drivers entering at their logged states; a TrafficWindow stand-in."""

    def __init__(self, tracks: Tracks, layout: LogLayout):
        self.tracks, self.layout = tracks, layout
        self.frame = 0
        self._entry, self._exit = tracks.entry_frames(), tracks.exit_frames()
        self._waiting = np.ones(len(tracks.ids), bool)
        self._routes = [self._route(row) for row in range(len(tracks.ids))]
        self._headways = self._logged_headways()

    def _route(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """(x, lane) of the vehicle's logged states, x made non-decreasing."""
        states = self.tracks.states[row, self.tracks.mask[row]]
        return np.maximum.accumulate(states[:, 0]), self.layout.lanes_at(states[:, 0], states[:, 1])

    def _logged_headways(self) -> np.ndarray:
        """(V,) each vehicle's IDM equilibrium time headway behind its logged leader in its lane when it enters
        (inf: no leader): with no speed difference, IDM neither brakes nor accelerates there."""
        tracks, out = self.tracks, np.full(len(self.tracks.ids), np.inf)
        for row, frame in enumerate(self._entry.tolist()):
            others = np.flatnonzero((self._entry <= frame) & (self._exit >= frame))
            states = np.array([tracks.state_at(r, frame * FRAME_DT) for r in others])
            lanes = self.layout.lanes_at(states[:, 0], states[:, 1])
            me = int(np.flatnonzero(others == row)[0])
            ahead = (lanes == lanes[me]) & (states[:, 0] > states[me, 0])
            if ahead.any():
                leader = int(np.flatnonzero(ahead)[np.argmin(states[ahead, 0])])
                distance = states[leader, 0] - states[me, 0]
                standstill = LogDriver.MIN_GAP_M + (tracks.sizes[others[leader], 0] + tracks.sizes[row, 0]) / 2
                speed = max(float(np.hypot(*states[me, 2:4])), 1.0)
                free = (speed / (LogDriver.DESIRED_FACTOR * max(tracks.target_speed[row], speed))) ** IDMVehicle.DELTA
                out[row] = (distance * np.sqrt(1.0 - free) - standstill) / speed
        return out

    def populate(self, ego_x: float) -> None:
        """Add the vehicles logged at time 0 (``ego_x`` is ignored: the log placed them)."""
        self._enter()

    def maintain(self, ego) -> None:
        """Once per frame: remove vehicles past the road's end; let in those whose log has started."""
        self.frame += 1
        road = self.layout.road
        road.vehicles[:] = [v for v in road.vehicles if not isinstance(v, LogDriver)
                            or v.position[0] - v.LENGTH / 2 <= self.layout.x_max]
        self._enter()

    def _free(self, state: np.ndarray, size: np.ndarray) -> bool:
        """Whether a vehicle of ``size`` at ``state`` overlaps no vehicle on the road (with the entry clearance)."""
        others = self.layout.road.vehicles
        if not others:
            return True
        position = np.array([v.position for v in others])
        half = np.array([[v.LENGTH, v.WIDTH] for v in others]) / 2 + size / 2
        near = np.abs(position - state[:2])
        return not np.any((near[:, 0] < half[:, 0] + ENTRY_CLEARANCE_M) & (near[:, 1] < half[:, 1]))

    def _enter(self) -> None:
        """Vehicles whose log has started and not ended enter at their logged state, once the spot is free."""
        due = np.flatnonzero(self._waiting & (self._entry <= self.frame) & (self._exit >= self.frame))
        for row in due.tolist():
            if self._free(self.tracks.state_at(row, self.frame * FRAME_DT), self.tracks.sizes[row]):
                self.layout.road.vehicles.append(LogDriver(self.layout.road, self.tracks, row, self.frame,
                                                           self._routes[row], float(self._headways[row])))
                self._waiting[row] = False


def log_traffic(kind: str, scene: LogScene, layout: LogLayout):
    """The recorded vehicles replayed from their log, or as reactive IDM drivers from their logged states."""
    if kind == "replay":
        return ReplayTraffic(scene.tracks, layout)
    if kind == "reactive":
        return LogReactiveTraffic(scene.tracks, layout)
    raise ValueError(f"unknown traffic {kind!r}; valid: reactive, replay")
