"""A road frame from a lane map (lanelets): Frenet coordinates along a reference lane and citsim lane numbers.

A lanelet is a lane piece between a left and a right bound (polylines in
the driving direction, metres, map frame). The reference lane is the longest
chain of successive lanelets (one lanelet succeeds another where both its
bounds start where the other's end). Positions become (s, y): s the arc
length of the nearest point of the reference lane's centreline (extended
straight past its ends), y the offset to the right of it, as citsim's x
and y. Lane numbers follow citsim's convention: in the lanelets that run in
the reference's direction and cover a position's s, the lane holding the
position is numbered by how many lanes lie left of it, so 0 is the leftmost
and a ramp beside the road is numbered past its last main lane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

JOIN_TOLERANCE_M = 0.5  # bound end points this close join two lanelets into a lane
STEP_M = 1.0  # polylines are resampled to at most this spacing
TANGENT_WINDOW_M = 10.0  # the reference's direction at a point is that of its chord over this much arc either side
OUTSIDE_HALF_WIDTHS = 2.0  # a position up to half a lane outside a lanelet's bound still counts as in it


class MapError(ValueError):
    """A lane map that gives no road frame: no lanelets, or a lanelet bound of fewer than two points."""


@dataclass(frozen=True)
class Lanelet:
    """One lane piece: ``left`` and ``right`` bounds (n, 2) in the driving direction."""

    id: int
    left: np.ndarray
    right: np.ndarray


def oriented(lanelet_id: int, left: np.ndarray, right: np.ndarray) -> Lanelet:
    """A lanelet whose right bound is turned to run like its left one (maps may store a shared bound reversed)."""
    left, right = np.asarray(left, np.float64), np.asarray(right, np.float64)
    if len(left) < 2 or len(right) < 2:
        raise MapError(f"lanelet {lanelet_id}: a bound has fewer than 2 points")
    same = np.linalg.norm(left[0] - right[0]) + np.linalg.norm(left[-1] - right[-1])
    flipped = np.linalg.norm(left[0] - right[-1]) + np.linalg.norm(left[-1] - right[0])
    return Lanelet(lanelet_id, left, right[::-1] if flipped < same else right)


def _arc(points: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def _at(points: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """Points at these fractions (0..1) of the polyline's length."""
    arc = _arc(points)
    u = arc / arc[-1] if arc[-1] > 0 else np.linspace(0, 1, len(points))
    return np.stack([np.interp(fraction, u, points[:, 0]), np.interp(fraction, u, points[:, 1])], 1)


def densified(points: np.ndarray, step: float = STEP_M) -> np.ndarray:
    """The same polyline with extra points so that no segment is longer than ``step``."""
    arc = _arc(points)
    n = max(2, int(np.ceil(arc[-1] / step)) + 1)
    return _at(points, np.union1d(np.linspace(0, 1, n), arc / max(arc[-1], 1e-12)))


def centreline(lanelet: Lanelet) -> np.ndarray:
    """Midpoints of the two bounds at equal fractions of their lengths."""
    n = max(2, int(np.ceil(max(_arc(lanelet.left)[-1], _arc(lanelet.right)[-1]) / STEP_M)) + 1)
    u = np.linspace(0, 1, n)
    return 0.5 * (_at(lanelet.left, u) + _at(lanelet.right, u))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _vertex_normals(line: np.ndarray, arc: np.ndarray) -> np.ndarray:
    """Unit normals to the right of a polyline at its vertices, from the chord over +-TANGENT_WINDOW_M of arc
    (less near the ends).

    A wide chord gives a smooth normal field: the map's polylines sample
    curves, and one segment's direction is off the curve's by half its angle.
    """
    h = np.maximum(np.minimum(TANGENT_WINDOW_M, np.minimum(arc, arc[-1] - arc)), 1e-3)  # symmetric at the ends too
    ahead = _at(line, np.minimum(arc + h, arc[-1]) / arc[-1])
    behind = _at(line, np.maximum(arc - h, 0.0) / arc[-1])
    d = ahead - behind
    return np.stack([d[:, 1], -d[:, 0]], 1) / np.linalg.norm(d, axis=1)[:, None]


def _foot(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The root of a t^2 + b t + c nearest to [0, 1] (numerically stable; a may be 0)."""
    root = np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))
    q = -0.5 * (b + np.where(b >= 0, root, -root))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(q != 0, c / np.where(q != 0, q, 1.0), 0.0)
        t2 = np.where(a != 0, q / np.where(a != 0, a, 1.0), np.inf)
    off1, off2 = np.abs(t1 - np.clip(t1, 0, 1)), np.abs(t2 - np.clip(t2, 0, 1))
    return np.where(off2 < off1, t2, t1)


def _successors(lanelets: list[Lanelet]) -> list[list[int]]:
    """Indices of each lanelet's successors: both bounds start where its bounds end."""
    starts = np.array([np.concatenate([l.left[0], l.right[0]]) for l in lanelets])
    ends = np.array([np.concatenate([l.left[-1], l.right[-1]]) for l in lanelets])
    gap = np.maximum(np.linalg.norm(ends[:, None, :2] - starts[None, :, :2], axis=-1),
                     np.linalg.norm(ends[:, None, 2:] - starts[None, :, 2:], axis=-1))
    np.fill_diagonal(gap, np.inf)
    return [np.flatnonzero(row <= JOIN_TOLERANCE_M).tolist() for row in gap]


def reference_chain(lanelets: list[Lanelet]) -> list[int]:
    """Indices of the longest chain of successive lanelets (ties: the chain starting at the lowest id)."""
    succ = _successors(lanelets)
    length = np.array([_arc(centreline(l))[-1] for l in lanelets])
    best, nxt, state = np.zeros(len(lanelets)), np.full(len(lanelets), -1), np.zeros(len(lanelets), np.int8)
    for root in range(len(lanelets)):  # iterative depth-first longest path; an edge back into the path is ignored
        stack = [root]
        while stack:
            i = stack[-1]
            if state[i] == 0:
                state[i] = 1
                stack.extend(j for j in succ[i] if state[j] == 0)
                continue
            stack.pop()
            if state[i] == 2:
                continue
            state[i] = 2
            done = [j for j in succ[i] if state[j] == 2]
            if done:
                j = max(done, key=lambda k: (best[k], -lanelets[k].id))
                best[i], nxt[i] = length[i] + best[j], j
            else:
                best[i] = length[i]
    ids = np.array([l.id for l in lanelets])
    start = int(np.lexsort((ids, -np.round(best, 6)))[0])
    chain = [start]
    while nxt[chain[-1]] >= 0 and nxt[chain[-1]] not in chain:
        chain.append(int(nxt[chain[-1]]))
    return chain


class RoadFrame:
    """Frenet coordinates along a map's reference lane, and citsim lane numbers of positions."""

    def __init__(self, lanelets: list[Lanelet], name: str):
        if not lanelets:
            raise MapError(f"{name}: the map has no lanelets")
        self.name = name
        chain = reference_chain(lanelets)
        self.reference_ids = [lanelets[i].id for i in chain]
        line = np.concatenate([centreline(lanelets[i]) for i in chain])
        keep = np.concatenate([[True], np.linalg.norm(np.diff(line, axis=0), axis=1) > 1e-6])
        self.line = densified(line[keep])
        self.arc = _arc(self.line)
        self.normal = _vertex_normals(self.line, self.arc)
        self.tree = cKDTree(self.line)
        self.profiles = [p for p in (self._profile(l) for l in lanelets) if p is not None]

    def to_road(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, y) of map positions (n, 2): arc length along the reference and offset to its right.

        A position's foot on a segment is where the normal, interpolated
        between the segment's vertex normals, passes through it: on a
        polyline that samples a curve this gives the curve's own Frenet
        coordinates, not a chord's.
        """
        xy = np.asarray(xy, np.float64)
        last = len(self.line) - 2
        _, k = self.tree.query(xy)
        best_s = best_y = best_err = None
        for seg in (np.clip(k - 1, 0, last), np.clip(k, 0, last)):
            a, ab = self.line[seg], self.line[seg + 1] - self.line[seg]
            na, dn = self.normal[seg], self.normal[seg + 1] - self.normal[seg]
            q = xy - a
            t = _foot(_cross(ab, dn), _cross(q, dn) - _cross(ab, na), _cross(q, na))
            lo = np.where(seg == 0, -np.inf, 0.0)
            hi = np.where(seg == last, np.inf, 1.0)
            err = np.maximum(lo - t, 0) + np.maximum(t - hi, 0)  # how far the foot lies outside the segment
            t = np.clip(t, lo, hi)
            n = na + t[:, None] * dn
            y = np.einsum("ij,ij->i", q - t[:, None] * ab, n) / np.linalg.norm(n, axis=1)
            s = self.arc[seg] + t * np.linalg.norm(ab, axis=1)
            if best_err is None:
                best_s, best_y, best_err = s, y, err
            else:
                better = (err < best_err) | ((err == best_err) & (np.abs(y) < np.abs(best_y)))
                best_s, best_y, best_err = (np.where(better, s, best_s), np.where(better, y, best_y),
                                            np.minimum(err, best_err))
        return best_s, best_y

    def _along(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Segment, fraction along it (beyond [0, 1] past the ends) and interpolated unit normal at arc lengths s."""
        s = np.asarray(s, np.float64)
        seg = np.clip(np.searchsorted(self.arc, s, side="right") - 1, 0, len(self.line) - 2)
        t = (s - self.arc[seg]) / (self.arc[seg + 1] - self.arc[seg])
        n = self.normal[seg] + t[..., None] * (self.normal[seg + 1] - self.normal[seg])  # as to_road's foot
        return seg, t, n / np.linalg.norm(n, axis=-1, keepdims=True)

    def to_world(self, s: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Map positions (n, 2) of road-frame (s, y): the inverse of ``to_road``."""
        seg, t, n = self._along(s)
        a, b = self.line[seg], self.line[seg + 1]
        return a + t[..., None] * (b - a) + np.asarray(y, np.float64)[..., None] * n

    def heading(self, s: np.ndarray) -> np.ndarray:
        """Map-frame direction (rad, counter-clockwise from the map's x) of the reference at arc lengths s.

        A road-frame heading h (towards +y, the right, is positive) is map heading ``heading(s) - h``.
        """
        _, _, n = self._along(s)
        return np.arctan2(n[..., 0], -n[..., 1])

    def _profile(self, lanelet: Lanelet) -> tuple[np.ndarray, ...] | None:
        """The lanelet's (s, centre y, half width) in the road frame; None unless it runs the reference's way."""
        centre_s, centre_y = self.to_road(centreline(lanelet))
        ds, dy = centre_s[-1] - centre_s[0], centre_y[-1] - centre_y[0]
        if ds <= 0 or abs(dy) > ds:  # against the reference, or crossing it at more than 45 degrees
            return None
        order = np.argsort(centre_s, kind="stable")
        s = centre_s[order]
        left_s, left_y = self.to_road(densified(lanelet.left))
        right_s, right_y = self.to_road(densified(lanelet.right))
        width = np.interp(s, np.sort(right_s), right_y[np.argsort(right_s)]) - \
            np.interp(s, np.sort(left_s), left_y[np.argsort(left_s)])
        return s, centre_y[order], np.maximum(0.5 * width, 0.1)

    def lanes(self, s: np.ndarray, y: np.ndarray) -> np.ndarray:
        """citsim lane numbers of road-frame positions (-1 where no lanelet of the map holds them)."""
        best = np.full(len(s), np.inf)
        centre = np.zeros(len(s))
        half = np.zeros(len(s))
        for ps, py, ph in self.profiles:
            cover = (s >= ps[0]) & (s <= ps[-1])
            c, h = np.interp(s[cover], ps, py), np.interp(s[cover], ps, ph)
            dist = np.abs(y[cover] - c) / h
            idx = np.flatnonzero(cover)
            nearer = dist < best[idx]
            best[idx[nearer]], centre[idx[nearer]], half[idx[nearer]] = dist[nearer], c[nearer], h[nearer]
        lane = np.zeros(len(s), np.int64)
        for ps, py, _ in self.profiles:
            cover = (s >= ps[0]) & (s <= ps[-1])
            idx = np.flatnonzero(cover)
            lane[idx] += np.interp(s[idx], ps, py) < centre[idx] - half[idx]
        return np.where(best <= OUTSIDE_HALF_WIDTHS, lane, -1)


SECTION_TOLERANCE_M = 0.05  # within a road section every lane's centre lies this close to its straight chord
MIN_SECTION_M = 2.0  # lanelet ends closer than this along the road cut the road once


@dataclass(frozen=True)
class Sections:
    """The road cut along s into sections in which every lane is straight (in the road frame) to within
    ``SECTION_TOLERANCE_M``: section k spans ``bounds[k]..bounds[k + 1]``; its lanes, left to right, have
    centre y ``start[k][i]`` -> ``end[k][i]`` and width ``width[k][i]``."""

    bounds: np.ndarray
    start: tuple[np.ndarray, ...]
    end: tuple[np.ndarray, ...]
    width: tuple[np.ndarray, ...]


def _covering(profiles, a: float, b: float) -> list:
    mid = 0.5 * (a + b)
    return [p for p in profiles if p[0][0] <= mid <= p[0][-1]]


def _worst_bend(profiles, a: float, b: float) -> tuple[float, float]:
    """(largest distance of a lane centre from its chord over a..b, the s where it is)."""
    worst, where = 0.0, 0.5 * (a + b)
    for s, y, _ in _covering(profiles, a, b):
        inside = (s > a) & (s < b)
        if not inside.any():
            continue
        ya, yb = np.interp([a, b], s, y)
        off = np.abs(y[inside] - (ya + (yb - ya) * (s[inside] - a) / (b - a)))
        if off.max() > worst:
            worst, where = float(off.max()), float(s[inside][off.argmax()])
    return worst, where


def road_sections(frame: RoadFrame) -> Sections:
    """The road frame's lanelets as straight lane pieces: cut at lanelet ends and where a lane bends."""
    ends = np.unique(np.concatenate([[p[0][0], p[0][-1]] for p in frame.profiles]))
    bounds = [float(ends[0])]
    for x in ends[1:-1]:
        if x - bounds[-1] >= MIN_SECTION_M and ends[-1] - x >= MIN_SECTION_M:
            bounds.append(float(x))
    bounds.append(float(ends[-1]))
    k = 0
    while k < len(bounds) - 1:
        a, b = bounds[k], bounds[k + 1]
        worst, where = _worst_bend(frame.profiles, a, b)
        if worst > SECTION_TOLERANCE_M and min(where - a, b - where) >= 0.5 * MIN_SECTION_M:
            bounds.insert(k + 1, where)
        else:
            k += 1
    start, end, width = [], [], []
    for a, b in zip(bounds[:-1], bounds[1:]):
        lanes = sorted(_covering(frame.profiles, a, b), key=lambda p: np.interp(0.5 * (a + b), p[0], p[1]))
        if not lanes:
            raise MapError(f"{frame.name}: no lanelet in the reference's direction covers the road from x = {a:.1f} "
                           f"to {b:.1f} m (the road must be one piece)")
        kept = []
        for s, y, half in lanes:  # overlapping lanelets (a lane drawn twice) make one lane
            if not kept or np.interp(0.5 * (a + b), s, y) - np.interp(0.5 * (a + b), *kept[-1][:2]) > \
                    np.interp(0.5 * (a + b), s, half):
                kept.append((s, y, half))
        start.append(np.array([np.interp(a, s, y) for s, y, _ in kept]))
        end.append(np.array([np.interp(b, s, y) for s, y, _ in kept]))
        width.append(np.array([2.0 * np.interp(0.5 * (a + b), s, half) for s, _, half in kept]))
    return Sections(np.array(bounds), tuple(start), tuple(end), tuple(width))
