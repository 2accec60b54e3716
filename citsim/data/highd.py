"""highD recordings: ``NN_tracks.csv`` with ``NN_tracksMeta.csv`` and ``NN_recordingMeta.csv`` (metres, 25 Hz).

highD's frame is the drone image's: x to the right, y downwards, boxes given
by their top-left corner (``width`` along x is the vehicle's length,
``height`` its width). Lower-lane traffic (drivingDirection 2) drives
towards +x, so its right-hand side is +y and it keeps the image's axes;
upper-lane traffic (drivingDirection 1) drives towards -x and is rotated by
180 degrees so that x runs along its travel too. Each direction becomes its
own recording. Lanes are numbered from the recording meta file's lane
markings (image y of each direction's lane lines) and the box centre, as
highD assigns its laneId: the lane left-most in the direction of travel
(next to the median) is 0.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Iterator

import numpy as np

from citsim.data.textrows import integer_column, positive_column, read_columns
from citsim.data.tracks import ConvertError, Tracks, tracks_from_native

HIGHD_HZ = 25
TRACKS_USED = ("frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity")
UPPER, LOWER = 1, 2  # drivingDirection


def meta_paths(tracks_path: Path) -> tuple[Path, Path]:
    """The tracksMeta and recordingMeta files that belong to ``NN_tracks.csv``."""
    prefix = tracks_path.name[: -len("tracks.csv")]
    return (tracks_path.with_name(f"{prefix}tracksMeta.csv"), tracks_path.with_name(f"{prefix}recordingMeta.csv"))


def find_recordings(inputs: list[Path]) -> list[Path]:
    """``NN_tracks.csv`` files named directly or found in the given folders."""
    found = []
    for path in inputs:
        if path.is_dir():
            tracks = sorted(path.glob("*_tracks.csv"))
            if not tracks:
                raise ConvertError(f"{path}: no highD *_tracks.csv files in this folder")
            found.extend(tracks)
        elif path.name.endswith("tracks.csv"):
            found.append(path)
        else:
            raise ConvertError(f"{path}: not a highD NN_tracks.csv file or a folder of them")
    return found


def _read_dicts(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        raise ConvertError(f"{path}: missing (each highD NN_tracks.csv needs its NN_tracksMeta.csv "
                           f"and NN_recordingMeta.csv beside it)")
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ConvertError(f"{path}: no data rows")
    return rows


def _number(path: Path, row: int, record: dict[str, str], key: str) -> float:
    if key not in record or record[key] is None:
        raise ConvertError(f"{path}: missing field {key} (columns: {', '.join(k for k in record if k)})")
    try:
        value = float(record[key])
    except ValueError:
        raise ConvertError(f"{path}: row {row}: field {key} is not a number: {record[key]!r}") from None
    if not np.isfinite(value):
        raise ConvertError(f"{path}: row {row}: field {key} is not finite: {record[key]!r}")
    return value


def read_recording_meta(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Image y of the upper and lower lane markings; refuses a frame rate other than 25 Hz."""
    record = _read_dicts(path)[0]
    rate = _number(path, 2, record, "frameRate")
    if rate != HIGHD_HZ:
        raise ConvertError(f"{path}: row 2: field frameRate is {rate:g} Hz, highD recordings are {HIGHD_HZ} Hz")
    markings = []
    for key in ("upperLaneMarkings", "lowerLaneMarkings"):
        if key not in record or record[key] is None:
            raise ConvertError(f"{path}: missing field {key}")
        try:
            values = np.array([float(v) for v in record[key].split(";")])
        except ValueError:
            raise ConvertError(f"{path}: row 2: field {key} is not a ';'-separated list of numbers: "
                               f"{record[key]!r}") from None
        if len(values) < 2 or np.any(np.diff(values) <= 0):
            raise ConvertError(f"{path}: row 2: field {key} needs at least 2 increasing markings, got {record[key]!r}")
        markings.append(values)
    return markings[0], markings[1]


def read_directions(path: Path) -> dict[int, int]:
    """Vehicle id -> drivingDirection from a tracksMeta file."""
    directions = {}
    for row, record in enumerate(_read_dicts(path), start=2):
        vid, direction = _number(path, row, record, "id"), _number(path, row, record, "drivingDirection")
        if direction not in (UPPER, LOWER):
            raise ConvertError(f"{path}: row {row}: field drivingDirection must be 1 or 2, "
                               f"got {record['drivingDirection']!r}")
        directions[int(vid)] = int(direction)
    return directions


def _header(path: Path) -> list[str]:
    with open(path, newline="", encoding="utf-8") as f:
        header = next(csv.reader(f), [])
    missing = [c for c in TRACKS_USED if c not in header]
    if missing:
        raise ConvertError(f"{path}: row 1: header lacks the columns {', '.join(missing)} (has {', '.join(header)})")
    return header


def lane_numbers(path: Path, rows: np.ndarray, y_centre: np.ndarray, direction: np.ndarray,
                 upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """citsim lane numbers (0 = leftmost in the direction of travel) from the image y of the box centres.

    A centre up to half a lane outside the outer markings counts in the edge lane; further out is an error.
    """
    is_upper = direction == UPPER
    lane = np.empty(len(y_centre), np.int64)
    for sel, markings, flip in ((is_upper, upper, True), (~is_upper, lower, False)):
        lanes = len(markings) - 1
        index = np.searchsorted(markings, y_centre[sel]) - 1
        margin = 0.5 * float(np.min(np.diff(markings)))
        outside = (y_centre[sel] < markings[0] - margin) | (y_centre[sel] > markings[-1] + margin)
        if outside.any():
            i = int(np.flatnonzero(sel)[np.argmax(outside)])
            side = "upper" if flip else "lower"
            raise ConvertError(f"{path}: row {rows[i]}: fields y, height put the vehicle centre at y = "
                               f"{y_centre[i]:.2f} m, outside the {side} lane markings {markings.tolist()}")
        index = np.clip(index, 0, lanes - 1)
        lane[sel] = lanes - 1 - index if flip else index
    return lane


def read_highd(path: Path) -> Iterator[Tracks]:
    """The two driving directions of one highD recording, each as 5 Hz tracks."""
    meta_path, recording_path = meta_paths(path)
    upper, lower = read_recording_meta(recording_path)
    directions = read_directions(meta_path)
    header = _header(path)
    cols, rows = read_columns(path, header, TRACKS_USED, delimiter=",", skip_lines=1)
    vehicle = integer_column(path, rows, "id", cols["id"], minimum=0)
    frame = integer_column(path, rows, "frame", cols["frame"], minimum=0)
    length = positive_column(path, rows, "width", cols["width"])
    width = positive_column(path, rows, "height", cols["height"])
    known_ids = np.array(sorted(directions), np.int64)
    slot = np.minimum(np.searchsorted(known_ids, vehicle), len(known_ids) - 1)
    unknown = known_ids[slot] != vehicle
    if unknown.any():
        i = int(np.argmax(unknown))
        raise ConvertError(f"{path}: row {rows[i]}: vehicle id {vehicle[i]} has no row in {meta_path.name}")
    direction = np.array([directions[v] for v in known_ids.tolist()], np.int64)[slot]
    y_centre = cols["y"] + 0.5 * width
    lane = lane_numbers(path, rows, y_centre, direction, upper, lower)
    sign = np.where(direction == UPPER, -1.0, 1.0)
    x = sign * (cols["x"] + 0.5 * length)
    y = sign * y_centre
    for side, name in ((UPPER, "upper"), (LOWER, "lower")):
        sel = direction == side
        if not sel.any():
            continue
        yield tracks_from_native(
            f"{path}:{name}", HIGHD_HZ, "metres", vehicle[sel], frame[sel], x[sel], y[sel], lane[sel],
            length[sel], width[sel], row=rows[sel], vx=(sign * cols["xVelocity"])[sel],
            vy=(sign * cols["yVelocity"])[sel])


def read(path: Path) -> Iterator[Tracks]:
    """The recordings of one input (a highD NN_tracks.csv: one per driving direction)."""
    yield from read_highd(path)
