"""Map-frame vehicle rows as tracks in a lane map's road frame (``envs.lanelets.RoadFrame``), for the converters."""

from __future__ import annotations

from typing import Callable

import numpy as np

from citsim.data.tracks import ConvertError, Tracks, tracks_from_native
from envs.lanelets import RoadFrame


def road_tracks(name: str, frame: RoadFrame, hz: float, vehicle: np.ndarray, native: np.ndarray, xy: np.ndarray,
                length: np.ndarray, width: np.ndarray, rows: np.ndarray | None, warn: Callable[[str], None]) -> Tracks:
    """Map-frame rows as 5 Hz tracks in the road frame; vehicles driving against the reference are left out."""
    s, y = frame.to_road(xy)
    order = np.lexsort((native, vehicle))
    ids, first = np.unique(vehicle[order], return_index=True)
    last = np.append(first[1:], len(order)) - 1
    backwards = ids[s[order][last] < s[order][first]]
    if backwards.size:
        warn(f"{name}: {backwards.size} vehicles drive against the road frame's reference lane and are left out")
    keep = ~np.isin(vehicle, backwards)
    if not keep.any():
        raise ConvertError(f"{name}: every vehicle drives against the reference lane of the map")
    return tracks_from_native(name, hz, "metres", vehicle[keep], native[keep], x=s[keep], y=y[keep],
                              lane=frame.lanes(s[keep], y[keep]), length=length[keep], width=width[keep],
                              row=None if rows is None else rows[keep], check_lanes=False)
