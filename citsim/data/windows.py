"""Cut 5 Hz tracks into citsim samples: one per ego vehicle and frame, as PiP samples NGSIM and highD.

Every vehicle with a full 3 s history and 5 s future at a frame is an ego
there (unless the source lists its egos). Its targets are the other
vehicles with a full history and future inside the prediction area
(``envs.area.PredictionArea``, the default the simulated collector uses: 50 m
ahead and behind, less than 12.5 m to either side); a sample needs at least one. The other slots hold the nearest vehicles present now within
``CONTEXT_RANGE_M`` (targets first, then by distance). The frames are
processed in blocks of ``BLOCK_FRAMES``, so a recording's memory is its
rows plus one block, whatever its length.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from citsim.data.tracks import Tracks
from envs.area import PredictionArea
from envs.labels import KEEP, LOOKBACK_S, NORMAL, maneuver_labels
from envs.plan import rough_from_dense
from envs.scene import FRAME_HZ, FUTURE_FRAMES, HISTORY_FRAMES, NO_LANE

AREA = PredictionArea()  # the same area as the simulated samples (envs.collect.CollectConfig)
CONTEXT_RANGE_M = 100.0
BLOCK_FRAMES = 250
LABEL_FRAMES = int(round(LOOKBACK_S * FRAME_HZ))  # maneuver labels look at most this far back and ahead
BEFORE = max(HISTORY_FRAMES - 1, LABEL_FRAMES)
AFTER = max(FUTURE_FRAMES, LABEL_FRAMES)


@dataclass
class _Block:
    """Dense (vehicles, frames) arrays of the tracks between two frames."""

    first_frame: int
    vehicle: np.ndarray  # (V,)
    valid: np.ndarray  # (V, L)
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    lane: np.ndarray
    length: np.ndarray
    width: np.ndarray
    ego_allowed: np.ndarray


def _block(tracks: Tracks, by_frame: np.ndarray, sorted_frames: np.ndarray, lo: int, hi: int) -> _Block:
    rows = by_frame[np.searchsorted(sorted_frames, lo):np.searchsorted(sorted_frames, hi)]
    vehicle, v = np.unique(tracks.vehicle[rows], return_inverse=True)
    t = tracks.frame[rows] - lo
    shape = (len(vehicle), hi - lo)

    def dense(values, fill, dtype):
        out = np.full(shape, fill, dtype)
        out[v, t] = values[rows]
        return out

    return _Block(lo, vehicle, dense(np.ones(len(tracks), bool), False, bool),
                  *(dense(getattr(tracks, k), 0.0, np.float64) for k in ("x", "y", "vx", "vy")),
                  dense(tracks.lane, NO_LANE, np.int16), dense(tracks.length, 0.0, np.float32),
                  dense(tracks.width, 0.0, np.float32), dense(tracks.ego_allowed, False, bool))


def _labels(b: _Block, t: int, rule: str) -> tuple[np.ndarray, np.ndarray]:
    """Every block vehicle's maneuver labels at local frame ``t`` by label ``rule`` (envs.labels)."""
    window = slice(t - LABEL_FRAMES, t + AFTER + 1)
    lane = b.lane[:, window]
    known = b.valid[:, window] & (lane >= 0)
    speed = np.hypot(b.vx[:, window], b.vy[:, window])
    lateral, longitudinal = maneuver_labels(lane, b.y[:, window], speed, known, LABEL_FRAMES, FRAME_HZ, rule)
    lateral[lane[:, LABEL_FRAMES] < 0] = KEEP
    return lateral, longitudinal


def _slots(b: _Block, t: int, max_agents: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Block rows (n, A) of the agents of every ego at local frame ``t`` with a target, their mask and is_target."""
    full = b.valid[:, t - HISTORY_FRAMES + 1:t + FUTURE_FRAMES + 1].all(1)
    ego = np.flatnonzero(full & b.ego_allowed[:, t])
    x, y, lane = b.x[:, t], b.y[:, t], b.lane[:, t].astype(np.int64)
    dx = x[None, :] - x[ego, None]
    not_self = np.ones(dx.shape, bool)
    not_self[np.arange(len(ego)), ego] = False
    target = not_self & full[None, :] & AREA.contains(dx, lane[None, :], lane[ego, None], y[None, :] - y[ego, None])
    keep = target.any(1)
    if not keep.any():
        return None
    ego, dx, target, not_self = ego[keep], dx[keep], target[keep], not_self[keep]
    n, others = len(ego), max_agents - 1
    context = not_self & b.valid[None, :, t] & (np.abs(dx) <= CONTEXT_RANGE_M)
    dist = np.hypot(dx, y[None, :] - y[ego, None])
    key = np.where(target, dist, np.where(context, 2 * CONTEXT_RANGE_M + dist, np.inf))  # targets first
    if key.shape[1] < others:
        key = np.pad(key, ((0, 0), (0, others - key.shape[1])), constant_values=np.inf)
    order = np.argsort(key, axis=1, kind="stable")[:, :others]
    taken = np.isfinite(np.take_along_axis(key, order, 1))
    order = np.where(taken, order, 0)
    slots = np.concatenate([ego[:, None], order], 1)
    mask = np.concatenate([np.ones((n, 1), bool), taken], 1)
    is_target = np.concatenate([np.zeros((n, 1), bool), np.take_along_axis(target, order, 1) & taken], 1)
    return slots, mask, is_target


def _samples_at(b: _Block, t: int, max_agents: int, recording: int, rule: str) -> dict[str, np.ndarray] | None:
    """The samples of local frame ``t`` of a block: one per ego with at least one target."""
    chosen = _slots(b, t, max_agents)
    if chosen is None:
        return None
    slots, mask, is_target = chosen
    n = len(slots)
    hist = np.arange(t - HISTORY_FRAMES + 1, t + 1)
    fut = np.arange(t + 1, t + FUTURE_FRAMES + 1)
    origin = np.stack([b.x[slots[:, 0], t], b.y[slots[:, 0], t]], 1)
    s = slots[:, :, None]

    def gather(a, frames):
        return a[s, frames[None, None, :]]

    h_mask = gather(b.valid, hist) & mask[:, :, None]
    vx, vy = gather(b.vx, hist), gather(b.vy, hist)
    history = np.stack([gather(b.x, hist) - origin[:, None, None, 0], gather(b.y, hist) - origin[:, None, None, 1],
                        vx, vy, np.arctan2(vy, vx)], -1)
    history[~h_mask] = 0.0
    f_mask = gather(b.valid, fut) & mask[:, :, None]
    future = np.stack([gather(b.x, fut) - origin[:, None, None, 0], gather(b.y, fut) - origin[:, None, None, 1]], -1)
    future[~f_mask] = 0.0
    lateral, longitudinal = _labels(b, t, rule)
    return {
        "origin": origin,
        "agent_id": np.where(mask, b.vehicle[slots], -1),
        "agent_mask": mask,
        "is_target": is_target,
        "history": history,
        "history_mask": h_mask,
        "lane": np.where(h_mask, gather(b.lane, hist), NO_LANE),
        "size": np.where(mask[:, :, None], np.stack([b.length[slots, t], b.width[slots, t]], -1), 0.0),
        "future": future,
        "future_mask": f_mask,
        "lateral_maneuver": np.where(mask, lateral[slots], KEEP),
        "longitudinal_maneuver": np.where(mask, longitudinal[slots], NORMAL),
        "episode_seed": np.full(n, recording, np.int64),
        "frame": np.full(n, b.first_frame + t, np.int64),
        "branch": np.full(n, -1, np.int16),
        "group": np.full(n, -1, np.int64),
        "branch_crashed": np.zeros(n, bool),
        "crashed": np.zeros(mask.shape, bool),
        "clean_future": np.full(mask.shape, FUTURE_FRAMES, np.int8),
        "ego_plan": rough_from_dense(future[:, 0]),
    }


def frame_range(tracks: Tracks) -> range:
    """The 5 Hz frames at which a sample can have a full history and future."""
    return range(int(tracks.frame.min()) + HISTORY_FRAMES - 1, int(tracks.frame.max()) - FUTURE_FRAMES + 1)


def iter_samples(tracks: Tracks, max_agents: int, recording: int, stride: int = 1, labels: str = "cue"
                 ) -> Iterator[dict[str, np.ndarray] | None]:
    """Yield each frame's sample batch (None where it has no sample), one frame at a time.

    Only frames divisible by ``stride`` are sampled; ``labels`` is the maneuver label rule
    (``"cslstm"`` for comparisons with the paper). ``group`` is left -1
    for the caller to number.
    """
    by_frame = np.argsort(tracks.frame, kind="stable")
    sorted_frames = tracks.frame[by_frame]
    frames = frame_range(tracks)
    for start in range(frames.start, frames.stop, BLOCK_FRAMES):
        stop = min(start + BLOCK_FRAMES, frames.stop)
        block = _block(tracks, by_frame, sorted_frames, start - BEFORE, stop + AFTER)
        for f in range(start, stop):
            yield _samples_at(block, f - block.first_frame, max_agents, recording, labels) if f % stride == 0 else None
