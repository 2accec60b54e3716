"""The simulated world: a highway-env road, its traffic, the ego, stepped in 5 Hz frames."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
from highway_env.vehicle.objects import Obstacle

from envs.ego import EGO_ID, ReferenceEgo, TrackingEgo, make_ego
from envs.fast_road import act_roads, step_roads
from envs.logroad import log_road, log_traffic
from envs.logscene import LogScene, load_log_scene
from envs.plan import PLAN_TIMES, Plan
from envs.replay import make_traffic
from envs.road import MERGE_CONVERGE_END, RoadLayout, build_road
from envs.scenarios import LOG_ROAD, Scenario
from envs.scene import FRAME_DT, FRAME_HZ, HistoryBuffer, Scene

OBSTACLE_ID = -1


@dataclass(frozen=True)
class Collision:
    time_s: float
    ids: tuple[int, int]  # the two vehicles; OBSTACLE_ID for a static obstacle


class World:
    """One seeded instance of a scenario. ``step_frame`` advances 0.2 s."""

    def __init__(self, scenario: Scenario, seed: int, ego_kind: str = "tracker", traffic: str = "reactive"):
        self.scenario = scenario
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        # a recorded scene (road "log"): its road, vehicles and goal come from its file; the seed varies nothing
        self.log: LogScene | None = load_log_scene(scenario.log_file, scenario.log_digest) \
            if scenario.road == LOG_ROAD else None
        self.layout: RoadLayout = log_road(self.log, np.random.RandomState(self.seed)) if self.log \
            else build_road(scenario, np.random.RandomState(self.seed))
        self.road = self.layout.road
        self._lanes = self.road.network.lanes_list()
        self.dt = 1.0 / scenario.simulation_hz
        self.ticks_per_frame = scenario.simulation_hz // FRAME_HZ
        self.frame = 0
        self.ego = self._make_ego(ego_kind)
        self.road.vehicles.append(self.ego)
        if isinstance(self.ego, TrackingEgo):
            self.ego.follow(self.lane_keep_plan())
        self.traffic = log_traffic(traffic, self.log, self.layout) if self.log \
            else make_traffic(traffic, scenario, self.seed, self.layout, self.rng)
        self.traffic.populate(self.ego.position[0])
        self.collisions: list[Collision] = []
        self.history = HistoryBuffer()
        self._record()

    @property
    def time_s(self) -> float:
        return self.frame * FRAME_DT

    def _make_ego(self, kind: str):
        s, layout, rng = self.scenario, self.layout, self.rng
        network = self.road.network
        if self.log is not None:  # the planning problem's initial state
            state = self.log.ego_state
            ego = make_ego(kind, self.road, state[:2].copy(), float(state[4]), s.ego_start_speed_mps, self.dt)
            ego.target_speed = s.ego_target_speed_mps
            return ego
        if s.road == "merge":
            lane_index = ("j", "k", 0)
            lane = network.get_lane(lane_index)
            position = lane.position(rng.uniform(20.0, 50.0), 0.0)
        elif s.road == "lane_drop":  # in the ending lane, well before its end
            lane_index = ("a", "b", layout.main_lanes)
            lane = network.get_lane(lane_index)
            position = lane.position(rng.uniform(100.0, 130.0), 0.0)
        else:
            x = rng.uniform(*s.ego_start_x_m) if s.road == "exit" else 300.0
            lane_number = s.ego_start_lane if s.road == "exit" else int(rng.integers(s.lanes_count))
            lane_index = layout.main_lane_index(x, lane_number)
            lane = network.get_lane(lane_index)
            position = lane.position(lane.local_coordinates(np.array([x, 0.0]))[0], 0.0)
        ego = make_ego(kind, self.road, position, lane.heading_at(lane.local_coordinates(position)[0]),
                       s.ego_start_speed_mps, self.dt)
        ego.target_speed = s.ego_target_speed_mps
        if isinstance(ego, ReferenceEgo):
            ego.route = self._reference_route(lane_index)
        return ego

    def _reference_route(self, start):
        """A route whose lane ids make MOBIL head for the goal lane (merge into / exit from traffic)."""
        n = self.layout.main_lanes
        if self.scenario.road == "merge":
            return [start, ("k", "b", 0), ("b", "c", n - 1), ("c", "d", n - 1)]
        if self.scenario.road == "lane_drop":
            return [("a", "b", n - 1), ("b", "c", n - 1)]
        if self.scenario.road == "exit":
            return [("0", "1", n - 1), ("1", "2", n), ("2", "exit", 0)]
        return None

    def lane_keep_plan(self, speed: float | None = None) -> Plan:
        """A rough plan along the centre of the ego's lane at ``speed`` (default: its current speed)."""
        speed = self.ego.speed if speed is None else speed
        xs = self.ego.position[0] + speed * PLAN_TIMES
        return Plan(np.stack([xs, self.layout.lane_centre_y(self.ego_lane, xs)], axis=1), PLAN_TIMES, label="keep")

    # --- stepping -----------------------------------------------------------------------------
    def step_frame(self) -> list[Collision]:
        """Advance one 5 Hz frame; returns the collisions that happened in it."""
        return step_frames([self])[0]

    def _begin_frame(self) -> None:
        if isinstance(self.ego, TrackingEgo) and self.ego.plan_expired:
            self.ego.follow(self.lane_keep_plan())  # with no fresh plan, keep the lane

    def _end_frame(self, new: list[Collision]) -> None:
        self.traffic.maintain(self.ego)
        self.frame += 1
        self.collisions.extend(new)
        self._record()

    def _pair_collisions(self, newly) -> list[Collision]:
        """Pair each newly crashed vehicle with what it hit: the nearest newly crashed vehicle, unless an
        obstacle is nearer; alone, the nearer of the nearest obstacle and the nearest wreck (a vehicle
        crashed before, which it ran into)."""
        out, seen = [], set()
        obstacles = [o for o in self.road.objects if isinstance(o, Obstacle)]
        fresh = {id(v) for v in newly}
        wrecks = [o for o in self.road.vehicles if o.crashed and id(o) not in fresh]
        for v in newly:
            if id(v) in seen:
                continue

            def distance(o) -> float:
                return float(np.linalg.norm(o.position - v.position))

            others = [o for o in newly if o is not v and id(o) not in seen]
            near_obstacle = min(map(distance, obstacles), default=np.inf)
            partner = min(others, key=distance, default=None)
            if partner is not None and distance(partner) <= near_obstacle:
                seen.update({id(v), id(partner)})
                out.append(Collision(self.time_s + FRAME_DT, (v.citsim_id, partner.citsim_id)))
                continue
            seen.add(id(v))
            wreck = min(wrecks, key=distance, default=None)
            hit = wreck.citsim_id if wreck is not None and distance(wreck) < near_obstacle else OBSTACLE_ID
            out.append(Collision(self.time_s + FRAME_DT, (v.citsim_id, hit)))
        return out

    def _record(self) -> None:
        vehicles = self.road.vehicles
        ids = np.array([v.citsim_id for v in vehicles], dtype=np.int64)
        states = np.array([[v.position[0], v.position[1], v.speed * np.cos(v.heading), v.speed * np.sin(v.heading),
                            v.heading] for v in vehicles], dtype=np.float64)
        lanes = self.layout.lane_numbers([v.lane_index for v in vehicles])
        if self.history is not None:
            self.history.record(ids, states, lanes, np.array([[v.LENGTH, v.WIDTH] for v in vehicles], np.float32))
        self._current = (ids, states, lanes)

    # --- views --------------------------------------------------------------------------------
    def scene(self) -> Scene:
        """The current Scene: the ego first, then the others by distance."""
        ids, states, _ = self._current
        distance = np.hypot(*(states[:, :2] - self.ego.position).T)
        distance[ids == EGO_ID] = -1.0
        order = np.argsort(distance, kind="stable")
        return self.history.scene(self.time_s, ids[order])

    def vehicle_states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Current (ids, world states (N, 5), lane numbers) of every simulated vehicle, ego included."""
        return self._current

    @property
    def ego_lane(self) -> int:
        return self.layout.lane_number(self.ego.lane_index)

    def ego_on_road(self) -> bool:
        """Whether the ego's centre lies on any lane (highway-env's ``on_road`` checks only the closest one)."""
        position = self.ego.position
        return any(lane.on_lane(position) for lane in self._lanes)

    def merged(self) -> bool:
        """merge / lane_drop: the ego has left the ramp (or the ending lane) for a main lane."""
        return self.ego_lane < self.layout.main_lanes and self.ego.position[0] > self.layout.merge_zone_start_x - 10.0

    def goal_reached(self) -> bool:
        """log: the ego is in the planning problem's goal region (position, time, speed, orientation)."""
        ego = self.ego
        return self.log.goal_reached(self.time_s, float(ego.position[0]), float(ego.position[1]), float(ego.speed),
                                     float(ego.heading))

    def exited(self) -> bool:
        """exit: the ego is in the exit lane or on the exit ramp."""
        return self.ego.lane_index[:2] == ("2", "exit") or (
            self.ego_lane == self.layout.main_lanes and abs(self.ego.position[1] - self.ego_lane * self.layout.lane_width) < 1.0)

    def clone(self, history: bool = True) -> World:
        """An independent copy (about a millisecond): for counterfactual branches and the oracle.

        The lane network, fixed once built, is shared rather than copied; its lanes too (``_lanes``).
        ``history=False``: a copy that keeps no history (``history`` None, so no ``scene()``), for a
        rollout that reads only ``vehicle_states``.
        """
        network = self.road.network
        memo = {id(network): network, id(self._lanes): self._lanes}
        memo.update((id(lane), lane) for lane in self._lanes)
        if not history:
            memo[id(self.history)] = None
        return copy.deepcopy(self, memo)


def step_frames(worlds: list[World]) -> list[list[Collision]]:
    """Advance independent worlds (e.g. an episode's clones) one 5 Hz frame each, their vehicles decided and
    moved together (``envs.fast_road.act_roads`` / ``step_roads``): each ends as its own ``step_frame`` would
    leave it. Returns each world's collisions of the frame."""
    if len({(w.dt, w.ticks_per_frame) for w in worlds}) > 1:
        raise ValueError("step_frames: the worlds must share one simulation rate")
    roads = [w.road for w in worlds]
    new: list[list[Collision]] = [[] for _ in worlds]
    for world in worlds:
        world._begin_frame()
    for _ in range(worlds[0].ticks_per_frame if worlds else 0):
        crashed_before = [{id(v) for v in road.vehicles if v.crashed} for road in roads]
        act_roads(roads)
        step_roads(roads, worlds[0].dt)
        for world, before, collisions in zip(worlds, crashed_before, new):
            newly = [v for v in world.road.vehicles if v.crashed and id(v) not in before]
            collisions.extend(world._pair_collisions(newly))
    for world, collisions in zip(worlds, new):
        world._end_frame(collisions)
    return new
