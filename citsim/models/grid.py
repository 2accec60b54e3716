"""Social tensors: 25 x 5 grids of feature vectors placed by relative position.

The paper's area is 200 x 35 ft (about 61 x 11 m) split into 25 x 5 cells on
NGSIM's 3.7 m lanes. highway-env lanes are 4 m wide, so a cell here is 4 m
along the road by one lane (4 m) across: 25 longitudinal cells cover
+-50 m (the ego area of the dataset's targets) and 5 lateral cells cover the
lane of the grid's centre and two lanes each side. The centre vehicle sits in
cell (row 12, column 2); row 0 is 50 m behind it, column 0 two lanes left.
Vehicles outside the grid are not placed.
"""

from __future__ import annotations

import torch

GRID_ROWS = 25  # along the road (x)
GRID_COLS = 5  # across the road (y)
CELL_LENGTH_M = 4.0
CELL_WIDTH_M = 4.0  # one highway-env lane
GRID_CELLS = GRID_ROWS * GRID_COLS
HALF_LENGTH_M = GRID_ROWS * CELL_LENGTH_M / 2  # 50 m
HALF_WIDTH_M = GRID_COLS * CELL_WIDTH_M / 2  # 10 m


def cell_index(rel_xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat cell index (row * GRID_COLS + col) of offsets (..., 2) from a grid centre, and whether inside."""
    row = torch.floor((rel_xy[..., 0] + HALF_LENGTH_M) / CELL_LENGTH_M).long()
    col = torch.floor((rel_xy[..., 1] + HALF_WIDTH_M) / CELL_WIDTH_M).long()
    inside = (row >= 0) & (row < GRID_ROWS) & (col >= 0) & (col < GRID_COLS)
    return torch.where(inside, row * GRID_COLS + col, torch.zeros_like(row)), inside


def scatter_to_grid(features: torch.Tensor, grid_id: torch.Tensor, rel_xy: torch.Tensor,
                    valid: torch.Tensor, n_grids: int) -> torch.Tensor:
    """Social tensor (n_grids, D, GRID_ROWS, GRID_COLS) from P placed vectors.

    ``features`` (P, D) go to grid ``grid_id`` (P,) at the cell of ``rel_xy``
    (P, 2); entries with ``valid`` False or outside the grid are skipped, and
    vectors sharing a cell add up.
    """
    cell, inside = cell_index(rel_xy)
    keep = valid & inside
    flat = features.new_zeros(n_grids * GRID_CELLS, features.shape[-1])
    flat.index_add_(0, (grid_id * GRID_CELLS + cell)[keep], features[keep])
    return flat.view(n_grids, GRID_ROWS, GRID_COLS, -1).permute(0, 3, 1, 2)


def gather_from_grid(grid: torch.Tensor, grid_id: torch.Tensor, rel_xy: torch.Tensor) -> torch.Tensor:
    """Feature vectors (P, D) of ``grid`` (G, D, R, C) at the cells of ``rel_xy``; zeros outside the grid."""
    cell, inside = cell_index(rel_xy)
    flat = grid.permute(0, 2, 3, 1).reshape(-1, grid.shape[1])
    return flat[grid_id * GRID_CELLS + cell] * inside[:, None]
