"""The ego-centric fusion FCN: every target's intention in one 25 x 5 grid, mixed at two scales."""

from __future__ import annotations

import torch
from torch import nn

from citsim.models.encoders import leaky
from citsim.models.grid import GRID_CELLS, cell_index, conv_placed


class FusionFCN(nn.Module):
    """Fully convolutional: 3 x 3 conv at 25 x 5, stride-2 conv to 13 x 3, transposed conv back, skip sum.

    It takes the vectors placed in the grids, not the grids: a grid holds a few vectors (one per target), so
    the first convolution is each vector times the kernel's taps, added into the cells the taps reach, rather
    than a convolution over mostly empty cells; the output is read at the vectors' own cells.
    """

    def __init__(self, dim: int = 64):
        super().__init__()
        self.conv = nn.Conv2d(dim, dim, 3, padding=1)
        self.down = nn.Conv2d(dim, dim, 3, stride=2, padding=1)
        self.up = nn.ConvTranspose2d(dim, dim, 3, stride=2, padding=1)

    def forward(self, features: torch.Tensor, grid_id: torch.Tensor, rel_xy: torch.Tensor, n_grids: int,
                cell_m: tuple[float, float]) -> torch.Tensor:
        """``features`` (P, D) placed in grids ``grid_id`` (P,) at offsets ``rel_xy`` (P, 2) from their centres
        (vectors sharing a cell add up; outside the grid: not placed) -> the fused maps at their cells (P, D),
        zeros outside."""
        cell, inside = cell_index(rel_xy, cell_m)
        fine = leaky(conv_placed(self.conv, features * inside[:, None], grid_id, cell, n_grids))
        fused = leaky(self.up(leaky(self.down(fine)))) + fine
        return fused.permute(0, 2, 3, 1).reshape(-1, fused.shape[1])[grid_id * GRID_CELLS + cell] * inside[:, None]
