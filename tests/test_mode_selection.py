"""``min_mode_prob``: the networks decode only the modes that reach it, and the scorer weighs every predictor
by the same rule."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from citsim.models.network import ConditionalNet
from citsim.models.traced import TracedForward
from citsim.predictors.base import NUM_MODES, ConstantVelocity, Prediction
from citsim.predictors.neural import NeuralPredictor
from citsim.training.data import sample_scene
from citsim.training.synthetic import synthetic_samples
from planners.reference import MarginalOracle, OracleResponses
from planners.scoring import MODE_MIN_PROB, mode_weights, top_modes
from test_model_speed import scene_input
from test_models import small_net

TOL = dict(rtol=1e-5, atol=1e-5)


def peaked(net: ConditionalNet, inp, gain: float = 20.0) -> ConditionalNet:
    """``net`` with maneuver heads whose logits grow with one direction of the decoder's input, from 0 at the
    first row (uniform: 6 modes kept) to ``gain`` at the row farthest from it (one mode kept)."""
    seen = []
    hook = net.decoder.register_forward_pre_hook(lambda module, args: seen.append(args[0]))
    with torch.no_grad():
        net(inp)
    hook.remove()
    z = seen[0]
    u = torch.randn(z.shape[1], generator=torch.Generator().manual_seed(0))
    t = z @ u
    scale = gain / (t - t[0]).abs().max()
    offset = -scale * t[0]
    with torch.no_grad():
        for head, signs in ((net.decoder.lateral, [1.0, 0.0, -1.0]), (net.decoder.longitudinal, [1.0, -1.0])):
            signs = torch.tensor(signs)
            head.weight.copy_(signs[:, None] * scale * u[None])
            head.bias.copy_(signs * offset)
    return net


@pytest.mark.parametrize("name", ["cit", "pip", "cslstm"])
def test_the_kept_modes_are_the_full_forwards_and_the_others_copy_the_best(name):
    inp = scene_input(plans=4, vehicles=12, seed=1)
    net = peaked(small_net(name), inp)
    with torch.inference_mode():
        full, some = net(inp), net(inp, MODE_MIN_PROB)
        traced = TracedForward(net)(inp, MODE_MIN_PROB)
    prob = full["mode_logp"].exp()
    kept = (prob >= MODE_MIN_PROB) | (prob == prob.max(-1, keepdim=True).values)
    counts = kept.sum(-1)
    assert counts.min() == 1 and counts.max() == NUM_MODES  # rows with one and with every mode
    assert torch.equal(some["mode_logp"].exp() > 0, kept)
    torch.testing.assert_close(some["mode_logp"].exp(), torch.where(kept, prob, 0) / (prob * kept).sum(-1, True),
                               **TOL)
    best = prob.argmax(-1)
    for output in ("mean", "sigma", "rho"):
        torch.testing.assert_close(some[output][kept], full[output][kept], **TOL, msg=output)
        copied = full[output].gather(2, best.view(*best.shape, 1, *[1] * (full[output].dim() - 3)).expand_as(
            full[output][:, :, :1]))  # (K, T, 1, ...) each row's most probable mode
        torch.testing.assert_close(some[output], torch.where(
            kept.view(*kept.shape, *[1] * (full[output].dim() - 3)), full[output], copied), **TOL, msg=output)
    for output, value in traced.items():  # the selection runs inside the trace
        torch.testing.assert_close(value, some[output], **TOL, msg=output)


def test_zero_decodes_every_mode_and_the_predictor_passes_the_threshold_on():
    d = synthetic_samples(1, seed=3)
    scene = sample_scene(d, 0)
    plans = np.zeros((3, 5, 2)) + np.linspace(5, 25, 5)[None, :, None] * [1, 0]
    net = small_net("cit")
    predictor = NeuralPredictor("cit", net)
    every, default = predictor.predict(scene, plans, min_mode_prob=0.0), predictor.predict(scene, plans)
    np.testing.assert_array_equal(every.mean, default.mean)
    assert np.all(every.mode_prob > 0)
    only_best = predictor.predict(scene, plans, min_mode_prob=1.0)  # nothing reaches 1: each row's best alone
    assert np.all((only_best.mode_prob > 0).sum(-1) == 1) and np.allclose(only_best.mode_prob.max(-1), 1)
    one = predictor.predict(scene, plans[:1], np.array([1]), min_mode_prob=1.0)  # one pair: five empty parts
    best = every.mode_prob[0, 0].argmax()
    np.testing.assert_allclose(one.mean[0, 0], np.broadcast_to(every.mean[0, 0, best], one.mean[0, 0].shape),
                               **TOL)
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="min_mode_prob"):
            predictor.predict(scene, plans, min_mode_prob=bad)
        with pytest.raises(ValueError, match="min_mode_prob"):
            ConstantVelocity().predict(scene, plans, min_mode_prob=bad)


def test_the_oracles_take_the_threshold_and_refuse_a_bad_one():
    for predictor in (OracleResponses(None), MarginalOracle(None)):
        with pytest.raises(ValueError, match="min_mode_prob"):
            predictor.predict_trajectories(None, np.zeros((1, 25, 2)), min_mode_prob=2.0)


def test_the_scorer_weighs_modes_below_the_threshold_zero_for_every_predictor():
    prob = np.array([[[0.5, 0.3, 0.1, 0.0995, 0.0005, 0.0], [1.0, 0, 0, 0, 0, 0]]])
    weights = mode_weights(prob)
    np.testing.assert_allclose(weights[0, 0], [0.5, 0.3, 0.1, 0.0995, 0, 0] / np.float64(0.9995))
    np.testing.assert_array_equal(weights[0, 1], prob[0, 1])
    mean = np.zeros((1, 2, NUM_MODES, 25, 2))
    kept, _, _ = top_modes(Prediction(np.arange(1, 3), mean, mean + 1, mean[..., 0], prob))
    assert kept.shape == (1, 2, NUM_MODES) and kept[0, 0, 4] == 0  # m = 6 holds the left-out mode at weight 0
    full = mode_weights(prob)
    left_out = np.where(prob >= MODE_MIN_PROB, prob, 0)
    np.testing.assert_allclose(mode_weights(left_out / left_out.sum(-1, keepdims=True)), full)  # one rule
