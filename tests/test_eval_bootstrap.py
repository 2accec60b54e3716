"""Per-episode sums of the open-loop evaluation and the paired bootstrap over episodes built on them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from citsim.app.cli import main
from citsim.open_loop_metrics import evaluate, is_tie, paired_bootstrap, pooled_figures
from citsim.predictors.base import ConstantVelocity
from citsim.training.data import load_samples, subset
from citsim.training.synthetic import synthetic_samples
from envs.dataset import DatasetWriter, sample_fields

SEEDS = [3000, 3000, 3001, 3001, 3001, 3002]


def three_episodes() -> dict[str, np.ndarray]:
    d = synthetic_samples(len(SEEDS), seed=4, max_agents=6)
    d["episode_seed"][:] = SEEDS
    return d


def result(episodes: list[tuple[float, float, int]]) -> dict:
    """An eval result's per-episode block from (squared error sum, NLL sum, targets) per episode, at every horizon."""
    return {"per_episode": {"source": [0] * len(episodes), "episode_seed": list(range(len(episodes))),
                            "targets": [n for *_, n in episodes],
                            "sq_error_m2": [[sq] * 5 for sq, _, _ in episodes],
                            "nll_sum": [[nll] * 5 for _, nll, _ in episodes]}}


def test_per_episode_sums_are_each_episode_evaluated_alone():
    d = three_episodes()
    whole = evaluate(ConstantVelocity(), d, rough=False)
    e = whole["per_episode"]
    assert e["episode_seed"] == [3000, 3001, 3002] and e["source"] == [0, 0, 0]
    assert sum(e["targets"]) == whole["n_targets"]
    for i, seed in enumerate(e["episode_seed"]):
        alone = evaluate(ConstantVelocity(), subset(d, d["episode_seed"] == seed), rough=False)
        assert alone["n_targets"] == e["targets"][i]
        np.testing.assert_allclose(e["sq_error_m2"][i], np.square(alone["rmse_m"]) * alone["n_targets"], rtol=1e-9)
        np.testing.assert_allclose(e["nll_sum"][i], np.multiply(alone["nll"], alone["n_targets"]), rtol=1e-9)
    np.testing.assert_allclose(whole["rmse_m"], np.sqrt(np.sum(e["sq_error_m2"], 0) / whole["n_targets"]))


def test_a_model_against_itself_differs_by_exactly_zero():
    r = evaluate(ConstantVelocity(), three_episodes(), rough=False)
    for name, figure in paired_bootstrap(r, r).items():
        assert np.all(np.asarray(figure["diff"]) == 0) and np.all(np.asarray(figure["ci95"]) == 0), name
        assert is_tie(figure, 0 if name in ("rmse_m", "nll") else None)


def test_rmse_difference_pools_squared_errors_and_its_interval_spans_the_resampled_values():
    # episode 0: 1 target, error 3 m (model a) and 2 m (b); episode 1: 3 targets, RMSE 1 m (a) and
    # sqrt(0.5) m (b)
    a, b = result([(9.0, 4.0, 1), (3.0, 6.0, 3)]), result([(4.0, 2.0, 1), (1.5, 3.0, 3)])
    out = paired_bootstrap(a, b)
    pooled = np.sqrt(12 / 4) - np.sqrt(5.5 / 4)
    assert out["rmse_m"]["diff"] == pytest.approx([pooled] * 5)
    assert pooled != pytest.approx((3 + 1) / 2 - (2 + np.sqrt(0.5)) / 2)  # not a mean of per-episode RMSEs
    assert out["nll_avg"]["diff"] == pytest.approx(10 / 4 - 5 / 4)
    # two episodes: a resample is {0, 0}, {1, 1} (probability 1/4 each) or {0, 1} (1/2), so the 2.5 and
    # 97.5 percentiles are the smallest and largest of these three differences
    values = [3 - 2, 1 - np.sqrt(0.5), pooled]
    low, high = out["rmse_m"]["ci95"]
    assert low == pytest.approx([min(values)] * 5) and high == pytest.approx([max(values)] * 5)
    assert not is_tie(out["rmse_m"], 4) and is_tie(paired_bootstrap(b, a)["rmse_m"], 4) is False
    tied = paired_bootstrap(result([(9.0, 0.0, 1), (3.0, 0.0, 3)]), result([(4.0, 0.0, 1), (12.0, 0.0, 3)]))
    assert tied["rmse_m"]["ci95"][0][0] < 0 < tied["rmse_m"]["ci95"][1][0] and is_tie(tied["rmse_m"], 0)


def test_one_episode_has_no_interval_and_other_episodes_are_refused():
    one = result([(9.0, 4.0, 1)])
    assert paired_bootstrap(one, one)["rmse_avg_m"] == {"diff": 0.0, "ci95": None}
    with pytest.raises(ValueError, match="same episodes"):
        paired_bootstrap(result([(9.0, 4.0, 1), (3.0, 6.0, 3)]), result([(9.0, 4.0, 1), (3.0, 6.0, 2)]))


def test_pooled_figures_are_the_root_of_the_pooled_mean_square():
    f = pooled_figures(np.array([4.0, 16.0]), np.array([2.0, 6.0]), np.array(4))
    assert f["rmse_m"].tolist() == [1.0, 2.0] and f["rmse_avg_m"] == 1.5 and f["nll_avg"] == 1.0


def test_compare_command_reads_two_eval_outputs(tmp_path, capsys):
    data = tmp_path / "s.citsim"
    with DatasetWriter(data, sample_fields(6)) as w:
        w.append(three_episodes())
    assert len(load_samples(data)["origin"]) == len(SEEDS)
    outputs = []
    for plan in ([], ["--rough-plan"]):
        assert main(["eval", "--model", "cv", "--data", str(data), "--json", *plan]) == 0
        outputs.append(tmp_path / f"cv{len(plan)}.json")
        outputs[-1].write_text(capsys.readouterr().out)
    assert main(["compare", str(outputs[1]), str(outputs[0]), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["episodes"] == 3 and doc["rmse_m"]["ci95"] == [[0.0] * 5, [0.0] * 5]  # cv ignores the plan
    assert main(["compare", str(outputs[1]), str(outputs[0])]) == 0
    assert "| RMSE 5 s | +0.00 [+0.00, +0.00] tie |" in capsys.readouterr().out


def test_compare_command_names_the_file_it_cannot_use(tmp_path, capsys):
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"model": "cv", "plan": "full", "rmse_m": [1.0] * 5}))
    assert main(["compare", str(old), str(old)]) == 2
    assert f"{old}: no per_episode" in capsys.readouterr().err
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"model": "cv", "plan": "full", **result([(1.0, 1.0, 2), (1.0, 1.0, 2)])}))
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps({"model": "cit", "plan": "full", **result([(1.0, 1.0, 2), (1.0, 1.0, 3)])}))
    assert main(["compare", str(mine), str(other)]) == 2
    assert "not on the same episodes" in capsys.readouterr().err
