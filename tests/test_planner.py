"""The planner's choices in constructed highway scenes, its fallback, and its registry."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from citsim.predictors.base import ConstantVelocity
from envs.road import LANE_WIDTH, build_road
from envs.scenarios import builtin
from planners.config import PlannerConfig, PlannerConfigError, load_planner_config
from planners.planner import Planner
from planners.proposal import CATALOGUE, propose
from planners.scoring import goal_lanes, road_inputs
from citsim.predictors.base import Predictor
from planners.query import PredictionError
from planners.registry import PLANNER_NAMES, PlannerError, resolve_planner
from planner_scenes import EGO_X, highway_layout, scene

DESIRED = 25.0


@pytest.fixture(scope="module")
def layout():
    return highway_layout()


def make_planner(layout, predictor=None, config=None) -> Planner:
    return Planner("test", predictor or ConstantVelocity(), layout, DESIRED, config)


def end_speed(decision) -> float:
    return float(np.hypot(*decision.refined.velocity[decision.chosen, -1]))


def test_empty_road_keeps_its_lane_at_the_desired_speed(layout):
    decision = make_planner(layout).plan(scene(ego_lane=1, ego_speed=DESIRED))
    assert not decision.fallback
    assert decision.plan.label.startswith("keep/")
    assert np.allclose(decision.plan.waypoints[:, 1], 1 * LANE_WIDTH, atol=0.2)
    assert end_speed(decision) == pytest.approx(DESIRED, abs=1.0)


def test_empty_road_from_a_lower_speed_speeds_up(layout):
    decision = make_planner(layout).plan(scene(ego_lane=1, ego_speed=18.0))
    assert decision.plan.label.startswith("keep/")
    assert end_speed(decision) > 22.0


def test_no_lane_change_into_a_car_alongside(layout):
    # a slow leader makes changing lanes attractive; the car alongside on the left must rule that side out
    others = [(1, 25.0, 15.0), (0, 0.0, DESIRED)]
    decision = make_planner(layout).plan(scene(ego_lane=1, ego_speed=DESIRED, others=others))
    assert not decision.plan.label.startswith("left/")
    left = [i for i, label in enumerate(decision.proposals.labels) if label.startswith("left/")]
    assert left and decision.scores.risk[left].min() > decision.scores.risk[decision.chosen]


def test_cars_alongside_on_both_sides_keep_the_lane(layout):
    others = [(1, 30.0, 18.0), (0, 0.0, DESIRED), (2, 1.0, DESIRED)]
    decision = make_planner(layout).plan(scene(ego_lane=1, ego_speed=DESIRED, others=others))
    assert decision.plan.label.startswith("keep/")


def test_a_stopped_car_ahead_means_braking_or_changing_lanes(layout):
    decision = make_planner(layout).plan(scene(ego_lane=1, ego_speed=DESIRED, others=[(1, 100.0, 0.0)]))
    assert not decision.fallback
    changes = not decision.plan.label.startswith("keep/")
    assert changes or end_speed(decision) < 0.6 * DESIRED
    assert decision.scores.risk[decision.chosen] < 0.05


def test_a_stopped_car_ahead_with_both_sides_taken_means_braking(layout):
    others = [(1, 100.0, 0.0), (0, -2.0, DESIRED), (2, 2.0, DESIRED), (0, 9.0, DESIRED), (2, -9.0, DESIRED)]
    decision = make_planner(layout).plan(scene(ego_lane=1, ego_speed=DESIRED, others=others))
    assert decision.plan.label.startswith("keep/")
    assert end_speed(decision) < 0.6 * DESIRED
    last_x = decision.plan.waypoints[-1, 0] - EGO_X
    assert last_x < 100.0 - 5.0


def test_every_candidate_blocked_triggers_the_fallback(layout):
    # a stopped car 8 m ahead cannot be avoided by braking; both neighbouring lanes are taken alongside
    others = [(1, 8.0, 0.0), (0, 0.0, DESIRED), (2, 0.0, DESIRED)]
    planner = make_planner(layout)
    decision = planner.plan(scene(ego_lane=1, ego_speed=DESIRED, others=others))
    assert "risk" in decision.fallback
    assert decision.chosen == -1 and planner.fallbacks == 1
    assert decision.plan.label == "fallback/brake"
    assert np.allclose(decision.plan.waypoints[:, 1], LANE_WIDTH, atol=0.2)  # stays in its lane
    assert np.all(np.diff(np.diff(np.r_[EGO_X, decision.plan.waypoints[:, 0]])) <= 1e-6)  # slows down


class Failing(Predictor):
    name = "failing"

    def predict(self, scene, plans, targets=None, *, min_mode_prob=0.0):
        raise RuntimeError("model exploded")


def test_a_failing_predictor_stops_planning_with_its_name_and_error(layout):
    planner = make_planner(layout, predictor=Failing())
    with pytest.raises(PredictionError, match="predictor 'failing': RuntimeError: model exploded"):
        planner.plan(scene(ego_lane=1, ego_speed=DESIRED, others=[(1, 30.0, 20.0)]))


def test_lane_changes_are_only_proposed_into_existing_lanes(layout):
    decision = make_planner(layout).plan(scene(ego_lane=0, ego_speed=DESIRED))
    assert not any(label.startswith("left/") for label in decision.proposals.labels)
    assert any(label.startswith("right/") for label in decision.proposals.labels)


def test_k_selects_the_first_catalogue_entries():
    config = PlannerConfig().proposal
    nine = propose(scene(ego_lane=1, ego_speed=DESIRED), highway_layout(), DESIRED,
                   dataclasses.replace(config, num_candidates=9), goal_lanes(highway_layout()))
    assert nine.labels == ["/".join(entry) for entry in CATALOGUE[:9]]
    with pytest.raises(ValueError, match="num_candidates"):
        propose(scene(ego_lane=1, ego_speed=DESIRED), highway_layout(), DESIRED,
                dataclasses.replace(config, num_candidates=0), goal_lanes(highway_layout()))


def test_no_lane_change_off_the_merge_ramp_before_it_meets_the_main_road():
    merge = build_road(builtin("merge"), np.random.RandomState(0))
    ramp = merge.main_lanes  # lane number of the ramp / acceleration lane
    on_ramp = scene(ego_lane=ramp, ego_speed=20.0, ego_x=100.0, ego_y=float(merge.lane_centre_y(ramp, 100.0)))
    config, goals = PlannerConfig().proposal, goal_lanes(merge)
    assert not any(label.startswith(("left/", "lean/")) for label in propose(on_ramp, merge, 25.0, config, goals).labels)
    alongside = scene(ego_lane=ramp, ego_speed=20.0, ego_x=240.0, ego_y=float(merge.lane_centre_y(ramp, 240.0)))
    labels = propose(alongside, merge, 25.0, config, goals).labels
    assert any(label.startswith("left/") for label in labels) and not any(label.startswith("right/") for label in labels)


def test_a_change_into_the_exit_lane_is_offered_while_it_can_still_cross_into_it():
    exit_road = build_road(builtin("exit_interactive"), np.random.RandomState(0))
    exit_lane = exit_road.main_lanes
    config, goals = PlannerConfig().proposal, goal_lanes(exit_road)

    def offered(x: float) -> bool:
        ego = scene(ego_lane=exit_lane - 1, ego_speed=18.0, ego_x=x,
                    ego_y=float(exit_road.lane_centre_y(exit_lane - 1, x)))
        return any(label.startswith("right/") for label in propose(ego, exit_road, 25.0, config, goals).labels)

    # a 3.5 s change at 18 m/s crosses the line after about 1.75 s (32 m): still beside the exit lane,
    # which ends at 500 m, from 460 m, although the whole change (63 m) is not
    assert offered(420.0) and offered(460.0)
    assert not offered(480.0)


def test_a_lean_drifts_towards_the_goal_lane_inside_its_own_lane_and_counts_as_route_progress():
    merge = build_road(builtin("merge"), np.random.RandomState(0))
    ramp = merge.main_lanes
    alongside = scene(ego_lane=ramp, ego_speed=20.0, ego_x=240.0, ego_y=float(merge.lane_centre_y(ramp, 240.0)))
    proposals = propose(alongside, merge, 25.0, PlannerConfig().proposal, goal_lanes(merge))
    lean = proposals.labels.index("lean/hold")
    x, y = proposals.rough[lean, -1]
    centre, main = float(merge.lane_centre_y(ramp, x)), float(merge.lane_centre_y(ramp - 1, x))
    assert proposals.target_lane[lean] == ramp
    assert abs(y - centre) == pytest.approx(1.0, abs=0.01) and abs(y - main) < abs(centre - main)  # 1 m over
    keep = proposals.labels.index("keep/hold")
    positions = np.repeat(proposals.rough[[keep, lean], -1:], 25, axis=1)  # (2, F, 2): only the end counts
    route = road_inputs(merge, positions, proposals.target_lane[[keep, lean]], 5.0, goal_lanes(merge))[2]
    assert route.tolist() == pytest.approx([1.0, 0.75], abs=0.01)
    highway = highway_layout()  # every lane a goal lane: no lean
    labels = propose(scene(ego_lane=1, ego_speed=DESIRED), highway, DESIRED, PlannerConfig().proposal,
                     goal_lanes(highway)).labels
    assert not any(label.startswith("lean/") for label in labels)


def test_timing_covers_every_stage(layout):
    decision = make_planner(layout).plan(scene(ego_lane=1, ego_speed=DESIRED, others=[(1, 30.0, 20.0)]))
    assert set(decision.timing_ms) == {"scene", "propose", "refine", "predict", "score", "total"}
    assert decision.timing_ms["total"] >= decision.timing_ms["score"] > 0


def test_unknown_planner_lists_the_valid_ones():
    with pytest.raises(ValueError, match="valid: cit, .*pip, cslstm, cv, idm, oracle"):
        resolve_planner("pdm")
    assert resolve_planner("cv").name == "cv" and "oracle" in PLANNER_NAMES


def test_config_file_overrides_and_rejects_unknown_keys(tmp_path):
    good = tmp_path / "planner.toml"
    good.write_text("replan_period_s = 0.4\n[cost.weights]\nrisk = 10.0\n[proposal]\nnum_candidates = 9\n")
    config = load_planner_config(good)
    assert config.replan_period_s == 0.4 and config.cost.weights.risk == 10.0
    assert config.proposal.num_candidates == 9 and config.refine == PlannerConfig().refine
    bad = tmp_path / "bad.toml"
    bad.write_text("[cost.weights]\nrisky = 1.0\n")
    with pytest.raises(PlannerConfigError, match=r"bad.toml.*'risky'.*valid:.*risk"):
        load_planner_config(bad)


def test_one_setting_is_replaced_by_its_dotted_path():
    from planners.config import with_setting

    config = with_setting(PlannerConfig(), "cost.weights.route", 6.0)
    assert config.cost.weights.route == 6.0 and config.cost.weights.risk == PlannerConfig().cost.weights.risk
    assert with_setting(PlannerConfig(), "change_risk_bound", 0.3).change_risk_bound == 0.3
    with pytest.raises(PlannerConfigError, match=r"cost.weights.*'rout'.*valid:.*route"):
        with_setting(PlannerConfig(), "cost.weights.rout", 6.0)


def test_shipped_planner_config_matches_the_defaults():
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "experiments" / "configs" / "planner.toml"
    assert load_planner_config(path) == PlannerConfig()


def test_learned_planner_without_weights_says_what_is_missing(monkeypatch):
    import planners.registry as registry

    def no_weights(name, checkpoint=None):
        raise FileNotFoundError(f"citsim/weights/{name}: no checkpoint")

    monkeypatch.setattr(registry, "load_predictor", no_weights)
    registry.learned_predictor.cache_clear()
    registry.resolve_planner.cache_clear()
    try:
        with pytest.raises(PlannerError, match=r"'pip'.*could not be loaded.*citsim/weights/pip: no checkpoint"):
            resolve_planner("pip")
    finally:
        registry.learned_predictor.cache_clear()
        registry.resolve_planner.cache_clear()


def choose_between(committed_to, risks, totals, lanes=(1, 0), config=None):
    """The planner's choice among two candidates (keep in lane 1, change to lane 0) with given risks and costs."""
    from types import SimpleNamespace

    from envs.episode import Episode
    from planners.planner import Decision
    from planners.proposal import Proposals
    from planners.scoring import TERMS, Scores

    planner = resolve_planner("cv").build(Episode(builtin("merge"), 0), config)
    planner.lane_change_target = committed_to
    k = len(risks)
    proposals = Proposals(np.zeros((k, 5, 2)), np.array([0, 3][:k]), np.array(lanes[:k]), np.full(k, 25.0))
    scores = Scores(np.array(totals, float), np.zeros((k, len(TERMS))), np.zeros((k, len(TERMS))),
                    np.array(risks, float), np.full(k, np.inf))
    decision = Decision(plan=None, proposals=proposals, origin=np.zeros(2), scores=scores,
                        refined=SimpleNamespace(position=np.cumsum(np.ones((k, 25, 2)), axis=1)))
    planner._choose(decision)
    return decision.chosen


def test_a_begun_lane_change_is_kept_unless_continuing_is_riskier():
    # keeping the lane is cheaper (total -5 against -1); the lane change to lane 0 has begun
    assert choose_between(None, risks=[0.0, 0.2], totals=[-5.0, -1.0]) == 0  # no commitment: the cheaper
    assert choose_between(0, risks=[0.3, 0.2], totals=[-5.0, -1.0]) == 1  # continuing is the safer: go on
    assert choose_between(0, risks=[0.1, 0.2], totals=[-5.0, -1.0]) == 0  # aborting is the safer: abort


def test_a_lane_change_beyond_its_own_risk_bound_is_not_chosen():
    from planners.config import PlannerConfig

    config = PlannerConfig(risk_bound=0.5, change_risk_bound=0.3)
    # the lane change is the cheaper, its risk within the general bound but beyond the lane changes' one
    assert choose_between(None, risks=[0.1, 0.4], totals=[-1.0, -5.0], config=config) == 0
    assert choose_between(None, risks=[0.1, 0.25], totals=[-1.0, -5.0], config=config) == 1
    assert choose_between(0, risks=[0.1, 0.4], totals=[-1.0, -5.0], config=config) == 0  # begun: abort
    assert choose_between(0, risks=[0.1, 0.2], totals=[-1.0, -5.0], lanes=(1, 1), config=config) == 1  # no way on
    assert choose_between(None, risks=[0.6, 0.4], totals=[-1.0, -5.0], config=config) == -1  # neither: fall back


def test_running_into_the_lane_end_is_a_certain_collision():
    from envs.episode import Episode

    episode = Episode(builtin("merge"), 0)
    episode.execute(episode.world.lane_keep_plan(speed=22.0), 9.0)  # on the acceleration lane, close to its end
    planner = resolve_planner("cv").build(episode)
    decision = planner.cycle(episode)
    labels = decision.proposals.labels
    on_ramp = decision.proposals.target_lane == episode.world.layout.main_lanes
    cruise = [i for i, label in enumerate(labels) if label == "keep/cruise"]
    assert cruise and on_ramp[cruise[0]] and decision.scores.risk[cruise[0]] > 0.99
    assert decision.scores.risk[labels.index("keep/hard_brake")] < 0.5


@pytest.mark.parametrize("scenario", ["merge", "lane_drop"])
def test_a_front_inside_the_lane_end_obstacle_is_off_the_road(scenario):
    """highway-env's obstacle closing the ending lane is centred on its end: its near face is half its length before."""
    from highway_env.vehicle.objects import Obstacle

    layout = build_road(builtin(scenario), np.random.RandomState(0))
    end, ego_length = layout.merge_lane_end_x, 5.0
    fronts = end - np.array([Obstacle.LENGTH / 2 + 0.2, Obstacle.LENGTH / 2 - 0.2])  # just short of it, inside it
    x = (fronts - ego_length / 2)[None]
    y = layout.side_lane_centre(x)
    ramp = np.array([layout.main_lanes])
    offroad = road_inputs(layout, np.stack([x, y], -1), ramp, ego_length, goal_lanes(layout))[1]
    assert offroad.tolist() == [[0.0, 1.0]]
