"""Constructed highway scenes for the planner tests: vehicles at given lanes, offsets and speeds."""

from __future__ import annotations

import numpy as np

from envs.road import LANE_WIDTH, build_road
from envs.scenarios import builtin
from envs.scene import FRAME_DT, HISTORY_FRAMES, Scene

EGO_X = 300.0
SIZE = (5.0, 2.0)


def highway_layout():
    """The built-in highway road (4 lanes, numbered 0..3 from the left)."""
    return build_road(builtin("highway"), np.random.RandomState(0))


def scene(ego_lane: int, ego_speed: float, others: list[tuple[int, float, float]] = (), ego_x: float = EGO_X,
          ego_y: float | None = None) -> Scene:
    """A Scene of vehicles that drove at constant speed along their lane centre (y = 4 lane) for 3 s.

    ``others``: (lane, x offset from the ego now in m, speed m/s) per vehicle; ``ego_y`` overrides
    the ego's lateral position (a ramp), others keep theirs.
    """
    ego_y = ego_lane * LANE_WIDTH if ego_y is None else ego_y
    rows = [(ego_lane, 0.0, ego_speed), *others]
    t = (np.arange(HISTORY_FRAMES) - (HISTORY_FRAMES - 1)) * FRAME_DT  # -3 .. 0 s
    history = np.zeros((len(rows), HISTORY_FRAMES, 5), np.float32)
    for i, (lane, dx, speed) in enumerate(rows):
        history[i, :, 0] = dx + speed * t
        history[i, :, 1] = 0.0 if i == 0 else lane * LANE_WIDTH - ego_y
        history[i, :, 2] = speed
    lanes = np.repeat(np.array([r[0] for r in rows], np.int8)[:, None], HISTORY_FRAMES, axis=1)
    n = len(rows)
    return Scene(time_s=10.0, origin=np.array([ego_x, ego_y]), ids=np.arange(n, dtype=np.int64),
                 history=history, history_mask=np.ones((n, HISTORY_FRAMES), bool),
                 lane=lanes, length=np.full(n, SIZE[0], np.float32),
                 width=np.full(n, SIZE[1], np.float32))
