"""Scenario definitions: built-in highway situations and TOML files that extend them."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.tomlfile import read_toml

BEHAVIOURS = ("idm", "aggressive", "defensive", "yielding", "courteous", "closing", "ignoring")
# Platoon drivers (courteous, closing, ignoring) keep their lane at a short headway; their trait decides how they
# answer a car that visibly commits to cutting in beside them (envs.traffic.PlatoonDriver).
PLATOON_BEHAVIOURS = ("courteous", "closing", "ignoring")
ROADS = ("merge", "highway", "exit", "lane_drop")
LOG_ROAD = "log"  # a recorded scene's road (a CommonRoad file, ``log_scenario``); no TOML file builds one
MERGING_ROADS = ("merge", "lane_drop")  # the goal: leave the ending lane for a main lane
MAX_SIMULATION_HZ = 100


def _number(value) -> bool:
    """A finite int or float (TOML booleans are not numbers)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _integer(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


class ScenarioError(ValueError):
    """An unknown scenario name, or a scenario file with a bad key or value."""


@dataclass(frozen=True)
class Scenario:
    """Everything that defines one kind of episode; the seed picks the instance."""

    name: str
    road: str  # one of ROADS
    description: str
    duration_s: float
    vehicles_density: float  # vehicles per 100 m of lane around the ego
    vehicles_count: int  # most surrounding vehicles simulated at once
    traffic_mix: dict[str, float]  # weights of BEHAVIOURS
    traffic_speed_mps: tuple[float, float]  # range of the traffic's desired speeds
    ego_target_speed_mps: float
    ego_start_speed_mps: float
    simulation_hz: int = 10
    lanes_count: int = 2
    road_length_m: float = 1000.0
    window_behind_m: float = 80.0  # traffic kept behind the ego
    window_ahead_m: float = 160.0  # traffic kept ahead of the ego
    ego_start_lane: int = 0
    ego_start_x_m: tuple[float, float] = (60.0, 120.0)  # exit: the range of the ego's start x (the exit lane opens at 400 m)
    headway_s: tuple[float, float] = (0.0, 0.0)  # > 0: traffic spawns in platoons, bumper gap = speed x U(low, high)
    merge_lane_end_m: float = 310.0  # merge: where the acceleration lane ends; lane_drop: where the lane ends
    goal_linger_s: float = 0.0  # merge / lane_drop: > 0 ends the episode this long after the merge; 0: at the time limit

    lane_width_m: float = 4.0  # highway-env's; real highways have 3.5-3.75 m
    driver_spread: float = 0.0  # each driver's IDM/MOBIL parameters x exp(N(0, this)) (0: the behaviour's defaults)
    speed_change_s: float = 0.0  # stop-and-go: drivers draw a new desired speed every this many s on average (0: never)
    log_file: str = ""  # road "log": the CommonRoad file of the scene (envs.logscene)
    log_digest: str = ""  # road "log": that file's digest when the scenario was made

    @property
    def scene_set(self) -> str:
        """A log scene's set: the folder its file is in (benchmarks pair log scenes of one set by scene)."""
        return Path(self.log_file).parent.name if self.log_file else ""

    @property
    def platoons(self) -> bool:
        return self.headway_s[1] > 0

    def validate(self, source: str = "scenario") -> None:
        def bad(key: str, why: str) -> ScenarioError:
            return ScenarioError(f"{source}: {key} {why}")

        if self.road not in ROADS:
            raise bad("road", f"must be one of {', '.join(ROADS)}, got {self.road!r}")
        for key in ("duration_s", "vehicles_density", "ego_target_speed_mps", "road_length_m",
                    "window_behind_m", "window_ahead_m"):
            value = getattr(self, key)
            if not (_number(value) and value > 0):
                raise bad(key, f"must be a positive number, got {value!r}")
        if not (_number(self.ego_start_speed_mps) and 0 <= self.ego_start_speed_mps < 60):
            raise bad("ego_start_speed_mps", f"must be in [0, 60), got {self.ego_start_speed_mps!r}")
        if not (_integer(self.vehicles_count) and 0 <= self.vehicles_count <= 200):
            raise bad("vehicles_count", f"must be an integer in [0, 200], got {self.vehicles_count!r}")
        if not (_integer(self.simulation_hz) and 0 < self.simulation_hz <= MAX_SIMULATION_HZ
                and self.simulation_hz % 5 == 0):
            raise bad("simulation_hz", f"must be a multiple of 5 (frames are 5 Hz) up to {MAX_SIMULATION_HZ}, "
                                       f"got {self.simulation_hz!r}")
        if not (_integer(self.lanes_count) and 1 <= self.lanes_count <= 6):
            raise bad("lanes_count", f"must be an integer in [1, 6], got {self.lanes_count!r}")
        if not (_integer(self.ego_start_lane) and 0 <= self.ego_start_lane <= self.lanes_count):
            raise bad("ego_start_lane", f"must be a lane number in [0, {self.lanes_count}], got {self.ego_start_lane!r}")
        if not (isinstance(self.lane_width_m, (int, float)) and 2.5 <= self.lane_width_m <= 5.0):
            raise bad("lane_width_m", f"must be in [2.5, 5] m, got {self.lane_width_m!r}")
        if not (isinstance(self.driver_spread, (int, float)) and 0.0 <= self.driver_spread <= 1.0):
            raise bad("driver_spread", f"must be in [0, 1], got {self.driver_spread!r}")
        if not (isinstance(self.speed_change_s, (int, float)) and math.isfinite(self.speed_change_s)
                and self.speed_change_s >= 0):
            raise bad("speed_change_s", f"must be a number >= 0, got {self.speed_change_s!r}")
        unknown = set(self.traffic_mix) - set(BEHAVIOURS)
        if unknown:
            raise bad("traffic_mix", f"has unknown behaviour(s) {sorted(unknown)}; valid: {', '.join(BEHAVIOURS)}")
        weights = list(self.traffic_mix.values())
        if any(not _number(w) or w < 0 for w in weights) or sum(weights) <= 0:
            raise bad("traffic_mix", f"weights must be non-negative numbers with a positive sum, got {self.traffic_mix}")
        low, high = self.traffic_speed_mps
        if not (_number(low) and _number(high) and 0 < low <= high < 100):
            raise bad("traffic_speed_mps", f"must be [low, high] with 0 < low <= high < 100 m/s, got "
                                           f"{list(self.traffic_speed_mps)}")
        low, high = self.ego_start_x_m
        if not (_number(low) and _number(high) and 0 <= low <= high <= 350):
            raise bad("ego_start_x_m", f"must be [low, high] with 0 <= low <= high <= 350 m, got {list(self.ego_start_x_m)}")
        low, high = self.headway_s
        if not (_number(low) and _number(high) and 0 <= low <= high <= 10):
            raise bad("headway_s", f"must be [low, high] with 0 <= low <= high <= 10 s, got {list(self.headway_s)}")
        if self.platoons and not all(name in PLATOON_BEHAVIOURS for name, w in self.traffic_mix.items() if w > 0):
            raise bad("traffic_mix", f"with platoons (headway_s) takes only platoon drivers "
                                     f"({', '.join(PLATOON_BEHAVIOURS)}), got {self.traffic_mix}")
        if not (_number(self.goal_linger_s) and 0 <= self.goal_linger_s < self.duration_s):
            raise bad("goal_linger_s", f"must be in [0, duration_s), got {self.goal_linger_s!r}")
        if not (_number(self.merge_lane_end_m) and 240.0 <= self.merge_lane_end_m < self.road_length_m):
            raise bad("merge_lane_end_m", f"must be in [240, road_length_m), got {self.merge_lane_end_m!r}")

    def with_overrides(self, **changes) -> Scenario:
        return dataclasses.replace(self, **changes)


# Negotiation: an on-ramp merge into a platoon whose gaps open only if a driver yields (lane_drop shares it).
MERGE_INTERACTIVE = Scenario(
    name="merge_interactive",
    road="merge",
    description="on-ramp merge into a dense one-lane platoon (0.3-0.8 s gaps) that opens only if a driver yields",
    duration_s=20.0,
    vehicles_density=2.0,
    vehicles_count=14,
    traffic_mix={"courteous": 0.4, "closing": 0.3, "ignoring": 0.3},
    traffic_speed_mps=(20.0, 22.0),
    ego_target_speed_mps=25.0,
    ego_start_speed_mps=21.0,
    lanes_count=1,
    road_length_m=700.0,
    ego_start_lane=1,
    headway_s=(0.3, 0.8),
    merge_lane_end_m=310.0,
    goal_linger_s=3.0,
)


BUILTINS: dict[str, Scenario] = {
    "merge": Scenario(
        name="merge",
        road="merge",
        description="on-ramp merge into dense two-lane traffic before the acceleration lane ends",
        duration_s=20.0,
        vehicles_density=2.0,
        vehicles_count=24,
        traffic_mix={"idm": 0.35, "aggressive": 0.15, "defensive": 0.15, "yielding": 0.35},
        traffic_speed_mps=(21.0, 26.0),
        ego_target_speed_mps=25.0,
        ego_start_speed_mps=22.0,
        lanes_count=2,
        road_length_m=900.0,
        ego_start_lane=2,
    ),
    "highway": Scenario(
        name="highway",
        road="highway",
        description="dense four-lane highway for 40 s; the ego wants to drive faster than traffic and must overtake",
        duration_s=40.0,
        vehicles_density=1.6,
        vehicles_count=32,
        traffic_mix={"idm": 0.5, "aggressive": 0.2, "defensive": 0.2, "yielding": 0.1},
        traffic_speed_mps=(19.0, 26.0),
        ego_target_speed_mps=30.0,
        ego_start_speed_mps=23.0,
        lanes_count=4,
        road_length_m=2500.0,
    ),
    "exit": Scenario(
        name="exit",
        road="exit",
        description="four-lane highway; the ego starts three lanes from the exit lane and must take the exit through traffic",
        duration_s=25.0,
        vehicles_density=1.6,
        vehicles_count=32,
        traffic_mix={"idm": 0.5, "aggressive": 0.2, "defensive": 0.2, "yielding": 0.1},
        traffic_speed_mps=(20.0, 25.0),
        ego_target_speed_mps=25.0,
        ego_start_speed_mps=23.0,
        lanes_count=4,
        road_length_m=1000.0,
        ego_start_lane=1,
    ),
    # Negotiation scenarios: dense platoons whose gaps open only if a driver yields; the traits are hidden.
    "merge_interactive": MERGE_INTERACTIVE,
    "lane_drop": dataclasses.replace(
        MERGE_INTERACTIVE,
        name="lane_drop",
        road="lane_drop",
        description="the ego's lane ends after 300 m beside a dense platoon (0.3-0.8 s gaps): zipper merge",
        road_length_m=800.0,
        merge_lane_end_m=450.0,
    ),
    "exit_interactive": Scenario(
        name="exit_interactive",
        road="exit",
        description="two-lane highway; the ego starts 70-100 m before the exit lane opens and must cross a dense "
                    "platoon (0.3-0.8 s gaps) in the right lane to exit",
        duration_s=22.0,
        vehicles_density=2.0,
        vehicles_count=20,
        traffic_mix={"courteous": 0.4, "closing": 0.3, "ignoring": 0.3},
        traffic_speed_mps=(20.0, 22.0),
        ego_target_speed_mps=25.0,
        ego_start_speed_mps=21.0,
        lanes_count=2,
        road_length_m=800.0,
        ego_start_lane=0,
        ego_start_x_m=(300.0, 330.0),  # close to the exit: no time to learn the drivers' traits by waiting
        headway_s=(0.3, 0.8),
        window_behind_m=60.0,
        window_ahead_m=100.0,
    ),
}
INTERACTIVE = ("merge_interactive", "lane_drop", "exit_interactive")

# Keys a scenario TOML file may set, besides ``base``.
TOML_KEYS = ("name", "description", "duration_s", "vehicles_density", "vehicles_count", "traffic_mix",
             "traffic_speed_mps", "ego_target_speed_mps", "ego_start_speed_mps", "simulation_hz",
             "lanes_count", "road_length_m", "window_behind_m", "window_ahead_m", "ego_start_lane", "ego_start_x_m",
             "headway_s",
             "merge_lane_end_m", "goal_linger_s", "lane_width_m", "driver_spread", "speed_change_s")
RANGE_KEYS = ("traffic_speed_mps", "headway_s", "ego_start_x_m")  # [low, high] pairs


def builtin(name: str) -> Scenario:
    try:
        return BUILTINS[name]
    except KeyError:
        raise ScenarioError(f"unknown scenario {name!r}; built-ins: {', '.join(BUILTINS)} "
                            f"(or give a path to a .toml file)") from None


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, one defined by a TOML file that extends a built-in, or a CommonRoad .xml file."""
    if name_or_path in BUILTINS:
        return BUILTINS[name_or_path]
    path = Path(name_or_path)
    if path.suffix == ".xml":
        return log_scenario(path)
    if path.suffix != ".toml" and not path.exists():
        return builtin(name_or_path)
    return scenario_from_table(read_toml(path, ScenarioError, "scenario file"), source=str(path))


def scenario_from_table(table: dict, source: str) -> Scenario:
    if "base" not in table:
        raise ScenarioError(f"{source}: missing key 'base' (the built-in it extends: {', '.join(BUILTINS)})")
    base_name = table["base"]
    if base_name not in BUILTINS:
        raise ScenarioError(f"{source}: base {base_name!r} is not a built-in; valid: {', '.join(BUILTINS)}")
    unknown = sorted(set(table) - set(TOML_KEYS) - {"base"})
    if unknown:
        raise ScenarioError(f"{source}: unknown key(s) {unknown}; valid keys: base, {', '.join(TOML_KEYS)}")
    base = BUILTINS[base_name]
    changes = dict(table)
    changes.pop("base")
    changes.setdefault("name", Path(source).stem)
    if "traffic_mix" in changes:
        mix = changes["traffic_mix"]
        if not isinstance(mix, dict):
            raise ScenarioError(f"{source}: traffic_mix must be a table like {{idm = 0.5, yielding = 0.5}}")
        changes["traffic_mix"] = dict(mix)
    for key in RANGE_KEYS:
        if key in changes:
            value = changes[key]
            if not (isinstance(value, list) and len(value) == 2 and all(_number(v) for v in value)):
                raise ScenarioError(f"{source}: {key} must be [low, high] (finite numbers), got {value!r}")
            changes[key] = tuple(float(v) for v in value)
    if "ego_start_x_m" in changes and base.road != "exit":
        raise ScenarioError(f"{source}: ego_start_x_m applies to the exit road only; remove it")
    if "ego_start_lane" in changes:
        lane = changes["ego_start_lane"]
        lanes = changes.get("lanes_count", base.lanes_count)
        if base.road != "exit":
            raise ScenarioError(f"{source}: ego_start_lane applies to the exit road only (merge starts on the ramp, "
                                f"highway in a random lane); remove it")
        if _integer(lane) and _integer(lanes) and not 0 <= lane < lanes:
            raise ScenarioError(f"{source}: ego_start_lane must be a main lane, 0..{lanes - 1}, got {lane}")
    for key, value in changes.items():
        expected = type(getattr(base, key))
        if expected is float and _number(value):
            changes[key] = float(value)
        elif expected is float or (expected in (int, str) and type(value) is not expected):
            kind = {float: "a finite number", int: "an integer", str: "a string"}[expected]
            raise ScenarioError(f"{source}: {key} must be {kind}, got {value!r}")
    scenario = base.with_overrides(**changes)
    scenario.validate(source)
    return scenario


def log_scenario(path: Path) -> Scenario:
    """The recorded scene of a CommonRoad file (``envs.logscene``): its duration the goal region's last time, the
    ego's desired speed the goal's top speed or else the fastest recorded speed (at least its initial speed)."""
    from envs.logscene import load_log_scene  # it builds on envs.replay, which builds on this module

    scene = load_log_scene(path)
    speeds = np.hypot(*scene.tracks.states[..., 2:4][scene.tracks.mask].T)
    start_speed = float(np.hypot(*scene.ego_state[2:4]))
    goal_speeds = [g.speed[1] for g in scene.goal if g.speed is not None]
    desired = max(goal_speeds) if goal_speeds else max(float(speeds.max()), start_speed)
    lanes = [len(w) for w in scene.sections.width]
    return Scenario(
        name=Path(scene.path).stem, road=LOG_ROAD,
        description=f"recorded scene {scene.path}: {len(scene.tracks.ids)} vehicles, {max(lanes)} lanes",
        duration_s=round(scene.duration_s, 6), vehicles_density=0.0,
        vehicles_count=int(scene.tracks.mask.sum(axis=0).max()),  # the most its log has on the road at once
        traffic_mix={"idm": 1.0}, traffic_speed_mps=(float(speeds.min()), float(speeds.max())),
        ego_target_speed_mps=max(desired, 1.0), ego_start_speed_mps=start_speed, lanes_count=max(lanes),
        road_length_m=float(np.ptp(scene.sections.bounds)), lane_width_m=float(np.median(np.concatenate(
            scene.sections.width))), log_file=scene.path, log_digest=scene.digest)


def describe_builtins() -> list[str]:
    return [f"{s.name:17s} {s.description} ({s.duration_s:.0f} s, {s.vehicles_density} veh/100 m/lane)"
            for s in BUILTINS.values()]


__all__ = ["BEHAVIOURS", "BUILTINS", "INTERACTIVE", "LOG_ROAD", "MERGING_ROADS", "PLATOON_BEHAVIOURS", "Scenario",
           "ScenarioError", "builtin", "describe_builtins", "load_scenario", "log_scenario", "scenario_from_table"]
