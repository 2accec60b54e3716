"""The interface every predictor offers the planner, and the constant-velocity baseline.

A predictor answers one question per planning cycle: for each of K rough
ego plans, how will each target vehicle move over the next 5 s? The answer
is a ``Prediction``: 6 maneuver modes (3 lateral x 2 longitudinal) per
candidate x target, each a bivariate Gaussian per 0.2 s frame, plus the
mode probabilities. Positions are metres relative to the Scene's origin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from envs.dataset import LATERAL_MANEUVERS, LONGITUDINAL_MANEUVERS
from envs.plan import PLAN_WAYPOINTS
from envs.scene import FRAME_DT, FUTURE_FRAMES, Scene

NUM_MODES = len(LATERAL_MANEUVERS) * len(LONGITUDINAL_MANEUVERS)  # mode m = lateral * 2 + longitudinal
MIN_SIGMA = 0.05  # m


def mode_index(lateral: np.ndarray, longitudinal: np.ndarray) -> np.ndarray:
    return np.asarray(lateral) * len(LONGITUDINAL_MANEUVERS) + np.asarray(longitudinal)


@dataclass(frozen=True)
class Prediction:
    """Per candidate (K) x target (N) x mode (M = 6) x frame (F = 25)."""

    targets: np.ndarray  # (N,) indices into the Scene's agents
    mean: np.ndarray  # (K, N, M, F, 2) m, relative to the Scene origin
    sigma: np.ndarray  # (K, N, M, F, 2) m, standard deviations along x and y
    rho: np.ndarray  # (K, N, M, F) correlation of x and y, in (-1, 1)
    mode_prob: np.ndarray  # (K, N, M), sums to 1 over M

    def most_likely(self) -> np.ndarray:
        """(K, N, F, 2) mean trajectory of each target's most probable mode."""
        best = np.argmax(self.mode_prob, axis=-1)
        return np.take_along_axis(self.mean, best[..., None, None, None], axis=2)[:, :, 0]


class Predictor(Protocol):
    """What a planner needs from a predictor."""

    name: str
    conditional: bool  # whether the ego plan changes the prediction

    def predict(self, scene: Scene, plans: np.ndarray, targets: np.ndarray | None = None) -> Prediction:
        """Responses of ``targets`` (default: every non-ego agent) to each plan.

        ``plans`` is (K, 5, 2): rough ego waypoints at 1..5 s, relative to
        ``scene.origin``. One batched call covers all K x N.
        """
        ...


def check_inputs(scene: Scene, plans: np.ndarray) -> np.ndarray:
    """Validate a predictor's inputs; returns plans as a float array (K, 5, 2)."""
    plans = np.asarray(plans, dtype=np.float64)
    if plans.ndim != 3 or plans.shape[1:] != (PLAN_WAYPOINTS, 2):
        raise ValueError(f"plans must be (K, {PLAN_WAYPOINTS}, 2), got {plans.shape}")
    if not np.all(np.isfinite(plans)):
        raise ValueError("plans contain NaN or inf")
    if not np.all(np.isfinite(scene.history[scene.history_mask])):
        raise ValueError("scene history contains NaN or inf")
    return plans


def default_targets(scene: Scene) -> np.ndarray:
    return np.arange(1, scene.num_agents)


class ConstantVelocity:
    """Every target keeps its current velocity; one mode (keep, normal) carries all probability.

    The spread grows linearly with the horizon (``SIGMA_GROWTH`` m per s),
    so that risk terms see an honest uncertainty rather than a point.
    """

    name = "cv"
    conditional = False
    SIGMA_GROWTH = np.array([0.6, 0.25])  # m/s along x, y

    def predict(self, scene: Scene, plans: np.ndarray, targets: np.ndarray | None = None) -> Prediction:
        plans = check_inputs(scene, plans)
        targets = default_targets(scene) if targets is None else np.asarray(targets)
        mean, sigma, rho, prob = self.forecast(scene.history[targets, -1])
        k = len(plans)
        return Prediction(targets, *(np.broadcast_to(a[None], (k, *a.shape)) for a in (mean, sigma, rho, prob)))

    @classmethod
    def forecast(cls, now: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Mean (N, M, F, 2), sigma, rho (N, M, F) and mode probabilities (N, M) from current states (N, 5)."""
        n = len(now)
        t = (np.arange(1, FUTURE_FRAMES + 1) * FRAME_DT)[:, None]  # (F, 1)
        path = now[:, None, :2] + now[:, None, 2:4] * t  # (N, F, 2)
        mean = np.broadcast_to(path[:, None], (n, NUM_MODES, FUTURE_FRAMES, 2)).astype(np.float32)
        sigma = np.broadcast_to((MIN_SIGMA + cls.SIGMA_GROWTH * t)[None, None], mean.shape).astype(np.float32)
        prob = np.zeros((n, NUM_MODES), np.float32)
        prob[:, mode_index(0, 0)] = 1.0
        return mean, sigma, np.zeros(mean.shape[:-1], np.float32), prob
