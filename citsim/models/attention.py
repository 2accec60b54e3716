"""F^trans(Q, K, V) = FC(attn(Q, K, V)): multi-head scaled dot-product attention then a linear layer.

The Interaction Cross Domain module uses two of them, one per direction:
the current-domain intention queries the future domain and vice versa.
Tokens are the cells of an intention graph (HW tokens of D + 1 channels).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from citsim.models.encoders import leaky


class DomainTransform(nn.Module):
    """Queries (B, Lq, in_dim) attend to keys/values (B, Lk, in_dim); returns (B, Lq, out_dim)."""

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
        b, n, d = x.shape
        return x.view(b, n, self.heads, d // self.heads).transpose(1, 2)

    def forward(self, query: torch.Tensor, key_value: torch.Tensor) -> torch.Tensor:
        q, k, v = self._split(self.q(query)), self._split(self.k(key_value)), self._split(self.v(key_value))
        attended = F.scaled_dot_product_attention(q, k, v)  # (B, heads, Lq, d / heads)
        b, _, n, _ = attended.shape
        return leaky(self.fc(attended.transpose(1, 2).reshape(b, n, -1)))
