"""Dataset collection: factual episodes and counterfactual branches, as PiP-style samples.

An episode's ego is driven either by the reference IDM/MOBIL driver or by
the tracker following randomly sampled rough plans, so ego futures are
diverse, or, with an ``EgoDriver`` (``ego_planner``, e.g.
``planners.candidates.PlannerDriver``), by the tracker following a planner's
choices: on-policy data, whose states are the ones that planner reaches. Every ``stride``-th frame with 3 s of history and 5 s of future
becomes a sample. With ``counterfactual = M``, the world is cloned every
``branch_every`` frames and rolled forward M times, each with a different
rough plan: the same history with several ego futures and the true reaction
of every target to each. A branch's plan is random (``random_plan``) or, with
probability ``candidate_share``, one of the candidates a planner proposes in
that state (a ``PlanSource``, e.g. ``planners.candidates.candidate_plans``):
the kind of plan a conditional predictor is asked about in closed loop.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from envs.dataset import DEFAULT_MAX_AGENTS, sample_fields
from envs.ego import EGO_ID, TrackingEgo
from envs.area import DEFAULT_LATERAL_M, PredictionArea
from envs.episode import Episode
from envs.labels import LOOKBACK_S, check_rule, maneuver_labels
from envs.plan import PLAN_TIMES, ROUGH_FRAME_INDEX, Plan
from envs.scenarios import Scenario
from envs.scene import FRAME_HZ, FUTURE_FRAMES, HISTORY_FRAMES, Scene
from envs.world import OBSTACLE_ID, World


LABEL_LOOKBACK_FRAMES = int(round(LOOKBACK_S * FRAME_HZ))
PlanSource = Callable[[World], Sequence[Plan]]  # the candidate plans for the ego of a world, now (at least one)


class EgoDriver(Protocol):
    """Drives a collection episode's factual ego: asked every ``period_s`` for the plan to track from now."""

    period_s: float

    def __call__(self, episode: Episode) -> Plan: ...


@dataclass(frozen=True)
class CollectConfig:
    max_agents: int = DEFAULT_MAX_AGENTS
    area_ahead_m: float = 50.0  # targets: within this far ahead of the ego ...
    area_behind_m: float = 50.0  # ... or behind it ...
    area_lateral_m: float = DEFAULT_LATERAL_M  # ... and less than this far to either side
    stride: int = 2  # frames between factual samples
    counterfactual: int = 0  # branches per branching state (0: factual only)
    branch_every: int = 10  # frames between branching states
    reference_share: float = 0.5  # share of episodes driven by the reference IDM/MOBIL ego
    replan_s: tuple[float, float] = (1.0, 2.5)  # random-plan ego: time between new plans
    labels: str = "cue"  # maneuver label rule (envs.labels.LABEL_RULES)
    history_noise_m: float = 0.0  # sensor noise: N(0, this) on the other vehicles' history x and y
    candidate_share: float = 0.0  # share of branches that follow one of a PlanSource's candidates, not a random plan
    ego_planner: str = ""  # the planner whose EgoDriver drives the non-reference egos ("": random plans)

    def __post_init__(self):
        check_rule(self.labels)
        if not self.history_noise_m >= 0:
            raise ValueError(f"history noise must be >= 0 m, got {self.history_noise_m}")
        for name in ("candidate_share", "reference_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name.replace('_', ' ')} must be in [0, 1], got {getattr(self, name)}")

    @property
    def area(self) -> PredictionArea:
        return PredictionArea(self.area_ahead_m, self.area_behind_m, lateral_m=self.area_lateral_m)


def random_plan(world: World, rng: np.random.Generator) -> Plan:
    """A rough plan for the tracker: a random lane (current or adjacent) and target speed."""
    ego, layout = world.ego, world.layout
    x, speed = float(ego.position[0]), float(ego.speed)
    lane = world.ego_lane
    lanes = [lane] + [k for k in (lane - 1, lane + 1)
                      if layout.lane_change_allowed(lane, k, x + speed) and layout.lane_change_allowed(lane, k, x + 3 * speed)]
    target_lane = int(rng.choice(lanes))
    target_speed = float(np.clip(speed + rng.uniform(-8.0, 6.0), 0.0, 35.0))
    ramp_s = rng.uniform(2.0, 4.0)
    t = PLAN_TIMES
    # distance under a linear speed ramp to target_speed over ramp_s, constant afterwards
    distance = speed * t + (target_speed - speed) * np.where(t < ramp_s, t * t / (2 * ramp_s), t - ramp_s / 2)
    xs = x + distance
    change_s = rng.uniform(3.0, 5.0)
    u = np.minimum(t / change_s, 1.0)
    smooth = u * u * (3 - 2 * u)
    y_now = float(ego.position[1])
    y_keep = layout.lane_centre_y(lane, xs)
    y_target = layout.lane_centre_y(target_lane, xs)
    ys = np.where(target_lane == lane, y_keep, y_now + (y_target - y_now) * smooth)
    return Plan(np.stack([xs, ys], axis=1), t, label=f"random lane {target_lane} at {target_speed:.1f} m/s")


def _tracks(frames: list[tuple[np.ndarray, np.ndarray, np.ndarray]], ids: np.ndarray):
    """Dense (A, T, 5) states, (A, T) lanes and validity of ``ids`` over recorded frames."""
    a, t = len(ids), len(frames)
    states = np.zeros((a, t, 5))
    lanes = np.full((a, t), -1, np.int8)
    valid = np.zeros((a, t), bool)
    slot = {int(v): i for i, v in enumerate(ids)}
    for f, (fids, fstates, flanes) in enumerate(frames):
        for row, vid in enumerate(fids.tolist()):
            i = slot.get(vid)
            if i is not None:
                states[i, f], lanes[i, f], valid[i, f] = fstates[row], flanes[row], True
    return states, lanes, valid


def build_sample(scene: Scene, past, future, config: CollectConfig, seed: int, frame: int, branch: int,
                 group: int, crash_frames: dict[int, int], crashed: bool,
                 ego_plan: np.ndarray) -> dict[str, np.ndarray]:
    """One sample from a Scene, the frames up to it (``past``) and the 25 after it (``future``).

    ``crash_frames``: the first crash frame of each vehicle that crashed by the end of the future;
    ``crashed``: whether anyone crashed within it; ``ego_plan`` (5, 2): world waypoints of the plan the
    ego tracked over this future (a factual sample's: its true future at 1 Hz). A crashed vehicle's
    maneuver labels read its frames before the crash only.
    """
    a = config.max_agents
    n = min(scene.num_agents, a)
    ids = scene.ids[:n]
    frames = past + future
    t_now = len(past) - 1
    states, lanes, valid = _tracks(frames, ids)
    speed = np.hypot(states[..., 2], states[..., 3])
    crash_at = np.array([crash_frames.get(int(i), np.iinfo(np.int64).max) for i in ids], np.int64)
    column_frame = frame - t_now + np.arange(len(frames))
    before_crash = valid & (column_frame[None] < crash_at[:, None])
    lateral, longitudinal = maneuver_labels(lanes, states[..., 1], speed, before_crash, t_now, FRAME_HZ,
                                            config.labels)

    fut = np.zeros((a, FUTURE_FRAMES, 2), np.float32)
    fut_mask = np.zeros((a, FUTURE_FRAMES), bool)
    fut[:n] = states[:, t_now + 1:t_now + 1 + FUTURE_FRAMES, :2] - scene.origin
    fut_mask[:n] = valid[:, t_now + 1:t_now + 1 + FUTURE_FRAMES]
    fut[~fut_mask] = 0.0

    def pad(array, fill=0):
        out = np.full((a, *array.shape[1:]), fill, array.dtype)
        out[:n] = array[:n]
        return out

    history_mask = pad(scene.history_mask, False)
    history = pad(scene.history)
    if config.history_noise_m:  # one draw per history: every branch of a branching state sees the same
        noise = np.random.default_rng([seed, frame, 13]).normal(0.0, config.history_noise_m, history[1:, :, :2].shape)
        history[1:, :, :2] += np.where(history_mask[1:, :, None], noise, 0.0).astype(history.dtype)
    current = scene.history[:n, -1]
    lane_now = scene.lane[:n, -1].astype(int)
    in_area = config.area.contains(current[:, 0], lane_now, lane_now[0], current[:, 1])
    is_target = np.zeros(a, bool)
    is_target[:n] = in_area & history_mask[:n].all(1) & fut_mask[:n].all(1) & (ids != EGO_ID)
    return {
        "origin": scene.origin,
        "agent_id": pad(ids.astype(np.int64), -1),
        "agent_mask": pad(np.ones(n, bool), False),
        "is_target": is_target,
        "history": history,
        "history_mask": history_mask,
        "lane": pad(scene.lane, -1),
        "size": pad(np.stack([scene.length, scene.width], 1)),
        "future": fut,
        "future_mask": fut_mask,
        "lateral_maneuver": pad(lateral),
        "longitudinal_maneuver": pad(longitudinal),
        "episode_seed": np.int64(seed),
        "frame": np.int32(frame),
        "branch": np.int16(branch),
        "group": np.int64(group),
        "branch_crashed": np.bool_(crashed),
        "crashed": pad(crash_at <= frame + FUTURE_FRAMES),
        "clean_future": pad(np.clip(crash_at - frame - 1, 0, FUTURE_FRAMES).astype(np.int8)),
        "ego_plan": (np.asarray(ego_plan, np.float64) - scene.origin).astype(np.float32),
    }


def _use_tracker(world: World) -> TrackingEgo:
    """Swap the ego for a tracker at the same state (a branch's plans need one)."""
    old = world.ego
    if isinstance(old, TrackingEgo):
        return old
    ego = TrackingEgo(world.road, old.position.copy(), old.heading, old.speed, dt=world.dt)
    world.road.vehicles[world.road.vehicles.index(old)] = ego
    world.ego = ego
    return ego


def _roll_branch(world: World, plan: Plan) -> list:
    """Run ``world`` 25 frames with the ego tracking ``plan``; the frames recorded."""
    _use_tracker(world).follow(plan)
    frames = []
    for _ in range(FUTURE_FRAMES):
        world.step_frame()
        frames.append(world.vehicle_states())
    return frames


def _crashes(world: World, now: int) -> tuple[dict[int, int], bool]:
    """For a sample at frame ``now``: the first crash frame of each vehicle of ``world`` that crashed by
    the end of its future (obstacles are not vehicles), and whether anyone crashed within that future."""
    end = now + FUTURE_FRAMES
    first: dict[int, int] = {}
    for c in world.collisions:
        f = round(c.time_s * FRAME_HZ)
        for i in c.ids:
            if f <= end and i != OBSTACLE_ID:
                first[i] = min(first.get(i, f), f)
    return first, any(now < round(c.time_s * FRAME_HZ) <= end for c in world.collisions)


def collect_episode(scenario: Scenario, seed: int, config: CollectConfig, candidates: PlanSource | None = None,
                    driver: EgoDriver | None = None) -> tuple[list[dict], list[float], int]:
    """All samples of one episode, plus the counterfactual spread (m) per target and crashed-branch count.

    The spread of a target at a branching state is the largest distance
    between its positions at 5 s in two branches where nobody crashed.
    ``candidates`` is needed when ``config.candidate_share`` > 0, ``driver`` (``config.ego_planner``'s)
    when ``config.ego_planner`` is set.
    """
    if config.candidate_share and candidates is None:
        raise ValueError(f"candidate share {config.candidate_share} needs a source of candidate plans")
    if bool(config.ego_planner) != (driver is not None):
        raise ValueError(f"ego planner {config.ego_planner!r} and driver {driver!r}: give both or neither")
    rng = np.random.default_rng([seed, 7])
    use_reference = rng.random() < config.reference_share
    episode = Episode(scenario, seed, ego="idm" if use_reference else "tracker")
    world = episode.world
    frames = [world.vehicle_states()]
    scenes = {0: world.scene()}
    branch_samples, spreads, crashed_branches = [], [], 0
    next_plan_at = 0.0
    driver_frames = max(1, round(driver.period_s * FRAME_HZ)) if driver is not None else 0
    while not episode.done:
        t = world.frame
        if t >= HISTORY_FRAMES - 1 and config.counterfactual and t % config.branch_every == 0:
            out = _branches(world, frames, scenes[t], config, seed, rng, candidates)
            branch_samples += out[0]
            spreads += out[1]
            crashed_branches += out[2]
        if not use_reference and driver is not None and t % driver_frames == 0:
            world.ego.follow(driver(episode))
        elif not use_reference and driver is None and episode.time_s >= next_plan_at:
            world.ego.follow(random_plan(world, rng))
            next_plan_at = episode.time_s + rng.uniform(*config.replan_s)
        episode.step_frame()
        frames.append(world.vehicle_states())
        scenes[world.frame] = world.scene()

    samples = []
    last = len(frames) - 1
    for t in range(HISTORY_FRAMES - 1, last - FUTURE_FRAMES + 1, config.stride):
        future = frames[t + 1:t + 1 + FUTURE_FRAMES]
        samples.append(build_sample(scenes[t], _label_past(frames, t), future, config, seed, t, -1, _group(seed, t),
                                    *_crashes(world, t), _ego_waypoints(future)))
    return samples + branch_samples, spreads, crashed_branches


def _ego_waypoints(future: list) -> np.ndarray:
    """World xy (5, 2) of the ego at the plan's 1 Hz waypoint frames of recorded ``future`` frames."""
    return np.array([f[1][np.flatnonzero(f[0] == EGO_ID)[0], :2] for f in (future[i] for i in ROUGH_FRAME_INDEX)])


def _label_past(frames: list, t: int) -> list:
    """The recorded frames up to ``t`` that the maneuver labels can look at, not the whole episode."""
    return frames[max(0, t - LABEL_LOOKBACK_FRAMES):t + 1]


def _group(seed: int, frame: int) -> int:
    return seed * 100_000 + frame


def _branch_plans(world: World, config: CollectConfig, rng: np.random.Generator,
                  candidates: PlanSource | None) -> list[Plan]:
    """The plans of a state's branches: each, with probability ``config.candidate_share``, one of the
    candidates not yet taken (drawn uniformly), else a random plan. At share 0 nothing is drawn for the
    choice, so such files stay what they were before candidates existed."""
    options = list(candidates(world)) if config.candidate_share else []
    plans = []
    for _ in range(config.counterfactual):
        if options and rng.random() < config.candidate_share:
            plans.append(options.pop(int(rng.integers(len(options)))))
        else:
            plans.append(random_plan(world, rng))
    return plans


def _branches(world: World, frames, scene: Scene, config: CollectConfig, seed: int, rng: np.random.Generator,
              candidates: PlanSource | None):
    samples, finals, crashed_count = [], [], 0
    for m, plan in enumerate(_branch_plans(world, config, rng, candidates)):
        branch = world.clone()
        future = _roll_branch(branch, plan)
        crash_frames, crashed = _crashes(branch, world.frame)
        crashed_count += crashed
        sample = build_sample(scene, _label_past(frames, world.frame), future, config, seed, world.frame, m,
                              _group(seed, world.frame), crash_frames, crashed, plan.waypoints)
        samples.append(sample)
        if not crashed:
            finals.append(np.where(sample["is_target"][:, None], sample["future"][:, -1], np.nan))
    spreads = []
    if len(finals) >= 2:
        ends = np.stack(finals)  # (B, A, 2)
        ends = ends[:, ~np.isnan(ends[..., 0]).any(0)]  # targets in every uncrashed branch
        spreads = np.linalg.norm(ends[:, None] - ends[None], axis=-1).max(axis=(0, 1)).tolist()
    return samples, spreads, crashed_count


def stack_samples(samples: list[dict], max_agents: int) -> dict[str, np.ndarray]:
    fields = sample_fields(max_agents)
    return {name: np.stack([np.asarray(s[name], dtype=f.dtype) for s in samples]) if samples
            else np.zeros((0, *f.shape), f.dtype) for name, f in fields.items()}
