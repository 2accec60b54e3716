"""INTERACTION tracks on a lanelet2 map written by lanelet2 itself: a curved road frame, lanes, 10 Hz -> 5 Hz.

The map is ``curved_road``'s, plus a lane of the opposite direction and a
crosswalk; the shared scene is laid onto it, so the converted samples must
be the scene's.
"""

from __future__ import annotations

import numpy as np
import pytest

from citsim.data.convert import convert
from citsim.data.interaction import COLUMNS, read_map
from citsim.data.tracks import ConvertError
from envs.dataset import DatasetReader
from envs.lanelets import RoadFrame
from curved_road import (FIRST_FRAME_ID, LANES, PIECES, RAMP_END, RAMP_ENTRY, RAMP_JOIN, assert_same_geometry, ramp_y,
                         to_map)
from ngsim_text import FIRST_FRAME, ngsim_rows, write
from recorded_scene import LANE_W, LENGTH, VEHICLES, WIDTH, check_scene_sample, lifetime, motion

lanelet2 = pytest.importorskip("lanelet2")
from lanelet2.core import Lanelet, LaneletMap, LineString3d, Point3d, getId  # noqa: E402
from lanelet2.io import Origin  # noqa: E402
from lanelet2.projection import UtmProjector  # noqa: E402

def _line(s, y) -> LineString3d:
    return LineString3d(getId(), [Point3d(getId(), float(x), float(z), 0.0) for x, z in to_map(s, y)])


def write_map(path) -> None:
    """The road as a lanelet2 map, written by lanelet2 (UTM projection about lat/lon 0, 0, as INTERACTION's)."""
    lanelet_map = LaneletMap()

    def add(left, right, subtype="road"):
        lanelet = Lanelet(getId(), left, right)
        lanelet.attributes["subtype"] = subtype
        lanelet_map.add(lanelet)

    for lo, hi in PIECES:
        s = np.linspace(lo, hi, int(hi - lo) // 2 + 1)
        bounds = [_line(s, np.full_like(s, k * LANE_W)) for k in range(LANES + 1)]
        for k in range(LANES):  # neighbours share their bound, as in real maps
            add(bounds[k], bounds[k + 1])
        add(_line(s[::-1], np.full_like(s, -LANE_W)), _line(s[::-1], np.zeros_like(s)))  # opposite direction
    for lo, hi in ((RAMP_ENTRY, RAMP_JOIN), (RAMP_JOIN, RAMP_END)):
        s = np.linspace(lo, hi, int(hi - lo) // 2 + 1)
        add(_line(s, ramp_y(s)), _line(s, ramp_y(s) + LANE_W))
    s = np.array([250.0, 252.0])
    add(_line(s, [-LANE_W, -LANE_W]), _line(s, [LANES * LANE_W, LANES * LANE_W]), "crosswalk")
    lanelet2.io.write(str(path), lanelet_map, UtmProjector(Origin(0.0, 0.0)))


def track_rows(period_ms: int = 100) -> list[str]:
    """The scene as INTERACTION rows on the map, and a pedestrian crossing."""
    rows = []
    for v in VEHICLES:
        frames = lifetime(v, 10)
        x, y, _ = motion(v, frames / 10)
        xy = to_map(x, y)
        rows += [f"1,{v},{FIRST_FRAME_ID + f},{(FIRST_FRAME_ID + f) * period_ms},car,{p[0]:.3f},{p[1]:.3f},"
                 f"20.000,0.000,0.000,{LENGTH:.3f},{WIDTH:.3f}" for f, p in zip(frames, xy)]
    walk = to_map(np.full(30, 251.0), np.linspace(-3, 16, 30))
    rows += [f"1,99,{FIRST_FRAME_ID + f},{(FIRST_FRAME_ID + f) * 100},pedestrian/bicycle,{p[0]:.3f},{p[1]:.3f},"
             f"0.000,1.000,1.571,0.500,0.500" for f, p in enumerate(walk)]
    return rows


@pytest.fixture
def road_map(tmp_path):
    path = tmp_path / "DR_DEU_Merging_MT.osm"
    write_map(path)
    return path


def test_lanelet2_map_reads_back_in_metres(road_map):
    lanelets = read_map(road_map)
    assert len(lanelets) == 2 * (LANES + 1) + 2  # the crosswalk is no road
    s = np.linspace(*PIECES[0], int(PIECES[0][1] - PIECES[0][0]) // 2 + 1)
    expected = to_map(s, np.full_like(s, LANE_W))
    found = [l for l in lanelets if len(l.left) == len(s) and np.abs(l.left - expected).max() < 1e-3]
    assert len(found) == 1  # lane 1's first lanelet, its left bound to a micrometre
    loaded = lanelet2.io.load(str(road_map), UtmProjector(Origin(0.0, 0.0)))  # lanelet2's own reading agrees
    ours = {l.id: l.left for l in lanelets}
    for lanelet in loaded.laneletLayer:
        if lanelet.id in ours:
            theirs = np.array([[p.x, p.y] for p in lanelet.leftBound])
            assert min(np.abs(theirs - ours[lanelet.id]).max(), np.abs(theirs[::-1] - ours[lanelet.id]).max()) < 1e-6


def test_tracks_on_a_curved_map_give_the_scene_at_5hz(tmp_path, road_map):
    src = write(tmp_path / "vehicle_tracks_000.csv", [",".join(COLUMNS)] + track_rows())
    summary = convert("interaction", [src], tmp_path / "merge", split=None, map_path=road_map, progress=False)
    data = DatasetReader(tmp_path / "merge.citsim").read_all()
    check_scene_sample(data, first_frame=FIRST_FRAME_ID // 2)
    assert 99 not in data["agent_id"] and any("pedestrian and bicycle rows left out" in w for w in summary["warnings"])
    assert summary["recordings"] == [f"{src}:case 1"]


def test_same_samples_as_the_scene_in_ngsim_text(tmp_path, road_map):
    src = write(tmp_path / "vehicle_tracks_000.csv", [",".join(COLUMNS)] + track_rows())
    convert("interaction", [src], tmp_path / "inter", split=None, map_path=road_map, progress=False)
    text = write(tmp_path / "ngsim.txt", ngsim_rows())
    convert("ngsim", [text], tmp_path / "ngsim", split=None, progress=False)
    ours, theirs = (DatasetReader(tmp_path / f"{n}.citsim").read_all() for n in ("inter", "ngsim"))
    np.testing.assert_array_equal(ours["frame"] - FIRST_FRAME_ID // 2, theirs["frame"] - FIRST_FRAME // 2)
    for key in ("agent_id", "is_target", "lane", "lateral_maneuver", "longitudinal_maneuver", "history_mask"):
        np.testing.assert_array_equal(ours[key], theirs[key], err_msg=key)
    assert_same_geometry(ours, theirs)


def test_ramp_lanes_are_numbered_past_the_last_lane(road_map):
    frame = RoadFrame(read_map(road_map), str(road_map))
    s = np.linspace(RAMP_ENTRY + 1, RAMP_END - 1, 50)
    on_ramp = frame.to_road(to_map(s, ramp_y(s) + 0.5 * LANE_W))
    np.testing.assert_array_equal(frame.lanes(*on_ramp), LANES)
    s = np.linspace(-50, 350, 40)
    for k in range(LANES):
        road_s, road_y = frame.to_road(to_map(s, np.full_like(s, (k + 0.5) * LANE_W)))
        np.testing.assert_allclose(road_s - road_s[0], s - s[0], atol=1e-3)  # s counts from the road start
        np.testing.assert_array_equal(frame.lanes(road_s, road_y), k)
    assert frame.lanes(*frame.to_road(to_map([100.0], [LANES * LANE_W + 40]))) == -1  # off the road


def test_vehicle_driving_against_the_road_is_left_out(tmp_path, road_map):
    frames = np.arange(60)
    xy = to_map(300 - 20 * frames / 10, np.full(60, -0.5 * LANE_W))
    rows = track_rows() + [f"1,50,{FIRST_FRAME_ID + f},{(FIRST_FRAME_ID + f) * 100},car,{p[0]:.3f},{p[1]:.3f},"
                           f"-20.000,0.000,3.142,4.500,1.800" for f, p in zip(frames, xy)]
    src = write(tmp_path / "vehicle_tracks_001.csv", [",".join(COLUMNS)] + rows)
    summary = convert("interaction", [src], tmp_path / "out", split=None, map_path=road_map, progress=False)
    assert 50 not in DatasetReader(tmp_path / "out.citsim").read_all()["agent_id"]
    assert any("1 vehicles drive against" in w for w in summary["warnings"])


def test_map_and_layout_mistakes_are_named(tmp_path, road_map):
    src = write(tmp_path / "vehicle_tracks_000.csv", [",".join(COLUMNS)] + track_rows())
    with pytest.raises(ConvertError, match="needs the location's lanelet2 map: --map MAP.osm"):
        convert("interaction", [src], tmp_path / "out", progress=False)
    with pytest.raises(ConvertError, match="not a lanelet2 .osm map \\(this looks like a interaction file\\)"):
        convert("interaction", [src], tmp_path / "out", map_path=src, progress=False)
    with pytest.raises(ConvertError, match="this looks like a lanelet2 map \\(.osm\\); give it with --map"):
        convert("interaction", [road_map], tmp_path / "out", map_path=road_map, progress=False)
    with pytest.raises(ConvertError, match="this looks like a interaction file; use --format interaction"):
        convert("ngsim", [src], tmp_path / "out", progress=False)
    walkers = write(tmp_path / "pedestrian_tracks_000.csv",
                    ["case_id,track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy", "1,1,1,100,pedestrian/bicycle,0,0,1,0"])
    with pytest.raises(ConvertError, match="a pedestrian/bicycle tracks file"):
        convert("interaction", [walkers], tmp_path / "out", map_path=road_map, progress=False)
    slow = write(tmp_path / "vehicle_tracks_002.csv", [",".join(COLUMNS)] + track_rows(period_ms=200))
    with pytest.raises(ConvertError, match="timestamp_ms advances"):
        convert("interaction", [slow], tmp_path / "out", map_path=road_map, progress=False)
