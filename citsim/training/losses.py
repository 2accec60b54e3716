"""Training losses (PiP's recipe): MSE of the true maneuver's mean, then its NLL plus maneuver cross-entropy."""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from citsim.models.gaussian import bivariate_nll
from citsim.training.data import Truth
from envs.dataset import LONGITUDINAL_MANEUVERS


def true_mode(out: dict[str, torch.Tensor], truth: Truth) -> dict[str, torch.Tensor]:
    """The first plan's outputs of each target's true maneuver: mean (T, 25, 2), sigma, rho."""
    mode = truth.lateral * len(LONGITUDINAL_MANEUVERS) + truth.longitudinal
    pick = lambda v: v[0, torch.arange(len(mode)), mode]  # noqa: E731
    return {"mean": pick(out["mean"]), "sigma": pick(out["sigma"]), "rho": pick(out["rho"])}


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (values * mask).sum() / mask.sum().clamp_min(1)


def mse_loss(out: dict[str, torch.Tensor], truth: Truth) -> torch.Tensor:
    """Mean squared position error (m^2) of the true maneuver's mean, over valid frames."""
    m = true_mode(out, truth)
    return _masked_mean(((m["mean"] - truth.future) ** 2).sum(-1), truth.future_mask)


def lateral_weights(prior: np.ndarray, balance: float) -> torch.Tensor:
    """Cross-entropy weights (3,) of the lateral classes: frequency ** -balance, averaging 1 over the data.

    Classes absent from the data get weight 0 (they contribute no term anyway).
    """
    prior = np.asarray(prior, np.float64)
    weights = np.zeros_like(prior)
    present = prior > 0
    weights[present] = prior[present] ** -balance
    return torch.as_tensor(weights / (prior * weights).sum(), dtype=torch.float32)


def counterfactual_loss(out: dict[str, torch.Tensor], truth: Truth, state_key: torch.Tensor) -> torch.Tensor:
    """Mean squared error (m^2 per frame) of the predicted change of a target between two samples of one
    branching state against its true change: every consecutive pair of rows with one ``state_key`` (T,)
    (``data.state_keys``: one vehicle in one state). The history is the same in both, so whatever the
    prediction gets wrong from the history alone cancels, and what is left is the response to the ego's
    plan. Frames count where both futures are known (``truth.future_mask``). 0 without such pairs.
    """
    order = torch.argsort(state_key, stable=True)
    key = state_key[order]
    pair = torch.nonzero(key[1:] == key[:-1])[:, 0]
    if len(pair) == 0:
        return out["mean"].sum() * 0.0
    first, second = order[pair], order[pair + 1]
    mean = true_mode(out, truth)["mean"]
    error = (mean[first] - mean[second]) - (truth.future[first] - truth.future[second])
    return _masked_mean((error ** 2).sum(-1), truth.future_mask[first] & truth.future_mask[second])


def nll_loss(out: dict[str, torch.Tensor], truth: Truth, lateral_weight: torch.Tensor | None = None) -> torch.Tensor:
    """NLL (nats per frame) of the truth under the true maneuver, plus both maneuver cross-entropies.

    ``lateral_weight`` (3,) weights the lateral cross-entropy per true class (``lateral_weights``).
    """
    m = true_mode(out, truth)
    nll = _masked_mean(bivariate_nll(m["mean"], m["sigma"], m["rho"], truth.future), truth.future_mask)
    lat = -out["lat_logp"][0][torch.arange(len(truth.lateral)), truth.lateral]
    if lateral_weight is not None:
        lat = lat * lateral_weight[truth.lateral]
    return nll + lat.mean() + F.nll_loss(out["lon_logp"][0], truth.longitudinal)
