"""Rough ego plans and their interpolation into dense trajectories.

A rough plan is what the planner proposes and the predictor conditions on:
5 waypoints at 1 Hz over 5 s. The tracker, the predictors and the
refinement all densify it the same way, with ``densify``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

PLAN_HZ = 1
PLAN_WAYPOINTS = 5
PLAN_TIMES = np.arange(1, PLAN_WAYPOINTS + 1, dtype=np.float64) / PLAN_HZ  # 1..5 s
ROUGH_FRAME_INDEX = np.arange(4, 25, 5)  # 5 Hz future frames that fall on 1 Hz waypoints


@dataclass(frozen=True)
class Plan:
    """A timed ego trajectory: ``waypoints`` (P, 2) world xy at ``times`` (P,) s after its start."""

    waypoints: np.ndarray
    times: np.ndarray = field(default_factory=lambda: PLAN_TIMES.copy())
    label: str = ""

    def __post_init__(self):
        wp = np.asarray(self.waypoints, dtype=np.float64)
        t = np.asarray(self.times, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] != t.shape[0]:
            raise ValueError(f"plan waypoints must be (P, 2) matching times (P,), got {wp.shape} and {t.shape}")
        if not np.all(np.isfinite(wp)):
            raise ValueError("plan waypoints contain NaN or inf")
        if np.any(np.diff(t) <= 0) or t[0] <= 0:
            raise ValueError("plan times must be positive and increasing")
        object.__setattr__(self, "waypoints", wp)
        object.__setattr__(self, "times", t)

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])


def rough_from_dense(future_xy: np.ndarray) -> np.ndarray:
    """The 1 Hz rough plan (..., 5, 2) of a dense 5 Hz future (..., 25, 2)."""
    return future_xy[..., ROUGH_FRAME_INDEX, :]


def densify(
    waypoints: np.ndarray,
    times: np.ndarray,
    start_xy: np.ndarray,
    start_velocity: np.ndarray,
    query_times: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Hermite interpolation through the start state and the waypoints.

    Batched over leading dimensions: ``waypoints`` (..., P, 2), ``start_xy``
    and ``start_velocity`` (..., 2); ``times`` (P,) and ``query_times`` (Q,)
    are shared. The tangent at the start is the current velocity, at inner
    waypoints the centred difference (Catmull-Rom), at the last the backward
    difference. Returns positions and velocities, each (..., Q, 2). Query
    times past the last waypoint extrapolate at the final velocity.
    """
    knots_t = np.concatenate([[0.0], np.asarray(times, np.float64)])
    knots = np.concatenate([np.asarray(start_xy, np.float64)[..., None, :], waypoints], axis=-2)
    tangents = np.empty_like(knots)
    tangents[..., 0, :] = start_velocity
    tangents[..., 1:-1, :] = (knots[..., 2:, :] - knots[..., :-2, :]) / (knots_t[2:] - knots_t[:-2])[:, None]
    tangents[..., -1, :] = (knots[..., -1, :] - knots[..., -2, :]) / (knots_t[-1] - knots_t[-2])

    q = np.asarray(query_times, np.float64)
    seg = np.clip(np.searchsorted(knots_t, q, side="right") - 1, 0, len(knots_t) - 2)
    h = knots_t[seg + 1] - knots_t[seg]
    u = np.clip((q - knots_t[seg]) / h, 0.0, 1.0)[:, None]
    p0, p1 = knots[..., seg, :], knots[..., seg + 1, :]
    m0, m1 = tangents[..., seg, :] * h[:, None], tangents[..., seg + 1, :] * h[:, None]
    u2, u3 = u * u, u * u * u
    pos = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1
    vel = ((6 * u2 - 6 * u) * p0 + (3 * u2 - 4 * u + 1) * m0 + (-6 * u2 + 6 * u) * p1 + (3 * u2 - 2 * u) * m1) / h[:, None]
    beyond = (q > knots_t[-1])[:, None]
    pos = np.where(beyond, knots[..., -1:, :] + tangents[..., -1:, :] * (q - knots_t[-1])[:, None], pos)
    vel = np.where(beyond, tangents[..., -1:, :], vel)
    return pos, vel
