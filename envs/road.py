"""Road networks for the built-in scenarios, on highway-env's lane primitives.

Every road is straight along x with lane k centred at y = w k (w: the
scenario's lane width, 4 m unless it says otherwise), so a lane
*number* (0 = leftmost main lane) is a plain integer that planners and
predictors share. Ramps and exit lanes get the number of the lane they
join or leave from, one past the last main lane.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from highway_env.road.lane import CircularLane, LineType, SineLane, StraightLane
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.objects import Obstacle

from envs.fast_road import FastRoad
from envs.scenarios import Scenario

LANE_WIDTH = StraightLane.DEFAULT_WIDTH  # 4 m: highway-env's, the default lane width of a scenario

# Merge geometry, as in highway-env's merge-v0: ramp, converging sine, acceleration lane.
MERGE_RAMP_END = 150.0
MERGE_CONVERGE_END = 230.0
MERGE_UPSTREAM = 300.0  # main road starts this far before the ramp, so traffic can arrive
EXIT_START = 400.0
EXIT_END = 500.0


@dataclass
class RoadLayout:
    """A road network plus what the rest of citsim needs to know about it."""

    road: FastRoad
    main_lanes: int
    lane_offsets: dict[tuple[str, str], int] = field(default_factory=dict)  # edge -> lane number of its id 0
    traffic_destination: str = ""
    x_min: float = 0.0
    x_max: float = 1000.0
    merge_lane_end_x: float | None = None  # merge / lane_drop: the ego's lane ends here
    merge_zone_start_x: float = MERGE_CONVERGE_END  # merge / lane_drop: lane changes into the main road from here
    exit_x: tuple[float, float] | None = None  # exit: the exit lane spans these x
    side_lane_centre: Callable[[np.ndarray], np.ndarray] | None = None  # y(x) of the ramp or exit lane
    lane_width: float = LANE_WIDTH  # m, every lane's
    lane_end_clearance_m: float = 0.0  # an ending lane's obstacle reaches this far before its end (half its length)

    def lane_number(self, lane_index) -> int:
        _from, _to, _id = lane_index
        return self.lane_offsets.get((_from, _to), 0) + _id

    def lane_numbers(self, lane_indices) -> np.ndarray:
        return np.array([self.lane_number(li) for li in lane_indices], dtype=np.int8)

    def main_lane_index(self, x: float, lane: int):
        """highway-env lane index of main lane ``lane`` at longitudinal position ``x``."""
        return self.road.network.get_closest_lane_index(np.array([x, lane * self.lane_width]), 0.0)

    def lane_centre_y(self, lane: int, x: np.ndarray) -> np.ndarray:
        """World y of lane number ``lane``'s centre line at world ``x`` (vectorised)."""
        x = np.asarray(x, dtype=np.float64)
        if lane == self.main_lanes and self.side_lane_centre is not None:
            return self.side_lane_centre(x)
        return np.full_like(x, lane * self.lane_width)

    def lane_change_allowed(self, from_lane: int, to_lane: int, x: float) -> bool:
        """Whether a vehicle at ``x`` may move between two adjacent lane numbers (ramps join only in their zone)."""
        if abs(from_lane - to_lane) != 1 or not (self.lane_exists(from_lane, x) and self.lane_exists(to_lane, x)):
            return False
        if max(from_lane, to_lane) < self.main_lanes:
            return True
        if self.merge_lane_end_x is not None:
            return self.merge_zone_start_x <= x < self.merge_lane_end_x
        return self.exit_x is not None and self.exit_x[0] <= x <= self.exit_x[1]

    def lane_exists(self, lane: int, x: float) -> bool:
        """Whether lane number ``lane`` is drivable at ``x`` (used by candidate generation)."""
        if 0 <= lane < self.main_lanes:
            return self.x_min <= x <= self.x_max
        if lane == self.main_lanes and self.merge_lane_end_x is not None:
            return 0.0 <= x < self.merge_lane_end_x  # the ramp (or the ending lane) starts at x = 0
        if lane == self.main_lanes and self.exit_x is not None:
            return self.exit_x[0] <= x
        return False


def _main_line_types(lane: int, lanes: int, right_edge: str = LineType.CONTINUOUS_LINE):
    return [LineType.CONTINUOUS_LINE if lane == 0 else LineType.STRIPED,
            right_edge if lane == lanes - 1 else LineType.NONE]


def build_road(scenario: Scenario, np_random: np.random.RandomState) -> RoadLayout:
    builders = {"merge": _merge_road, "highway": _highway_road, "exit": _exit_road, "lane_drop": _lane_drop_road}
    return builders[scenario.road](scenario, np_random)


def _straight_lanes(net: RoadNetwork, lanes: int, start: float, length: float, width: float,
                    nodes: tuple[str, str]) -> RoadNetwork:
    """``lanes`` parallel straight lanes of ``width`` from x = ``start`` (highway-env's straight network, any width)."""
    for lane in range(lanes):
        net.add_lane(*nodes, StraightLane([start, lane * width], [start + length, lane * width], width=width,
                                          line_types=_main_line_types(lane, lanes), speed_limit=35.0))
    return net


def _highway_road(scenario: Scenario, np_random) -> RoadLayout:
    net = _straight_lanes(RoadNetwork(), scenario.lanes_count, 0.0, scenario.road_length_m, scenario.lane_width_m,
                          ("0", "1"))
    road = FastRoad(network=net, np_random=np_random)
    return RoadLayout(road, scenario.lanes_count, traffic_destination="1",
                      x_min=0.0, x_max=scenario.road_length_m, lane_width=scenario.lane_width_m)


def _merge_road(scenario: Scenario, np_random) -> RoadLayout:
    n, w = scenario.lanes_count, scenario.lane_width_m
    net = RoadNetwork()
    c, s, none = LineType.CONTINUOUS_LINE, LineType.STRIPED, LineType.NONE
    lane_end = scenario.merge_lane_end_m
    sections = [("a", "b", -MERGE_UPSTREAM, MERGE_CONVERGE_END), ("b", "c", MERGE_CONVERGE_END, lane_end),
                ("c", "d", lane_end, scenario.road_length_m)]
    for _from, _to, x0, x1 in sections:
        for lane in range(n):
            right = s if (_from, _to) == ("b", "c") else c
            net.add_lane(_from, _to, StraightLane([x0, lane * w], [x1, lane * w], width=w,
                                                  line_types=_main_line_types(lane, n, right), speed_limit=35.0))
    amplitude = 3.25
    ramp_y = n * w + 2 * amplitude  # 14.5 m for two 4 m lanes, as in highway-env
    ramp = StraightLane([0, ramp_y], [MERGE_RAMP_END, ramp_y], width=w, line_types=[c, c], forbidden=True,
                        speed_limit=35.0)
    converge = SineLane(ramp.position(MERGE_RAMP_END, -amplitude), ramp.position(MERGE_CONVERGE_END, -amplitude),
                        amplitude, 2 * np.pi / (2 * (MERGE_CONVERGE_END - MERGE_RAMP_END)), np.pi / 2, width=w,
                        line_types=[c, c], forbidden=True, speed_limit=35.0)
    start = converge.position(MERGE_CONVERGE_END - MERGE_RAMP_END, 0)
    acceleration = StraightLane(start, [lane_end, start[1]], width=w, line_types=[none, c], forbidden=True,
                                speed_limit=35.0)
    net.add_lane("j", "k", ramp)
    net.add_lane("k", "b", converge)
    net.add_lane("b", "c", acceleration)
    road = FastRoad(network=net, np_random=np_random)
    road.objects.append(Obstacle(road, acceleration.position(acceleration.length, 0)))

    def ramp_centre(x: np.ndarray) -> np.ndarray:
        phase = np.pi * np.clip(x - MERGE_RAMP_END, 0.0, MERGE_CONVERGE_END - MERGE_RAMP_END) / (
            MERGE_CONVERGE_END - MERGE_RAMP_END)
        return ramp_y - amplitude + amplitude * np.cos(phase)

    return RoadLayout(road, n, lane_offsets={("j", "k"): n, ("k", "b"): n}, traffic_destination="d",
                      x_min=-MERGE_UPSTREAM, x_max=scenario.road_length_m,
                      merge_lane_end_x=lane_end, side_lane_centre=ramp_centre, lane_width=w,
                      lane_end_clearance_m=Obstacle.LENGTH / 2)


LANE_DROP_START = 0.0  # lane_drop: the ending lane runs beside the main road from here


def _lane_drop_road(scenario: Scenario, np_random) -> RoadLayout:
    """Main lanes over the whole road, and one more lane to their right that ends (with an obstacle)."""
    n, end, w = scenario.lanes_count, scenario.merge_lane_end_m, scenario.lane_width_m
    c, s = LineType.CONTINUOUS_LINE, LineType.STRIPED
    net = RoadNetwork()
    for _from, _to, x0, x1 in (("a", "b", LANE_DROP_START, end), ("b", "c", end, scenario.road_length_m)):
        for lane in range(n):
            right = s if _from == "a" else c
            net.add_lane(_from, _to, StraightLane([x0, lane * w], [x1, lane * w], width=w,
                                                  line_types=_main_line_types(lane, n, right), speed_limit=35.0))
    ending = StraightLane([LANE_DROP_START, n * w], [end, n * w], width=w, line_types=[LineType.NONE, c],
                          speed_limit=35.0)
    net.add_lane("a", "b", ending)
    road = FastRoad(network=net, np_random=np_random)
    road.objects.append(Obstacle(road, ending.position(ending.length, 0)))
    return RoadLayout(road, n, traffic_destination="c", x_min=LANE_DROP_START,
                      x_max=scenario.road_length_m, merge_lane_end_x=end, merge_zone_start_x=LANE_DROP_START,
                      side_lane_centre=lambda x: np.full_like(np.asarray(x, dtype=np.float64), n * w), lane_width=w,
                      lane_end_clearance_m=Obstacle.LENGTH / 2)


def _exit_road(scenario: Scenario, np_random) -> RoadLayout:
    n, w = scenario.lanes_count, scenario.lane_width_m
    net = _straight_lanes(RoadNetwork(), n, 0.0, EXIT_START, w, ("0", "1"))
    net = _straight_lanes(net, n + 1, EXIT_START, EXIT_END - EXIT_START, w, ("1", "2"))
    net = _straight_lanes(net, n, EXIT_END, scenario.road_length_m - EXIT_END, w, ("2", "3"))
    radius = 150.0
    centre = np.array([EXIT_END, n * w + radius])
    net.add_lane("2", "exit", CircularLane(center=centre, radius=radius, start_phase=3 * np.pi / 2,
                                           end_phase=2 * np.pi, speed_limit=25.0, width=w,
                                           line_types=[LineType.CONTINUOUS_LINE, LineType.CONTINUOUS_LINE]))
    road = FastRoad(network=net, np_random=np_random)

    def exit_centre(x: np.ndarray) -> np.ndarray:
        along = np.clip(x - EXIT_END, 0.0, radius)
        return centre[1] - np.sqrt(radius ** 2 - along ** 2)

    return RoadLayout(road, n, lane_offsets={("2", "exit"): n}, traffic_destination="3",
                      x_min=0.0, x_max=scenario.road_length_m, exit_x=(EXIT_START, EXIT_END),
                      side_lane_centre=exit_centre, lane_width=w)

