"""Synthetic highway samples in the dataset format, for tests and smoke runs of the training code.

Vehicles drive at constant speed on 3 lanes (y = 0, 4, 8); the ego's future
is a random mix of speed change and lane change. A target that the ego's
plan ends up cutting in front of (same lane, ahead of it within 25 m at 5 s)
brakes, so the futures depend on the plan, as in the simulator.
"""

from __future__ import annotations

import numpy as np

from envs.dataset import sample_fields
from envs.plan import rough_from_dense
from envs.scene import FRAME_DT, FUTURE_FRAMES, HISTORY_FRAMES


def synthetic_samples(n: int, seed: int = 0, max_agents: int = 8) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    fields = sample_fields(max_agents)
    out = {name: np.zeros((n, *f.shape), f.dtype) for name, f in fields.items()}
    a = max_agents
    n_agents = rng.integers(3, a + 1, size=n)
    slot = np.arange(a)[None]
    present = slot < n_agents[:, None]
    x0 = rng.uniform(-45, 45, size=(n, a))
    x0[:, 0] = 0.0
    lane = rng.integers(0, 3, size=(n, a))
    lane[:, 0] = 1
    y0 = 4.0 * lane - 4.0
    speed = rng.uniform(20, 30, size=(n, a))
    t_hist = (np.arange(HISTORY_FRAMES) - (HISTORY_FRAMES - 1)) * FRAME_DT
    t_fut = np.arange(1, FUTURE_FRAMES + 1) * FRAME_DT
    hist = np.zeros((n, a, HISTORY_FRAMES, 5), np.float32)
    hist[..., 0] = x0[..., None] + speed[..., None] * t_hist
    hist[..., 1] = y0[..., None]
    hist[..., 2] = speed[..., None]
    fut = np.stack([x0[..., None] + speed[..., None] * t_fut, np.broadcast_to(y0[..., None], (n, a, FUTURE_FRAMES))], -1)
    ego_acc = rng.uniform(-2, 2, size=n)
    ego_dy = rng.choice([-4.0, 0.0, 4.0], size=n)
    ramp = np.clip(t_fut / 3.0, 0, 1)
    fut[:, 0, :, 0] = speed[:, :1] * t_fut + 0.5 * ego_acc[:, None] * t_fut ** 2
    fut[:, 0, :, 1] = ego_dy[:, None] * ramp
    ego_end = fut[:, 0, -1]
    gap = ego_end[:, None, 0] - fut[:, :, -1, 0]
    same_lane = np.abs(ego_end[:, None, 1] - y0) < 2.0
    cut_in = same_lane & (gap > 0) & (gap < 25) & (slot > 0)
    fut[..., 0] -= np.where(cut_in, 1.0, 0.0)[..., None] * 0.5 * 3.0 * t_fut ** 2
    out["agent_mask"][:] = present
    out["is_target"][:] = present & (slot > 0)
    out["history"][:] = hist * present[..., None, None]
    out["history_mask"][:] = present[..., None]
    out["lane"][:] = np.where(present, lane, -1)[..., None]
    out["size"][:] = [5.0, 2.0]
    out["future"][:] = fut * present[..., None, None]
    out["future_mask"][:] = present[..., None]
    out["longitudinal_maneuver"][:] = cut_in
    out["agent_id"][:] = slot
    out["episode_seed"][:] = seed
    out["frame"][:] = np.arange(n)
    out["branch"][:] = -1
    out["group"][:] = np.arange(n)
    out["clean_future"][:] = fut.shape[2]
    out["ego_plan"][:] = rough_from_dense(fut[:, 0])
    return out
