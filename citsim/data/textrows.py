"""Numeric text tables (NGSIM .txt, highD .csv) read in bounded blocks, bad rows named."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from citsim.data.tracks import ConvertError

BLOCK_ROWS = 200_000


def _split(text: str, delimiter: str | None) -> list[str]:
    return [f.strip() for f in text.split(delimiter)] if delimiter else text.split()


def _explain(path: Path, lines: list[tuple[int, str]], names: Sequence[str], delimiter: str | None) -> ConvertError:
    """The error for the first row of ``lines`` that numpy refuses to parse."""
    for number, text in lines:
        fields = _split(text, delimiter)
        if len(fields) != len(names):
            return ConvertError(f"{path}: row {number}: {len(fields)} columns, expected {len(names)} "
                                f"({', '.join(names)})")
        try:
            np.loadtxt([text], delimiter=delimiter, comments=None, ndmin=2)
        except ValueError:
            for name, value in zip(names, fields):
                if not value:
                    return ConvertError(f"{path}: row {number}: field {name} is empty")
                try:
                    np.loadtxt([value], comments=None)
                except ValueError:
                    return ConvertError(f"{path}: row {number}: field {name} is not a number: {value!r}")
            return ConvertError(f"{path}: row {number}: not a row of numbers: {text!r}")
    return ConvertError(f"{path}: rows {lines[0][0]}-{lines[-1][0]} cannot be parsed as numbers")


def _parse(path: Path, lines: list[tuple[int, str]], names: Sequence[str], delimiter: str | None,
           usecols: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    try:
        values = np.loadtxt([t for _, t in lines], delimiter=delimiter, comments=None, ndmin=2, dtype=np.float64)
    except ValueError:
        raise _explain(path, lines, names, delimiter) from None
    if values.shape[1] != len(names):
        raise _explain(path, lines, names, delimiter)
    values = values[:, usecols]
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ConvertError(f"{path}: row {lines[r][0]}: field {names[usecols[c]]} is not finite: {values[r, c]}")
    return values, np.array([n for n, _ in lines], np.int64)


def read_numeric_rows(path: Path, names: Sequence[str], usecols: Sequence[int], delimiter: str | None = None,
                      skip_lines: int = 0) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Yield blocks of (values (n, len(usecols)) float64, 1-based line numbers (n,)).

    Every non-blank line after the first ``skip_lines`` must hold exactly
    ``len(names)`` finite numbers; otherwise a ConvertError names the file,
    the row (its line number) and the field.
    """
    with open(path, encoding="utf-8", errors="replace") as f:
        block: list[tuple[int, str]] = []
        for number, text in enumerate(f, start=1):
            if number <= skip_lines or not text.strip():
                continue
            block.append((number, text.rstrip("\r\n")))
            if len(block) >= BLOCK_ROWS:
                yield _parse(path, block, names, delimiter, usecols)
                block = []
        if block:
            yield _parse(path, block, names, delimiter, usecols)


def read_columns(path: Path, names: Sequence[str], wanted: Sequence[str], delimiter: str | None = None,
                 skip_lines: int = 0) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The ``wanted`` columns of a whole numeric table (only those are kept in memory) and its line numbers."""
    usecols = [list(names).index(w) for w in wanted]
    parts = list(read_numeric_rows(path, names, usecols, delimiter, skip_lines))
    if not parts:
        raise ConvertError(f"{path}: no data rows")
    values = np.concatenate([p[0] for p in parts])
    rows = np.concatenate([p[1] for p in parts])
    return {w: values[:, i] for i, w in enumerate(wanted)}, rows


def integer_column(path: Path, rows: np.ndarray, name: str, values: np.ndarray,
                   minimum: int | None = None) -> np.ndarray:
    """``values`` as int64, refusing fractional values or values below ``minimum`` with the row named."""
    bad = values != np.round(values)
    if minimum is not None:
        bad |= values < minimum
    if bad.any():
        i = int(np.argmax(bad))
        need = "an integer" if minimum is None else f"an integer >= {minimum}"
        raise ConvertError(f"{path}: row {rows[i]}: field {name} must be {need}, got {values[i]:g}")
    return values.astype(np.int64)


def positive_column(path: Path, rows: np.ndarray, name: str, values: np.ndarray) -> np.ndarray:
    """``values``, refusing zero or negative entries with the row named."""
    bad = values <= 0
    if bad.any():
        i = int(np.argmax(bad))
        raise ConvertError(f"{path}: row {rows[i]}: field {name} must be positive, got {values[i]:g}")
    return values
