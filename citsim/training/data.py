"""Sample arrays -> training batches: model input with the ego's true future (or a coarse candidate for it), and the truth."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch

from citsim.models.batch import ModelInput, densify_plans, model_input
from envs.dataset import LATERAL_MANEUVERS, read_samples
from envs.plan import PLAN_TIMES
from envs.scene import FRAME_DT, Scene


MIN_CUT_FUTURE_FRAMES = 5  # a target whose future is cut at a crash keeps at least 1 s of it


@dataclass(frozen=True)
class Truth:
    future: torch.Tensor  # (T, 25, 2)
    future_mask: torch.Tensor  # (T, 25) bool
    lateral: torch.Tensor  # (T,) long
    longitudinal: torch.Tensor  # (T,) long


def load_samples(paths, branches: bool = True, crashed: bool = False,
                 cut_at_crash: bool = False) -> dict[str, np.ndarray]:
    """Samples of one or more ``.citsim`` files whose ego future is complete and that have a target.

    ``branches=False`` keeps the factual samples only (``branch == -1``). Targets that crash by the
    end of the future (highway-env's crashed vehicles steer and brake erratically) are no targets
    unless ``crashed``; the others of that sample stay, as their response to what happened is real.
    ``cut_at_crash`` keeps them instead, with futures that end at the crash (``cut_at_crashes``).
    An extra field ``source`` (index of the file) tells samples of different files apart: group ids
    are unique within a file only.
    """
    if crashed and cut_at_crash:
        raise ValueError("crashed targets are either kept whole (crashed) or cut at their crash (cut_at_crash)")
    paths = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    parts = [read_samples(p) for p in paths]
    agents = parts[0]["agent_id"].shape[1]
    for p, part in zip(paths, parts):
        if part["agent_id"].shape[1] != agents:
            raise ValueError(f"{p}: {part['agent_id'].shape[1]} agent slots per sample, {paths[0]} has {agents}")
    arrays = {name: np.concatenate([part[name] for part in parts]) for name in parts[0]}
    arrays["source"] = np.concatenate([np.full(len(part["origin"]), i, np.int64) for i, part in enumerate(parts)])
    if cut_at_crash:
        arrays = cut_at_crashes(arrays)
    elif not crashed:
        arrays["is_target"] = arrays["is_target"] & ~arrays["crashed"]
    usable = arrays["future_mask"][:, 0].all(1) & (arrays["is_target"] & arrays["agent_mask"]).any(1)
    if not branches:
        usable &= arrays["branch"] < 0
    if not usable.any():
        raise ValueError(f"{', '.join(map(str, paths))}: no usable sample (complete ego future and a target)")
    return subset(arrays, usable)


def cut_at_crashes(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The samples with every future ending where its truth stops answering the ego's plan.

    A crashed vehicle's future ends at its own first crash. In a branch whose ego crashed, everyone's
    ends at the ego's crash, and the ego's future becomes the plan it was tracking (densified), so that
    the plan a target is asked about is the one it answered, not the wreck's path. A factual sample
    whose ego crashed has no such plan and no targets. Targets left with less than
    ``MIN_CUT_FUTURE_FRAMES`` stop being targets.
    """
    frames = arrays["future_mask"].shape[-1]
    crashed = arrays["crashed"]
    clean = np.where(crashed, arrays["clean_future"], frames).astype(np.int64)
    ego_crashed = crashed[:, 0]
    clean = np.minimum(clean, clean[:, :1])
    future_mask = arrays["future_mask"] & (np.arange(frames) < clean[..., None])
    future_mask[:, 0] = arrays["future_mask"][:, 0]
    future = arrays["future"].copy()
    start_velocity = arrays["history"][ego_crashed, 0, -1, 2:4].astype(np.float64)
    future[ego_crashed, 0] = densify_plans(arrays["ego_plan"][ego_crashed].astype(np.float64), start_velocity)
    is_target = arrays["is_target"] & (clean >= MIN_CUT_FUTURE_FRAMES)
    is_target[ego_crashed & (arrays["branch"] < 0)] = False
    return dict(arrays, future=future, future_mask=future_mask, is_target=is_target)


def subset(arrays: dict[str, np.ndarray], keep: np.ndarray) -> dict[str, np.ndarray]:
    """The samples where ``keep`` is set."""
    return {name: a[keep] for name, a in arrays.items()}


def restrict_targets(arrays: dict[str, np.ndarray], targets: np.ndarray) -> dict[str, np.ndarray]:
    """Only the ``targets`` (samples, agents) remain targets; the samples left without a usable one are dropped."""
    arrays = dict(arrays, is_target=arrays["is_target"] & targets)
    return subset(arrays, target_mask(arrays, np.arange(len(arrays["origin"]))).any(1))


def lateral_prior(arrays: dict[str, np.ndarray]) -> np.ndarray:
    """Class frequencies (3,) of the lateral maneuvers over the usable targets of all samples."""
    mask = target_mask(arrays, np.arange(len(arrays["origin"])))
    counts = np.bincount(arrays["lateral_maneuver"][mask].astype(np.int64), minlength=len(LATERAL_MANEUVERS))
    return counts / max(counts.sum(), 1)


def target_mask(arrays: dict[str, np.ndarray], idx: np.ndarray) -> np.ndarray:
    """Targets with a complete future, or at least ``MIN_CUT_FUTURE_FRAMES`` of one cut at a crash
    (``cut_at_crashes``; losses weigh frames by ``future_mask``, metrics never see such samples)."""
    prefix = arrays["future_mask"][idx][..., :MIN_CUT_FUTURE_FRAMES].all(-1)
    return arrays["is_target"][idx] & arrays["agent_mask"][idx] & prefix


def coarse_plan(future: np.ndarray, start_velocity: np.ndarray) -> np.ndarray:
    """A planner's kind of rough candidate for a dense ego future (..., 25, 2) that starts at (0, 0).

    Not the true future sampled at 1 Hz (that is within centimetres of it): the plan reaches the true
    position at 5 s, along the road at constant acceleration from the current speed (never backwards),
    across it by one smooth lateral move, as the planner's candidates (a speed target, a target
    lane) do. Its 5 waypoints are densified as the planner's are.
    """
    horizon = PLAN_TIMES[-1]
    end = future[..., -1, :]
    vx = start_velocity[..., 0]
    accel = 2.0 * (end[..., 0] - vx * horizon) / horizon ** 2
    x = np.maximum.accumulate(vx[..., None] * PLAN_TIMES + 0.5 * accel[..., None] * PLAN_TIMES ** 2, axis=-1)
    u = PLAN_TIMES / horizon
    y = end[..., 1, None] * u * u * (3.0 - 2.0 * u)
    return densify_plans(np.stack([x, y], axis=-1), start_velocity)


def make_batch(arrays: dict[str, np.ndarray], idx: np.ndarray, rough: np.ndarray | bool) -> tuple[ModelInput, Truth]:
    """Batch of samples ``idx``; where ``rough``, the plan is the ego future's coarse candidate (``coarse_plan``)."""
    ego_future = arrays["future"][idx, 0].astype(np.float64)
    start_velocity = arrays["history"][idx, 0, -1, 2:4].astype(np.float64)
    rough = np.broadcast_to(np.asarray(rough, bool), (len(idx),))
    plans = np.where(rough[:, None, None], coarse_plan(ego_future, start_velocity), ego_future)
    mask = target_mask(arrays, idx)
    inp = model_input(arrays["history"][idx], arrays["history_mask"][idx], arrays["agent_mask"][idx], mask,
                      plans[:, None])
    s, a = inp.target_scene.numpy(), inp.target_agent.numpy()
    sample = idx[s]
    truth = Truth(
        future=torch.from_numpy(arrays["future"][sample, a].astype(np.float32)),
        future_mask=torch.from_numpy(arrays["future_mask"][sample, a]),
        lateral=torch.from_numpy(arrays["lateral_maneuver"][sample, a].astype(np.int64)),
        longitudinal=torch.from_numpy(arrays["longitudinal_maneuver"][sample, a].astype(np.int64)),
    )
    return inp, truth


def state_keys(arrays: dict[str, np.ndarray], idx: np.ndarray, inp: ModelInput) -> torch.Tensor:
    """(T,) keys of the targets of the batch ``make_batch(arrays, idx, ...)`` made as ``inp``: equal for one
    vehicle in samples of one branching state (same file and ``group``: the branches and the factual
    sample share a history)."""
    sample, agent = idx[inp.target_scene.numpy()], inp.target_agent.numpy()
    rows = np.stack([arrays["source"][sample], arrays["group"][sample], arrays["agent_id"][sample, agent]], 1)
    return torch.from_numpy(np.unique(rows, axis=0, return_inverse=True)[1].reshape(-1).astype(np.int64))


def grouped_order(arrays: dict[str, np.ndarray], rng: np.random.Generator) -> np.ndarray:
    """A random order of the samples that keeps each branching state's samples next to each other (the states
    in random order, each state's samples in random order), so that batches hold branches side by side."""
    _, state = np.unique(np.stack([arrays["source"], arrays["group"]], 1), axis=0, return_inverse=True)
    state = state.reshape(-1)
    rank = rng.permutation(state.max() + 1)[state]
    return np.lexsort((rng.random(len(state)), rank))


def sample_scene(arrays: dict[str, np.ndarray], i: int) -> Scene:
    """Sample ``i`` as the Scene a planner would have seen (its occupied agent slots)."""
    present = arrays["agent_mask"][i]
    size = arrays["size"][i, present]
    return Scene(float(arrays["frame"][i]) * FRAME_DT, arrays["origin"][i], arrays["agent_id"][i, present],
                 arrays["history"][i, present], arrays["history_mask"][i, present], arrays["lane"][i, present],
                 size[:, 0], size[:, 1])
