"""The conditional query: one batched call for the predictor's area, constant velocity outside it."""

from __future__ import annotations

import numpy as np

from citsim.predictors.base import ConstantVelocity
from planners.query import in_predictor_area, query
from planner_scenes import EGO_X, scene


class Recording(ConstantVelocity):
    """Constant velocity that remembers how it was called."""

    name = "recording"
    conditional = True

    def __init__(self):
        self.calls = []

    def predict(self, scene, plans, targets=None):
        self.calls.append((np.asarray(plans).shape, np.asarray(targets).tolist()))
        return super().predict(scene, plans, targets)


def test_one_batched_call_covers_the_area_and_constant_velocity_the_rest():
    # agents 1-2 inside (+-50 m, +-1 lane), 3 too far ahead, 4 two lanes away
    sc = scene(ego_lane=1, ego_speed=25.0, others=[(1, 30.0, 20.0), (2, -10.0, 25.0), (1, 90.0, 20.0), (3, 5.0, 25.0)])
    assert in_predictor_area(sc).tolist() == [False, True, True, False, False]
    predictor = Recording()
    trajectories = np.stack([np.stack([EGO_X + 25.0 * np.arange(1, 26) * 0.2, np.full(25, 4.0)], axis=1)] * 7)
    prediction = query(predictor, sc, trajectories)
    assert predictor.calls == [((7, 5, 2), [1, 2])]  # one call: all 7 candidates x the 2 targets in its area
    assert prediction.targets.tolist() == [1, 2, 3, 4] and prediction.mean.shape[:2] == (7, 4)
    far = prediction.mean[0, 2, 0]  # agent 3 by constant velocity
    assert np.allclose(far[-1], [90.0 + 20.0 * 5.0, 0.0], atol=1e-3)
