"""The CS-LSTM / PiP preprocessed ``.mat`` files: ``traj`` (one row per ego and frame) and ``tracks``.

``traj`` rows start with dataset id, vehicle id, frame, local X (across the
road), local Y (along it) and lane id; they list the ego instants the file's
authors kept (3 s of history and 5 s of future), and citsim uses exactly
those as egos. ``tracks{dataset, vehicle}`` is a matrix with one column per
native frame: frame, X, Y (CS-LSTM: these 3 rows), then lane id, two
maneuver rows, length and width (PiP). Version 7.3 files are HDF5 (read
with h5py, one dataset at a time); older MAT files are read with
scipy.io.loadmat. Both libraries are the optional extra ``citsim[real]``.
The files carry no unit or rate: NGSIM-derived ones are feet at 10 Hz, the
defaults; both are checked against the data.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Iterator

import numpy as np

from citsim.data.tracks import FEET_TO_M, ConvertError, Tracks, tracks_from_native

UNITS = {"feet": FEET_TO_M, "metres": 1.0}
DEFAULT_HZ = 10
TRAJ_COLUMNS = (0, 1, 2, 5)  # dataset id, vehicle id, frame, lane id
TRACK_FIELDS = 8  # frame, X, Y, lane, lateral, longitudinal maneuver, length, width
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
KEY_SHIFT = 32  # vehicle id and frame packed into one int64 key


def _require(module: str):
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ConvertError(f"reading .mat files needs {module}: pip install 'citsim[real]'") from None


def _is_hdf5(path: Path) -> bool:
    with open(path, "rb") as f:
        head = f.read(520)
    return head[:8] == HDF5_SIGNATURE or head[512:520] == HDF5_SIGNATURE


def _check_traj(path: Path, shape: tuple[int, ...], read_columns) -> np.ndarray:
    """The (dataset, vehicle, frame, lane) columns of ``traj`` (given as (rows, columns)), checked."""
    if len(shape) != 2 or shape[1] <= max(TRAJ_COLUMNS):
        raise ConvertError(f"{path}: variable 'traj' has shape {shape}, expected (rows, >= {max(TRAJ_COLUMNS) + 1}) "
                           f"(dataset id, vehicle id, frame, X, Y, lane id, ...)")
    traj = np.asarray(read_columns(), np.float64)
    bad = ~np.isfinite(traj).all(1) | (traj != np.round(traj)).any(1)
    if bad.any():
        raise ConvertError(f"{path}: variable 'traj' row {int(np.argmax(bad)) + 1}: dataset id, vehicle id, frame "
                           f"and lane id must be integers, got {traj[np.argmax(bad)].tolist()}")
    return traj.astype(np.int64)


class _Hdf5Mat:
    """A v7.3 file: ``traj`` is stored transposed, ``tracks`` as (vehicles, datasets) object references."""

    def __init__(self, path: Path):
        h5py = _require("h5py")
        self.path = path
        try:
            self.file = h5py.File(path, "r")
        except OSError as err:
            raise ConvertError(f"{path}: not a readable MATLAB v7.3 file ({err})") from None
        try:
            for key in ("traj", "tracks"):
                if key not in self.file:
                    raise ConvertError(f"{path}: no variable {key!r} (has {', '.join(sorted(self.file.keys()))})")
            traj = self.file["traj"]
            self.traj = _check_traj(path, traj.shape[::-1], lambda: traj[list(TRAJ_COLUMNS), :].T)
            self.tracks = self.file["tracks"]
            if self.tracks.ndim != 2 or self.tracks.dtype != h5py.ref_dtype:
                raise ConvertError(f"{path}: variable 'tracks' is not a cell array of datasets x vehicles")
            self.n_datasets = self.tracks.shape[1]
        except BaseException:
            self.file.close()
            raise

    def dataset(self, index: int) -> Iterator[tuple[int, np.ndarray]]:
        for j, ref in enumerate(self.tracks[:, index]):
            if not ref:
                continue
            cell = self.file[ref]
            if cell.attrs.get("MATLAB_empty", 0) or cell.ndim != 2 or cell.shape[0] == 0:
                continue
            yield j + 1, np.asarray(cell[:, :TRACK_FIELDS], np.float64)

    def close(self) -> None:
        self.file.close()


class _ScipyMat:
    """An older MAT file, loaded whole by scipy.io.loadmat."""

    def __init__(self, path: Path):
        scipy_io = _require("scipy.io")
        self.path = path
        try:
            content = scipy_io.loadmat(path, variable_names=["traj", "tracks"])
        except (ValueError, TypeError, OSError, scipy_io.matlab.MatReadError) as err:
            raise ConvertError(f"{path}: not a readable MATLAB file ({err})") from None
        for key in ("traj", "tracks"):
            if key not in content:
                raise ConvertError(f"{path}: no variable {key!r}")
        traj = np.asarray(content["traj"])
        self.traj = _check_traj(path, traj.shape, lambda: traj[:, TRAJ_COLUMNS])
        self.tracks = content["tracks"]
        if self.tracks.ndim != 2 or self.tracks.dtype != object:
            raise ConvertError(f"{path}: variable 'tracks' is not a cell array of datasets x vehicles")
        self.n_datasets = self.tracks.shape[0]

    def dataset(self, index: int) -> Iterator[tuple[int, np.ndarray]]:
        for j, cell in enumerate(self.tracks[index]):
            cell = np.asarray(cell)
            if cell.size == 0 or cell.ndim != 2:
                continue
            yield j + 1, cell[:TRACK_FIELDS].T.astype(np.float64)

    def close(self) -> None:
        pass


def _dataset_tracks(path: Path, source, ds: int, traj: np.ndarray, scale: float, unit: str, hz: float) -> Tracks:
    """Dataset ``ds`` (1-based) of the file as 5 Hz tracks; ``traj`` holds its (vehicle, frame, lane) ego rows."""
    name = f"{path}:dataset {ds}"
    cells = list(source.dataset(ds - 1))
    if not cells:
        raise ConvertError(f"{name}: 'traj' lists egos of this dataset but 'tracks' holds none of its vehicles")
    fields = min(c.shape[1] for _, c in cells)
    if fields < 3:
        raise ConvertError(f"{name}: 'tracks' cells have {fields} rows, expected at least 3 (frame, X, Y)")
    vehicle = np.concatenate([np.full(len(c), vid, np.int64) for vid, c in cells])
    values = np.concatenate([c[:, :fields] for _, c in cells])
    bad = ~np.isfinite(values).all(1) | (values[:, 0] != np.round(values[:, 0]))
    if bad.any():
        i = int(np.argmax(bad))
        raise ConvertError(f"{name}: 'tracks' of vehicle {vehicle[i]}: non-finite values or a fractional frame "
                           f"{values[i].tolist()}")
    frame = values[:, 0].astype(np.int64)
    key = (vehicle << KEY_SHIFT) + frame
    ego_key = (traj[:, 1] << KEY_SHIFT) + traj[:, 2]
    missing = ~np.isin(ego_key, key)
    if missing.any():
        i = int(np.argmax(missing))
        raise ConvertError(f"{name}: 'traj' lists vehicle {traj[i, 1]} at frame {traj[i, 2]}, "
                           f"which 'tracks' does not hold")
    if fields > 3:
        lane = values[:, 3].astype(np.int64) - 1
    else:  # CS-LSTM: lanes only where 'traj' has a row of that vehicle and frame
        order = np.argsort(ego_key)
        at = np.minimum(np.searchsorted(ego_key[order], key), len(order) - 1)
        lane = np.where(ego_key[order][at] == key, traj[order[at], 3] - 1, -1)
    if fields >= TRACK_FIELDS:
        length, width = values[:, 6] * scale, values[:, 7] * scale
    else:  # CS-LSTM files carry no sizes: 0 marks them unknown
        length = width = np.zeros(len(values))
    return tracks_from_native(name, hz, unit, vehicle, frame, x=values[:, 2] * scale, y=values[:, 1] * scale,
                              lane=lane, length=length, width=width, ego_allowed=np.isin(key, ego_key))


def read(path: Path, unit: str = "feet", hz: float = DEFAULT_HZ) -> Iterator[Tracks]:
    """The datasets (recordings) of one .mat file, one at a time, as 5 Hz tracks in metres."""
    if unit not in UNITS:
        raise ConvertError(f"unknown .mat unit {unit!r}; valid: {', '.join(UNITS)}")
    source = (_Hdf5Mat if _is_hdf5(path) else _ScipyMat)(path)
    try:
        traj = source.traj
        if len(traj) == 0:
            raise ConvertError(f"{path}: variable 'traj' has no rows (no egos to convert)")
        bad = (traj[:, 0] < 1) | (traj[:, 0] > source.n_datasets)
        if bad.any():
            raise ConvertError(f"{path}: variable 'traj' row {int(np.argmax(bad)) + 1}: dataset id "
                               f"{traj[np.argmax(bad), 0]} is not in 1..{source.n_datasets} (the rows of 'tracks')")
        for ds in np.unique(traj[:, 0]).tolist():
            yield _dataset_tracks(path, source, ds, traj[traj[:, 0] == ds], UNITS[unit], unit, hz)
    finally:
        source.close()
