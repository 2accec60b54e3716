"""highway-env's Road with its per-vehicle Python loops done as array operations, for one road or many.

Every tick, each driver asks for its leader and follower on one or more
lanes (``neighbour_vehicles``), decides, moves, looks up its closest lane,
and ``step`` tests every pair of vehicles (and every vehicle with every
object) for a collision. highway-env does all of it vehicle by vehicle in
Python. Here ``act_roads`` and ``step_roads`` do a tick of several
independent roads at once (the oracle's rollouts of all candidates; a world
alone is a list of one): each lane's neighbour table of every vehicle of
every road (``neighbour_table``), the ``BatchedDriver`` families' decisions
and bicycle-model moves as arrays (``move``), every vehicle's closest lane
(``FastRoadNetwork.closest_lanes``: highway-env's own measure only where
another lane comes within a hair of the closest), and the exact collision
test only where highway-env's distance pre-check and the edge normals
(``separated``) leave a doubt. The rules and the arithmetic are
highway-env's (the same lane membership, tie-breaking, pairs in the same
order, the same floating-point operations), so the simulated traffic is
unchanged bit for bit; the oracle's rollouts and data collection get faster.
"""

from __future__ import annotations

import copy

import numpy as np
from highway_env.road.lane import CircularLane, SineLane, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark

ON_LANE_MARGIN_M = 1.0  # highway-env's margin for "on the lane" in its neighbour search
SEPARATION_MARGIN_M = 1e-6  # far above the rounding of a projection, so only sure gaps skip the exact test
PRECHECK_MARGIN_M = 1e-6  # added to highway-env's collision distance pre-check: only sure misses skip the exact test
SHORTLIST_MARGIN = 1e-6  # lanes this close to the closest are measured again by highway-env's own code
LANE_END_MARGIN_M = 1e-6  # drivers this close to where their lane ends are measured again by highway-env's own code


VECTORISED_LANES = (StraightLane, CircularLane)  # constant width; other lane kinds take highway-env's loop


def lane_coordinates(lane, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(longitudinal, lateral) coordinates of world positions (N, 2) on a straight, sine or circular lane."""
    if isinstance(lane, StraightLane):  # SineLane is one too, with a sinusoidal lateral offset
        delta = positions - lane.start
        longitudinal = delta[:, 0] * lane.direction[0] + delta[:, 1] * lane.direction[1]
        lateral = delta[:, 0] * lane.direction_lateral[0] + delta[:, 1] * lane.direction_lateral[1]
        if isinstance(lane, SineLane):
            lateral = lateral - lane.amplitude * np.sin(lane.pulsation * longitudinal + lane.phase)
        return longitudinal, lateral
    delta = positions - lane.center
    phi = np.arctan2(delta[:, 1], delta[:, 0])
    phi = lane.start_phase + (phi - lane.start_phase + np.pi) % (2 * np.pi) - np.pi
    radius = np.hypot(delta[:, 0], delta[:, 1])
    return lane.direction * (phi - lane.start_phase) * lane.radius, lane.direction * (lane.radius - radius)


def separated(position: np.ndarray, heading: np.ndarray, half_size: np.ndarray, displacement: np.ndarray,
              i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Pairs (i, j) whose rectangles an edge normal of theirs separates, even with i moved by its relative
    displacement: highway-env's exact test (``are_polygons_intersecting``) finds them neither intersecting
    nor about to, so testing them changes nothing.

    ``position`` (N, 2), ``heading`` (N,), ``half_size`` (N, 2) half length and width, ``displacement``
    (N, 2) each vehicle's velocity x dt.
    """
    (li, wi), (lj, wj) = half_size[i].T, half_size[j].T
    c, s = np.abs(np.cos(heading[j] - heading[i])), np.abs(np.sin(heading[j] - heading[i]))
    axes = np.stack([np.cos(heading), np.sin(heading), -np.sin(heading), np.cos(heading)], axis=1).reshape(-1, 2, 2)
    normals = np.concatenate([axes[i], axes[j]], axis=1)  # (M, 4, 2): i's along and across, j's along and across
    extent = np.stack([li + c * lj + s * wj, wi + s * lj + c * wj, c * li + s * wi + lj, s * li + c * wi + wj], 1)
    centre = np.einsum("mad,md->ma", normals, position[j] - position[i])
    sweep = np.einsum("mad,md->ma", normals, displacement[i] - displacement[j])
    gap = np.maximum(centre - np.maximum(sweep, 0.0), np.minimum(sweep, 0.0) - centre) - extent
    return gap.max(axis=1) > SEPARATION_MARGIN_M


def blocks(sizes) -> tuple[np.ndarray, np.ndarray]:
    """For consecutive groups of ``sizes`` (R,): each one's members' indexes (R, m), padded with 0 up to the
    largest group's m, and which entries are real (R, m)."""
    sizes = np.asarray(sizes, dtype=np.int64)
    width = np.arange(sizes.max(initial=0))
    real = width[None, :] < sizes[:, None]
    return np.where(real, (np.cumsum(sizes) - sizes)[:, None] + width[None, :], 0), real


class LaneCoordinates:
    """highway-env's ``lane.local_coordinates(vehicle.position)`` of (lane, vehicle) pairs, each made once while
    the roads decide (nothing moves meanwhile). On a straight lane, all of a lane's vehicles at once: ``np.vecdot`` takes each row's dot product with
    numpy's own dot routine, the one highway-env's ``np.dot`` calls, so every value is the same float; on other
    lanes, highway-env's own call."""

    def __init__(self):
        self._known: dict[tuple[int, int], tuple[float, float]] = {}

    def of(self, lanes: list, vehicles: list) -> tuple[np.ndarray, np.ndarray]:
        """(longitudinal, lateral), each (N,), of ``vehicles[i]`` on ``lanes[i]``."""
        known, missing = self._known, {}
        keys = [(id(lane), id(vehicle)) for lane, vehicle in zip(lanes, vehicles)]
        for key, lane, vehicle in zip(keys, lanes, vehicles):
            if key not in known:
                missing.setdefault(key[0], (lane, {}))[1][key[1]] = vehicle
        for lane, group in missing.values():
            if type(lane) is StraightLane:
                delta = np.array([v.position for v in group.values()], dtype=np.float64) - lane.start
                known.update(zip(((id(lane), key) for key in group), zip(
                    np.vecdot(delta, lane.direction).tolist(), np.vecdot(delta, lane.direction_lateral).tolist())))
            else:
                known.update(((id(lane), key), lane.local_coordinates(v.position)) for key, v in group.items())
        return np.array([known[key] for key in keys], dtype=np.float64).reshape(-1, 2).T

    def longitudinal(self, lane, vehicle) -> float:
        """One vehicle's longitudinal coordinate on one lane."""
        key = (id(lane), id(vehicle))
        if key not in self._known:
            self._known[key] = lane.local_coordinates(vehicle.position)
        return self._known[key][0]

    def distances(self, drivers: list, others: list) -> np.ndarray:
        """``Vehicle.lane_distance_to``: each other's longitudinal coordinate on its driver's lane less the driver's."""
        lanes = [driver.lane for driver in drivers]
        return self.of(lanes, others)[0] - self.of(lanes, drivers)[0]


def tick_coordinates(drivers: list) -> LaneCoordinates:
    """The ``LaneCoordinates`` shared by all the roads deciding now (``act_roads``), else a set of its own."""
    shared = drivers[0].road._coordinates if drivers else None
    return LaneCoordinates() if shared is None else shared


def neighbour_table(lane, positions: np.ndarray, groups: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(2, N) for each of N entities at ``positions`` (N, 2), in consecutive groups (its road's; ``groups``:
    their ``blocks``): the index of the nearest other entity of its group on ``lane`` ahead of it (on a tie the
    last; -1 if none) and behind it (on a tie the first): highway-env's ``Road.neighbour_vehicles`` for all of
    them at once, in its loop order."""
    s, lateral = lane_coordinates(lane, positions)
    on_lane = ((np.abs(lateral) <= lane.width / 2 + ON_LANE_MARGIN_M)
               & (s >= -lane.VEHICLE_LENGTH) & (s < lane.length + lane.VEHICLE_LENGTH))
    index, real = groups
    s, on_lane = s[index], on_lane[index] & real  # (R, m): each group's own block
    m = index.shape[1]
    other = on_lane[:, None, :] & ~np.eye(m, dtype=bool)  # row asks, column answers
    ahead = other & (s[:, None, :] >= s[:, :, None])
    behind = other & (s[:, None, :] < s[:, :, None])
    front = m - 1 - np.argmin(np.where(ahead, s[:, None, :], np.inf)[:, :, ::-1], axis=2)
    rear = np.argmax(np.where(behind, s[:, None, :], -np.inf), axis=2)
    road = np.arange(len(index))[:, None]
    front = np.where(ahead.any(axis=2), index[road, front], -1)
    rear = np.where(behind.any(axis=2), index[road, rear], -1)
    return np.stack([front[real], rear[real]])


def lane_distances(lane, positions: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """``lane.distance_with_heading`` (highway-env's closest-lane measure) of N poses at once, to within rounding:
    positions (N, 2), headings (N,)."""
    s, lateral = lane_coordinates(lane, positions)
    if isinstance(lane, SineLane):
        along = lane.heading + np.arctan(lane.amplitude * lane.pulsation * np.cos(lane.pulsation * s + lane.phase))
    elif isinstance(lane, StraightLane):
        along = lane.heading
    else:
        along = lane.direction * s / lane.radius + lane.start_phase + np.pi / 2 * lane.direction
    angle = (headings - along + np.pi) % (2 * np.pi) - np.pi
    return np.abs(lateral) + np.maximum(s - lane.length, 0.0) + np.maximum(-s, 0.0) + np.abs(angle)


class StraightLanes:
    """Several plain straight lanes, measured together: ``lane_distances`` of each, element by element the same
    arithmetic, as one (lanes, N) array."""

    def __init__(self, lanes: list[StraightLane]):
        self.start = np.array([lane.start for lane in lanes], dtype=np.float64).reshape(-1, 1, 2)
        self.direction = np.array([lane.direction for lane in lanes], dtype=np.float64).reshape(-1, 2, 1)
        self.across = np.array([lane.direction_lateral for lane in lanes], dtype=np.float64).reshape(-1, 2, 1)
        self.length = np.array([lane.length for lane in lanes], dtype=np.float64)[:, None]
        self.heading = np.array([lane.heading for lane in lanes], dtype=np.float64)[:, None]

    def distances(self, positions: np.ndarray, headings: np.ndarray) -> np.ndarray:
        delta = positions[None] - self.start  # (lanes, N, 2)
        s = delta[..., 0] * self.direction[:, 0] + delta[..., 1] * self.direction[:, 1]
        lateral = delta[..., 0] * self.across[:, 0] + delta[..., 1] * self.across[:, 1]
        angle = (headings[None] - self.heading + np.pi) % (2 * np.pi) - np.pi
        return np.abs(lateral) + np.maximum(s - self.length, 0.0) + np.maximum(-s, 0.0) + np.abs(angle)


class FastRoadNetwork(RoadNetwork):
    """A ``RoadNetwork`` whose closest-lane search measures the lanes in plain float arithmetic."""

    # (lane indexes in highway-env's search order, lanes, whether all are VECTORISED_LANES, the rows of the
    # plain straight ones, their StraightLanes, the other rows)
    _lanes = None

    @classmethod
    def sharing(cls, network: RoadNetwork) -> FastRoadNetwork:
        """A FastRoadNetwork on the same lane graph (lanes are fixed once a road is built)."""
        fast = cls()
        fast.graph, fast.reversed_lane_indices = network.graph, network.reversed_lane_indices
        return fast

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None):
        if heading is None:
            return super().get_closest_lane_index(position, heading)
        return self.closest_lanes(np.asarray(position, dtype=np.float64)[None], np.array([heading], np.float64))[0]

    def closest_lanes(self, positions: np.ndarray, headings: np.ndarray) -> list:
        """highway-env's ``get_closest_lane_index`` for N poses, positions (N, 2) and headings (N,)."""
        indexes, _, vectorised, *_ = self.lane_table()
        if not vectorised:
            return [super(FastRoadNetwork, self).get_closest_lane_index(p, h) for p, h in zip(positions, headings)]
        return [indexes[i] for i in self.closest_rows(positions, headings).tolist()]

    def lane_table(self) -> tuple:
        """``_lanes``, made on first use."""
        if self._lanes is None:
            indexes = [(a, b, i) for a, to in self.graph.items() for b, lanes in to.items() for i in range(len(lanes))]
            lanes = [self.get_lane(index) for index in indexes]
            straight = [row for row, lane in enumerate(lanes) if type(lane) is StraightLane]
            self._lanes = (indexes, lanes, all(isinstance(lane, VECTORISED_LANES) for lane in lanes), straight,
                           StraightLanes([lanes[row] for row in straight]),
                           [row for row in range(len(lanes)) if row not in straight])
        return self._lanes

    def closest_rows(self, positions: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """The closest lanes' rows in ``lane_table`` (all VECTORISED_LANES): every lane measured at once
        (``lane_distances``, the plain straight ones together); where another lane comes within a hair of the
        closest, highway-env's own measure decides, with its tie-breaking (the first closest)."""
        _, lanes, _, straight, together, others = self.lane_table()
        distances = np.empty((len(lanes), len(positions)))  # (lanes, N)
        distances[straight] = together.distances(positions, headings)
        for row in others:
            distances[row] = lane_distances(lanes[row], positions, headings)
        closest = np.argmin(distances, axis=0)
        near = distances <= distances.min(axis=0) + SHORTLIST_MARGIN
        for n in np.flatnonzero(near.sum(axis=0) > 1):
            shortlist = np.flatnonzero(near[:, n])
            exact = [lanes[i].distance_with_heading(positions[n], headings[n]) for i in shortlist]
            closest[n] = shortlist[int(np.argmin(exact))]
        return closest


class FastRoad(Road):
    """A ``Road`` whose neighbour search, collision pre-check and closest-lane search are faster."""

    def __init__(self, network: RoadNetwork | None = None, **kwargs):
        super().__init__(network=FastRoadNetwork.sharing(network or RoadNetwork()), **kwargs)

    _snapshot = None  # while the drivers decide (``act_roads``): its roads' ``snapshot``, shared by every search
    _past_end = None  # meanwhile, too: ``past_lane_ends`` of all the roads' drivers ...
    _coordinates = None  # ... and the ``LaneCoordinates`` all their drivers share

    def act(self) -> None:
        act_roads([self])

    def neighbour_vehicles(self, vehicle, lane_index=None):
        """The vehicles just ahead of and behind ``vehicle`` on ``lane_index`` (default: its own lane)."""
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        if self.neighbour_vehicles_connected_lanes or not isinstance(lane, VECTORISED_LANES):
            return super().neighbour_vehicles(vehicle, lane_index)
        entities, positions, groups, index, tables = self._snapshot or snapshot([self])
        if id(vehicle) not in index:  # not on the road: highway-env's own search
            return super().neighbour_vehicles(vehicle, lane_index)
        if id(lane) not in tables:
            tables[id(lane)] = [[entities[k] if k >= 0 else None for k in row]
                                for row in neighbour_table(lane, positions, groups).tolist()]
        fronts, rears = tables[id(lane)]
        return fronts[index[id(vehicle)]], rears[index[id(vehicle)]]

    def step(self, dt: float) -> None:
        step_roads([self], dt)


IMMUTABLE = frozenset({bool, int, float, str, type(None), np.float64, np.bool_, np.int64})


def copy_vehicle(vehicle, memo: dict):
    """``copy.deepcopy``'s copy of a vehicle, its immutable scalar attributes shared rather than copied one by one
    (the oracle clones every vehicle once per candidate and cycle)."""
    twin = object.__new__(type(vehicle))
    memo[id(vehicle)] = twin
    twin.__dict__.update({name: value if type(value) in IMMUTABLE else copy.deepcopy(value, memo)
                          for name, value in vehicle.__dict__.items()})
    return twin


class BatchedDriver:
    """A vehicle whose decisions and moves are made for many vehicles at once, on one road or several.

    Deciding (``act_roads``): ``prepare`` does the part that must run in the road's order (it may change what
    later drivers read, such as a target lane) and says whether the driver decides this tick; ``act_batch`` (a
    staticmethod, one function for a whole family of classes) then sets the action of each of those, reading
    no other's action. Moving: its ``step`` is ``before_move`` and then highway-env's ``Vehicle.step``, which
    ``step_roads`` does for all such vehicles at once (``move``).
    """

    def prepare(self) -> bool:
        raise NotImplementedError

    def __deepcopy__(self, memo: dict):
        return copy_vehicle(self, memo)

    @staticmethod
    def act_batch(drivers: list) -> None:
        raise NotImplementedError

    def before_move(self, dt: float) -> None:
        """The vehicle's own part of a step, before it moves."""

    def lane_distance_to(self, other, lane=None) -> float:
        """highway-env's ``lane_distance_to``, its lane coordinates shared by every driver while the roads decide."""
        coordinates = self.road._coordinates
        if coordinates is None or not other:
            return super().lane_distance_to(other, lane)
        lane = lane or self.lane
        return coordinates.longitudinal(lane, other) - coordinates.longitudinal(lane, self)

    def follow_road(self) -> None:
        """highway-env's ``follow_road``, its lane-end test read from ``past_lane_ends`` while the roads decide."""
        past = self.road._past_end
        if past is None:
            super().follow_road()
        elif id(self) in past:
            self.target_lane_index = self.road.network.next_lane(self.target_lane_index, route=self.route,
                                                                 position=self.position, np_random=self.road.np_random)

    def step(self, dt: float) -> None:
        self.before_move(dt)
        Vehicle.step(self, dt)


def move(vehicles: list, dt: float) -> None:
    """highway-env's ``Vehicle.step`` for many vehicles, its bicycle model as arrays: the same arithmetic, so
    the same states; their lanes are left to the caller (``on_state_update`` is not run)."""
    for vehicle in vehicles:
        vehicle.clip_actions()
    steering = np.array([v.action["steering"] for v in vehicles], dtype=np.float64)
    speed, heading, length = np.array([(v.speed, v.heading, v.LENGTH) for v in vehicles],
                                      dtype=np.float64).reshape(-1, 3).T
    beta = np.arctan(1 / 2 * np.tan(steering))
    displacement = speed[:, None] * np.stack([np.cos(heading + beta), np.sin(heading + beta)], axis=1) * dt
    turn = speed * np.sin(beta) / (length / 2) * dt
    for vehicle, shift, rotation in zip(vehicles, displacement, turn):
        vehicle.position += shift
        if vehicle.impact is not None:
            vehicle.position += vehicle.impact
            vehicle.crashed = True
            vehicle.impact = None
        vehicle.heading += rotation
        vehicle.speed += vehicle.action["acceleration"] * dt


def snapshot(roads: list[FastRoad]) -> tuple[list, np.ndarray, tuple[np.ndarray, np.ndarray], dict, dict]:
    """What a neighbour search on these roads considers: their vehicles and objects (no landmarks), road by
    road, the positions (N, 2), the ``blocks`` of each road's, each one's index by ``id``, and a cache of each
    lane's (fronts, rears) of them all (``neighbour_table``, by the lane's ``id``)."""
    per_road = [[v for v in road.vehicles + road.objects if not isinstance(v, Landmark)] for road in roads]
    entities = [v for group in per_road for v in group]
    positions = np.array([v.position for v in entities], dtype=np.float64).reshape(-1, 2)
    return entities, positions, blocks([len(g) for g in per_road]), {id(v): i for i, v in enumerate(entities)}, {}


def past_lane_ends(drivers: list) -> set[int]:
    """The ``id``s of the drivers past the end of their target lane (highway-env's ``lane.after_end(position)``,
    which ``follow_road`` asks), measured at once per lane; within a hair of the end, by highway-env's own code.
    Nothing moves and no driver changes another's target lane while the roads decide, so each answer holds
    until the driver's own ``follow_road``."""
    by_lane: dict = {}
    for driver in drivers:
        network = driver.road.network
        by_lane.setdefault((id(network), driver.target_lane_index), (network, []))[1].append(driver)
    past = set()
    for (_, index), (network, group) in by_lane.items():
        lane = network.get_lane(index)
        if not isinstance(lane, VECTORISED_LANES):
            past.update(id(d) for d in group if lane.after_end(d.position))
            continue
        s, _ = lane_coordinates(lane, np.array([d.position for d in group], dtype=np.float64).reshape(-1, 2))
        beyond = s - (lane.length - lane.VEHICLE_LENGTH / 2)
        past.update(id(group[i]) for i in np.flatnonzero(beyond > LANE_END_MARGIN_M))
        past.update(id(group[i]) for i in np.flatnonzero(np.abs(beyond) <= LANE_END_MARGIN_M)
                    if lane.after_end(group[i].position))
    return past


def act_roads(roads: list[FastRoad]) -> None:
    """Every vehicle of several independent roads decides (highway-env's ``Road.act`` for each), the
    ``BatchedDriver`` families in one batch each; nothing moves meanwhile, so all neighbour searches share
    one snapshot of all the roads (each lane's neighbours of every road found at once)."""
    batches: dict = {}
    shared = snapshot(roads)
    past = past_lane_ends([v for road in roads for v in road.vehicles if isinstance(v, BatchedDriver)])
    coordinates = LaneCoordinates()
    for road in roads:
        road._snapshot, road._past_end, road._coordinates = shared, past, coordinates
    try:
        for road in roads:
            for vehicle in road.vehicles:
                if not isinstance(vehicle, BatchedDriver):
                    vehicle.act()
                elif vehicle.prepare():
                    batches.setdefault(type(vehicle).act_batch, []).append(vehicle)
        for act_batch, drivers in batches.items():
            act_batch(drivers)
    finally:
        for road in roads:
            road._snapshot = road._past_end = road._coordinates = None


def step_roads(roads: list[FastRoad], dt: float) -> None:
    """highway-env's ``Road.step`` for several independent roads: every vehicle moves (its own ``step``; the
    ``BatchedDriver`` ones all at once), then
    the closest lanes of all are searched at once (``FastRoadNetwork.closest_lanes``), then collisions are
    handled road by road in highway-env's order (``_handle_collisions``)."""
    vehicles = [v for road in roads for v in road.vehicles]
    if not vehicles:
        return
    detach = not any(road.record_history for road in roads)  # a vehicle without a road skips its lane search
    batched = []
    for vehicle in vehicles:
        if not detach:
            vehicle.step(dt)
        elif isinstance(vehicle, BatchedDriver):
            vehicle.before_move(dt)
            batched.append(vehicle)
        else:
            road, vehicle.road = vehicle.road, None
            vehicle.step(dt)
            vehicle.road = road
    if batched:
        move(batched, dt)
    position = np.array([v.position for v in vehicles], dtype=np.float64)
    heading = np.array([v.heading for v in vehicles], dtype=np.float64)
    if detach:
        _update_lanes(roads, vehicles, position, heading)
    _handle_collisions(roads, dt)


def _handle_collisions(roads: list[FastRoad], dt: float) -> None:
    """highway-env's collision loop of each road (every pair of vehicles, then every vehicle with every object),
    the exact test skipped where its distance pre-check (with a hair of margin) or ``separated`` rules it out."""
    per_road = [road.vehicles + road.objects for road in roads]
    bodies = [b for group in per_road for b in group]
    index, real = blocks([len(group) for group in per_road])
    position = np.array([b.position for b in bodies], dtype=np.float64).reshape(-1, 2)
    heading, speed, diagonal, length, width = np.array(
        [(b.heading, b.speed, b.diagonal, b.LENGTH, b.WIDTH) for b in bodies], dtype=np.float64).reshape(-1, 5).T
    column = np.arange(index.shape[1])
    vehicle = column[None, :] < np.array([len(road.vehicles) for road in roads])[:, None]  # (R, m)
    reach = diagonal[index] / 2 + speed[index] * dt + PRECHECK_MARGIN_M  # highway-env's pre-check, per vehicle
    delta = position[index][:, None] - position[index][:, :, None]  # (R, m, m, 2): row body to column body
    near = (np.sqrt(delta[..., 0] ** 2 + delta[..., 1] ** 2) <= reach[:, :, None] + diagonal[index][:, None] / 2)
    near &= vehicle[:, :, None] & real[:, None, :] & (~vehicle[:, None, :] | (column[:, None] < column)[None])
    r, a, b = np.nonzero(near)  # road by road, each row's columns in order: highway-env's loop order
    i, j = index[r, a], index[r, b]
    keep = ~separated(position, heading, np.stack([length, width], axis=1) / 2, speed[:, None] * np.stack(
        [np.cos(heading), np.sin(heading)], axis=1) * dt, i, j)
    r, i, j, pair = r[keep], i[keep], j[keep], vehicle[r[keep], b[keep]]
    bounds = np.searchsorted(r, np.arange(len(roads) + 1))
    for start, end in zip(bounds[:-1], bounds[1:]):  # road by road: its vehicle pairs, then its objects
        for among in (pair[start:end], ~pair[start:end]):
            for x, y in zip(i[start:end][among], j[start:end][among]):
                bodies[x].handle_collisions(bodies[y], dt)


def _update_lanes(roads: list[FastRoad], vehicles: list, position: np.ndarray, heading: np.ndarray) -> None:
    """Each vehicle's lane (what highway-env's ``on_state_update`` sets), searched at once per lane network."""
    start = np.cumsum([0] + [len(road.vehicles) for road in roads])
    networks: dict = {}
    for r, road in enumerate(roads):
        networks.setdefault(id(road.network), (road.network, []))[1].append(np.arange(start[r], start[r + 1]))
    for network, parts in networks.values():
        rows = np.concatenate(parts)
        indexes, lanes, vectorised, *_ = network.lane_table()
        if not vectorised:
            for k, lane_index in zip(rows.tolist(), network.closest_lanes(position[rows], heading[rows])):
                vehicles[k].lane_index, vehicles[k].lane = lane_index, network.get_lane(lane_index)
            continue
        for k, lane in zip(rows.tolist(), network.closest_rows(position[rows], heading[rows]).tolist()):
            vehicles[k].lane_index, vehicles[k].lane = indexes[lane], lanes[lane]
