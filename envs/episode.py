"""Episodes: a World plus termination, events and the per-episode outcome.

``Episode`` is the Python API the planner and the data collector drive;
``envs.gym_env.CitsimEnv`` offers the same as a ``gymnasium.Env``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from envs.ego import EGO_ID, TrackingEgo
from envs.measures import LATERAL_MARGIN_M, time_to_collision
from envs.plan import Plan
from envs.road import EXIT_END
from envs.scenarios import LOG_ROAD, MERGING_ROADS, Scenario
from envs.scene import FRAME_DT, STATE_FIELDS, Scene
from envs.world import Collision, World

EXIT_LINGER_S = 2.0  # after taking the exit the episode ends this much later
HIGHWAY_OVERTAKES = 3  # highway success: at least this many vehicles that started ahead end behind the ego
REFERENCE_LANE_CHANGE_S = 2.0  # the reference time to goal allows this much per lane change (to the lane line)
FOLLOWER_RANGE_M = 40.0  # vehicles this close behind the ego count as its followers


@dataclass
class EgoLog:
    """Per-frame ego record, the raw material of every closed-loop metric."""

    time_s: list[float] = field(default_factory=list)
    state: list[np.ndarray] = field(default_factory=list)  # x, y, vx, vy, heading (world)
    speed: list[float] = field(default_factory=list)
    lane: list[int] = field(default_factory=list)
    min_ttc_s: list[float] = field(default_factory=list)
    min_gap_m: list[float] = field(default_factory=list)  # bumper gap to the nearest vehicle on the ego's path
    follower_acc: list[float] = field(default_factory=list)  # hardest acceleration among vehicles just behind

    def arrays(self) -> dict[str, np.ndarray]:
        out = {name: np.array(getattr(self, name)) for name in
               ("time_s", "speed", "lane", "min_ttc_s", "min_gap_m", "follower_acc")}
        out["state"] = np.array(self.state).reshape(-1, len(STATE_FIELDS))
        return out


class Episode:
    """Drive a scenario instance frame by frame, with a tracked plan or the reference driver."""

    def __init__(self, scenario: Scenario, seed: int, ego: str = "tracker", traffic: str = "reactive"):
        self.scenario = scenario
        self.seed = int(seed)
        self.world = World(scenario, seed, ego_kind=ego, traffic=traffic)
        self.start_x = float(self.world.ego.position[0])
        self.start_lane = self.world.ego_lane
        self.log = EgoLog()
        self.done = False
        self.termination = ""
        self.error = ""  # what went wrong, for an episode ended by ``abort``
        self.goal_time_s: float | None = None
        self._exit_time: float | None = None
        self._relative_x: dict[int, float] = {}  # last seen x - ego x of every vehicle ahead at the start
        self._log_frame()
        ids, states, _ = self.world.vehicle_states()
        self._relative_x = {int(i): float(x - self.world.ego.position[0])
                            for i, x in zip(ids, states[:, 0]) if i != EGO_ID and x > self.world.ego.position[0]}

    @property
    def time_s(self) -> float:
        return self.world.time_s

    @property
    def scene(self) -> Scene:
        return self.world.scene()

    @property
    def ego_collisions(self) -> list[Collision]:
        return [c for c in self.world.collisions if EGO_ID in c.ids]

    @property
    def overtaken(self) -> int:
        """Vehicles ahead of the ego at the start that were last seen behind it."""
        return sum(dx < 0 for dx in self._relative_x.values())

    def _log_frame(self) -> None:
        ids, states, lanes = self.world.vehicle_states()
        ego_row = int(np.flatnonzero(ids == EGO_ID)[0])
        others = np.flatnonzero(ids != EGO_ID)
        for vid, dx in zip(ids[others].tolist(), (states[others, 0] - states[ego_row, 0]).tolist()):
            if vid in self._relative_x:
                self._relative_x[vid] = dx
        sizes = np.array([[v.LENGTH, v.WIDTH] for v in self.world.road.vehicles])
        ttc = time_to_collision(states[ego_row], states[others], sizes[ego_row], sizes[others])
        gap, follower_acc = self._neighbourhood(states, sizes, ego_row, others)
        self.log.time_s.append(self.time_s)
        self.log.min_gap_m.append(gap)
        self.log.follower_acc.append(follower_acc)
        self.log.state.append(states[ego_row].copy())
        self.log.speed.append(float(self.world.ego.speed))
        self.log.lane.append(int(lanes[ego_row]))
        self.log.min_ttc_s.append(ttc)

    def _neighbourhood(self, states, sizes, ego_row, others) -> tuple[float, float]:
        """Bumper gap to the nearest vehicle sharing the ego's path, and the hardest braking behind it."""
        ego = states[ego_row]
        dx = states[others, 0] - ego[0]
        overlap = np.abs(states[others, 1] - ego[1]) < (sizes[ego_row, 1] + sizes[others, 1]) / 2 + LATERAL_MARGIN_M
        gaps = np.abs(dx) - (sizes[ego_row, 0] + sizes[others, 0]) / 2
        gap = float(gaps[overlap].min()) if overlap.any() else float("inf")
        vehicles = self.world.road.vehicles
        behind = [vehicles[i] for i in others[overlap & (dx < 0) & (dx > -FOLLOWER_RANGE_M)]]
        follower_acc = min((float(v.action["acceleration"]) for v in behind), default=0.0)
        return gap, follower_acc

    def step_frame(self) -> list[Collision]:
        """Advance 0.2 s and update termination."""
        if self.done:
            raise RuntimeError("episode is over; make a new Episode to start again")
        collisions = self.world.step_frame()
        self._log_frame()
        self._check_goal()
        if any(EGO_ID in c.ids for c in collisions):
            self._finish("collision")
        elif not self.world.ego_on_road():
            self._finish("off_road")
        elif self.scenario.road == LOG_ROAD and self.goal_time_s is not None:
            self._finish("goal")
        elif self.time_s >= self.scenario.duration_s - 1e-9:
            self._finish("time_limit")
        elif self.scenario.road == "exit" and self._exit_time is None and self.world.ego.position[0] > EXIT_END + 10:
            self._finish("missed_exit")
        elif self._exit_time is not None and self.time_s - self._exit_time >= EXIT_LINGER_S:
            self._finish("exited")
        elif (self.scenario.road in MERGING_ROADS and self.scenario.goal_linger_s > 0 and self.goal_time_s is not None
              and self.time_s - self.goal_time_s >= self.scenario.goal_linger_s - 1e-9):
            self._finish("merged")
        return collisions

    def _check_goal(self) -> None:
        if self.goal_time_s is not None:
            return
        if self.scenario.road == LOG_ROAD and self.world.goal_reached():
            self.goal_time_s = self.time_s
        elif self.scenario.road in MERGING_ROADS and self.world.merged():
            self.goal_time_s = self.time_s
        elif self.scenario.road == "exit" and self.world.exited():
            self.goal_time_s = self._exit_time = self.time_s

    def _finish(self, reason: str) -> None:
        self.done, self.termination = True, reason

    def abort(self, reason: str, error: str) -> None:
        """End the episode now, as failed, for a reason outside the simulation (e.g. the predictor broke)."""
        self._finish(reason)
        self.error = error

    def execute(self, plan: Plan, duration_s: float) -> list[Collision]:
        """Track ``plan`` for ``duration_s`` (or until the episode ends); returns collisions seen."""
        ego = self.world.ego
        if not isinstance(ego, TrackingEgo):
            raise TypeError("execute() needs an episode made with ego='tracker'")
        ego.follow(plan)
        return self.advance(duration_s)

    def advance(self, duration_s: float) -> list[Collision]:
        """Step frames for ``duration_s`` with whatever the ego is doing now."""
        seen: list[Collision] = []
        for _ in range(int(round(duration_s / FRAME_DT))):
            if self.done:
                break
            seen.extend(self.step_frame())
        return seen

    def run_to_end(self) -> None:
        while not self.done:
            self.step_frame()

    def reference_time_s(self) -> float | None:
        """Time to the goal at the desired speed on an empty road (merge, lane_drop, exit, log; None on the highway).

        The ego drives from its start to where the goal's last lane change may begin (the merge zone,
        the exit lane's start) at the desired speed; the lane changes it needs take
        ``REFERENCE_LANE_CHANGE_S`` each, all but the last possibly on the way there.
        """
        layout, s = self.world.layout, self.scenario
        if s.road == LOG_ROAD:  # to the goal region's nearest point, not before its time interval opens
            earliest = min(g.time_s[0] for g in self.world.log.goal)
            return round(max(earliest, (self.world.log.goal_x() - self.start_x) / s.ego_target_speed_mps), 3)
        if s.road in MERGING_ROADS:
            zone_x, changes = layout.merge_zone_start_x, 1
        elif s.road == "exit":
            zone_x, changes = layout.exit_x[0], layout.main_lanes - self.start_lane
        else:
            return None
        drive = max(zone_x - self.start_x, 0.0) / s.ego_target_speed_mps
        return round(max(drive, (changes - 1) * REFERENCE_LANE_CHANGE_S) + REFERENCE_LANE_CHANGE_S, 3)

    def outcome(self) -> dict:
        """The episode's summary record (the ``episodes`` entries of summary.json)."""
        log = self.log.arrays()
        collision = bool(self.ego_collisions)
        mean_speed = float(log["speed"].mean())
        if self.scenario.road in (*MERGING_ROADS, LOG_ROAD):
            goal = self.goal_time_s is not None
        elif self.scenario.road == "exit":
            goal = self._exit_time is not None
        else:
            goal = self.overtaken >= HIGHWAY_OVERTAKES
        on_road = self.termination != "off_road"
        return {
            "scenario": self.scenario.name,
            **({"scene_set": self.scenario.scene_set} if self.scenario.road == LOG_ROAD else {}),
            "seed": self.seed,
            "collision": collision,
            "collided_with": [int(c.ids[1] if c.ids[0] == EGO_ID else c.ids[0]) for c in self.ego_collisions],
            "off_road": not on_road,
            "goal_reached": bool(goal),
            "success": bool(goal and not collision and on_road and not self.error),
            "termination": self.termination,
            **({"error": self.error} if self.error else {}),
            "duration_s": round(self.time_s, 3),
            "progress_m": round(float(log["state"][-1, 0] - self.start_x), 3),
            "mean_speed_mps": round(mean_speed, 3),
            "min_ttc_s": round(float(log["min_ttc_s"].min()), 3) if np.isfinite(log["min_ttc_s"].min()) else None,
            "time_to_goal_s": None if self.goal_time_s is None else round(self.goal_time_s, 3),
            "reference_time_s": self.reference_time_s(),
            "desired_speed_mps": self.scenario.ego_target_speed_mps,
            "overtaken": self.overtaken,
        }
