"""INTERACTION recordings: ``vehicle_tracks_NNN.csv`` (metres, 10 Hz) on a lanelet2 ``.osm`` map.

The tracks file's columns are ``case_id,track_id,frame_id,timestamp_ms,
agent_type,x,y,vx,vy,psi_rad,length,width``; each case is one recording.
Pedestrians and bicycles (``agent_type``, or a ``pedestrian_tracks`` file
without sizes) are left out. The map is read with the standard library's XML
parser: nodes in latitude/longitude, projected as lanelet2's
``UtmProjector(Origin(0, 0))`` does, which puts them in the tracks' metric
frame; lanelets are the relations of type ``lanelet`` (other than
crosswalks and walkways) with their ``left`` and ``right`` ways. Positions
become the map's road frame (``citsim.data.roadframe``).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from citsim.data.roadframe import road_tracks
from citsim.data.textrows import integer_column, positive_column, read_columns
from citsim.data.tracks import ConvertError, Tracks
from envs.lanelets import Lanelet, RoadFrame, oriented

COLUMNS = ("case_id", "track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy", "psi_rad",
           "length", "width")
USED = ("case_id", "track_id", "frame_id", "timestamp_ms", "x", "y", "length", "width")
AGENT_TYPES = ("car", "truck", "bus", "motorcycle", "pedestrian/bicycle", "pedestrian", "bicycle")
VEHICLE_TYPES = (0, 1, 2, 3)  # indices in AGENT_TYPES of what is kept
INTERACTION_HZ = 10
NOT_ROADS = ("crosswalk", "walkway", "stairs", "parking", "bicycle_lane", "exit")
# WGS84 and UTM's transverse Mercator (Krueger's series to third order, accurate to about a millimetre)
WGS84_A, WGS84_F, UTM_K0, UTM_FALSE_EASTING = 6378137.0, 1 / 298.257223563, 0.9996, 500000.0
Warn = Callable[[str], None]


def utm(lat: np.ndarray, lon: np.ndarray, zone: int) -> tuple[np.ndarray, np.ndarray]:
    """UTM easting, northing (m) of WGS84 latitude/longitude (degrees) in ``zone`` (northern form)."""
    n = WGS84_F / (2 - WGS84_F)
    big_a = WGS84_A / (1 + n) * (1 + n ** 2 / 4 + n ** 4 / 64)
    alpha = (n / 2 - 2 * n ** 2 / 3 + 5 * n ** 3 / 16, 13 * n ** 2 / 48 - 3 * n ** 3 / 5, 61 * n ** 3 / 240)
    phi, dlon = np.radians(lat), np.radians(np.asarray(lon) - (6 * zone - 183))
    c = 2 * math.sqrt(n) / (1 + n)
    t = np.sinh(np.arctanh(np.sin(phi)) - c * np.arctanh(c * np.sin(phi)))
    xi, eta = np.arctan2(t, np.cos(dlon)), np.arctanh(np.sin(dlon) / np.sqrt(1 + t ** 2))
    east = eta + sum(a * np.cos(2 * j * xi) * np.sinh(2 * j * eta) for j, a in enumerate(alpha, 1))
    north = xi + sum(a * np.sin(2 * j * xi) * np.cosh(2 * j * eta) for j, a in enumerate(alpha, 1))
    return UTM_FALSE_EASTING + UTM_K0 * big_a * east, UTM_K0 * big_a * north


def project(lat: np.ndarray, lon: np.ndarray, origin: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Metric (x, y) relative to ``origin`` in the origin's UTM zone, as lanelet2's UtmProjector gives them."""
    zone = int(math.floor((origin[1] + 180) / 6)) + 1
    e, n = utm(np.asarray(lat, np.float64), np.asarray(lon, np.float64), zone)
    e0, n0 = utm(np.array([origin[0]]), np.array([origin[1]]), zone)
    return np.stack([e - e0[0], n - n0[0]], 1)


def read_map(path: Path) -> list[Lanelet]:
    """The road lanelets of a lanelet2 OSM map, in the projected metric frame."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as err:
        raise ConvertError(f"{path}: not a readable OSM XML map ({err})") from None
    if root.tag != "osm":
        raise ConvertError(f"{path}: root element <{root.tag}>, expected <osm> (a lanelet2 map)")
    nodes = root.findall("node")
    try:
        ids = [int(n.get("id")) for n in nodes]
        lat = np.array([float(n.get("lat")) for n in nodes])
        lon = np.array([float(n.get("lon")) for n in nodes])
    except (TypeError, ValueError):
        raise ConvertError(f"{path}: a <node> lacks a numeric id, lat or lon") from None
    xy = dict(zip(ids, project(lat, lon)))
    ways = {int(w.get("id")): [int(nd.get("ref")) for nd in w.findall("nd")] for w in root.findall("way")}
    lanelets = []
    for rel in root.findall("relation"):
        tags = {t.get("k"): t.get("v") for t in rel.findall("tag")}
        if tags.get("type") != "lanelet" or tags.get("subtype") in NOT_ROADS:
            continue
        rid = int(rel.get("id"))
        bounds = {m.get("role"): int(m.get("ref")) for m in rel.findall("member") if m.get("type") == "way"}
        if "left" not in bounds or "right" not in bounds:
            raise ConvertError(f"{path}: lanelet relation {rid} lacks a left or right way member")
        points = []
        for role in ("left", "right"):
            refs = ways.get(bounds[role])
            if refs is None or any(r not in xy for r in refs):
                raise ConvertError(f"{path}: lanelet relation {rid}: its {role} way {bounds[role]} or one of its "
                                   f"nodes is missing from the map")
            points.append(np.array([xy[r] for r in refs]))
        lanelets.append(oriented(rid, *points))
    if not lanelets:
        raise ConvertError(f"{path}: no road lanelets (relations with type=lanelet) in the map")
    return lanelets


def _header(path: Path) -> list[str]:
    with open(path, encoding="utf-8", errors="replace") as f:
        header = [c.strip() for c in f.readline().strip().split(",")]
    if "length" not in header and "agent_type" in header:
        raise ConvertError(f"{path}: a pedestrian/bicycle tracks file (no length, width): citsim converts "
                           f"vehicles only")
    missing = [c for c in USED + ("agent_type",) if c not in header]
    if missing:
        raise ConvertError(f"{path}: row 1: header lacks the columns {', '.join(missing)} (has {', '.join(header)})")
    return header


def read(path: Path, frame: RoadFrame, warn: Warn = lambda message: None) -> Iterator[Tracks]:
    """Each case of one INTERACTION tracks file as 5 Hz tracks in the map's road frame."""
    header = _header(path)
    cols, rows = read_columns(path, header, USED, delimiter=",", skip_lines=1, numeric=USED,
                              text={"agent_type": AGENT_TYPES})
    unknown = cols["agent_type"] < 0
    if unknown.any():
        raise ConvertError(f"{path}: row {rows[int(np.argmax(unknown))]}: field agent_type is none of "
                           f"{', '.join(AGENT_TYPES)}")
    vehicle_rows = np.isin(cols["agent_type"], VEHICLE_TYPES)
    if not vehicle_rows.all():
        warn(f"{path}: {int(np.sum(~vehicle_rows))} pedestrian and bicycle rows left out")
    cols = {k: v[vehicle_rows] for k, v in cols.items()}
    rows = rows[vehicle_rows]
    if not len(rows):
        raise ConvertError(f"{path}: no vehicle rows (only pedestrians and bicycles)")
    case = integer_column(path, rows, "case_id", cols["case_id"], minimum=0)
    for c in np.unique(case).tolist():
        sel = case == c
        yield _case_tracks(f"{path}:case {c}", path, {k: v[sel] for k, v in cols.items()}, rows[sel], frame, warn)


def _case_tracks(name: str, path: Path, cols: dict[str, np.ndarray], rows: np.ndarray, frame: RoadFrame,
                 warn: Warn) -> Tracks:
    vehicle = integer_column(path, rows, "track_id", cols["track_id"], minimum=0)
    native = integer_column(path, rows, "frame_id", cols["frame_id"], minimum=0)
    step_ms = np.diff(cols["timestamp_ms"][np.lexsort((native, vehicle))])
    same = np.diff(np.sort(vehicle)) == 0
    if same.any() and abs(float(np.median(step_ms[same])) - 1000 / INTERACTION_HZ) > 5:
        raise ConvertError(f"{path}: field timestamp_ms advances {float(np.median(step_ms[same])):g} ms per row; "
                           f"INTERACTION tracks are {INTERACTION_HZ} Hz (100 ms)")
    return road_tracks(name, frame, INTERACTION_HZ, vehicle, native, np.stack([cols["x"], cols["y"]], 1),
                       positive_column(path, rows, "length", cols["length"]),
                       positive_column(path, rows, "width", cols["width"]), rows, warn)
