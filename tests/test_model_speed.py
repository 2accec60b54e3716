"""The fast forward pass computes what the reference one did (``model_reference``), to 1e-5."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from citsim.models.attention import DomainTransform
from citsim.models.batch import densify_plans, make_input
from citsim.models.encoders import leaky
from citsim.models.fusion import FusionFCN
from citsim.models.grid import GRID_CELLS, cell_index, place, scatter_to_grid
from citsim.models.network import ConditionalNet
from citsim.models.social import SocialPooling
from citsim.models.specs import MODEL_SPECS
from citsim.models.traced import OUTPUTS, TracedForward, example_input
from citsim.predictors.base import default_targets
from citsim.predictors.neural import NeuralPredictor
from citsim.predictors.registry import WEIGHTS_DIR, load_predictor
from citsim.training.data import sample_scene
from citsim.training.synthetic import synthetic_samples
from envs.plan import PLAN_TIMES
from model_reference import reference_forward

TOL = dict(rtol=1e-5, atol=1e-5)
ROOT = Path(__file__).resolve().parent.parent


def scene_input(plans: int = 9, vehicles: int = 20, seed: int = 0):
    """The ego and ``vehicles`` others, ``plans`` rough plans to the left, straight and right at three speeds."""
    arrays = synthetic_samples(1, seed, max_agents=vehicles + 1)
    arrays["agent_mask"][:] = True
    arrays["history_mask"][:] = True
    scene = sample_scene(arrays, 0)
    speed = float(scene.history[0, -1, 2])
    rough = np.stack([np.stack([(speed + dv) * PLAN_TIMES, np.full(5, dy) * np.minimum(PLAN_TIMES / 3, 1)], 1)
                      for dy in (-4.0, 0.0, 4.0) for dv in (-3.0, 0.0, 3.0)])[:plans]
    targets = default_targets(scene)
    dense = densify_plans(rough, scene.history[0, -1, 2:4])
    return make_input(scene.history[None], scene.history_mask[None], np.ones((1, scene.num_agents), bool),
                      np.zeros(len(targets), np.int64), targets, dense[None])


def assert_same(net: ConditionalNet, inp) -> None:
    with torch.inference_mode():
        fast, reference = net(inp), reference_forward(net, inp)
    assert fast.keys() == reference.keys()
    for name in fast:
        torch.testing.assert_close(fast[name], reference[name], **TOL, msg=name)


def randomised(make, seed: int):
    """A module with torch's random initialisation (biases too, so empty grid cells are not zero)."""
    torch.manual_seed(seed)
    return make().eval()


@pytest.mark.parametrize("name", sorted(MODEL_SPECS))
def test_every_model_with_random_weights_matches_the_reference(name):
    assert_same(randomised(lambda: ConditionalNet(MODEL_SPECS[name]), 0), scene_input())


@pytest.mark.parametrize("changes", [dict(pool_rows=5), dict(pool_rows=1, grid_dim=8, enc_dim=32, heads=4),
                                     dict(frames_per_step=1, dec_hidden=32), dict(track_frame="flow")])
def test_other_widths_and_grid_pooling_match_the_reference(changes):
    spec = dataclasses.replace(MODEL_SPECS["cit"], **changes)
    assert_same(randomised(lambda: ConditionalNet(spec), 1), scene_input(plans=4, vehicles=7, seed=1))


@pytest.mark.parametrize("far", [slice(1, 7), slice(1, None)])
def test_targets_whose_grids_miss_the_ego_match_the_reference(far):
    """Their plans are not encoded (pooling places no vector off the grid); the outputs are the reference's, with
    some such targets and with only such."""
    inp = scene_input()
    moved = torch.zeros_like(inp.history)
    moved[0, far, :, 0], moved[0, 7, :, 1] = 120.0, 25.0  # 120 m ahead, and one 25 m to the side
    inp = dataclasses.replace(inp, history=inp.history + moved)
    now = inp.history[0, :, -1]
    assert (~cell_index(now[0] - now[inp.target_agent])[1]).sum() >= 7
    net = randomised(lambda: ConditionalNet(MODEL_SPECS["cit"]), 0)
    assert_same(net, inp)
    with torch.inference_mode():  # a trace made where every grid reaches the ego
        traced, eager = TracedForward(net)(inp), net(inp)
    for name in OUTPUTS:
        torch.testing.assert_close(traced[name], eager[name], **TOL, msg=name)


@pytest.mark.parametrize("name", ["cit", "cit_v5", "pip", "cslstm"])
def test_shipped_weights_match_the_reference(name):
    if not (WEIGHTS_DIR / name).is_dir():
        pytest.skip(f"no shipped {name} weights")
    assert_same(load_predictor(name).net, scene_input())


@pytest.mark.parametrize("pool_rows", [1, 3, 5])
def test_single_vector_pooling_equals_the_grid_convolutions_on_and_off_the_grid(pool_rows):
    """3 vectors at each of 300 positions (about a sixth off the grid, some at its edges) in 900 grids."""
    pool = randomised(lambda: SocialPooling(16, 8, 4, pool_rows), 2)
    k, n = 3, 300
    features = torch.randn(k, n, 16)
    rel = torch.stack([torch.rand(n) * 130 - 65, torch.rand(n) * 30 - 15], 1)
    rel[:4] = torch.tensor([[-49.9, -9.9], [49.9, 9.9], [-49.9, 9.9], [49.9, -9.9]])  # the corner cells
    with torch.inference_mode():
        grids = pool(features.flatten(0, 1), torch.arange(k * n), rel.repeat(k, 1), torch.ones(k * n, dtype=torch.bool),
                     k * n)
        empty, changed, at = pool.forward_single(features, rel)
        torch.testing.assert_close(place(empty, changed, at, 3), grids.view(k, n, -1, grids[0, 0].numel()), **TOL)


@pytest.mark.parametrize("changed_cells", [3, 9])
def test_attention_over_shared_tokens_equals_attention_over_every_plans_tokens(changed_cells):
    """Tokens the plans share but for a few cells per target (all of them: every shared key replaced)."""
    attend = randomised(lambda: DomainTransform(5, 8, 2, 4), 3)
    k, t, length = 4, 6, 9
    shared, changed, other = torch.randn(t, length, 5), torch.randn(k, t, changed_cells, 5), torch.randn(1, t, 7, 5)
    at = torch.stack([torch.randperm(length)[:changed_cells] for _ in range(t)])
    tokens = place(shared, changed, at, 2)  # (K, T, L, 5)
    with torch.inference_mode():
        torch.testing.assert_close(attend.shared_queries(shared, changed, at, other), attend(tokens, other), **TOL)
        torch.testing.assert_close(attend.shared_keys(other, shared, changed, at), attend(other, tokens), **TOL)


def test_attention_over_shared_keys_stays_finite_when_one_plan_scores_far_above_the_rest():
    """Scores hundreds apart (exp would overflow or vanish without the common maximum) give the softmax's
    weights still: each plan's own keys far above the shared ones for some plans, far below for others."""
    attend = randomised(lambda: DomainTransform(5, 8, 2, 4), 6)
    k, t, length, n = 3, 4, 9, 3
    shared, other = torch.randn(t, length, 5), torch.randn(1, t, 7, 5)
    changed = torch.randn(k, t, n, 5) * torch.tensor([100.0, 1.0, -100.0])[:, None, None, None]
    at = torch.stack([torch.randperm(length)[:n] for _ in range(t)])
    with torch.inference_mode():
        got = attend.shared_keys(other, shared, changed, at)
        assert torch.isfinite(got).all()
        torch.testing.assert_close(got, attend(other, place(shared, changed, at, 2)), **TOL)


def test_fusion_of_placed_vectors_equals_the_dense_convolutions():
    """Vectors sharing cells, at the grid's edges and off it, in several grids."""
    fusion = randomised(lambda: FusionFCN(6), 4)
    n, grids, cell_m = 60, 5, (4.0, 5.0)
    features, grid_id = torch.randn(n, 6), torch.randint(0, grids, (n,))
    rel = torch.stack([torch.rand(n) * 120 - 60, torch.rand(n) * 30 - 15], 1)
    rel[:3] = rel[3]  # three more vectors in one cell
    dense = scatter_to_grid(features, grid_id, rel, torch.ones(n, dtype=torch.bool), grids, cell_m)
    with torch.inference_mode():
        fine = leaky(fusion.conv(dense))
        fused = leaky(fusion.up(leaky(fusion.down(fine)))) + fine
        cell, inside = cell_index(rel, cell_m)
        want = fused.permute(0, 2, 3, 1).reshape(-1, 6)[grid_id * GRID_CELLS + cell] * inside[:, None]
        torch.testing.assert_close(fusion(features, grid_id, rel, grids, cell_m), want, **TOL)


@pytest.mark.parametrize("name", sorted(MODEL_SPECS))
def test_the_traced_forward_matches_the_network_at_other_sizes(name):
    """One trace (made on 9 plans x 21 slots) runs other numbers of plans, slots, targets and untracked slots."""
    net = randomised(lambda: ConditionalNet(MODEL_SPECS[name]), 3)
    traced = TracedForward(net)
    inputs = [scene_input(plans=12, vehicles=25, seed=2), scene_input(plans=1, vehicles=2, seed=3)]
    inputs += [example_input(plans, agents, seed) for plans, agents, seed in [(5, 3, 4), (12, 30, 5), (2, 11, 6)]]
    with torch.inference_mode():
        for inp in inputs:
            fast, eager = traced(inp), net(inp)
            assert set(fast) == set(OUTPUTS) <= set(eager)
            for output in OUTPUTS:
                torch.testing.assert_close(fast[output], eager[output], **TOL, msg=output)


def test_a_trace_that_would_keep_its_sizes_is_refused():
    class SizedByLen(ConditionalNet):  # len() is a constant in a trace: the size it was traced at
        def forward(self, inp, min_mode_prob=0.0):
            out = super().forward(inp, min_mode_prob)
            return {**out, "mean": out["mean"] * len(inp.target_scene)}

    with pytest.raises(RuntimeError, match="traced mean differs from the network's"):
        TracedForward(randomised(lambda: SizedByLen(MODEL_SPECS["cslstm"]), 4))


def test_the_predictor_runs_the_trace_unless_told_not_to():
    net = randomised(lambda: ConditionalNet(MODEL_SPECS["cit"]), 5)
    assert isinstance(NeuralPredictor("cit", net).forward, TracedForward)
    assert NeuralPredictor("cit", net, traced=False).forward is net


def test_the_benchmark_compares_a_traced_forward_with_eager(monkeypatch):
    """``bench_predictor.py --compile trace``: the predictor's trace computes eager's outputs to 1e-5, at the
    benchmark's sizes and at others."""
    monkeypatch.syspath_prepend(str(ROOT / "experiments"))
    from bench_predictor import compare_modes

    compared = compare_modes("cit", {"enc_dim": 16, "dec_hidden": 16}, ["trace"], threads=1, repeats=2)
    modes = {row["mode"]: row for row in compared["modes"]}
    assert set(modes) == {"eager", "trace"} and compared["weights"] == "untrained"
    assert modes["trace"]["max_difference"] <= 1e-5 and modes["trace"]["cpu_median_ms"] > 0
    assert modes["trace"]["max_difference_other_shapes"] <= 1e-5


def test_the_forward_comparison_loads_another_revisions_models_beside_these(monkeypatch, tmp_path):
    """``ab_forward.py --base HEAD``: the committed models, imported apart from this tree's, compute its outputs
    (to 1e-5 of each value's magnitude: a change of the order of float operations moves 100 m positions by an
    ulp, 7.6e-6)."""
    monkeypatch.syspath_prepend(str(ROOT / "experiments"))
    from ab_forward import base_models, compare

    base_net, base_traced = base_models("HEAD", tmp_path)
    assert base_net is not ConditionalNet and base_net.__module__ == ConditionalNet.__module__
    row = compare("cit_v1", base_net, base_traced, repeats=2)
    assert row["weights"] == "untrained" and row["max_relative_difference"] <= 1e-5 and row["this_cpu_median_ms"] > 0
