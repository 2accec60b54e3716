"""The ego-centric fusion FCN: every target's intention in one 25 x 5 grid, mixed at two scales."""

from __future__ import annotations

import torch
from torch import nn

from citsim.models.encoders import leaky
from citsim.models.grid import GRID_CELLS, GRID_COLS, cell_index, conv_placed


class FusionFCN(nn.Module):
    """Fully convolutional: 3 x 3 conv at 25 x 5, stride-2 conv to 13 x 3, transposed conv back, skip sum.

    It takes the vectors placed in the grids, not the grids: a grid holds a few vectors (one per target), so
    the first convolution is each vector times the kernel's taps, added into the cells the taps reach, rather
    than a convolution over mostly empty cells; the output is read at the vectors' own cells, and the
    transposed convolution is computed there only.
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
        coarse = leaky(self.down(fine))
        fine_there = fine.permute(0, 2, 3, 1).reshape(-1, fine.shape[1])[grid_id * GRID_CELLS + cell]
        return (leaky(self._up_at(coarse, grid_id, cell)) + fine_there) * inside[:, None]

    def _up_at(self, coarse: torch.Tensor, grid_id: torch.Tensor, cell: torch.Tensor) -> torch.Tensor:
        """The transposed convolution of ``coarse`` (G, D, h, w) at the flat cells ``cell`` (P,) of grids
        ``grid_id`` (P,): output cell y reads input cell (y + padding - tap) / stride through each tap where that
        is a whole cell on the grid, as one product of the gathered inputs (zeros elsewhere) with the kernel."""
        w = self.up.weight  # (in, out, taps, taps)
        (stride, _), (pad, _), size = self.up.stride, self.up.padding, w.shape[-1]
        height, width = coarse.shape[-2:]
        tap = torch.arange(size)
        rows = (cell // GRID_COLS)[:, None] + pad - tap  # (P, taps) stride times the input row, if whole
        cols = (cell % GRID_COLS)[:, None] + pad - tap
        row_ok = (rows % stride == 0) & (rows >= 0) & (rows < stride * height)
        col_ok = (cols % stride == 0) & (cols >= 0) & (cols < stride * width)
        at = (grid_id[:, None, None] * height + rows[:, :, None] // stride) * width + cols[:, None, :] // stride
        ok = row_ok[:, :, None] & col_ok[:, None, :]  # (P, taps, taps)
        flat = coarse.permute(0, 2, 3, 1).reshape(-1, coarse.shape[1])
        taken = flat[torch.where(ok, at, 0).flatten()] * ok.flatten()[:, None]  # (P taps^2, in)
        kernel = w.permute(2, 3, 0, 1).reshape(-1, w.shape[1])  # (taps^2 in, out)
        return taken.view(cell.shape[0], -1) @ kernel + self.up.bias
