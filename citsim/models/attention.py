"""F^trans(Q, K, V) = FC(attn(Q, K, V)): multi-head scaled dot-product attention then a linear layer.

The Interaction Cross Domain module uses two of them, one per direction:
the current-domain intention queries the future domain and vice versa.
Tokens are the cells of an intention graph (HW tokens of D + 1 channels).

Tokens come as (P, T, L, C): P plans (or 1 for tokens every plan shares,
such as the current domain's) by T targets. Shared tokens are projected
once, not once per plan, and keys every plan shares are attended to by all
plans' queries in one product per target. The future domain's tokens are
the same for every plan but for the cells near the ego's (``SocialPooling.
forward_single``): ``shared_queries`` and ``shared_keys`` attend those the
plans share once per target.

The output layer is linear and each query's attention weights sum to one, so each head's block of it is
applied to that head's values (one projection of the tokens with the product of the two layers' weights)
and the heads' results are summed: the same outputs (to float rounding) without the heads' outputs being
merged into one vector per query (a copy) and projected.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from citsim.models.encoders import leaky
from citsim.models.grid import place


class DomainTransform(nn.Module):
    """Queries (Pq, T, Lq, in_dim) attend to keys/values (Pk, T, Lk, in_dim); returns (P, T, Lq, out_dim).

    Pq and Pk are each 1 (shared by every plan) or P.
    """

    def __init__(self, in_dim: int, attn_dim: int = 32, heads: int = 2, out_dim: int = 16):
        super().__init__()
        if attn_dim % heads:
            raise ValueError(f"attention width {attn_dim} is not divisible by {heads} heads")
        self.heads = heads
        self.q = nn.Linear(in_dim, attn_dim)
        self.k = nn.Linear(in_dim, attn_dim)
        self.v = nn.Linear(in_dim, attn_dim)
        self.fc = nn.Linear(attn_dim, out_dim)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        """(..., L, heads * d) -> (..., heads, L, d)."""
        return x.unflatten(-1, (self.heads, x.shape[-1] // self.heads)).transpose(-2, -3)

    def _values(self, tokens: torch.Tensor) -> torch.Tensor:
        """(..., L, in_dim) -> each head's values through its block of the output layer (..., heads, L, out_dim)."""
        out_by_head = self.fc.weight.view(self.fc.out_features, self.heads, -1).transpose(0, 1)  # (heads, out, d)
        weight = torch.matmul(out_by_head, self.v.weight.view(self.heads, -1, self.v.in_features))  # (heads, out, in)
        bias = torch.matmul(out_by_head, self.v.bias.view(self.heads, -1, 1))  # (heads, out, 1)
        return self._split(F.linear(tokens, weight.flatten(0, 1), bias.flatten()))

    def _merge(self, attended: torch.Tensor) -> torch.Tensor:
        """(..., heads, L, out_dim) each head's share of the output layer -> its output (..., L, out_dim)."""
        return leaky(attended.sum(-3) + self.fc.bias)

    def forward(self, query: torch.Tensor, key_value: torch.Tensor) -> torch.Tensor:
        q, k, v = self._split(self.q(query)), self._split(self.k(key_value)), self._values(key_value)
        q = q * q.shape[-1] ** -0.5
        plans, targets, heads, length, width = q.shape
        folded = k.shape[0] == 1 < plans  # shared keys: every plan's queries in one product per target and head
        if folded:
            q = q.permute(1, 2, 0, 3, 4).reshape(1, targets, heads, plans * length, width)
        attended = torch.matmul(torch.softmax(torch.matmul(q, k.transpose(-1, -2)), -1), v)
        if folded:
            attended = attended.view(targets, heads, plans, length, -1).permute(2, 0, 1, 3, 4)
        return self._merge(attended)

    def shared_queries(self, shared: torch.Tensor, changed: torch.Tensor, at: torch.Tensor,
                       key_value: torch.Tensor) -> torch.Tensor:
        """``forward`` for queries (K, T, L, in_dim) that are ``shared`` (T, L, in_dim) but for ``changed`` (K, T,
        n, in_dim) at the cells ``at`` (T, n), keys/values (1, T, Lk, in_dim): a query the plans share is
        attended once, not once per plan. Returns (K, T, L, out_dim)."""
        k, t, n = changed.shape[:3]
        length = shared.shape[1]
        out = self(torch.cat([shared, changed.transpose(0, 1).flatten(1, 2)], 1)[None], key_value)[0]
        return place(out[:, :length], out[:, length:].view(t, k, n, -1).transpose(0, 1), at, 2)

    def shared_keys(self, query: torch.Tensor, shared: torch.Tensor, changed: torch.Tensor,
                    at: torch.Tensor) -> torch.Tensor:
        """``forward`` for queries (1, T, Lq, in_dim) and keys/values (K, T, L, in_dim) that are ``shared`` (T, L,
        in_dim) but for ``changed`` (K, T, n, in_dim) at the cells ``at`` (T, n): the softmax is summed in two
        parts, the shared keys' once per target, each plan's own n keys per plan, rescaled to a common maximum
        (the same weights as one softmax, to rounding). Returns (K, T, Lq, out_dim)."""
        q = self._split(self.q(query[0]))  # (T, heads, Lq, d)
        q = q * q.shape[-1] ** -0.5
        k_shared, v_shared = self._split(self.k(shared)), self._values(shared)  # (T, heads, L, d / out_dim)
        plans, targets, n = changed.shape[:3]
        by_target = changed.transpose(0, 1)  # (T, K, n, in_dim): each target's plans in one product
        k_changed = self._split(self.k(by_target)).transpose(1, 2).reshape(targets, self.heads, plans * n, -1)
        v_changed = self._values(by_target).transpose(1, 2)  # (T, heads, K, n, out_dim)
        scores = torch.matmul(q, k_shared.transpose(-1, -2))  # (T, heads, Lq, L)
        scores = scores.scatter(-1, at[:, None, None].expand(-1, *scores.shape[1:3], -1), -torch.inf)  # replaced
        top = scores.amax(-1, keepdim=True).clamp(min=torch.finfo(scores.dtype).min)  # finite if all replaced
        weights = torch.exp(scores - top)
        num, den = torch.matmul(weights, v_shared), weights.sum(-1)  # (T, heads, Lq, out_dim), (T, heads, Lq)
        own = torch.matmul(k_changed, q.transpose(-1, -2)).unflatten(2, (plans, n))  # (T, heads, K, n, Lq)
        top = top.transpose(-1, -2)  # (T, heads, 1, Lq)
        common = torch.maximum(own.amax(-2), top)  # (T, heads, K, Lq)
        own_weights = torch.exp(own - common[..., None, :])
        rescale = torch.exp(top - common)
        scale = 1 / (den[:, :, None] * rescale + own_weights.sum(-2))  # one over the softmax's denominator
        attended = torch.addcmul(torch.matmul(own_weights.transpose(-1, -2), v_changed) * scale[..., None],
                                 num[:, :, None], (rescale * scale)[..., None])  # (T, heads, K, Lq, out_dim)
        return self._merge(attended.permute(2, 0, 1, 3, 4))
