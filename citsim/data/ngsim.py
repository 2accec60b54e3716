"""NGSIM US-101 / I-80 vehicle trajectory files (18 whitespace-separated columns, feet, 10 Hz).

NGSIM's Local_Y runs along the road (to the front centre of the vehicle) and
Local_X across it, from the left edge in the direction of travel; Lane_ID 1
is the leftmost lane. citsim's x is the vehicle centre along the road
(Local_Y minus half the length), y is Local_X, and the lane number is
Lane_ID - 1, with the ramp lanes (US-101's on-ramp 7 and off-ramp 8, I-80's
on-ramp 7) sharing the number of the lane right of the last through lane.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from citsim.data.textrows import integer_column, positive_column, read_columns
from citsim.data.tracks import FEET_TO_M, ConvertError, Tracks, tracks_from_native

COLUMNS = ("Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "Local_X", "Local_Y", "Global_X", "Global_Y",
           "v_Length", "v_Width", "v_Class", "v_Vel", "v_Acc", "Lane_ID", "Preceding", "Following",
           "Space_Headway", "Time_Headway")
USED = ("Vehicle_ID", "Frame_ID", "Global_Time", "Local_X", "Local_Y", "v_Length", "v_Width", "Lane_ID")
NGSIM_HZ = 10
FRAME_PERIOD_MS = 1000 // NGSIM_HZ
FRAME_PERIOD_TOLERANCE_MS = 5
RAMP_LANE_ID = 7  # Lane_IDs from here on are ramps, right of the last through (or auxiliary) lane


def _header_lines(path: Path) -> int:
    """1 if the file starts with a header line naming the 18 columns, else 0."""
    with open(path, encoding="utf-8", errors="replace") as f:
        first = f.readline().split()
    return int([c.lower() for c in first] == [c.lower() for c in COLUMNS])


def _check_frame_rate(path: Path, vehicle: np.ndarray, frame: np.ndarray, time_ms: np.ndarray) -> None:
    order = np.lexsort((frame, vehicle))
    v, f, t = vehicle[order], frame[order], time_ms[order]
    step = (v[1:] == v[:-1]) & (f[1:] == f[:-1] + 1)
    if not step.any():
        return
    period = float(np.median(np.diff(t)[step]))
    if abs(period - FRAME_PERIOD_MS) > FRAME_PERIOD_TOLERANCE_MS:
        rate = f"{1000 / period:.3g} Hz" if period > 0 else "no time step"
        raise ConvertError(f"{path}: field Global_Time advances {period:g} ms per frame ({rate}); "
                           f"NGSIM trajectories are sampled at {NGSIM_HZ} Hz ({FRAME_PERIOD_MS} ms)")


def read_ngsim(path: Path) -> Tracks:
    """One NGSIM trajectory file as 5 Hz tracks in metres."""
    cols, rows = read_columns(path, COLUMNS, USED, skip_lines=_header_lines(path))
    vehicle = integer_column(path, rows, "Vehicle_ID", cols["Vehicle_ID"], minimum=0)
    frame = integer_column(path, rows, "Frame_ID", cols["Frame_ID"], minimum=0)
    lane_id = integer_column(path, rows, "Lane_ID", cols["Lane_ID"], minimum=1)
    length = positive_column(path, rows, "v_Length", cols["v_Length"]) * FEET_TO_M
    width = positive_column(path, rows, "v_Width", cols["v_Width"]) * FEET_TO_M
    _check_frame_rate(path, vehicle, frame, cols["Global_Time"])
    return tracks_from_native(
        str(path), NGSIM_HZ, "feet", vehicle, frame,
        x=cols["Local_Y"] * FEET_TO_M - 0.5 * length,
        y=cols["Local_X"] * FEET_TO_M,
        lane=np.minimum(lane_id, RAMP_LANE_ID) - 1,
        length=length, width=width, row=rows)


def read(path: Path) -> Iterator[Tracks]:
    """The recordings of one input file (an NGSIM file is one recording)."""
    yield read_ngsim(path)
