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
    """Encodes xy sequences (B, T, 2) in metres into vectors (B, hidden).

    The convolution runs as one product of each frame's window (its frame and the neighbours the kernel
    reaches, zero-padded) with the kernel, frames first: that is the layout the LSTM steps through, so the
    LSTM reads it without a copy (``nn.Conv1d`` on 2 channels and the batch-first input's transpose cost
    the plan encoder's 9 x 20 tracks 0.4 ms here).
    """

    def __init__(self, conv_dim: int = 32, hidden: int = 64):
        super().__init__()
        self.conv = nn.Conv1d(2, conv_dim, kernel_size=3, padding=1)
        self.lstm = nn.LSTM(conv_dim, hidden, batch_first=True)

    def forward(self, xy: torch.Tensor) -> torch.Tensor:
        pad = self.conv.padding[0]
        frames = F.pad((xy * POSITION_SCALE).transpose(0, 1), (0, 0, 0, 0, pad, pad))  # (T + 2 pad, B, 2)
        windows = frames.unfold(0, self.conv.kernel_size[0], 1).flatten(2)  # (T, B, 2 x taps), as the kernel's
        h = leaky(torch.matmul(windows, self.conv.weight.flatten(1).T) + self.conv.bias)  # (T, B, conv_dim)
        _, (last, _) = self.lstm(h.transpose(0, 1))
        return leaky(last[0])
