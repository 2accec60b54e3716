"""The ego-centric fusion FCN: every target's intention in one 25 x 5 grid, mixed at two scales."""

from __future__ import annotations

import torch
from torch import nn

from citsim.models.encoders import leaky


class FusionFCN(nn.Module):
    """Fully convolutional: 3 x 3 conv at 25 x 5, stride-2 conv to 13 x 3, transposed conv back, skip sum."""

    def __init__(self, dim: int = 64):
        super().__init__()
        self.conv = nn.Conv2d(dim, dim, 3, padding=1)
        self.down = nn.Conv2d(dim, dim, 3, stride=2, padding=1)
        self.up = nn.ConvTranspose2d(dim, dim, 3, stride=2, padding=1)

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        fine = leaky(self.conv(grid))
        return leaky(self.up(leaky(self.down(fine)))) + fine
