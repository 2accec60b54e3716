"""The ego vehicle: a trajectory tracker, and the reference IDM/MOBIL driver.

``TrackingEgo`` sets its own steering and acceleration every simulation
tick (so none of highway-env's action types are involved, which also
sidesteps merge-v0's ContinuousAction crash). It follows a timed ``Plan``:
pure pursuit on a point of the densified plan ``LOOKAHEAD_S`` ahead for
the lateral motion, feed-forward speed plus position and speed feedback for
the longitudinal, within limits on steering, steering rate, acceleration
and jerk.
"""

from __future__ import annotations

import numpy as np
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from envs.fast_road import copy_vehicle
from envs.plan import Plan, densify

EGO_ID = 0


def clip(value: float, low: float, high: float) -> float:
    """``np.clip`` of one number (the same value, NaN included), without its array overhead."""
    return min(max(value, low), high)


class TrackingEgo(Vehicle):
    MAX_ACCELERATION = 4.0  # m/s^2
    MAX_DECELERATION = 8.0  # m/s^2
    MAX_JERK = 15.0  # m/s^3
    MAX_STEERING = 0.35  # rad
    MAX_STEERING_RATE = 1.0  # rad/s
    LOOKAHEAD_S = 0.6
    MIN_LOOKAHEAD_M = 4.0
    K_SPEED = 1.5  # 1/s
    K_POSITION = 0.6  # 1/s^2

    def __init__(self, road, position, heading: float = 0.0, speed: float = 0.0, dt: float = 0.1):
        super().__init__(road, position, heading, speed)
        self.citsim_id = EGO_ID
        self.dt = dt
        self.clock = 0.0
        self._plan_start = 0.0
        self._plan_duration = 0.0
        self._ref_t = np.zeros(0)
        self._ref_pos = np.zeros((0, 2))
        self._ref_vel = np.zeros((0, 2))
        self._last_acc = 0.0
        self._last_steer = 0.0

    def follow(self, plan: Plan) -> None:
        """Start tracking ``plan`` from now; its times count from this instant."""
        self._plan_start = self.clock
        self._plan_duration = plan.duration_s
        self._ref_t = np.arange(0.0, plan.duration_s + 3.0 + 1e-9, self.dt)
        self._ref_pos, self._ref_vel = densify(plan.waypoints, plan.times, self.position, self.velocity, self._ref_t)

    @property
    def plan_expired(self) -> bool:
        """Whether the clock has run past the last waypoint of the plan being followed."""
        return self.clock - self._plan_start >= self._plan_duration - 1e-9

    def _reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        i = int(clip(round(t / self.dt), 0, len(self._ref_t) - 1))
        return self._ref_pos[i], self._ref_vel[i]

    def act(self, action=None) -> None:
        if len(self._ref_t) == 0:
            raise RuntimeError("TrackingEgo has no plan: call follow(plan) first")
        t = self.clock - self._plan_start
        ref_pos, ref_vel = self._reference(t)
        ahead_pos, _ = self._reference(t + self.LOOKAHEAD_S)
        ref_next_pos, ref_next_vel = self._reference(t + self.dt)

        direction = np.array([np.cos(self.heading), np.sin(self.heading)])
        ref_speed = float(np.linalg.norm(ref_vel))
        ref_acc = (float(np.linalg.norm(ref_next_vel)) - ref_speed) / self.dt
        along_error = float((ref_pos - self.position) @ direction)
        acc = ref_acc + self.K_SPEED * (ref_speed - self.speed) + self.K_POSITION * along_error
        acc = clip(acc, self._last_acc - self.MAX_JERK * self.dt, self._last_acc + self.MAX_JERK * self.dt)
        acc = float(clip(acc, -self.MAX_DECELERATION, self.MAX_ACCELERATION))
        if self.speed <= 0.0 and acc < 0.0:
            acc = 0.0

        to_target = ahead_pos - self.position
        distance = max(float(np.linalg.norm(to_target)), self.MIN_LOOKAHEAD_M)
        alpha = np.arctan2(to_target[1], to_target[0]) - self.heading
        curvature = 2.0 * np.sin(alpha) / distance
        sin_beta = clip(curvature * self.LENGTH / 2.0, -0.99, 0.99)
        steer = float(np.arctan(2.0 * np.tan(np.arcsin(sin_beta))))
        steer = clip(steer, self._last_steer - self.MAX_STEERING_RATE * self.dt,
                     self._last_steer + self.MAX_STEERING_RATE * self.dt)
        steer = float(clip(steer, -self.MAX_STEERING, self.MAX_STEERING))

        self._last_acc, self._last_steer = acc, steer
        self.action = {"steering": steer, "acceleration": acc}

    def step(self, dt: float) -> None:
        super().step(dt)
        self.clock += dt

    def __deepcopy__(self, memo: dict):
        return copy_vehicle(self, memo)


class ReferenceEgo(IDMVehicle):
    """highway-env's IDM/MOBIL driver as the ego, with a route towards the scenario's goal."""

    def __init__(self, road, position, heading: float = 0.0, speed: float = 0.0):
        super().__init__(road, position, heading, speed)
        self.citsim_id = EGO_ID


def make_ego(kind: str, road, position, heading: float, speed: float, dt: float):
    """A ``TrackingEgo`` (kind "tracker") or a ``ReferenceEgo`` (kind "idm")."""
    if kind == "tracker":
        return TrackingEgo(road, position, heading, speed, dt=dt)
    if kind == "idm":
        return ReferenceEgo(road, position, heading, speed)
    raise ValueError(f"unknown ego kind {kind!r}; valid: tracker, idm")
