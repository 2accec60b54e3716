"""A complete predictor of your own: constant acceleration, plugged into citsim without editing it.

Run it in closed loop and open loop from anywhere, with this folder's parent on PYTHONPATH:

    PYTHONPATH=/path/to/citsim citsim run --scenario merge --predictor experiments.own_predictor:ConstantAcceleration
    PYTHONPATH=/path/to/citsim citsim bench --scenarios merge --planners cv,ca=experiments.own_predictor:ConstantAcceleration
    PYTHONPATH=/path/to/citsim citsim eval --predictor experiments.own_predictor:ConstantAcceleration --data FILE

docs/own_predictor.md walks through it.
"""

from __future__ import annotations

import numpy as np

from citsim.predictors.base import NUM_MODES, Prediction, Predictor, check_inputs, default_targets, mode_index
from envs.scene import FRAME_DT, FUTURE_FRAMES, HISTORY_FRAMES, POSITION, VELOCITY, Scene


class ConstantAcceleration(Predictor):
    """Every target keeps the acceleration it had over the last second, and never reverses.

    It ignores the ego plan (``conditional = False``), answers for every vehicle
    of the Scene (``area = None``) and puts all probability on one mode.
    """

    name = "constant_acceleration"
    conditional = False
    area = None
    num_modes = 1
    WINDOW_FRAMES = 5  # the acceleration is the velocity change over the last 1 s
    SIGMA_GROWTH = np.array([0.8, 0.3])  # m/s: the spread along x, y grows with the horizon
    MIN_SIGMA = 0.1  # m

    def predict(self, scene: Scene, plans: np.ndarray, targets: np.ndarray | None = None, *,
                min_mode_prob: float = 0.0) -> Prediction:
        plans = check_inputs(scene, plans, min_mode_prob)  # one mode: nothing to leave out
        targets = default_targets(scene) if targets is None else np.asarray(targets, dtype=np.int64)
        mean = self.paths(scene, targets)  # (N, F, 2)
        n, k = len(targets), len(plans)
        t = np.arange(1, FUTURE_FRAMES + 1)[:, None] * FRAME_DT
        sigma = np.broadcast_to(self.MIN_SIGMA + self.SIGMA_GROWTH * t, (k, n, NUM_MODES, FUTURE_FRAMES, 2))
        prob = np.zeros((k, n, NUM_MODES))
        prob[..., mode_index(0, 0)] = 1.0  # keep lane, normal speed
        return Prediction(targets,
                          mean=np.broadcast_to(mean[None, :, None], sigma.shape).astype(np.float32),
                          sigma=sigma.astype(np.float32),
                          rho=np.zeros((k, n, NUM_MODES, FUTURE_FRAMES), np.float32),
                          mode_prob=prob.astype(np.float32))

    def paths(self, scene: Scene, targets: np.ndarray) -> np.ndarray:
        """(N, F, 2) positions relative to the Scene origin, from each target's current state and acceleration."""
        now = scene.history[targets, -1].astype(np.float64)
        before = scene.history[targets, -1 - self.WINDOW_FRAMES].astype(np.float64)
        tracked = scene.history_mask[targets, HISTORY_FRAMES - 1 - self.WINDOW_FRAMES]
        velocity = now[:, VELOCITY]
        accel = np.where(tracked[:, None], (velocity - before[:, VELOCITY]) / (self.WINDOW_FRAMES * FRAME_DT), 0.0)
        speed = np.linalg.norm(velocity, axis=1)
        along = (accel * velocity).sum(1) / np.maximum(speed, 1e-6)  # acceleration along the motion
        stop_s = np.where(along < 0, speed / np.maximum(-along, 1e-6), np.inf)  # braking stops, never reverses
        t = np.arange(1, FUTURE_FRAMES + 1) * FRAME_DT
        moving = np.minimum(t[None], stop_s[:, None])[..., None]  # (N, F, 1) time spent moving
        return now[:, None, POSITION] + velocity[:, None] * moving + 0.5 * accel[:, None] * moving ** 2
