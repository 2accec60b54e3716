"""Planners by name: cit, pip, cslstm (learned predictors), cv, idm, oracle.

cit, pip, cslstm and cv are the same planner around different predictors;
idm and oracle are the references (``planners.reference``). A learned
planner is available only when ``citsim.predictors`` offers a loader and
the predictor's shipped weights load.
"""

from __future__ import annotations

import functools

from citsim.predictors.base import ConstantVelocity, Predictor
from planners.config import PlannerConfig
from planners.planner import Planner
from planners.reference import IDM_EGO_KIND, OracleResponses

PLANNER_NAMES = ("cit", "pip", "cslstm", "cv", "idm", "oracle")
LEARNED = ("cit", "pip", "cslstm")
WITHOUT_WEIGHTS = ", ".join(n for n in PLANNER_NAMES if n not in LEARNED)


class PlannerError(ValueError):
    """An unknown planner name, or a learned planner whose weights are not available."""


@functools.lru_cache(maxsize=None)
def learned_predictor(name: str) -> Predictor:
    """The shipped predictor ``name`` via ``citsim.predictors.load_predictor``; PlannerError if there is none."""
    try:
        from citsim.predictors import load_predictor
    except ImportError:
        raise PlannerError(f"planner {name!r} needs the trained {name} predictor, but citsim.predictors offers no "
                           f"loader for shipped weights yet; available now: {WITHOUT_WEIGHTS}") from None
    try:
        return load_predictor(name)
    except (FileNotFoundError, KeyError, ValueError) as err:
        raise PlannerError(f"planner {name!r}: its predictor's weights could not be loaded ({err}); "
                           f"available now: {WITHOUT_WEIGHTS}") from None


def is_available(name: str) -> bool:
    if name not in LEARNED:
        return name in PLANNER_NAMES
    try:
        learned_predictor(name)
    except PlannerError:
        return False
    return True


def available_planners() -> list[str]:
    return [n for n in PLANNER_NAMES if n not in LEARNED or is_available(n)]


def default_planner() -> str:
    """cit when its weights are shipped, else cv."""
    return "cit" if is_available("cit") else "cv"


def check_planner(name: str) -> str:
    if name not in PLANNER_NAMES:
        raise PlannerError(f"unknown planner {name!r}; valid: {', '.join(PLANNER_NAMES)}")
    if name in LEARNED:
        learned_predictor(name)  # raises PlannerError naming what is missing
    return name


def ego_kind(name: str) -> str:
    """The Episode ego a planner needs: the tracker, or highway-env's IDM/MOBIL driver."""
    return IDM_EGO_KIND if check_planner(name) == "idm" else "tracker"


def build_planner(name: str, episode, config: PlannerConfig | None = None) -> Planner | None:
    """The planner ``name`` for ``episode``; None for idm (its ego drives itself)."""
    check_planner(name)
    config = config or PlannerConfig()
    scenario, layout = episode.scenario, episode.world.layout
    if name == "idm":
        return None
    vehicles = scenario.vehicles_count  # the traffic window never holds more
    if name == "oracle":
        return Planner(name, OracleResponses(episode), layout, scenario.ego_target_speed_mps, config,
                       replan_period_s=config.oracle_replan_period_s, max_vehicles=vehicles)
    predictor = ConstantVelocity() if name == "cv" else learned_predictor(name)
    return Planner(name, predictor, layout, scenario.ego_target_speed_mps, config, max_vehicles=vehicles)
