import numpy as np
import pytest

from citsim.app.cli import main as citsim
from envs.collect import CollectConfig, collect_episode, stack_samples
from envs.dataset import DatasetReader
from envs.episode import Episode
from envs.plan import ROUGH_FRAME_INDEX
from envs.scenarios import builtin

SHORT_MERGE = builtin("merge").with_overrides(duration_s=9.0)


def scene_sequence(seed, ego):
    episode = Episode(SHORT_MERGE, seed, ego=ego)
    scenes = [episode.scene]
    while not episode.done:
        episode.step_frame()
        scenes.append(episode.scene)
    return scenes


def test_same_seed_same_scene_sequence():
    for ego in ("idm", "tracker"):
        a, b = scene_sequence(4, ego), scene_sequence(4, ego)
        assert len(a) == len(b) > 40
        for sa, sb in zip(a, b):
            np.testing.assert_array_equal(sa.ids, sb.ids)
            assert sa.history.tobytes() == sb.history.tobytes() and sa.origin.tobytes() == sb.origin.tobytes()


def test_other_seed_other_traffic():
    a, b = scene_sequence(1, "idm"), scene_sequence(2, "idm")
    assert a[-1].history.tobytes() != b[-1].history.tobytes()


def test_dataset_bytes_identical_with_one_or_two_workers(tmp_path):
    outs = []
    scenario = tmp_path / "short_merge.toml"
    scenario.write_text('base = "merge"\nduration_s = 9\n')
    for workers in (1, 2):
        out = tmp_path / f"w{workers}.citsim"
        assert citsim(["collect", "--scenario", str(scenario), "--episodes", "2", "--seed", "5", "--out", str(out),
                       "--workers", str(workers), "--counterfactual", "2", "--branch-every", "20"]) == 0
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    data = DatasetReader(tmp_path / "w1.citsim").read_all()
    assert (data["branch"] == -1).any() and (data["branch"] >= 0).any()
    targets = data["is_target"]
    assert targets.any() and not targets[:, 0].any()  # the ego is never a target
    assert data["history_mask"][targets].all() and data["future_mask"][targets].all()
    np.testing.assert_allclose(data["history"][:, 0, -1, :2], 0.0)  # histories relative to the ego


def test_branches_share_history_and_diverge_after():
    config = CollectConfig(counterfactual=3, branch_every=20)
    samples, spreads, _ = collect_episode(SHORT_MERGE, 11, config)
    data = stack_samples(samples, config.max_agents)
    branched = data["branch"] >= 0
    groups = np.unique(data["group"][branched])
    assert len(groups) >= 1
    diverged = False
    for group in groups:
        members = np.flatnonzero(data["group"] == group)
        assert len(members) >= 3
        first = members[0]
        for m in members[1:]:
            assert data["history"][m].tobytes() == data["history"][first].tobytes()
            np.testing.assert_array_equal(data["agent_id"][m], data["agent_id"][first])
        ego_futures = data["future"][members, 0]
        diverged |= np.ptp(ego_futures[:, -1], axis=0).max() > 1.0
    assert diverged  # different plans, different ego futures
    assert all(s >= 0.0 for s in spreads)


def test_crashed_vehicles_are_flagged_and_only_they_stop_being_targets(tmp_path):
    from citsim.training.data import load_samples
    from envs.dataset import DatasetWriter, sample_fields

    config = CollectConfig(counterfactual=3, branch_every=20)
    samples, _, crashed_branches = collect_episode(builtin("merge_interactive").with_overrides(duration_s=12.0), 0,
                                                   config)
    data = stack_samples(samples, config.max_agents)
    assert crashed_branches >= 1
    crashed = data["crashed"] & data["agent_mask"]
    assert not crashed[~data["branch_crashed"]].any()  # this episode has no crash outside the branches
    assert crashed[data["branch_crashed"]].any(1).all()  # whoever crashed is flagged (here: the ego too)
    path = tmp_path / "crash.citsim"
    with DatasetWriter(path, sample_fields(config.max_agents)) as writer:
        writer.append(data)
    kept = load_samples(path)
    assert not (kept["is_target"] & kept["crashed"]).any()
    survivors = kept["branch_crashed"] & kept["is_target"].any(1)
    assert survivors.any()  # a crash does not throw away the other targets' responses
    everything = load_samples(path, crashed=True)
    assert (everything["is_target"] & everything["crashed"]).any()

    clean = data["clean_future"][data["agent_mask"]]
    assert (clean[crashed[data["agent_mask"]]] < 25).all() and (clean[~crashed[data["agent_mask"]]] == 25).all()
    factual = data["branch"] < 0
    np.testing.assert_array_equal(data["ego_plan"][factual], data["future"][factual][:, 0, ROUGH_FRAME_INDEX])
    tracked = ~data["branch_crashed"] & ~factual  # the tracker follows its plan where nothing went wrong
    assert np.abs(data["ego_plan"][tracked] - data["future"][tracked][:, 0, ROUGH_FRAME_INDEX]).max() < 1.5


def test_cutting_at_crashes_keeps_crashed_targets_up_to_their_crash_and_a_crashed_egos_plan(tmp_path):
    from citsim.training.data import MIN_CUT_FUTURE_FRAMES, cut_at_crashes, load_samples
    from envs.dataset import DatasetWriter, read_samples, sample_fields

    config = CollectConfig(counterfactual=3, branch_every=20)
    samples, _, _ = collect_episode(builtin("merge_interactive").with_overrides(duration_s=12.0), 0, config)
    path = tmp_path / "crash.citsim"
    with DatasetWriter(path, sample_fields(config.max_agents)) as writer:
        writer.append(stack_samples(samples, config.max_agents))
    cut = load_samples(path, cut_at_crash=True)
    targets = cut["is_target"] & cut["agent_mask"]
    assert (targets & cut["crashed"]).any()  # crashed vehicles are targets again, up to their crash
    known = cut["future_mask"].sum(-1)
    ego_clean = np.where(cut["crashed"][:, :1], cut["clean_future"][:, :1], 25)
    own_clean = np.where(cut["crashed"], cut["clean_future"], 25)
    np.testing.assert_array_equal(known[targets], np.minimum(own_clean, ego_clean)[targets])
    assert (known[targets] >= MIN_CUT_FUTURE_FRAMES).all()
    ego_crashed = cut["crashed"][:, 0]
    assert ego_crashed.any() and (cut["branch"][ego_crashed] >= 0).all()
    np.testing.assert_allclose(cut["future"][ego_crashed][:, 0, ROUGH_FRAME_INDEX], cut["ego_plan"][ego_crashed],
                               atol=1e-4)  # the crashed ego is asked about the plan it tracked, not its wreck
    raw = read_samples(path)
    untouched = ~(raw["crashed"] & raw["agent_mask"]).any(1)  # samples where nobody crashed stay as they are
    assert untouched.any()
    for name, values in cut_at_crashes(raw).items():
        np.testing.assert_array_equal(values[untouched], raw[name][untouched])


def _nearest_candidate(ego_future: np.ndarray, plans) -> tuple[int, float]:
    """The candidate whose waypoints the ego's 1 Hz future (5, 2) is closest to, and the largest gap to it."""
    gaps = [np.abs(ego_future - plan.waypoints).max() for plan in plans]
    return int(np.argmin(gaps)), float(min(gaps))


def test_candidate_branches_follow_distinct_planner_candidates():
    from planners.candidates import candidate_plans

    offered = {}

    def source(world):
        plans = candidate_plans(world)
        offered[world.frame] = plans
        return plans

    config = CollectConfig(counterfactual=3, branch_every=20, candidate_share=1.0)
    samples, _, _ = collect_episode(SHORT_MERGE, 11, config, source)
    data = stack_samples(samples, config.max_agents)
    branched = np.flatnonzero(data["branch"] >= 0)
    assert len(branched) >= 3 and set(data["frame"][branched]) == set(offered)
    for frame, plans in offered.items():
        members = branched[data["frame"][branched] == frame]
        assert len(plans) >= 3 and len(members) == 3
        chosen = set()
        for m in members:
            ego_1hz = data["future"][m, 0, 4::5] + data["origin"][m]  # the ego's future at 1..5 s, world xy
            index, gap = _nearest_candidate(ego_1hz, plans)
            assert gap < 3.0  # the tracker follows the candidate it was given
            chosen.add(index)
        assert len(chosen) == 3  # drawn without replacement


def test_candidate_share_needs_a_source_and_share_zero_never_asks_it():
    with pytest.raises(ValueError, match="candidate share"):
        collect_episode(SHORT_MERGE, 11, CollectConfig(counterfactual=1, candidate_share=0.5))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        CollectConfig(candidate_share=1.5)

    def refuse(world):
        raise AssertionError("asked for candidates at share 0")

    config = CollectConfig(counterfactual=2, branch_every=20)
    with_source = stack_samples(collect_episode(SHORT_MERGE, 11, config, refuse)[0], config.max_agents)
    without = stack_samples(collect_episode(SHORT_MERGE, 11, config)[0], config.max_agents)
    assert all(with_source[k].tobytes() == without[k].tobytes() for k in without)


def test_a_planner_drives_the_factual_ego_as_in_closed_loop():
    from citsim.app.runner import simulate
    from planners.candidates import PlannerDriver
    from planners.registry import resolve_planner

    asked = []

    class Recording(PlannerDriver):
        def __call__(self, episode):
            asked.append(episode.world.frame)
            return super().__call__(episode)

    config = CollectConfig(reference_share=0.0, ego_planner="cv")
    data = stack_samples(collect_episode(SHORT_MERGE, 11, config, driver=Recording("cv"))[0], config.max_agents)
    assert asked == list(range(0, asked[-1] + 1, 3))  # every 0.6 s replanning period, from the start
    closed_loop, _ = simulate(SHORT_MERGE, resolve_planner("cv"), 11)
    ego_xy = closed_loop.log.arrays()["state"][:, :2]  # per frame, from frame 0
    np.testing.assert_array_equal(data["origin"], ego_xy[data["frame"]])  # the states cv reaches, bit for bit


def test_an_ego_planner_needs_its_driver_and_shares_stay_in_range():
    with pytest.raises(ValueError, match="give both or neither"):
        collect_episode(SHORT_MERGE, 11, CollectConfig(ego_planner="cv"))
    with pytest.raises(ValueError, match=r"reference share must be in \[0, 1\]"):
        CollectConfig(reference_share=1.5)


def test_collect_names_an_ego_planner_that_chooses_no_plans(tmp_path, capsys):
    out = tmp_path / "x.citsim"
    for planner, message in (("idm", "drives itself"), ("nope", "unknown planner 'nope'; valid: cit")):
        assert citsim(["collect", "--scenario", "merge", "--episodes", "1", "--out", str(out),
                       "--ego-planner", planner]) == 2
        assert message in capsys.readouterr().err and not out.exists()
