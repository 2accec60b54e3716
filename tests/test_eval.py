"""Open-loop evaluation: metric definitions on hand-made samples and the eval command's output."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from citsim.app.cli import main
from citsim.models.batch import densify_plans
from citsim.open_loop_metrics import MetricSums, evaluate
from citsim.predictors.base import ConstantVelocity
from citsim.training.data import coarse_plan, load_samples
from envs.plan import rough_from_dense
from citsim.training.synthetic import synthetic_samples
from envs.dataset import DatasetWriter, sample_fields


def two_branches(offset: float = 3.0) -> dict[str, np.ndarray]:
    """One branching state, two branches; in branch 1 the only target ends up ``offset`` m further back."""
    d = synthetic_samples(2, seed=0, max_agents=4)
    d["agent_mask"][:] = [True, True, False, False]
    d["is_target"][:] = [False, True, False, False]
    for k in ("history", "future"):
        d[k][1] = d[k][0]
    d["history"][:, 1] = d["history"][0, 1]
    now = d["history"][0, 1, -1]
    t = np.arange(1, 26) * 0.2
    cv = now[:2] + now[2:4] * t[:, None]
    d["future"][0, 1] = cv
    d["future"][1, 1] = cv - [offset, 0.0]
    d["lateral_maneuver"][:] = 0
    d["longitudinal_maneuver"][:] = 0
    d["branch"][:] = [0, 1]
    d["group"][:] = 7
    d["branch_crashed"][:] = False
    d["crashed"][:] = False
    return d


def test_constant_velocity_metrics_on_two_counterfactual_branches():
    r = evaluate(ConstantVelocity(), two_branches(3.0), rough=False)
    assert r["n_samples"] == 2 and r["n_targets"] == 2
    np.testing.assert_allclose(r["rmse_m"], np.sqrt(9.0 / 2), rtol=1e-5)  # errors 0 and 3 m at every horizon
    assert r["maneuver_accuracy"] == 1.0
    assert r["cf_pairs"] == 1
    assert r["cf_reaction_ade_m"] == pytest.approx(1.5, rel=1e-5)
    # a marginal predictor predicts no difference: its sensitivity error is the true difference
    assert r["cf_true_difference_m"] == pytest.approx(3.0, rel=1e-5)
    assert r["cf_sensitivity_error_m"] == pytest.approx(3.0, rel=1e-5)
    assert r["cf_reactive_pairs"] == 1 and r["cf_sensitivity_error_reactive_m"] == pytest.approx(3.0, rel=1e-5)
    assert evaluate(ConstantVelocity(), two_branches(0.5), rough=False)["cf_reactive_pairs"] == 0


def test_crashed_targets_are_left_out_of_the_counterfactual_figures(tmp_path):
    path = tmp_path / "cf.citsim"
    d = two_branches()
    d["branch_crashed"][1] = d["crashed"][1, 1] = True
    with DatasetWriter(path, sample_fields(4)) as w:
        w.append(d)
    r = evaluate(ConstantVelocity(), load_samples(path), rough=False)
    assert r["cf_targets"] == 1 and "cf_pairs" not in r


def test_eval_command_json_and_table(tmp_path, capsys):
    path = tmp_path / "cf.citsim"
    with DatasetWriter(path, sample_fields(4)) as w:
        w.append(two_branches())
    assert main(["eval", "--model", "cv", "--data", str(path), "--rough-plan", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("model", "n_samples", "rmse_m", "nll", "min_ade_m", "min_fde_m", "maneuver_accuracy",
                "cf_sensitivity_error_m", "lateral_confusion", "lane_change_recall", "lateral_ce",
                "excluded_crashed_samples", "excluded_crashed_targets"):
        assert key in doc
    assert len(doc["rmse_m"]) == 5 and doc["plan"] == "rough"
    assert main(["eval", "--model", "cv", "--data", str(path)]) == 0
    assert "| cv | full | 2.12/" in capsys.readouterr().out


def test_eval_command_refuses_unknown_models_and_missing_weights(tmp_path, capsys):
    path = tmp_path / "s.citsim"
    with DatasetWriter(path, sample_fields(8)) as w:
        w.append(synthetic_samples(4))
    assert main(["eval", "--model", "lstm", "--data", str(path)]) == 2
    assert "valid: cv, cit" in capsys.readouterr().err
    assert main(["eval", "--model", "cit", "--checkpoint", str(tmp_path / "none"), "--data", str(path)]) == 2
    assert "no checkpoint folder" in capsys.readouterr().err


def test_factual_only_loading_drops_branches(tmp_path):
    path = tmp_path / "cf.citsim"
    d = two_branches()
    d["branch"][0] = -1
    with DatasetWriter(path, sample_fields(4)) as w:
        w.append(d)
    assert len(load_samples(path)["branch"]) == 2
    assert load_samples(path, branches=False)["branch"].tolist() == [-1]


def test_branches_of_different_files_are_not_paired(tmp_path):
    paths = []
    for i, offset in enumerate((3.0, 1.0)):  # same group ids in both files (another scenario, same seeds)
        paths.append(tmp_path / f"cf{i}.citsim")
        with DatasetWriter(paths[-1], sample_fields(4)) as w:
            w.append(two_branches(offset))
    r = evaluate(ConstantVelocity(), load_samples(paths), rough=False)
    assert r["cf_pairs"] == 2
    assert r["cf_true_difference_m"] == pytest.approx(2.0, rel=1e-5)


def test_crashed_samples_are_out_of_the_headline_figures_and_reported_on_request(tmp_path, capsys):
    path = tmp_path / "cf.citsim"
    d = two_branches(3.0)
    d["branch_crashed"][1] = d["crashed"][1, 1] = True  # the target that ends up 3 m from constant velocity
    with DatasetWriter(path, sample_fields(4)) as w:
        w.append(d)
    assert len(load_samples(path)["branch"]) == 1 and len(load_samples(path, crashed=True)["branch"]) == 2
    assert main(["eval", "--model", "cv", "--data", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["n_targets"] == 1 and doc["rmse_m"] == pytest.approx([0.0] * 5, abs=1e-4)
    assert doc["excluded_crashed_samples"] == 1 and doc["excluded_crashed_targets"] == 1 and "crashed" not in doc
    assert main(["eval", "--model", "cv", "--data", str(path), "--include-crashed", "--json"]) == 0
    crashed = json.loads(capsys.readouterr().out)["crashed"]
    assert crashed["n_targets"] == 1 and crashed["rmse_m"] == pytest.approx([3.0] * 5, rel=1e-4)


def test_lateral_head_metrics_use_the_lateral_marginal():
    sums = MetricSums(lateral_prior=np.array([0.8, 0.1, 0.1]))
    # mode m = lateral * 2 + longitudinal; target 0: keep, 1: left, 2: right, 3: left
    prob = torch.full((4, 6), 0.02)
    prob[0, 0] = prob[1, 2] = prob[2, 1] = prob[3, 3] = 0.9  # 0 keep, 1 left, 2 keep, 3 left
    prob /= prob.sum(-1, keepdim=True)
    sums._lateral(prob.log(), np.array([0, 1, 2, 1]))
    sums.targets = 4
    out = sums.lateral()
    assert out["lateral_confusion"] == [[1, 0, 0], [0, 2, 0], [1, 0, 0]]
    assert out["lane_change_recall"] == pytest.approx(2 / 3)
    marginal = prob.view(4, 3, 2).sum(-1)
    assert out["lateral_ce"] == pytest.approx(-marginal[[0, 1, 2, 3], [0, 1, 2, 1]].log().mean().item(), rel=1e-5)
    assert out["lateral_ce_prior"] == pytest.approx(-np.log([0.8, 0.1, 0.1, 0.1]).mean())


def test_constant_velocity_has_no_lateral_cross_entropy_on_a_lane_change():
    d = two_branches()
    d["lateral_maneuver"][0, 1] = 1
    r = evaluate(ConstantVelocity(), d, rough=False)
    assert r["lateral_ce"] is None and r["lane_change_recall"] == 0.0


def test_rough_plan_is_a_coarse_candidate_not_the_future_sampled_at_1_hz():
    t = np.arange(1, 26) * 0.2
    brake_then_go = 20 * t - 3 * np.minimum(t, 2) ** 2 + 3 * np.maximum(t - 3, 0) ** 2  # speed 20 -> 8 -> 20 m/s
    future = np.stack([brake_then_go, -3.5 * np.clip(t - 1, 0, 2) / 2], -1)
    start_velocity = np.array([20.0, 0.0])
    coarse = coarse_plan(future, start_velocity)
    np.testing.assert_allclose(coarse[-1], future[-1], atol=1e-9)  # it ends where the future does
    assert np.all(np.diff(coarse[:, 0]) > 0)
    sampled = densify_plans(rough_from_dense(future), start_velocity)
    assert np.abs(coarse - future).max() > 5 * np.abs(sampled - future).max()  # the speed profile is the planner's
