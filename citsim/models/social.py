"""Convolutional social pooling (CS-LSTM, PiP) over a target-centric social tensor."""

from __future__ import annotations

from functools import reduce

import torch
from torch import nn
from torch.nn import functional as F

from citsim.models.encoders import leaky
from citsim.models.grid import CELL_M, GRID_COLS, GRID_ROWS, cell_index, conv_placed


def _max_over(x: torch.Tensor, dim: int) -> torch.Tensor:
    """``x.amax(dim)`` for a short ``dim`` (the rows pooled), as the elementwise maximum of its slices: amax
    reduces a middle dimension of a few cells (the pooled rows, 5 columns inside) at a third of the speed."""
    return reduce(torch.maximum, x.unbind(dim))


class SocialPooling(nn.Module):
    """Places encodings in a 25 x 5 grid and reduces it to a (D, H', W') map.

    A linear embedding is applied to each vector before placement (a 1 x 1
    convolution, which commutes with placement and is cheaper on a sparse
    grid), then two 3 x 3 convolutions (the first as each vector times the
    kernel's taps, ``grid.conv_placed``) and max pooling over ``pool_rows``
    longitudinal cells: 25 x 5 -> 9 x 5 with the default 3.

    ``forward_single`` gives the same maps for grids that hold one vector each
    (the future domain: each plan's encoding at the ego's cell) without
    convolving the empty cells: away from its vector a grid's maps are those of
    an empty grid, computed once, and it returns them so (the empty grid's maps
    plus the few cells near the vector), which lets the attention treat the
    cells every plan shares once.
    """

    def __init__(self, in_dim: int = 64, embed_dim: int = 32, out_dim: int = 16, pool_rows: int = 3,
                 cell_m: tuple[float, float] = CELL_M):
        super().__init__()
        self.cell_m = cell_m
        self.embed = nn.Linear(in_dim, embed_dim)
        self.conv1 = nn.Conv2d(embed_dim, out_dim, 3, padding=1)
        self.conv2 = nn.Conv2d(out_dim, out_dim, 3, padding=1)
        self.pool_rows = pool_rows
        self.out_rows = -(-GRID_ROWS // pool_rows)
        self.out_dim = out_dim

    @property
    def out_cells(self) -> int:
        return self.out_rows * GRID_COLS

    def forward(self, features: torch.Tensor, grid_id: torch.Tensor, rel_xy: torch.Tensor,
                valid: torch.Tensor, n_grids: int) -> torch.Tensor:
        cell, inside = cell_index(rel_xy, self.cell_m)
        vectors = leaky(self.embed(features)) * (valid & inside)[:, None]  # not placed: a zero vector
        fine = leaky(conv_placed(self.conv1, vectors, grid_id, cell, n_grids))
        return self._pool(leaky(self.conv2(fine)))

    def _pool(self, maps: torch.Tensor) -> torch.Tensor:
        """Max over each ``pool_rows`` longitudinal cells, the last group possibly shorter (max pooling with
        ceil mode; as maxima of views, several times faster on the CPU)."""
        short = self.out_rows * self.pool_rows - GRID_ROWS
        maps = F.pad(maps, (0, 0, 0, short), value=-torch.inf) if short else maps
        return _max_over(maps.view(*maps.shape[:2], self.out_rows, self.pool_rows, GRID_COLS), 3)

    def forward_single(self, features: torch.Tensor, rel_xy: torch.Tensor) \
            -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """K x T grids, grid (k, t) holding one vector, ``features`` (K, T, in_dim), at ``rel_xy[t]`` (T, 2).

        Returns ``forward``'s maps as the empty grid's (D, H' W'), the cells near each position that differ
        from it (K, T, D, n) and where those are (T, n) flat cell indices (``place`` puts them together).
        Everything that depends only on the position is computed once per position, not once per grid."""
        k, t = features.shape[:2]
        cell, inside = cell_index(rel_xy, self.cell_m)
        vector = leaky(self.embed(features)) * inside[:, None]  # a vector off the grid is a zero one
        row, col = cell // GRID_COLS, cell % GRID_COLS  # (T,)
        (r1, _), (r2, _) = self.conv1.padding, self.conv2.padding  # "same" convolutions: kernel 2 r + 1
        reach = r1 + r2  # how far from the vector's cell the second convolution's output changes
        # the first convolution's maps less the empty grid's: nonzero only on the grid cells the vector reaches
        impulse = torch.einsum("oiuv,kti->ktouv", self.conv1.weight, vector).flip(3, 4)  # (K, T, D, 2 r1 + 1, ..)
        offsets = torch.arange(2 * r1 + 1) - r1
        rows, cols = row[:, None] + offsets, col[:, None] + offsets  # (T, 2 r1 + 1) grid cells it reaches
        on_grid = ((rows >= 0) & (rows < GRID_ROWS))[:, :, None] & ((cols >= 0) & (cols < GRID_COLS))[:, None, :]
        bias = self.conv1.bias[:, None, None]
        delta = (leaky(bias + impulse) - leaky(bias)) * on_grid[:, None]
        # ... and what that adds to the second convolution's output around the vector's cell, as one product with
        # the kernel laid out as a matrix: the output cell 2 reach - s (s = 0 .. 2 reach, the window's cells in
        # reverse) reads the cell c (0 .. 2 r1) through tap s + c - 2 r1 (zero out of the kernel's range)
        padded = F.pad(self.conv2.weight, (2 * r1,) * 4)
        full = padded.unfold(2, 2 * r1 + 1, 1).unfold(3, 2 * r1 + 1, 1)  # (D, D1, s rows, s cols, c rows, c cols)
        full = full.permute(1, 4, 5, 0, 2, 3).reshape(delta[0, 0].numel(), -1)
        added = (delta.flatten(2) @ full).view(k, t, -1, (2 * reach + 1) ** 2)  # (K, T, D, window cells reversed)
        # the empty grid's maps, with the pooled rows around the vector recomputed from its neighbourhood
        empty = leaky(self.conv1.bias)[None, :, None, None].expand(1, -1, GRID_ROWS, GRID_COLS)
        far = self.conv2(empty)[0]  # (D, R, C)
        rows_per, groups = self.pool_rows, min((2 * reach + self.pool_rows - 1) // self.pool_rows + 1, self.out_rows)
        first = torch.clamp((row - reach).clamp(min=0) // rows_per, max=self.out_rows - groups)  # (T,) group
        local = first[:, None] * rows_per + torch.arange(groups * rows_per)  # (T, G * rows) grid rows
        band = far.index_select(1, local.clamp(max=GRID_ROWS - 1).flatten()).view(-1, t, *local.shape[1:], GRID_COLS)
        band = band.transpose(0, 1).masked_fill((local >= GRID_ROWS)[:, None, :, None], -torch.inf)  # past the end
        cells = local.shape[1] * GRID_COLS
        band = F.pad(band.flatten(2), (0, 1))  # (T, D, G rows C + 1): the last cell takes the window's cells off it
        around = torch.arange(reach, -reach - 1, -1)  # the window's offsets in reverse, as ``added`` holds them
        at_rows = (row - first * rows_per)[:, None] + around  # (T, window rows) the window's rows in ``band``
        at_cols = col[:, None] + around
        on_band = (((at_rows >= 0) & (at_rows < local.shape[1]) & (row[:, None] + around < GRID_ROWS))
                   [:, :, None] & ((at_cols >= 0) & (at_cols < GRID_COLS))[:, None, :])
        at = torch.where(on_band, at_rows[:, :, None] * GRID_COLS + at_cols[:, None, :], cells).flatten(1)
        maps = band.expand(k, -1, -1, -1).clone()
        maps.scatter_add_(3, at[None, :, None].expand(k, -1, maps.shape[2], -1), added)
        changed = leaky(_max_over(maps[..., :cells].view(k, t, -1, groups, rows_per, GRID_COLS), 4).flatten(3))
        at_groups = first[:, None] * GRID_COLS + torch.arange(groups * GRID_COLS)
        return self._pool(leaky(far)[None])[0].flatten(1), changed, at_groups

