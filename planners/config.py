"""Planner settings: candidate catalogue size, refinement bounds, cost weights, replanning.

Every number the planner uses lives here, with its default; a TOML file
(``experiments/configs/planner.toml``) may override any of them by section
(``[proposal]``, ``[refine]``, ``[cost]``, ``[planner]``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from envs.tomlfile import read_toml


class PlannerConfigError(ValueError):
    """A planner config file with an unknown section, key or a bad value."""


@dataclass(frozen=True)
class ProposalConfig:
    num_candidates: int = 14  # the first K entries of planners.proposal.CATALOGUE
    lane_change_s: float = 3.5  # duration of a lane change
    recentre_s: float = 2.5  # time to come back to the lane centre when keeping a lane
    lean_m: float = 1.0  # "lean" candidates drift this far off the lane centre towards the goal lanes ...
    lean_s: float = 1.5  # ... over this long
    cruise_accel: float = 1.5  # m/s^2 towards a higher target speed
    cruise_decel: float = 2.0  # m/s^2 towards a lower target speed
    accelerate_accel: float = 2.5  # m/s^2 for the "accelerate" candidates
    accelerate_extra_mps: float = 4.0  # "accelerate" aims this far above the desired speed
    brake_decel: float = 3.0
    hard_brake_decel: float = 6.0
    slow_factor: float = 0.75  # "slow" candidates aim at this share of the desired speed
    speed_limit_mps: float = 35.0
    idm_time_headway_s: float = 1.5  # the IDM-driven profiles follow the target lane's leader
    idm_min_gap_m: float = 4.0
    idm_comfort_decel: float = 2.0
    idm_max_decel: float = 4.0  # harder braking is left to the brake candidates


@dataclass(frozen=True)
class RefineConfig:
    max_speed_mps: float = 35.0
    min_lon_acc: float = -3.5  # inside nuPlan's comfort bounds (-4.05 m/s^2, 4.13 m/s^3), with room for tracking ...
    max_lon_acc: float = 2.4
    max_lon_jerk: float = 3.5
    emergency_min_lon_acc: float = -7.0  # ... except for the hard-braking candidates
    emergency_max_lon_jerk: float = 8.0
    max_lat_speed: float = 3.0
    max_lat_acc: float = 2.5
    max_lat_jerk: float = 5.0
    track_weight: tuple[float, float] = (1.0, 4.0)  # lon, lat: every frame to the densified rough plan
    waypoint_weight: tuple[float, float] = (4.0, 8.0)  # extra, on the five 1 Hz waypoints
    acc_weight: tuple[float, float] = (0.5, 2.0)
    jerk_weight: tuple[float, float] = (0.02, 0.05)
    eps: float = 1e-4  # OSQP absolute and relative tolerance
    max_iter: int = 4000
    scaling: int = 2  # OSQP's equilibration passes: its default 10 takes a third more iterations on these problems


@dataclass(frozen=True)
class CostWeights:
    risk: float = 60.0  # worst-frame probability of overlapping any vehicle
    ttc: float = 0.02  # squared metres of intrusion into the time-to-collision buffer
    progress: float = 4.0  # distance over 5 s, as a share of the desired speed's
    speed: float = 3.0  # shortfall below the desired speed, excess over the limit
    comfort: float = 0.5  # accelerations and jerks, heavily above nuPlan's comfort bounds
    lane: float = 1.0  # distance from the target lane's centre
    road: float = 40.0  # share of frames off the drivable road
    route: float = 10.0  # lanes between the plan's final lane and the goal lanes (calibrated: docs/planner.md)


@dataclass(frozen=True)
class CostConfig:
    weights: CostWeights = field(default_factory=CostWeights)
    risk_time_constant_s: float = 2.0  # the risk term weighs frame t by exp(-t / this): later frames get replanned
    ttc_horizon_s: float = 2.0  # keep at least this much time headway to vehicles on the path
    ttc_rear_factor: float = 0.5  # vehicles closing from behind count this much
    lateral_margin_m: float = 0.3  # sideways clearance that still counts as "on the path"


@dataclass(frozen=True)
class PlannerConfig:
    proposal: ProposalConfig = field(default_factory=ProposalConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    replan_period_s: float = 0.6  # receding horizon, for every planner (sweep: docs/planner.md)
    risk_bound: float = 0.7  # every candidate above this collision probability -> fallback (calibrated: docs/planner.md)
    change_risk_bound: float = 0.7  # a lane-change candidate (starting, continuing or aborting one) must stay within this
    commit_offset_m: float = 0.5  # a lane change has begun once the ego is this far towards the target lane


def _coerce(source: str, key: str, default, value):
    if isinstance(default, bool) or not isinstance(default, (int, float, tuple)):
        raise PlannerConfigError(f"{source}: {key} cannot be set")
    if isinstance(default, tuple):
        if not (isinstance(value, list) and len(value) == len(default)):
            raise PlannerConfigError(f"{source}: {key} must be a list of {len(default)} numbers, got {value!r}")
        return tuple(_coerce(source, key, d, v) for d, v in zip(default, value))
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PlannerConfigError(f"{source}: {key} must be a number, got {value!r}")
    if isinstance(default, int) and not isinstance(value, int):
        raise PlannerConfigError(f"{source}: {key} must be an integer, got {value!r}")
    return type(default)(value)


def _apply(source: str, obj, table: dict):
    if not isinstance(table, dict):
        raise PlannerConfigError(f"{source}: must be a table")
    names = {f.name for f in dataclasses.fields(obj)}
    changes = {}
    for key, value in table.items():
        if key not in names:
            raise PlannerConfigError(f"{source}: unknown key {key!r}; valid: {', '.join(sorted(names))}")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            changes[key] = _apply(f"{source}.{key}", current, value)
        else:
            changes[key] = _coerce(source, key, current, value)
    return dataclasses.replace(obj, **changes)


def with_setting(config: PlannerConfig, setting: str, value) -> PlannerConfig:
    """``config`` with one setting replaced, named by its dotted path (``cost.weights.route``, ``risk_bound``)."""
    *sections, key = setting.split(".")
    table = {key: value}
    for section in reversed(sections):
        table = {section: table}
    return _apply(f"--setting {setting}", config, table)


def load_planner_config(path: str | Path | None) -> PlannerConfig:
    """The defaults, overridden by the TOML file at ``path`` (if given)."""
    if path is None:
        return PlannerConfig()
    path = Path(path)
    table = read_toml(path, PlannerConfigError, "planner config")
    config = _apply(str(path), PlannerConfig(), table)
    if config.replan_period_s <= 0:
        raise PlannerConfigError(f"{path}: replan_period_s must be positive")
    return config
