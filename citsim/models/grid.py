"""Social tensors: 25 x 5 grids of feature vectors placed by relative position.

The grid always has 25 cells along the road and 5 across; the cell size in
metres is a model setting (``NetSpec.cell_length_m`` / ``cell_width_m``):

- the paper's: 200 x 35 ft, 8 x 7 ft cells (2.44 x 2.13 m; 61 x 10.7 m);
- 4 x 4 m cells (100 x 20 m), the default and the shipped checkpoints';
- 4 x 5 m cells (100 x 25 m), wide enough that a target on the merge ramp
  (10.5 m from lane 1) and the ego on the main road see each other.

The centre vehicle sits in cell (row 12, column 2); row 0 is the far end
behind it, column 0 the far left. Vehicles outside the grid are not placed.
"""

from __future__ import annotations

import torch
from torch import nn

GRID_ROWS = 25  # along the road (x)
GRID_COLS = 5  # across the road (y)
CELL_M = (4.0, 4.0)  # default cell length (along the road) and width in metres
GRID_CELLS = GRID_ROWS * GRID_COLS


def extent_m(cell_m: tuple[float, float] = CELL_M) -> tuple[float, float]:
    """Half the grid's length and half its width in metres (how far from its centre it reaches)."""
    return GRID_ROWS * cell_m[0] / 2, GRID_COLS * cell_m[1] / 2


def cell_index(rel_xy: torch.Tensor, cell_m: tuple[float, float] = CELL_M) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat cell index (row * GRID_COLS + col) of offsets (..., 2) from a grid centre, and whether inside."""
    half_length, half_width = extent_m(cell_m)
    row = torch.floor((rel_xy[..., 0] + half_length) / cell_m[0]).long()
    col = torch.floor((rel_xy[..., 1] + half_width) / cell_m[1]).long()
    inside = (row >= 0) & (row < GRID_ROWS) & (col >= 0) & (col < GRID_COLS)
    return torch.where(inside, row * GRID_COLS + col, torch.zeros_like(row)), inside


def scatter_to_grid(features: torch.Tensor, grid_id: torch.Tensor, rel_xy: torch.Tensor,
                    valid: torch.Tensor, n_grids: int, cell_m: tuple[float, float] = CELL_M) -> torch.Tensor:
    """Social tensor (n_grids, D, GRID_ROWS, GRID_COLS) from P placed vectors.

    ``features`` (P, D) go to grid ``grid_id`` (P,) at the cell of ``rel_xy``
    (P, 2); entries with ``valid`` False or outside the grid are skipped, and
    vectors sharing a cell add up.
    """
    cell, inside = cell_index(rel_xy, cell_m)
    keep = valid & inside
    flat = features.new_zeros(n_grids * GRID_CELLS, features.shape[-1])
    flat.index_add_(0, (grid_id * GRID_CELLS + cell)[keep], features[keep])
    return flat.view(n_grids, GRID_ROWS, GRID_COLS, -1).permute(0, 3, 1, 2)


def gather_from_grid(grid: torch.Tensor, grid_id: torch.Tensor, rel_xy: torch.Tensor,
                     cell_m: tuple[float, float] = CELL_M) -> torch.Tensor:
    """Feature vectors (P, D) of ``grid`` (G, D, R, C) at the cells of ``rel_xy``; zeros outside the grid."""
    cell, inside = cell_index(rel_xy, cell_m)
    flat = grid.permute(0, 2, 3, 1).reshape(-1, grid.shape[1])
    return flat[grid_id * GRID_CELLS + cell] * inside[:, None]


def place(shared: torch.Tensor, changed: torch.Tensor, at: torch.Tensor, dim: int) -> torch.Tensor:
    """(K, T, ...) maps that are ``shared`` (broadcast over plans and targets) except ``changed`` (K, T, ...,
    n along ``dim``, 2 or 3) at the flat cells ``at`` (T, n) along ``dim``."""
    index = at[None, :, :, None] if dim == 2 else at[None, :, None, :]
    full = shared.expand(*changed.shape[:2], *shared.shape[-2:]).clone()
    return full.scatter_(dim, index.expand_as(changed), changed)


def conv_placed(conv: nn.Conv2d, features: torch.Tensor, grid_id: torch.Tensor, cell: torch.Tensor,
                n_grids: int) -> torch.Tensor:
    """``conv`` (a "same" convolution, stride 1) of the grids (n_grids, D, R, C) holding ``features`` (P, D) at
    flat cells ``cell`` (P,) of grids ``grid_id`` (P,), vectors sharing a cell adding up: each vector times the
    kernel's taps, added into the cells they reach, instead of a convolution over the empty cells."""
    w = conv.weight  # (out, in, 2 r + 1, 2 r + 1)
    r, size, out = conv.padding[0], w.shape[-1], w.shape[0]
    # a vector at cell c adds kernel tap (r - d) times itself to the output at c + d: the flipped kernel
    taps = features @ w.flip(2, 3).permute(1, 2, 3, 0).reshape(w.shape[1], -1)  # (P, size * size * out)
    rows, cols = GRID_ROWS + 2 * r, GRID_COLS + 2 * r  # the grid with an r-cell margin the taps may reach
    offsets = torch.arange(size)
    at = (cell // GRID_COLS)[:, None, None] + offsets[:, None]  # (P, size, 1) padded rows of the taps
    at = (grid_id[:, None, None] * rows + at) * cols + (cell % GRID_COLS)[:, None, None] + offsets
    acc = features.new_zeros(n_grids * rows * cols, out).index_add_(0, at.flatten(), taps.view(-1, out))
    grids = acc.view(n_grids, rows, cols, out)[:, r:rows - r, r:cols - r].permute(0, 3, 1, 2)
    return grids + conv.bias[:, None, None]
