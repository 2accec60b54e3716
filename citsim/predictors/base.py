"""The interface every predictor offers the planner, and the constant-velocity baseline.

A predictor answers one question per planning cycle: for each of K rough
ego plans, how will each target vehicle move over the next 5 s? The answer
is a ``Prediction``: 6 maneuver modes (3 lateral x 2 longitudinal) per
candidate x target, each a bivariate Gaussian per 0.2 s frame, plus the
mode probabilities. Positions are metres relative to the Scene's origin.

``min_mode_prob`` (every ``predict``'s keyword, default 0: every mode) lets a
predictor leave the unlikely modes undecoded: a mode whose probability is
below it may come back with probability exactly 0 and the mean, sigma and rho
of its row's most probable mode (so every consumer stays finite), the kept
modes' probabilities renormalised to sum 1. The most probable mode of a row
is always kept. The planner passes its scorer's ``MODE_MIN_PROB``; the scorer
gives every mode below it weight 0 whatever the predictor did.
"""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from envs.dataset import LATERAL_MANEUVERS, LONGITUDINAL_MANEUVERS
from envs.area import PredictionArea
from envs.plan import PLAN_WAYPOINTS, rough_from_dense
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


class Predictor:
    """Everything a planner may use from a predictor; subclass it and implement ``predict``.

    The attributes declare what the predictor is; the planner reads them and
    nothing else:

    - ``name``: how reports and errors name it.
    - ``conditional``: whether the ego plan changes the prediction.
    - ``area``: the vehicles it answers for; ``None`` means every vehicle of
      the Scene. The planner asks it only about the vehicles inside the area
      (with a full history) and gives the others a constant-velocity forecast.
    - ``num_modes``: how many of the M modes can carry probability (1 lets the
      planner compile a smaller cost).
    """

    name: str = "predictor"
    conditional: bool = True
    area: PredictionArea | None = None
    num_modes: int = NUM_MODES

    def predict(self, scene: Scene, plans: np.ndarray, targets: np.ndarray | None = None, *,
                min_mode_prob: float = 0.0) -> Prediction:
        """Responses of ``targets`` (default: every non-ego agent) to each plan.

        ``plans`` is (K, 5, 2): rough ego waypoints at 1..5 s, relative to
        ``scene.origin``. One batched call covers all K x N. Modes less probable
        than ``min_mode_prob`` (in [0, 1]) may be left undecoded (module docstring).
        """
        raise NotImplementedError(f"{type(self).__name__} must implement predict()")

    def predict_trajectories(self, scene: Scene, trajectories: np.ndarray, targets: np.ndarray | None = None, *,
                             min_mode_prob: float = 0.0) -> Prediction:
        """Responses to the dense trajectories the ego would execute (K, 25, 2), relative to ``scene.origin``.

        This is what the planner calls. By default the predictor sees their
        rough 1 Hz waypoints, as it was trained; a predictor that can use the
        dense trajectory (the oracle) overrides it.
        """
        return self.predict(scene, rough_from_dense(np.asarray(trajectories, dtype=np.float64)), targets,
                            min_mode_prob=min_mode_prob)


def check_min_mode_prob(min_mode_prob: float) -> None:
    if not 0.0 <= min_mode_prob <= 1.0:
        raise ValueError(f"min_mode_prob must lie in [0, 1], got {min_mode_prob}")


def check_inputs(scene: Scene, plans: np.ndarray, min_mode_prob: float = 0.0) -> np.ndarray:
    """Validate a predictor's inputs; returns plans as a float array (K, 5, 2)."""
    check_min_mode_prob(min_mode_prob)
    plans = np.asarray(plans, dtype=np.float64)
    if plans.ndim != 3 or plans.shape[1:] != (PLAN_WAYPOINTS, 2):
        raise ValueError(f"plans must be (K, {PLAN_WAYPOINTS}, 2), got {plans.shape}")
    if not np.all(np.isfinite(plans)):
        raise ValueError("plans contain NaN or inf")
    if not np.all(np.isfinite(scene.history[scene.history_mask])):
        raise ValueError("scene history contains NaN or inf")
    return plans


def check_prediction(prediction: Prediction, num_plans: int, targets: np.ndarray) -> None:
    """Raise ValueError saying how ``prediction`` breaks the contract for ``num_plans`` plans and ``targets``."""
    if not isinstance(prediction, Prediction):
        raise ValueError(f"returned {type(prediction).__name__}, not a Prediction")
    if not np.array_equal(np.asarray(prediction.targets), targets):
        raise ValueError(f"answered for targets {np.asarray(prediction.targets).tolist()}, asked for {targets.tolist()}")
    k, n = num_plans, len(targets)
    expected = {"mean": (k, n, NUM_MODES, FUTURE_FRAMES, 2), "sigma": (k, n, NUM_MODES, FUTURE_FRAMES, 2),
                "rho": (k, n, NUM_MODES, FUTURE_FRAMES), "mode_prob": (k, n, NUM_MODES)}
    for field, shape in expected.items():
        value = np.asarray(getattr(prediction, field))
        if value.shape != shape:
            raise ValueError(f"{field} has shape {value.shape}, expected {shape}")
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{field} contains NaN or inf")
    if np.any(np.asarray(prediction.sigma) <= 0):
        raise ValueError("sigma must be positive")
    if np.any(np.abs(prediction.rho) >= 1):
        raise ValueError("rho must lie in (-1, 1)")
    prob = np.asarray(prediction.mode_prob)
    if np.any(prob < 0) or not np.allclose(prob.sum(-1), 1.0, atol=1e-3):
        raise ValueError("mode_prob must be non-negative and sum to 1 over the modes")


def default_targets(scene: Scene) -> np.ndarray:
    return np.arange(1, scene.num_agents)


class ConstantVelocity(Predictor):
    """Every target keeps its current velocity; one mode (keep, normal) carries all probability.

    The spread grows linearly with the horizon (``SIGMA_GROWTH`` m per s),
    so that risk terms see an honest uncertainty rather than a point.
    """

    name = "cv"
    conditional = False
    num_modes = 1
    SIGMA_GROWTH = np.array([0.6, 0.25])  # m/s along x, y

    def predict(self, scene: Scene, plans: np.ndarray, targets: np.ndarray | None = None, *,
                min_mode_prob: float = 0.0) -> Prediction:
        plans = check_inputs(scene, plans, min_mode_prob)  # one mode: nothing to leave out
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
