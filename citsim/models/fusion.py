"""The ego-centric fusion FCN: every target's intention in one 25 x 5 grid, mixed at two scales."""

from __future__ import annotations

import torch
from torch import nn

from citsim.models.encoders import leaky
from citsim.models.grid import GRID_CELLS, GRID_COLS, GRID_ROWS, cell_index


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

    def _first(self, features: torch.Tensor, grid_id: torch.Tensor, cell: torch.Tensor, n_grids: int) -> torch.Tensor:
        """``leaky(conv(grids))`` (G, D, R, C) of the grids holding ``features`` (P, D) at ``cell`` (P,)."""
        w = self.conv.weight  # (out, in, 2 r + 1, 2 r + 1)
        r, size, out = self.conv.padding[0], w.shape[-1], w.shape[0]
        # a vector at cell c adds kernel tap (r - d) times itself to the output at c + d: the flipped kernel
        taps = features @ w.flip(2, 3).permute(1, 2, 3, 0).reshape(w.shape[1], -1)  # (P, size * size * out)
        rows, cols = GRID_ROWS + 2 * r, GRID_COLS + 2 * r  # the grid with an r-cell margin the taps may reach
        offsets = torch.arange(size)
        at = (cell // GRID_COLS)[:, None, None] + offsets[:, None]  # (P, size, 1) padded rows of the taps
        at = (grid_id[:, None, None] * rows + at) * cols + (cell % GRID_COLS)[:, None, None] + offsets
        acc = features.new_zeros(n_grids * rows * cols, out).index_add_(0, at.flatten(), taps.view(-1, out))
        grids = acc.view(n_grids, rows, cols, out)[:, r:rows - r, r:cols - r].permute(0, 3, 1, 2)
        return leaky(grids + self.conv.bias[:, None, None])

    def forward(self, features: torch.Tensor, grid_id: torch.Tensor, rel_xy: torch.Tensor, n_grids: int,
                cell_m: tuple[float, float]) -> torch.Tensor:
        """``features`` (P, D) placed in grids ``grid_id`` (P,) at offsets ``rel_xy`` (P, 2) from their centres
        (vectors sharing a cell add up; outside the grid: not placed) -> the fused maps at their cells (P, D),
        zeros outside."""
        cell, inside = cell_index(rel_xy, cell_m)
        fine = self._first(features * inside[:, None], grid_id, cell, n_grids)
        fused = leaky(self.up(leaky(self.down(fine)))) + fine
        return fused.permute(0, 2, 3, 1).reshape(-1, fused.shape[1])[grid_id * GRID_CELLS + cell] * inside[:, None]
