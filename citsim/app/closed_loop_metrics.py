"""Closed-loop episode metrics: the benchmark's score with range, and nuPlan's closed-loop score adapted to highway driving.

Every metric is defined in docs/metrics.md. The functions below are pure
functions on per-frame arrays (5 Hz) so they can be checked on constructed
trajectories; ``episode_metrics`` gathers those arrays from a finished
``envs.episode.Episode`` plus the planner's statistics and returns one
flat, JSON-ready record.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

from envs.ego import EGO_ID
from envs.episode import Episode
from envs.measures import LATERAL_MARGIN_M
from envs.scene import FRAME_DT
from envs.world import OBSTACLE_ID

# nuPlan's bounds and weights.
TTC_BOUND_S = 0.95
TTC_HORIZON_S = 3.0
STOPPED_SPEED_MPS = 5e-3  # nuPlan ignores TTC while the ego stands still
COMFORT_BOUNDS = {
    "lon_acc_max_mps2": 2.40,  # longitudinal acceleration in [-4.05, 2.40]
    "lon_acc_min_mps2": -4.05,
    "lat_acc_abs_mps2": 4.89,
    "jerk_abs_mps3": 8.37,
    "lon_jerk_abs_mps3": 4.13,
    "yaw_rate_abs_rps": 0.95,
    "yaw_acc_abs_rps2": 1.93,
}
OVERSPEED_SCALE_MPS = 2.23  # nuPlan's max_overspeed_value_threshold
MAKING_PROGRESS_MIN_RATIO = 0.2
WRONG_WAY_HALF_M, WRONG_WAY_ZERO_M = 2.0, 6.0  # backwards travel within a 1 s window
WEIGHTS = {"progress": 5.0, "ttc": 5.0, "speed_limit": 4.0, "comfort": 2.0}
STATIC_OBJECT_MULTIPLIER = 0.5  # an at-fault collision with a static object (nuPlan); 0 with a vehicle

# Savitzky-Golay smoothing of the 5 Hz ego states before differentiating.
SG_WINDOW = 7  # frames (1.4 s)
SG_ORDER = 2
FAULT_WINDOW_FRAMES = 5  # fault is judged on the last second before contact
HARD_BRAKE_MPS2 = 3.0  # a follower braking harder than this counts as imposed hard braking
DISCOMFORT_SCALE_S = 10.0  # the score loses 1/10 for every second of hard braking imposed on followers


def savgol_derivative(y: np.ndarray, dt: float, deriv: int) -> np.ndarray:
    """``deriv``-th time derivative of a 5 Hz series along axis 0, Savitzky-Golay smoothed.

    Series shorter than the window use the longest odd window that fits
    (at least ``SG_ORDER + 1`` samples); shorter still gives zeros.
    """
    y = np.asarray(y, dtype=np.float64)
    n = len(y)
    window = min(SG_WINDOW, n if n % 2 else n - 1)
    if window <= SG_ORDER:
        return np.zeros_like(y)
    return savgol_filter(y, window, SG_ORDER, deriv=deriv, delta=dt, axis=0, mode="interp")


def comfort(states: np.ndarray, dt: float = FRAME_DT) -> dict[str, float | bool]:
    """nuPlan's comfort quantities from (T, 5) ego states x, y, vx, vy, heading, and whether all are in bounds."""
    velocity = states[:, 2:4]
    heading = np.unwrap(states[:, 4])
    forward = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    left = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    acc = savgol_derivative(velocity, dt, 1)
    jerk = savgol_derivative(velocity, dt, 2)
    lon_acc = np.sum(acc * forward, axis=1)
    lat_acc = np.sum(acc * left, axis=1)
    lon_jerk = savgol_derivative(lon_acc, dt, 1)
    yaw_rate = savgol_derivative(heading, dt, 1)
    yaw_acc = savgol_derivative(heading, dt, 2)
    values = {
        "lon_acc_max_mps2": float(lon_acc.max(initial=0.0)),
        "lon_acc_min_mps2": float(lon_acc.min(initial=0.0)),
        "lat_acc_abs_mps2": float(np.abs(lat_acc).max(initial=0.0)),
        "jerk_abs_mps3": float(np.linalg.norm(jerk, axis=1).max(initial=0.0)),
        "lon_jerk_abs_mps3": float(np.abs(lon_jerk).max(initial=0.0)),
        "yaw_rate_abs_rps": float(np.abs(yaw_rate).max(initial=0.0)),
        "yaw_acc_abs_rps2": float(np.abs(yaw_acc).max(initial=0.0)),
    }
    ok = all(values[k] <= bound for k, bound in COMFORT_BOUNDS.items() if k != "lon_acc_min_mps2")
    ok = ok and values["lon_acc_min_mps2"] >= COMFORT_BOUNDS["lon_acc_min_mps2"]
    return {**values, "comfortable": bool(ok)}


def ttc_within_bound(ttc_s: np.ndarray, speed: np.ndarray) -> tuple[bool, float | None]:
    """Whether the constant-velocity TTC stays >= 0.95 s while the ego moves; and its minimum within 3 s.

    ``ttc_s`` is the per-frame time until the ego reaches a vehicle on its
    path at current velocities (``envs.measures.time_to_collision``, inf
    when nothing closes in); values beyond the 3 s projection horizon count
    as no conflict.
    """
    ttc = np.where(np.asarray(speed) > STOPPED_SPEED_MPS, np.asarray(ttc_s, dtype=np.float64), np.inf)
    ttc = np.where(ttc <= TTC_HORIZON_S, ttc, np.inf)
    lowest = float(ttc.min(initial=np.inf))
    return bool(lowest >= TTC_BOUND_S), (lowest if np.isfinite(lowest) else None)


def speed_limit_compliance(speed: np.ndarray, limit: np.ndarray, dt: float = FRAME_DT) -> tuple[float, float]:
    """nuPlan's score 1 - (time-integrated overspeed) / (2.23 m/s x duration), in [0, 1]; and the worst overspeed."""
    over = np.maximum(np.asarray(speed) - np.asarray(limit), 0.0)
    duration = max(len(over) * dt, dt)
    return float(np.clip(1.0 - over.sum() * dt / (OVERSPEED_SCALE_MPS * duration), 0.0, 1.0)), float(over.max(initial=0.0))


def driving_direction_compliance(x: np.ndarray, dt: float = FRAME_DT) -> float:
    """1, 0.5 or 0 as the largest backwards travel along the road within any 1 s is < 2 m, < 6 m, or more."""
    x = np.asarray(x, dtype=np.float64)
    lag = int(round(1.0 / dt))
    if len(x) <= 1:
        return 1.0
    lag = min(lag, len(x) - 1)
    backwards = float(np.maximum(x[:-lag] - x[lag:], 0.0).max(initial=0.0))
    return 1.0 if backwards < WRONG_WAY_HALF_M else 0.5 if backwards < WRONG_WAY_ZERO_M else 0.0


def collision_at_fault(ego: np.ndarray, other: np.ndarray, ego_size, other_size) -> tuple[bool, str]:
    """Who caused a vehicle-vehicle collision, from both (K, 5) tracks over the last frames before contact.

    If the two already shared a path (overlapped laterally) when the window
    starts, it is a longitudinal conflict and the rear vehicle is at fault:
    the ego when the other is ahead ("ego_rear_ended_other"), not when the
    ego is hit from behind ("rear_ended"). Otherwise one of them moved
    laterally into the other's path, and the one that moved more towards the
    other is at fault ("ego_cut_in" / "other_cut_in"; a tie blames the ego).
    """
    half_widths = (float(ego_size[1]) + float(other_size[1])) / 2 + LATERAL_MARGIN_M
    dy0 = other[0, 1] - ego[0, 1]
    if abs(dy0) < half_widths:
        ahead = other[-1, 0] > ego[-1, 0]
        return bool(ahead), "ego_rear_ended_other" if ahead else "rear_ended"
    towards = np.sign(dy0)
    ego_move = (ego[-1, 1] - ego[0, 1]) * towards
    other_move = (other[0, 1] - other[-1, 1]) * towards
    at_fault = bool(ego_move >= other_move)
    return at_fault, "ego_cut_in" if at_fault else "other_cut_in"


def follower_braking(follower_acc: np.ndarray, dt: float = FRAME_DT) -> tuple[float, float]:
    """Hardest deceleration (m/s^2, >= 0) of vehicles just behind the ego, and seconds they brake beyond 3 m/s^2."""
    decel = np.maximum(-np.asarray(follower_acc, dtype=np.float64), 0.0)
    return float(decel.max(initial=0.0)), float(np.count_nonzero(decel > HARD_BRAKE_MPS2) * dt)


def progress_ratio(progress_m: float, reference_m: float) -> float:
    """Ego progress over the reference's, clipped to [0, 1] (1 when the reference hardly moved)."""
    if reference_m <= 1.0:
        return 1.0
    return float(np.clip(progress_m / reference_m, 0.0, 1.0))


def range_score(m: dict) -> float:
    """The benchmark's score in [0, 1]: success-weighted time to goal (highway: speed) x discomfort caused.

    Merge, lane drop, exit: success x min(1, reference time / time to goal), the reference being
    the time to goal at the desired speed on an empty road; highway: min(1, mean speed / desired
    speed). Times ``max(0, 1 - follower_hard_brake_s / 10 s)``. An error, an at-fault collision or
    leaving the road scores 0. A row's score depends on nothing but its own episode.
    """
    if m.get("error") or m["at_fault_collision"] or m["off_road"]:
        return 0.0
    if m["reference_time_s"] is None:
        efficiency = min(1.0, m["mean_speed_mps"] / m["desired_speed_mps"])
    elif not m["success"]:
        return 0.0
    else:
        efficiency = min(1.0, m["reference_time_s"] / max(m["time_to_goal_s"], 1e-9))
    return float(efficiency * max(0.0, 1.0 - m["follower_hard_brake_s"] / DISCOMFORT_SCALE_S))


def episode_score(m: dict) -> float:
    """nuPlan's combination: product of the multipliers times the weighted mean of the scored metrics.

    An episode that ended in an error (its predictor broke the contract) scores 0.
    """
    if m.get("error"):
        return 0.0
    if m["at_fault_collision"]:
        collision = STATIC_OBJECT_MULTIPLIER if m["collision_kind"] == "obstacle" else 0.0
    else:
        collision = 1.0
    multiplier = collision * (0.0 if m["off_road"] else 1.0) * m["driving_direction"] * (
        1.0 if m["progress_ratio"] >= MAKING_PROGRESS_MIN_RATIO else 0.0)
    scored = {"progress": m["progress_ratio"], "ttc": float(m["ttc_within_bound"]),
              "speed_limit": m["speed_limit_compliance"], "comfort": float(m["comfortable"])}
    weighted = sum(WEIGHTS[k] * v for k, v in scored.items()) / sum(WEIGHTS.values())
    return float(multiplier * weighted)


def with_reference_progress(m: dict, reference_m: float, reference: str) -> dict:
    """A copy of ``m`` with progress measured against ``reference_m`` (named ``reference``), nuPlan-rescored."""
    out = dict(m, progress_reference=reference, progress_ratio=round(progress_ratio(m["progress_m"], reference_m), 4))
    out["making_progress"] = out["progress_ratio"] >= MAKING_PROGRESS_MIN_RATIO
    out["nuplan_score"] = round(episode_score(out), 4)
    return out


# --- gathering the arrays from an episode ----------------------------------------------------------
def _collisions(episode: Episode) -> tuple[bool, str]:
    """At fault in any of the ego's collisions, and the kind of the decisive one."""
    world = episode.world
    kinds = []
    for collision in episode.ego_collisions:
        other = collision.ids[1] if collision.ids[0] == EGO_ID else collision.ids[0]
        if other == OBSTACLE_ID:
            kinds.append((True, "obstacle"))
            continue
        try:
            scene = world.history.scene(world.time_s, np.array([EGO_ID, other]))
        except KeyError:  # the other vehicle is no longer tracked: blame the ego
            kinds.append((True, "unknown"))
            continue
        pre = slice(-1 - FAULT_WINDOW_FRAMES, -1)  # the frames before the contact frame
        valid = scene.history_mask[0, pre] & scene.history_mask[1, pre]
        if not valid.any():  # no shared history: blame the ego
            kinds.append((True, "unknown"))
            continue
        tracks = scene.history[:, pre][:, valid].astype(np.float64)
        sizes = np.stack([scene.length, scene.width], axis=1)
        kinds.append(collision_at_fault(tracks[0], tracks[1], sizes[0], sizes[1]))
    if not kinds:
        return False, ""
    at_fault = [k for k in kinds if k[0]]
    return (True, at_fault[0][1]) if at_fault else (False, kinds[0][1])


def _speed_limits(episode: Episode, states: np.ndarray) -> np.ndarray:
    """The speed limit of the lane closest to the ego at every frame (one network look-up per frame)."""
    network = episode.world.road.network
    limits = [network.get_lane(network.get_closest_lane_index(s[:2], s[4])).speed_limit for s in states]
    return np.array([np.inf if v is None else v for v in limits], dtype=np.float64)


def episode_metrics(episode: Episode, stats: dict) -> dict:
    """Every per-episode metric of docs/metrics.md: the score, and nuPlan's against the target-speed reference.

    ``stats`` is the planner's {"latency_ms": [...], "fallbacks": n, "cycles": n}.
    Progress is first rated against driving at the ego's desired speed for
    the episode's duration; ``with_reference_progress`` re-rates it against
    the oracle when the oracle ran the same seed.
    """
    if not episode.done:
        raise ValueError("episode_metrics needs a finished episode (run it to its end first)")
    outcome = episode.outcome()
    log = episode.log.arrays()
    contact = len(log["time_s"]) - 1 if outcome["collision"] else len(log["time_s"])
    states, speed = log["state"][:max(contact, 1)], log["speed"][:max(contact, 1)]
    at_fault, kind = _collisions(episode)
    ttc_ok, ttc_min = ttc_within_bound(log["min_ttc_s"][:len(speed)], speed)
    speed_score, overspeed = speed_limit_compliance(speed, _speed_limits(episode, states))
    decel, hard_brake_s = follower_braking(log["follower_acc"])
    latency = np.asarray(stats.get("latency_ms", []), dtype=np.float64)
    gaps = log["min_gap_m"][np.isfinite(log["min_gap_m"])]
    m = {
        "scenario": outcome["scenario"], **({"scene_set": outcome["scene_set"]} if "scene_set" in outcome else {}),
        "seed": outcome["seed"], "termination": outcome["termination"],
        "error": outcome.get("error", ""),
        "duration_s": outcome["duration_s"], "success": outcome["success"], "goal_reached": outcome["goal_reached"],
        "time_to_goal_s": outcome["time_to_goal_s"], "reference_time_s": outcome["reference_time_s"],
        "desired_speed_mps": outcome["desired_speed_mps"],
        "collision": outcome["collision"], "collided_with": outcome["collided_with"],
        "at_fault_collision": at_fault, "collision_kind": kind, "off_road": outcome["off_road"],
        "driving_direction": driving_direction_compliance(log["state"][:, 0]),
        "progress_m": outcome["progress_m"], "mean_speed_mps": outcome["mean_speed_mps"],
        "ttc_within_bound": ttc_ok, "min_ttc_s": None if ttc_min is None else round(ttc_min, 3),
        "speed_limit_compliance": round(speed_score, 4), "max_overspeed_mps": round(overspeed, 3),
        "min_gap_m": round(float(gaps.min()), 3) if len(gaps) else None,
        "follower_max_decel_mps2": round(decel, 3), "follower_hard_brake_s": round(hard_brake_s, 2),
        "latency_p50_ms": round(float(np.percentile(latency, 50)), 3) if len(latency) else None,
        "latency_p95_ms": round(float(np.percentile(latency, 95)), 3) if len(latency) else None,
        "latency_max_ms": round(float(latency.max()), 3) if len(latency) else None,
        "fallbacks": int(stats.get("fallbacks", 0)), "cycles": int(stats.get("cycles", 0)),
    }
    m.update({k: round(v, 3) if isinstance(v, float) else v for k, v in comfort(states).items()})
    target_progress = episode.scenario.ego_target_speed_mps * outcome["duration_s"]
    m = with_reference_progress(m, target_progress, "target_speed")
    m["score"] = round(range_score(m), 4)
    return m
