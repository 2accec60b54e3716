"""Candidate rough plans: lane keep / change x target-speed profiles, 5 waypoints at 1 Hz.

PDM-Closed's recipe (a few lateral choices times a few IDM speed targets)
on citsim's lane numbers: each catalogue entry pairs a lateral choice
(keep, left, right) with a speed profile: cruise at the desired speed,
hold the current one, slow, accelerate (each driven by IDM behind the
target lane's leader, or before the lane's end), brake, brake hard
(constant deceleration). The first K entries form the candidate set; a
lane change is proposed only where the target lane exists and lies next
to the ego's lane over the whole change.

"lean" keeps the lane but drifts ``lean_m`` towards the next lane on the
way to the goal lanes (where the ego is not in one and that lane lies
alongside): it shows the neighbours that the ego means to change lanes
without entering their lane, as a driver does before a zipper merge. How
they answer is what a conditional predictor can tell and a marginal one
cannot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from envs.plan import PLAN_TIMES, ROUGH_FRAME_INDEX
from envs.road import RoadLayout
from envs.scene import FRAME_DT, FUTURE_FRAMES, Scene
from planners.config import ProposalConfig

LATERAL = {"keep": 0, "left": -1, "right": 1, "lean": 0}  # lane number offset; "left" = lane number decreases
# (lateral, speed profile) in priority order: the first K form the candidate set.
CATALOGUE = (
    ("keep", "cruise"), ("keep", "hold"), ("keep", "brake"), ("left", "cruise"), ("right", "cruise"),
    ("keep", "slow"), ("keep", "hard_brake"), ("left", "slow"), ("right", "slow"), ("keep", "accelerate"),
    ("left", "accelerate"), ("right", "accelerate"), ("lean", "hold"), ("lean", "brake"), ("left", "hold"),
    ("right", "hold"),
)
FRAME_TIMES = np.arange(1, FUTURE_FRAMES + 1) * FRAME_DT  # 0.2 .. 5.0 s
ADJACENT_TOLERANCE_M = 0.5  # two lanes are neighbours where their centres are a lane width +- this apart


@dataclass(frozen=True)
class EgoState:
    """The ego now, in world coordinates."""

    position: np.ndarray  # (2,)
    velocity: np.ndarray  # (2,)
    acceleration: np.ndarray  # (2,) finite difference over the last frame
    lane: int
    length: float
    width: float

    @classmethod
    def from_scene(cls, scene: Scene) -> EgoState:
        hist, mask = scene.history[0], scene.history_mask[0]
        velocity = hist[-1, 2:4].astype(np.float64)
        acc = (velocity - hist[-2, 2:4]) / FRAME_DT if mask[-2] else np.zeros(2)
        return cls(scene.origin.astype(np.float64).copy(), velocity, acc.astype(np.float64),
                   int(scene.lane[0, -1]), float(scene.length[0]), float(scene.width[0]))


@dataclass(frozen=True)
class Proposals:
    """K candidate rough plans and what each one means."""

    rough: np.ndarray  # (K, 5, 2) world xy at 1..5 s
    keys: np.ndarray  # (K,) index into CATALOGUE (stable across cycles: warm starts)
    target_lane: np.ndarray  # (K,) lane number each candidate ends in
    target_speed: np.ndarray  # (K,) m/s

    @property
    def emergency(self) -> np.ndarray:
        """(K,) the hard-braking candidates: the refinement lets them brake beyond the comfort bounds."""
        return np.array([CATALOGUE[k][1] == "hard_brake" for k in self.keys], dtype=bool)

    @property
    def labels(self) -> list[str]:
        return [f"{CATALOGUE[k][0]}/{CATALOGUE[k][1]}" for k in self.keys]

    def __len__(self) -> int:
        return len(self.keys)


def idm_profile(v0: float, target: np.ndarray, accel: np.ndarray, gap0: np.ndarray, leader_speed: np.ndarray,
                config: ProposalConfig) -> np.ndarray:
    """(K, F) speeds of IDM followers (one per candidate) behind leaders moving at constant speed.

    ``gap0`` is each candidate's bumper gap to its leader now (inf: none), ``leader_speed`` its speed.
    """
    c = config
    v = np.full(len(target), v0, dtype=np.float64)
    gap = np.asarray(gap0, dtype=np.float64).copy()
    desired = np.maximum(target, 0.1)
    comfort = np.sqrt(np.maximum(accel, 0.1) * c.idm_comfort_decel)
    speeds = np.empty((len(target), FUTURE_FRAMES))
    for f in range(FUTURE_FRAMES):
        wanted = c.idm_min_gap_m + np.maximum(0.0, v * c.idm_time_headway_s + v * (v - leader_speed) / (2 * comfort))
        interaction = np.where(np.isfinite(gap), (wanted / np.maximum(gap, 0.5)) ** 2, 0.0)
        acc = np.maximum(accel, 0.1) * (1.0 - (v / desired) ** 4 - interaction)
        acc = np.clip(acc, -c.idm_max_decel, np.maximum(accel, 0.0))
        v_next = np.maximum(v + acc * FRAME_DT, 0.0)
        gap = gap + (leader_speed - 0.5 * (v + v_next)) * FRAME_DT
        v = speeds[:, f] = v_next
    return speeds


def leaders(scene: Scene, lanes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bumper gap (K,) and speed (K,) of the nearest vehicle ahead in each candidate's lane (inf gap: none).

    A lane's end is no leader: candidates that run past it pay the cost's road term, and the brake
    candidates stop before it.
    """
    now, lane_now = scene.current, scene.lane[:, -1].astype(np.int64)
    half = (scene.length[0] + scene.length) / 2
    ahead = (now[None, 1:, 0] > 0) & (lane_now[None, 1:] == lanes[:, None])  # (K, A-1)
    gaps = np.where(ahead, now[None, 1:, 0] - half[None, 1:], np.inf)
    if gaps.shape[1] == 0:
        return np.full(len(lanes), np.inf), np.zeros(len(lanes))
    nearest = np.argmin(gaps, axis=1)
    gap = gaps[np.arange(len(lanes)), nearest]
    return gap, np.where(np.isfinite(gap), now[1:, 2][nearest], 0.0)


def speed_profile(v0: float, target: np.ndarray, accel: np.ndarray, decel: np.ndarray) -> np.ndarray:
    """(K, F) speeds ramping linearly from ``v0`` to each target at the given rates."""
    change = np.clip(target[:, None] - v0, -decel[:, None] * FRAME_TIMES, accel[:, None] * FRAME_TIMES)
    return np.maximum(v0 + change, 0.0)


def distance_along(v0: float, speeds: np.ndarray) -> np.ndarray:
    """(K, F) distance travelled at each frame (trapezoidal rule from ``v0``)."""
    previous = np.concatenate([np.full((len(speeds), 1), v0), speeds[:, :-1]], axis=1)
    return np.cumsum(0.5 * (previous + speeds) * FRAME_DT, axis=1)


def lateral_path(layout: RoadLayout, ego: EgoState, lane: int, xs: np.ndarray, duration_s: float,
                 offset_m: float = 0.0) -> np.ndarray:
    """(F,) y that blends from the ego's offset to ``offset_m`` off lane ``lane``'s centre over ``duration_s``."""
    u = np.clip(FRAME_TIMES / duration_s, 0.0, 1.0)
    blend = u * u * (3.0 - 2.0 * u)
    offset_now = ego.position[1] - float(layout.lane_centre_y(lane, ego.position[0]))
    return layout.lane_centre_y(lane, xs) + offset_now * (1.0 - blend) + offset_m * blend


def lean_offset(layout: RoadLayout, ego: EgoState, xs: np.ndarray, goal_lanes: np.ndarray, lean_m: float) -> float:
    """The signed y offset (m) of a lean towards the goal lanes; 0 where the ego is in one or no lane is alongside."""
    if ego.lane in goal_lanes:
        return 0.0
    nearest = int(goal_lanes[np.argmin(np.abs(goal_lanes - ego.lane))])
    towards = ego.lane + int(np.sign(nearest - ego.lane))
    if not lane_change_allowed(layout, ego.lane, towards, xs, float(FRAME_TIMES[-1])):
        return 0.0
    side = np.sign(float(layout.lane_centre_y(towards, ego.position[0]) - layout.lane_centre_y(ego.lane, ego.position[0])))
    return float(side * lean_m)


def lane_change_allowed(layout: RoadLayout, from_lane: int, to_lane: int, xs: np.ndarray, alongside_s: float) -> bool:
    """``to_lane`` exists at every waypoint and lies next to ``from_lane`` for the first ``alongside_s``."""
    if to_lane < 0 or to_lane > layout.main_lanes:
        return False
    if not all(layout.lane_exists(to_lane, float(x)) for x in xs[ROUGH_FRAME_INDEX]):
        return False
    during = xs[FRAME_TIMES <= alongside_s + 1e-9]
    gap = np.abs(layout.lane_centre_y(to_lane, during) - layout.lane_centre_y(from_lane, during))
    return bool(np.all(np.abs(gap - layout.lane_width) <= ADJACENT_TOLERANCE_M))


def crossing_s(layout: RoadLayout, from_lane: int, to_lane: int, xs: np.ndarray, ys: np.ndarray) -> float:
    """When a path (F,) first lies nearer ``to_lane``'s centre than ``from_lane``'s: it has crossed into
    ``to_lane`` (an exit lane that ends after that is reached); the last frame's time if never."""
    nearer = np.abs(ys - layout.lane_centre_y(to_lane, xs)) < np.abs(ys - layout.lane_centre_y(from_lane, xs))
    return float(FRAME_TIMES[np.argmax(nearer)] if nearer.any() else FRAME_TIMES[-1])


def change_duration(layout: RoadLayout, ego: EgoState, lane: int, config: ProposalConfig) -> float:
    """A lane change lasts ``lane_change_s`` for a full lane width, less when the ego is already partway."""
    remaining = abs(float(layout.lane_centre_y(lane, ego.position[0])) - ego.position[1]) / layout.lane_width
    return config.lane_change_s * float(np.clip(remaining, 0.4, 1.0))


def _targets(profile: str, v0: float, desired: float, c: ProposalConfig) -> tuple[float, float, float, bool]:
    """(target speed, acceleration rate, deceleration rate, follows the leader with IDM) of a speed profile."""
    limit = c.speed_limit_mps
    return {
        "cruise": (desired, c.cruise_accel, c.cruise_decel, True),
        "hold": (max(v0, 1.0), c.cruise_accel, c.cruise_decel, True),
        "slow": (c.slow_factor * desired, c.cruise_accel, c.cruise_decel, True),
        "accelerate": (min(desired + c.accelerate_extra_mps, limit), c.accelerate_accel, c.cruise_decel, True),
        "brake": (0.0, 0.0, c.brake_decel, False),
        "hard_brake": (0.0, 0.0, c.hard_brake_decel, False),
    }[profile]


def propose(scene: Scene, layout: RoadLayout, desired_speed: float, config: ProposalConfig,
            goal_lanes: np.ndarray) -> Proposals:
    """The candidate set for the ego of ``scene`` (world coordinates); ``goal_lanes``: where the route ends."""
    if not 1 <= config.num_candidates <= len(CATALOGUE):
        raise ValueError(f"proposal.num_candidates must be in [1, {len(CATALOGUE)}], got {config.num_candidates}")
    ego = EgoState.from_scene(scene)
    keys = np.arange(config.num_candidates)
    v0 = float(np.hypot(*ego.velocity))
    params = np.array([_targets(CATALOGUE[k][1], v0, desired_speed, config) for k in keys])
    lanes = ego.lane + np.array([LATERAL[CATALOGUE[k][0]] for k in keys])
    gap, leader_speed = leaders(scene, lanes)
    follows = params[:, 3].astype(bool)
    speeds = np.where(follows[:, None], idm_profile(v0, params[:, 0], params[:, 1], gap, leader_speed, config),
                      speed_profile(v0, params[:, 0], params[:, 1], params[:, 2]))
    xs = ego.position[0] + distance_along(v0, speeds)  # (K, F)
    rough, kept = [], []
    for i, key in enumerate(keys):
        lateral = LATERAL[CATALOGUE[key][0]]
        duration = change_duration(layout, ego, int(lanes[i]), config) if lateral else config.recentre_s
        offset = 0.0
        if CATALOGUE[key][0] == "lean":
            offset, duration = lean_offset(layout, ego, xs[i], goal_lanes, config.lean_m), config.lean_s
            if not offset:
                continue
        ys = lateral_path(layout, ego, int(lanes[i]), xs[i], duration, offset)
        if lateral and not lane_change_allowed(layout, ego.lane, int(lanes[i]), xs[i],
                                               crossing_s(layout, ego.lane, int(lanes[i]), xs[i], ys)):
            continue
        rough.append(np.stack([xs[i], ys], axis=1)[ROUGH_FRAME_INDEX])
        kept.append(i)
    kept = np.array(kept, dtype=np.int64)
    return Proposals(np.array(rough).reshape(-1, len(PLAN_TIMES), 2), keys[kept], lanes[kept], params[kept, 0])
