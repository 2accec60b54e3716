"""Conversion memory is one recording's (plus the writers' chunk buffers), however many recordings (slow)."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from citsim.data.convert import convert

SECTION_FT = 2100.0  # about the length of the US-101 study area


def write_ngsim_like(path: Path, vehicles: int, seed: int) -> int:
    """A busy 5-lane NGSIM-format recording: a vehicle enters every 0.45 s and drives the section."""
    rng = np.random.default_rng(seed)
    lines = []
    for vid in range(1, vehicles + 1):
        start, speed, lane = int(vid * 4.5), rng.uniform(30, 60), int(rng.integers(1, 6))
        n = int(SECTION_FT / speed * 10)
        f = np.arange(n)
        local_y = speed * f / 10 + rng.normal(0, 0.3, n)
        local_x = (lane - 0.5) * 12 + rng.normal(0, 0.2, n)
        lines += [f"{vid} {start + i} {n} {1113433136100 + 100 * (start + i)} {local_x[i]:.3f} {local_y[i]:.3f} "
                  f"6042842.116 2133117.662 15.0 6.0 2 {speed:.2f} 0.00 {lane} 0 0 0.00 0.00" for i in range(n)]
    path.write_text("\n".join(lines) + "\n")
    return len(lines)


def _peak_bytes(inputs: list[Path], out: Path) -> int:
    tracemalloc.start()
    try:
        convert("ngsim", inputs, out, stride=5, progress=False)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.slow
def test_memory_does_not_grow_with_the_number_of_recordings(tmp_path):
    files = [tmp_path / f"rec{i}.txt" for i in range(4)]
    rows = [write_ngsim_like(f, vehicles=400, seed=i) for i, f in enumerate(files)]
    assert min(rows) > 150_000
    two = _peak_bytes(files[:2], tmp_path / "two")
    four = _peak_bytes(files, tmp_path / "four")
    print(f"peak traced memory: two recordings {two / 2**20:.0f} MiB, four {four / 2**20:.0f} MiB")
    assert four < 1.15 * two
