"""CommonRoad scenarios (XML): the recorded vehicles of each file on its lanelet network, read with commonroad-io.

Each file is one recording. Its road lanelets make the road frame, its road
vehicles (``envs.commonroad``) are the vehicles: their initial
state and their trajectory's states, at the scenario's time step, are
interpolated onto citsim's 5 Hz grid and put into the lanelet network's road
frame (``envs.lanelets``); their size is their rectangle's. The planning
problem's ego has no recorded trajectory and is not among them.
commonroad-io is the optional extra ``citsim[real]``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from citsim.data.roadframe import road_tracks
from citsim.data.tracks import ConvertError, Tracks, resample_to_5hz
from envs import commonroad
from envs.lanelets import RoadFrame

Warn = Callable[[str], None]


def read(path: Path, warn: Warn = lambda message: None) -> Iterator[Tracks]:
    """One CommonRoad scenario as 5 Hz tracks in its lanelet network's road frame."""
    try:
        scenario, _ = commonroad.open_file(path)
        frame = RoadFrame(commonroad.road_lanelets(scenario), str(path))
        rows = commonroad.vehicle_rows(path, scenario, warn)
    except commonroad.CommonRoadError as err:
        raise ConvertError(str(err)) from None
    v, f, values = resample_to_5hz(rows.vehicle, rows.time, np.column_stack([rows.xy, rows.length, rows.width]),
                                   scenario.dt)
    yield road_tracks(str(path), frame, 5, v, f, values[:, :2], values[:, 2], values[:, 3], None, warn)
