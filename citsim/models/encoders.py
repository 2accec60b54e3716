"""The track encoder shared by every model: 1D convolution (2 -> 32) then an LSTM (64)."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

LEAKY_SLOPE = 0.1  # the paper's leaky ReLU, used for every layer
POSITION_SCALE = 0.1  # metres -> network units (tracks span tens of metres)


def leaky(x: torch.Tensor) -> torch.Tensor:
    return F.leaky_relu(x, LEAKY_SLOPE)


class TrackEncoder(nn.Module):
    """Encodes xy sequences (B, T, 2) in metres into vectors (B, hidden)."""

    def __init__(self, conv_dim: int = 32, hidden: int = 64):
        super().__init__()
        self.conv = nn.Conv1d(2, conv_dim, kernel_size=3, padding=1)
        self.lstm = nn.LSTM(conv_dim, hidden, batch_first=True)

    def forward(self, xy: torch.Tensor) -> torch.Tensor:
        h = leaky(self.conv((xy * POSITION_SCALE).transpose(1, 2))).transpose(1, 2)
        _, (last, _) = self.lstm(h)
        return leaky(last[0])
