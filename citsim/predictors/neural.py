"""The planner-facing adapter of a neural network: ``Predictor.predict`` in one batched call."""

from __future__ import annotations

import numpy as np
import torch

from citsim.models.batch import densify_plans, make_input
from citsim.models.network import ConditionalNet
from citsim.models.traced import TracedForward
from citsim.predictors.base import NUM_MODES, Prediction, Predictor, check_inputs, default_targets
from envs.area import PredictionArea
from envs.scene import FUTURE_FRAMES, Scene


# One planning-cycle forward pass is small: a second thread buys nothing, and when the other core is
# busy (bench workers, training) OpenMP's waiting turned a 48 ms CiT call into 940 ms here.
INFERENCE_THREADS = 1


class NeuralPredictor(Predictor):
    """Wraps a ``ConditionalNet``: densifies the rough plans, predicts all K plans x N targets at once.

    ``area`` is the area of the vehicles the network was trained to predict (by default
    the one ``citsim collect`` uses). ``traced``: run the network as a TorchScript trace
    (``citsim.models.traced``, built and checked here once); False runs it eagerly.
    """

    def __init__(self, name: str, net: ConditionalNet, area: PredictionArea = PredictionArea(), traced: bool = True):
        torch.set_num_threads(INFERENCE_THREADS)
        self.name = name
        self.net = net.eval()
        self.forward = TracedForward(self.net) if traced else self.net
        self.conditional = net.spec.conditional
        self.area = area

    def predict(self, scene: Scene, plans: np.ndarray, targets: np.ndarray | None = None, *,
                min_mode_prob: float = 0.0) -> Prediction:
        """Modes less probable than ``min_mode_prob`` are not decoded (``citsim.predictors.base``)."""
        plans = check_inputs(scene, plans, min_mode_prob)
        targets = default_targets(scene) if targets is None else np.asarray(targets, dtype=np.int64).reshape(-1)
        if np.any((targets < 0) | (targets >= scene.num_agents)):
            raise ValueError(f"targets {targets.tolist()} out of range for a scene of {scene.num_agents} agents")
        if not np.all(scene.history_mask[targets, -1]):
            raise ValueError(f"targets {targets[~scene.history_mask[targets, -1]].tolist()} are not tracked now")
        if len(targets) == 0:
            k = len(plans)
            return Prediction(targets, np.zeros((k, 0, NUM_MODES, FUTURE_FRAMES, 2), np.float32),
                              np.ones((k, 0, NUM_MODES, FUTURE_FRAMES, 2), np.float32),
                              np.zeros((k, 0, NUM_MODES, FUTURE_FRAMES), np.float32),
                              np.full((k, 0, NUM_MODES), 1.0 / NUM_MODES, np.float32))
        dense = densify_plans(plans, scene.history[0, -1, 2:4])
        inp = make_input(scene.history[None], scene.history_mask[None], np.ones((1, scene.num_agents), bool),
                         np.zeros(len(targets), np.int64), targets, dense[None])
        with torch.inference_mode():
            out = self.forward(inp, min_mode_prob)
        return Prediction(targets, out["mean"].numpy(), out["sigma"].numpy(), out["rho"].numpy(),
                          out["mode_logp"].exp().numpy())
