"""The networks: NLL, grid placement, shapes, ablation switches, rough plans, the predictor adapter."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch.distributions import MultivariateNormal

from citsim.models.batch import densify_plans, fill_history, model_input
from citsim.models.gaussian import bivariate_nll, mixture_nll
from citsim.models.grid import GRID_COLS, GRID_ROWS, cell_index, gather_from_grid, scatter_to_grid
from citsim.models.network import ConditionalNet, NetSpec, SpecError
from citsim.models.specs import MODEL_SPECS, model_spec
from citsim.predictors.neural import NeuralPredictor
from citsim.training.data import sample_scene
from citsim.training.synthetic import synthetic_samples
from envs.plan import ROUGH_FRAME_INDEX, rough_from_dense

SMALL = dict(conv_dim=8, enc_dim=16, grid_embed=8, grid_dim=4, attn_dim=8, trans_dim=4, intention_dim=16,
             dec_hidden=16)


def small_net(name: str = "cit", seed: int = 0, **changes) -> ConditionalNet:
    torch.manual_seed(seed)
    return ConditionalNet(dataclasses.replace(model_spec(name), **SMALL, **changes)).eval()


def sample_input(n: int = 3, k: int = 1, seed: int = 0):
    d = synthetic_samples(n, seed)
    plans = np.repeat(d["future"][:, :1], k, axis=1)
    return d, model_input(d["history"], d["history_mask"], d["agent_mask"], d["is_target"], plans)


def run(net, inp):
    with torch.no_grad():
        return net(inp)


def test_bivariate_nll_matches_torch_multivariate_normal():
    g = torch.Generator().manual_seed(0)
    mean, y = torch.randn(50, 2, generator=g), torch.randn(50, 2, generator=g) * 2
    sigma = torch.rand(50, 2, generator=g) + 0.1
    rho = torch.rand(50, generator=g) * 1.8 - 0.9
    cov = torch.stack([torch.stack([sigma[:, 0] ** 2, rho * sigma[:, 0] * sigma[:, 1]], -1),
                       torch.stack([rho * sigma[:, 0] * sigma[:, 1], sigma[:, 1] ** 2], -1)], -2)
    expected = -MultivariateNormal(mean, covariance_matrix=cov).log_prob(y)
    torch.testing.assert_close(bivariate_nll(mean, sigma, rho, y), expected, rtol=1e-5, atol=1e-5)


def test_mixture_nll_is_log_sum_exp_over_modes():
    g = torch.Generator().manual_seed(1)
    mean = torch.randn(4, 6, 25, 2, generator=g)
    sigma = torch.rand(4, 6, 25, 2, generator=g) + 0.2
    rho = torch.rand(4, 6, 25, generator=g) - 0.5
    logp = torch.log_softmax(torch.randn(4, 6, generator=g), -1)
    y = torch.randn(4, 25, 2, generator=g)
    lik = torch.exp(-bivariate_nll(mean, sigma, rho, y[:, None])) * logp.exp()[..., None]
    torch.testing.assert_close(mixture_nll(mean, sigma, rho, logp, y), -torch.log(lik.sum(1)))


def test_neighbour_lands_in_its_grid_cell():
    # 10 m ahead, one lane (4 m) to the right of the grid centre: row (10 + 50) / 4 = 15, column (4 + 10) / 4 = 3
    rel = torch.tensor([[10.0, 4.0], [0.0, 0.0], [60.0, 0.0], [0.0, -12.0]])
    cell, inside = cell_index(rel)
    assert cell[0] == 15 * GRID_COLS + 3 and cell[1] == 12 * GRID_COLS + 2
    assert inside.tolist() == [True, True, False, False]
    feats = torch.arange(8.0).view(4, 2) + 1
    grid = scatter_to_grid(feats, torch.zeros(4, dtype=torch.long), rel, torch.ones(4, dtype=torch.bool), 1)
    assert grid.shape == (1, 2, GRID_ROWS, GRID_COLS)
    torch.testing.assert_close(grid[0, :, 15, 3], feats[0])
    torch.testing.assert_close(grid[0, :, 12, 2], feats[1])
    assert grid.abs().sum() == feats[:2].sum()  # the two outside the grid are not placed
    torch.testing.assert_close(gather_from_grid(grid, torch.zeros(4, dtype=torch.long), rel)[:2], feats[:2])


def test_fill_history_extrapolates_back_at_first_velocity():
    hist = np.zeros((1, 16, 5), np.float32)
    hist[0, 10:, 0] = 100 + np.arange(6) * 4.0
    hist[0, 10:, 2] = 20.0
    mask = np.zeros((1, 16), bool)
    mask[0, 10:] = True
    filled = fill_history(hist, mask)
    np.testing.assert_allclose(filled[0, :, 0][:10], 100 - 4.0 * np.arange(10, 0, -1), rtol=1e-6)
    np.testing.assert_allclose(filled[0, 10:, 0], hist[0, 10:, 0])


def test_rough_plan_densifies_through_its_waypoints_close_to_the_dense_one():
    t = np.arange(1, 26) * 0.2
    dense = np.stack([25 * t - 0.4 * t ** 2, 4 * np.clip(t / 4, 0, 1) ** 2 * (3 - 2 * np.clip(t / 4, 0, 1))], -1)
    out = densify_plans(rough_from_dense(dense), np.array([25.0, 0.0]))
    np.testing.assert_allclose(out[ROUGH_FRAME_INDEX], dense[ROUGH_FRAME_INDEX], atol=1e-9)
    assert np.abs(out - dense).max() < 0.3


@pytest.mark.parametrize("name", list(MODEL_SPECS))
def test_output_shapes_for_k_plans_and_n_targets(name):
    _, inp = sample_input(n=2, k=3)
    out = run(small_net(name), inp)
    t = len(inp.target_scene)
    assert out["mean"].shape == (3, t, 6, 25, 2) and out["sigma"].shape == (3, t, 6, 25, 2)
    assert out["rho"].shape == (3, t, 6, 25) and out["mode_logp"].shape == (3, t, 6)
    torch.testing.assert_close(out["mode_logp"].exp().sum(-1), torch.ones(3, t))
    assert (out["sigma"] > 0).all() and (out["rho"].abs() < 1).all()


def _other_plan(inp, dy: float = 4.0):
    plans = inp.plans.clone()
    plans[..., 1] += dy * torch.linspace(0, 1, 25)
    return dataclasses.replace(inp, plans=plans)


def _moved_neighbours(d):
    """Same scenes with every non-ego, non-first-target vehicle's history shifted by 8 m."""
    h = d["history"].copy()
    h[:, 2:, :, 0] += 8.0
    mask = d["is_target"].copy()
    mask[:, 2:] = False
    before = model_input(d["history"], d["history_mask"], d["agent_mask"], mask, d["future"][:, :1])
    after = model_input(h, d["history_mask"], d["agent_mask"], mask, d["future"][:, :1])
    return before, after


def test_future_switch_decides_whether_the_plan_matters():
    _, inp = sample_input()
    for spec_name, conditional in [("cit", True), ("pip", True), ("cit_v3", True), ("cit_v2", False),
                                   ("cslstm", False), ("cit_v1", False)]:
        net = small_net(spec_name)
        changed = not torch.equal(run(net, inp)["mean"], run(net, _other_plan(inp))["mean"])
        assert changed == conditional, spec_name


def test_current_switch_decides_whether_neighbours_matter():
    d, _ = sample_input()
    before, after = _moved_neighbours(d)
    for spec_name, uses_neighbours in [("cit", True), ("cit_v2", True), ("cslstm", True), ("cit_v1", False)]:
        net = small_net(spec_name)
        changed = not torch.equal(run(net, before)["mean"], run(net, after)["mean"])
        assert changed == uses_neighbours, spec_name


def test_fusion_switch_lets_other_targets_intentions_reach_a_target():
    d, _ = sample_input()
    # the plan-only variant has no neighbour grid: other targets reach target 1 only through the fusion grid
    moved = d["history"].copy()
    moved[:, 2:, :, 0] += 8.0  # two cells further along the road
    inputs = [model_input(h, d["history_mask"], d["agent_mask"], d["is_target"], d["future"][:, :1])
              for h in (d["history"], moved)]
    first = inputs[0].target_agent == 1
    for fusion in (True, False):
        net = small_net("cit_v3", use_fusion=fusion)
        a, b = (run(net, inp)["mean"][:, first] for inp in inputs)
        assert (not torch.equal(a, b)) == fusion


def test_cross_and_self_attention_share_weights_but_compute_differently():
    _, inp = sample_input()
    cross, joint = small_net("cit_v5"), small_net("cit_v4")
    joint.load_state_dict(cross.state_dict())  # Variant 4 has the same parameters as Variant 5
    assert not torch.allclose(run(cross, inp)["mean"], run(joint, inp)["mean"])


def test_influence_evaluation_weights_are_in_the_computation():
    _, inp = sample_input()
    net = small_net("cit")
    before = run(net, inp)["mean"]
    with torch.no_grad():
        net.influence.weight[0].add_(0.5)  # favour the current domain
    assert not torch.allclose(before, run(net, inp)["mean"])
    assert not hasattr(small_net("cit_v5"), "influence")


def test_intention_channel_switch_adds_the_target_plane():
    with_channel, without = small_net("cit_v4"), small_net("cit_v4", intention_channel=False)
    assert with_channel.current_channel is not None and without.current_channel is None
    assert with_channel.to_current.q.in_features == without.to_current.q.in_features + 1


def _boosted(d, dv: float):
    """The same scenes with every vehicle, and the ego's plan, ``dv`` m/s faster along the road."""
    h = d["history"].copy()
    ago = (np.arange(h.shape[2]) - (h.shape[2] - 1)) * 0.2
    h[..., 0] += dv * ago
    h[..., 2] += dv
    plan = d["future"][:, :1].copy()
    plan[..., 0] += dv * np.arange(1, 26) * 0.2
    return model_input(h, d["history_mask"], d["agent_mask"], d["is_target"], plan)


def test_flow_frame_answers_a_uniformly_faster_scene_with_the_same_prediction_moved_along():
    d, inp = sample_input()
    boosted = _boosted(d, 7.0)
    shift = torch.zeros(25, 2)
    shift[:, 0] = 7.0 * torch.arange(1, 26) * 0.2
    flow, ground = small_net("cit", track_frame="flow"), small_net("cit")
    a, b = run(flow, inp), run(flow, boosted)
    torch.testing.assert_close(b["mean"], a["mean"] + shift, atol=1e-4, rtol=0)
    for name in ("sigma", "rho", "mode_logp"):
        torch.testing.assert_close(b[name], a[name], atol=1e-5, rtol=0)
    moved = run(ground, boosted)["mean"] - shift  # the road frame sees the speed (random weights: a small change)
    assert (moved - run(ground, inp)["mean"]).abs().max() > 1e-4 > (b["mean"] - shift - a["mean"]).abs().max()


def test_inconsistent_spec_is_refused():
    with pytest.raises(SpecError, match="needs both"):
        NetSpec(use_future=False)
    with pytest.raises(SpecError, match="track_frame 'ego' unknown; valid: ground, flow"):
        NetSpec(track_frame="ego")
    with pytest.raises(SpecError, match="unknown model setting"):
        NetSpec.from_dict({"bogus": 1})


def test_predictor_answers_all_plans_and_targets_in_one_call():
    d = synthetic_samples(1, seed=3)
    scene = sample_scene(d, 0)
    plans = np.stack([rough_from_dense(d["future"][0, 0]) + [0, dy] for dy in (-4.0, 0.0, 4.0, 8.0)])
    pred = NeuralPredictor("cit", small_net("cit")).predict(scene, plans, targets=np.array([2, 1]))
    assert pred.mean.shape == (4, 2, 6, 25, 2) and pred.mode_prob.shape == (4, 2, 6)
    assert pred.targets.tolist() == [2, 1]
    np.testing.assert_allclose(pred.mode_prob.sum(-1), 1.0, rtol=1e-5)
    assert not np.allclose(pred.mean[0], pred.mean[3])  # the plan changes the answer
    single = NeuralPredictor("cit", small_net("cit")).predict(scene, plans[2:3], targets=np.array([1]))
    np.testing.assert_allclose(single.mean[0, 0], pred.mean[2, 1], atol=1e-4)  # batching changes nothing


def test_predictor_refuses_nan_plans_and_bad_targets():
    d = synthetic_samples(1, seed=3)
    scene = sample_scene(d, 0)
    predictor = NeuralPredictor("cit", small_net("cit"))
    plans = np.zeros((2, 5, 2))
    plans[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        predictor.predict(scene, plans)
    with pytest.raises(ValueError, match="out of range"):
        predictor.predict(scene, np.zeros((1, 5, 2)), targets=np.array([99]))
    assert predictor.predict(scene, np.zeros((3, 5, 2)), targets=np.array([], int)).mean.shape == (3, 0, 6, 25, 2)
