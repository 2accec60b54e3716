"""Surrounding traffic: driver behaviours and the window of vehicles kept around the ego.

highway-env steps are O(N^2) in vehicles, so only the traffic in a window
around the ego is simulated: vehicles that leave it are removed, and new
ones enter at its edges where a lane has room, keeping the density.
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.vehicle.behavior import AggressiveVehicle, DefensiveVehicle, IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from envs.ego import EGO_ID
from envs.fast_road import BatchedDriver, LaneCoordinates, tick_coordinates
from envs.road import RoadLayout
from envs.scenarios import BEHAVIOURS, Scenario
from envs.scene import FRAME_DT


class IDMDriver(BatchedDriver, IDMVehicle):
    """highway-env's IDM/MOBIL driver, its steering and acceleration decided in one batch with the others'."""

    def act(self, action=None):
        if self.prepare():
            self.act_batch([self])

    def prepare(self) -> bool:
        """Follow the road and change lanes (MOBIL) in the road's order; a crashed driver decides nothing."""
        if self.crashed:
            return False
        self.follow_road()
        if self.enable_lane_change:
            self.change_lane_policy()
        return True

    @staticmethod
    def act_batch(drivers: list[IDMDriver]) -> None:
        """highway-env's ``IDMVehicle.act`` after the lane decision: the lane-centre steering as arrays, the IDM
        acceleration behind the leader on the driver's lane (and on its target lane while it changes)."""
        coordinates = tick_coordinates(drivers)
        steering = lane_steering(drivers, coordinates)
        acc = idm_acceleration(drivers, [d.road.neighbour_vehicles(d, d.lane_index)[0] for d in drivers], coordinates)
        changing = [i for i, d in enumerate(drivers) if d.lane_index != d.target_lane_index]
        if changing:  # also behind the leader on the target lane
            among = [drivers[i] for i in changing]
            target = idm_acceleration(among, [d.road.neighbour_vehicles(d, d.target_lane_index)[0] for d in among],
                                      coordinates)
            acc[changing] = np.where(target < acc[changing], target, acc[changing])  # Python's min, ties included
        acc = np.clip(acc, -np.array([d.ACC_MAX for d in drivers], dtype=np.float64),
                      np.array([d.ACC_MAX for d in drivers], dtype=np.float64))
        for driver, steer, a in zip(drivers, steering, acc):
            Vehicle.act(driver, {"steering": float(steer), "acceleration": float(a)})
            driver.respond()

    def respond(self) -> None:
        """A last word on the action just set; a plain IDM driver has none."""

    def before_move(self, dt: float) -> None:
        self.timer += dt  # highway-env's IDMVehicle.step: the lane-change timer


class LinearDriver(BatchedDriver):
    """highway-env's linear drivers (``LinearVehicle``: aggressive, defensive), their features computed in one
    batch with the others'; the products with each driver's own parameters stay its own dot products."""

    def act(self, action=None):
        if self.prepare():
            self.act_batch([self])

    def prepare(self) -> bool:
        """``LinearVehicle.act`` up to its decision: regression data (if collecting), follow the road, MOBIL."""
        if self.collecting_data:
            self.collect_data()
        return IDMDriver.prepare(self)

    def before_move(self, dt: float) -> None:
        self.timer += dt  # highway-env's IDMVehicle.step: the lane-change timer

    @staticmethod
    def act_batch(drivers: list) -> None:
        """``IDMVehicle.act`` with ``LinearVehicle``'s steering and acceleration: their features as arrays."""
        n, coordinates = len(drivers), tick_coordinates(drivers)
        future_heading, squared = np.empty(n), np.empty(n)
        lanes = [driver.road.network.get_lane(driver.target_lane_index) for driver in drivers]
        longitudinal, lateral = coordinates.of(lanes, drivers)
        for i, (driver, lane, s) in enumerate(zip(drivers, lanes, longitudinal.tolist())):
            future_heading[i] = lane.heading_at(s + driver.speed * driver.TAU_PURSUIT)
            squared[i] = utils.not_zero(driver.speed) ** 2  # a scalar power: it rounds as C's pow, not as x * x
        speed, heading, length, max_angle, acc_max = np.array(
            [(d.speed, d.heading, d.LENGTH, d.MAX_STEERING_ANGLE, d.ACC_MAX) for d in drivers],
            dtype=np.float64).reshape(-1, 5).T
        features = np.stack([(((future_heading - heading) + np.pi) % (2 * np.pi) - np.pi) * length / _not_zero(speed),
                             -lateral * length / squared], axis=1)  # LinearVehicle.steering_features
        steering = np.clip([float(np.dot(np.array(d.STEERING_PARAMETERS), f)) for d, f in zip(drivers, features)],
                           -max_angle, max_angle)
        acc = _linear_acceleration(drivers, [d.road.neighbour_vehicles(d, d.lane_index)[0] for d in drivers],
                                   coordinates)
        changing = [i for i, d in enumerate(drivers) if d.lane_index != d.target_lane_index]
        if changing:  # also behind the leader on the target lane
            among = [drivers[i] for i in changing]
            target = _linear_acceleration(
                among, [d.road.neighbour_vehicles(d, d.target_lane_index)[0] for d in among], coordinates)
            acc[changing] = np.where(target < acc[changing], target, acc[changing])  # Python's min, ties included
        acc = np.clip(acc, -acc_max, acc_max)
        for driver, steer, a in zip(drivers, steering, acc):
            Vehicle.act(driver, {"steering": float(steer), "acceleration": float(a)})


def _linear_acceleration(drivers: list, fronts: list, coordinates: LaneCoordinates) -> np.ndarray:
    """``LinearVehicle.acceleration(driver, front)`` of each driver: its features (speed to the desired one,
    closing on the leader, gap below the safe one) as arrays, dotted with its own parameters."""
    speed, target, gap_wanted, time_wanted = np.array([(d.speed, d.target_speed, d.DISTANCE_WANTED, d.TIME_WANTED)
                                                       for d in drivers], dtype=np.float64).reshape(-1, 4).T
    safe = gap_wanted + np.maximum(speed, 0) * time_wanted
    closing, short = np.zeros(len(drivers)), np.zeros(len(drivers))  # no leader: neither term
    led = [i for i, front in enumerate(fronts) if front is not None]
    if led:
        closing[led] = [fronts[i].speed - drivers[i].speed for i in led]
        short[led] = coordinates.distances([drivers[i] for i in led], [fronts[i] for i in led]) - safe[led]
    features = np.stack([target - speed, np.where(closing < 0, closing, 0.0), np.where(short < 0, short, 0.0)], axis=1)
    return np.array([float(np.dot(d.ACCELERATION_PARAMETERS, f)) for d, f in zip(drivers, features)])


class AggressiveDriver(LinearDriver, AggressiveVehicle):
    """highway-env's aggressive linear driver, deciding in batches."""


class DefensiveDriver(LinearDriver, DefensiveVehicle):
    """highway-env's defensive linear driver, deciding in batches."""


class YieldingVehicle(IDMDriver):
    """A courteous IDM/MOBIL driver that opens a gap for a car visibly moving into its lane.

    A vehicle in an adjacent lane, ahead or alongside, whose lateral speed
    carries it towards this lane, is treated as a leader already: the IDM
    brakes for it (at most ``MAX_YIELD_DECEL``) before it crosses the line,
    where a plain IDM driver would notice it only once it has.
    """

    POLITENESS = 0.5
    YIELD_AHEAD_M = 40.0
    MIN_LATERAL_SPEED = 0.3  # m/s towards this lane
    MAX_YIELD_DECEL = 4.0

    def respond(self) -> None:
        merging = self.merging_vehicle()
        if merging is not None:
            yield_acc = self.acceleration(ego_vehicle=self, front_vehicle=merging)
            self.action["acceleration"] = float(max(min(self.action["acceleration"], yield_acc),
                                                    -self.MAX_YIELD_DECEL))

    def merging_vehicle(self):
        """The nearest vehicle ahead or alongside in an adjacent lane that is moving into this lane."""
        best, best_dx = None, np.inf
        x, y = self.position
        width = self.lane.width
        for other in self.road.vehicles:
            if other is self:
                continue
            dx = other.position[0] - x
            dy = y - other.position[1]
            if not (-1.0 < dx < self.YIELD_AHEAD_M and 0.5 * width < abs(dy) < 1.5 * width):
                continue
            lateral_speed = other.speed * np.sin(other.heading)
            if lateral_speed * np.sign(dy) > self.MIN_LATERAL_SPEED and dx < best_dx:
                best, best_dx = other, dx
        return best


class PlatoonDriver(BatchedDriver, IDMVehicle):
    """A driver of a dense platoon: keeps its lane and its own time headway; its trait is hidden from the planner.

    Longitudinally it follows its leader at bumper gap ``MIN_GAP_M + speed x headway`` (a linear
    car-following law, so the platoon keeps the gaps it was spawned with) and otherwise holds its
    desired speed. When the ego visibly commits to cutting in beside it - moving sideways towards
    this lane (``COMMIT_LATERAL_MPS``) *and* alongside or just ahead (``ALONGSIDE_M``) - the trait
    decides: ``courteous`` treats the ego as its leader already and brakes (at most
    ``MAX_YIELD_DECEL``) to open a gap; ``closing`` closes up on its own leader
    (``CLOSING_HEADWAY_S``, up to ``CLOSING_EXTRA_MPS`` faster) so the gap shuts; ``ignoring`` does nothing until the ego is in its lane.
    """

    trait = "ignoring"
    MIN_GAP_M = 2.0
    GAP_GAIN = 0.3  # 1/s^2, on the gap error
    SPEED_GAIN = 0.8  # 1/s, on the speed difference to the leader
    FREE_GAIN = 0.5  # 1/s, towards the desired speed
    MAX_ACC = 2.0
    MAX_YIELD_DECEL = 3.5
    CLOSING_HEADWAY_S = 0.1
    CLOSING_EXTRA_MPS = 4.0  # a closing driver speeds up by as much as this to shut the gap
    COMMIT_LATERAL_MPS = 0.3
    ALONGSIDE_M = (-5.0, 12.0)  # the ego's centre relative to this driver's, along the road
    LEADER_RANGE_M = 80.0

    def __init__(self, road, position, heading=0.0, speed=0.0, **kwargs):
        super().__init__(road, position, heading=heading, speed=speed, enable_lane_change=False, **kwargs)
        self.headway_s = 1.0  # set by the spawner

    def randomize_behavior(self):
        """No IDM parameters to randomise: the headway is drawn by the spawner."""

    def act(self, action=None):
        if self.prepare():
            self.act_batch([self])

    def before_move(self, dt: float) -> None:
        self.timer += dt  # highway-env's IDMVehicle.step: the lane-change timer

    def prepare(self) -> bool:
        """At a lane's end, on to the next; a crashed driver decides nothing."""
        if self.crashed:
            return False
        self.follow_road()
        return True

    @staticmethod
    def act_batch(drivers: list[PlatoonDriver]) -> None:
        """Each driver's steering (highway-env's lane-centre control) and acceleration, as arrays over all of
        them: every value as the driver's own scalar arithmetic would give it. Lane coordinates are
        highway-env's own (``LaneCoordinates``), made once per vehicle and lane.
        The tuning constants are read from each driver's class (the spawner varies only headway and speed)."""
        n = len(drivers)
        coordinates = tick_coordinates(drivers)
        steering = lane_steering(drivers, coordinates)
        front_distance = np.full(n, np.inf)
        fronts, egos, ego_of = [], {}, []
        for driver in drivers:
            fronts.append(driver.road.neighbour_vehicles(driver, driver.lane_index)[0])
            if id(driver.road) not in egos:
                egos[id(driver.road)] = next((v for v in driver.road.vehicles if v.citsim_id == EGO_ID), None)
            ego_of.append(egos[id(driver.road)])
        led = [i for i, front in enumerate(fronts) if front is not None]
        if led:  # Vehicle.lane_distance_to
            front_distance[led] = coordinates.distances([drivers[i] for i in led], [fronts[i] for i in led])
        fronts = [driver if front is None else front  # itself as a stand-in leader at distance inf
                  for driver, front in zip(drivers, fronts)]
        has_ego = np.array([e is not None for e in ego_of])
        ego_of = [driver if e is None else e for e, driver in zip(ego_of, drivers)]  # stand-ins, never committing
        classes: dict = {}
        kind = np.array([classes.setdefault(type(d), len(classes)) for d in drivers])

        def constant(name: str) -> np.ndarray:
            return np.array([getattr(c, name) for c in classes], dtype=np.float64)[kind]

        def state(name: str, among: list) -> np.ndarray:
            return np.array([getattr(v, name) for v in among], dtype=np.float64)

        speed, heading, length = state("speed", drivers), state("heading", drivers), constant("LENGTH")
        ego_x, ego_y = np.array([e.position for e in ego_of], dtype=np.float64).reshape(-1, 2).T
        position = np.array([d.position for d in drivers], dtype=np.float64).reshape(-1, 2)
        width = np.array([d.lane.width_at(0.0) for d in drivers], dtype=np.float64)
        dx, dy = ego_x - position[:, 0], position[:, 1] - ego_y
        towards = state("speed", ego_of) * np.sin(state("heading", ego_of)) * np.sign(dy)
        low, high = np.array([c.ALONGSIDE_M for c in classes], dtype=np.float64).reshape(-1, 2)[kind].T
        committing = (has_ego & (low < dx) & (dx < high) & (0.25 * width < np.abs(dy)) & (np.abs(dy) < 1.5 * width)
                      & (towards > constant("COMMIT_LATERAL_MPS")))
        trait = np.array([c.trait for c in classes])[kind]
        closing = committing & (trait == "closing")
        headway = np.where(closing, constant("CLOSING_HEADWAY_S"), state("headway_s", drivers))
        acc = constant("FREE_GAIN") * (state("target_speed", drivers) + np.where(closing, constant("CLOSING_EXTRA_MPS"),
                                                                                  0.0) - speed)

        def following(distance: np.ndarray, leaders: list) -> np.ndarray:
            gap = distance - (length + state("LENGTH", leaders)) / 2
            wanted = constant("MIN_GAP_M") + speed * headway
            closing_speed = state("speed", leaders) * np.cos(state("heading", leaders) - heading) - speed
            return np.where(gap > constant("LEADER_RANGE_M"), np.inf,
                            constant("GAP_GAIN") * (gap - wanted) + constant("SPEED_GAIN") * closing_speed)

        behind_front = following(front_distance, fronts)
        acc = np.where(behind_front < acc, behind_front, acc)  # Python's min(acc, ...), ties included
        yielding = committing & (trait == "courteous")
        if yielding.any():
            ego_distance = np.full(n, np.inf)
            among = np.flatnonzero(yielding).tolist()
            ego_distance[among] = coordinates.distances([drivers[i] for i in among], [ego_of[i] for i in among])
            behind_ego = following(ego_distance, ego_of)
            floor = -constant("MAX_YIELD_DECEL")
            behind_ego = np.where(floor > behind_ego, floor, behind_ego)  # Python's max(..., floor)
            acc = np.where(yielding & (behind_ego < acc), behind_ego, acc)
        acc = np.clip(acc, -constant("ACC_MAX"), constant("MAX_ACC"))
        for driver, steer, a in zip(drivers, steering, acc):
            Vehicle.act(driver, {"steering": float(steer), "acceleration": float(a)})


def idm_acceleration(drivers: list[IDMVehicle], fronts: list, coordinates: LaneCoordinates) -> np.ndarray:
    """highway-env's ``IDMVehicle.acceleration(driver, front)`` of each driver behind its leader (None: a free
    road), as arrays with each driver's own parameters. The distances are highway-env's lane coordinates
    (``coordinates``), the relative speeds its per-driver dot products."""
    speed, heading, target, comfort_max, comfort_min, delta, gap_wanted, time_wanted = np.array(
        [(d.speed, d.heading, d.target_speed, d.COMFORT_ACC_MAX, d.COMFORT_ACC_MIN, d.DELTA, d.DISTANCE_WANTED,
          d.TIME_WANTED) for d in drivers], dtype=np.float64).reshape(-1, 8).T
    limit = np.array([np.nan if d.lane.speed_limit is None else d.lane.speed_limit for d in drivers],
                     dtype=np.float64)
    target = np.where(np.isnan(limit), target, np.clip(target, 0, limit))
    acc = comfort_max * (1 - np.power(np.where(0 > speed, 0, speed) / np.abs(_not_zero(target)), delta))
    led = [i for i, front in enumerate(fronts) if front is not None]
    if led:
        leaders = [fronts[i] for i in led]
        distance = coordinates.distances([drivers[i] for i in led], leaders)
        direction = np.stack([np.cos(heading[led]), np.sin(heading[led])], axis=1)  # Vehicle.direction
        leader_speed, leader_heading = np.array([(f.speed, f.heading) for f in leaders],
                                                dtype=np.float64).reshape(-1, 2).T
        closing = speed[led][:, None] * direction - leader_speed[:, None] * np.stack(
            [np.cos(leader_heading), np.sin(leader_heading)], axis=1)  # the velocities' difference
        dv = np.array([np.dot(c, u) for c, u in zip(closing, direction)])  # highway-env's own dot products
        wanted = gap_wanted[led] + speed[led] * time_wanted[led] + speed[led] * dv / (
            2 * np.sqrt(-comfort_max[led] * comfort_min[led]))  # IDMVehicle.desired_gap
        acc[led] -= comfort_max[led] * np.power(wanted / _not_zero(distance), 2)
    return acc


def _not_zero(x: np.ndarray) -> np.ndarray:
    """highway-env's ``utils.not_zero`` for arrays: values within 0.01 of zero become +-0.01."""
    return np.where(np.abs(x) > 1e-2, x, np.where(x >= 0, 1e-2, -1e-2))


def lane_steering(drivers: list, coordinates: LaneCoordinates) -> np.ndarray:
    """highway-env's ``ControlledVehicle.steering_control`` towards each driver's target lane, as arrays: the
    lateral offset and the lane's heading ``TAU_PURSUIT`` ahead -> a lateral speed -> a heading -> a heading
    rate -> a steering angle. Lane coordinates are highway-env's own (``coordinates``)."""
    lanes = [driver.road.network.get_lane(driver.target_lane_index) for driver in drivers]
    longitudinal, lateral = coordinates.of(lanes, drivers)
    future_heading = np.array([lane.heading_at(s + driver.speed * driver.TAU_PURSUIT)
                               for driver, lane, s in zip(drivers, lanes, longitudinal.tolist())], dtype=np.float64)
    speed = np.array([d.speed for d in drivers], dtype=np.float64)
    heading = np.array([d.heading for d in drivers], dtype=np.float64)
    length, kp_lateral, kp_heading, max_angle = np.array([(d.LENGTH, d.KP_LATERAL, d.KP_HEADING, d.MAX_STEERING_ANGLE)
                                                          for d in drivers], dtype=np.float64).reshape(-1, 4).T
    speed = _not_zero(speed)
    heading_command = np.arcsin(np.clip(-kp_lateral * lateral / speed, -1, 1))
    heading_ref = future_heading + np.clip(heading_command, -np.pi / 4, np.pi / 4)
    heading_rate = kp_heading * (((heading_ref - heading) + np.pi) % (2 * np.pi) - np.pi)  # utils.wrap_to_pi
    slip = np.arcsin(np.clip(length / 2 / speed * heading_rate, -1, 1))
    return np.clip(np.arctan(2 * np.tan(slip)), -max_angle, max_angle)


class CourteousDriver(PlatoonDriver):
    trait = "courteous"


class ClosingDriver(PlatoonDriver):
    trait = "closing"


class IgnoringDriver(PlatoonDriver):
    trait = "ignoring"


BEHAVIOUR_CLASSES = {
    "idm": IDMDriver,
    "aggressive": AggressiveDriver,
    "defensive": DefensiveDriver,
    "yielding": YieldingVehicle,
    "courteous": CourteousDriver,
    "closing": ClosingDriver,
    "ignoring": IgnoringDriver,
}
assert tuple(BEHAVIOUR_CLASSES) == BEHAVIOURS


def _vary_driver(vehicle: IDMVehicle, factors: np.ndarray) -> None:
    """Scale one driver's IDM and MOBIL parameters (highway-env's class defaults) by six factors."""
    vehicle.TIME_WANTED *= factors[0]
    vehicle.DISTANCE_WANTED *= factors[1]
    vehicle.COMFORT_ACC_MAX *= factors[2]
    vehicle.COMFORT_ACC_MIN *= factors[3]
    vehicle.POLITENESS *= factors[4]
    vehicle.LANE_CHANGE_MIN_ACC_GAIN *= factors[5]


def _plan_free_route(vehicle: IDMVehicle, destination: str) -> None:
    """Route the driver to ``destination`` with its lanes left to MOBIL.

    highway-env's route starts with the vehicle's full lane index, and MOBIL
    refuses every change away from a route's lane: on a road that is one edge
    long, drivers would keep their spawn lane for good.
    """
    vehicle.plan_route_to(destination)
    start, end, _ = vehicle.route[0]
    vehicle.route[0] = (start, end, None)


class TrafficWindow:
    """Spawns and culls traffic so that the lanes around the ego keep the scenario's density."""

    MIN_GAP_M = 10.0  # bumper to bumper, plus 0.6 s of the spawned vehicle's speed

    def __init__(self, scenario: Scenario, layout: RoadLayout, rng: np.random.Generator):
        self.scenario = scenario
        self.layout = layout
        self.rng = rng
        names = list(scenario.traffic_mix)
        weights = np.array([scenario.traffic_mix[n] for n in names], dtype=np.float64)
        self._behaviours = names
        self._weights = weights / weights.sum()
        self._next_id = 1  # 0 is the ego
        self._mean_gap = 100.0 / scenario.vehicles_density

    def _gap(self) -> float:
        return self._mean_gap * self.rng.uniform(0.6, 1.4)

    def _bounds(self, ego_x: float) -> tuple[float, float]:
        lo = max(ego_x - self.scenario.window_behind_m, self.layout.x_min + 5.0)
        hi = min(ego_x + self.scenario.window_ahead_m, self.layout.x_max - 20.0)
        return lo, hi

    def _free(self, lane: int, x: float, speed: float, vehicles) -> bool:
        clearance = self.MIN_GAP_M + 0.6 * speed
        return all(abs(v.position[0] - x) > clearance for v in vehicles
                   if abs(v.position[1] - lane * self.layout.lane_width) < 0.75 * self.layout.lane_width)

    def spawn(self, lane: int, x: float, speed: float | None = None):
        """Add one vehicle with a behaviour drawn from the mix; returns it."""
        road = self.layout.road
        behaviour = self._behaviours[self.rng.choice(len(self._behaviours), p=self._weights)]
        desired = self.rng.uniform(*self.scenario.traffic_speed_mps)
        speed = desired * self.rng.uniform(0.9, 1.0) if speed is None else speed
        lane_index = self.layout.main_lane_index(x, lane)
        lane_obj = road.network.get_lane(lane_index)
        vehicle = BEHAVIOUR_CLASSES[behaviour](road, lane_obj.position(lane_obj.local_coordinates(
            np.array([x, 0.0]))[0], 0.0), heading=lane_obj.heading_at(0.0), speed=speed)
        vehicle.target_speed = desired
        vehicle.collecting_data = False  # highway-env's linear drivers log regression features every tick otherwise
        vehicle.randomize_behavior()
        if self.scenario.driver_spread:
            _vary_driver(vehicle, np.exp(self.rng.normal(0.0, self.scenario.driver_spread, 6)))
        _plan_free_route(vehicle, self.layout.traffic_destination)
        vehicle.citsim_id = self._next_id
        vehicle.citsim_behaviour = behaviour
        self._next_id += 1
        road.vehicles.append(vehicle)
        return vehicle

    def populate(self, ego_x: float) -> None:
        """Fill the window around the ego at the scenario's density."""
        lo, hi = self._bounds(ego_x)
        vehicles = self.layout.road.vehicles
        for lane in range(self.layout.main_lanes):
            x = lo + self.rng.uniform(0.0, self._mean_gap)
            while x < hi and len(vehicles) - 1 < self.scenario.vehicles_count:
                desired = self.rng.uniform(*self.scenario.traffic_speed_mps)
                if self._free(lane, x, desired, vehicles):
                    self.spawn(lane, x)
                x += max(self._gap(), self.MIN_GAP_M + 0.6 * desired)

    def _change_speeds(self, ego) -> None:
        """Stop-and-go: each driver draws a new desired speed with probability one frame / speed_change_s."""
        others = [v for v in self.layout.road.vehicles if v is not ego]
        change = self.rng.random(len(others)) < FRAME_DT / self.scenario.speed_change_s
        speeds = self.rng.uniform(*self.scenario.traffic_speed_mps, len(others))
        for vehicle, new, speed in zip(others, change, speeds):
            if new:
                vehicle.target_speed = float(speed)

    def maintain(self, ego) -> None:
        """Remove vehicles that left the window; let new ones in at its edges."""
        road = self.layout.road
        if self.scenario.speed_change_s:
            self._change_speeds(ego)
        ego_x = ego.position[0]
        lo, hi = self._bounds(ego_x)
        road.vehicles[:] = [v for v in road.vehicles if v is ego or lo - 20.0 <= v.position[0] <= hi + 20.0]
        for lane in range(self.layout.main_lanes):
            if len(road.vehicles) - 1 >= self.scenario.vehicles_count:
                return
            in_lane = [v for v in road.vehicles if v is not ego
                       and abs(v.position[1] - lane * self.layout.lane_width) < 0.75 * self.layout.lane_width]
            front = max(in_lane, key=lambda v: v.position[0], default=None)
            rear = min(in_lane, key=lambda v: v.position[0], default=None)
            # Vehicles enter ahead when the ego gains on the lane, behind when the lane gains on the ego.
            if front is None or (hi - front.position[0] > self._gap() and front.speed < ego.speed + 1.0):
                speed = front.speed if front is not None else None
                if self._free(lane, hi, speed or 25.0, road.vehicles):
                    self.spawn(lane, hi, speed)
            if rear is not None and rear.position[0] - lo > self._gap() and rear.speed > ego.speed - 1.0:
                if self._free(lane, lo, rear.speed, road.vehicles):
                    self.spawn(lane, lo, rear.speed)


class PlatoonWindow(TrafficWindow):
    """Traffic in dense platoons: each lane moves at one speed, each driver keeps its own hidden time headway.

    A driver's bumper gap to its leader is ``MIN_GAP_M + speed x headway``, the headway drawn from
    the scenario's ``headway_s``; a gap a car fits into exists only where a driver opens one.
    """

    SPEED_SPREAD_MPS = 1.0  # drivers want up to this much more than their lane's speed, so none falls behind

    def __init__(self, scenario: Scenario, layout: RoadLayout, rng: np.random.Generator):
        super().__init__(scenario, layout, rng)
        self.lane_speed = rng.uniform(*scenario.traffic_speed_mps, size=layout.main_lanes)

    def spawn_in_platoon(self, lane: int, x: float, headway_s: float | None = None) -> PlatoonDriver:
        """A platoon driver at ``x`` in ``lane``, at the lane's speed, with its own (given or drawn) headway."""
        headway_s = float(self.rng.uniform(*self.scenario.headway_s)) if headway_s is None else headway_s
        vehicle = self.spawn(lane, x, float(self.lane_speed[lane]))
        vehicle.target_speed = float(self.lane_speed[lane] + self.rng.uniform(0.0, self.SPEED_SPREAD_MPS))
        vehicle.headway_s = headway_s
        return vehicle

    def spacing(self, follower: PlatoonDriver, leader_length: float) -> float:
        """Centre distance at which ``follower`` keeps its gap to a leader of ``leader_length``."""
        return (follower.LENGTH + leader_length) / 2 + follower.MIN_GAP_M + follower.speed * follower.headway_s

    def populate(self, ego_x: float) -> None:
        """Fill each lane of the window with a platoon, from its rear to its front."""
        lo, hi = self._bounds(ego_x)
        vehicles = self.layout.road.vehicles
        ego = [v for v in vehicles if v.citsim_id == EGO_ID]
        per_lane = self.scenario.vehicles_count // self.layout.main_lanes  # every lane gets its share
        for lane in range(self.layout.main_lanes):
            x = lo + self.rng.uniform(0.0, 10.0)
            placed = 0
            while x < hi and placed < per_lane:
                if not self._free(lane, x, float(self.lane_speed[lane]), ego):  # leave the ego its room
                    x += PlatoonDriver.LENGTH
                    continue
                vehicle = self.spawn_in_platoon(lane, x)
                placed += 1
                x += self.spacing(vehicle, vehicle.LENGTH)

    def _lane_members(self, lane: int, ego) -> list:
        return [v for v in self.layout.road.vehicles if v is not ego and isinstance(v, PlatoonDriver)
                and self.layout.lane_number(v.lane_index) == lane]

    def maintain(self, ego) -> None:
        """Remove vehicles that left the window; extend each platoon at whichever end has room."""
        road = self.layout.road
        lo, hi = self._bounds(ego.position[0])
        road.vehicles[:] = [v for v in road.vehicles if v is ego or lo - 20.0 <= v.position[0] <= hi + 20.0]
        for lane in range(self.layout.main_lanes):
            if len(road.vehicles) - 1 >= self.scenario.vehicles_count:
                return
            members = self._lane_members(lane, ego)
            if not members:
                if self._free(lane, hi, float(self.lane_speed[lane]), [ego]):
                    self.spawn_in_platoon(lane, hi)
                continue
            front = max(members, key=lambda v: v.position[0])
            rear = min(members, key=lambda v: v.position[0])
            ahead = front.position[0] + self.spacing(front, front.LENGTH)
            if ahead < hi:
                self.spawn_in_platoon(lane, ahead)
            headway = float(self.rng.uniform(*self.scenario.headway_s))
            behind = rear.position[0] - (PlatoonDriver.LENGTH + rear.LENGTH) / 2 - PlatoonDriver.MIN_GAP_M \
                - rear.speed * headway
            if behind > lo:
                self.spawn_in_platoon(lane, behind, headway)
