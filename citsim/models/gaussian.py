"""The bivariate Gaussian negative log-likelihood, the one implementation every loss and metric uses."""

from __future__ import annotations

import math

import torch

LOG_2PI = math.log(2 * math.pi)


def bivariate_nll(mean: torch.Tensor, sigma: torch.Tensor, rho: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """-log N(y; mean, sigma, rho) in nats, per point: mean, sigma, y (..., 2), rho (...,) -> (...,)."""
    d = (y - mean) / sigma
    one_minus = 1.0 - rho * rho
    z = d[..., 0] ** 2 + d[..., 1] ** 2 - 2.0 * rho * d[..., 0] * d[..., 1]
    return LOG_2PI + torch.log(sigma[..., 0] * sigma[..., 1]) + 0.5 * torch.log(one_minus) + 0.5 * z / one_minus


def mixture_nll(mean: torch.Tensor, sigma: torch.Tensor, rho: torch.Tensor, mode_logp: torch.Tensor,
                y: torch.Tensor) -> torch.Tensor:
    """-log sum_m p_m N(y_f; mode m, frame f) per frame, by log-sum-exp.

    mean, sigma (..., M, F, 2), rho (..., M, F), mode_logp (..., M), y (..., F, 2) -> (..., F).
    """
    log_lik = -bivariate_nll(mean, sigma, rho, y.unsqueeze(-3)) + mode_logp.unsqueeze(-1)
    return -torch.logsumexp(log_lik, dim=-2)
