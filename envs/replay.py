"""Replay traffic (nuPlan's non-reactive closed loop, CLS-NR).

The other vehicles replay the trajectories they drove on the same seed
under the reference (IDM/MOBIL) ego and ignore the ego under test. The
reference run is simulated once per (scenario, seed) and process, its
per-frame states kept as ``Tracks``; ``ReplayTraffic`` stands in for the
``TrafficWindow`` of a World and puts each vehicle on the road for the
frames it existed in the reference run; a ``ReplayVehicle`` follows its
track, interpolated between frames at every simulation tick.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np
from highway_env.vehicle.kinematics import Vehicle

from envs.road import RoadLayout
from envs.scenarios import Scenario
from envs.scene import FRAME_DT
from envs.traffic import PlatoonWindow, TrafficWindow

TRAFFIC_KINDS = ("reactive", "replay")


@dataclass(frozen=True)
class Tracks:
    """Every non-ego vehicle of a reference run (or of a recorded scene), step by step.

    ``states`` (V, F, 5) world x, y, vx, vy, heading at steps of ``dt``
    seconds (a reference run's: its 5 Hz frames), valid where ``mask``
    (V, F); vehicle ``ids[v]`` exists from step ``first[v]`` to
    ``last[v]`` inclusive; ``sizes`` (V, 2) length, width; ``target_speed``
    (V,) the desired speed it drove with (the ego's MOBIL models its
    followers as IDM drivers at that speed).
    """

    ids: np.ndarray
    states: np.ndarray
    mask: np.ndarray
    sizes: np.ndarray
    target_speed: np.ndarray
    dt: float = FRAME_DT

    def entry_frames(self) -> np.ndarray:
        """(V,) the 5 Hz frame at which each vehicle enters: the first frame at or after its first step."""
        return np.ceil(self.first * self.dt / FRAME_DT - 1e-6).astype(np.int64)

    def exit_frames(self) -> np.ndarray:
        """(V,) the last 5 Hz frame at or before each vehicle's last step."""
        return np.floor(self.last * self.dt / FRAME_DT + 1e-6).astype(np.int64)

    def state_at(self, row: int, time_s: float) -> np.ndarray:
        """Vehicle ``row``'s state at ``time_s``: linear between its steps (heading the short way round),
        held where the next step is missing."""
        f = time_s / self.dt
        k = int(np.clip(np.floor(f + 1e-9), 0, self.states.shape[1] - 2))
        w = float(np.clip(f - k, 0.0, 1.0))
        a, b = self.states[row, k], self.states[row, k + 1]
        if not self.mask[row, k + 1]:
            b = a
        state = (1.0 - w) * a + w * b
        state[4] = a[4] + w * np.arctan2(np.sin(b[4] - a[4]), np.cos(b[4] - a[4]))
        return state

    @property
    def first(self) -> np.ndarray:
        return self.mask.argmax(axis=1)

    @property
    def last(self) -> np.ndarray:
        return self.mask.shape[1] - 1 - self.mask[:, ::-1].argmax(axis=1)

    def __deepcopy__(self, memo):  # immutable: World.clone() shares it
        return self


def record_tracks(scenario: Scenario, seed: int) -> Tracks:
    """Drive the reference ego for the scenario's full duration and keep every other vehicle's states."""
    from envs.world import World  # envs.world builds its traffic through this module

    world = World(scenario, seed, ego_kind="idm", traffic="reactive")
    frames = int(round(scenario.duration_s / FRAME_DT)) + 1
    rows: dict[int, int] = {}
    states = np.zeros((0, frames, 5))
    mask = np.zeros((0, frames), bool)
    sizes: list[tuple[float, float, float]] = []
    for frame in range(frames):
        if frame:
            world.step_frame()
        ids, current, _ = world.vehicle_states()
        for vehicle in world.road.vehicles:
            if vehicle is not world.ego and vehicle.citsim_id not in rows:
                rows[vehicle.citsim_id] = len(rows)
                sizes.append((vehicle.LENGTH, vehicle.WIDTH, vehicle.target_speed))
        if len(rows) > len(states):
            grow = len(rows) - len(states)
            states = np.concatenate([states, np.zeros((grow, frames, 5))])
            mask = np.concatenate([mask, np.zeros((grow, frames), bool)])
        others = ids != world.ego.citsim_id
        index = np.array([rows[i] for i in ids[others].tolist()], dtype=np.int64)
        states[index, frame] = current[others]
        mask[index, frame] = True
    table = np.array(sizes, dtype=np.float64).reshape(-1, 3)
    return Tracks(np.array(list(rows), dtype=np.int64), states, mask, table[:, :2], table[:, 2])


_TRACKS_CACHE: dict[tuple[str, int], Tracks] = {}
_TRACKS_CACHE_SIZE = 8


def reference_tracks(scenario: Scenario, seed: int) -> Tracks:
    """``record_tracks``, memoised per process (keyed by the scenario's fields in their own order)."""
    key = (json.dumps(asdict(scenario)), int(seed))
    if key not in _TRACKS_CACHE:
        if len(_TRACKS_CACHE) >= _TRACKS_CACHE_SIZE:
            _TRACKS_CACHE.pop(next(iter(_TRACKS_CACHE)))
        _TRACKS_CACHE[key] = record_tracks(scenario, seed)
    return _TRACKS_CACHE[key]


class ReplayVehicle(Vehicle):
    """A vehicle that follows a recorded track and does not react to anything."""

    def __init__(self, road, tracks: Tracks, row: int, frame: int):
        state = tracks.state_at(row, frame * FRAME_DT)
        super().__init__(road, state[:2].copy(), heading=float(state[4]), speed=float(np.hypot(state[2], state[3])))
        self.LENGTH, self.WIDTH = (float(s) for s in tracks.sizes[row])
        self.diagonal = float(np.hypot(self.LENGTH, self.WIDTH))  # highway-env's collision pre-check uses it
        self.target_speed = float(tracks.target_speed[row])
        self.citsim_id = int(tracks.ids[row])
        self.citsim_behaviour = "replay"
        self.tracks, self.row, self.clock = tracks, row, frame * FRAME_DT

    def act(self, action=None) -> None:
        """Replay needs no decision."""

    def step(self, dt: float) -> None:
        """Move to the track's state ``dt`` later (``Tracks.state_at``); acceleration from the speeds."""
        self.clock += dt
        state = self.tracks.state_at(self.row, self.clock)
        speed = float(np.hypot(state[2], state[3]))
        self.action["acceleration"] = (speed - self.speed) / dt
        self.position = state[:2].copy()
        self.heading = float(state[4])
        self.speed = speed
        if self.impact is not None:  # highway-env's predicted contact: crashed, but the track goes on
            self.crashed, self.impact = True, None
        self.on_state_update()


class ReplayTraffic:
    """Puts the reference run's vehicles on the road at the frames they existed; a TrafficWindow stand-in."""

    def __init__(self, tracks: Tracks, layout: RoadLayout):
        self.tracks = tracks
        self.layout = layout
        self.frame = 0
        self._first, self._last = tracks.entry_frames(), tracks.exit_frames()

    def populate(self, ego_x: float) -> None:
        """Add the vehicles present at frame 0 (``ego_x`` is ignored: the reference run placed them)."""
        self._enter(0)

    def maintain(self, ego) -> None:
        """Called once per frame: remove vehicles whose track ended, add those whose track starts."""
        self.frame += 1
        road = self.layout.road
        road.vehicles[:] = [v for v in road.vehicles
                            if not isinstance(v, ReplayVehicle) or self._last[v.row] >= self.frame]
        self._enter(self.frame)

    def _enter(self, frame: int) -> None:
        for row in np.flatnonzero((self._first == frame) & (self._last >= frame)).tolist():
            self.layout.road.vehicles.append(ReplayVehicle(self.layout.road, self.tracks, row, frame))


def make_traffic(kind: str, scenario: Scenario, seed: int, layout: RoadLayout, rng: np.random.Generator):
    """The World's traffic: reactive IDM/MOBIL drivers (``TrafficWindow``) or a replay of the reference run."""
    if kind == "reactive":
        return (PlatoonWindow if scenario.platoons else TrafficWindow)(scenario, layout, rng)
    if kind == "replay":
        return ReplayTraffic(reference_tracks(scenario, seed), layout)
    raise ValueError(f"unknown traffic {kind!r}; valid: {', '.join(TRAFFIC_KINDS)}")
