"""The prediction area in road metres: every target the area chooses sees the plan, on the merge ramp too."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from citsim.models.grid import extent_m
from citsim.models.network import ConditionalNet
from citsim.models.specs import MODEL_SPECS, model_spec
from citsim.predictors.neural import NeuralPredictor
from citsim.predictors.registry import load_predictor, training_area
from envs.area import AreaError, PredictionArea
from envs.collect import CollectConfig
from envs.plan import PLAN_TIMES
from planners.query import answered_by_predictor
from planner_scenes import scene

SMALL = dict(conv_dim=8, enc_dim=16, grid_embed=8, grid_dim=4, attn_dim=8, trans_dim=4, intention_dim=16,
             dec_hidden=16)
RAMP_Y = 14.5  # the merge ramp's centre; lane 1 is at y = 4 m, 10.5 m away


def merge_scene():
    """The ego on the ramp, a car 10 m ahead on lane 1 (10.5 m to its left), one on lane 0 (14.5 m)."""
    return scene(ego_lane=2, ego_speed=22.0, others=[(1, 10.0, 24.0), (0, -5.0, 24.0)], ego_y=RAMP_Y)


def plans(speed: float, dy: float) -> np.ndarray:
    """One rough plan relative to the ego: ``speed`` m/s along the road, ``dy`` m sideways by 5 s."""
    return np.stack([speed * PLAN_TIMES, dy * PLAN_TIMES / PLAN_TIMES[-1]], axis=1)[None]


def response(predictor: NeuralPredictor, sc, plan: np.ndarray) -> np.ndarray:
    return predictor.predict(sc, plan, np.array([1])).mean


def test_every_model_grid_holds_the_default_area():
    area = CollectConfig().area
    for name, spec in MODEL_SPECS.items():
        half_length, half_width = extent_m(spec.cell_m)
        assert half_length >= max(area.ahead_m, area.behind_m) and half_width >= area.lateral_m, name


def test_a_merge_target_is_chosen_and_its_prediction_changes_with_the_plan():
    sc = merge_scene()
    predictor = NeuralPredictor("cit", _net("cit"), CollectConfig().area)
    assert answered_by_predictor(predictor, sc).tolist() == [False, True, False]  # lane 1 in, lane 0 out
    keep = response(predictor, sc, plans(22.0, 0.0))
    merge_slow = response(predictor, sc, plans(11.0, -10.5))
    # the inputs differ only in the plan, so any difference is the plan's doing (an untrained net reacts weakly)
    assert np.abs(keep - merge_slow).max() > 0


def test_on_the_old_4_m_grid_the_same_target_cannot_see_the_plan():
    sc = merge_scene()
    old = NeuralPredictor("cit", _net("cit", cell_width_m=4.0), CollectConfig().area)
    np.testing.assert_array_equal(response(old, sc, plans(22.0, 0.0)), response(old, sc, plans(11.0, -10.5)))


def test_shipped_cit_answers_for_the_metric_area_its_data_recorded():
    shipped = load_predictor("cit")
    assert shipped.area == CollectConfig().area
    assert answered_by_predictor(shipped, merge_scene()).tolist() == [False, True, False]


def test_a_checkpoint_trained_on_lane_rule_data_keeps_that_area(tmp_path):
    old_record = {"metadata": {"config": {"area_ahead_m": 40.0, "area_behind_m": 30.0, "area_lanes": 1}}}
    area = training_area(tmp_path, {"data": {"train": [old_record, old_record]}})
    assert area == PredictionArea(40.0, 30.0, lanes=1, lateral_m=None)


def test_area_needs_exactly_one_lateral_rule():
    with pytest.raises(AreaError, match="exactly one of lanes and lateral_m"):
        PredictionArea(lanes=1)
    assert PredictionArea.from_config({"area_lanes": 1}).lanes == 1  # collected before the metric rule
    assert PredictionArea.from_metadata({"area": {"ahead_m": 30.0, "behind_m": 30.0, "lanes": None,
                                                  "lateral_m": 5.0}}).lateral_m == 5.0


def _net(name: str, **changes) -> ConditionalNet:
    torch.manual_seed(0)
    return ConditionalNet(dataclasses.replace(model_spec(name), **SMALL, **changes)).eval()
