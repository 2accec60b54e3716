"""The conditional query: one batched predictor call per cycle for all candidates x vehicles.

The predictor answers for the vehicles inside its area (the same area the
training samples use: ahead/behind of the ego and lanes to either side,
with a full history); every other vehicle of the Scene gets a
constant-velocity forecast, so it still counts in the cost. Constant
velocity itself and privileged predictors (the oracle) answer for all. Both answers
are merged into one ``Prediction`` whose targets are all non-ego agents.
"""

from __future__ import annotations

import numpy as np

from citsim.predictors.base import ConstantVelocity, Prediction, Predictor
from envs.collect import CollectConfig
from envs.plan import rough_from_dense
from envs.scene import Scene

AREA = CollectConfig()  # area_ahead_m, area_behind_m, area_lanes: where learned predictors were trained


class PredictionError(RuntimeError):
    """The predictor failed or answered with something unusable."""


def in_predictor_area(scene: Scene) -> np.ndarray:
    """(A,) which agents (never the ego) a learned predictor should answer for."""
    now = scene.current
    lanes = scene.lane[:, -1].astype(int)
    inside = ((now[:, 0] <= AREA.area_ahead_m) & (now[:, 0] >= -AREA.area_behind_m)
              & (np.abs(lanes - lanes[0]) <= AREA.area_lanes) & scene.history_mask.all(axis=1))
    inside[0] = False
    return inside


def answers_everyone(predictor: Predictor) -> bool:
    """Constant velocity and privileged predictors (``whole_scene = True``) have no area."""
    return type(predictor) is ConstantVelocity or bool(getattr(predictor, "whole_scene", False))


def _concat(parts: list[Prediction]) -> Prediction:
    """One Prediction of several, targets in ascending order."""
    targets = np.concatenate([p.targets for p in parts])
    order = np.argsort(targets, kind="stable")

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts], axis=1)[:, order]

    return Prediction(targets[order], cat("mean"), cat("sigma"), cat("rho"), cat("mode_prob"))


def query(predictor: Predictor, scene: Scene, trajectories: np.ndarray) -> Prediction:
    """Responses of every non-ego agent to each candidate; ``trajectories`` (K, 25, 2) world xy."""
    plans = rough_from_dense(trajectories) - scene.origin
    targets = np.arange(1, scene.num_agents)
    try:
        if hasattr(predictor, "predict_trajectories"):  # the oracle rolls out exactly what would be executed
            prediction = predictor.predict_trajectories(scene, trajectories - scene.origin, targets)
        elif answers_everyone(predictor) or not len(targets):
            prediction = predictor.predict(scene, plans, targets)
        else:
            inside = in_predictor_area(scene)[targets]
            parts = [predictor.predict(scene, plans, targets[inside])] if inside.any() else []
            if (~inside).any():
                parts.append(ConstantVelocity().predict(scene, plans, targets[~inside]))
            prediction = parts[0] if len(parts) == 1 else _concat(parts)
    except Exception as err:  # any predictor failure falls back (Ctrl-C is no Exception and still stops)
        raise PredictionError(f"{getattr(predictor, 'name', type(predictor).__name__)}: {err}") from err
    if not (np.all(np.isfinite(prediction.mean)) and np.all(np.isfinite(prediction.sigma))
            and np.all(np.isfinite(prediction.mode_prob))):
        raise PredictionError(f"{predictor.name}: prediction contains NaN or inf")
    return prediction
