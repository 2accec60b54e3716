"""The conditional query: one batched call for the predictor's area, constant velocity outside it."""

from __future__ import annotations

import numpy as np

import pytest

from citsim.predictors.base import ConstantVelocity
from envs.area import PredictionArea
from planners.query import PredictionError, answered_by_predictor, query
from planner_scenes import EGO_X, scene


class Recording(ConstantVelocity):
    """Constant velocity over a prediction area of +-50 m x 6 m that remembers how it was called."""

    name = "recording"
    conditional = True
    area = PredictionArea(lateral_m=6.0)

    def __init__(self):
        self.calls = []

    def predict(self, scene, plans, targets=None, *, min_mode_prob=0.0):
        self.calls.append((np.asarray(plans).shape, np.asarray(targets).tolist()))
        return super().predict(scene, plans, targets, min_mode_prob=min_mode_prob)


def test_one_batched_call_covers_the_area_and_constant_velocity_the_rest():
    # agents 1-2 inside (+-50 m, 0 and 4 m across), 3 too far ahead, 4 two lanes (8 m) away
    sc = scene(ego_lane=1, ego_speed=25.0, others=[(1, 30.0, 20.0), (2, -10.0, 25.0), (1, 90.0, 20.0), (3, 5.0, 25.0)])
    predictor = Recording()
    assert answered_by_predictor(predictor, sc).tolist() == [False, True, True, False, False]
    trajectories = np.stack([np.stack([EGO_X + 25.0 * np.arange(1, 26) * 0.2, np.full(25, 4.0)], axis=1)] * 7)
    prediction = query(predictor, sc, trajectories)
    assert predictor.calls == [((7, 5, 2), [1, 2])]  # one call: all 7 candidates x the 2 targets in its area
    assert prediction.targets.tolist() == [1, 2, 3, 4] and prediction.mean.shape[:2] == (7, 4)
    far = prediction.mean[0, 2, 0]  # agent 3 by constant velocity
    assert np.allclose(far[-1], [90.0 + 20.0 * 5.0, 0.0], atol=1e-3)


def test_the_area_a_predictor_declares_decides_what_it_is_asked():
    sc = scene(ego_lane=1, ego_speed=25.0, others=[(1, 30.0, 20.0), (1, 80.0, 20.0), (3, 5.0, 25.0)])
    wide = Recording()
    wide.area = PredictionArea(ahead_m=100.0, behind_m=100.0, lateral_m=10.0)
    assert answered_by_predictor(wide, sc).tolist() == [False, True, True, True]
    by_lanes = Recording()  # the area of a checkpoint whose data recorded a lane count (before the metric rule)
    by_lanes.area = PredictionArea.from_metadata({"area": {"ahead_m": 50.0, "behind_m": 50.0, "lanes": 1}})
    assert answered_by_predictor(by_lanes, sc).tolist() == [False, True, False, False]
    everyone = Recording()
    everyone.area = None
    assert answered_by_predictor(everyone, sc).tolist() == [False, True, True, True]


@pytest.mark.parametrize("defect, message", [
    ("raises", "RuntimeError: model offline"),
    ("nan", "mean contains NaN"),
    ("shape", "mean has shape"),
    ("probability", "mode_prob must"),
])
def test_a_predictor_breaking_the_contract_is_named_with_what_was_wrong(defect, message):
    class Broken(ConstantVelocity):
        name = "broken"

        def predict(self, scene, plans, targets=None, *, min_mode_prob=0.0):
            if defect == "raises":
                raise RuntimeError("model offline")
            p = super().predict(scene, plans, targets, min_mode_prob=min_mode_prob)
            mean, prob = p.mean.copy(), p.mode_prob.copy()
            if defect == "nan":
                mean[0, 0, 0, 3, 1] = np.nan
            elif defect == "shape":
                mean = mean[:, :, :, :5]
            else:
                prob[:] = 0.5
            return type(p)(p.targets, mean, p.sigma, p.rho, prob)

    sc = scene(ego_lane=1, ego_speed=25.0, others=[(1, 30.0, 20.0)])
    trajectories = np.stack([np.stack([EGO_X + 25.0 * np.arange(1, 26) * 0.2, np.full(25, 4.0)], axis=1)] * 3)
    with pytest.raises(PredictionError, match=rf"predictor 'broken'.*{message}"):
        query(Broken(), sc, trajectories)
