"""highway-env's Road with its two O(N^2) Python loops done as array operations.

Every tick, each IDM/MOBIL driver asks for its leader and follower on one or
more lanes (``neighbour_vehicles``), and ``step`` tests every pair of
vehicles for a collision. highway-env does both vehicle by vehicle in
Python; ``FastRoad`` computes the lane coordinates of all vehicles at once
(once per lane and tick, shared by every search) and runs the exact pair
test only on the pairs that pass highway-env's own distance pre-check and
that no edge normal of theirs separates (``separated``).
Every vehicle also looks up its closest lane every tick: ``FastRoadNetwork``
measures the lanes with plain float arithmetic and asks highway-env's own
measure only when another lane comes within a hair of the closest. The
rules are highway-env's (the same lane membership, the same tie-breaking,
the same pairs in the same order), so the simulated traffic is unchanged;
the oracle's rollouts and data collection get faster.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.road.lane import CircularLane, SineLane, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.objects import Landmark

ON_LANE_MARGIN_M = 1.0  # highway-env's margin for "on the lane" in its neighbour search
SEPARATION_MARGIN_M = 1e-6  # far above the rounding of a projection, so only sure gaps skip the exact test
SHORTLIST_MARGIN = 1e-6  # lanes this close to the closest are measured again by highway-env's own code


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


def neighbour_table(lane, positions: np.ndarray) -> np.ndarray:
    """(2, N) for each of N entities at ``positions`` (N, 2): the index of the nearest other entity on ``lane``
    ahead of it (on a tie the last; -1 if none) and behind it (on a tie the first): highway-env's
    ``Road.neighbour_vehicles`` for all of them at once, in its loop order."""
    s, lateral = lane_coordinates(lane, positions)
    on_lane = ((np.abs(lateral) <= lane.width / 2 + ON_LANE_MARGIN_M)
               & (s >= -lane.VEHICLE_LENGTH) & (s < lane.length + lane.VEHICLE_LENGTH))
    n = len(s)
    other = on_lane[None, :] & ~np.eye(n, dtype=bool)  # row: the entity asking, column: a candidate
    ahead = other & (s[None, :] >= s[:, None])
    behind = other & (s[None, :] < s[:, None])
    front = n - 1 - np.argmin(np.where(ahead, s[None, :], np.inf)[:, ::-1], axis=1)
    rear = np.argmax(np.where(behind, s[None, :], -np.inf), axis=1)
    return np.stack([np.where(ahead.any(axis=1), front, -1), np.where(behind.any(axis=1), rear, -1)])


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _lane_measure(lane):
    """``lane.distance_with_heading`` (a pose -> float) in plain float arithmetic, to within rounding."""
    length = float(lane.length)
    if isinstance(lane, StraightLane):
        (sx, sy), (ux, uy), (lx, ly) = (map(float, v) for v in (lane.start, lane.direction, lane.direction_lateral))
        heading = float(lane.heading)
        amplitude, pulsation, phase = ((float(lane.amplitude), float(lane.pulsation), float(lane.phase))
                                       if isinstance(lane, SineLane) else (0.0, 0.0, 0.0))

        def measure(x: float, y: float, h: float) -> float:
            s, r = (x - sx) * ux + (y - sy) * uy, (x - sx) * lx + (y - sy) * ly
            r -= amplitude * math.sin(pulsation * s + phase)
            along = heading + math.atan(amplitude * pulsation * math.cos(pulsation * s + phase))
            return abs(r) + max(s - length, 0.0) + max(-s, 0.0) + abs(_wrap(h - along))
    else:
        (cx, cy), radius = map(float, lane.center), float(lane.radius)
        start, turn = float(lane.start_phase), float(lane.direction)

        def measure(x: float, y: float, h: float) -> float:
            phi = start + _wrap(math.atan2(y - cy, x - cx) - start)
            s, r = turn * (phi - start) * radius, turn * (radius - math.hypot(x - cx, y - cy))
            along = turn * s / radius + start + math.pi / 2 * turn
            return abs(r) + max(s - length, 0.0) + max(-s, 0.0) + abs(_wrap(h - along))
    return measure


class FastRoadNetwork(RoadNetwork):
    """A ``RoadNetwork`` whose closest-lane search measures the lanes in plain float arithmetic."""

    _lanes = None  # (lane indexes in highway-env's search order, lanes, measures), made at the first search

    @classmethod
    def sharing(cls, network: RoadNetwork) -> FastRoadNetwork:
        """A FastRoadNetwork on the same lane graph (lanes are fixed once a road is built)."""
        fast = cls()
        fast.graph, fast.reversed_lane_indices = network.graph, network.reversed_lane_indices
        return fast

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None):
        if self._lanes is None:
            indexes = [(a, b, i) for a, to in self.graph.items() for b, lanes in to.items() for i in range(len(lanes))]
            lanes = [self.get_lane(index) for index in indexes]
            measures = [_lane_measure(lane) for lane in lanes] if all(
                isinstance(lane, VECTORISED_LANES) for lane in lanes) else None
            self._lanes = indexes, lanes, measures
        indexes, lanes, measures = self._lanes
        if heading is None or measures is None:
            return super().get_closest_lane_index(position, heading)
        x, y, h = float(position[0]), float(position[1]), float(heading)
        distances = [measure(x, y, h) for measure in measures]
        bound = min(distances) + SHORTLIST_MARGIN
        near = [i for i, d in enumerate(distances) if d <= bound]
        if len(near) > 1:  # highway-env's own measure decides, with its tie-breaking (the first closest)
            exact = [lanes[i].distance_with_heading(position, heading) for i in near]
            near = [near[int(np.argmin(exact))]]
        return indexes[near[0]]


class FastRoad(Road):
    """A ``Road`` whose neighbour search, collision pre-check and closest-lane search are faster."""

    def __init__(self, network: RoadNetwork | None = None, **kwargs):
        super().__init__(network=FastRoadNetwork.sharing(network or RoadNetwork()), **kwargs)

    _snapshot = None  # while the drivers decide (``act``): what ``_snapshot_now`` gives, shared by every search

    def _snapshot_now(self) -> tuple[list, np.ndarray, dict, dict]:
        """The vehicles and objects a neighbour search considers (no landmarks), their positions, each one's
        index by ``id``, and a cache of each lane's neighbour table (``neighbour_table``) of them."""
        entities = [v for v in self.vehicles + self.objects if not isinstance(v, Landmark)]
        positions = np.array([v.position for v in entities], dtype=np.float64).reshape(-1, 2)
        return entities, positions, {id(v): i for i, v in enumerate(entities)}, {}

    def act(self) -> None:
        self._snapshot = self._snapshot_now()  # nothing moves while the drivers decide
        try:
            super().act()
        finally:
            self._snapshot = None

    def neighbour_vehicles(self, vehicle, lane_index=None):
        """The vehicles just ahead of and behind ``vehicle`` on ``lane_index`` (default: its own lane)."""
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        if self.neighbour_vehicles_connected_lanes or not isinstance(lane, VECTORISED_LANES):
            return super().neighbour_vehicles(vehicle, lane_index)
        entities, positions, index, tables = self._snapshot or self._snapshot_now()
        if id(vehicle) not in index:  # not on the road: highway-env's own search
            return super().neighbour_vehicles(vehicle, lane_index)
        if lane_index not in tables:
            tables[lane_index] = neighbour_table(lane, positions)
        front, rear = tables[lane_index][:, index[id(vehicle)]]
        return (entities[front] if front >= 0 else None), (entities[rear] if rear >= 0 else None)

    def step(self, dt: float) -> None:
        for vehicle in self.vehicles:
            vehicle.step(dt)
        vehicles = self.vehicles
        if len(vehicles) > 1:  # highway-env's own distance pre-check, for all pairs at once
            position = np.array([v.position for v in vehicles], dtype=np.float64)
            diagonal = np.array([v.diagonal for v in vehicles], dtype=np.float64)
            speed = np.array([v.speed for v in vehicles], dtype=np.float64)
            delta = position[None] - position[:, None]
            distance = np.sqrt(delta[..., 0] ** 2 + delta[..., 1] ** 2)
            reach = (diagonal[:, None] + diagonal[None]) / 2 + speed[:, None] * dt
            i, j = np.nonzero(np.triu(distance <= reach, k=1))
            heading = np.array([v.heading for v in vehicles], dtype=np.float64)
            half_size = np.array([[v.LENGTH, v.WIDTH] for v in vehicles], dtype=np.float64) / 2
            keep = ~separated(position, heading, half_size, speed[:, None] * np.stack(
                [np.cos(heading), np.sin(heading)], axis=1) * dt, i, j)
            for a, b in zip(i[keep], j[keep]):
                vehicles[a].handle_collisions(vehicles[b], dt)
        for vehicle in vehicles:
            for other in self.objects:
                vehicle.handle_collisions(other, dt)
