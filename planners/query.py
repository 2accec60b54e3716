"""The conditional query: one batched predictor call per cycle for all candidates x vehicles.

The predictor answers for the vehicles its declared ``area`` covers (with a
full history; every vehicle when the area is ``None``); every other vehicle
of the Scene gets a constant-velocity forecast, so it still counts in the
cost. Both answers are merged into one ``Prediction`` whose targets are all
non-ego agents. The planner passes the scorer's ``MODE_MIN_PROB``, below which
the predictor need not decode a mode. A predictor that raises or breaks the contract (shapes,
NaN, probabilities) raises ``PredictionError``.
"""

from __future__ import annotations

import numpy as np

from citsim.predictors.base import ConstantVelocity, Prediction, Predictor, check_prediction
from envs.plan import rough_from_dense
from envs.scene import Scene


class PredictionError(RuntimeError):
    """The predictor failed or answered with something that breaks the contract."""


def answered_by_predictor(predictor: Predictor, scene: Scene) -> np.ndarray:
    """(A,) which agents (never the ego) ``predictor`` itself answers for."""
    if predictor.area is None:
        inside = np.ones(scene.num_agents, bool)
    else:
        lanes = scene.lane[:, -1]
        inside = (predictor.area.contains(scene.current[:, 0], lanes, lanes[0], scene.current[:, 1] - scene.current[0, 1])
                  & scene.history_mask.all(axis=1))
    inside[0] = False
    return inside


def _concat(parts: list[Prediction]) -> Prediction:
    """One Prediction of several, targets in ascending order."""
    targets = np.concatenate([p.targets for p in parts])
    order = np.argsort(targets, kind="stable")

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts], axis=1)[:, order]

    return Prediction(targets[order], cat("mean"), cat("sigma"), cat("rho"), cat("mode_prob"))


def _ask(predictor: Predictor, scene: Scene, trajectories: np.ndarray, targets: np.ndarray,
         min_mode_prob: float) -> Prediction:
    """``predictor``'s checked answer for ``targets``; PredictionError naming it and what was wrong."""
    try:
        prediction = predictor.predict_trajectories(scene, trajectories, targets, min_mode_prob=min_mode_prob)
        check_prediction(prediction, len(trajectories), targets)
    except Exception as err:  # any failure is the predictor's (Ctrl-C is no Exception and still stops)
        raise PredictionError(f"predictor {predictor.name!r}: {type(err).__name__}: {err}") from err
    return prediction


def query(predictor: Predictor, scene: Scene, trajectories: np.ndarray, min_mode_prob: float = 0.0) -> Prediction:
    """Responses of every non-ego agent to each candidate; ``trajectories`` (K, 25, 2) world xy; modes less
    probable than ``min_mode_prob`` may be left undecoded (``citsim.predictors.base``)."""
    relative = trajectories - scene.origin
    targets = np.arange(1, scene.num_agents)
    inside = answered_by_predictor(predictor, scene)[targets]
    parts = [_ask(predictor, scene, relative, targets[inside], min_mode_prob)] if inside.any() else []
    if (~inside).any() or not parts:
        parts.append(ConstantVelocity().predict(scene, rough_from_dense(relative), targets[~inside]))
    return parts[0] if len(parts) == 1 else _concat(parts)
